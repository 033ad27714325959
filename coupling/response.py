"""Drag response: the coefficient of the fluid's implicit drag K (u - v_p^n) in a coupled step.

The fluid takes the grains' drag implicitly with the grains' velocities of the step's start
v_p^n, while the grains, stepped after it, respond to the drag within the step. A response is a
strategy of ``CoupledSimulation`` (its ``drag_response`` argument) with:

- ``coefficient(c, dt, mass, substeps)``: per grain, the fluid's drag coefficient (kg/s; 2D
  kg/(m s)) for the grains' coefficients ``c`` (same unit), step ``dt`` (s), masses (kg; 2D
  kg/m) and the number of grain sub-steps;
- ``observe(v_start, v_free, v_end)``: after the grain sub-steps, what the contacts did;
- ``reset(n)``, ``keep(mask)``: a new set of grains, grains removed;
- ``held``: the per-grain state it carries from step to step (checkpointed).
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
    """

    def __init__(self):
        self.held = np.ones(0)

    def reset(self, n: int) -> None:
        """n grains, each counted as held (h_p = 1)."""
        self.held = np.ones(n)

    def keep(self, keep: np.ndarray) -> None:
        self.held = self.held[keep]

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
            return c * (S + (1.0 - S) * self.held)
        out = np.empty_like(c)
        _response_kernel(c, powers, self.held, out)
        return out


class LockedResponse(GrainResponse):
    """c_p itself, as if the grains kept v_p^n through the step
    (``CouplingConfig.grain_response = false``); h_p is still tracked."""

    def coefficient(self, c, dt: float, mass, substeps: int) -> np.ndarray:
        return np.array(c, dtype=np.float64)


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
def _response_kernel(c, powers, held, out):
    """``GrainResponse.coefficient``'s c (S + (1 - S) h) with S the row means of ``powers``, in
    one pass and NumPy's arithmetic (rows of fewer than 8 terms, which it sums in order)."""
    n, m = powers.shape
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += powers[i, j]
        S = s / m
        out[i] = c[i] * (S + (1.0 - S) * held[i])
