"""Benchmark: the default air injection over a range of flow rates (issue 4, point 4).

Where does the bed stop letting the gas through and start being lifted? Each run is the demo's
default scene (demos/air_injection.py, 2 mm grains, 3D-equivalent voidage) for ``--t-end``
seconds at one flow rate (0.25 to 10 times the default's); the JSON records, per flow rate,
Q / (h W) (the displaced liquid's superficial velocity before breakthrough, m/s; h the case's
flow depth) over the bed's
u_mf (``coupling.closed_forms.minimum_fluidisation_velocity`` with the case's drag voidage, at
the deposited bed's porosity), the gas reached above the bed (emission points), the invaded
bed fraction, the mean grain displacement over the diameter, the fluidised grains (all, above
the inlet) and the lifted grains at t_end, the gas balance, and the wall time. Writes
bench/results/air_injection_flow_rate.json.

``--plate-frictions 0,0.3,1``: the same flow rates at each plate friction (``case.plate_friction``,
Janssen coefficient ``case.janssen``, default 1), a regime study: the JSON gets one row per
(flow rate, plate friction) and a regime map (``--figure``, PNG): emission points and mean
displacement against Q / (h W u_mf) and the plate friction.

    .venv/bin/python bench/air_injection_flow_rate.py              # 6 flow rates, 1.5 s each
    .venv/bin/python bench/air_injection_flow_rate.py --quick      # 2 flow rates, 0.1 s
    .venv/bin/mpiexec -n 2 .venv/bin/python bench/air_injection_flow_rate.py --quick
    .venv/bin/python bench/air_injection_flow_rate.py --t-end 3 --plate-frictions 0,0.3,1 \
        --out bench/results/air_injection_regimes.json \
        --figure docs/figures/air_injection_regimes.png

``--set`` values apply to every run and set the case (its flow rate is the one the factors
multiply): the paper's grains in a 4 mm cell, 0.25 to 10 times the paper's displaced-liquid
velocity,

    .venv/bin/python bench/air_injection_flow_rate.py --t-end 1.5 --factors 0.25,1,4,10 \
        --plate-frictions 0,0.3,1 --set 'case.preset="paper"' --set case.width=0.004 \
        --set case.height=0.012 --set case.bed_height=0.005 --set case.cell_size=5e-4 \
        --set case.flow_rate=0.02 --out bench/results/air_injection_regimes_paper.json \
        --figure docs/figures/air_injection_regimes_paper.png
"""

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from results_path import results_path

try:
    import dolfinx_solver  # noqa: F401
except ImportError:
    pass
from mpi4py import MPI

HERE = Path(__file__).resolve().parent
from coupling.cli import demo_main, make_scene  # noqa: E402
from coupling.closed_forms import minimum_fluidisation_velocity  # noqa: E402
from coupling.scenes import air_injection as demo  # noqa: E402

