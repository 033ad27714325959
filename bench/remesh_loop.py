"""Benchmark: the quick air-injection scene with and without remeshing along the interface.

The speed-accuracy knob of issue 4, point 3: the same injection (demos/air_injection.py,
preset ``fine`` (0.3 mm grains: the default's 2 mm grains leave no room below its 5 mm cells),
``--quick`` sizes, run longer with ``time.t_end``) on the quick scene's uniform 2 mm mesh, on a
uniform 1 mm mesh, and remeshed every N steps (``adapt.every``) with cells of ``min_cell_size``
within ``band_width`` of the contours a = 0.5 and 0.9 (``adapt.levels``; one variant with
0.5 alone) and of the inlet. Per run: interface thickness at the end
(area where 0.05 < a < 0.95, exact for the P1 field on a fine barycentric lattice, over the
length of the a = 0.5 contour, when there is one), the smearing: area where a < 0.95 over
integral (1 - a) dx (1 for a sharp plume of pure gas, larger as the gas spreads thinner), the
final min a, cells (initial, final, mean), wall time per step (all subsystems, remesh
steps excluded) and of the fluid alone, per remesh (mesh, fluid rebuild,
transfer), integral(a phi) conservation per remesh, and the gas volume balance
|V_injected - (V_domain - V_domain(0)) - V_escaped| / V_injected from the fluid's own rates.
Writes bench/results/remesh_loop.json.

    .venv/bin/python bench/remesh_loop.py            # 0.2 s of injection, six variants
    .venv/bin/python bench/remesh_loop.py --quick    # 0.03 s, two variants
    .venv/bin/mpiexec -n 2 .venv/bin/python bench/remesh_loop.py --quick
"""

import argparse
import json
import logging
import platform
import time
from pathlib import Path

from results_path import results_path

try:
    import dolfinx_solver  # noqa: F401
except ImportError:
    pass
import numpy as np
from mpi4py import MPI
from remesh import band_area as area_where  # bench/remesh.py: {lo < a < hi}, m^2

from coupling.cli import make_scene  # noqa: E402
from coupling.coupled import CoupledSimulation  # noqa: E402
from coupling.remeshing import global_cells  # noqa: E402
from coupling.scenes import air_injection as demo  # noqa: E402

COMM = MPI.COMM_WORLD
#: the plume of the quick scene is one or two 2 mm cells wide: the level 0.9 refines along its
#: diffuse edge as well as along a = 0.5 (the last variant: a = 0.5 alone)
ADAPT = ("adapt.at_start=true", "adapt.band_width=1e-3", "adapt.levels=[0.5, 0.9]")
VARIANTS = {
    "uniform_2mm": (),
    "uniform_1mm": ("mesh.cell_size=1e-3",),
    "adapt_0.7mm_every_5": ("adapt.every=5", "adapt.min_cell_size=7e-4", *ADAPT),
    "adapt_0.7mm_every_20": ("adapt.every=20", "adapt.min_cell_size=7e-4", *ADAPT),
    "adapt_1mm_every_5": ("adapt.every=5", "adapt.min_cell_size=1e-3", *ADAPT),
    "adapt_0.7mm_every_5_a05_only": (
        "adapt.every=5",
        "adapt.min_cell_size=7e-4",
        "adapt.at_start=true",
        "adapt.band_width=1e-3",
    ),
}
QUICK = ("uniform_2mm", "adapt_0.7mm_every_5")


def _triangles(a):
    """Owned cells' vertex coordinates (n, 3, 2) and nodal a (n, 3)."""
    V = a.function_space
    mesh = V.mesh
    owned = mesh.topology.index_map(2).size_local
    x = mesh.geometry.x[mesh.geometry.dofmaps[0][:owned], :2]
    return x, a.x.array[V.dofmap.list[:owned]]


