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


SUSPENSION_KEYS = ("mean_vy", "kinetic_energy", "fluid_force", "grain_force", "momentum_defect")


@pytest.mark.mpi
@pytest.mark.parametrize("initialise_first", [False, True], ids=["fresh", "initialised"])
def test_a_checkpoint_goes_on_as_the_run_on_as_many_ranks(comm, mpi_tmp_path, initialise_first):
    """Written and read on the same ranks, each rank takes its own grains back in their order,
    with their warm start, contact list, debts and drag response: the run goes on as if never
    stopped (on 1 rank bit for bit; on 2 to round-off, as for replicated grains: restored
    fresh, measured bitwise; restored after initialise, 4e-15 of each quantity's largest
    value)."""
    path = mpi_tmp_path / "checkpoint.h5"
    whole = checks.suspension(comm, True, 20, checkpoint=path, checkpoint_at=10)
    again = checks.suspension(comm, True, 20, restart=path, initialise_first=initialise_first)
    assert again["first_step"] == 11
    for key in SUSPENSION_KEYS[:4]:
        assert _relative(whole[key][10:], again[key]) <= (0.0 if comm.size == 1 else 1e-12), key
    if comm.size == 1:
        assert again["momentum_defect"] == whole["momentum_defect"][10:]
    assert max(again["momentum_defect"]) < 1e-13
    assert again["porosity_solid"] == pytest.approx(whole["porosity_solid"], rel=1e-14)
    for key in ("ids_complete", "migrated", "fewest_on_a_rank"):
        assert again[key] == whole[key], key
    if comm.size > 1:
        assert whole["migrated"] > 0  # grains changed rank before and after the checkpoint


def test_a_checkpoint_from_one_rank_goes_on_on_two_then_three(tmp_path):
    """Written on 1 rank at step 10, restarted on 2 to step 20 (writing another), then on 3 to
    step 30: each leg follows the uninterrupted 1-rank run as the runs on 2 and 3 ranks follow
    it (measured: 1e-7 and 2e-7 of each quantity's largest value; the contacts across ranks
    stop at the solver's tolerance)."""
    from mpi4py import MPI

    first, second = tmp_path / "step-10.h5", tmp_path / "step-20.h5"
    whole = checks.suspension(MPI.COMM_SELF, True, 30, checkpoint=first, checkpoint_at=10)
    module = "coupling.distributed_checks"
    legs = [
        three_ranks.run_on_ranks(
            2, module, tmp_path, "restart", str(first), "20", str(second), "20"
        ),
        three_ranks.run_on_ranks(3, module, tmp_path, "restart", str(second), "30"),
    ]
    for ranks, start, leg in zip((2, 3), (10, 20), legs, strict=True):
        assert leg["ranks"] == ranks
        leg = leg["suspension"]
        assert leg["first_step"] == start + 1
        for key in SUSPENSION_KEYS[:4]:
            assert _relative(whole[key][start : start + 10], leg[key]) < 1e-5, (ranks, key)
        assert max(leg["momentum_defect"]) < 1e-13
        assert leg["ids_complete"] and leg["fewest_on_a_rank"] > 0
        assert abs(leg["porosity_solid"] - leg["grain_solid"]) <= 1e-12 * leg["grain_solid"]
    assert legs[1]["suspension"]["migrated"] > legs[0]["suspension"]["migrated"] > 0


@pytest.mark.slow
def test_four_oversubscribed_ranks_settle_alike_and_restart(tmp_path):
    """4 ranks on 2 cores, for correctness only (about 40 s): the suspension against replicated
    grains (measured 4e-7 of each quantity's largest value), and a checkpoint written on 1 rank
    restarted on 4 (4e-7 of the uninterrupted run)."""
    from mpi4py import MPI

    module = "coupling.distributed_checks"
    res = three_ranks.run_on_ranks(4, module, tmp_path, "suspension")
    assert res["ranks"] == 4
    check_suspension(res["suspension"]["replicated"], res["suspension"]["distributed"], 4)
    first = tmp_path / "step-10.h5"
    whole = checks.suspension(MPI.COMM_SELF, True, 30, checkpoint=first, checkpoint_at=10)
    leg = three_ranks.run_on_ranks(4, module, tmp_path, "restart", str(first), "30")
    assert leg["ranks"] == 4
    leg = leg["suspension"]
    for key in SUSPENSION_KEYS[:4]:
        assert _relative(whole[key][10:30], leg[key]) < 1e-5, key
    assert max(leg["momentum_defect"]) < 1e-13 and leg["ids_complete"]


@pytest.mark.mpi
@pytest.mark.parametrize("written_distributed", [True, False])
def test_a_checkpoint_of_the_other_kind_of_grains_is_refused(comm, mpi_tmp_path,
                                                             written_distributed):  # fmt: skip
    path = mpi_tmp_path / "checkpoint.h5"
    checks.suspension(comm, written_distributed, 1, checkpoint=path, checkpoint_at=1)
    with pytest.raises(ValueError, match="coupling.distributed_grains: the checkpoint"):
        checks.suspension(comm, not written_distributed, 2, restart=path)


@pytest.mark.mpi
def test_the_air_injection_restarts_from_the_command_line_with_distributed_grains(
    comm, mpi_tmp_path
):
    """The quick air injection with distributed grains stopped at step 12 with a checkpoint at
    step 10 (``output.checkpoint_every``), restarted with ``--restart``: its grains, gas balance
    and grain displacement end where the uninterrupted run's end, bit for bit on 1 rank. On 2
    ranks MUMPS's round-off differs from run to run (two uninterrupted runs: 4e-12 apart in the
    mean displacement, measured), hence 1e-10 there and no sweep counts. Its bed's contacts
    make the restored contact list and warm start matter: without the list, or without both,
    the gas balance already differs (checked). On DOLFINx's graph partition
    (``coupling.balance_grains = false``): on the partition by grains the bed's contacts cross
    the ranks and four uninterrupted runs spread by 7e-11 (two by 1e-10, measured), too close
    to the bound; that partition's restart is ``tests/test_meshes_partition.py``'s."""
    from coupling.cli import demo_main
    from coupling.scenes import air_injection as demo

    def main(out, *more):
        argv = ["--quick", "--out", str(mpi_tmp_path / out),
                "--set", "coupling.distributed_grains=true",
                "--set", "coupling.balance_grains=false", *more]  # fmt: skip
        return demo_main(demo.Case, demo.build_scene, demo.simulate, argv=argv, comm=comm)

    whole = main("whole")  # 20 steps
    main("part", "--set", "case.t_end=0.024", "--set", "output.checkpoint_every=5")
    checkpoint = mpi_tmp_path / "part" / "checkpoint.h5"
    again = main("part", "--restart", str(checkpoint))
    comm.barrier()
    tolerance = 0.0 if comm.size == 1 else 1e-10
    keys = ["steps", "grains", "gas_injected", "gas_in_domain", "mean_displacement",
            "max_displacement", "emission_points"]  # fmt: skip
    for key in keys + (["gauss_seidel_mean"] if comm.size == 1 else []):
        assert again[key] == pytest.approx(whole[key], rel=tolerance, abs=0.0), key
    ends = [read_grains(mpi_tmp_path / out)[-1] for out in ("whole", "part")]
    x = [snap["x"][np.argsort(snap["id"])] for snap in ends]
    assert ends[0]["time"] == ends[1]["time"]
    assert np.abs(x[1] - x[0]).max() <= tolerance * np.abs(x[0]).max()
