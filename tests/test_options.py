"""Options set to their non-default values (issue #17, point 8): each keeps what it must keep and
changes what it is documented to change.

Fluid: ``hydrostatic_split = False`` (rest and pressure of one fluid unchanged; a stratified pair
of fluids is no longer an exact rest state), ``reuse_factorisation`` (the same solution with one
Jacobian a step), ``cellwise = False`` (quadrature-point tau: close to the cell averages, not
equal), ``tau_dt_floor`` (tau with max(dt, floor)), ``consistent_coupling = False`` (a = 1 is no
longer preserved). Coupling: ``remove_outside = False`` (a grain leaving through an outlet raises
``GrainsLeftMesh``).

Small serial problems: a 10 x 10 lid-driven box of water|air with a smooth interface (the lid's
speed vanishes at the corners, so that no wall facet carries a flux) and a 10 x 10 box at rest.
"""

import dolfinx
import numpy as np
import pytest
from mpi4py import MPI

import meshes
from coupling.coupled import CoupledSimulation, CouplingConfig
from coupling.events import GrainsLeftMesh, failures
from coupling.scene import Scene, TimeConfig
from fluid import BoundaryCondition, FluidConfig, FluidSolver, Phase, SolverConfig, Stabilisation
from grains.config import GrainsConfig, Material
from grains.state import GrainState
from meshes.domain import tag_boundaries

WATER = Phase("water", 1000.0, 1e-3)
AIR = Phase("air", 1.2, 1.8e-5)
L = 0.02  # m, the lid-driven box
LID = "0.01*(x*(0.02 - x)/1e-4)**2"  # m/s: 0.01 at the middle, 0 at the corners
INTERFACE = "0.5*(1 - tanh((y - 0.01)/0.002))"  # water below y = 0.01, air above


def _lid_box(n=10):
    mesh = dolfinx.mesh.create_rectangle(MPI.COMM_WORLD, [[0, 0], [L, L]], [n, n])
    return tag_boundaries(
        mesh, {"top": lambda x: np.isclose(x[1], L), "walls": lambda x: ~np.isclose(x[1], L)}
    )


def _lid_driven(initial=INTERFACE, stabilisation=None, solver=None):
    """The water|air box driven by the lid (two fluids)."""
    config = FluidConfig(
        phases=(WATER, AIR),
        initial_concentration=initial,
        boundaries={
            "walls": BoundaryCondition("no_slip"),
            "top": BoundaryCondition("velocity", velocity=(LID, "0")),
        },
        stabilisation=stabilisation or Stabilisation(),
        solver=solver or SolverConfig(),
    )
    return FluidSolver(_lid_box(), config)


def _run(fluid, steps=6, dt=2e-3):
    stats = [fluid.step(dt) for _ in range(steps)]
    assert all(s.reason > 0 for s in stats)
    return stats


def _rel(a, b):
    """max |a - b| / max |b|."""
    return float(np.abs(a - b).max() / np.abs(b).max())


def _rest_box(phases, split, n=10, side=0.1):
    """A closed box at rest: water, or water under air (interface at mid-height, 5 mm wide)."""
    mesh = dolfinx.mesh.create_rectangle(MPI.COMM_WORLD, [[0, 0], [side, side]], [n, n])
    domain = tag_boundaries(mesh, {"walls": lambda x: np.full(x.shape[1], True)})
    config = FluidConfig(
        phases=phases,
        initial_concentration="0.5*(1 - tanh((y - 0.05)/0.005))",
        boundaries={"walls": BoundaryCondition("no_slip")},
        hydrostatic_split=split,
    )
    fluid = FluidSolver(domain, config)
    _run(fluid, steps=20, dt=1e-3)
    return fluid


# --------------------------------------------------------------------- FluidConfig


def test_without_the_hydrostatic_split_one_fluid_keeps_its_rest_and_pressure():
    """One fluid: rho g is the gradient of a P1 pressure, so the split changes nothing."""
    split = _rest_box((WATER,), True)
    plain = _rest_box((WATER,), False)
    assert plain.hydrostatic is None and split.hydrostatic is not None
    assert plain.max_speed() < 1e-12  # measured 7.8e-17 m/s
    assert _rel(plain.p.x.array, split.p.x.array) < 1e-11  # measured 6.0e-14
    y = plain.p.function_space.tabulate_dof_coordinates()[:, 1]
    exact = WATER.density * 9.81 * (plain.pressure_reference_point[1] - y)
    assert _rel(plain.p.x.array, exact) < 1e-11  # measured 4.8e-15


