"""Gas under a bed layer against the layer's capillary entry pressure (fluid/bed_capillarity.py).

The column of tests/test_fluid_bed_capillarity.py: 1 m of fluid, a layer of porosity 0.4 between
0.3 and 0.7 m, drag K = 2e3 kg m^-3 s^-1 everywhere, no gravity; gas has entered the layer's first
4 cells and is held at ``ratio`` times the layer's front pressure (the closure's jump across a
front from S_w = 0 to 1) above the outlet. Per law, discontinuity-capturing scale, mesh and
ratio, over 10 s at dt = 0.05 s: the final mean speed against the Darcy speed of a 5 % excess, the
front's displacement, and for ratios above 1 the threshold fitted from the steady speed
(ratio - v R / front pressure, R the column's resistance).

    python bench/bed_capillarity_threshold.py [--laws entry,brooks_corey] [--dc 0.5,2]
        [--rows 50,100] [--ratios 0.9,0.95,1.05,1.1] [--out PATH]

Writes bench/results/bed_capillarity_threshold.json.
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

try:
    import dolfinx_solver  # noqa: F401  (MPI before dolfinx, for the PyPI wheel)
except ImportError:  # Debian's dolfinx has no such module
    pass
from mpi4py import MPI
from results_path import run_header, write_results

from fluid.solver import FluidSolverError

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_fluid_bed_capillarity import (  # noqa: E402  # noqa: E402
    BROOKS_COREY,
    ENTRY,
    PHI,
    SIGMA,
    BedCapillarity,
    layer_invasion,
)

LAWS = {"entry": ENTRY, "brooks_corey": BROOKS_COREY}


def run(law: str, dc_scale: float, rows: int, ratio: float) -> dict:
    closure = LAWS[law]
    threshold = BedCapillarity(closure, SIGMA, True).front_pressure(PHI)
    wall = time.perf_counter()
    try:
        start, end, speeds, resistance = layer_invasion(closure, ratio, dc_scale, rows)
    except FluidSolverError as error:  # recorded: a fixed step, no adaptivity to retry
        return {"law": law, "dc_scale": dc_scale, "rows": rows, "ratio": ratio,
                "failure": str(error)}  # fmt: skip
    wall = time.perf_counter() - wall
    excess_speed = 0.05 * threshold / resistance
    steady = float(speeds[-50:].mean())
    record = {
        "law": law, "dc_scale": dc_scale, "rows": rows, "ratio": ratio,
        "front_pressure_Pa": threshold, "resistance_Pa_s_per_m": resistance,
        "final_speed_over_5pc_excess_speed": float(speeds[-1]) / excess_speed,
        "early_speed_over_5pc_excess_speed": float(speeds[:20].mean()) / excess_speed,
        "front_displacement_cells": (end - start) * rows,
        "wall_s": wall,
    }  # fmt: skip
    if ratio > 1:
        record["fitted_threshold_over_front_pressure"] = ratio - steady * resistance / threshold
    return record


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laws", default="entry,brooks_corey")
    parser.add_argument("--dc", default="0.5,2", help="stabilisation.dc_scale values")
    parser.add_argument("--rows", default="50,100")
    parser.add_argument("--ratios", default="0.9,0.95,1.05,1.1")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    load = os.getloadavg()[0]
    results = []
    rows = [int(r) for r in args.rows.split(",")]
    for law in args.laws.split(","):
        for dc in (float(d) for d in args.dc.split(",")):
            for n in rows:
                for ratio in (float(r) for r in args.ratios.split(",")):
                    results.append(run(law, dc, n, ratio))
                    if MPI.COMM_WORLD.rank == 0:
                        print(json.dumps(results[-1]), flush=True)
    if MPI.COMM_WORLD.rank == 0:
        record = run_header("bed_capillarity_threshold", False) | {
            "ranks": MPI.COMM_WORLD.size, "load_before": load, "load_after": os.getloadavg()[0],
            "results": results,
        }  # fmt: skip
        write_results("bed_capillarity_threshold.json", record, out=args.out)


if __name__ == "__main__":
    main()
