"""The coupled loop's cost with replicated and with distributed grains
(``coupling.distributed_grains``), on 1 and 2 ranks, in one invocation.

The scene is bench/coupled_step.py's ``depot`` (2,400 disks of 5 mm settling in water, mesh
size 2 cm: the grains' share of the step is the larger) in a box turned on its side, 0.6 m wide
and 0.4 m high, the disks over its top 10 cm: the ranks' partition cuts the box, and the bed,
vertically (in the depot's own 0.4 x 0.6 m box the cut is horizontal and one rank holds every
grain). Each rank count runs in its own ``mpiexec`` (the venv's),
replicated then distributed, with ``--warmup`` untimed steps before ``--steps`` timed ones; the
figures are the slowest rank's milliseconds a step by timer (contacts, coupling, fluid), the
grains each rank holds, its largest resident memory and the bytes of its grain arrays.

    python bench/coupled_distributed.py [--steps N] [--warmup W] [--ranks 1,2] [--rounds R]
                                        [--radius-scale S] [--scene depot|paper] [--quick]
                                        [--out FILE.json]

``--radius-scale 0.5`` halves the disks' radius: four times as many (9,600) in the same layer.
``--scene paper``: the paper's scene instead (``paper_bed``: 82,865 disks in a 40 x 60 mm cell,
the bed over its bottom 20 mm; with distributed grains the mesh is cut to share out cells and
grains, ``coupling.balance_grains``).

The rank counts alternate over ``--rounds`` rounds, each run after ``--pause`` seconds idle,
and the ratios are of the medians. The machine's load before each run is recorded: on 2 cores
a load above 1 makes the 2-rank figures meaningless.
"""

import argparse
import json
import os
import resource
import statistics
import subprocess
import time
from dataclasses import replace
from pathlib import Path

try:
    import dolfinx_solver  # noqa: F401  (the PyPI wheel: before dolfinx and petsc4py)
except ImportError:
    pass
from mpi4py import MPI
from results_path import python_on_ranks, run_header, write_results

HERE = Path(__file__).resolve().parent
TIMERS = ("contacts", "coupling", "fluid")


def grain_bytes(sim) -> int:
    """The bytes of this rank's grain arrays (state, debts, drag response)."""
    st = sim.state
    arrays = [st.x, st.v, st.omega, st.r, st.m, st.inertia, st.material, st.fixed]
    arrays += [sim.exchange.debt, sim.response.held, sim.grain_volume]
    return int(sum(a.nbytes for a in arrays if a is not None))


def wide_depot(distributed: bool, radius_scale: float = 1.0):
    """The depot's scene and grains in a 0.6 x 0.4 m box (module text); ``radius_scale``
    scales the disks' radius (0.5: four times as many)."""
    import numpy as np
    from coupled_step import depot

    from grains.state import GrainState

    scene, state = depot(False)
    density = float(state.m[0] / (np.pi * state.r[0] ** 2))  # (2D: m per unit area)
    width, height, r = 0.6, 0.4, radius_scale * float(state.r[0])
    origin = (-width / 2, -height / 2)
    mesh = replace(scene.mesh, size=(width, height), origin=origin)
    x = np.arange(r - 1e-8, width - r + 1e-8, 2 * r) + origin[0]
    y = np.arange(-r, -0.1, -2 * r) - origin[1]
    X, Y = np.meshgrid(x, y)
    state = GrainState.from_radii(np.c_[X.ravel(), Y.ravel()], r, density)
    coupling = replace(scene.coupling, distributed_grains=distributed)
    return replace(scene, mesh=mesh, coupling=coupling), state


def paper_bed(distributed: bool):
    """The air injection's ``paper`` preset (82,865 disks of 0.0495 mm +-10 % in a 40 x 60 mm
    cell of ethanol, 1 mm cells, 200 sweeps a step at most) with its bed seated one grain at a
    time (``grains.sequential.place``) and not settled: every step meets the contacts' cap,
    as the preset's own runs do (docs/performance.md), so each step costs the cap's sweeps."""
    import numpy as np

    from coupling.scenes.air_injection import Case, build_scene
    from grains.generation import draw_radii
    from grains.sequential import place
    from grains.state import GrainState

    scene = build_scene(Case(preset="paper"), quick=False)
    gen = scene.grains.generation
    rng = np.random.default_rng(gen.seed)
    radii = draw_radii(gen, rng)
    x, _ = place(radii, rng.random(radii.size), 0.0, scene.mesh.size[0], 0.0)
    density = scene.grains.materials[0].density
    state = GrainState.from_radii(x, radii, density)
    coupling = replace(scene.coupling, distributed_grains=distributed)
    return replace(scene, coupling=coupling), state


