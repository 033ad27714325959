"""Where a benchmark writes its JSON: ``bench/results/NAME`` (committed), or
``bench/results/quick/NAME`` (ignored by git) for a ``--quick`` run, so that a quick check never
overwrites the measured results; an explicit path wins over both. Also the fields every
benchmark's JSON opens with, and the command line that runs a worker on N MPI ranks."""

import json
import platform
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
QUICK = RESULTS / "quick"


def results_path(name: str, quick: bool, out: str | Path | None = None) -> Path:
    """The file to write (its folder created)."""
    path = Path(out) if out else (QUICK if quick else RESULTS) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def run_header(benchmark: str, quick: bool) -> dict:
    """The fields a benchmark's JSON opens with: its name, whether it was a quick run, the
    machine and processor, the DOLFINx version and the UTC date."""
    import dolfinx  # (after the benchmark's own imports: dolfinx_solver comes first)

    return {
        "benchmark": benchmark,
        "quick": quick,
        "machine": platform.node(),
        "processor": platform.processor() or platform.machine(),
        "dolfinx": dolfinx.__version__,
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def write_results(name: str, record: dict, quick: bool = False, out=None) -> Path:
    """Write ``record`` as indented JSON to ``results_path(name, quick, out)`` and say where."""
    path = results_path(name, quick, out)
    path.write_text(json.dumps(record, indent=1) + "\n")
    print(f"written {path}")
    return path


def python_on_ranks(ranks: int, *arguments) -> list[str]:
    """The command line that runs this Python with ``arguments`` on ``ranks`` MPI ranks, by the
    ``mpiexec`` of its own environment (the venv's, from the mpich wheel)."""
    mpiexec = Path(sys.executable).parent / "mpiexec"
    return [str(mpiexec), "-n", str(ranks), sys.executable, *map(str, arguments)]
