"""Drag response: the coefficient of the fluid's implicit drag K (u - v_p^n) in a coupled step.

The fluid takes the grains' drag implicitly with the grains' velocities of the step's start
v_p^n, while the grains, stepped after it, respond to the drag within the step. A response is a
strategy of ``CoupledSimulation`` (its ``drag_response`` argument) with:

- ``coefficient(c, dt, mass, substeps)``: per grain, the fluid's drag coefficient (kg/s; 2D
  kg/(m s)) for the grains' coefficients ``c`` (same unit), step ``dt`` (s), masses (kg; 2D
  kg/m) and the number of grain sub-steps;
- ``observe(v_start, v_free, v_end)``: after the grain sub-steps, what the contacts did;
- ``reset(n)``, ``keep(mask)``: a new set of grains, grains removed;
- ``held``: the per-grain state it carries from step to step (checkpointed);
- ``responding``: per grain, after ``coefficient``, the share R_p in [0, 1] of a force on the
  grain that it hands on to the fluid through its drag within the step (0: it keeps it).
"""

import numba
import numpy as np


class GrainResponse:
    """c_p (S + (1 - S) h_p) (``CouplingConfig.grain_response = true``).

    S is the mean over the n grain sub-steps of r^j, r = 1 / (1 + h c_p / m_p), h = dt / n: c_p S
    is the mean drag that n implicit sub-steps give a free grain of velocity v_p^n in a fluid of
    velocity u; when h c_p / m_p >> 1 it is about m_p / dt: the grain follows the fluid and
    resists it by its inertia, not by a drag that would lock the fluid to v_p^n (the lock makes
    a dense bed with a through-flow oscillate with period 2: the fluid's pressure balances
    c_p (u - v_p^n), and the grains then receive (1 - phi) / phi times that as pressure force,
    a gain -(1 - phi) / phi per step; with c_p S it is -S (1 - phi) / phi). h_p in [0, 1],
    ``held``, is how much of its free velocity change the contacts took from grain p in the last
    step (``held_fraction``): a grain held still by its neighbours or a wall resists with its
    whole drag c_p.

    The grains also hand on what else they receive within the step: a free grain's velocity
    relaxes to u + (g + F_p / m_p) / K_p, so its mean drag is c_p S (u - v_p^n) - (1 - S)
    (m_p g + F_p), F_p = -V_p grad p its pressure-gradient force. ``responding`` is R_p =
    (1 - S)(1 - h_p), the share of m_p g + F_p that returns to the fluid (c_p (1 - R_p) is the
    coefficient above); ``CoupledSimulation`` gives the fluid that share of the grains' weight
    and pressure force in its own step (``CouplingConfig.pressure_response``). Without it a
    dense bed of grains with h c_p / m_p of order 1-50 oscillates with period 2: the fluid's
    pressure balances its drag alone, and the grains then receive (1 - phi) / phi times that as
    pressure force on top of it.
    """

    def __init__(self):
        self.held = np.ones(0)
        self.responding = np.zeros(0)

    def reset(self, n: int) -> None:
        """n grains, each counted as held (h_p = 1)."""
        self.held = np.ones(n)
        self.responding = np.zeros(n)

    def keep(self, keep: np.ndarray) -> None:
        self.held = self.held[keep]
        if self.responding.size:
            self.responding = self.responding[keep]

    def observe(self, v_start, v_free, v_end) -> None:
        """Update h_p from the step's velocities: at its start, without contacts, at its end."""
        self.held = held_fraction(v_start, v_free, v_end, self.held)

    def coefficient(self, c, dt: float, mass, substeps: int) -> np.ndarray:
        c = np.array(c, dtype=np.float64)
        n = max(1, int(substeps))
        hk = (dt / n) * c / mass
        r = 1.0 / (1.0 + hk)
        powers = r[:, None] ** np.arange(1, n + 1)[None, :]  # NumPy's pow (not numba's)
        if n >= 8:  # NumPy's mean sums 8 or more terms pairwise
            S = np.mean(powers, axis=1)
            self.responding = (1.0 - S) * (1.0 - self.held)
            return c * (S + (1.0 - S) * self.held)
        out = np.empty_like(c)
        self.responding = np.empty_like(c)
        _response_kernel(c, powers, self.held, out, self.responding)
        return out