def gas_in_cells(a) -> float:
    """integral of (1 - a) dx, m^2 (the gas's area without the porosity)."""
    x, vals = _triangles(a)
    e1, e2 = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    return COMM.allreduce(float(np.sum(area * (1.0 - vals.mean(axis=1)))), op=MPI.SUM)


def contour_length(a, level: float = 0.5) -> float:
    """Length of the P1 contour a = level, m (one straight segment per crossed triangle)."""
    x, vals = _triangles(a)
    f = vals - level
    edges = ((0, 1), (1, 2), (2, 0))
    points = []
    for i, j in edges:
        fi, fj = f[:, i], f[:, j]
        crossed = fi * fj < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(crossed, fi / (fi - fj), np.nan)
        points.append(x[:, i] + t[:, None] * (x[:, j] - x[:, i]))
    p = np.stack(points, axis=1)  # (cells, 3 edges, 2), nan where not crossed
    ok = ~np.isnan(p[..., 0])
    two = ok.sum(axis=1) == 2
    pairs = p[two][ok[two]].reshape(-1, 2, 2)
    total = float(np.linalg.norm(pairs[:, 1] - pairs[:, 0], axis=1).sum())
    return COMM.allreduce(total, op=MPI.SUM)


def cells(sim) -> int:
    return global_cells(sim.domain, sim.comm)


