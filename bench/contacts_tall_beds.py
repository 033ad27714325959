"""Contacts in tall beds at rest: sweeps and time to tolerance against bed height (issue #18).

Scene: equal disks of radius r on a triangular lattice (rows of ``across`` and ``across - 1``
disks, each resting on two below), ``layers`` rows high between two side walls, on a floor,
under gravity; dry (the buoyant weight of an immersed bed changes g only). A bed at rest: the
exact answer is v = 0 and a floor force equal to the bed's weight. Each height runs ``steps``
steps of dt from rest (the first from zero impulses, the others warm-started), with the
solver's default settings (``grains.GaussSeidelConfig()``) unless ``--tolerance`` /
``--max-sweeps`` say otherwise, and records per step: sweeps, CG iterations, whether the cap
stopped it, its residual, the contact CPU time, and after the last step the floor's force over
the bed's weight and the largest grain speed.

    python bench/contacts_tall_beds.py [--quick] [--layers 10,25,50,100,200,400]
        [--random-layers 10,25,50,100] [--across 20] [--steps 20] [--tolerance T]
        [--max-sweeps N] [--no-migflow] [--plates MU,K,GAP] [--out PATH]

``--plates 0.3,1,2.4``: the beds between Hele-Shaw plates (``grains.PlatesConfig``: friction
0.3, Janssen coefficient 1, a gap of 2.4 radii), no MigFlow; the JSON then also records the
walls' and the plates' share of the weight (contacts_tall_beds_plates.json).

The random beds are gravity deposits of radii r (1 +- 0.2) in the same box (the first step of
each starts from zero impulses, as a scene's first step does). MigFlow 1.4's scontact runs the
same beds and steps in its own venv (``bench/grains_step.py``'s, made on first use), its
tolerance the distance tolerance x dt (the same stopping rule: bench/grains_step.py's notes).
"""

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np
from grains_step import migflow_python
from results_path import results_path, run_header

try:
    import dolfinx_solver  # noqa: F401  (MPI before dolfinx, for the PyPI wheel: run_header)
except ImportError:
    pass

from grains import (
    ContactConfig,
    GaussSeidelConfig,
    GrainsConfig,
    GrainSolver,
    GrainState,
    PlatesConfig,
    Walls,
)

HERE = Path(__file__).resolve().parent
RADIUS = 5e-4  # m
DENSITY = 1050.0  # kg/m^3 (polystyrene)
DT = 1e-4  # s
FRICTION = 0.3


def triangular_bed(across: int, layers: int):
    """Centres of a triangular lattice of touching disks between walls at x = 0 and
    x = 2 r across, the first row on the floor y = 0; the box (lo, hi)."""
    pitch = 2.0 * RADIUS
    rows = []
    for k in range(layers):
        count = across if k % 2 == 0 else across - 1
        x = RADIUS + pitch * np.arange(count) + (RADIUS if k % 2 else 0.0)
        y = np.full(count, RADIUS + k * pitch * np.sqrt(3.0) / 2.0)
        rows.append(np.c_[x, y])
    x = np.concatenate(rows)
    lo = np.zeros(2)
    hi = np.array([pitch * across, 2.0 * x[:, 1].max() + pitch])
    return x, lo, hi


def _deposit_size(across: int, layers: int) -> tuple[float, int]:
    """A box ``across`` mean diameters wide [m], and as many grains as fill ``layers`` rows of
    the triangular lattice at a packing fraction of 0.82."""
    width = 2.0 * RADIUS * across
    return width, int(0.82 * width * layers * np.sqrt(3.0) * RADIUS / (np.pi * RADIUS**2))


def random_bed(across: int, layers: int, seed: int = 0):
    """A gravity deposit (``grains.generation.deposit``) of radii uniform in r (1 +- 0.2), as
    many as fill ``layers`` rows of the triangular lattice at a packing fraction of 0.82, in a
    box ``across`` mean diameters wide; (radii, centres, lo, hi, seconds to make it)."""
    from grains import GenerationConfig
    from grains.generation import deposit

    width, count = _deposit_size(across, layers)
    lo, hi = np.zeros(2), np.array([width, 4.0 * RADIUS * layers + 4 * RADIUS])
    config = GrainsConfig(
        generation=GenerationConfig(
            count=count, radius_min=0.8 * RADIUS, radius_max=1.2 * RADIUS, seed=seed
        ),  # fmt: skip
        contact=ContactConfig(friction=FRICTION),
    )
    c0 = time.perf_counter()
    bed = deposit(config, lo, hi)
    return bed.state.r.copy(), bed.state.x.copy(), lo, hi, time.perf_counter() - c0


