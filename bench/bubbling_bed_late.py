"""The bubbling bed's late phase (the gas lifts the bed as a plug that runs into the grains
above it): the cost of steps 76-100 from a checkpoint of step 75, variants side by side.

    python bench/bubbling_bed_late.py [--checkpoint FILE.h5] [--start 75] [--steps 25]
                                      [--rounds 2] [--variants base,half,...] [--out FILE.json]

The checkpoint (written once if missing: steps 1-75 of bench/coupled_step.py's bubbling bed,
``--newton single --linear lagged_petsc_lu --ksp-rtol 1e-3``) is restored for every run; the
variants run alternately, round after round, in this one process. Variants:

- ``base``: the code as it is;
- ``sub<F>``: grain sub-steps from dt * speed <= F * alert (``coupling.coupled``'s
  ``_grain_substeps`` uses F = 0.25), e.g. ``sub0.45``;
- ``alert<A>``: the grain solver's alert distance A radii (0.5 by default), e.g. ``alert1``
  (combine with an ``sub``, e.g. ``alert1+sub0.25``);
- ``relax<W>``: the Gauss-Seidel over-relaxation omega = W (``GaussSeidelConfig.relaxation``),
  e.g. ``relax1`` for plain Gauss-Seidel.

Per run: CPU ms per step (total and contacts), grain sub-steps per step, Gauss-Seidel sweeps
and CG iterations per sub-step, the largest last-sweep residual against the tolerance, cap
hits, and the largest grain position difference against the first variant's first run at
the end [m, and in radii]. The JSON (default bench/results/bubbling_bed_late.json) also has
the load averages before and after each run.
"""

import argparse
import json
import logging
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).resolve().parent))
import coupled_step as cs  # noqa: E402
from results_path import results_path  # noqa: E402

from coupling import coupled  # noqa: E402
from coupling.coupled import CoupledSimulation  # noqa: E402


def _configure():
    cs.SOLVER["config"] = cs.solver_config("lagged_petsc_lu", False, "single", 1e-3)


def _simulation():
    scene, state = cs.bubbling_bed(False)
    return CoupledSimulation(scene, MPI.COMM_WORLD, grains=state)


def write_start(path: Path, steps: int) -> None:
    sim = _simulation().initialise()
    for _ in range(steps):
        sim.step()
    sim.write_checkpoint(path)


def _variant(sim, name):
    """Apply variant ``name`` to ``sim``; returns the sub-step factor to use."""
    factor = 0.25
    for part in name.split("+"):
        if part == "base":
            continue
        if part.startswith("sub"):
            factor = float(part[3:])
        elif part.startswith("relax"):
            sim.grain_solver.relaxation = float(part[5:])
        elif part.startswith("alert"):
            gs = sim.grain_solver
            gs.alert = float(part[5:]) * float(sim.state.r.min())
            gs.invalidate()
        else:
            raise ValueError(f"variant: unknown part {part!r}")
    return factor


def run(path: Path, name: str, steps: int):
    sim = _simulation().restore(path)
    factor = _variant(sim, name)
    gs = sim.grain_solver
    if factor != 0.25:

        def substeps(dt, n_sub, fluid_at_grains, sim=sim):
            speed = sim._contact_free_speed(dt, fluid_at_grains)
            needed = math.ceil(dt * speed / (factor * sim.grain_solver.alert))
            return int(min(max(n_sub, needed), coupled.MAX_GRAIN_SUBSTEPS))

        sim._grain_substeps = substeps
    stats = []
    orig = gs.step

    def step(*a, **k):
        s = orig(*a, **k)
        stats.append(s)
        return s

    gs.step = step
    load0 = os.getloadavg()
    c0 = time.process_time()
    subs = []
    for _ in range(steps):
        n0 = len(stats)
        sim.step()
        subs.append(len(stats) - n0)
    cpu = time.process_time() - c0
    t_contacts = sum(s.cpu_time_gauss_seidel + s.cpu_time_detection for s in stats)
    tol = gs.tolerance
    return {
        "variant": name,
        "cpu_ms_per_step": 1e3 * cpu / steps,
        "contacts_gs_detection_cpu_ms_per_step": 1e3 * t_contacts / steps,
        "substeps_per_step": float(np.mean(subs)),
        "sweeps_per_substep": float(np.mean([s.iterations for s in stats])),
        "cg_per_substep": float(np.mean([s.cg_iterations for s in stats])),
        "redetections": int(sum(s.redetected for s in stats)),
        "contacts_mean": float(np.mean([s.contacts for s in stats])),
        "max_residual": float(max(s.residual for s in stats)),
        "tolerance": tol,
        "cap_hits": int(sum(s.cap_hit for s in stats)),
        "grains": int(sim.state.n),
        "load": [list(load0), list(os.getloadavg())],
        "_x": sim.state.x.copy(),
    }


def summarise(runs, variants):
    """Medians over rounds, and the per-round CPU ratios against the first variant."""
    summary = {}
    first = {r["round"]: r for r in runs if r["variant"] == variants[0]}
    for name in variants:
        rs = [r for r in runs if r["variant"] == name]
        entry = {
            "median_cpu_ms_per_step": float(np.median([r["cpu_ms_per_step"] for r in rs])),
            "median_contacts_cpu_ms_per_step": float(
                np.median([r["contacts_gs_detection_cpu_ms_per_step"] for r in rs])
            ),
        }
        if name != variants[0]:
            for key, label in (
                ("cpu_ms_per_step", "total"),
                ("contacts_gs_detection_cpu_ms_per_step", "contacts"),
            ):
                ratios = [r[key] / first[r["round"]][key] for r in rs if r["round"] in first]
                entry[f"{label}_ratio_vs_{variants[0]}"] = {
                    "median": float(np.median(ratios)),
                    "rounds": ratios,
                }
        summary[name] = entry
    return summary


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default="/tmp/bubbling_bed_late_75.h5")
    p.add_argument("--start", type=int, default=75)
    p.add_argument("--steps", type=int, default=25)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--variants", default="base,sub0.45")
    p.add_argument("--out")
    args = p.parse_args(argv)
    logging.disable(logging.WARNING)
    _configure()
    path = Path(args.checkpoint)
    if not path.exists():
        write_start(path, args.start)
    out = results_path("bubbling_bed_late.json", False, args.out)
    runs, ref = [], None
    for rnd in range(args.rounds):
        for name in args.variants.split(","):
            r = run(path, name, args.steps)
            x = r.pop("_x")
            if ref is None:
                ref = x
            if x.shape == ref.shape:
                r["max_dx_vs_first_m"] = float(np.abs(x - ref).max())
            r["round"] = rnd
            runs.append(r)
            print(json.dumps(r), flush=True)
    summary = summarise(runs, args.variants.split(","))
    result = {
        "command": "python bench/bubbling_bed_late.py " + " ".join(argv or sys.argv[1:]),
        "start_step": args.start,
        "steps": args.steps,
        "runs": runs,
        "summary": summary,
    }
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
