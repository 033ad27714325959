"""Benchmark of one NSCD grain step, side by side with MigFlow 1.4's contact solver.

Scene (MigFlow's examples/depot.py without fluid): disks (spheres) of radius 2.5 mm on a
compact square lattice (pitch 2 r) fill the bottom of a box and settle under gravity (dry);
dt = 5e-4 s, Gauss–Seidel stopped at a velocity change of tol_distance / dt (MigFlow's
``tol`` is that distance, 1e-8 m); friction 0.3 in both codes.

    python bench/grains_step.py [--quick] [--no-migflow] [--cases 2d_2400,accuracy,...]
                                [--out bench/results/grains_step.json]

MigFlow runs in its own Python 3.11 venv (bench/.migflow-venv, made on first use with pip:
migflow==1.4 numpy scipy gmsh mkl==2024.2.2), in a subprocess with MKL_NUM_THREADS=1; when it
cannot be set up the comparison is skipped with the reason in the JSON.
"""

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from results_path import results_path

from grains import ContactConfig, GaussSeidelConfig, GrainsConfig, GrainSolver, GrainState, Walls
from grains.gauss_seidel import _sweep
from grains.neighbours import PAIR, cell_sort, facet_cells, find_candidates, make_grid

HERE = Path(__file__).resolve().parent
VENV = HERE / ".migflow-venv"
RADIUS = 2.5e-3
DENSITY = 1500.0
DT = 5e-4
TOL_DISTANCE = 1e-8
FRICTION = 0.3

CASES = [  # (name, dim, grains across, layers, steps)
    ("2d_2400", 2, (80,), 30, 200),
    ("2d_10000", 2, (100,), 100, 100),
    ("2d_100000", 2, (400,), 250, 3),  # MigFlow needs minutes per step here
    ("3d_12000", 3, (20, 20), 30, 50),
]
QUICK = [("2d_2400", 2, (80,), 30, 40)]
# same packing and steps, several tolerances: accuracy (overlap, grain speeds) against cost
ACCURACY = ("2d_2400", (80,), 30, 40, (5e-6, 2e-5, 1e-4), (1e-8, 1e-9))
NOTES = (
    "Packings: a compact square lattice settling under gravity (MigFlow's depot scene without "
    "fluid), not a random deposit. Accuracy is measured identically for both codes: the final "
    "largest overlap (pairs and walls) over r, and the rms and largest grain speeds after each "
    "step, averaged over the timed steps (the exact answer for this bed at rest is 0). The "
    "first step (cold start, and numba loading for sparge) is not timed, in both codes. "
    "cpu_time_per_step_s is the thread CPU time of a whole step (sparge's step, MigFlow's "
    "iterate: detection, solve and motion), less sensitive to a loaded machine than wall time. "
    "MigFlow's stopping rule (read from the disassembly of libscontact2.so): a FIFO of "
    "contacts, each solved contact whose relative velocity changed by tol/dt or more queues "
    "the contacts of its two bodies, stop when the queue is empty (cap 2000 x contacts); "
    "sparge's: a full sweep in which no contact changed by tol/dt or more. "
    "The square lattice is mechanically unstable (stacked columns buckle): a round-off "
    "disturbance grows about 1.6x a step, so after ~40 steps the bed moves and the steps get "
    "dearer (friction-dominated sweeps); the 200-step 2,400 case includes that phase. "
    "MigFlow times its contact solve with clock() (process CPU time: libscontact2.so imports "
    "clock), so contact_cpu_time_ratio compares it with sparge's thread CPU time of detection "
    "and Gauss-Seidel; contact_time_ratio uses sparge's wall time, which a loaded machine "
    "inflates (the MigFlow venv's time_per_step is wall time too)."
)


def lattice(across, layers):
    """Compact square lattice of touching grains, the bottom layer on the floor."""
    dim = len(across) + 1
    idx = np.stack(
        np.meshgrid(*[np.arange(k) for k in across], np.arange(layers), indexing="ij"), -1
    ).reshape(-1, dim)
    x = RADIUS + 2.0 * RADIUS * idx
    lo = np.zeros(dim)
    hi = np.r_[2.0 * RADIUS * np.asarray(across, float), 4.0 * RADIUS * layers]
    return x, lo, hi


