"""Grain sub-steps of a coupled step: how many, and the velocity a grain reaches without contacts.

The grains take n sub-steps h = dt / n through one fluid step, with the fluid frozen at
(x^n, t^{n+1}). A contact list covers half the alert distance of motion per grain step, and a
grain that outruns it can cross a wall, so n must grow with the grains' speed. A sub-step rule
is a strategy of ``CoupledSimulation`` (its ``substep_rule`` argument): a callable
``rule(sim, dt, n_min, fluid_at_grains) -> (n, c)`` with n >= n_min and c the drag coefficients
c_p(u^{n+1}, v^n) if it computed them (the first sub-step reuses them), else None.
"""

import math

import numba
import numpy as np
from mpi4py import MPI

from coupling.drag import coefficient_arguments, coefficient_kernel, raise_bad_coefficient_input

#: cap on the grain sub-steps per fluid step chosen from the grain and fluid speeds
MAX_GRAIN_SUBSTEPS = 64


class SpeedSubsteps:
    """n_min or more, so that h times the speed scale stays below ``fraction`` of the grains'
    alert distance; the scale is the largest speed a grain reaches within the step without
    contacts (``contact_free_speed``; the same on every rank). At most ``max_substeps``.

    A grain with a stiff drag (K dt >> 1) reaches the fluid's velocity; a heavy one
    (K dt << 1: glass beads in gas) barely leaves its own, so the fluid speed alone would
    overstate its motion.
    """

    def __init__(self, fraction: float = 0.25, max_substeps: int = MAX_GRAIN_SUBSTEPS):
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"fraction: must be in (0, 1] (got {fraction!r})")
        if not (isinstance(max_substeps, int) and max_substeps >= 1):
            raise ValueError(f"max_substeps: must be an integer >= 1 (got {max_substeps!r})")
        self.fraction, self.max_substeps = float(fraction), max_substeps

    def __call__(self, sim, dt: float, n_min: int, fluid_at_grains):
        state = sim.state
        if state.n == 0 and not sim.distributed:
            return n_min, None
        gravity = np.asarray(sim.scene.gravity, dtype=np.float64)
        speed, c = 0.0, np.zeros(0)
        if state.n:  # (a rank without grains of its own takes part in the maximum)
            speed, c = contact_free_speed(
                state, fluid_at_grains, sim.drag_parameters, sim.grain_volume, gravity, dt
            )
        if sim.comm.size > 1:
            speed = sim.comm.allreduce(speed, op=MPI.MAX)
        needed = math.ceil(dt * speed / (self.fraction * sim.grain_solver.alert))
        return int(min(max(n_min, needed), self.max_substeps)), c


class FixedSubsteps:
    """Always the scene's ``time.grain_substeps``."""

    def __call__(self, sim, dt: float, n_min: int, fluid_at_grains):
        return n_min, None


def contact_free_speed(state, fluid_at_grains, drag_parameters, grain_volume, gravity, dt):
    """(max over the local grains of the largest speed along dv/dt = g + F/m + K (u - v) over dt
    from v^n, m/s; the drag coefficients c_p at v^n): the fluid frozen, the grain sub-steps'
    equation without contacts.

    Its solution moves along the segment from v^n towards v* = u + (g + F/m) / K, reaching
    v^n + (1 - exp(-K dt)) / K (g + F/m + K (u - v^n)) at dt, and every implicit sub-step
    v_k = (v_(k-1) + h (g + F/m + K u)) / (1 + h K) stays on that segment no further than it,
    whatever n: the speed is largest at one end.
    """
    st, at = state, fluid_at_grains
    fixed = np.zeros(0, dtype=bool) if st.fixed is None else st.fixed
    law, voidage, props = coefficient_arguments(drag_parameters)
    d = 2.0 * st.r
    c = np.empty(st.n)
    bad, speed = _free_speed_kernel(
        law, voidage, d, at.a, at.phi, props, st.v, st.m, grain_volume, at.grad_p, at.found,
        gravity, c, at.u, fixed, dt,
    )  # fmt: skip
    if bad:
        raise_bad_coefficient_input(d)
    return speed, c