class LockedResponse(GrainResponse):
    """c_p itself, as if the grains kept v_p^n through the step
    (``CouplingConfig.grain_response = false``); h_p is still tracked, R_p = 0."""

    def coefficient(self, c, dt: float, mass, substeps: int) -> np.ndarray:
        self.responding = np.zeros(np.size(c))
        return np.array(c, dtype=np.float64)


def needed_share(responding, phi, lag_gain) -> np.ndarray:
    """Per grain, the share beta_p R_p of its response that the fluid must take for the coupled
    step to damp with margin (``CouplingConfig.pressure_response = "needed"``).

    One mode of a bed whose grains respond with R = 1 - S_eff (``GrainResponse.responding``):
    the fluid's pressure balances its drag c (1 - R)(u - v_p^n) with a pressure term
    (phi + beta R (1 - phi)) grad p, the porosity lag sets u^{n+1} = -m v_p^n (m
    ``lag_gain``, docs/model.md section 5), and the grains' velocity changes per step by

        G = -m + S (1 + m) (1 - X / (phi + beta X)),   X = R (1 - phi),   S = 1 - R.

    beta = 0 (the fluid takes the drag alone) gives G below -1 in dense beds of grains with h c
    / m of order 1-50; beta = 1 gives G in (-m, 1). ``needed_share`` takes the smallest beta in
    [0, 1] with G >= -(1 + m) / 2, halfway between the porosity lag's own -m and -1: 0 in dilute
    suspensions and for very stiff or very loose grains; 1 where no beta reaches it (m > 1, a
    porosity lag unstable by itself).

    Args: responding (n,) R_p; phi (n,) the porosity at the grains; lag_gain (n,) m_p < 1.
    """
    out = np.empty(np.size(responding))
    _needed_kernel(np.asarray(responding, np.float64), np.asarray(phi, np.float64),
                   np.asarray(lag_gain, np.float64), out)  # fmt: skip
    return out


@numba.njit(cache=True)
def _needed_kernel(responding, phi, lag_gain, out):
    for i in range(out.shape[0]):
        R, f, m = responding[i], phi[i], lag_gain[i]
        X = R * (1.0 - f)
        S = 1.0 - R
        out[i] = 0.0
        if X <= 0.0 or S <= 0.0:
            continue
        target = 0.5 * (1.0 + m)  # |G| allowed
        A = 1.0 + (target - m) / (S * (1.0 + m))  # G >= -target where X / (phi + beta X) <= A
        beta = 1.0 if A <= 0.0 else 1.0 / A - f / X  # A <= 0 (m > 1): none reaches it
        out[i] = R * min(max(beta, 0.0), 1.0)


def held_fraction(v_before, v_free, v_after, previous) -> np.ndarray:
    """Per grain, how much of its free velocity change over a step (v_free - v_before, the
    change without contacts) the contacts took away, in [0, 1]: 1 for a grain held still, 0
    for a free one. A grain whose free change is below round-off keeps its previous value."""
    out = np.array(previous, dtype=np.float64)
    _held_kernel(v_before, v_free, v_after, out)
    return out


@numba.njit(cache=True)
def _held_kernel(v_before, v_free, v_after, out):
    """``held_fraction`` in one pass (the sums of NumPy's row reductions, in their order)."""
    n, dim = v_before.shape
    for i in range(n):
        norm2 = along = vb2 = vf2 = 0.0
        for d in range(dim):
            f = v_free[i, d] - v_before[i, d]
            norm2 += f * f
            along += (v_after[i, d] - v_before[i, d]) * f
            vb2 += v_before[i, d] * v_before[i, d]
            vf2 += v_free[i, d] * v_free[i, d]
        scale = max(max(vb2, vf2), 1e-300)
        if norm2 > 1e-24 * scale:
            out[i] = 1.0 - min(max(along / norm2, 0.0), 1.0)


@numba.njit(cache=True)
def _response_kernel(c, powers, held, out, responding):
    """``GrainResponse.coefficient``'s c (S + (1 - S) h) and R = (1 - S)(1 - h) with S the row
    means of ``powers``, in one pass and NumPy's arithmetic (rows of fewer than 8 terms, which
    it sums in order)."""
    n, m = powers.shape
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += powers[i, j]
        S = s / m
        out[i] = c[i] * (S + (1.0 - S) * held[i])
        responding[i] = (1.0 - S) * (1.0 - held[i])
