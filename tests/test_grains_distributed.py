"""Grains distributed over ranks (grains.distributed): on the ranks of the run (1, or 2 in the
suite's MPI half) and, in a subprocess, on 3. Scenes: grains.distributed_scenes."""

import os
import subprocess
import sys

import numpy as np
import pytest
import three_ranks
from mpi4py import MPI

from grains import GaussSeidelConfig, GrainsConfig, GrainState, PlatesConfig
from grains import distributed_scenes as scenes
from grains.distributed import DistributedGrainSolver
from grains.partition import SlabPartition


def check_column(res):
    assert res["contacts"] == 40  # 39 pairs and the floor, each solved by one rank
    assert abs(res["floor_force_over_weight"] - 1.0) < 0.01
    assert res["largest_contact_error"] < 0.01


def check_collisions(res, serial):
    p0, p = np.array(res["momentum_before"]), np.array(res["momentum_after"])
    assert np.abs(p - p0).max() <= 1e-13 * np.abs(p0).max()
    assert res["energy_after"] < 0.5 * res["energy_before"]  # inelastic collisions happened
    assert res["energy_after"] == pytest.approx(serial["energy_after"], rel=1e-8)
    assert (res["migrated"] > 0) == (res["ranks"] > 1)


def check_crossing(res):
    assert res["changes_of_rank"] == res["ranks"] - 1
    # the floor contact's impulse came along: the step after the move needs one sweep (two
    # from a zero impulse), and the disk keeps its mass, speed and support exactly
    assert res["sweeps_after_change"] == [1] * (res["ranks"] - 1)
    assert res["mass_ratio"] == [1.0] * (res["ranks"] - 1)
    assert res["speed"] == [1.0] * (res["ranks"] - 1)
    assert np.allclose(res["floor_impulse_over_weight"], 1.0, rtol=1e-12, atol=0)


def check_deposit(res):
    assert res["packing_fraction"] == pytest.approx(res["serial_packing_fraction"], rel=0.005)
    assert res["coordination"] == pytest.approx(res["serial_coordination"], rel=0.02)
    assert res["packing_fraction"] > 0.7  # a bed, not grains in flight


def check_junction(res):
    """Grains pushed by contacts on several ranks at once: summed, their copies' changes
    overshot and diverged (to 6e108 m/s on 3 ranks); with the mass split between the copies
    the step meets its tolerance and the serial solve's velocities."""
    assert min(res["grains_on_each_rank"]) > 0
    assert res["converged"]
    assert res["largest_velocity_difference"] < 10.0 * res["tolerance"]
    assert res["walls_over_buoyant_weight"] == pytest.approx(1.0, abs=0.01)


@pytest.mark.mpi
@pytest.mark.parametrize("dim", [2, 3])
def test_a_column_across_rank_boundaries_carries_its_weight(comm, dim):
    check_column(scenes.column(comm, dim=dim))


@pytest.mark.mpi
def test_collisions_across_ranks_conserve_momentum(comm):
    check_collisions(scenes.collisions(comm), scenes.collisions(MPI.COMM_SELF))


@pytest.mark.mpi
def test_a_grain_changing_rank_keeps_mass_velocity_and_warm_start(comm):
    check_crossing(scenes.crossing(comm))


@pytest.mark.mpi
def test_a_deposit_over_ranks_packs_like_the_serial_solver(comm):
    check_deposit(scenes.deposit(comm))


@pytest.mark.mpi
def test_a_bed_cut_at_a_junction_meets_the_serial_solve(comm):
    check_junction(scenes.junction(comm))


def run_on_three_ranks(tmp_path, *names):
    res = three_ranks.run_on_three_ranks("grains.distributed_scenes", tmp_path, *names)
    assert all(r["ranks"] == 3 for r in res.values())
    return res


def test_three_ranks(tmp_path):
    """A rank with two neighbours (3 ranks, oversubscribed on 2 cores: slow, the answers
    hold)."""
    res = run_on_three_ranks(tmp_path, "column", "collisions", "crossing", "junction")
    check_column(res["column"])
    check_junction(res["junction"])
    check_collisions(res["collisions"], scenes.collisions(MPI.COMM_SELF))
    check_crossing(res["crossing"])


@pytest.mark.slow
def test_a_deposit_on_three_ranks_packs_like_the_serial_solver(tmp_path):
    """24 x 12 grains, by ensembles: one realisation cannot tell (velocities perturbed by
    1e-9 m/s move the serial packing fraction by up to 0.8 % and the coordination by up to
    2.2 %). Four distributed realisations against eight serial ones: measured, packing +0.29 %
    (0.7842 against 0.7820, serial spread 0.0026), coordination -0.67 % (3.095 against 3.116,
    spread 0.049). About 20 minutes."""
    res = run_on_three_ranks(tmp_path, "deposit_ensemble")["deposit_ensemble"]
    assert min(res["packing_fraction"]) > 0.7  # beds, not grains in flight
    assert res["packing_fraction_mean"] == pytest.approx(
        res["serial_packing_fraction_mean"], rel=0.005
    )
    assert res["coordination_mean"] == pytest.approx(res["serial_coordination_mean"], rel=0.02)


def _two_grains(comm):
    x = np.array([[1e-3, 1e-3], [3e-3, 1e-3]])
    mine = SlabPartition(0.0, 4e-3, comm.size)(x) == comm.rank
    return GrainState.from_radii(x[mine], 1e-3, 2500.0), np.flatnonzero(mine)


@pytest.mark.mpi
@pytest.mark.parametrize(
    "options, field",
    [
        ({"halo": 1e-3}, "halo"),
        ({"config": GrainsConfig(plates=PlatesConfig(friction=0.3, gap=1e-3))}, "plates.friction"),
        ({"owner_of": lambda x: np.full(x.shape[0], 7)}, "owner_of"),
        ({"block_sweeps": 0}, "block_sweeps"),
        ({"correction_every": -1}, "correction_every"),
        ({"correction_iterations": 2.5}, "correction_iterations"),
    ],
)
def test_bad_distributed_input_is_refused_on_every_rank(comm, options, field):
    state, ids = _two_grains(comm)
    args = {"config": GrainsConfig(), "owner_of": SlabPartition(0.0, 4e-3, comm.size)} | options
    with pytest.raises(ValueError, match=field):
        DistributedGrainSolver(comm, state, ids, args.pop("config"), **args)


@pytest.mark.mpi
def test_the_debug_check_finds_duplicated_ids(comm):
    state, ids = _two_grains(comm)
    config = GrainsConfig(gauss_seidel=GaussSeidelConfig())
    with pytest.raises(RuntimeError, match="duplicated"):
        DistributedGrainSolver(
            comm, state, np.zeros_like(ids), config, owner_of=SlabPartition(0, 4e-3, comm.size),
            check=True,
        )  # fmt: skip


def test_grains_import_neither_mpi4py_nor_dolfinx():
    """The distributed solver takes the caller's communicator: grains alone stay MPI-free."""
    code = (
        "import sys, grains, grains.distributed, grains.distributed_scenes; "
        "print(sorted(m for m in ('mpi4py', 'dolfinx') if m in sys.modules))"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PMI", "MPI", "HYDRA"))}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
