"""Fluid step benchmark: time per step, Newton and linear iterations, assembly versus solve.

A unit box, water entering through a bottom inlet and leaving at the top (one fluid), or air
entering water (two fluids, the air-injection pattern), about 10k, 40k and 160k triangles,
MUMPS and the GMRES + Schur fieldsplit option, on 1 and 2 ranks (each rank count in its own
``mpiexec`` subprocess). Results: bench/results/fluid_step.json.

    python bench/fluid_step.py [--quick] [--ranks 1 2] [--steps 10] [--no-migflow]
    python bench/fluid_step.py --only-cavity   # the cavity parts below, keeping the rows

Side by side with MigFlow 1.4 (serial): a lid-driven unit cavity, one fluid, gmsh meshes of the
same cell size (about 12k nodes), time per fluid step of each code and their ratio, MigFlow and
the sparge variants in turn over ``--rounds`` rounds (ratios within a round, medians over the
rounds; ``uptime`` of each round). MigFlow lives in its own Python 3.11 venv,
bench/.migflow-venv (created with pip when missing, MKL 1 thread); the comparison is skipped
with a message when it cannot be set up. Also on the cavity: ``cavity_profile``, the split of a
step into residual and Jacobian assembly, LU factorisation and solves, matrix-vector products,
the cell-wise parameters, the Dirichlet data and the rest (SNES, FGMRES, Python); and
``single_newton_accuracy``, the error of one Newton iteration per step against converged Newton.
"""

import argparse
import json
import os
import resource
import subprocess
import tempfile
import time
from pathlib import Path

