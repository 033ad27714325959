"""The distributed grain solver's block size (sweeps per exchange) on 1, 2 and 3 ranks
(issue #21, points 1 and 2): exchanges, cap hits, time and accuracy of the ``column`` and
``deposit`` scenes of ``grains.distributed_scenes``, each rank count in its own ``mpiexec``, the
1-minute load average read before and after each run. On the 2-core machines, 3 ranks are
oversubscribed: their times mean nothing, their counts and accuracy do.

    python bench/grains_distributed.py [--ranks 1 2 3] [--blocks 1 3 10 30 0]
        [--blocks-oversubscribed 3 10 30] [--quick] [--out PATH]

``--blocks 0`` is a block run to local convergence; rank counts above the machine's cores run
``--blocks-oversubscribed`` only (1-sweep blocks there take many minutes). Writes
bench/results/grains_distributed.json.
"""

import argparse
import json
import os
import subprocess
import tempfile
from pathlib import Path

try:
    import dolfinx_solver  # noqa: F401  (MPI before dolfinx, for the PyPI wheel)
except ImportError:  # Debian's dolfinx has no such module
    pass
from results_path import python_on_ranks, run_header, write_results

WORKER = """
import json, sys
from mpi4py import MPI
from grains import distributed_scenes as scenes
world = MPI.COMM_WORLD
block = int(sys.argv[2]) or None
quick = sys.argv[3] == "1"
rows = []
rows.append(dict(scene="column", block_sweeps=block,
                 **scenes.column(world, n=20 if quick else 100, steps=50 if quick else 200,
                                 block_sweeps=block)))
rows.append(dict(scene="deposit", block_sweeps=block,
                 **scenes.deposit(world, steps=200 if quick else 800, block_sweeps=block)))
if world.rank == 0:
    json.dump(rows, open(sys.argv[1], "w"))
"""


def _run(ranks: int, block: int, quick: bool) -> list[dict]:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as handle:
        out = handle.name
    command = python_on_ranks(ranks, "-c", WORKER, out, block)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    load = os.getloadavg()[0]
    subprocess.run([*command, "1" if quick else "0"], check=True, env=env)
    rows = json.loads(Path(out).read_text())
    os.unlink(out)
    after = os.getloadavg()[0]
    return [row | {"load_before": load, "load_after": after} for row in rows]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ranks", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--blocks", type=int, nargs="+", default=[1, 3, 10, 30, 0])
    parser.add_argument("--blocks-oversubscribed", type=int, nargs="+", default=[3, 10, 30])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out")
    args = parser.parse_args()
    rows = []
    for ranks in args.ranks:
        blocks = args.blocks if ranks <= os.cpu_count() else args.blocks_oversubscribed
        for block in blocks if ranks > 1 else [0]:
            for row in _run(ranks, block, args.quick):
                rows.append(row)
                print(json.dumps(row))
    record = run_header("grains_distributed", args.quick) | {"rows": rows}
    write_results("grains_distributed.json", record, args.quick, args.out)


if __name__ == "__main__":
    main()
