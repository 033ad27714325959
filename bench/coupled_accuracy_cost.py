"""The coupling's speed-accuracy trade: error against wall time over its numerical knobs.

Two scenes with a closed-form answer (``coupling.reference_scenes``):

- one grain settling (2D, water, d = 100 um, Re 0.8, the test suite's case): the relative error
  of the steady slip u(x_p) - v_p against the Di Felice terminal velocity;
- a fixed packed bed (2D square lattice, porosity 0.45, d = 0.5 mm, U = 1 mm/s): the relative
  error of the pressure gradient against Ergun's equation, with the Ergun-type drag law.

Each knob is swept from the test suite's setting with the others held: fluid time step (the
same simulated time), grain sub-steps, Gauss-Seidel tolerance, cell size over grain diameter
(settling) or over lattice spacing (bed). Every run's error and stepping wall time go into
bench/results/coupled_accuracy_cost.json with the non-dominated (Pareto) runs of each scene
marked, and a PNG of error against wall time.

With ``--migflow``, the settling scene is also run by MigFlow 1.4 (bench/migflow/settling.py in
its own venv, found or made by bench/fluid_step.py's ``_migflow_python``; skipped with a message
when it cannot be) at the sweep's five cell sizes (50 to 2.5 grain diameters; 50 and 25 with
``--quick``) at the case's dt and at its other time steps at the case's cell size (25 d), each
followed by sparge's same run with its default fluid solver and with one linearised Newton
step per time step and the lagged LU (as MigFlow steps), ``--rounds`` times: both codes' errors
(against the same isolated-grain terminal velocity: the two drag laws coincide at porosity 1)
and stepping wall and CPU time per step, medians over rounds, with the CPU-time ratio sparge /
MigFlow.

Both codes' errors are of the slip their drag was evaluated with: u^{n+1} at the grain's
position of the step's start x^n less v_p^{n+1} (``reference_scenes.settle`` for sparge,
``drag_slip`` of bench/migflow/settling.py for MigFlow: the disk average of u^{n+1} over its
pieces cut at x^n). Before, MigFlow's error took u^{n+1} at the grain's new position x^{n+1}
(kept as ``error_at_new_position``), which moves it by -0.46e-3 to -0.095 between 25 and 2.5
grain diameters per cell (bench/settling_decomposition.py, in git history, docs/performance.md,
measured both slips in both codes, over release points, and split the errors).

    python bench/coupled_accuracy_cost.py [--quick] [--migflow] [--rounds N] [--out FILE]
"""

import argparse
import json
import os
import platform
import subprocess
from pathlib import Path

import numpy as np
from mpi4py import MPI
from results_path import results_path

from coupling.closed_forms import ergun_pressure_gradient, terminal_velocity
from coupling.reference_scenes import GLASS, WATER, packed_bed, settle
from fluid import SolverConfig

RESULTS = Path(__file__).parent / "results" / "coupled_accuracy_cost.json"

#: the settling case of tests/test_coupling_settling.py ("2d-water-Re0.8")
SETTLING = dict(d=1e-4, width=0.01, height=0.02, cell=2.5e-3, dt=2e-3, duration=0.12)
#: the packed bed of the same file
BED = dict(U=1e-3, d=5e-4, spacing=6e-4, cell=2e-3, dt=1e-2, duration=0.3)


def settling_run(*, dt, cell, substeps=1, gs_tolerance=None, solver=None):
    c = SETTLING
    steps = max(10, round(c["duration"] / dt))
    run = settle(
        2, WATER, c["d"], width=c["width"], height=c["height"], cell=cell, dt=dt, steps=steps,
        substeps=substeps, gs_tolerance=gs_tolerance,
        solver=None if solver is None else SolverConfig(**solver),
    )  # fmt: skip
    v_t = terminal_velocity("di_felice", 2, c["d"], GLASS, WATER.density, WATER.viscosity)
    return {
        "dt": dt, "cell_over_d": cell / c["d"], "substeps": substeps, "gs_tolerance": gs_tolerance,
        "steps": steps, "wall_s": run.wall_s, "cpu_s": run.cpu_s, "error": abs(run.slip / v_t - 1),
        "slip_spread": run.slip_spread, "velocity_error": abs(run.velocity / v_t - 1),
        "slip_over_v_t": run.slip / v_t, "porosity": run.porosity,
        "porosity_error": 1 - terminal_velocity(
            "di_felice", 2, c["d"], GLASS, WATER.density, WATER.viscosity, phi=run.porosity) / v_t,
    }  # fmt: skip