def free_velocity(state, drag_parameters, gravity, h, force, coefficient, fluid_at_grains, v):
    """(c_p, c_p / m_p, the velocity a grain of velocity v reaches in a sub-step h (s) without
    contacts, m/s) under ``force`` (N) and gravity; c_p at the grains' velocities
    ``state.v`` when ``coefficient`` is None."""
    st, at = state, fluid_at_grains
    fixed = np.zeros(0, dtype=bool) if st.fixed is None else st.fixed
    v_free = np.empty_like(st.v)
    rate = np.empty(st.n)
    law, voidage, props = coefficient_arguments(drag_parameters)
    d = 2.0 * st.r
    given = coefficient is not None
    c = coefficient if given else np.empty(st.n)
    bad = _sub_step_kernel(
        law, voidage, d, at.u, at.a, at.phi, at.found, props, not given, v, h, force, st.m,
        gravity, fixed, st.v, c, rate, v_free,
    )  # fmt: skip
    if bad:
        raise_bad_coefficient_input(d)
    return c, rate, v_free


@numba.njit(cache=True)
def _contact_free_speed_kernel(v, m, volume, grad_p, found, gravity, coefficient, u, fixed, dt):
    """``contact_free_speed`` per grain, m/s: the larger of max |v^n| and
    max |v^n + (1 - exp(-K dt)) / K (F/m + K (u - v^n))| (K = c_p / m_p; the reach -> dt as
    K dt -> 0; F = -V_p G + m_p g, G zero outside; fixed grains keep v^n)."""
    n, dim = v.shape
    best = 0.0
    for i in range(n):
        rate = coefficient[i] / m[i]
        kdt = rate * dt
        reach = -np.expm1(-kdt) / rate if kdt > 1e-12 else dt
        s_start = 0.0
        s_end = 0.0
        for d in range(dim):
            force = -volume[i] * grad_p[i, d] if found[i] else 0.0
            force += m[i] * gravity[d]
            end = v[i, d] + reach * (force / m[i] + rate * (u[i, d] - v[i, d]))
            if fixed.shape[0] and fixed[i]:
                end = v[i, d]
            s_start += v[i, d] * v[i, d]
            s_end += end * end
        best = max(best, max(s_start, s_end))
    return np.sqrt(best)


@numba.njit(cache=True)
def _free_velocity_kernel(v, h, force, m, gravity, coefficient, rate, u, fixed, v_fixed, out):
    """``coupling.drag.implicit_velocity`` under force + m g, in one pass and the same
    arithmetic: (v + h ((F + m g) / m + K u)) / (1 + h K) with K = c / m (into ``rate``);
    fixed grains take ``v_fixed``."""
    n, dim = v.shape
    for i in range(n):
        rate[i] = coefficient[i] / m[i]
    for i in range(n):
        if fixed.shape[0] and fixed[i]:
            for d in range(dim):
                out[i, d] = v_fixed[i, d]
            continue
        for d in range(dim):
            f = force[i, d] + m[i] * gravity[d]
            out[i, d] = (v[i, d] + h * (f / m[i] + rate[i] * u[i, d])) / (1.0 + h * rate[i])


@numba.njit(cache=True)
def _sub_step_kernel(
    law, voidage, d, u, a, phi, found, props, with_coefficient, v, h, force, m, gravity, fixed,
    v_grains, c, rate, out,
):  # fmt: skip
    """``free_velocity``: c_p at the grains' velocities ``v_grains`` (if
    ``with_coefficient``; ``drag.coefficient_kernel``), then ``_free_velocity_kernel`` from
    ``v``. Returns ``coefficient_kernel``'s flag (0 without it)."""
    bad = 0
    if with_coefficient:
        bad = coefficient_kernel(law, voidage, d, u, v_grains, a, phi, found, props, c)
    _free_velocity_kernel(v, h, force, m, gravity, c, rate, u, fixed, v_grains, out)
    return bad


@numba.njit(cache=True)
def _free_speed_kernel(
    law, voidage, d, a, phi, props, v, m, volume, grad_p, found, gravity, c, u, fixed, dt
):  # fmt: skip
    """c_p at v (``drag.coefficient_kernel``, into ``c``), then
    ``_contact_free_speed_kernel``: (its flag, the speed)."""
    bad = coefficient_kernel(law, voidage, d, u, v, a, phi, found, props, c)
    return bad, _contact_free_speed_kernel(v, m, volume, grad_p, found, gravity, c, u, fixed, dt)
