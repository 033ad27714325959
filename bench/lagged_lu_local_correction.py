"""The prototype of ``SolverConfig.lagged_lu_local`` (fluid/local_correction.py is the built-in
version), measured in the coupled run: the lagged LU of the fluid with an exact solve on the
nodes whose Jacobian rows changed most since the factorisation, in place of the ILU(0)
correction at every stale step, in the bubbling bed's plug (steps 77-100 from
bench/bubbling_bed_late.py's checkpoint of step 75).

    python bench/lagged_lu_local_correction.py [--checkpoint FILE.h5] [--steps 24]
                                               [--variants base,0.3:1:0.3,...] [--out FILE.json]

A variant ``THRESHOLD:LAYERS:CAP`` marks at each Jacobian the nodes whose rows changed by more
than THRESHOLD (relative 2-norm, ``lagged_lu_staleness.changed_nodes``) since the factorised
one, grows the set by LAYERS layers of neighbours, and factorises the current Jacobian on it
(PETSc's LU, as the bench's lagged LU); one application is y = L^-1 b, then y += P S^-1 P^T
(b - J y). When the set holds more than CAP of the nodes, the global LU is refreshed instead,
and after a step of more than 8 FGMRES iterations (the bench's rule otherwise refactorises
after 4). ``base`` is the code as it is. Serial only. The marking (``mark_ms``, reported
apart: about 27 ms) reads both matrices' rows through petsc4py's ``getValuesCSR`` (about 6 ms
each for these BAIJ matrices) and compares them in NumPy; the built-in version reads the
current rows once a step and marks them in one numba pass.

Per variant (one process, each from the same checkpoint): CPU ms per step of the fluid and of
the whole step, factorisations, FGMRES iterations per step, local factorisations and their mean
CPU ms, the marking's mean CPU ms, the mean share of marked nodes. JSON default:
bench/results/lagged_lu_local_correction.json (with the load averages).
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bubbling_bed_late as late  # noqa: E402
import coupled_step as cs  # noqa: E402
from lagged_lu_staleness import changed_nodes  # noqa: E402
from results_path import results_path  # noqa: E402

import fluid.solver as fluid_solver  # noqa: E402

BASE_FACTORISATION = fluid_solver.LaggedFactorisation
MAX_ITS = 8


def local_factorisation(threshold: float, layers: int, cap: float, stats: dict):
    """A LaggedFactorisation class with the local correction (counting into ``stats``)."""

    class LocalCorrection(BASE_FACTORISATION):
        def __init__(self, comm, max_its, ilu=False):
            super().__init__(comm, MAX_ITS, ilu)
            self.local = None

        def setUp(self, pc):  # noqa: N802 (petsc4py's name)
            operator, _ = pc.getOperators()
            self.local = None
            if self.requested or self.matrix is None:
                super().setUp(pc)
                return
            start = time.process_time()
            nodes = changed_nodes(self.matrix, operator, threshold, layers)
            share = len(nodes) / (operator.getSize()[0] // 3)
            marked = time.process_time()
            stats["mark_cpu_s"].append(marked - start)
            stats["share"].append(share)
            if share > cap:
                self.requested = True
                super().setUp(pc)
                return
            cells = PETSc.IS().createBlock(3, nodes.astype(np.int32))
            sub = operator.createSubMatrix(cells, cells)
            ksp = PETSc.KSP().create(operator.getComm())
            ksp.setType("preonly")
            ksp.getPC().setType("lu")
            ksp.getPC().setFactorSolverType("petsc")
            ksp.getPC().setFactorOrdering("nd")
            ksp.setOperators(sub)
            ksp.setUp()
            r, rs, ds = operator.createVecLeft(), sub.createVecLeft(), sub.createVecLeft()
            scatter = PETSc.Scatter().create(r, cells, rs, None)
            self.local = (ksp, scatter, r, rs, ds, operator)
            stats["local_cpu_s"].append(time.process_time() - marked)

        def apply(self, pc, x, y):
            if self.local is None:
                super().apply(pc, x, y)
                return
            ksp, scatter, r, rs, ds, operator = self.local
            self.ksp.solve(x, y)
            operator.mult(y, r)
            r.aypx(-1.0, x)
            scatter.scatter(r, rs, addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
            ksp.solve(rs, ds)
            scatter.scatter(ds, y, addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)

    return LocalCorrection


def run(checkpoint: Path, name: str, steps: int) -> dict:
    stats = {"mark_cpu_s": [], "local_cpu_s": [], "share": []}
    if name == "base":
        fluid_solver.LaggedFactorisation = BASE_FACTORISATION
    else:
        threshold, layers, cap = name.split(":")
        fluid_solver.LaggedFactorisation = local_factorisation(
            float(threshold), int(layers), float(cap), stats
        )
    cs.SOLVER["config"] = cs.solver_config("lagged_petsc_lu:4", False, "single", 1e-3)
    try:
        sim = late._simulation().restore(checkpoint)
        sim.step()  # loads the kernels; not timed
        factorisation = sim.fluid.factorisation
        before, n_factorisations = dict(sim.timer.cpu_seconds), factorisation.factorisations
        load0, start, its = os.getloadavg(), time.process_time(), 0
        for _ in range(steps):
            its += sim.step().fluid.linear_its
        cpu = time.process_time() - start
    finally:
        fluid_solver.LaggedFactorisation = BASE_FACTORISATION
    per_step = {
        key: 1e3 * (value - before.get(key, 0.0)) / steps
        for key, value in sim.timer.cpu_seconds.items()
        if key in cs.TIMERS
    }
    mean = lambda values: float(np.mean(values)) if values else 0.0  # noqa: E731
    return {
        "variant": name,
        "cpu_ms_per_step": 1e3 * cpu / steps,
        "split_cpu_ms_per_step": per_step,
        "factorisations": factorisation.factorisations - n_factorisations,
        "fgmres_iterations_per_step": its / steps,
        "local_factorisations": len(stats["local_cpu_s"]),
        "local_factorisation_cpu_ms": 1e3 * mean(stats["local_cpu_s"]),
        "mark_ms": 1e3 * mean(stats["mark_cpu_s"]),
        "marked_share": mean(stats["share"]),
        "load": [list(load0), list(os.getloadavg())],
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default="/tmp/bubbling_bed_late_75.h5")
    p.add_argument("--start", type=int, default=75)
    p.add_argument("--steps", type=int, default=24)
    p.add_argument("--variants", default="base,0.3:1:0.3,0.3:1:0.45,0.3:2:0.45")
    p.add_argument("--out")
    args = p.parse_args(argv)
    if MPI.COMM_WORLD.size > 1:
        p.error("serial only (the marking reads the matrices on one rank)")
    out = results_path("lagged_lu_local_correction.json", False, args.out)
    checkpoint = Path(args.checkpoint)
    if not checkpoint.exists():
        late._configure()
        late.write_start(checkpoint, args.start)
    runs = []
    for name in args.variants.split(","):
        runs.append(run(checkpoint, name, args.steps))
        print(json.dumps(runs[-1]), flush=True)
    result = {
        "benchmark": "lagged_lu_local_correction",
        "scene": "bench/coupled_step.py bubbling_bed, newton single, lagged_petsc_lu:4, "
        "ksp_rtol 1e-3, serial",
        "steps": [args.start + 2, args.start + 1 + args.steps],
        "runs": runs,
    }
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
