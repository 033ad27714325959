"""The linear tolerance of a one-Newton-iteration step, against its cost and its error.

With ``solver.newton = "single"`` a fluid step is one linearised (Newton) step: its error
against converged Newton steps is set by the linearisation, not by how far the linear system is
solved. This measures, on the scenes of bench/coupled_step.py, the coupled run after N steps
with converged Newton (MUMPS, rtol 1e-10: the reference), one Newton iteration with MUMPS (an
exact linear solve), and one Newton iteration with the lagged LU (FGMRES) at several
``ksp_rtol``: CPU ms per step, FGMRES iterations, factorisations, and the differences of the
fluid state U (relative 2-norm), the grain positions (max, in grain radii) and the grain
velocities (relative 2-norm) against the reference and against the exact single step.

    python bench/single_newton_tolerance.py [--steps N] [--scenes bubbling_bed,depot]
                                            [--rtols 1e-8,1e-6,1e-5,1e-4,1e-3,1e-2]
                                            [--out FILE.json]

Writes bench/results/single_newton_tolerance.json (with the load averages: the CPU times of a
shared machine are comparable within one run only).
"""

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from coupled_step import PETSC_LU, SCENES, SOLVER
from mpi4py import MPI

from coupling.coupled import CoupledSimulation
from fluid import SolverConfig

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "single_newton_tolerance.json"
#: the lagged factorisation of each scene, as bench/coupled_step.py's best runs use it
LAGGED = {"bubbling_bed": {}, "depot": {"petsc_options": PETSC_LU}}


def run(name: str, config: SolverConfig, steps: int) -> dict:
    SOLVER["config"] = config
    scene, state = SCENES[name](False)
    sim = CoupledSimulation(scene, MPI.COMM_WORLD, grains=state).initialise()
    linear = 0
    start = time.process_time()
    for _ in range(steps):
        linear += sim.step().fluid.linear_its
    cpu = time.process_time() - start
    lu = sim.fluid.factorisation
    return {
        "cpu_ms_per_step": 1e3 * cpu / steps,
        "linear_its": linear,
        "factorisations": None if lu is None else lu.factorisations,
        "U": sim.fluid.U.x.array.copy(),
        "x": sim.state.x.copy(),
        "v": sim.state.v.copy(),
        "r": float(sim.state.r.min()),
    }


def differences(a: dict, b: dict) -> dict:
    return {
        "U_rel": float(np.linalg.norm(a["U"] - b["U"]) / np.linalg.norm(b["U"])),
        "x_max_over_r": float(np.abs(a["x"] - b["x"]).max() / b["r"]),
        "v_rel": float(np.linalg.norm(a["v"] - b["v"]) / np.linalg.norm(b["v"])),
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--scenes", default="bubbling_bed,depot")
    p.add_argument("--rtols", default="1e-8,1e-6,1e-5,1e-4,1e-3,1e-2")
    p.add_argument("--out", default=str(RESULTS))
    args = p.parse_args(argv)
    if MPI.COMM_WORLD.size > 1:
        p.error("serial only (the states are compared array by array)")
    rtols = [float(r) for r in args.rtols.split(",")]
    results = {
        "benchmark": "single_newton_tolerance",
        "steps": args.steps,
        "load_before": list(os.getloadavg()),
        "scenes": {},
    }
    for name in args.scenes.split(","):
        cases = {
            "converged_mumps": SolverConfig(linear="mumps", rtol=1e-10),
            "single_mumps": SolverConfig(linear="mumps", newton="single"),
        }
        for rtol in rtols:
            cases[f"single_lagged_lu_rtol_{rtol:g}"] = SolverConfig(
                linear="lagged_lu", newton="single", ksp_rtol=rtol, **LAGGED[name]
            )
        runs = {label: run(name, config, args.steps) for label, config in cases.items()}
        table = {}
        for label, r in runs.items():
            table[label] = {
                "cpu_ms_per_step": r["cpu_ms_per_step"],
                "linear_its": r["linear_its"],
                "factorisations": r["factorisations"],
                "against_converged": differences(r, runs["converged_mumps"]),
                "against_single_mumps": differences(r, runs["single_mumps"]),
            }
            d, e = table[label]["against_converged"], table[label]["against_single_mumps"]
            print(
                f"{name:12s} {label:30s} {r['cpu_ms_per_step']:7.1f} ms {r['linear_its']:4d} its"
                f"  vs converged U {d['U_rel']:.1e} x {d['x_max_over_r']:.1e} r"
                f" v {d['v_rel']:.1e}  vs exact single U {e['U_rel']:.1e}"
                f" x {e['x_max_over_r']:.1e} r v {e['v_rel']:.1e}",
                flush=True,
            )
        results["scenes"][name] = table
    results["load_after"] = list(os.getloadavg())
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