def measure(
    distributed: bool, steps: int, warmup: int, radius_scale: float = 1.0, scene_name="depot"
) -> dict:
    """One run of the wide depot (or the paper bed) on the ranks of COMM_WORLD. Collective."""
    from coupling.coupled import CoupledSimulation

    comm = MPI.COMM_WORLD
    if scene_name == "paper":
        scene, state = paper_bed(distributed)
    else:
        scene, state = wide_depot(distributed, radius_scale)
    sim = CoupledSimulation(scene, comm, grains=state).initialise()
    for _ in range(warmup):
        sim.step()
    before = {k: sim.timer.seconds.get(k, 0.0) for k in TIMERS}
    solver = sim.grain_solver
    counted = {"sub_steps": 0, "sweeps": 0, "exchanges": 0}
    step = solver.step

    def counting_step(*args, **kwargs):
        stats = step(*args, **kwargs)
        counted["sub_steps"] += 1
        counted["sweeps"] += stats.iterations
        counted["exchanges"] += getattr(stats, "exchanges", 1)
        return stats

    solver.step = counting_step
    detections = getattr(solver, "detections", None)
    comm.barrier()
    start = time.perf_counter()
    for _ in range(steps):
        sim.step()
    total = time.perf_counter() - start
    after = {k: sim.timer.seconds.get(k, 0.0) for k in TIMERS}
    ms = {k: comm.allreduce(1e3 * (after[k] - before[k]) / steps, MPI.MAX) for k in TIMERS}
    ms["total"] = comm.allreduce(1e3 * total / steps, MPI.MAX)
    ms["grains_and_coupling"] = ms["contacts"] + ms["coupling"]
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # MiB (Linux: KiB)
    return {
        "distributed": distributed,
        "ms_per_step": ms,
        "grains_per_rank": comm.allgather(int(sim.state.n)),
        "grain_bytes_per_rank": comm.allgather(grain_bytes(sim)),
        "max_rss_mib_per_rank": comm.allgather(round(rss, 1)),
        "grain_mean_vy": sim.diagnostics()["grain_mean_vy"],
        "migrated": sim.migrated_total,
        "per_sub_step": {k: counted[k] / counted["sub_steps"] for k in ("sweeps", "exchanges")},
        "detections_in_timed_steps": (
            None if detections is None else solver.detections - detections
        ),
        "timed_sub_steps": counted["sub_steps"],
    }


def ranks_main(steps: int, warmup: int, out: str, radius_scale: float, scene: str,
               distributed: bool) -> None:  # fmt: skip
    """Inside mpiexec: one run, replicated or distributed grains; rank 0 writes ``out``."""
    run = measure(distributed, steps, warmup, radius_scale, scene)
    if MPI.COMM_WORLD.rank == 0:
        Path(out).write_text(json.dumps({"ranks": MPI.COMM_WORLD.size, "runs": [run]}))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--ranks", default="1,2")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--pause", type=float, default=30.0, help="s of idle before each run")
    p.add_argument("--quick", action="store_true", help="5 steps after 2")
    p.add_argument("--radius-scale", type=float, default=1.0, help="of the disks' radius")
    p.add_argument("--scene", choices=("depot", "paper"), default="depot")
    p.add_argument("--out", default=None)
    p.add_argument("--inside", default=None, help=argparse.SUPPRESS)
    p.add_argument("--distributed", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    steps, warmup = (5, 2) if args.quick else (args.steps, args.warmup)
    if args.inside:
        ranks_main(steps, warmup, args.inside, args.radius_scale, args.scene, args.distributed)
        return
    record = run_header("coupled_distributed", args.quick)
    scenes = {
        "depot": "depot (bench/coupled_step.py) in a 0.6 x 0.4 m box",
        "paper": "the air injection's paper preset, its bed seated and not settled",
    }
    record |= {"scene": scenes[args.scene], "steps": steps}
    record["radius_scale"] = args.radius_scale
    record["warmup"] = warmup
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PMI", "MPI", "HYDRA"))}
    env |= {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    results = []
    counts = [int(n) for n in args.ranks.split(",")]
    for _ in range(1 if args.quick else args.rounds):
        for ranks in counts:
            entry = {"ranks": ranks, "runs": [], "load_before": []}
            for distributed in (False, True):  # each in its own processes (their peak memory)
                time.sleep(0.0 if args.quick else args.pause)  # (the load average lags the runs)
                entry["load_before"].append(os.getloadavg()[0])
                inside = HERE / "results" / "quick" / f".coupled_distributed_{ranks}.json"
                inside.parent.mkdir(parents=True, exist_ok=True)
                command = python_on_ranks(
                    ranks, __file__, "--inside", inside, "--steps", steps, "--warmup", warmup,
                    "--radius-scale", args.radius_scale, "--scene", args.scene,
                )  # fmt: skip
                command += ["--distributed"] if distributed else []  # fmt: skip
                subprocess.run(command, check=True, env=env, cwd=HERE.parent)
                [r] = json.loads(inside.read_text())["runs"]
                inside.unlink()
                entry["runs"].append(r)
                mode = "distributed" if r["distributed"] else "replicated"
                print(ranks, mode, {k: round(v, 2) for k, v in r["ms_per_step"].items()})
            results.append(entry)
    record["results"] = results
    medians = {}
    for ranks in counts:
        for index, mode in enumerate(("replicated", "distributed")):
            runs = [r["runs"][index]["ms_per_step"] for r in results if r["ranks"] == ranks]
            keys = runs[0].keys()
            medians[f"{ranks}_{mode}"] = {k: statistics.median(x[k] for x in runs) for k in keys}
    record["median_ms_per_step"] = medians
    if "1_replicated" in medians:
        base = medians["1_replicated"]
        record["ratio_to_1_rank_replicated"] = {
            key: {k: value[k] / base[k] for k in value} for key, value in medians.items()
        }
    if "1_distributed" in medians and "2_distributed" in medians:
        one, two = medians["1_distributed"], medians["2_distributed"]
        record["distributed_2_over_1_rank"] = {k: two[k] / one[k] for k in one}
    write_results("coupled_distributed.json", record, args.quick, args.out)


if __name__ == "__main__":
    main()
