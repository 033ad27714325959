"""Fluid step benchmark: time per step, Newton and linear iterations, assembly versus solve.

A unit box, water entering through a bottom inlet and leaving at the top (one fluid), or air
entering water (two fluids, the air-injection pattern), about 10k, 40k and 160k triangles,
MUMPS and the GMRES + Schur fieldsplit option, on 1 and 2 ranks (each rank count in its own
``mpiexec`` subprocess). Results: bench/results/fluid_step.json.

    python bench/fluid_step.py [--quick] [--ranks 1 2] [--steps 10] [--no-migflow]

Side by side with MigFlow 1.4 (serial): a lid-driven unit cavity, one fluid, gmsh meshes of the
same cell size (about 12k nodes), time per fluid step of each code and their ratio. MigFlow
lives in its own Python 3.11 venv, bench/.migflow-venv (created with pip when missing, MKL 1
thread); the comparison is skipped with a message when it cannot be set up.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SIZES = {"10k": 71, "40k": 141, "160k": 283}  # 2 n^2 triangles


def worker(args):
    try:
        import dolfinx_solver  # noqa: F401
    except ImportError:
        pass
    import dolfinx
    import numpy as np
    from mpi4py import MPI

    from fluid import BoundaryCondition, FluidConfig, FluidSolver, Phase, SolverConfig
    from meshes.domain import tag_boundaries

    comm = MPI.COMM_WORLD
    rows = []
    for size in args.sizes:
        n = SIZES[size]
        mesh = dolfinx.mesh.create_unit_square(comm, n, n)
        domain = tag_boundaries(
            mesh,
            {
                "walls": lambda x: np.isclose(x[0], 0) | np.isclose(x[0], 1) | np.isclose(x[1], 0),
                "top": lambda x: np.isclose(x[1], 1),
                "inlet": lambda x: np.isclose(x[1], 0) & (np.abs(x[0] - 0.5) <= 0.05 + 1e-12),
            },
        )
        for fluids in args.fluids:
            for linear in args.linear:
                phases = (Phase("water", 1000.0, 1e-3),)
                if fluids == 2:
                    phases = phases + (Phase("air", 1.2, 1.8e-5),)
                config = FluidConfig(
                    phases=phases,
                    initial_concentration="1",
                    boundaries={
                        "walls": BoundaryCondition("no_slip"),
                        "top": BoundaryCondition("outlet", phase="air" if fluids == 2 else ""),
                        "inlet": BoundaryCondition(
                            "inlet", flow_rate=2e-3, phase="air" if fluids == 2 else ""
                        ),
                    },
                    solver=SolverConfig(linear=linear),
                )
                start = time.perf_counter()
                solver = FluidSolver(domain, config)
                setup = time.perf_counter() - start
                for _ in range(args.warmup):
                    solver.step(args.dt)
                stats, walls = [], []
                for _ in range(args.steps):
                    start = time.perf_counter()
                    stats.append(solver.step(args.dt))
                    walls.append(time.perf_counter() - start)
                wall = comm.allreduce(float(np.mean(walls)), MPI.MAX)
                row = {
                    "triangles": comm.allreduce(mesh.topology.index_map(2).size_local, MPI.SUM),
                    "size": size,
                    "fluids": fluids,
                    "linear": linear,
                    "ranks": comm.size,
                    "setup_s": comm.allreduce(setup, MPI.MAX),
                    "step_s": wall,
                    "assembly_s": comm.allreduce(
                        float(np.mean([s.assembly_s for s in stats])), MPI.MAX
                    ),
                    "newton_its": float(np.mean([s.newton_its for s in stats])),
                    "linear_its": float(np.mean([s.linear_its for s in stats])),
                }
                row["solve_s"] = row["step_s"] - row["assembly_s"]
                rows.append(row)
                if comm.rank == 0:
                    print(json.dumps(row), flush=True)
                del solver
    if comm.rank == 0:
        Path(args.worker_out).write_text(json.dumps(rows))


MIGFLOW_VENV = HERE / ".migflow-venv"
MIGFLOW_PACKAGES = ["migflow==1.4", "numpy", "scipy", "gmsh", "mkl==2024.2.2"]


def _migflow_python():
    """The MigFlow venv's interpreter, created if missing; None (with a message) if it fails."""
    python = MIGFLOW_VENV / "bin" / "python"
    if python.exists():
        return python
    try:
        root = subprocess.run(["pyenv", "root"], capture_output=True, text=True, check=True)
        base = Path(root.stdout.strip()) / "versions" / "3.11.7" / "bin" / "python3"
        subprocess.run([str(base), "-m", "venv", str(MIGFLOW_VENV)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", *MIGFLOW_PACKAGES], check=True)
    except (OSError, subprocess.CalledProcessError) as error:
        print(f"MigFlow comparison skipped: cannot create {MIGFLOW_VENV} ({error})")
        return None
    return python


def cavity_worker(args, petsc_options=None, linear="mumps", reuse=False):
    """sparge on the lid-driven cavity (the same scene as bench/migflow_cavity.py);
    ``{"snes_type": "ksponly"}`` makes it one Newton iteration per step, as MigFlow does."""
    try:
        import dolfinx_solver  # noqa: F401
    except ImportError:
        pass
    import numpy as np

    from fluid import BoundaryCondition, FluidConfig, FluidSolver, Phase, SolverConfig
    from meshes import MeshSpec, build_mesh

    domain = build_mesh(MeshSpec(dim=2, size=(1.0, 1.0), cell_size=args.cavity_h))
    walls = {name: BoundaryCondition("no_slip") for name in ("bottom", "left", "right")}
    config = FluidConfig(
        phases=(Phase("water", 1000.0, 1e-3),),
        gravity=(0.0, 0.0),
        boundaries={**walls, "top": BoundaryCondition("velocity", velocity=("0.01", "0"))},
        solver=SolverConfig(
            linear=linear, reuse_factorisation=reuse, petsc_options=petsc_options or {}
        ),
    )
    solver = FluidSolver(domain, config)
    solver.step(args.dt)
    stats, walls_s = [], []
    for _ in range(args.steps):
        start = time.perf_counter()
        stats.append(solver.step(args.dt))
        walls_s.append(time.perf_counter() - start)
    nodes = domain.mesh.topology.index_map(0).size_global
    return {
        "nodes": nodes,
        "step_s": float(np.mean(walls_s)),
        "newton_its": float(np.mean([s.newton_its for s in stats])),
    }


def migflow_comparison(args, env):
    python = _migflow_python()
    if python is None:
        return None
    command = [
        str(python),
        str(HERE / "migflow_cavity.py"),
        str(args.cavity_h),
        str(args.steps),
        str(args.dt),
    ]
    run = subprocess.run(
        command, capture_output=True, text=True, env=dict(env, MKL_NUM_THREADS="1")
    )
    lines = [line for line in run.stdout.splitlines() if line.startswith('{"nodes"')]
    if run.returncode != 0 or not lines:
        print(f"MigFlow comparison skipped: its run failed ({run.stderr[-500:]})")
        return None
    migflow = json.loads(lines[-1])
    # converged Newton (MUMPS each iteration; GMRES with a lagged LU) and one Newton
    # iteration per step, which is what MigFlow does
    ours = {
        "newton_mumps": cavity_worker(args),
        "newton_lagged_lu": cavity_worker(args, linear="lagged_lu"),
        # and the Jacobian of a step's first Newton iteration kept for its others (chord)
        "newton_lagged_lu_chord": cavity_worker(args, linear="lagged_lu", reuse=True),
        "one_newton_mumps": cavity_worker(args, {"snes_type": "ksponly"}),
    }
    result = {
        "cell_size": args.cavity_h,
        "dt": args.dt,
        "migflow": migflow,
        "sparge": ours,
        "ratio_sparge_over_migflow": {
            name: row["step_s"] / migflow["step_s"] for name, row in ours.items()
        },
    }
    print(json.dumps(result))
    return result


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--sizes", nargs="+", default=None, choices=list(SIZES))
    p.add_argument("--fluids", type=int, nargs="+", default=[1, 2])
    p.add_argument("--linear", nargs="+", default=["mumps", "lagged_lu", "fieldsplit"])
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--dt", type=float, default=1e-3)
    p.add_argument("--no-migflow", action="store_true", help="skip the MigFlow comparison")
    p.add_argument("--cavity-h", type=float, default=0.0098, help="cavity cell size (~12k nodes)")
    p.add_argument("--worker-out", default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.sizes is None:
        args.sizes = ["10k"] if args.quick else list(SIZES)
    if args.steps is None:
        args.steps = 3 if args.quick else 10
    if args.worker_out:
        return worker(args)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    mpiexec = Path(sys.executable).parent / "mpiexec"
    results = []
    for ranks in args.ranks:
        with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as handle:
            out = handle.name
        command = [
            str(mpiexec),
            "-n",
            str(ranks),
            sys.executable,
            __file__,
            "--worker-out",
            out,
            "--steps",
            str(args.steps),
            "--warmup",
            str(args.warmup),
            "--dt",
            str(args.dt),
            "--sizes",
            *args.sizes,
            "--fluids",
            *map(str, args.fluids),
            "--linear",
            *args.linear,
        ]
        subprocess.run(command, check=True, env=env)
        results.extend(json.loads(Path(out).read_text()))
        os.unlink(out)
    comparison = None if args.no_migflow else migflow_comparison(args, env)
    target = HERE / "results" / "fluid_step.json"
    target.parent.mkdir(exist_ok=True)
    target.write_text(
        json.dumps(
            {"quick": args.quick, "dt": args.dt, "rows": results, "migflow_comparison": comparison},
            indent=2,
        )
    )
    print(f"wrote {target}")


if __name__ == "__main__":
    main()