def max_overlap(x, lo, hi):
    """Largest interpenetration [m] of equal grains (radius RADIUS) among themselves and with
    the box walls (floor and sides), measured the same way for both codes."""
    n = len(x)
    r = np.full(n, RADIUS)
    walls = Walls.box(lo, hi)
    glo, inv_h, dims = make_grid(x, 2.0 * RADIUS, max_cells=4 * n + 64)
    order, start = cell_sort(x, glo, inv_h, dims)
    xs = np.ascontiguousarray(x[order])
    wstart, witems = facet_cells(walls.facets, RADIUS, glo, inv_h, dims)
    ci, cj, kind = find_candidates(
        xs, r, np.zeros(n, bool), start, glo, inv_h, dims, 0.0, walls.facets, walls.planes,
        wstart, witems,
    )  # fmt: skip
    pair = kind == PAIR
    gap = np.linalg.norm(xs[cj[pair]] - xs[ci[pair]], axis=1) - 2.0 * RADIUS
    w = cj[~pair] - n - walls.facets.shape[0]
    wall_gap = np.einsum("kd,kd->k", xs[ci[~pair]] - walls.planes[w, 0], walls.planes[w, 1])
    return float(max(0.0, -gap.min(initial=0.0), -(wall_gap - RADIUS).min(initial=0.0)))


def sweep_rate(solver, sweeps=20, trials=5):
    """Contact updates per CPU second of plain full Gauss–Seidel sweeps in memory order over
    the solver's last contact list, from zero impulses (so that every solve updates); the
    best of ``trials`` runs of ``sweeps`` sweeps (other processes share the cores)."""
    ci, cj, dim = solver.work.ci, solver.work.cj, solver.dim
    C0 = solver.work.C.copy()
    C0[:, 6 if dim == 2 else 7 :] = 0.0
    nc = C0.shape[0]
    everything = np.arange(nc)
    _sweep(solver.work.B.copy(), C0.copy(), ci, cj, dim, everything, nc)  # load
    best = 0.0
    for _ in range(trials):
        B, C = solver.work.B.copy(), C0.copy()
        c0 = time.thread_time()
        for _ in range(sweeps):
            _sweep(B, C, ci, cj, dim, everything, nc)
        best = max(best, sweeps * nc / (time.thread_time() - c0))
    return best


def step_profile(a):
    """Where the contact CPU time (detection and Gauss–Seidel) of the timed steps goes:
    per-step percentiles [s], and the steps grouped by what they needed (one sweep; sweeps
    only; a CG normal correction), with their count, share of the total contact time, mean
    sweeps and CG iterations."""
    t = a[:, 11]
    sweeps, cg = a[:, 2], a[:, 10]
    groups = {
        "one_sweep": sweeps == 1,
        "sweeps_only": (sweeps > 1) & (cg == 0),
        "with_cg": cg > 0,
    }
    out = {
        "contact_cpu_time_percentiles_s": {
            str(p): float(np.percentile(t, p)) for p in (10, 25, 50, 75, 90, 99, 100)
        }
    }
    for name, mask in groups.items():
        out[name] = {
            "steps": int(mask.sum()),
            "share_of_contact_cpu_time": float(t[mask].sum() / t.sum()),
            "mean_contact_cpu_time_s": float(t[mask].mean()) if mask.any() else 0.0,
            "mean_sweeps": float(sweeps[mask].mean()) if mask.any() else 0.0,
            "mean_cg_iterations": float(cg[mask].mean()) if mask.any() else 0.0,
        }
    return out


