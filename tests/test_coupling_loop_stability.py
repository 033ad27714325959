"""The coupled loop at the extremes, at one fluid time step (1 ms): every case stays bounded or is
refused up front with a message naming the field.

Bounded means: no NaN anywhere, and no grain faster than the physical bound
1.5 (v_t + max_p |u(x_p)|), v_t the drag law's terminal velocity of an isolated grain and u the
interstitial fluid velocity at the grains (a grain relaxes towards the fluid's velocity plus its
slip; 50 % margin for transients and contacts), checked at every step.
"""

import numpy as np
import pytest
from mpi4py import MPI

import meshes
from coupling.closed_forms import terminal_velocity
from coupling.coupled import CoupledSimulation, CouplingConfig
from coupling.scene import Scene, TimeConfig
from coupling.scenes import air_injection
from fluid import BoundaryCondition, FluidConfig, Phase, inlet
from grains.config import GrainsConfig, Material
from grains.state import GrainState

WATER = Phase("water", 1000.0, 1e-3)
AIR = Phase("air", 1.2, 1.8e-5)
DT = 1e-3


def _scene(phase, rho_p, *, size, cell, inlets=(), boundaries=None, coupling=None):
    bcs = boundaries or {name: BoundaryCondition("no_slip") for name in meshes.SIDE_NAMES[2]}
    return Scene(
        name="extreme",
        dim=2,
        mesh=meshes.MeshSpec(dim=2, size=size, cell_size=cell, inlets=inlets),
        fluid=FluidConfig(phases=(phase,), boundaries=bcs),
        grains=GrainsConfig(materials=(Material(density=rho_p),)),
        coupling=coupling or CouplingConfig(),
        time=TimeConfig(dt=DT, t_end=1.0),
    )


def _run_bounded(scene, state, steps, phase, rho_p):
    sim = CoupledSimulation(scene, MPI.COMM_WORLD, grains=state).initialise()
    d = 2 * float(state.r.max())
    v_t = terminal_velocity("di_felice", 2, d, rho_p, phase.density, phase.viscosity)
    worst = 0.0
    for _ in range(steps):
        sim.step()
        u = np.abs(sim.fluid_at_grains.u).max()
        speed = np.sqrt(np.sum(sim.state.v**2, axis=1)).max()
        assert np.all(np.isfinite(sim.state.x)) and np.all(np.isfinite(sim.fluid.v.x.array))
        bound = 1.5 * (v_t + u)
        worst = max(worst, speed / bound)
        assert speed <= bound, f"grain speed {speed:.3g} m/s above the bound {bound:.3g} m/s"
    return sim, worst


def _cloud(n, r, lo, hi, rho_p, seed=1):
    rng = np.random.default_rng(seed)
    grid = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n)), -1)
    x = grid.reshape(-1, 2) + rng.uniform(-0.1, 0.1, (n * n, 2)) * r
    return GrainState.from_radii(x, r, rho_p)


@pytest.mark.parametrize(
    "phase, rho_p", [(WATER, 1050.0), (WATER, 2500.0), (AIR, 12000.0)], ids=["1.05", "2.5", "1e4"]
)
def test_density_ratio(phase, rho_p):
    L = 0.01
    scene = _scene(phase, rho_p, size=(L, L), cell=2.5e-3)
    state = _cloud(3, 5e-5, (0.3 * L, 0.5 * L), (0.7 * L, 0.8 * L), rho_p)
    _run_bounded(scene, state, 40, phase, rho_p)


@pytest.mark.parametrize("r", [25e-6, 5e-4, 5e-3], ids=["25um", "0.5mm", "5mm"])
def test_grain_radius(r):
    cell = max(2.5e-3, 4 * r)
    L = 4 * cell
    scene = _scene(WATER, 2500.0, size=(L, L), cell=cell)
    state = _cloud(2, r, (0.35 * L, 0.6 * L), (0.65 * L, 0.8 * L), 2500.0)
    _run_bounded(scene, state, 40, WATER, 2500.0)


def _packing(L, r, rows, hexagonal=False):
    """Touching disks on the floor: a square lattice (solid fraction pi/4 = 0.785 in 2D) or a
    hexagonal one (0.907, the densest)."""
    n = int(L / (2 * r)) - (1 if hexagonal else 0)
    pitch = np.sqrt(3) * r if hexagonal else 2 * r
    X, Y = np.meshgrid(r + 2 * r * np.arange(n), r + pitch * np.arange(rows))
    if hexagonal:
        X[1::2] += r
    return GrainState.from_radii(np.c_[X.ravel(), Y.ravel()], r, 2500.0)