def sequential_bed(across: int, layers: int, seed: int = 0):
    """The same grains as ``random_bed`` seated one by one (``grains.sequential.place``): a bed
    at rest by construction; (radii, centres, lo, hi, seconds to make it)."""
    from grains.sequential import place

    width, count = _deposit_size(across, layers)
    rng = np.random.default_rng(seed)
    radii = rng.uniform(0.8 * RADIUS, 1.2 * RADIUS, count)
    c0 = time.perf_counter()
    x, _ = place(radii, rng.random(count), 0.0, width, 0.0)
    made = time.perf_counter() - c0
    lo, hi = np.zeros(2), np.array([width, 2.0 * x[:, 1].max() + 4 * RADIUS])
    return radii, x, lo, hi, made


def run_migflow(python, x, radii, lo, hi, steps: int, tolerance: float) -> dict:
    """MigFlow 1.4's scontact on the same bed (``bench/migflow/contacts.py`` in its venv):
    the same steps from zero impulses, its tolerance the distance ``tolerance`` dt."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bed.npz"
        r = np.broadcast_to(np.asarray(radii, dtype=float), (len(x),))
        np.savez(path, x=x, r=r, density=DENSITY, lo=lo, hi=hi)
        env = dict(os.environ, MKL_NUM_THREADS="1", OMP_NUM_THREADS="1")
        command = [str(python), str(HERE / "migflow" / "contacts.py"), str(path), str(DT),
                   str(tolerance * DT), str(steps), str(FRICTION)]  # fmt: skip
        done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=7200)
    if done.returncode != 0:
        return {"skipped": f"MigFlow run failed: {done.stderr[-500:]}"}
    d = json.loads(done.stdout.strip().splitlines()[-1])
    iterations = np.array(d["iterations"])
    return {
        "first_step": {
            "iterations": int(abs(iterations[0])),
            "converged": bool(iterations[0] >= 0),
            "cpu_time_s": d["cpu_time_step"][0],
        },  # fmt: skip
        "warm_steps": {
            "steps": steps - 1,
            "not_converged": int(np.sum(iterations[1:] < 0)),
            "iterations_median (MigFlow's count)": float(np.median(np.abs(iterations[1:]))),
            "cpu_time_per_step_s": float(np.median(d["cpu_time_step"][1:])),
        },
        "max_speed_m_per_s": float(d["v_max"][-1]),
    }


def run(layers: int, across: int, steps: int, gauss_seidel: GaussSeidelConfig,
        kind: str = "lattice", migflow=None, plates=None) -> dict:  # fmt: skip
    made = 0.0
    if kind == "lattice":
        x, lo, hi = triangular_bed(across, layers)
        radii = RADIUS
    elif kind == "random":
        radii, x, lo, hi, made = random_bed(across, layers)
    else:
        radii, x, lo, hi, made = sequential_bed(across, layers)
    state = GrainState.from_radii(x, radii, DENSITY)
    config = GrainsConfig(
        contact=ContactConfig(friction=FRICTION, alert_distance=0.5 * RADIUS),
        gauss_seidel=gauss_seidel,
        plates=plates or PlatesConfig(),
    )
    walls = Walls.box(lo, hi)
    solver = GrainSolver(state, config, walls, gravity=np.array([0.0, -9.81]))
    rows = []
    for _ in range(steps):
        c0 = time.thread_time()
        s = solver.step(DT)
        rows.append((s.iterations, s.cg_iterations, s.cap_hit, s.residual, s.tolerance,
                     time.thread_time() - c0))  # fmt: skip
    a = np.array(rows, dtype=float)
    weight = float(state.m.sum() * 9.81)
    floor = int(np.flatnonzero(walls.tag == 2)[0])
    floor_force = float(-solver.wall_impulses()[floor, 1] / DT)  # the grains push down
    walls_force = float(-solver.wall_impulses()[:, 1].sum() / DT)
    plates_force = float(solver.plate_forces(DT)[:, 1].sum())
    baseline = {"skipped": "no MigFlow venv (--no-migflow, or its setup failed)"}
    if migflow is not None:
        baseline = run_migflow(migflow, x, radii, lo, hi, steps, gauss_seidel.tolerance)
    return {
        "migflow": baseline,
        "bed": kind,
        "layers": layers,
        "grains": int(state.n),
        "seconds_to_make": made,
        "contacts": int(solver.contacts().pn.size),
        "first_step": {
            "sweeps": int(a[0, 0]),
            "cg_iterations": int(a[0, 1]),
            "cap_hit": bool(a[0, 2]),
            "residual_m_per_s": a[0, 3],
            "cpu_time_s": a[0, 5],
        },  # fmt: skip
        "warm_steps": {
            "steps": steps - 1,
            "cap_hits": int(a[1:, 2].sum()),
            "sweeps_median": float(np.median(a[1:, 0])),
            "sweeps_max": int(a[1:, 0].max()),
            "cg_iterations_median": float(np.median(a[1:, 1])),
            "residual_over_tolerance_max": float(np.max(a[1:, 3] / a[1:, 4])),
            "cpu_time_per_step_s": float(np.median(a[1:, 5])),
        },
        "floor_force_over_weight": floor_force / weight,
        "walls_and_plates_force_over_weight": (walls_force + plates_force) / weight,
        "plates_force_over_weight": plates_force / weight,
        "max_speed_m_per_s": float(np.linalg.norm(state.v, axis=1).max()),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layers", default="10,25,50,100,200,400")
    parser.add_argument("--across", type=int, default=20)
    parser.add_argument(
        "--random-layers",
        default="10,25,50,100",
        help="heights of the random beds (their deposit takes minutes past 100)",
    )
    parser.add_argument("--sequential-layers", default="10,25,50,100,200,400")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--tolerance", type=float, default=None)
    parser.add_argument("--max-sweeps", type=int, default=None)
    parser.add_argument("--quick", action="store_true", help="10 and 50 layers, 5 steps")
    parser.add_argument("--no-migflow", action="store_true", help="without MigFlow's baseline")
    parser.add_argument("--out", default=None)
    parser.add_argument(
        "--plates", default=None, metavar="MU,K,GAP",
        help="Hele-Shaw plates: friction mu_p, Janssen K, gap in grain radii (no MigFlow)",
    )  # fmt: skip
    args = parser.parse_args()
    plates = None
    if args.plates:
        mu_p, janssen, gap = (float(v) for v in args.plates.split(","))
        plates = PlatesConfig(friction=mu_p, janssen=janssen, gap=gap * RADIUS)
        migflow_wanted = False
    else:
        migflow_wanted = not args.no_migflow
    if args.quick:
        args.layers, args.random_layers, args.steps = "10,50", "10", 5
        args.sequential_layers = "10,50"
    defaults = GaussSeidelConfig()
    gauss_seidel = GaussSeidelConfig(
        tolerance=args.tolerance or defaults.tolerance,
        max_iterations=args.max_sweeps or defaults.max_iterations,
    )
    migflow, why = (None, "--no-migflow or --plates") if not migflow_wanted else migflow_python()
    if migflow is None:
        print(f"MigFlow skipped: {why}")
    run(3, args.across, 2, gauss_seidel)  # numba's cache loaded outside the timings
    load = os.getloadavg()[0]
    results = []
    heights = {"lattice": args.layers, "random": args.random_layers,
               "sequential": args.sequential_layers}  # fmt: skip
    for kind, values in heights.items():
        for layers in (int(v) for v in values.split(",") if v):
            results.append(
                run(layers, args.across, args.steps, gauss_seidel, kind, migflow, plates)
            )
            r = results[-1]
            first, warm = r["first_step"], r["warm_steps"]
            print(f"{kind} {layers:4d} layers, {r['grains']:5d} grains, made in "
                  f"{r['seconds_to_make']:.0f} s: first step {first}, warm {warm}, floor/weight "
                  f"{r['floor_force_over_weight']:.5f} (walls and plates "
                  f"{r['walls_and_plates_force_over_weight']:.5f}), max speed "
                  f"{r['max_speed_m_per_s']:.2e}",
                  flush=True)  # fmt: skip
    record = run_header("contacts_tall_beds", args.quick) | {
        "scene": __doc__.split("\n\n")[1].replace("\n", " "),
        "radius_m": RADIUS, "density": DENSITY, "dt_s": DT, "friction": FRICTION,
        "across": args.across,
        "tolerance_m_per_s": gauss_seidel.tolerance,
        "max_sweeps": gauss_seidel.max_iterations,
        "plates": None if plates is None else dataclasses.asdict(plates),
        "load_before": load, "load_after": os.getloadavg()[0],
        "results": results,
    }  # fmt: skip
    name = "contacts_tall_beds_plates.json" if plates else "contacts_tall_beds.json"
    path = results_path(name, args.quick, args.out)
    path.write_text(json.dumps(record, indent=2) + "\n")
    print(f"written {path}")


if __name__ == "__main__":
    main()