def test_without_the_hydrostatic_split_a_stratified_pair_is_no_exact_rest():
    """Water under air: only the P2 split balances rho(a) g in the interface cells; without it
    PSPG drives currents (fluid/hydrostatic.py), while the pressure stays nearly hydrostatic."""
    air = Phase("air", 1.0, 1.8e-5)
    split = _rest_box((WATER, air), True)
    plain = _rest_box((WATER, air), False)
    assert split.max_speed() < 1e-10  # measured 0
    assert plain.max_speed() > 3e-4  # measured 3.1e-3 m/s after 20 steps of 1 ms
    assert _rel(plain.p.x.array, split.p.x.array) < 0.05  # measured 1.5e-2


def _count_jacobians(fluid):
    """Wrap the SNES Jacobian callback; returns a list whose first item counts assemblies."""
    J, P, (assemble, args, kwargs) = fluid.snes.getJacobian()
    count = [0]

    def counted(*a, **k):
        count[0] += 1
        return assemble(*a, **k)

    fluid.snes.setJacobian(counted, J, P)
    return count


def _jacobians_per_step(fluid, steps=6, dt=2e-3):
    count = _count_jacobians(fluid)
    out = []
    for _ in range(steps):
        before = count[0]
        stats = fluid.step(dt)
        assert stats.reason > 0
        out.append((stats.newton_its, count[0] - before))
    return out


def test_reused_factorisation_gives_the_same_solution_with_one_jacobian_a_step():
    """Chord iterations (``reuse_factorisation``): one Jacobian per Newton solve, more
    iterations, the same converged state."""
    newton, chord = _lid_driven(), _lid_driven(solver=SolverConfig(reuse_factorisation=True))
    full = _jacobians_per_step(newton)
    lagged = _jacobians_per_step(chord)
    # measured (iterations, Jacobians) per step; the first step holds the start-up prediction
    # (two Newton solves): Newton [(4, 4), (2, 2), (2, 2), ...], chord [(6, 2), (3, 1), (2, 1), ...]
    assert all(its == jacobians for its, jacobians in full)
    assert lagged[0][1] == 2 and all(jacobians == 1 for _, jacobians in lagged[1:])
    assert sum(its for its, _ in lagged) > sum(its for its, _ in full)  # measured 17 > 14
    for mine, reference in ((chord.v, newton.v), (chord.p, newton.p), (chord.a, newton.a)):
        assert _rel(mine.x.array, reference.x.array) < 1e-8  # measured v 1.5e-9, p 9e-14, a 2.6e-13


def test_quadrature_point_tau_is_close_to_the_cell_averages_and_not_equal():
    """``cellwise = False``: the lagged parameters at every quadrature point (no DG0 field);
    on this smooth flow the solution moves by a small, measurable amount."""
    cells = _lid_driven()
    points = _lid_driven(stabilisation=Stabilisation(cellwise=False))
    assert points.cellwise is None and cells.cellwise is not None
    _run(cells)
    stats = _run(points)
    assert all(s.newton_its <= 3 for s in stats)  # measured 2 a step: Newton stays quadratic
    dv = _rel(points.v.x.array, cells.v.x.array)
    da = _rel(points.a.x.array, cells.a.x.array)
    assert 1e-6 < dv < 1e-3  # measured 6.0e-5
    assert 1e-8 < da < 1e-4  # measured 1.0e-6


def _tau_columns(stabilisation, dt):
    """tau_ps and tau_a per cell (s) of the lid-driven box with a = 1 at rest, at step ``dt``."""
    fluid = _lid_driven(initial="1", stabilisation=stabilisation)
    fluid.dt.value = dt
    fluid.cellwise.update()
    return fluid.cellwise.column("tau_ps").copy(), fluid.cellwise.column("tau_a").copy()


