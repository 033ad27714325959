"""How many steps a lagged LU of the fluid Jacobian serves in the bubbling bed's plug phase, and
what the alternatives cost there (the fluid's share of issue #6's long-run gap).

    python bench/lagged_lu_staleness.py [--checkpoint FILE.h5] [--start 75] [--steps 5]
                                        [--out FILE.json]

From the checkpoint of bench/bubbling_bed_late.py (step 75, written once if missing), runs
``--steps`` coupled steps (bench/coupled_step.py's bubbling bed as bubbling_bed_late.py runs it:
``--newton single --linear lagged_petsc_lu --ksp-rtol 1e-3``) and keeps each step's Jacobian J_k
and residual F_k (at the step's start: the system of its one Newton iteration). Then, on those
systems, offline:

- ``staleness``: FGMRES iterations (rtol 1e-3, as the bench) for J_k with the production
  preconditioner (``fluid.solver.LaggedFactorisation``: the LU of J_b, then one ILU(0)
  correction with J_k), for each base b and each k;
- ``extrapolated``: the same with the LU of 2 J_b - J_(b-1) (the entries extrapolated one step
  ahead, to centre the factorisation on the steps it serves);
- ``factorisation``: numeric LU and one solve (ms, medians of 3 and 5), PETSc's LU (nd ordering)
  and MUMPS (its default ordering, AMD and PORD);
- ``local_correction``: the LU of J_b (the first step) followed, instead of the ILU(0), by an
  exact solve on the nodes whose Jacobian rows changed most since J_b: relative 2-norm change of
  a node's rows above ``threshold``, grown by ``layers`` layers of neighbours; iterations, the
  share of the nodes, the CPU ms of that local LU (MUMPS) and the update's relative error
  against an exact solve, for each k (``fluid.local_correction`` is the built-in version);
- ``fieldsplit``: the Schur-complement preconditioner with GAMG on the pressure
  (``SolverConfig.linear = "fieldsplit"``'s options, full factorisation), iterations, CPU ms
  (set-up and solve) and the relative error of the update against an exact solve, next to the
  lagged LU's error at the same rtol.

The JSON (default bench/results/lagged_lu_staleness.json) records the load averages: its CPU
times compare within one run only.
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
from coupled_step import PETSC_LU  # noqa: E402
from results_path import results_path  # noqa: E402

from fluid.local_correction import LocalSolve  # noqa: E402
from fluid.local_correction import changed_nodes as _changed_nodes  # noqa: E402
from fluid.options import default_options  # noqa: E402
from fluid.solver import LaggedFactorisation  # noqa: E402

RTOL = 1e-3
FIELDSPLIT_FULL = {"pc_fieldsplit_schur_fact_type": "full"}


def collect(checkpoint: Path, steps: int):
    """The simulation (its communicator must outlive the copies) and the (J_k, F_k) of
    ``steps`` coupled steps after the checkpoint (copies)."""
    late._configure()
    sim = late._simulation().restore(checkpoint)
    systems = []
    for _ in range(steps):
        sim.step()
        fluid = sim.fluid
        systems.append((fluid.jacobian_matrix.copy(), fluid.problem.b.copy()))
    return sim, systems


def _options(values: dict, prefix: str):
    db = PETSc.Options()
    for key, value in values.items():
        db[prefix + key] = value
    return lambda: [db.delValue(prefix + key) for key in values]


def _fgmres(A, b, pc_setup, prefix="stale_"):
    ksp = PETSc.KSP().create(A.getComm())
    ksp.setOptionsPrefix(prefix)
    ksp.setOperators(A)
    ksp.setType("fgmres")
    ksp.setTolerances(rtol=RTOL, atol=1e-14, max_it=400)
    ksp.setGMRESRestart(400)
    pc_setup(ksp.getPC())
    ksp.setFromOptions()
    x = b.duplicate()
    start = time.process_time()
    ksp.setUp()
    setup = time.process_time() - start
    ksp.solve(b, x)
    return x, ksp.getIterationNumber(), setup, time.process_time() - start - setup


def lagged_iterations(base: PETSc.Mat, systems) -> tuple[list[int], list[PETSc.Vec]]:
    """FGMRES iterations with the production lagged LU of ``base`` on each system."""
    lagged = LaggedFactorisation(MPI.COMM_WORLD, max_its=10**6, ilu=True)
    lagged.ksp.setOperators(base)
    lagged.ksp.setFromOptions()
    lagged.ksp.setUp()
    lagged.matrix, lagged.requested = base, False
    its, solutions = [], []
    for A, b in systems:
        lagged.correction = None  # its ILU(0) is built on this system's J (a new Mat here)

        def setup(pc, lagged=lagged):
            pc.setType(PETSc.PC.Type.PYTHON)
            pc.setPythonContext(lagged)

        x, n, _, _ = _fgmres(A, b, setup)
        its.append(n)
        solutions.append(x)
    return its, solutions


def exact(A, b):
    ksp = PETSc.KSP().create(A.getComm())
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")
    ksp.setOperators(A)
    x = b.duplicate()
    ksp.solve(b, x)
    return x


def relative_error(x, reference) -> float:
    return float((x - reference).norm() / reference.norm())


class LocalCorrection:
    """PC context: y = L^-1 x, then ``fluid.local_correction.LocalSolve`` on the marked nodes
    of the current J (MUMPS; serial: the bench's scene)."""

    def __init__(self, L, J, nodes):
        self.L = L
        start = time.process_time()
        self.local = LocalSolve(J, nodes, 3, "mumps")
        self.cpu = time.process_time() - start

    def setUp(self, pc):  # noqa: N802 (petsc4py's name)
        pass

    def apply(self, pc, x, y):
        self.L.solve(x, y)
        self.local.correct(x, y)


def changed_nodes(base, current, threshold: float, layers: int) -> np.ndarray:
    """The nodes ``fluid.local_correction.changed_nodes`` marks from ``base`` to ``current``
    (serial matrices, blocks of 3), with ``layers`` layers of neighbours."""
    row_ptr, columns, values = current.getValuesCSR()
    marked = _changed_nodes(
        row_ptr, columns, values, base.getValuesCSR()[2], threshold, 0, 3, layers
    )
    return np.flatnonzero(marked)


def local_correction(systems, references, variants=((0.3, 1), (0.3, 2), (0.1, 1))) -> dict:
    base = systems[0][0].convert("aij")
    L = PETSc.KSP().create(base.getComm())
    L.setType("preonly")
    L.getPC().setType("lu")
    L.getPC().setFactorSolverType("mumps")
    L.setOperators(base)
    L.setUp()
    out = {}
    for threshold, layers in variants:
        rows = []
        for (A, b), reference in zip(systems[1:], references[1:], strict=True):
            aij = A.convert("aij")
            nodes = changed_nodes(base, aij, threshold, layers)
            context = LocalCorrection(L, aij, nodes)

            def setup(pc, context=context):
                pc.setType(PETSc.PC.Type.PYTHON)
                pc.setPythonContext(context)

            x, its, _, _ = _fgmres(aij, b, setup)
            rows.append(
                {
                    "iterations": its,
                    "relative_error": relative_error(x, reference),
                    "node_share": len(nodes) / (aij.getSize()[0] // 3),
                    "local_lu_cpu_ms": 1e3 * context.cpu,
                }
            )
        out[f"threshold {threshold}, layers {layers}"] = rows
        print(f"local correction {threshold} {layers}: {rows}", flush=True)
    return out


def factorisation_costs(A, b) -> dict:
    variants = {
        "petsc_nd": ("petsc", {"pc_factor_mat_ordering_type": "nd"}),
        "mumps_default": ("mumps", {}),
        "mumps_amd": ("mumps", {"mat_mumps_icntl_7": "0"}),
        "mumps_pord": ("mumps", {"mat_mumps_icntl_7": "4"}),
    }
    out = {}
    for name, (solver, extra) in variants.items():
        clear = _options(extra, "cost_")
        M = A.copy()
        pc = PETSc.PC().create(A.getComm())
        pc.setOptionsPrefix("cost_")
        pc.setType("lu")
        pc.setFactorSolverType(solver)
        pc.setOperators(M)
        pc.setFromOptions()
        pc.setUp()
        numeric = []
        for _ in range(3):
            M.scale(1.0 + 1e-12)  # new values, same pattern: a numeric factorisation only
            start = time.process_time()
            pc.setUp()
            numeric.append(time.process_time() - start)
        x, solves = b.duplicate(), []
        for _ in range(5):
            start = time.process_time()
            pc.apply(b, x)
            solves.append(time.process_time() - start)
        clear()
        out[name] = {
            "numeric_ms": 1e3 * float(np.median(numeric)),
            "solve_ms": 1e3 * float(np.median(solves)),
            "factor_nonzeros": float(pc.getFactorMatrix().getInfo()["nz_used"]),
        }
    return out


def fieldsplit(systems, references) -> list[dict]:
    from fluid.config import SolverConfig

    options = default_options(SolverConfig(linear="fieldsplit")) | FIELDSPLIT_FULL
    options = {k: v for k, v in options.items() if k.startswith(("pc_", "fieldsplit_"))}
    clear = _options(options, "split_")
    n = systems[0][0].getSize()[0]
    velocity = PETSc.IS().createGeneral(np.flatnonzero(np.arange(n) % 3 != 2).astype(np.int32))
    pressure = PETSc.IS().createGeneral(np.arange(2, n, 3, dtype=np.int32))
    rows = []
    for (A, b), reference in zip(systems, references, strict=True):
        aij = A.convert("aij")

        def setup(pc):
            pc.setType(PETSc.PC.Type.FIELDSPLIT)
            pc.setFieldSplitIS(("u", velocity), ("p", pressure))

        x, its, t_setup, t_solve = _fgmres(aij, b, setup, prefix="split_")
        rows.append(
            {
                "iterations": its,
                "cpu_ms": 1e3 * (t_setup + t_solve),
                "relative_error": relative_error(x, reference),
            }
        )
    clear()
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default="/tmp/bubbling_bed_late_75.h5")
    p.add_argument("--start", type=int, default=75)
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--out")
    args = p.parse_args(argv)
    out = results_path("lagged_lu_staleness.json", False, args.out)
    checkpoint = Path(args.checkpoint)
    if not checkpoint.exists():
        late._configure()
        late.write_start(checkpoint, args.start)
    load0 = os.getloadavg()
    _sim, systems = collect(checkpoint, args.steps)
    lu = {"ksp_type": "preonly", "pc_type": "lu"} | {k[3:]: v for k, v in PETSC_LU.items()}
    clear = _options(lu, "fluid_lu_")
    clear_ilu = _options({"sub_pc_factor_shift_type": "inblocks"}, "fluid_ilu_")
    references = [exact(A, b) for A, b in systems]
    steps = [args.start + 1 + k for k in range(args.steps)]
    staleness, errors = {}, {}
    for i in range(min(3, len(systems))):
        its, solutions = lagged_iterations(systems[i][0].copy(), systems)
        staleness[str(steps[i])] = dict(zip(map(str, steps), its, strict=True))
        errors[str(steps[i])] = {
            str(steps[k]): relative_error(solutions[k], references[k]) for k in range(len(steps))
        }
        print(f"LU of J_{steps[i]}: iterations {its}", flush=True)
    extrapolated = {}
    for i in range(1, min(3, len(systems))):
        E = systems[i][0].copy()
        E.scale(2.0)
        E.axpy(-1.0, systems[i - 1][0], structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        its, _ = lagged_iterations(E, systems)
        label = f"2 J_{steps[i]} - J_{steps[i - 1]}"
        extrapolated[label] = dict(zip(map(str, steps), its, strict=True))
        print(f"LU of {label}: iterations {its}", flush=True)
    clear()
    clear_ilu()
    costs = factorisation_costs(*systems[0])
    print("factorisation", json.dumps(costs), flush=True)
    local = local_correction(systems, references)
    split = fieldsplit(systems, references)
    print("fieldsplit", json.dumps(split), flush=True)
    result = {
        "benchmark": "lagged_lu_staleness",
        "scene": "bench/coupled_step.py bubbling_bed, newton single, lagged_petsc_lu, "
        "ksp_rtol 1e-3, serial",
        "steps": steps,
        "unknowns": int(systems[0][0].getSize()[0]),
        "rtol": RTOL,
        "staleness_iterations": staleness,
        "staleness_relative_error": errors,
        "extrapolated_iterations": extrapolated,
        "factorisation": costs,
        "local_correction": local,
        "fieldsplit_full_gamg": split,
        "load": [list(load0), list(os.getloadavg())],
    }
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