def run_sparge(x, lo, hi, steps, tolerance=TOL_DISTANCE / DT, max_iterations=20000):
    dim = x.shape[1]
    st = GrainState.from_radii(x, RADIUS, DENSITY)
    config = GrainsConfig(
        contact=ContactConfig(friction=FRICTION, alert_distance=RADIUS),
        gauss_seidel=GaussSeidelConfig(tolerance=tolerance, max_iterations=max_iterations),
    )
    g = np.zeros(dim)
    g[-1] = -9.81
    # load the numba cache on a two-grain box, then time the cold first step on its own
    tiny = GrainState.from_radii(np.array([lo + RADIUS, lo + 3.0 * RADIUS]), RADIUS, DENSITY)
    GrainSolver(tiny, config, Walls.box(lo, hi), gravity=g).step(DT)
    solver = GrainSolver(st, config, Walls.box(lo, hi), gravity=g)
    c0 = time.thread_time()
    first = solver.step(DT)
    first_cpu = time.thread_time() - c0
    rows = []
    for _ in range(steps):
        c0 = time.thread_time()
        s = solver.step(DT)
        cpu = time.thread_time() - c0
        speed = np.linalg.norm(st.v, axis=1)
        rows.append(
            (
                s.time_step,
                s.time_gauss_seidel,
                s.iterations,
                s.solves,
                s.contacts,
                s.cap_hit,
                s.time_detection,
                speed.max(),
                np.sqrt(np.mean(speed**2)),
                cpu,
                s.cg_iterations,
                s.cpu_time_gauss_seidel + s.cpu_time_detection,
            )
        )
    a = np.array(rows, float)
    return {
        "tolerance_m_per_s": tolerance,
        "max_sweeps": max_iterations,
        "first_step": {
            "cpu_time_s": first_cpu,
            "sweeps": first.iterations,
            "cg_iterations": first.cg_iterations,
            "cap_hit": first.cap_hit,
        },
        "time_per_step_s": float(a[:, 0].mean()),
        "cpu_time_per_step_s": float(a[:, 9].mean()),
        "time_gauss_seidel_per_step_s": float(a[:, 1].mean()),
        "median_time_contacts_per_step_s": float(np.median(a[:, 1] + a[:, 6])),
        "cpu_time_contacts_per_step_s": float(a[:, 11].mean()),
        "median_cpu_time_contacts_per_step_s": float(np.median(a[:, 11])),
        "time_detection_per_step_s": float(a[:, 6].mean()),
        "sweeps_per_step": float(a[:, 2].mean()),
        "cg_iterations_per_step": float(a[:, 10].mean()),
        "local_solves_per_step": float(a[:, 3].mean()),
        "contacts": float(a[:, 4].mean()),
        "cap_hits": int(a[:, 5].sum()),
        "contact_updates_per_s": float(a[:, 3].sum() / a[:, 1].sum()),
        "sweep_contact_updates_per_cpu_s": sweep_rate(solver),
        "step_profile": step_profile(a),
        "final_max_overlap_over_r": max_overlap(st.x, lo, hi) / RADIUS,
        "mean_rms_speed_m_per_s": float(a[:, 8].mean()),
        "mean_max_speed_m_per_s": float(a[:, 7].mean()),
    }


def migflow_python():
    """The MigFlow venv's interpreter, set up on first use; (path or None, reason)."""
    py = VENV / "bin" / "python"
    if py.exists():
        return py, ""
    base = shutil.which("pyenv")
    root = (
        subprocess.run([base, "root"], capture_output=True, text=True).stdout.strip()
        if base
        else ""
    )
    py311 = Path(root) / "versions" / "3.11.7" / "bin" / "python3"
    if not py311.exists():
        return None, "no Python 3.11 interpreter for MigFlow"
    try:
        subprocess.run([str(py311), "-m", "venv", str(VENV)], check=True, timeout=300)
        (VENV / ".gitignore").write_text("*\n")
        subprocess.run(
            [
                str(py),
                "-m",
                "pip",
                "install",
                "-q",
                "migflow==1.4",
                "numpy",
                "scipy",
                "gmsh",
                "mkl==2024.2.2",
            ],
            check=True,
            timeout=1200,
        )
    except (subprocess.SubprocessError, OSError) as err:
        return None, f"MigFlow setup failed: {err}"
    return py, ""