from results_path import python_on_ranks, results_path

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
                step_walls = np.array(walls)
                comm.Allreduce(MPI.IN_PLACE, step_walls, op=MPI.MAX)
                row = {
                    "triangles": comm.allreduce(mesh.topology.index_map(2).size_local, MPI.SUM),
                    "size": size,
                    "fluids": fluids,
                    "linear": linear,
                    "ranks": comm.size,
                    "setup_s": comm.allreduce(setup, MPI.MAX),
                    "step_s": wall,
                    "step_walls_s": step_walls.tolist(),  # each step, the slowest rank's
                    "keeps_freed_memory": solver.keeps_freed_memory,
                    "cpus": comm.allgather(sorted(os.sched_getaffinity(0))),  # each rank's
                    "peak_rss_mib": comm.allreduce(
                        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, MPI.MAX
                    ),  # the process's so far: this row's and earlier rows' solvers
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


def _cavity_solver(args, linear="mumps", newton="converged", reuse=False, petsc_options=None):
    """sparge on the lid-driven cavity (the same scene as bench/migflow/cavity.py)."""
    try:
        import dolfinx_solver  # noqa: F401
    except ImportError:
        pass
    from fluid import BoundaryCondition, FluidConfig, FluidSolver, Phase, SolverConfig
    from meshes import MeshSpec, build_mesh

    domain = build_mesh(MeshSpec(dim=2, size=(1.0, 1.0), cell_size=args.cavity_h))
    walls = {name: BoundaryCondition("no_slip") for name in ("bottom", "left", "right")}
    config = FluidConfig(
        phases=(Phase("water", 1000.0, 1e-3),),
        gravity=(0.0, 0.0),
        boundaries={**walls, "top": BoundaryCondition("velocity", velocity=("0.01", "0"))},
        solver=SolverConfig(
            linear=linear,
            newton=newton,
            reuse_factorisation=reuse,
            petsc_options=petsc_options or {},
        ),
    )
    return FluidSolver(domain, config)


def cavity_worker(args, **variant):
    """Mean wall time of a cavity step after one untimed step, s; ``newton="single"`` is one
    Newton iteration per step, as MigFlow does."""
    import numpy as np

    solver = _cavity_solver(args, **variant)
    solver.step(args.dt)
    stats, walls_s, cpu_s = [], [], []
    for _ in range(args.steps):
        start, cpu = time.perf_counter(), time.process_time()
        stats.append(solver.step(args.dt))
        walls_s.append(time.perf_counter() - start)
        cpu_s.append(time.process_time() - cpu)
    return {
        "nodes": solver.mesh.topology.index_map(0).size_global,
        "step_s": float(np.mean(walls_s)),
        "step_cpu_s": float(np.mean(cpu_s)),
        "newton_its": float(np.mean([s.newton_its for s in stats])),
        "linear_its": float(np.mean([s.linear_its for s in stats])),
    }


def single_newton_accuracy(args, steps, dt):
    """The cavity after ``steps`` steps of ``dt`` with one Newton iteration per step against
    converged Newton (both with the lagged LU): max |v| difference over the lid speed, max |p|
    difference over max |p|, and the CPU time per step of each, s."""
    import numpy as np

    fields, cost = {}, {}
    for newton in ("converged", "single"):
        solver = _cavity_solver(args, linear="lagged_lu", newton=newton)
        start = time.process_time()
        for _ in range(steps):
            solver.step(dt)
        cost[newton] = (time.process_time() - start) / steps
        fields[newton] = (solver.v.x.array.copy(), solver.p.x.array.copy())
    (v_ref, p_ref), (v, p) = fields["converged"], fields["single"]
    return {
        "steps": steps,
        "dt": dt,
        "t_end": steps * dt,
        "v_error_over_lid_speed": float(np.abs(v - v_ref).max() / 0.01),
        "p_error_over_max_p": float(np.abs(p - p_ref).max() / np.abs(p_ref).max()),
        "max_speed_over_lid_speed": float(np.abs(v_ref).max() / 0.01),
        "step_cpu_s": cost,
    }


def _best(function, repeats):
    """The shortest of ``repeats`` calls in CPU time of this process, s (after one untimed
    call): the cost of a part with the least interference from other jobs on a shared
    machine (a time-sliced core inflates wall times, not CPU times)."""
    function()
    best = float("inf")
    for _ in range(repeats):
        start = time.process_time()
        function()
        best = min(best, time.process_time() - start)
    return best


def cavity_profile(args, linear="lagged_lu", newton="converged", repeats=10):
    """The split of one cavity step (the scene of ``cavity_worker``) into its parts.

    Each part is timed alone (best of ``repeats`` in CPU time, s) and counted over
    ``args.steps`` steps (calls per step); ``per_step_s`` is count x time, ``rest_s`` what the
    step's median CPU time leaves (FGMRES orthogonalisation, SNES, Python, and the parts'
    spread)."""
    import fluid as sparge_fluid  # noqa: F401 (MPI and h5py before dolfinx.fem.petsc)

    # isort: split
    import dolfinx
    import dolfinx.fem.petsc
    import numpy as np
    from petsc4py import PETSc

    fluid = _cavity_solver(args, linear=linear, newton=newton)
    fluid.step(args.dt)
    snes, counts = fluid.snes, {"residual": 0, "jacobian": 0, "lu_solve": 0}
    b, (residual, _, _) = snes.getFunction()
    matrix, _, (jacobian, _, _) = snes.getJacobian()

    def counted(name, function):
        def wrapper(*a):
            counts[name] += 1
            return function(*a)

        return wrapper

    snes.setFunction(counted("residual", residual), b)
    snes.setJacobian(counted("jacobian", jacobian), matrix, None)
    lu = fluid.factorisation
    if lu is not None:
        lu.apply = counted("lu_solve", lu.apply)
    factorisations = lu.factorisations if lu is not None else 0
    walls_s, cpu_s, stats = [], [], []
    for _ in range(args.steps):
        start, cpu = time.perf_counter(), time.process_time()
        stats.append(fluid.step(args.dt))
        walls_s.append(time.perf_counter() - start)
        cpu_s.append(time.process_time() - cpu)
    n = args.steps
    per_call = {name: count / n for name, count in counts.items()}
    if lu is None:  # MUMPS each Newton iteration: one factorisation and one solve each
        newton_its = float(np.mean([s.newton_its for s in stats]))
        per_call["factorisation"] = per_call["lu_solve"] = newton_its
    else:
        per_call["factorisation"] = (lu.factorisations - factorisations) / n
    per_call["matvec"] = float(np.mean([s.linear_its for s in stats])) if lu else 0.0
    per_call["cellwise_update"] = per_call["bc_application"] = 1.0

    x, y = fluid.snes.getSolution(), b.duplicate()
    jacobian(snes, x, matrix, matrix)
    residual(snes, x, b)
    ksp = PETSc.KSP().create(fluid.comm)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")
    ksp.setOperators(matrix)
    ksp.getPC().setFactorSetUpSolverType()
    factor = ksp.getPC().getFactorMatrix()
    factor.setMumpsIcntl(14, 200)
    factor.setMumpsIcntl(24, 1)
    ksp.setUp()

    def refactorise():
        matrix.assemble()  # a new state: the next set-up is a numeric factorisation
        ksp.setOperators(matrix)
        ksp.setUp()

    def apply_bcs():
        for update in fluid.boundary.updates:
            update(fluid.t)
        for bc in fluid.bcs:
            bc.set(fluid.U.x.array)

    unit = {
        "residual": _best(lambda: residual(snes, x, b), repeats),
        "jacobian": _best(lambda: jacobian(snes, x, matrix, matrix), repeats),
        "factorisation": _best(refactorise, max(2, repeats // 3)),
        "lu_solve": _best(lambda: ksp.solve(b, y), repeats),
        "matvec": _best(lambda: matrix.mult(b, y), repeats),
        "cellwise_update": _best(fluid.cellwise.update, repeats),
        "bc_application": _best(apply_bcs, repeats),
    }
    # the packing inside the residual and the Jacobian: the solver's own (fluid.packing),
    # and dolfinx's for comparison
    assembly = residual.__self__
    packs = {
        "of_which_pack_residual": _best(assembly.pack_F.pack, repeats),
        "of_which_pack_jacobian": _best(assembly.pack_J.pack, repeats),
        "dolfinx_pack_residual": _best(
            lambda: dolfinx.fem.pack_coefficients(fluid.problem.F), repeats
        ),
        "dolfinx_pack_jacobian": _best(
            lambda: dolfinx.fem.pack_coefficients(fluid.problem.J), repeats
        ),
    }
    ksp.destroy()
    step = float(np.median(cpu_s))
    per_step = {name: unit[name] * per_call[name] for name in unit}
    return {
        "linear": linear,
        "newton": newton,
        "nodes": fluid.mesh.topology.index_map(0).size_global,
        "step_cpu_s": step,
        "step_wall_s": float(np.median(walls_s)),
        "calls_per_step": per_call,
        "unit_s": unit | packs,
        "per_step_s": per_step,
        "assembly_s": per_step["residual"] + per_step["jacobian"],
        "solve_s": per_step["factorisation"] + per_step["lu_solve"] + per_step["matvec"],
        "rest_s": step - sum(per_step.values()),
    }


#: the sparge variants of the cavity comparison: converged Newton with MUMPS each iteration,
#: with FGMRES on a lagged LU, and that with the Jacobian of each step's first iteration kept
#: (chord); one Newton iteration per step (what MigFlow does) with MUMPS and with the lagged LU;
#: and the lagged LU by PETSc's own block LU with nested dissection (serial only; factorises
#: in twice MUMPS's time, solves in about half)
PETSC_LU = {"lu_pc_factor_mat_solver_type": "petsc", "lu_pc_factor_mat_ordering_type": "nd"}
CAVITY_VARIANTS = {
    "newton_mumps": {"linear": "mumps"},
    "newton_lagged_lu": {"linear": "lagged_lu"},
    "newton_lagged_lu_chord": {"linear": "lagged_lu", "reuse": True},
    "single_mumps": {"linear": "mumps", "newton": "single"},
    "single_lagged_lu": {"linear": "lagged_lu", "newton": "single"},
    "newton_lagged_petsc_lu": {"linear": "lagged_lu", "petsc_options": PETSC_LU},
    "single_lagged_petsc_lu": {
        "linear": "lagged_lu",
        "newton": "single",
        "petsc_options": PETSC_LU,
    },
}


def _migflow_step(python, args, env):
    command = [str(python), str(HERE / "migflow" / "cavity.py"), str(args.cavity_h)]
    command += [str(args.steps), str(args.dt)]
    run = subprocess.run(
        command, capture_output=True, text=True, env=dict(env, MKL_NUM_THREADS="1")
    )
    lines = [line for line in run.stdout.splitlines() if line.startswith('{"nodes"')]
    if run.returncode != 0 or not lines:
        print(f"MigFlow comparison skipped: its run failed ({run.stderr[-500:]})")
        return None
    return json.loads(lines[-1])


def migflow_comparison(args, env):
    """MigFlow and the sparge variants in turn, ``args.rounds`` times (so that a change of
    load on a shared machine hits both); each ratio is taken within a round, and the
    summary is the median over the rounds, of wall times and of CPU times (the latter hardly
    changed by other jobs time-slicing the cores)."""
    import numpy as np

    python = _migflow_python()
    if python is None:
        return None
    rounds = []
    for index in range(args.rounds):
        migflow = _migflow_step(python, args, env)
        if migflow is None:
            return None
        ours = {name: cavity_worker(args, **variant) for name, variant in CAVITY_VARIANTS.items()}
        rounds.append({"uptime": _uptime(), "migflow": migflow, "sparge": ours})
        print(json.dumps({"round": index} | rounds[-1]), flush=True)

    def median(values):
        return float(np.median(values))

    ratios, cpu_ratios = (
        {
            name: median([r["sparge"][name][key] / r["migflow"][key] for r in rounds])
            for name in CAVITY_VARIANTS
        }
        for key in ("step_s", "step_cpu_s")
    )
    result = {
        "cell_size": args.cavity_h,
        "dt": args.dt,
        "steps": args.steps,
        "rounds": rounds,
        "migflow": {
            "nodes": rounds[0]["migflow"]["nodes"],
            "step_s": median([r["migflow"]["step_s"] for r in rounds]),
            "step_cpu_s": median([r["migflow"]["step_cpu_s"] for r in rounds]),
        },
        "sparge": {
            name: {
                "nodes": rounds[0]["sparge"][name]["nodes"],
                "step_s": median([r["sparge"][name]["step_s"] for r in rounds]),
                "step_cpu_s": median([r["sparge"][name]["step_cpu_s"] for r in rounds]),
                "newton_its": rounds[-1]["sparge"][name]["newton_its"],
                "linear_its": rounds[-1]["sparge"][name]["linear_its"],
            }
            for name in CAVITY_VARIANTS
        },
        "ratio_sparge_over_migflow": ratios,
        "cpu_ratio_sparge_over_migflow": cpu_ratios,
    }
    print(json.dumps({"ratio_sparge_over_migflow": ratios, "cpu_ratio": cpu_ratios}))
    return result


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return ""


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
    p.add_argument("--rounds", type=int, default=None, help="MigFlow/sparge rounds (3)")
    p.add_argument(
        "--accuracy-steps", type=int, default=None, help="cavity steps of the single-Newton check"
    )
    p.add_argument(
        "--only-cavity",
        action="store_true",
        help="rerun the cavity parts only (comparison, profile, accuracy); keep the JSON's rows",
    )
    p.add_argument("--worker-out", default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.sizes is None:
        args.sizes = ["10k"] if args.quick else list(SIZES)
    if args.steps is None:
        args.steps = 3 if args.quick else 10
    if args.rounds is None:
        args.rounds = 1 if args.quick else 3
    if args.accuracy_steps is None:
        args.accuracy_steps = 10 if args.quick else 100
    if args.worker_out:
        return worker(args)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    os.environ.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")  # the in-process cavity
    target = results_path("fluid_step.json", args.quick)
    results = []
    previous = json.loads(target.read_text()) if target.exists() else {}
    if args.only_cavity:
        results = previous.get("rows", [])
        args.ranks = []
    for ranks in args.ranks:
        with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as handle:
            out = handle.name
        command = python_on_ranks(
            ranks, __file__, "--worker-out", out, "--steps", args.steps, "--warmup", args.warmup,
            "--dt", args.dt, "--sizes", *args.sizes, "--fluids", *args.fluids,
            "--linear", *args.linear,
        )  # fmt: skip
        subprocess.run(command, check=True, env=env)
        results.extend(json.loads(Path(out).read_text()))
        os.unlink(out)
    comparison = None if args.no_migflow else migflow_comparison(args, env)
    profile = {
        f"{newton}_{linear}": cavity_profile(args, linear, newton)
        for linear, newton in (
            ("mumps", "converged"),
            ("lagged_lu", "converged"),
            ("lagged_lu", "single"),
        )
    }
    accuracy = [
        single_newton_accuracy(args, args.accuracy_steps, dt) for dt in (args.dt, 10 * args.dt)
    ]
    target.parent.mkdir(exist_ok=True)
    out = {"quick": args.quick, "dt": args.dt, "rows": results}
    if args.only_cavity:
        out["rows_note"] = "rows kept from an earlier run (--only-cavity)"
    out |= {
        "migflow_comparison": comparison,
        "cavity_profile": profile,
        "single_newton_accuracy": accuracy,
        "uptime": _uptime(),
    }
    target.write_text(json.dumps(out, indent=2))
    print(f"wrote {target}")


if __name__ == "__main__":
    main()
