"""The coupled time loop: a bed at rest stays at rest; the grain-fluid exchange conserves momentum;
the fluid-only and grains-only paths; grains leaving through an open boundary are removed."""

import numpy as np
import pytest
from mpi4py import MPI

import meshes
from coupling.coupled import CoupledSimulation, CouplingConfig
from coupling.scene import Scene, TimeConfig
from fluid import BoundaryCondition, FluidConfig, Phase
from grains.config import GrainsConfig, Material
from grains.state import GrainState

WATER = Phase("water", 1000.0, 1e-3)
L = 0.02  # m
WALLS = ("bottom", "top", "left", "right")


def _scene(*, coupling=None, pressure="implicit", boundaries=None, grains=True, dt=1e-3):
    coupling = coupling or CouplingConfig()
    bcs = boundaries or {name: BoundaryCondition("no_slip") for name in WALLS}
    fluid = FluidConfig(phases=(WATER,), boundaries=bcs, grain_pressure_force=pressure)
    return Scene(
        name="loop",
        dim=2,
        mesh=meshes.MeshSpec(dim=2, size=(L, L), cell_size=2.5e-3),
        fluid=fluid,
        grains=GrainsConfig(materials=(Material(density=2500.0),)) if grains else None,
        coupling=coupling if grains else None,
        time=TimeConfig(dt=dt, t_end=1.0),
    )


def _row_on_floor(n=9, r=2e-4):
    x = np.c_[np.linspace(0.1 * L, 0.9 * L, n), np.full(n, r)]
    return GrainState.from_radii(x, r, 2500.0)


def _suspension(n=24, r=1.5e-4, seed=3):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.15 * L, 0.85 * L, (n, 2))
    return GrainState.from_radii(x, r, 2500.0)


@pytest.mark.mpi
@pytest.mark.parametrize("undisturbed", [False, True])
def test_hydrostatic_bed_stays_at_rest(undisturbed):
    scene = _scene(coupling=CouplingConfig(undisturbed_velocity=undisturbed))
    sim = CoupledSimulation(scene, MPI.COMM_WORLD, grains=_row_on_floor()).initialise()
    x0 = sim.state.x.copy()
    for _ in range(200):
        sim.step()
    fluid_speed = sim.fluid.max_speed()
    grain_speed = float(np.abs(sim.state.v).max())
    moved = float(np.abs(sim.state.x - x0).max())
    if MPI.COMM_WORLD.rank == 0:
        print(
            f"\nbed at rest: fluid {fluid_speed:.2e} m/s, grains {grain_speed:.2e} m/s, "
            f"moved {moved:.2e} m"
        )
    assert fluid_speed < 1e-10
    assert grain_speed < 1e-12
    assert moved < 1e-14


@pytest.mark.mpi
@pytest.mark.parametrize(
    "implicit_drag, pressure, substeps, undisturbed",
    [
        (True, "implicit", 1, False),
        (True, "load", 3, False),
        (False, "implicit", 2, False),
        (True, "implicit", 2, True),
        (False, "load", 1, True),
    ],
)
def test_momentum_exchange_balances_every_step(implicit_drag, pressure, substeps, undisturbed):
    coupling = CouplingConfig(implicit_drag=implicit_drag, undisturbed_velocity=undisturbed)
    scene = _scene(coupling=coupling, pressure=pressure)
    scene = scene.replace(time=TimeConfig(dt=1e-3, t_end=1.0, grain_substeps=substeps))
    sim = CoupledSimulation(scene, MPI.COMM_WORLD, grains=_suspension()).initialise()
    worst = 0.0
    for _ in range(30):
        stats = sim.step()
        worst = max(worst, sim.ledger.defect(stats.debt))
    exchanged = np.linalg.norm(sim.ledger.grains)
    assert sim.fluid.max_speed() > 1e-6  # the grains did stir the fluid
    assert exchanged > 0
    assert worst < 1e-12, f"momentum defect {worst:.3e}"
    if undisturbed:  # the grains did take a shifted fluid velocity
        assert np.abs(sim.self_disturbance.shift).max() > 1e-3 * sim.fluid.max_speed()


def test_fluid_only_and_grains_only_paths():
    fluid_only = CoupledSimulation(_scene(grains=False)).initialise()
    assert fluid_only.locator is None and fluid_only.state is None
    fluid_only.step()
    assert fluid_only.fluid.max_speed() < 1e-10
    dry = Scene(
        name="dry",
        dim=2,
        grains=GrainsConfig(materials=(Material(density=2500.0),)),
        time=TimeConfig(dt=1e-3, t_end=1.0, grain_substeps=2),
    )
    state = GrainState.from_radii(np.array([[0.0, 0.0]]), 1e-3, 2500.0)
    sim = CoupledSimulation(dry, grains=state).initialise()
    assert sim.domain is None and sim.fluid is None
    for _ in range(10):
        sim.step()
    assert sim.state.v[0, 1] == pytest.approx(-9.81 * 0.01, rel=1e-12)  # free fall


@pytest.mark.parametrize("undisturbed", [False, True])
def test_grains_leaving_through_an_outlet_are_removed(undisturbed):
    bcs = {name: BoundaryCondition("no_slip") for name in WALLS}
    bcs["bottom"] = BoundaryCondition("outlet")
    scene = _scene(boundaries=bcs, coupling=CouplingConfig(undisturbed_velocity=undisturbed))
    r = 2e-4
    x = np.array([[0.3 * L, 0.6 * r], [0.7 * L, 0.5 * L]])
    state = GrainState.from_radii(x, r, 2500.0)
    state.v[0, 1] = -0.1  # leaves through the open bottom within a step or two
    sim = CoupledSimulation(scene, grains=state).initialise()
    for _ in range(5):
        sim.step()
    assert sim.removed_total == 1
    assert sim.state.n == 1
    assert sim.state.x[0, 0] == pytest.approx(0.7 * L, rel=1e-3)  # the other one
    assert sim.ledger.defect(sim.debt.sum(axis=0)) < 1e-12


def test_coupling_config_rejects_bad_values():
    with pytest.raises(ValueError, match="^drag_law:"):
        CouplingConfig(drag_law="nope")
    with pytest.raises(ValueError, match="^porosity_floor:"):
        CouplingConfig(porosity_floor=0.0)
    with pytest.raises(ValueError, match="^undisturbed_velocity:"):
        CouplingConfig(undisturbed_velocity="yes")
    with pytest.raises(ValueError, match="^self_disturbance_width:"):
        CouplingConfig(self_disturbance_width=0.0)
    with pytest.raises(ValueError, match="^hele_shaw_gap:"):
        CouplingConfig(hele_shaw_gap=-1.0)
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match="^porosity_relaxation:"):
            CouplingConfig(porosity_relaxation=bad)
        with pytest.raises(ValueError, match="^debt_delivery:"):
            CouplingConfig(debt_delivery=bad)