def run(name: str, sets: tuple[str, ...], t_end: float, demo) -> dict:
    scene = make_scene(
        demo.Case,
        demo.build_scene,
        quick=True,
        sets=("case.preset=fine", f"time.t_end={t_end}", *sets),
    )
    start = time.perf_counter()
    sim = CoupledSimulation(scene, COMM).initialise()
    setup_s = time.perf_counter() - start
    fluid = sim.fluid
    dt, gap = scene.time.dt, scene.case.gap
    gas0 = sim.fluid.integral_phi() - sim.fluid.integral_aphi()
    injected = escaped = 0.0
    step_s, cell_counts, a_lo, a_hi = [], [cells(sim)], 1.0, 0.0
    worst = {"jump": 0.0, "step": 0, "substeps": 0, "escaped_this_step": 0.0}
    previous = 0.0
    for _ in range(scene.time.steps):
        remeshes = sim.remeshes
        start = time.perf_counter()
        stats = sim.step()
        elapsed = COMM.allreduce(time.perf_counter() - start, op=MPI.MAX)
        if sim.remeshes == remeshes:
            step_s.append(elapsed)
        fluid = sim.fluid
        rates = fluid.boundary_rates()
        gas_out = {k: r["volume"] - r["phase"] for k, r in rates.items()}  # m^2/s
        injected += -gas_out.pop("inlet") * dt
        escaped += sum(gas_out.values()) * dt
        # the defect of the balance and its largest change in one step: the rates are taken at
        # the end of each step, so a step split into sub-steps while gas crosses a boundary
        # is measured only to first order
        defect = injected - (fluid.integral_phi() - fluid.integral_aphi() - gas0) - escaped
        jump = abs(defect - previous) / max(injected, 1e-300)
        if jump > worst["jump"]:
            worst = {
                "jump": jump,
                "step": sim.steps_done,
                "substeps": stats.fluid.substeps,
                "escaped_this_step": sum(gas_out.values()) * dt / max(injected, 1e-300),
                "remeshed_before": sim.remeshes != remeshes,
            }
        previous = defect
        lo, hi = fluid.concentration_range()
        a_lo, a_hi = min(a_lo, lo), max(a_hi, hi)
        cell_counts.append(cells(sim))
    gas = fluid.integral_phi() - fluid.integral_aphi()
    balance = abs(injected - (gas - gas0) - escaped) / max(injected, 1e-300)
    a = fluid.a
    length = contour_length(a)
    band = area_where(a, 0.05, 0.95)
    gas_cells = gas_in_cells(a)
    spread = area_where(a, -np.inf, 0.95)
    timers = sim.timer.summary(COMM)
    log = sim.remesh_log
    per_remesh = {
        key: float(np.mean([r[key] for r in log])) if log else None
        for key in ("mesh_s", "fluid_build_s", "transfer_s")
    }
    result = {
        "name": name,
        "sets": list(sets),
        "steps": sim.steps_done,
        "setup_s": setup_s,
        "cells_initial": cell_counts[0],
        "cells_final": cell_counts[-1],
        "cells_mean": float(np.mean(cell_counts)),
        "step_s_mean": float(np.mean(step_s)),
        "fluid_s_per_step": timers["fluid"]["seconds"] / sim.steps_done,
        "contacts_s_per_step": timers["contacts"]["seconds"] / sim.steps_done,
        "remeshes": sim.remeshes,
        "remesh_s_mean": per_remesh,
        "remesh_total_s": sum(timers[k]["seconds"] for k in timers if k.startswith("remesh/")),
        "aphi_error_before_correction_max": max(
            (r["aphi_error_before_correction"] for r in log), default=None
        ),
        "aphi_error_max": max((r["aphi_error"] for r in log), default=None),
        "gas_volume_change_per_remesh_max_over_injected": max(
            (abs(r["gas_volume_change"]) / max(injected, 1e-300) for r in log), default=None
        ),
        "phi_jump_max": max((r["phi_jump"] for r in log), default=None),
        "interface_length_m": length,
        "band_area_m2": band,
        "interface_thickness_m": band / length if length > 0 else None,
        "a_min_final": fluid.concentration_range()[0],
        "gas_cells_m2": gas_cells,
        "area_a_below_0.95_m2": spread,
        "smearing": spread / max(gas_cells, 1e-300),
        "area_a_below_0.5_m2": area_where(a, -np.inf, 0.5),
        "gas_injected_m3": injected * gap,
        "gas_in_domain_m3": (gas - gas0) * gap,
        "gas_escaped_m3": escaped * gap,
        "gas_volume_balance_error": balance,
        "balance_worst_step": worst,
        "a_min": a_lo,
        "a_max": a_hi,
        "remesh_log": log,
    }
    if COMM.rank == 0:
        thickness = result["interface_thickness_m"]
        print(
            f"{name:>22}: cells {result['cells_initial']}->{result['cells_final']}, "
            f"step {1e3 * result['step_s_mean']:.1f} ms (fluid "
            f"{1e3 * result['fluid_s_per_step']:.1f} ms), remeshes {sim.remeshes} "
            f"({result['remesh_total_s']:.2f} s), thickness "
            f"{'-' if thickness is None else f'{1e3 * thickness:.3f} mm'}, "
            f"smearing {result['smearing']:.2f}, a_min {result['a_min_final']:.3f}, "
            f"balance {balance:.2e}",
            flush=True,
        )
    return result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="0.03 s of injection, two variants")
    parser.add_argument("--t-end", type=float, default=None, help="injection time, s")
    parser.add_argument("--variants", nargs="*", default=None, choices=sorted(VARIANTS))
    parser.add_argument("--json", type=Path, default=None, help="output (default: results/)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    t_end = args.t_end or (0.03 if args.quick else 0.2)
    names = args.variants or (QUICK if args.quick else tuple(VARIANTS))
    run("warm_up", VARIANTS["adapt_0.7mm_every_5"], 0.006, demo)  # JIT: forms, numba, gmsh
    runs = [run(name, VARIANTS[name], t_end, demo) for name in names]
    out = {
        "ranks": COMM.size,
        "machine": platform.node(),
        "note": "2-core machine shared with other jobs: wall times are contended",
        "scene": "demos/air_injection.py --quick --set case.preset=fine, with time.t_end set",
        "quick": args.quick,
        "t_end_s": t_end,
        "runs": runs,
    }
    if COMM.rank == 0:
        path = results_path("remesh_loop.json", args.quick, args.json)
        path.write_text(json.dumps(out, indent=2) + "\n")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
