"""Per-step cost of the coupled loop, split by subsystem (fluid / coupling / contacts).

Two scenes shaped like MigFlow 1.4's examples (REFERENCES.md, "MigFlow 1.4 timings"):

- ``depot``: examples/depot.py: 2,400 disks (r = 2.5 mm, 1500 kg/m^3) on a square lattice in the
  top 15 cm of a 0.4 x 0.6 m box of water, mesh size 2 cm (about 750 nodes), dt = 1 ms,
  2 grain sub-steps;
- ``bubbling_bed``: 2d_bubbling_fluidized_bed.py: 3,819 glass grains of 1 mm in nitrogen,
  8 x 25 cm, mesh size 1.5 mm (about 12k nodes), a Hele-Shaw gap of 1.5 cm, 1.71 m/s through
  the bottom except a 1.3 cm nozzle (a wall here), dt = 1 ms.

    python bench/coupled_step.py [--quick] [--steps N] [--scenes depot,bubbling_bed]
                                 [--migflow PYTHON] [--linear mumps|lagged_lu|fieldsplit]
                                 [--chord] [--newton converged|single] [--out FILE.json]

writes bench/results/coupled_step.json: per scene the mean ms per step of each timer over the
timed steps (after untimed warm-up steps that include the numba and form compilation), the
MigFlow reference numbers as published in REFERENCES.md (labelled: not measured in this run) and,
with ``--migflow PYTHON`` (MigFlow's own Python 3.11 venv), MigFlow's depot run on this machine
in the same invocation (bench/migflow_depot.py, total per step only).
"""

import argparse
import json
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

import meshes
from coupling.coupled import CoupledSimulation, CouplingConfig
from coupling.scene import Scene, TimeConfig
from fluid import BoundaryCondition, FluidConfig, Phase, SolverConfig
from grains.config import ContactConfig, GaussSeidelConfig, GrainsConfig, Material
from grains.state import GrainState

RESULTS = Path(__file__).parent / "results" / "coupled_step.json"
#: the fluid's solver settings for every scene (``--linear``, ``--chord``)
SOLVER = {"config": SolverConfig()}

#: REFERENCES.md, "MigFlow 1.4 timings on this kind of machine (1 MKL thread, Pardiso)", ms
MIGFLOW_PUBLISHED = {
    "depot": {"total": 41.0, "fluid": 12.0, "coupling": 5.0, "contacts": 21.0},
    "bubbling_bed": {"total": 259.0, "fluid": 142.0, "coupling": 14.0, "contacts": 55.0},
}


def depot(quick: bool):
    width, height, r, rho_p = 0.4, 0.6, 2.5e-3, 1500.0
    origin = (-width / 2, -height / 2)
    eps = 1e-8
    x = np.arange(r - eps, width - r + eps, 2 * r) + origin[0]
    y = np.arange(-r, -0.15, -2 * r) - origin[1]
    X, Y = np.meshgrid(x, y)
    state = GrainState.from_radii(np.c_[X.ravel(), Y.ravel()], r, rho_p)
    bcs = {name: BoundaryCondition("no_slip") for name in meshes.SIDE_NAMES[2]}
    scene = Scene(
        name="depot",
        dim=2,
        mesh=meshes.MeshSpec(dim=2, size=(width, height), origin=origin, cell_size=0.02),
        fluid=FluidConfig(
            phases=(Phase("water", 1000.0, 1e-3),), boundaries=bcs, solver=SOLVER["config"]
        ),
        grains=GrainsConfig(
            materials=(Material("grain", rho_p),),
            gauss_seidel=GaussSeidelConfig(tolerance=1e-4 * r / 1e-3),
        ),
        coupling=CouplingConfig(),
        time=TimeConfig(dt=1e-3, t_end=1.0, grain_substeps=2),
    )
    return scene, state


def bubbling_bed(quick: bool):
    cm = 0.01
    width, height, nozzle, r, rho_p = 8 * cm, 25 * cm, 1.3 * cm, 0.05 * cm, 2500.0
    origin = (-width / 2, 0.0)
    n_p = int(int(75e-3 / rho_p / (4 / 3 * np.pi * r**3)) / int(1.5 * cm / (2 * r)))
    gap = r
    step = 2 * r + gap
    x1 = np.arange(-width / 2, width / 2 - 2 * r, step)
    y1 = np.arange(r + gap, 1.0 - r - gap, np.sqrt(3) * step)
    x2 = np.arange(-width / 2 + r, width / 2 - 2 * r, step)
    y2 = y1 + np.sqrt(3) * step / 2
    X1, Y1 = np.meshgrid(x1, y1)
    X2, Y2 = np.meshgrid(x2, y2)
    x = np.concatenate([X1.ravel(), X2.ravel()])
    y = np.concatenate([Y1.ravel(), Y2.ravel()])
    x += (width - (x.max() - x.min())) / 2
    y -= y.min() - origin[1] - r
    order = np.argsort(y, kind="stable")[:n_p]
    state = GrainState.from_radii(np.c_[x[order], y[order]], r, rho_p)
    inflow = ("0", "1.71")
    bcs = {
        "bottom": BoundaryCondition("velocity", velocity=inflow),
        "top": BoundaryCondition("outlet"),
        "left": BoundaryCondition("no_slip"),
        "right": BoundaryCondition("no_slip"),
        "nozzle": BoundaryCondition("no_slip"),
    }
    scene = Scene(
        name="bubbling_bed",
        dim=2,
        mesh=meshes.MeshSpec(
            dim=2,
            size=(width, height),
            origin=origin,
            cell_size=0.15 * cm,
            inlets=(meshes.InletSpec(name="nozzle", width=nozzle, cell_size=0.15 * cm),),
        ),
        fluid=FluidConfig(
            phases=(Phase("nitrogen", 1.204, 2e-5),), boundaries=bcs, solver=SOLVER["config"]
        ),
        grains=GrainsConfig(
            materials=(Material("glass", rho_p),),
            contact=ContactConfig(friction=0.3),
            gauss_seidel=GaussSeidelConfig(tolerance=1e-4 * r / 1e-3),
        ),
        coupling=CouplingConfig(hele_shaw_gap=1.5 * cm),
        time=TimeConfig(dt=1e-3, t_end=1.0),
    )
    return scene, state


