"""A window of the paper's air injection (``case.preset=paper``): its bed made (or read from
its bed file), then ``--steps`` fluid steps; the time per step and its split, and what the full
1.5 s would take at that rate.

    python bench/paper_window.py [--steps 25] [--quick] [--out PATH] [--set KEY=VALUE ...]

The bed file is the preset's (``out/beds/air_injection_paper.h5``, made on the first run and
timed then as ``bed_seconds``). ``--quick``: 3 steps. One rank; run it on an idle machine (the
JSON records the load before and after).
"""

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import dolfinx_solver  # noqa: F401  (MPI before dolfinx, for the PyPI wheel)
from results_path import results_path, run_header

from coupling.cli import demo_main
from coupling.scenes import air_injection

T_END = 1.5  # s, the paper's run
ROOT = Path(__file__).resolve().parent.parent


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=25)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default=None)
    parser.add_argument("--set", action="append", default=[], help="case.KEY=VALUE, as the demo")
    args = parser.parse_args()
    steps = 3 if args.quick else args.steps
    case = air_injection.Case(preset="paper").resolved()
    bed = ROOT / case.bed_file
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as folder:
        argv = ["--out", str(Path(folder) / "run"), "--set", "case.preset=\"paper\"",
                "--set", f"case.t_end={steps * case.dt!r}", "--set", f'case.bed_file="{bed}"',
                "--set", "case.snapshots=1", "--set", "output.grains=false"]  # fmt: skip
        for item in args.set:
            argv += ["--set", item]
        made = not bed.exists()
        c0 = time.perf_counter()
        summary = demo_main(air_injection.Case, air_injection.build_scene,
                            air_injection.simulate, argv=argv)  # fmt: skip
        wall = time.perf_counter() - c0
    timings = summary["timings"]
    bed_seconds = timings.get("initialise/grains", {}).get("seconds", 0.0)
    stepping = sum(
        v["seconds"] for k, v in timings.items()
        if isinstance(v, dict) and not k.startswith("initialise") and k != "output"
    )  # fmt: skip
    per_step = stepping / summary["steps"]
    record = run_header("paper_window", args.quick) | {
        "scene": "air_injection, preset paper",
        "grains": summary["grains_initial"],
        "steps": summary["steps"],
        "dt_s": case.dt,
        "bed_made_in_this_run": made,
        "bed_seconds": bed_seconds if made else None,
        "wall_s": wall,
        "seconds_per_step": per_step,
        "split_seconds_per_step": {
            k: v["seconds"] / summary["steps"]
            for k, v in timings.items()
            if isinstance(v, dict) and not k.startswith("initialise")
        },
        "projected_full_run_minutes": per_step * round(T_END / case.dt) / 60.0,
        "gauss_seidel_mean": summary["gauss_seidel_mean"],
        "gauss_seidel_cap_hits": summary["gauss_seidel_cap_hits"],
        "newton_mean": summary["newton_mean"],
        "load_before": load,
        "load_after": os.getloadavg()[0],
    }
    path = results_path("paper_window.json", args.quick, args.out)
    path.write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps(record, indent=2))
    print(f"written {path}")


if __name__ == "__main__":
    main()
