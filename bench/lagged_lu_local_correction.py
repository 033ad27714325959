"""``SolverConfig.lagged_lu_local`` (fluid/local_correction.py) in the coupled run: the bubbling
bed's plug, steps 77-100 from bench/bubbling_bed_late.py's checkpoint of step 75, variants in
one process.

    python bench/lagged_lu_local_correction.py [--checkpoint FILE.h5] [--steps 24]
                                               [--variants base,after_ilu,always]
                                               [--out FILE.json]

Variants (``--newton single``, PETSc's LU lagged, ``ksp_rtol`` 1e-3, as bench/coupled_step.py):

- ``base``: the ILU(0) correction, refactorised after a step of more than 4 iterations
  (``lagged_petsc_lu:4``);
- ``after_ilu``: the same, the local correction (0.3) taking over where the ILU fails
  (``lagged_petsc_lu:4:0.3``, the bench's setting);
- ``always``: the local correction from the start, ILU off, refactorised after more than 8
  iterations (``lagged_petsc_lu:8:0.3`` with ``lagged_lu_ilu`` off).

Per variant: CPU ms per step of the whole step and of its parts, factorisations, local
factorisations, FGMRES iterations per step. JSON default:
bench/results/lagged_lu_local_correction.json (with the load averages).
"""

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bubbling_bed_late as late  # noqa: E402
import coupled_step as cs  # noqa: E402
from results_path import results_path  # noqa: E402

VARIANTS = {
    "base": ("lagged_petsc_lu:4", True),
    "after_ilu": ("lagged_petsc_lu:4:0.3", True),
    "always": ("lagged_petsc_lu:8:0.3", False),
}


def run(checkpoint: Path, name: str, steps: int) -> dict:
    linear, ilu = VARIANTS[name]
    config = cs.solver_config(linear, False, "single", 1e-3)
    cs.SOLVER["config"] = dataclasses.replace(config, lagged_lu_ilu=ilu)
    sim = late._simulation().restore(checkpoint)
    sim.step()  # loads the kernels; not timed
    lagged = sim.fluid.factorisation
    before = dict(sim.timer.cpu_seconds)
    counts = lagged.factorisations, lagged.local_factorisations
    load0, start, its = os.getloadavg(), time.process_time(), 0
    for _ in range(steps):
        its += sim.step().fluid.linear_its
    cpu = time.process_time() - start
    return {
        "variant": name,
        "linear": linear,
        "ilu": ilu,
        "cpu_ms_per_step": 1e3 * cpu / steps,
        "split_cpu_ms_per_step": {
            key: 1e3 * (sim.timer.cpu_seconds[key] - before.get(key, 0.0)) / steps
            for key in cs.TIMERS
        },
        "factorisations": lagged.factorisations - counts[0],
        "local_factorisations": lagged.local_factorisations - counts[1],
        "fgmres_iterations_per_step": its / steps,
        "load": [list(load0), list(os.getloadavg())],
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default="/tmp/bubbling_bed_late_75.h5")
    p.add_argument("--start", type=int, default=75)
    p.add_argument("--steps", type=int, default=24)
    p.add_argument("--variants", default="base,after_ilu,always")
    p.add_argument("--out")
    args = p.parse_args(argv)
    names = args.variants.split(",")
    unknown = [name for name in names if name not in VARIANTS]
    if unknown:
        p.error(f"--variants: each one of {', '.join(VARIANTS)} (got {unknown})")
    if MPI.COMM_WORLD.size > 1:
        p.error("serial only (PETSc's own LU, as the bench's lagged LU)")
    out = results_path("lagged_lu_local_correction.json", False, args.out)
    checkpoint = Path(args.checkpoint)
    if not checkpoint.exists():
        late._configure()
        late.write_start(checkpoint, args.start)
    runs = []
    for name in names:
        runs.append(run(checkpoint, name, args.steps))
        print(json.dumps(runs[-1]), flush=True)
    result = {
        "benchmark": "lagged_lu_local_correction",
        "scene": "bench/coupled_step.py bubbling_bed, newton single, ksp_rtol 1e-3, serial",
        "steps": [args.start + 2, args.start + 1 + args.steps],
        "runs": runs,
    }
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
