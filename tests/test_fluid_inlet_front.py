"""Gas switched on at an inlet into liquid: the first step has no lagged residual for the YZbeta
viscosity; the start-up prediction keeps the front bounded from the first step on."""

import pytest
from mpi4py import MPI

from fluid import BoundaryCondition, FluidConfig, FluidSolver, Phase
from meshes import InletSpec, MeshSpec, build_mesh


def _first_step_maximum(monkeypatch, start_up: bool, porosity: float) -> float:
    if not start_up:
        monkeypatch.setattr(FluidSolver, "_needs_start_up", lambda self: False)
    spec = MeshSpec(
        dim=2,
        size=(0.008, 0.016),
        cell_size=2e-3,
        inlets=(InletSpec(width=1e-3, cell_size=7e-4, growth=2e-3),),
    )
    domain = build_mesh(spec, MPI.COMM_WORLD)
    walls = {name: BoundaryCondition("no_slip") for name in ("bottom", "left", "right")}
    config = FluidConfig(
        phases=(Phase("ethanol", 789.0, 1.2e-3), Phase("air", 1.2, 1.8e-5)),
        initial_concentration="1",
        boundaries={
            **walls,
            "top": BoundaryCondition("outlet", phase="ethanol"),
            "inlet": BoundaryCondition("inlet", flow_rate=2e-5, phase="air"),
        },
    )
    fluid = FluidSolver(domain, config, porosity=porosity)
    fluid.step(1e-3)
    return fluid.concentration_range()[1]


@pytest.mark.mpi
@pytest.mark.parametrize("porosity", [1.0, 0.2])
def test_first_step_of_an_inlet_front_stays_bounded(monkeypatch, porosity):
    with_start_up = _first_step_maximum(monkeypatch, True, porosity)
    without = _first_step_maximum(monkeypatch, False, porosity)
    if MPI.COMM_WORLD.rank == 0:
        print(f"\nphi = {porosity}: max a after one step {with_start_up:.4f} (start-up), "
              f"{without:.4f} (none)")  # fmt: skip
    assert with_start_up < 1.005
    assert without > with_start_up
