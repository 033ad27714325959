"""The coupled loop with distributed grains (``coupling.distributed_grains``) against the same
scene with replicated grains, on the ranks of the run (1, or 2 in the suite's MPI half) and, in
a subprocess, on 3. Scenes: coupling.distributed_checks."""

import numpy as np
import pytest
import three_ranks

from coupling import distributed_checks as checks
from coupling.cli import make_scene
from coupling.coupled import CoupledSimulation
from coupling.outputs import GrainWriter, read_grains
from coupling.scenes import settling


def _relative(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max() / np.abs(a).max())


def check_suspension(replicated, distributed, ranks):
    # 800 disks settling over 40 steps: the grains' mean velocity, energy and the forces each
    # side received follow the replicated run's to the contact solves' tolerance (measured
    # 1e-8 on 1 rank, 7e-7 on 2, 4e-7 on 3: the contacts across ranks stop at the tolerance)
    for key in ("mean_vy", "kinetic_energy", "fluid_force", "grain_force"):
        assert _relative(replicated[key], distributed[key]) < 1e-5, key
    # the momentum exchange stays exact (measured 3e-15) ...
    assert max(distributed["momentum_defect"]) < 1e-13
    # ... and the porosity holds every grain's solid once, over the ranks
    solid = distributed["grain_solid"]
    assert distributed["clipped_volume"] == 0.0
    assert abs(distributed["porosity_solid"] - solid) <= 1e-12 * solid
    assert abs(distributed["porosity_solid"] - replicated["porosity_solid"]) <= 1e-12 * solid
    assert distributed["ids_complete"]
    if ranks > 1:  # the ranks share the suspension, and grains changed rank as it settled
        assert distributed["fewest_on_a_rank"] > 0 and distributed["migrated"] > 0


def check_bed(replicated, distributed, ranks):
    # A dense bed whose contact solves part by round-off: the two runs are two realisations of
    # the same ramp (as are the replicated runs on 1 and 2 ranks: u_mf 0.35 % apart). Measured
    # on 1, 2 and 3 ranks: u_mf 0.6, 1.5 and 0.47 % apart (0.4, 1.0 and 0.3 of its standard
    # error), the carried share's plateau 0.54, 0.45 and 1.3 %, at the end 0.58, 0.02 and
    # 0.83 %, the highest pressure drop 1.0, 0.65 and 1.85 %. Over seeds 1-5 on 2 ranks (with
    # the global normal correction) u_mf was within 0.35 % but for seed 4 (-4.7 %, 2.1
    # standard errors), where the distributed solver on 1 rank is as far from GrainSolver: a
    # realisation of the solver, not of the ranks (docs/parallel.md).
    assert distributed["grains"] == replicated["grains"]
    assert distributed["grains_removed"] == replicated["grains_removed"] == 0
    assert distributed["bed_porosity"] == pytest.approx(replicated["bed_porosity"], rel=1e-12)
    std = max(replicated["u_mf_std"], distributed["u_mf_std"])
    assert abs(distributed["u_mf"] - replicated["u_mf"]) < 2 * std
    for key in ("carried_plateau", "carried_at_end", "highest_drop"):
        assert distributed[key] == pytest.approx(replicated[key], rel=0.02), key
    if ranks > 1:
        assert distributed["fewest_on_a_rank"] > 0


@pytest.mark.mpi
def test_a_suspension_settles_alike_with_distributed_grains(comm):
    replicated = checks.suspension(comm, False)
    check_suspension(replicated, checks.suspension(comm, True), comm.size)


@pytest.mark.mpi
def test_a_fluidised_bed_gives_the_same_summary_with_distributed_grains(comm, mpi_tmp_path):
    replicated = checks.fluidised_bed(comm, False, mpi_tmp_path / "replicated")
    distributed = checks.fluidised_bed(comm, True, mpi_tmp_path / "distributed")
    check_bed(replicated, distributed, comm.size)


def run_on_three_ranks(tmp_path, *names):
    res = three_ranks.run_on_three_ranks("coupling.distributed_checks", tmp_path, *names)
    assert res["ranks"] == 3
    return res


def test_a_suspension_on_three_ranks(tmp_path):
    """A rank with two neighbours (3 ranks, oversubscribed on 2 cores: slow, the answers
    hold)."""
    res = run_on_three_ranks(tmp_path, "suspension")["suspension"]
    check_suspension(res["replicated"], res["distributed"], 3)


@pytest.mark.slow
def test_a_fluidised_bed_on_three_ranks(tmp_path):
    """About 4 minutes oversubscribed."""
    res = run_on_three_ranks(tmp_path, "fluidised_bed")["fluidised_bed"]
    check_bed(res["replicated"], res["distributed"], 3)


@pytest.mark.mpi
def test_each_rank_writes_its_own_grains_into_the_snapshot(comm, mpi_tmp_path):
    rng = np.random.default_rng(comm.rank)
    n = 3 + 2 * comm.rank
    x, r = rng.random((n, 2)), rng.random(n)
    ids = np.arange(n) + sum(3 + 2 * q for q in range(comm.rank))
    writer = GrainWriter(mpi_tmp_path, comm)
    writer.write(0.5, x, r, True, v=2 * x, id=ids)
    comm.barrier()
    every = lambda a: np.concatenate(comm.allgather(a))  # noqa: E731
    [snapshot] = read_grains(mpi_tmp_path)
    assert np.array_equal(snapshot["id"], every(ids))
    assert np.array_equal(snapshot["x"], every(x)) and np.array_equal(snapshot["v"], every(2 * x))
    assert np.array_equal(snapshot["radius"], every(r))
    assert snapshot["time"] == 0.5


def _suspension(*sets):
    sets = [*checks.SUSPENSION, "coupling.distributed_grains=true", *sets]
    return make_scene(settling.Case, settling.build_scene, quick=True, sets=sets)


@pytest.mark.mpi
@pytest.mark.parametrize(
    "sets, field",
    [
        (["output.checkpoint_every=5"], "output.checkpoint_every"),
        (
            ["grains.plates.friction=0.3", "grains.plates.gap=1e-3", "coupling.hele_shaw_gap=1e-3"],
            "grains.plates.friction",
        ),
    ],
)
def test_what_distributed_grains_do_not_do_is_refused_before_any_work(comm, sets, field):
    sim = CoupledSimulation(_suspension(*sets), comm)
    with pytest.raises(ValueError, match=field):
        sim.initialise()
    assert sim.domain is None  # nothing built


@pytest.mark.mpi
def test_a_checkpoint_of_distributed_grains_is_refused(comm, mpi_tmp_path):
    scene = _suspension("case.count=50")
    x = settling.place_grains(scene.case)
    from grains.state import GrainState

    state = GrainState.from_radii(x, 0.5 * scene.case.diameter, scene.case.grain_density)
    sim = CoupledSimulation(scene, comm, grains=state).initialise()
    with pytest.raises(ValueError, match="distributed_grains"):
        sim.write_checkpoint(mpi_tmp_path / "checkpoint.h5")
    assert not (mpi_tmp_path / "checkpoint.h5").exists()
