"""One grain settling at its terminal velocity, and a fixed packed bed against Ergun.

A grain's terminal velocity v_t solves c(v_t) v_t = (rho_p - rho_f) V_p g with the drag law's own
c (``coupling.closed_forms.terminal_velocity``; buoyancy is the -V_p grad p of the fluid at rest).

How much the fluid's response to the grain's own reaction perturbs the result (two-way
coupling against one-way, measured with the meshes below on the 2-core machine):
- 3D, d/h = 0.04 (d = 100 um, cells 2.5 mm), water, Re 0.7: +1.4e-5 (relative) after 0.06 s and
  +0.44 % after 3 s (the regularised Stokeslet u ~ F / (8 pi mu h) builds up over the viscous
  time h^2 / nu of a cell; ``test_3d_grain_terminal_velocity_after_the_fluid_has_responded``).
- 2D, a disk per unit depth: the reaction is a line force whose drag does not shrink with d,
  and the fluid is dragged along by O(1): +3.8 % after 0.12 s and +16 % after 1 s at Re 0.8
  (d = 100 um, cells 2.5 mm), +12 % in air, -0.6 % at Re 150 (its wake). So in 2D the test checks
  the *slip* u(x_p) - v_p (the quantity the law is written in) with two-way coupling, and the
  velocity in the box's frame with one-way coupling (``coupling.two_way = false``: the fluid sees
  phi = 1 and no grain force).
- A grain also lowers the porosity of its own cell, and Di Felice's phi^(-chi) then raises its
  drag: with d = 1 mm in 5 mm cells (V_p / V_n = 3 %) the slip came out 2.5 % low at Re 150, so
  that case uses 1 cm cells (0.8 %).
"""

import pytest
from mpi4py import MPI

from coupling.closed_forms import ergun_pressure_gradient, reynolds, terminal_velocity
from coupling.reference_scenes import AIR, ETHANOL, GLASS, WATER, packed_bed, settle


def _settle(*args, **kwargs):
    """(mean, spread) of the velocity and of the slip, with the grain kept off the floor."""
    run = settle(*args, **kwargs)
    assert run.height > 0.1 * kwargs["height"], "the grain reached the floor: box too short"
    return (run.velocity, run.velocity_spread), (run.slip, run.slip_spread)


# dim, phase, d (m), box width, height, cell (m), dt (s), steps
CASES = {
    "2d-water-Re0.008": (2, WATER, 2e-5, 0.01, 0.01, 2.5e-3, 1e-3, 30),
    "2d-water-Re0.8": (2, WATER, 1e-4, 0.01, 0.02, 2.5e-3, 2e-3, 60),
    "2d-water-Re150": (2, WATER, 1e-3, 0.04, 0.1, 1e-2, 1e-3, 300),
    "2d-ethanol-Re9": (2, ETHANOL, 3e-4, 0.01, 0.04, 2.5e-3, 1e-3, 120),
    "2d-air-Re0.6": (2, AIR, 5e-5, 0.01, 0.06, 2.5e-3, 1e-3, 150),
    "3d-water-Re0.7": (3, WATER, 1e-4, 0.01, 0.01, 2.5e-3, 1e-3, 60),
    "3d-ethanol-Re0.4": (3, ETHANOL, 1e-4, 0.01, 0.01, 2.5e-3, 1e-3, 60),
    "3d-air-Re0.1": (3, AIR, 3e-5, 0.01, 0.01, 2.5e-3, 1e-3, 60),
}
SLOW = {"2d-water-Re150", "2d-air-Re0.6", "3d-ethanol-Re0.4", "3d-air-Re0.1"}


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in CASES]
)
def test_one_grain_reaches_the_drag_law_terminal_velocity(name):
    dim, phase, d, width, height, cell, dt, steps = CASES[name]
    v_t = terminal_velocity("di_felice", dim, d, GLASS, phase.density, phase.viscosity)
    re = reynolds(phase.density, d, v_t, phase.viscosity)
    box = dict(width=width, height=height, cell=cell, dt=dt, steps=steps)
    (v, v_spread), (slip, slip_spread) = _settle(dim, phase, d, **box)
    if MPI.COMM_WORLD.rank == 0:
        print(
            f"\n{name}: Re {re:.3g}, v_t {v_t:.4g} m/s, two-way: v {v / v_t - 1:+.2e} "
            f"(spread {v_spread:.1e}), slip {slip / v_t - 1:+.2e} (spread {slip_spread:.1e})"
        )
    if dim == 3:
        assert v_spread < 0.01
        assert v == pytest.approx(v_t, rel=0.02)
    else:
        # the slip wobbles as the grain crosses cells of the flow it drags along (the
        # spread of the 2D slip was 3.2 % in air, where that flow is 12 % of v_t)
        assert slip_spread < 0.05
        assert slip == pytest.approx(v_t, rel=0.02)
        (one_way, spread), _ = _settle(dim, phase, d, two_way=False, **box)
        if MPI.COMM_WORLD.rank == 0:
            print(f"{name}: one-way: v {one_way / v_t - 1:+.2e}")
        assert spread < 0.01
        assert one_way == pytest.approx(v_t, rel=0.02)


@pytest.mark.slow
def test_3d_grain_terminal_velocity_after_the_fluid_has_responded():
    """3 s, several viscous times of a cell: the two-way perturbation at steady state."""
    v_t = terminal_velocity("di_felice", 3, 1e-4, GLASS, WATER.density, WATER.viscosity)
    (v, _), _ = _settle(3, WATER, 1e-4, width=0.01, height=0.04, cell=2.5e-3, dt=5e-3, steps=600)
    assert v == pytest.approx(v_t, rel=0.02)


@pytest.mark.mpi
def test_packed_bed_pressure_drop_follows_ergun():
    bed = packed_bed("ergun")
    grad, eps = bed.gradient, bed.porosity
    ergun = ergun_pressure_gradient(1e-3, eps, 5e-4, WATER.density, WATER.viscosity)
    di_felice = packed_bed("di_felice").gradient
    if MPI.COMM_WORLD.rank == 0:
        print(
            f"\npacked bed eps {eps:.3f}: Ergun {ergun:.1f} Pa/m; ergun law {grad:.1f} "
            f"({grad / ergun - 1:+.2%}); di_felice law {di_felice:.1f} "
            f"({di_felice / ergun - 1:+.2%})"
        )
    assert grad == pytest.approx(ergun, rel=0.05)
    assert 0 < di_felice < grad  # reported; Di Felice is not a packed-bed law
