"""The fluid's parallel efficiency on 1 and 2 ranks, the machine's load recorded (issue #21, 5).

The rows of bench/fluid_step.py (the same worker: a unit box, air entering water through a
bottom inlet, two fluids, about 40k and 160k triangles, 2 warm-up steps then ``--steps`` steps,
the step split into the Newton loop's assembly and the rest), run in rounds that alternate the
rank counts, each in its own ``mpiexec``, with the 1-minute load average read before and after
each run. Efficiency is t_1 / (2 t_2) per round. On the 2-core machines a load above 1 before a
2-rank run means another process shares the cores, and that round's figures mean nothing.

    python bench/fluid_scaling.py [--sizes 40k 160k] [--linear mumps lagged_lu] [--rounds 2]
        [--steps 10] [--out PATH]

Writes bench/results/fluid_scaling.json.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

try:
    import dolfinx_solver  # noqa: F401  (MPI before dolfinx, for the PyPI wheel)
except ImportError:  # Debian's dolfinx has no such module
    pass
from results_path import run_header, write_results

HERE = Path(__file__).resolve().parent


def _run(ranks: int, args) -> list[dict]:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as handle:
        out = handle.name
    command = [
        str(Path(sys.executable).parent / "mpiexec"), "-n", str(ranks), sys.executable,
        str(HERE / "fluid_step.py"), "--worker-out", out, "--steps", str(args.steps),
        "--sizes", *args.sizes, "--fluids", *map(str, args.fluids), "--linear", *args.linear,
    ]  # fmt: skip
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    load = os.getloadavg()[0]
    subprocess.run(command, check=True, env=env)
    rows = json.loads(Path(out).read_text())
    os.unlink(out)
    after = os.getloadavg()[0]
    return [row | {"load_before": load, "load_after": after} for row in rows]


def _key(row):
    return row["round"], row["size"], row["fluids"], row["linear"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["40k", "160k"])
    parser.add_argument("--fluids", type=int, nargs="+", default=[2])
    parser.add_argument("--linear", nargs="+", default=["mumps", "lagged_lu"])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    rows = []
    for round_ in range(args.rounds):
        for ranks in (1, 2) if round_ % 2 == 0 else (2, 1):
            for row in _run(ranks, args):
                rows.append(row | {"round": round_})
                print(json.dumps(rows[-1]), flush=True)
    efficiency = []
    for round_ in range(args.rounds):
        for size in args.sizes:
            for fluids in args.fluids:
                for linear in args.linear:
                    key = (round_, size, fluids, linear)
                    pick = {r["ranks"]: r for r in rows if _key(r) == key}
                    one, two = pick[1], pick[2]
                    efficiency.append({
                        "round": round_, "size": size, "fluids": fluids, "linear": linear,
                        "step": one["step_s"] / (2 * two["step_s"]),
                        "assembly": one["assembly_s"] / (2 * two["assembly_s"]),
                        "rest": one["solve_s"] / (2 * two["solve_s"]),
                        "load_before_2_ranks": two["load_before"],
                    })  # fmt: skip
    record = run_header("fluid_scaling", False) | {
        "steps": args.steps, "rows": rows, "efficiency": efficiency,
        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }  # fmt: skip
    write_results("fluid_scaling.json", record, out=args.out)


if __name__ == "__main__":
    main()
