"""Grain sub-steps follow the largest speed a grain reaches within the step without contacts
(coupling.substeps.SpeedSubsteps, the default rule): a grain thrown at a wall faster than its
contact list covers in one fluid step stays inside; with the scene's single sub-step it crosses
the wall (coupling.substeps.FixedSubsteps), is removed and counted as lost through a wall."""

import numpy as np
import pytest
from mpi4py import MPI

import meshes
from coupling.coupled import CoupledSimulation, CouplingConfig
from coupling.scene import Scene, TimeConfig
from coupling.substeps import FixedSubsteps
from fluid import BoundaryCondition, FluidConfig, Phase
from grains.config import GrainsConfig, Material
from grains.state import GrainState

R = 5e-4  # m: alert distance 0.5 R = 2.5e-4 m


def _thrown_grain(adaptive: bool):
    L = 0.01
    walls = {name: BoundaryCondition("no_slip") for name in meshes.SIDE_NAMES[2]}
    scene = Scene(
        name="thrown",
        dim=2,
        mesh=meshes.MeshSpec(dim=2, size=(L, L), cell_size=2.5e-3),
        fluid=FluidConfig(phases=(Phase("water", 1000.0, 1e-3),), boundaries=walls),
        grains=GrainsConfig(materials=(Material(density=2500.0),)),
        coupling=CouplingConfig(),
        time=TimeConfig(dt=1e-3, t_end=1.0),
    )
    # 0.3 mm above the floor (beyond the alert distance), falling at 1 m/s: 1 mm per step
    state = GrainState.from_radii(np.array([[0.5 * L, R + 3e-4]]), R, 2500.0)
    state.v[:] = [0.0, -1.0]
    rule = None if adaptive else FixedSubsteps()
    sim = CoupledSimulation(scene, MPI.COMM_WORLD, grains=state, substep_rule=rule).initialise()
    sim.step()
    return sim


@pytest.mark.mpi
def test_fast_grain_gets_sub_steps_and_stays_inside():
    sim = _thrown_grain(adaptive=True)
    assert sim.grain_substeps_last >= 16  # 1e-3 s * 1 m/s / (0.25 * 2.5e-4 m)
    assert sim.adapted_steps == 1 and sim.removed_total == 0
    assert sim.state.x[0, 1] >= R * (1 - 1e-3)  # on the floor, not through it


def test_without_sub_steps_the_grain_crosses_the_wall_and_is_counted():
    sim = _thrown_grain(adaptive=False)
    assert sim.grain_substeps_last == 1
    assert sim.removed_total == 1 and sim.removed_through_walls == 1
    sim.step()  # and the run goes on without grains
    assert sim.state.n == 0 and np.isfinite(sim.fluid.v.x.array).all()
