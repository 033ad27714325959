"""The settling demo runs through the common command line, and its serial and parallel runs agree.

Under ``mpiexec -n 2`` the demo runs on the 2 ranks (COMM_WORLD) and again on each rank alone
(COMM_SELF); the summaries must agree to the round-off of the two linear solves.
"""

import json

import pytest
from demo_scripts import load_demo
from mpi4py import MPI

from coupling.cli import demo_main, make_scene
from coupling.outputs import Run


def _run(demo, comm, out, sets):
    scene = make_scene(demo.Case, demo.build_scene, quick=True, sets=sets)
    run = Run(scene, out, comm)
    return run.finish(demo.simulate(scene, run))


@pytest.mark.mpi
def test_settling_demo_serial_and_parallel_agree(mpi_tmp_path):
    demo = load_demo("settling")
    # grains.h5 is not needed to compare the summaries
    sets = ["case.count=200", "case.solid_fraction=0.02", "output.grains=false"]
    world = _run(demo, MPI.COMM_WORLD, mpi_tmp_path / "world", sets)
    alone = _run(demo, MPI.COMM_SELF, mpi_tmp_path / f"self{MPI.COMM_WORLD.rank}", sets)
    for key in ("settling_velocity", "terminal_slip"):
        assert world[key] == pytest.approx(alone[key], rel=1e-9), key
    assert world["settling_velocity"] > 0


def test_settling_demo_command_line_one_grain(tmp_path):
    demo = load_demo("settling")
    argv = ["--quick", "--out", str(tmp_path / "out"), "--set", "case.count=1"]
    argv += ["--set", "output.grains=false"]
    demo_main(demo.Case, demo.build_scene, demo.simulate, argv=argv)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    for key in ("terminal_velocity", "drag_law_terminal_velocity", "solid_fraction"):
        assert key in summary
    assert summary["terminal_velocity"] > 0.5 * summary["drag_law_terminal_velocity"]
    assert (tmp_path / "out" / "settling_velocity.png").is_file()
