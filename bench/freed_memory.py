"""The fluid step with and without freed memory kept for reuse (fluid/memory.py), A/B.

The two-fluid rows of bench/fluid_step.py (the worker of bench/fluid_scaling.py) on 1 and 2
ranks, each run in its own ``mpiexec`` with ``SPARGE_KEEP_FREED_MEMORY=0`` (glibc's default
allocator: large blocks mapped and unmapped at every factorisation) and ``1`` (kept), the two
alternating in each round. Per run: the step time, the minor page faults and the system CPU
time of its processes over the whole run (set-up and warm-up included), from
``getrusage(RUSAGE_CHILDREN)``, and the largest rank's peak resident size (the price of keeping
freed memory). The ratio kept / default per round, and its median over them.

    python bench/freed_memory.py [--sizes 40k] [--linear mumps lagged_lu] [--ranks 1 2]
        [--rounds 3] [--steps 6] [--out PATH]

Writes bench/results/freed_memory.json.
"""

import argparse
import json
import os
import resource
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

try:
    import dolfinx_solver  # noqa: F401  (MPI before dolfinx, for the PyPI wheel)
except ImportError:  # Debian's dolfinx has no such module
    pass
from fluid_scaling import worker_command
from results_path import run_header, write_results


def _run(ranks: int, size: str, linear: str, keep: bool, args) -> dict:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as handle:
        out = handle.name
    env = dict(
        os.environ,
        OPENBLAS_NUM_THREADS="1",
        OMP_NUM_THREADS="1",
        SPARGE_KEEP_FREED_MEMORY="1" if keep else "0",
    )
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load = os.getloadavg()[0]
    subprocess.run(worker_command(ranks, out, size, linear, args), check=True, env=env)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    (row,) = json.loads(Path(out).read_text())
    os.unlink(out)
    return row | {
        "keep_freed_memory": keep,
        "minor_faults": after.ru_minflt - before.ru_minflt,
        "system_s": after.ru_stime - before.ru_stime,
        "user_s": after.ru_utime - before.ru_utime,
        "load_before": load,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["40k"])
    parser.add_argument("--linear", nargs="+", default=["mumps", "lagged_lu"])
    parser.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    rows, summary = [], []
    for size in args.sizes:
        for linear in args.linear:
            for ranks in args.ranks:
                ratios = {"step": [], "minor_faults": [], "system_s": [], "peak_rss_mib": []}
                for round_ in range(args.rounds):
                    pair = {}
                    for keep in (False, True) if round_ % 2 == 0 else (True, False):
                        pair[keep] = _run(ranks, size, linear, keep, args) | {"round": round_}
                        rows.append(pair[keep])
                        print(json.dumps({k: v for k, v in rows[-1].items()
                                          if k != "step_walls_s"}), flush=True)  # fmt: skip
                    for name in ratios:
                        key = "step_s" if name == "step" else name
                        ratios[name].append(pair[True][key] / pair[False][key])
                entry = {"size": size, "linear": linear, "ranks": ranks} | {
                    f"{name}_kept_over_default": {"median": statistics.median(v), "rounds": v}
                    for name, v in ratios.items()
                }
                summary.append(entry)
                print(
                    f"{size} {linear} {ranks} rank(s): step {statistics.median(ratios['step']):.2f}"
                    f", faults {statistics.median(ratios['minor_faults']):.2f}, system time "
                    f"{statistics.median(ratios['system_s']):.2f}, peak resident size "
                    f"{statistics.median(ratios['peak_rss_mib']):.2f} (kept / default)"
                )
    record = run_header("freed_memory", False) | {
        "steps": args.steps, "rounds": args.rounds, "rows": rows, "summary": summary,
        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }  # fmt: skip
    write_results("freed_memory.json", record, out=args.out)


if __name__ == "__main__":
    main()