def bed_run(*, dt, cell):
    c = BED
    steps = max(10, round(c["duration"] / dt))
    run = packed_bed("ergun", U=c["U"], d=c["d"], spacing=c["spacing"], cell=cell, dt=dt,
                     steps=steps)  # fmt: skip
    ergun = ergun_pressure_gradient(c["U"], run.porosity, c["d"], WATER.density, WATER.viscosity)
    return {
        "dt": dt, "cell_over_spacing": cell / c["spacing"], "steps": steps,
        "wall_s": run.wall_s, "error": abs(run.gradient / ergun - 1), "porosity": run.porosity,
    }  # fmt: skip


def sweeps(quick: bool):
    s, b = SETTLING, BED
    settling = {
        "dt": [s["dt"] * f for f in ((0.5, 1, 2) if quick else (0.25, 0.5, 1, 2, 4))],
        "substeps": [1, 4] if quick else [1, 2, 4, 8],
        "gs_tolerance": [1e-4, 1e-8] if quick else [1e-3, 1e-4, 1e-6, 1e-8],
        "cell": [s["cell"] * f for f in ((1, 0.5) if quick else (2, 1, 0.5, 0.25, 0.1))],
    }
    bed = {
        "dt": [b["dt"] * f for f in ((1, 0.5) if quick else (4, 2, 1, 0.5))],
        "cell": [b["cell"] * f for f in ((1, 0.5) if quick else (2, 1, 0.5, 0.3))],
    }
    return settling, bed


def run_sweep(label, run, case, knobs, comm):
    """One run per value of each knob, the others at the case's dt and cell size."""
    rows = []
    for knob, values in knobs.items():
        for value in values:
            row = run(**({"dt": case["dt"], "cell": case["cell"]} | {knob: value})) | {"knob": knob}
            rows.append(row)
            if comm.rank == 0:
                print(f"{label} {knob}={value:g}: error {row['error']:.2e}, {row['wall_s']:.2f} s")
    return rows


#: the settling sweep's cell sizes that MigFlow also runs, as factors of SETTLING["cell"]
MIGFLOW_CELLS = (2, 1, 0.5, 0.25, 0.1)
#: and the time steps, as factors of SETTLING["dt"] (at SETTLING["cell"])
MIGFLOW_DT = (0.25, 0.5, 2, 4)
MIGFLOW_SCRIPT = Path(__file__).parent / "migflow" / "settling.py"


def migflow_run(python, *, dt, cell):
    """MigFlow 1.4 on the settling case (bench/migflow/settling.py's JSON), or None."""
    c = SETTLING
    steps = max(10, round(c["duration"] / dt))
    return run_migflow_settling(python, "--d", repr(c["d"]), "--width", repr(c["width"]),
                                "--height", repr(c["height"]), "--cell", repr(cell),
                                "--dt", repr(dt), "--steps", str(steps))  # fmt: skip


