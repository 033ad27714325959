"""A/B of the Gauss-Seidel over-relaxation (``GaussSeidelConfig.relaxation``) on
bench/coupled_step.py's two scenes and window (2 warm-up steps, 30 timed), alternating in
this one process, sparge only:

    python bench/bubbling_bed_late_ab.py [--omegas 1.0,1.4] [--rounds 3] [--steps 30]
                                         [--scenes depot,bubbling_bed] [--out FILE.json]

Each round measures every scene with every omega in turn (coupled_step.measure, with
``--newton single --linear lagged_petsc_lu --ksp-rtol 1e-3``); omega is set on the grain
solver as it is built. The JSON (default bench/results/bubbling_bed_late_ab.json) has each
run's CPU ms per step (total and split), sub-steps, and the medians over rounds of the
per-round CPU ratios omega / first omega, with the load averages.
"""

import argparse
import json
import logging
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import coupled_step as cs  # noqa: E402
from results_path import results_path  # noqa: E402

from grains import solver as grain_solver  # noqa: E402

OMEGA = {"value": None}
_init = grain_solver.GrainSolver.__init__


def _init_with_omega(self, *args, **kwargs):
    _init(self, *args, **kwargs)
    if OMEGA["value"] is not None:
        self.relaxation = OMEGA["value"]


grain_solver.GrainSolver.__init__ = _init_with_omega


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--omegas", default="1.0,1.4")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--scenes", default="depot,bubbling_bed")
    p.add_argument("--out")
    args = p.parse_args(argv)
    logging.disable(logging.WARNING)
    cs.SOLVER["config"] = cs.solver_config("lagged_petsc_lu", False, "single", 1e-3)
    omegas = [float(w) for w in args.omegas.split(",")]
    scenes = args.scenes.split(",")
    runs = []
    for rnd in range(args.rounds):
        for name in scenes:
            for omega in omegas:
                OMEGA["value"] = omega
                load = os.getloadavg()
                r = cs.measure(name, args.steps, warmup=2, quick=False)
                r |= {"scene": name, "omega": omega, "round": rnd, "load": list(load)}
                runs.append(r)
                c = r["cpu_ms_per_step"]
                print(name, omega, rnd, json.dumps(c), r["grain_substeps_mean"], flush=True)
    summary = {}
    for name in scenes:
        first = {r["round"]: r for r in runs if r["scene"] == name and r["omega"] == omegas[0]}
        for omega in omegas[1:]:
            rs = [r for r in runs if r["scene"] == name and r["omega"] == omega]
            ratios = {
                k: [r["cpu_ms_per_step"][k] / first[r["round"]]["cpu_ms_per_step"][k] for r in rs]
                for k in ("total", "contacts")
            }
            summary[f"{name} omega {omega} / {omegas[0]}"] = {
                k: {"median": float(np.median(v)), "rounds": v} for k, v in ratios.items()
            }
        for omega in omegas:
            rs = [r for r in runs if r["scene"] == name and r["omega"] == omega]
            summary[f"{name} omega {omega} median cpu ms"] = {
                k: float(np.median([r["cpu_ms_per_step"][k] for r in rs]))
                for k in rs[0]["cpu_ms_per_step"]
            }
    out = results_path("bubbling_bed_late_ab.json", False, args.out)
    out.write_text(json.dumps({"runs": runs, "summary": summary}, indent=1) + "\n")
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
