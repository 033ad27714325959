"""The coupled loop's cost with replicated and with distributed grains
(``coupling.distributed_grains``), on 1 and 2 ranks, in one invocation.

The scene is bench/coupled_step.py's ``depot`` (2,400 disks settling in a 0.4 x 0.6 m box of
water, about 750 mesh nodes: the grains' share of the step is the larger), which the ranks'
partition cuts through the bed. Each rank count runs in its own ``mpiexec`` (the venv's),
replicated then distributed, with ``--warmup`` untimed steps before ``--steps`` timed ones; the
figures are the slowest rank's milliseconds a step by timer (contacts, coupling, fluid), the
grains each rank holds, its largest resident memory and the bytes of its grain arrays.

    python bench/coupled_distributed.py [--steps N] [--warmup W] [--ranks 1,2] [--quick]
                                        [--out FILE.json]

The machine's load before each run is recorded: on 2 cores a load above 1 makes the 2-rank
figures meaningless.
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

try:
    import dolfinx_solver  # noqa: F401  (the PyPI wheel: before dolfinx and petsc4py)
except ImportError:
    pass
from mpi4py import MPI
from results_path import run_header, write_results

HERE = Path(__file__).resolve().parent
TIMERS = ("contacts", "coupling", "fluid")


def grain_bytes(sim) -> int:
    """The bytes of this rank's grain arrays (state, debts, drag response)."""
    st = sim.state
    arrays = [st.x, st.v, st.omega, st.r, st.m, st.inertia, st.material, st.fixed]
    arrays += [sim.exchange.debt, sim.response.held, sim.grain_volume]
    return int(sum(a.nbytes for a in arrays if a is not None))


def measure(distributed: bool, steps: int, warmup: int) -> dict:
    """One run of the depot on the ranks of COMM_WORLD. Collective."""
    from coupled_step import depot

    from coupling.coupled import CoupledSimulation

    comm = MPI.COMM_WORLD
    scene, state = depot(False)
    scene = replace(scene, coupling=replace(scene.coupling, distributed_grains=distributed))
    sim = CoupledSimulation(scene, comm, grains=state).initialise()
    for _ in range(warmup):
        sim.step()
    before = {k: sim.timer.seconds.get(k, 0.0) for k in TIMERS}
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
    }


def ranks_main(steps: int, warmup: int, out: str) -> None:
    """Inside mpiexec: replicated, then distributed; rank 0 writes ``out``."""
    runs = [measure(distributed, steps, warmup) for distributed in (False, True)]
    if MPI.COMM_WORLD.rank == 0:
        Path(out).write_text(json.dumps({"ranks": MPI.COMM_WORLD.size, "runs": runs}))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--ranks", default="1,2")
    p.add_argument("--quick", action="store_true", help="5 steps after 2")
    p.add_argument("--out", default=None)
    p.add_argument("--inside", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    steps, warmup = (5, 2) if args.quick else (args.steps, args.warmup)
    if args.inside:
        ranks_main(steps, warmup, args.inside)
        return
    mpiexec = Path(sys.executable).parent / "mpiexec"
    record = run_header("coupled_distributed", args.quick)
    record |= {"scene": "depot (bench/coupled_step.py)", "steps": steps, "warmup": warmup}
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PMI", "MPI", "HYDRA"))}
    env |= {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    results = []
    for ranks in (int(n) for n in args.ranks.split(",")):
        load = os.getloadavg()[0]
        inside = HERE / "results" / "quick" / f".coupled_distributed_{ranks}.json"
        inside.parent.mkdir(parents=True, exist_ok=True)
        command = [str(mpiexec), "-n", str(ranks), sys.executable, __file__, "--inside",
                   str(inside), "--steps", str(steps), "--warmup", str(warmup)]  # fmt: skip
        subprocess.run(command, check=True, env=env, cwd=HERE.parent)
        run = json.loads(inside.read_text())
        inside.unlink()
        results.append(run | {"load_before": load})
        for r in run["runs"]:
            print(ranks, "distributed" if r["distributed"] else "replicated", r["ms_per_step"])
    record["results"] = results
    base = next((r for r in results if r["ranks"] == 1), None)
    if base is not None:
        ratio = {}
        for r in results:
            for run in r["runs"]:
                key = f"{r['ranks']}_{'distributed' if run['distributed'] else 'replicated'}"
                ratio[key] = {
                    k: run["ms_per_step"][k] / base["runs"][0]["ms_per_step"][k]
                    for k in ("grains_and_coupling", "contacts", "coupling", "fluid", "total")
                }
        record["ratio_to_1_rank_replicated"] = ratio
    write_results("coupled_distributed.json", record, args.quick, args.out)


if __name__ == "__main__":
    main()
