"""The fluid's parallel efficiency on 1 and 2 ranks, and what the machine itself allows (issue
#21, 5).

The rows of bench/fluid_step.py (the same worker: a unit box, air entering water through a
bottom inlet, two fluids, about 40k and 160k triangles, 2 warm-up steps then ``--steps`` steps,
the step split into the Newton loop's assembly and the rest). Each mesh size and linear solver
runs in its own processes, in rounds that rotate three configurations:

- ``1``: one rank alone;
- ``2``: two ranks (one ``mpiexec -n 2``);
- ``1+1``: two independent one-rank runs at the same time, which the kernel puts one on each
  core (MPICH's ``mpiexec`` binds no rank; each row records its ranks' allowed CPUs, ``cpus``;
  an ``mpiexec`` that binds every 1-rank run to core 0 would halve the ceiling).

Efficiency is t_1 / (2 t_2) per round. The ``1+1`` runs do the 1-rank work twice over with no
communication and nothing shared but the machine (memory bandwidth, caches, the host's
scheduling of the two virtual cores): t_1 / t_1+1 is the most that a second rank can give on this
machine, the hardware's ceiling, and efficiency / ceiling is what the parallel solver itself
loses. Each run records the 1-minute load average before it (it lags the previous run's own
processes), the CPU time that other processes used during it (``others_cpu_s``: the machine's
busy time in /proc/stat less the runs' own) and the time the host took from the virtual cores
(``steal_s``). Rounds differ by up to 30 % at the same settings on these virtual machines, so
the summary gives each ratio's median and range over the rounds.

    python bench/fluid_scaling.py [--sizes 40k 160k] [--linear mumps lagged_lu] [--rounds 3]
        [--steps 6] [--out PATH]

Writes bench/results/fluid_scaling.json.
"""

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

try:
    import dolfinx_solver  # noqa: F401  (MPI before dolfinx, for the PyPI wheel)
except ImportError:  # Debian's dolfinx has no such module
    pass
from results_path import python_on_ranks, run_header, write_results

HERE = Path(__file__).resolve().parent
CONFIGURATIONS = ("1", "2", "1+1")
RANKS_AND_COPIES = {"1": (1, 1), "2": (2, 1), "1+1": (1, 2)}  # ranks of a run, runs at once


def worker_command(ranks: int, out: str, size: str, linear: str, args) -> list[str]:
    return python_on_ranks(
        ranks, HERE / "fluid_step.py", "--worker-out", out, "--steps", args.steps,
        "--sizes", size, "--fluids", 2, "--linear", linear,
    )  # fmt: skip


def _cpu_seconds() -> tuple[float, float]:
    """The machine's busy and stolen CPU time since boot, s (/proc/stat; zeros elsewhere)."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return 0.0, 0.0
    user, nice, system, _, _, irq, softirq, steal = (int(v) for v in fields[:8])
    tick = os.sysconf("SC_CLK_TCK")
    return (user + nice + system + irq + softirq) / tick, steal / tick


def _run(configuration: str, size: str, linear: str, args) -> list[dict]:
    """The rows of one configuration: one row, or two for ``1+1`` (one per process)."""
    ranks, copies = RANKS_AND_COPIES[configuration]
    outs = []
    for _ in range(copies):
        with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as handle:
            outs.append(handle.name)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    load = os.getloadavg()[0]
    busy, steal = _cpu_seconds()
    ours = sum(os.times()[2:4])
    processes = [
        subprocess.Popen(worker_command(ranks, out, size, linear, args), env=env) for out in outs
    ]
    if any([process.wait() != 0 for process in processes]):  # every one waited for
        raise RuntimeError(f"fluid_scaling: a {configuration} run of {size} {linear} failed")
    busy_after, steal_after = _cpu_seconds()
    machine = {  # CPU time others used during the run, and the host took from the cores
        "others_cpu_s": (busy_after - busy) - (sum(os.times()[2:4]) - ours),
        "steal_s": steal_after - steal,
    }
    rows = []
    for copy, out in enumerate(outs):
        (row,) = json.loads(Path(out).read_text())
        os.unlink(out)
        rows.append(
            row | {"configuration": configuration, "copy": copy, "load_before": load} | machine
        )
    return rows


def _spread(values: list[float]) -> dict:
    return {
        "median": statistics.median(values),
        "min": min(values),
        "max": max(values),
        "rounds": values,
    }


def _summary(rows: list[dict], rounds: int, size: str, linear: str) -> dict:
    def pick(round_, configuration):
        return [
            r for r in rows
            if (r["round"], r["size"], r["linear"], r["configuration"])
            == (round_, size, linear, configuration)
        ]  # fmt: skip

    ratios = {"step": [], "assembly": [], "rest": [], "ceiling": [], "solver": []}
    loads, others = [], []
    for round_ in range(rounds):
        (one,), (two,), pair = pick(round_, "1"), pick(round_, "2"), pick(round_, "1+1")
        concurrent = statistics.mean(r["step_s"] for r in pair)
        step = one["step_s"] / (2 * two["step_s"])
        ceiling = one["step_s"] / concurrent
        ratios["step"].append(step)
        ratios["assembly"].append(one["assembly_s"] / (2 * two["assembly_s"]))
        ratios["rest"].append(one["solve_s"] / (2 * two["solve_s"]))
        ratios["ceiling"].append(ceiling)
        ratios["solver"].append(step / ceiling)
        loads.append(two["load_before"])
        others.append(max(r["others_cpu_s"] for r in (one, two, *pair)))
    spreads = {name: _spread(values) for name, values in ratios.items()}
    return {
        "size": size,
        "linear": linear,
        "load_before_2_ranks": loads,
        "others_cpu_s_max": others,
    } | spreads


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["40k", "160k"])
    parser.add_argument("--linear", nargs="+", default=["mumps", "lagged_lu"])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    rows = []
    for size in args.sizes:
        for linear in args.linear:
            for round_ in range(args.rounds):
                shift = round_ % len(CONFIGURATIONS)
                for configuration in CONFIGURATIONS[shift:] + CONFIGURATIONS[:shift]:
                    for row in _run(configuration, size, linear, args):
                        rows.append(row | {"round": round_})
                        print(json.dumps({k: v for k, v in rows[-1].items()
                                          if k != "step_walls_s"}), flush=True)  # fmt: skip
    summary = [
        _summary(rows, args.rounds, size, linear) for size in args.sizes for linear in args.linear
    ]
    for entry in summary:
        print(
            f"{entry['size']} {entry['linear']}: efficiency {entry['step']['median']:.2f} "
            f"({entry['step']['min']:.2f}-{entry['step']['max']:.2f}), ceiling "
            f"{entry['ceiling']['median']:.2f}, solver {entry['solver']['median']:.2f}"
        )
    record = run_header("fluid_scaling", False) | {
        "steps": args.steps, "rounds": args.rounds, "rows": rows, "summary": summary,
        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }  # fmt: skip
    write_results("fluid_scaling.json", record, out=args.out)


if __name__ == "__main__":
    main()