@pytest.mark.parametrize("hexagonal", [False, True], ids=["square-0.785", "hexagonal-0.907"])
def test_deposited_packing_is_bounded(hexagonal):
    L, r = 0.01, 2.5e-4
    scene = _scene(WATER, 2500.0, size=(L, L), cell=2.5e-3)
    sim, _ = _run_bounded(scene, _packing(L, r, 8, hexagonal), 30, WATER, 2500.0)
    assert sim.fluid.phi.x.array.min() >= scene.coupling.porosity_floor


def test_grain_resting_on_the_inlet():
    L, width, r = 0.01, 2e-3, 1e-4
    bcs = {name: BoundaryCondition("no_slip") for name in ("bottom", "left", "right")}
    bcs["top"] = BoundaryCondition("outlet")
    flow = 2e-3 * width  # m^2/s per unit depth: 2 mm/s through the inlet
    bcs["inlet"] = inlet(flow)
    scene = _scene(
        WATER, 2500.0, size=(L, L), cell=2.5e-3, inlets=(meshes.InletSpec(width=width),),
        boundaries=bcs,
    )  # fmt: skip
    state = GrainState.from_radii(np.array([[0.5 * L + 1e-5, r]]), r, 2500.0)
    _run_bounded(scene, state, 40, WATER, 2500.0)


def test_explicit_drag_in_a_dense_bed_is_refused():
    L, r = 0.01, 2.5e-4
    scene = _scene(
        WATER, 2500.0, size=(L, L), cell=2.5e-3, coupling=CouplingConfig(implicit_drag=False)
    )
    with pytest.raises(ValueError, match="^coupling.implicit_drag:"):
        CoupledSimulation(scene, grains=_packing(L, r, 4)).initialise()


def test_grains_larger_than_the_cells_are_refused():
    scene = _scene(WATER, 2500.0, size=(0.01, 0.01), cell=2.5e-3)
    state = GrainState.from_radii(np.array([[0.005, 0.005]]), 3e-3, 2500.0)
    with pytest.raises(ValueError, match="^grains: a grain diameter"):
        CoupledSimulation(scene, grains=state).initialise()


@pytest.mark.parametrize(
    "coupling",
    [(), ("coupling.exact_exchange=true", "coupling.debt_delivery=0.2")],
    ids=["dropped-difference", "exact-exchange"],
)
def test_dense_bed_at_rest_stays_at_rest(coupling):
    """The air-injection demo's quick bed (360 polystyrene grains of radius 1.5e-4 m +-10 % in
    ethanol, porosity down to 0.16, Hele-Shaw gap 2 mm) with no inflow, 100 steps of 1 ms: no
    grain and no fluid faster than the terminal velocity v_t of the smallest isolated grain at
    any step (the bed only settles), and below v_t / 100 at the end. Without the porosity
    relaxation (omega = 1) the odd-even counter-flow mode grows ~2-3x per step from step ~40
    and the grains reach 0.5 m/s (v_t = 7.9e-3 m/s); with the exact exchange delivered in full
    (theta = 1) the carried drag difference grows ~3x per step and they reach m/s in ~6 steps.
    The exchange stays balanced to round-off."""
    from coupling.cli import make_scene

    sets = ("case.preset=fine", "case.flow_rate=1e-9", "time.t_end=0.1", *coupling)
    scene = make_scene(air_injection.Case, air_injection.build_scene, quick=True, sets=sets)
    case = scene.case
    ethanol = scene.fluid.phases[0]
    r_min = scene.grains.generation.radius_min
    v_t = terminal_velocity("di_felice", 2, 2 * r_min, case.grain_density, ethanol.density,
                            ethanol.viscosity)  # fmt: skip
    sim = CoupledSimulation(scene, MPI.COMM_WORLD).initialise()
    assert scene.time.steps == 100 and sim.fluid.phi.x.array.min() < 0.3
    worst = 0.0
    for _ in range(scene.time.steps):
        sim.step()
        speed = max(float(np.sqrt(np.sum(sim.state.v**2, axis=1)).max()), sim.fluid.max_speed())
        worst = max(worst, speed)
        assert speed < v_t, f"speed {speed:.3g} m/s above v_t = {v_t:.3g} m/s"
    assert speed < 0.01 * v_t, f"final speed {speed:.3g} m/s, worst {worst:.3g} m/s"
    assert sim.ledger.defect(sim.debt.sum(axis=0)) < 1e-12
