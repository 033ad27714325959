"""Coupled scenes run with replicated and with distributed grains
(``CouplingConfig.distributed_grains``), to compare the two on any number of ranks
(tests/test_coupling_distributed_grains.py).

``mpiexec -n 3 python -m coupling.distributed_checks OUT.json [names]`` runs the named checks
(default: all) both ways and writes their results, rank 0, as JSON; ``OUT.json restart ...``
goes on from a checkpoint of the distributed suspension (``main``).
"""

import json
import sys

import numpy as np
from mpi4py import MPI

#: a settling suspension of 800 disks over the lower two thirds of a square box: cut by the
#: ranks' boundaries, its grains change rank as it settles
SUSPENSION = ["case.count=800", "case.solid_fraction=0.1", "case.aspect_ratio=1.0"]
#: the fluidised bed at its quick size in a shorter box, which the ranks' boundaries cut
#: through the bed (vertically, on 2 and 3 ranks)
SHORT_BED = ["case.height=0.0085", "case.bed_height=0.004"]
#: the fluidised bed's summary values compared
BED_KEYS = ("u_mf", "u_mf_std", "carried_at_end", "carried_plateau", "u_mf_pressure_drop",
            "bed_porosity", "grains", "grains_removed")  # fmt: skip


def _switch(distributed: bool) -> str:
    return f"coupling.distributed_grains={'true' if distributed else 'false'}"


def suspension(
    comm, distributed: bool, steps: int = 40, restart=None, checkpoint=None, checkpoint_at=0,
    initialise_first=False,
) -> dict:  # fmt: skip
    """The suspension (``SUSPENSION``) up to step ``steps``: per step the grains' mean
    vertical velocity (m/s), kinetic energy (J/m), the forces the fluid and the grains received
    (N/m, vertical) and the momentum ledger's defect; at the end the solid volume the porosity
    holds against the grains' (m^2), whether every id is held once, the fewest grains a rank
    holds and how many grains changed rank. ``restart``: go on from that checkpoint (its rows
    from the step after it), restored into a fresh simulation or, ``initialise_first``, an
    initialised one; ``checkpoint``: write one there after step ``checkpoint_at``. Collective."""
    from coupling.cli import make_scene
    from coupling.coupled import CoupledSimulation
    from coupling.scenes import settling
    from grains.state import GrainState

    scene = make_scene(
        settling.Case, settling.build_scene, quick=True, sets=[*SUSPENSION, _switch(distributed)]
    )
    x = settling.place_grains(scene.case)
    state = GrainState.from_radii(x, 0.5 * scene.case.diameter, scene.case.grain_density)
    sim = CoupledSimulation(scene, comm, grains=state)
    if restart is None or initialise_first:
        sim.initialise()
    if restart is not None:
        sim.restore(restart)
    rows, first = [], sim.steps_done + 1
    while sim.steps_done < steps:
        stats = sim.step()
        if checkpoint is not None and sim.steps_done == checkpoint_at:
            sim.write_checkpoint(checkpoint)
        d = sim.diagnostics()
        rows.append([d["grain_mean_vy"], d["grain_kinetic_energy"], stats.fluid_force[1],
                     stats.grain_force[1], d["momentum_defect"]])  # fmt: skip
    phi = sim.fluid.phi.copy()
    report = sim.porosity.update(sim.location, sim.grain_volume, phi)
    ids = sim.grain_ids if sim.distributed else np.arange(sim.state.n)
    every = np.sort(np.concatenate(comm.allgather(ids))) if sim.distributed else ids
    rows = np.array(rows)
    return {
        "first_step": first,
        "mean_vy": rows[:, 0].tolist(),
        "kinetic_energy": rows[:, 1].tolist(),
        "fluid_force": rows[:, 2].tolist(),
        "grain_force": rows[:, 3].tolist(),
        "momentum_defect": rows[:, 4].tolist(),
        "porosity_solid": report.solid_volume,
        "grain_solid": float(sim.grain_sum(sim.grain_volume.sum())),
        "clipped_volume": report.clipped_volume,
        "ids_complete": bool(np.array_equal(every, np.arange(scene.case.count))),
        "fewest_on_a_rank": int(min(comm.allgather(sim.state.n))),
        "migrated": sim.migrated_total,
    }


def fluidised_bed(comm, distributed: bool, out, extra=()) -> dict:
    """The fluidised bed at its quick size in a short box (``SHORT_BED``; ``BED_KEYS`` of its
    summary and the highest pressure drop over the bed's weight), the run's folder ``out``;
    with the fewest grains a rank holds at the start; ``extra``: more scene values
    ("case.seed=3"). Collective."""
    from coupling.cli import demo_main, make_scene
    from coupling.coupled import CoupledSimulation
    from coupling.scenes import fluidized_bed

    sets = [*SHORT_BED, "output.grains=false", _switch(distributed), *extra]
    argv = ["--quick", "--out", str(out), *(f"--set={item}" for item in sets)]
    summary = demo_main(
        fluidized_bed.Case, fluidized_bed.build_scene, fluidized_bed.simulate, argv=argv,
        comm=comm,
    )  # fmt: skip
    result = {key: summary[key] for key in BED_KEYS}
    result["highest_drop"] = max(summary["pressure_drop"]) / summary["bed_weight"]
    scene = make_scene(fluidized_bed.Case, fluidized_bed.build_scene, quick=True, sets=sets)
    sim = CoupledSimulation(scene, comm).initialise()
    result["fewest_on_a_rank"] = int(min(comm.allgather(sim.state.n)))
    return result


def run_both(comm, names, folder) -> dict:
    """Each named check, replicated and distributed: {name: {"replicated": ...,
    "distributed": ...}}. Collective."""
    from pathlib import Path

    out = {}
    for name in names:
        out[name] = {}
        for distributed in (False, True):
            key = "distributed" if distributed else "replicated"
            if name == "suspension":
                out[name][key] = suspension(comm, distributed)
            else:
                out[name][key] = fluidised_bed(comm, distributed, Path(folder) / f"{name}-{key}")
    return out


def main(argv) -> None:
    """``OUT.json [names]``, or ``OUT.json restart CHECKPOINT STEPS [NEXT AT]``: the distributed
    suspension from CHECKPOINT to step STEPS, writing NEXT after step AT."""
    import shutil
    import tempfile

    target, names = argv[0], argv[1:] or ["suspension", "fluidised_bed"]
    comm = MPI.COMM_WORLD
    if names[0] == "restart":
        path, steps, *more = names[1:]
        then = {"checkpoint": more[0], "checkpoint_at": int(more[1])} if more else {}
        result = suspension(comm, True, int(steps), restart=path, **then)
        if comm.rank == 0:
            with open(target, "w") as file:
                json.dump({"ranks": comm.size, "suspension": result}, file, indent=1)
        return
    folder = comm.bcast(tempfile.mkdtemp(prefix="sparge-checks-") if comm.rank == 0 else None)
    try:
        results = run_both(comm, names, folder)
    finally:
        comm.barrier()
        if comm.rank == 0:
            shutil.rmtree(folder, ignore_errors=True)
    if comm.rank == 0:
        with open(target, "w") as file:
            json.dump({"ranks": comm.size, **results}, file, indent=1)


if __name__ == "__main__":
    try:
        import dolfinx_solver  # noqa: F401  (the PyPI wheel: before dolfinx and petsc4py)
    except ImportError:
        pass
    main(sys.argv[1:])