def run_migflow(py, x, lo, hi, steps, tol=TOL_DISTANCE):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "packing.npz"
        np.savez(path, x=x, r=np.full(len(x), RADIUS), density=DENSITY, lo=lo, hi=hi)
        env = dict(os.environ, MKL_NUM_THREADS="1", OMP_NUM_THREADS="1")
        proc = subprocess.run(
            [
                str(py),
                str(HERE / "migflow" / "contacts.py"),
                str(path),
                str(DT),
                str(tol),
                str(steps + 1),
                str(FRICTION),
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=7200,
        )
    if proc.returncode != 0:
        return {"skipped": f"MigFlow run failed: {proc.stderr[-500:]}"}
    d = json.loads(proc.stdout.strip().splitlines()[-1])
    t_step = np.array(d["time_step"][1:])
    t_solve = np.array(d["time_contacts_solve"][1:])
    it = np.array(d["iterations"][1:])
    return {
        "tol_m": tol,
        "first_step": {
            "cpu_time_s": d["cpu_time_step"][0],
            "iterations": d["iterations"][0],
        },
        "time_per_step_s": float(t_step.mean()),
        "cpu_time_per_step_s": float(np.mean(d["cpu_time_step"][1:])),
        "time_contacts_solve_per_step_s": float(t_solve.mean()),
        "median_time_contacts_solve_per_step_s": float(np.median(t_solve)),
        "iterations_per_step (MigFlow's count)": float(np.abs(it).mean()),
        "not_converged_steps": int(np.sum(it < 0)),
        "contacts_final": d["contacts"],
        "final_max_overlap_over_r": max_overlap(np.array(d["x_final"]), lo, hi) / RADIUS,
        "mean_rms_speed_m_per_s": float(np.mean(d["v_rms"][1:])),
        "mean_max_speed_m_per_s": float(np.mean(d["v_max"][1:])),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2,400 disks, 40 steps")
    ap.add_argument("--no-migflow", action="store_true", help="skip the MigFlow comparison")
    ap.add_argument(
        "--out", default=None, help="JSON file (default bench/results/grains_step.json)"
    )
    ap.add_argument(
        "--cases",
        default="",
        help="comma-separated case names and/or 'accuracy' (default: all); merged into --out",
    )
    ap.add_argument("--no-accuracy", action="store_true", help="skip the tolerance comparison")
    args = ap.parse_args(argv)
    py, reason = (None, "--no-migflow") if args.no_migflow else migflow_python()
    results = {
        "machine": platform.node(),
        "cpu_count": os.cpu_count(),
        "numba_threads": os.environ.get("NUMBA_NUM_THREADS", "default"),
        "dt_s": DT,
        "tolerance_m_per_s": TOL_DISTANCE / DT,
        "migflow_tol_m": TOL_DISTANCE,
        "friction": FRICTION,
        "radius_m": RADIUS,
        "notes": NOTES,
        "load_average_start": os.getloadavg(),
        "cases": {},
    }
    out = results_path("grains_step.json", args.quick, args.out)
    chosen = set(args.cases.split(",")) if args.cases else None
    if chosen is not None and out.exists():  # rerun some cases, keep the others
        kept = json.loads(out.read_text())
        results["cases"] = kept.get("cases", {})
        if "accuracy" in kept:
            results["accuracy"] = kept["accuracy"]
    for name, dim, across, layers, steps in QUICK if args.quick else CASES:
        if chosen is not None and name not in chosen:
            continue
        x, lo, hi = lattice(across, layers)
        t0 = time.perf_counter()
        case = {
            "grains": len(x),
            "dim": dim,
            "steps": steps,
            "sparge": run_sparge(x, lo, hi, steps),
        }
        if py is not None:
            case["migflow"] = run_migflow(py, x, lo, hi, steps)
            mf = case["migflow"].get("time_contacts_solve_per_step_s")
            if mf:
                case["contact_time_ratio_sparge_over_migflow"] = (
                    case["sparge"]["time_gauss_seidel_per_step_s"]
                    + case["sparge"]["time_detection_per_step_s"]
                ) / mf
                # MigFlow times its contact solve with clock() (CPU time)
                case["contact_cpu_time_ratio_sparge_over_migflow"] = (
                    case["sparge"]["cpu_time_contacts_per_step_s"] / mf
                )
                mf_median = case["migflow"]["median_time_contacts_solve_per_step_s"]
                # MigFlow's timer reads ~1e-311 on some steps of the 100,000-disk case
                case["median_contact_cpu_time_ratio_sparge_over_migflow"] = (
                    case["sparge"]["median_cpu_time_contacts_per_step_s"] / mf_median
                    if mf_median > 1e-9
                    else None
                )
                case["step_cpu_time_ratio_sparge_over_migflow"] = (
                    case["sparge"]["cpu_time_per_step_s"] / case["migflow"]["cpu_time_per_step_s"]
                )
        else:
            case["migflow"] = {"skipped": reason}
        case["wall_s"] = time.perf_counter() - t0
        case["load_average"] = os.getloadavg()
        results["cases"][name] = case
        print(name, json.dumps(case, indent=1), flush=True)
        out.write_text(json.dumps(results, indent=2))
    if not (args.quick or args.no_accuracy) and (chosen is None or "accuracy" in chosen):
        results["accuracy"] = accuracy(py)
        print("accuracy", json.dumps(results["accuracy"], indent=1), flush=True)
    out.write_text(json.dumps(results, indent=2))
    print("wrote", out)


def accuracy(py):
    """Both codes on one packing at several tolerances (velocity tolerances for sparge,
    distance tolerances for MigFlow: tol / dt is the same velocity)."""
    name, across, layers, steps, sparge_tols, migflow_tols = ACCURACY
    x, lo, hi = lattice(across, layers)
    keys = (
        "cpu_time_per_step_s",
        "median_time_contacts_per_step_s",
        "sweeps_per_step",
        "cap_hits",
        "final_max_overlap_over_r",
        "mean_rms_speed_m_per_s",
        "mean_max_speed_m_per_s",
    )
    res = {"case": name, "steps": steps, "sparge": [], "migflow": []}
    for tol in sparge_tols:
        r = run_sparge(x, lo, hi, steps, tol)
        res["sparge"].append({"tolerance_m_per_s": tol} | {k: r[k] for k in keys})
    if py is not None:
        for tol in migflow_tols:
            res["migflow"].append(run_migflow(py, x, lo, hi, steps, tol))
    res["load_average"] = os.getloadavg()
    return res


if __name__ == "__main__":
    sys.exit(main())
