"""The dam-break front against Martin & Moyce (1952): what moves it (issue #22, point 4).

Runs ``demos/dam_break.py`` (one rank, each run after the other) with the settings below and
records, from each summary, the front's mean and largest relative difference from Table 2 of
Martin & Moyce from T = 1 on, the delay of the simulated clock that best fits it
(``coupling.scenes.dam_break.fitted_shift``), the same for the column's height (Table 6), the
range of a, the steps and the wall time.

    python bench/dam_break_front.py [--runs default,cells8,cells32,...] [--out PATH]

Runs (``--set`` values on the default scene; see RUNS): the mesh (8, 16, 32 cells per a), a
no-slip floor, the discontinuity capturing halved, the Courant target halved, backward Euler
against BDF2. Writes bench/results/dam_break_front.json.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results_path import write_results

ROOT = Path(__file__).resolve().parent.parent
#: name -> --set values
RUNS = {
    "default": [],
    "cells8": ["case.cells_per_a=8"],
    "cells32": ["case.cells_per_a=32"],
    "no_slip_floor": ['fluid.boundaries.bottom.kind="no_slip"'],
    "no_slip_floor_cells8": ['fluid.boundaries.bottom.kind="no_slip"', "case.cells_per_a=8"],
    "no_slip_floor_cells32": ['fluid.boundaries.bottom.kind="no_slip"', "case.cells_per_a=32"],
    "no_slip_walls": [f'fluid.boundaries.{b}.kind="no_slip"' for b in ("bottom", "left", "right")],
    "dc_scale_1": ["fluid.stabilisation.dc_scale=1.0"],
    "cfl_0.2": ["case.cfl=0.2"],
    "bdf2": ['fluid.time.scheme="bdf2"'],
}


def run(name: str) -> dict:
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "run"
        command = [sys.executable, str(ROOT / "demos" / "dam_break.py"), "--out", str(out)]
        for value in RUNS[name]:
            command += ["--set", value]
        wall = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - wall
        if done.returncode != 0:
            return {"name": name, "failed": done.stderr[-2000:]}
        summary = json.loads((out / "summary.json").read_text())
    keys = ("front_against_experiment", "front_fitted_delay", "height_against_experiment",
            "a_extremes", "water_drift", "steps")  # fmt: skip
    return (
        {"name": name, "sets": RUNS[name], "wall_s": wall}
        | {k: summary[k] for k in keys}
        | {
            "front": summary["front"][:: max(1, len(summary["front"]) // 200)],
        }
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default=",".join(RUNS))
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    results = []
    for name in args.runs.split(","):
        load = os.getloadavg()[0]
        results.append(run(name) | {"load_before": load})
        r = results[-1]
        print(json.dumps({k: v for k, v in r.items() if k != "front"}), flush=True)
    record = {"benchmark": "dam_break_front", "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ",
              time.gmtime()), "results": results}  # fmt: skip
    write_results("dam_break_front.json", record, out=args.out)


if __name__ == "__main__":
    main()