def run_migflow_settling(python, *args):
    """bench/migflow/settling.py in MigFlow's venv with ``args`` (one MKL/OpenMP thread): its
    JSON line, or None (with a message) when the run fails."""
    env = os.environ | {"MKL_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    command = [str(python), str(MIGFLOW_SCRIPT), *args]
    done = subprocess.run(command, capture_output=True, text=True, env=env)
    lines = [line for line in done.stdout.splitlines() if line.startswith('{"code"')]
    if done.returncode != 0 or not lines:
        print(f"MigFlow settling run failed ({done.returncode}): {done.stderr[-2000:]}")
        return None
    return json.loads(lines[0])


def migflow_points(quick):
    """(knob, dt, cell) of the runs both codes make: the cell sizes at the case's dt, then the
    other time steps at the case's cell size."""
    c = SETTLING
    cells = MIGFLOW_CELLS[:2] if quick else MIGFLOW_CELLS
    steps = MIGFLOW_DT[1:2] if quick else MIGFLOW_DT
    return [("cell", c["dt"], c["cell"] * f) for f in cells] + [
        ("dt", c["dt"] * f, c["cell"]) for f in steps
    ]


#: sparge's fluid solver in the runs beside MigFlow: its default and MigFlow's way (one
#: linearised Newton step per time step), with the lagged LU
SPARGE_SOLVERS = {
    "sparge": None,
    "sparge_single_newton": {"linear": "lagged_lu", "newton": "single"},
}


def compare_migflow(comm, rounds, quick):
    """MigFlow and sparge (each of SPARGE_SOLVERS) on the settling case at ``migflow_points``,
    one after the other, ``rounds`` times; None (with a message) when MigFlow cannot be found."""
    from fluid_step import _migflow_python  # bench/fluid_step.py

    python = _migflow_python() if comm.rank == 0 else None
    python = comm.bcast(python, root=0)
    if python is None:
        return None
    c = SETTLING
    rows = []
    for knob, dt, cell in migflow_points(quick):
        runs = []  # per round: {code: run}
        for _ in range(rounds):
            migflow = migflow_run(python, dt=dt, cell=cell) if comm.rank == 0 else None
            migflow = comm.bcast(migflow, root=0)
            if migflow is None:
                return None
            runs.append({"migflow": migflow} | {
                name: settling_run(dt=dt, cell=cell, solver=solver)
                for name, solver in SPARGE_SOLVERS.items()
            })  # fmt: skip
        steps = runs[0]["sparge"]["steps"]
        m = runs[0]["migflow"]
        v_t = m["isolated_terminal_velocity"]
        row = {
            "knob": knob, "cell_over_d": cell / c["d"], "dt": dt, "steps": steps,
            "mesh_nodes": m["mesh_nodes"],
            "migflow": {
                "walls": m["walls"], "error": m["drag_error"],
                "error_at_new_position": m["error"], "velocity_error": m["velocity_error"],
                "slip_spread": m["slip_spread"], "slip_over_v_t": m["slip"] / v_t,
                "porosity": m["porosity"],
                "porosity_error": 1 - m["porosity_terminal_velocity"] / v_t,
                "isolated_terminal_velocity": m["isolated_terminal_velocity"],
                "s_per_step": float(np.median([r["migflow"]["s_per_step"] for r in runs])),
                "cpu_s_per_step": float(np.median([r["migflow"]["cpu_s_per_step"] for r in runs])),
            },
        }  # fmt: skip
        for name in SPARGE_SOLVERS:
            first = runs[0][name]
            row[name] = {
                "solver": SPARGE_SOLVERS[name] or "default (converged Newton, MUMPS)",
                "error": first["error"], "velocity_error": first["velocity_error"],
                "slip_spread": first["slip_spread"], "slip_over_v_t": first["slip_over_v_t"],
                "porosity": first["porosity"],
                "porosity_error": first["porosity_error"],
                "s_per_step": float(np.median([r[name]["wall_s"] for r in runs])) / steps,
                "cpu_s_per_step": float(np.median([r[name]["cpu_s"] for r in runs])) / steps,
                "cpu_ratio_to_migflow": float(np.median(
                    [r[name]["cpu_s"] / r["migflow"]["cpu_s"] for r in runs])),
                "wall_ratio_to_migflow": float(np.median(
                    [r[name]["wall_s"] / r["migflow"]["wall_s"] for r in runs])),
            }  # fmt: skip
        row["rounds"] = [
            {f"{name}_{key}": r[name][key] for name in r for key in ("wall_s", "cpu_s")}
            for r in runs
        ]
        rows.append(row)
        if comm.rank == 0:
            print(
                f"cell {row['cell_over_d']:g} d, dt {dt:g}: error, CPU ms per step: MigFlow "
                f"{m['drag_error']:.2e} (at x^n+1 {m['error']:.2e}), "
                f"{1e3 * row['migflow']['cpu_s_per_step']:.1f}; "
                + "; ".join(
                    f"{name} {row[name]['error']:.2e}, {1e3 * row[name]['cpu_s_per_step']:.1f} "
                    f"(x{row[name]['cpu_ratio_to_migflow']:.2f})"
                    for name in SPARGE_SOLVERS
                )
            )
    return {
        "law": m["law"],
        "notes": (
            "Both codes, same invocation, same gmsh mesh (identical nodes), same grain, fluid, "
            "box and dt; per round MigFlow, then sparge with each solver. error: |slip / v_t - "
            "1|, slip = u_y - v_p,y averaged over the last 30 % of the steps, with u^{n+1} where "
            "the drag took it, at the grain's position x^n of the step's start (sparge: the P1 "
            "interpolant of v/phi at the centre; MigFlow: the area-weighted u over the pieces of "
            "the disk cut by the triangles); MigFlow's error_at_new_position: u^{n+1} at the "
            "centre x^{n+1} after the step (the error reported before); v_t the isolated-grain "
            "terminal velocity of either drag law (they coincide at porosity 1: Dallavalle C_D, "
            "projected length d per unit depth); velocity_error the same for the grain's own "
            "speed (the fluid it drags along adds to it); porosity: the mean porosity at the "
            "grain centre (P1 interpolant of the nodal porosity in both codes), porosity_error: "
            "1 - (the code's law's terminal slip at that porosity) / v_t, the part of the error "
            "that the grain's own volume on the mesh explains. MigFlow: time_integration.iterate, "
            "min_nsub 1, no predictor-corrector, no-slip walls (weak wall + strong zero velocity), "
            "1 MKL/OpenMP thread. s_per_step, "
            "cpu_s_per_step: the stepping only, medians over rounds; cpu_ratio_to_migflow: the "
            "median over rounds of each round's CPU-time ratio."
        ),
        "runs": rows,
    }


def pareto(runs):
    """Marks each run ``pareto``: no other run is both faster and more accurate."""
    for r in runs:
        r["pareto"] = not any(
            o is not r and o["wall_s"] <= r["wall_s"] and o["error"] < r["error"] for o in runs
        )
    return runs


def plot(result, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, (scene, runs) in zip(axes, result["scenes"].items(), strict=True):
        for knob in sorted({r["knob"] for r in runs}):
            pts = [r for r in runs if r["knob"] == knob]
            ax.loglog([r["wall_s"] for r in pts], [max(r["error"], 1e-6) for r in pts], "o",
                      label=knob)  # fmt: skip
        front = sorted((r for r in runs if r["pareto"]), key=lambda r: r["wall_s"])
        ax.loglog([r["wall_s"] for r in front], [max(r["error"], 1e-6) for r in front], "k--o",
                  lw=1, mfc="none", ms=11, label="Pareto front")  # fmt: skip
        if scene == "one_grain_settling" and result.get("migflow_settling"):
            points = result["migflow_settling"]["runs"]
            for code, marker, label in (
                ("sparge", "s", "sparge beside MigFlow"),
                ("sparge_single_newton", "D", "sparge, 1 Newton it., lagged LU"),
                ("migflow", "x", "MigFlow 1.4"),
            ):
                walls = [r[code]["s_per_step"] * r["steps"] for r in points]
                errors = [max(r[code]["error"], 1e-6) for r in points]
                ax.loglog(walls, errors, marker, mfc="none", ms=9, label=label)
                for w, e, r in zip(walls, errors, points, strict=True):
                    if code != "migflow":
                        continue
                    name = f"{r['cell_over_d']:g} d" if r["knob"] == "cell" else f"dt {r['dt']:g}"
                    ax.annotate(name, (w, e), fontsize=6, textcoords="offset points",
                                xytext=(4, 4))  # fmt: skip
        ax.set_xlabel("wall time of the stepping (s)")
        ax.set_ylabel("relative error")
        ax.set_title(scene)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer points per sweep")
    parser.add_argument(
        "--migflow",
        action="store_true",
        help="also run the settling case with MigFlow 1.4 (its own venv)",
    )
    parser.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="alternating sparge/MigFlow runs per cell size (--migflow)",
    )
    parser.add_argument("--out", type=Path, default=None, help="JSON (and PNG) to write")
    args = parser.parse_args()
    comm = MPI.COMM_WORLD
    settling_sweep, bed_sweep = sweeps(args.quick)
    runs = {
        "one_grain_settling": run_sweep("settling", settling_run, SETTLING, settling_sweep, comm),
        "packed_bed_ergun": run_sweep("bed", bed_run, BED, bed_sweep, comm),
    }
    result = {
        "machine": platform.node(),
        "ranks": comm.size,
        "load_average": list(os.getloadavg()),
        "quick": args.quick,
        "settling_case": SETTLING,
        "bed_case": BED,
        "notes": (
            "error: settling, |slip / v_t - 1| over the last 30 % of the steps (Di Felice, "
            "2D per unit depth); bed, |dp/dy / Ergun - 1| in the middle half of the bed (Ergun "
            "drag law). Neither scene has a contact, so the Gauss-Seidel tolerance cannot "
            "change them (it is swept to show that it does not). wall_s: the stepping only, "
            "max over ranks, on a shared 2-core machine (see load_average)."
        ),
        "scenes": {name: pareto(r) for name, r in runs.items()},
    }
    if args.migflow:
        comparison = compare_migflow(comm, args.rounds, args.quick)
        if comparison is None and comm.rank == 0:
            print("MigFlow comparison skipped: MigFlow 1.4 not found or its run failed")
        result["migflow_settling"] = comparison
        result["load_average_end"] = list(os.getloadavg())
    if comm.rank == 0:
        args.out = results_path(RESULTS.name, args.quick, args.out)
        args.out.write_text(json.dumps(result, indent=1))
        plot(result, args.out.with_suffix(".png"))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