def test_the_tau_dt_floor_replaces_dt_inside_tau():
    """tau_p = tau_s and tau_a take max(dt, floor) in place of dt; the flow changes, stays
    bounded and converges; a floor below dt changes nothing."""
    dt, floor = 1e-3, 0.02
    tau_ps, tau_a = _tau_columns(Stabilisation(), dt)
    floored_ps, floored_a = _tau_columns(Stabilisation(tau_dt_floor=floor), dt)
    # at rest with beta = 0: tau_a = dt_tau / 2 and tau_ps^-2 = (2/dt_tau)^2 + (4 nu/h^2)^2
    # (relative errors measured 2e-16 for tau_a, 6e-16 for the shift of tau_ps^-2)
    assert np.allclose(tau_a, dt / 2, rtol=1e-12) and np.allclose(floored_a, floor / 2, rtol=1e-12)
    shift = floored_ps**-2 - tau_ps**-2
    assert np.allclose(shift, (2 / floor) ** 2 - (2 / dt) ** 2, rtol=1e-9)
    low_ps, low_a = _tau_columns(Stabilisation(tau_dt_floor=0.5 * dt), dt)
    assert np.array_equal(low_ps, tau_ps) and np.array_equal(low_a, tau_a)  # measured equal

    reference = _lid_driven()
    floored = _lid_driven(stabilisation=Stabilisation(tau_dt_floor=floor))
    below = _lid_driven(stabilisation=Stabilisation(tau_dt_floor=1e-3))  # dt = 2e-3
    for fluid in (reference, floored, below):
        _run(fluid)
    assert _rel(floored.v.x.array, reference.v.x.array) > 1e-2  # measured 9.3e-2
    assert _rel(below.v.x.array, reference.v.x.array) < 1e-12  # measured 0
    assert floored.max_speed() <= 0.01 * (1 + 1e-9)  # the lid's speed; measured 0.01
    lo, hi = floored.concentration_range()
    assert -1e-3 < lo and hi < 1 + 1e-3  # measured [4.5e-5, 0.99995]


def test_without_consistent_coupling_a_uniform_concentration_is_not_preserved():
    """The PSPG flux in the concentration equation (and the concentration SUPG in the mass
    equation) keep a = 1 an exact solution; without them a drifts, while the closed box still
    conserves the integral of a phi (b = 1 removes every stabilisation term)."""
    consistent = _lid_driven(initial="1")
    plain = _lid_driven(initial="1", stabilisation=Stabilisation(consistent_coupling=False))
    gas0 = consistent.integral_aphi()
    _run(consistent)
    _run(plain)
    assert np.abs(consistent.a.x.array - 1).max() < 1e-12  # measured 1.1e-16
    lo, hi = plain.concentration_range()
    assert lo < 1 - 5e-3 and hi > 1 + 2e-3  # measured [0.9842, 1.0080]: a leaves [0, 1]
    for fluid in (consistent, plain):  # measured 0 and 3.0e-15 relative
        assert abs(fluid.integral_aphi() - gas0) < 1e-12 * gas0


# --------------------------------------------------------------------- CouplingConfig


def _leaving_grain(remove_outside):
    """A grain falling at 0.1 m/s 0.12 mm above an outlet floor (out within two steps of 1 ms)
    and one in the middle of a 2 cm box of water."""
    walls = {name: BoundaryCondition("no_slip") for name in ("top", "left", "right")}
    scene = Scene(
        name="leaving",
        dim=2,
        mesh=meshes.MeshSpec(dim=2, size=(L, L), cell_size=2.5e-3),
        fluid=FluidConfig(
            phases=(WATER,), boundaries={**walls, "bottom": BoundaryCondition("outlet")}
        ),
        grains=GrainsConfig(materials=(Material(density=2500.0),)),
        coupling=CouplingConfig(remove_outside=remove_outside),
        time=TimeConfig(dt=1e-3, t_end=1.0),
    )
    r = 2e-4
    state = GrainState.from_radii(np.array([[0.3 * L, 0.6 * r], [0.7 * L, 0.5 * L]]), r, 2500.0)
    state.v[0, 1] = -0.1
    return CoupledSimulation(scene, grains=state).initialise()


def test_grains_leaving_the_mesh_raise_when_they_may_not_be_removed():
    """``remove_outside = False``: the step after which a grain is in no cell raises
    ``GrainsLeftMesh`` (a failure the run's policy acts on) and removes nothing; the default
    removes and counts it."""
    removing = _leaving_grain(True)
    for _ in range(2):
        removing.step()
    assert removing.removed_total == 1 and removing.state.n == 1

    strict = _leaving_grain(False)
    strict.step()  # still inside (y = 2e-5 m, measured)
    assert strict.state.n == 2 and strict.removed_total == 0
    with pytest.raises(GrainsLeftMesh, match=r"1 grain\(s\) outside the mesh") as caught:
        strict.step()  # y = -6.6e-5 m: below the outlet (measured)
    assert isinstance(caught.value, failures())
    assert strict.removed_total == 0 and strict.state.n == 2
    assert strict.state.x[0, 1] < 0 and strict.state.x[1, 1] > 0