RESULTS = HERE / "results" / "air_injection_flow_rate.json"
#: flow rates as multiples of the default preset's
FACTORS = (0.25, 0.5, 1.0, 2.0, 4.0, 10.0)
KEYS = (
    "emission_points", "invaded_bed_fraction", "mean_displacement_over_diameter",
    "max_displacement", "fluidised_grains", "fluidised_above_inlet", "lifted_grains",
    "gas_escaped", "gas_injected", "gas_volume_balance_error", "gauss_seidel_cap_hits",
    "fluid_step_failures", "a_min", "a_max", "invaded_volume", "invaded_height", "invaded_width",
    "failure",
)  # fmt: skip


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--t-end", type=float, default=None, help="s per run (default 1.5)")
    p.add_argument("--out", default=None, help=f"JSON file (default {RESULTS})")
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="a scene value for every run, as the demos take it (repeatable)",
    )  # fmt: skip
    p.add_argument("--factors", default=None,
                   help="comma-separated multiples of the case's flow rate (default: "
                   + ",".join(f"{f:g}" for f in FACTORS) + ")")  # fmt: skip
    p.add_argument("--plate-frictions", default="0", help="comma-separated plate frictions")
    p.add_argument("--janssen", type=float, default=1.0, help="Janssen coefficient K")
    p.add_argument("--figure", default=None, help="regime map PNG (with --plate-frictions)")
    args = p.parse_args(argv)
    comm = MPI.COMM_WORLD
    factors = (1.0, 10.0) if args.quick else FACTORS
    if args.factors:
        factors = tuple(float(v) for v in args.factors.split(","))
    frictions = [float(v) for v in args.plate_frictions.split(",")]
    t_end = args.t_end or (0.1 if args.quick else 1.5)
    # the case the --set values make (the preset's flow rate, grains, cell and depth)
    case = make_scene(demo.Case, demo.build_scene, sets=args.set).case.resolved()
    rows = []
    tmp = tempfile.TemporaryDirectory() if comm.rank == 0 else None
    folder = Path(comm.bcast(tmp.name if tmp else None, root=0))
    grid = [(factor, mu) for mu in frictions for factor in factors]
    for k, (factor, mu) in enumerate(grid):
        q = factor * case.flow_rate
        sets = [*args.set, f"case.flow_rate={q}", f"case.t_end={t_end}", "case.snapshots=1",
                f"case.plate_friction={mu}", f"case.janssen={args.janssen}"]  # fmt: skip
        if case.bed_file and mu > 0:  # a bed between plates is another bed file
            bed = Path(case.bed_file)
            plated = bed.with_name(f"{bed.stem}_plates_{mu:g}_{args.janssen:g}{bed.suffix}")
            sets.append(f"case.bed_file={json.dumps(str(plated))}")
        argv = ["--out", str(folder / f"run{k}")] + [x for s in sets for x in ("--set", s)]
        start = time.perf_counter()
        summary = demo_main(demo.Case, demo.build_scene, demo.simulate, argv=argv)
        wall = time.perf_counter() - start
        u_mf = minimum_fluidisation_velocity(
            "di_felice", 2, 2 * case.radius, case.grain_density, case.liquid_density,
            case.liquid_viscosity, summary["bed_porosity"], case.drag_voidage,
        )  # fmt: skip
        displaced = q * 1e-3 / 60 / case.depth() / case.width
        row = {"flow_rate_L_per_min": q, "factor": factor, "plate_friction": mu,
               "janssen": args.janssen, "displaced_liquid_velocity": displaced,
               "bed_porosity": summary["bed_porosity"], "u_mf": u_mf,
               "over_u_mf": displaced / u_mf, "wall_s": wall,
               **{k: summary[k] for k in KEYS}}  # fmt: skip
        rows.append(row)
        if comm.rank == 0:
            print(json.dumps(row), flush=True)
    if comm.rank == 0:
        tmp.cleanup()
        out = {
            "benchmark": "air_injection_flow_rate",
            "scene": "demos/air_injection.py, the sets below, t_end set",
            "t_end": t_end,
            "sets": args.set,
            "u_mf_note": "di_felice, the deposited bed's area porosity, the case's drag voidage, "
            "mean grain (coupling.closed_forms.minimum_fluidisation_velocity)",
            "ranks": MPI.COMM_WORLD.size,
            "machine": platform.processor() or platform.machine(),
            "load": os.getloadavg(),
            "runs": rows,
        }
        path = results_path(RESULTS.name, args.quick, args.out)
        path.write_text(json.dumps(out, indent=1) + "\n")
        print(f"wrote {path}")
        if args.figure:
            regime_map(rows, Path(args.figure), t_end)


def regime_map(rows: list[dict], path: Path, t_end: float) -> None:
    """Each run at (Q / (h W u_mf), plate friction): its colour the mean grain displacement
    (diameters, log scale), its label the emission points at t_end; a ring where grains were
    lifted above the bed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    x = [r["over_u_mf"] for r in rows]
    y = [r["plate_friction"] for r in rows]
    c = [max(r["mean_displacement_over_diameter"], 1e-3) for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.2))
    dots = ax.scatter(x, y, c=c, s=160, cmap="viridis", norm=LogNorm(1e-3, 10))
    for r in rows:
        if r["lifted_grains"] > 0:
            ax.scatter(r["over_u_mf"], r["plate_friction"], s=320, facecolors="none",
                       edgecolors="r")  # fmt: skip
        ax.annotate(str(r["emission_points"]), (r["over_u_mf"], r["plate_friction"]),
                    ha="center", va="center", fontsize=7, color="w")  # fmt: skip
    ax.set_xscale("log")
    ax.set_xlabel("displaced liquid velocity Q / (h W) over the bed's u_mf")
    ax.set_ylabel("plate friction mu_p")
    ax.set_title(f"air injection at t = {t_end:g} s: emission points (labels), lifted (rings)",
                 fontsize=9)  # fmt: skip
    fig.colorbar(dots, label="mean displacement (d)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
