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

    python bench/coupled_accuracy_cost.py [--quick]
"""

import argparse
import json
import os
import platform
from pathlib import Path

from mpi4py import MPI

from coupling.closed_forms import ergun_pressure_gradient, terminal_velocity
from coupling.reference_scenes import GLASS, WATER, packed_bed, settle

RESULTS = Path(__file__).parent / "results" / "coupled_accuracy_cost.json"

#: the settling case of tests/test_coupling_settling.py ("2d-water-Re0.8")
SETTLING = dict(d=1e-4, width=0.01, height=0.02, cell=2.5e-3, dt=2e-3, duration=0.12)
#: the packed bed of the same file
BED = dict(U=1e-3, d=5e-4, spacing=6e-4, cell=2e-3, dt=1e-2, duration=0.3)


def settling_run(*, dt, cell, substeps=1, gs_tolerance=None):
    c = SETTLING
    steps = max(10, round(c["duration"] / dt))
    run = settle(
        2, WATER, c["d"], width=c["width"], height=c["height"], cell=cell, dt=dt, steps=steps,
        substeps=substeps, gs_tolerance=gs_tolerance,
    )  # fmt: skip
    v_t = terminal_velocity("di_felice", 2, c["d"], GLASS, WATER.density, WATER.viscosity)
    return {
        "dt": dt, "cell_over_d": cell / c["d"], "substeps": substeps, "gs_tolerance": gs_tolerance,
        "steps": steps, "wall_s": run.wall_s, "error": abs(run.slip / v_t - 1),
        "slip_spread": run.slip_spread,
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

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, (scene, runs) in zip(axes, result["scenes"].items(), strict=True):
        for knob in sorted({r["knob"] for r in runs}):
            pts = [r for r in runs if r["knob"] == knob]
            ax.loglog([r["wall_s"] for r in pts], [max(r["error"], 1e-6) for r in pts], "o",
                      label=knob)  # fmt: skip
        front = sorted((r for r in runs if r["pareto"]), key=lambda r: r["wall_s"])
        ax.loglog([r["wall_s"] for r in front], [max(r["error"], 1e-6) for r in front], "k--",
                  lw=1, label="Pareto front")  # fmt: skip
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
    if comm.rank == 0:
        RESULTS.parent.mkdir(exist_ok=True)
        RESULTS.write_text(json.dumps(result, indent=1))
        plot(result, RESULTS.with_suffix(".png"))
        print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
