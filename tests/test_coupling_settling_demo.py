"""The settling scene's serial and parallel runs agree (its command line: tests/test_demos.py).

Under ``mpiexec -n 2`` the demo runs on the 2 ranks (COMM_WORLD) and again on each rank alone
(COMM_SELF); the summaries must agree to the round-off of the two linear solves.
"""

import pytest
from mpi4py import MPI

from coupling.cli import make_scene
from coupling.outputs import Run
from coupling.scenes import settling


def _run(comm, out, sets):
    scene = make_scene(settling.Case, settling.build_scene, quick=True, sets=sets)
    run = Run(scene, out, comm)
    return run.finish(settling.simulate(scene, run))


@pytest.mark.mpi
def test_settling_demo_serial_and_parallel_agree(mpi_tmp_path):
    # the grain snapshots are not needed to compare the summaries
    sets = ["case.count=200", "case.solid_fraction=0.02", "output.grains=false"]
    world = _run(MPI.COMM_WORLD, mpi_tmp_path / "world", sets)
    alone = _run(MPI.COMM_SELF, mpi_tmp_path / f"self{MPI.COMM_WORLD.rank}", sets)
    for key in ("settling_velocity", "terminal_slip"):
        assert world[key] == pytest.approx(alone[key], rel=1e-9), key
    assert world["settling_velocity"] > 0