SCENES = {"depot": depot, "bubbling_bed": bubbling_bed}
TIMERS = ("fluid", "coupling", "contacts")


def measure(name: str, steps: int, warmup: int, quick: bool) -> dict:
    comm = MPI.COMM_WORLD
    scene, state = SCENES[name](quick)
    start = time.perf_counter()
    sim = CoupledSimulation(scene, comm, grains=state).initialise()
    setup = time.perf_counter() - start
    for _ in range(warmup):
        sim.step()
    before = {k: sim.timer.seconds.get(k, 0.0) for k in TIMERS}
    start = time.perf_counter()
    newton = 0
    for _ in range(steps):
        stats = sim.step()
        newton += stats.fluid.newton_its
    total = time.perf_counter() - start
    split = {k: 1e3 * (sim.timer.seconds.get(k, 0.0) - before[k]) / steps for k in TIMERS}
    split = {k: comm.allreduce(v, MPI.MAX) for k, v in split.items()}
    nodes = sim.domain.mesh.topology.index_map(0).size_global
    return {
        "grains": int(sim.state.n),
        "mesh_nodes": int(nodes),
        "dt": scene.time.dt,
        "grain_substeps": scene.time.grain_substeps,
        "steps_timed": steps,
        "warmup_steps": warmup,
        "setup_s": setup,
        "ms_per_step": {"total": comm.allreduce(1e3 * total / steps, MPI.MAX), **split},
        "newton_its_per_step": newton / steps,
        "grain_max_speed": float(np.abs(sim.state.v).max()),
    }


def migflow_depot(python: str, steps: int) -> dict:
    env = dict(os.environ, MKL_NUM_THREADS="1", OMP_NUM_THREADS="1")
    script = Path(__file__).with_name("migflow_depot.py")
    out = subprocess.run(
        [python, str(script), str(steps)], capture_output=True, text=True, env=env, check=True
    )
    line = next(x for x in out.stdout.splitlines() if x.startswith('{"grains"'))
    return json.loads(line)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="few steps, the depot scene only")
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--scenes", default=None, help="comma-separated: depot,bubbling_bed")
    p.add_argument("--migflow", default=None, help="python of MigFlow's venv (live depot run)")
    p.add_argument("--linear", default="mumps", choices=["mumps", "lagged_lu", "fieldsplit"])
    p.add_argument("--chord", action="store_true", help="reuse_factorisation (chord Newton)")
    p.add_argument(
        "--newton",
        default="converged",
        choices=["converged", "single"],
        help="solver.newton: converged Newton or one iteration per step (MigFlow's)",
    )
    p.add_argument("--out", default=None, help=f"JSON file (default {RESULTS})")
    args = p.parse_args(argv)
    SOLVER["config"] = SolverConfig(
        linear=args.linear, reuse_factorisation=args.chord, newton=args.newton
    )
    out = Path(args.out) if args.out else RESULTS
    names = args.scenes.split(",") if args.scenes else (["depot"] if args.quick else list(SCENES))
    steps = args.steps or (5 if args.quick else 30)
    comm = MPI.COMM_WORLD
    results = {
        "benchmark": "coupled_step",
        "machine": platform.processor() or platform.machine(),
        "ranks": comm.size,
        "note": "contended 2-core machine unless rerun on a quiet one; ms per coupled step",
        "fluid_solver": {
            "linear": args.linear,
            "reuse_factorisation": args.chord,
            "newton": args.newton,
        },
        "scenes": {},
    }
    for name in names:
        entry = measure(name, steps, warmup=2, quick=args.quick)
        entry["migflow_published_ms"] = MIGFLOW_PUBLISHED[name]
        entry["migflow_published_note"] = (
            "REFERENCES.md (MigFlow 1.4, 1 MKL thread, Pardiso): not measured in this run"
        )
        results["scenes"][name] = entry
        if comm.rank == 0:
            print(name, json.dumps(entry["ms_per_step"]), flush=True)
    if args.migflow and "depot" in names and comm.rank == 0:
        live = migflow_depot(args.migflow, steps)
        results["scenes"]["depot"]["migflow_live"] = live
        print("migflow depot (same run)", json.dumps(live), flush=True)
    if comm.rank == 0:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=2) + "\n")
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
