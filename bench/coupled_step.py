"""Per-step cost of the coupled loop, split by subsystem (fluid / coupling / contacts), side by
side with MigFlow 1.4 run live in the same invocation.

Two scenes shaped like MigFlow 1.4's examples, whose reference timings on this kind of machine
(1 MKL thread, Pardiso) are 41 ms a step for examples/depot.py (2,400 grains, 754 nodes; fluid
12, coupling 5, contacts 21 ms) and 259 ms for 2d_bubbling_fluidized_bed.py (3,819 grains,
12,065 nodes; 142, 14 and 55 ms):

- ``depot``: examples/depot.py: 2,400 disks (r = 2.5 mm, 1500 kg/m^3) on a square lattice in the
  top 15 cm of a 0.4 x 0.6 m box of water, mesh size 2 cm (about 750 nodes), dt = 1 ms,
  2 grain sub-steps; MigFlow: bench/migflow/depot.py;
- ``bubbling_bed``: 2d_bubbling_fluidized_bed.py: 3,819 glass grains of 1 mm in nitrogen,
  8 x 25 cm, mesh size 1.5 mm (about 10.6k nodes), a Hele-Shaw gap of 1.5 cm, 1.71 m/s through
  the bottom (superficial; MigFlow's example imposes it on its interstitial unknown at bottom
  nodes of porosity 0.5, half this gas flux: bench/bubbling_bed_drag_compare.py, in git history,
  docs/performance.md) except a 1.3 cm nozzle (a wall here), dt = 1 ms, the momentum difference
  of the implicit drag dropped (``exact_exchange`` off, as the dense-bed demos do; see the scene);
  MigFlow: bench/migflow/bubbling_bed.py on sparge's own mesh (written to a .msh file) and, for
  reference, on the example's own gmsh mesh (about 12k nodes), without the example's heat
  transfer.

    python bench/coupled_step.py [--quick] [--steps N] [--rounds R] [--scenes depot,bubbling_bed]
                                 [--migflow PYTHON | --no-migflow]
                                 [--migflow-inflow example|over_phi]
                                 [--linear NAME | --linear depot=NAME,bubbling_bed=NAME]
                                 [--chord] [--newton converged|single] [--ksp-rtol R]
                                 [--out FILE.json]

Contacts: both scenes stop their Gauss-Seidel at a distance per grain sub-step
(``GaussSeidelConfig.position_tolerance``, MigFlow's kind of tolerance): the depot at 1e-4 r
(MigFlow's example: 1e-8 m, 4e-6 r), the bubbling bed at 1e-3 r (MigFlow's example's value).
The two codes' stopping rules differ (MigFlow's grains overlap by many times its tolerance), so
each run records the outcome, ``max_overlap_m``: the largest grain-grain interpenetration at
the end of each of 10 untimed steps after the timed ones, measured alike in both codes
(bench/grain_overlap.py's max_pair_overlap). sparge's is the smaller in both scenes.

NAME: mumps, lagged_lu, fieldsplit or lagged_petsc_lu (``lagged_lu`` with PETSc's own block LU
with nested dissection as the lagged factorisation, serial only; fluid/README.md "Cost"); a
lagged one may end with ``:N``, its ``lagged_lu_max_its`` (refactorised after a step with more
than N FGMRES iterations; default 8).
Each round builds each scene afresh, takes 2 untimed warm-up steps (numba and form compilation
included; the kernels those steps do not reach are loaded too) and N timed ones, first in
sparge, then in MigFlow (each code single-threaded); the JSON (default
bench/results/coupled_step.json) has per scene every round's ms per step (wall and CPU time of
the process, total and split), the medians over the rounds, each code's fastest round and the
ratio of the fastest rounds, the per-round total ratios, the medians of the per-round
CPU-time ratios sparge / MigFlow, the load averages, and MigFlow's published numbers
(REFERENCES.md, labelled: not measured in this run). MigFlow's venv (bench/.migflow-venv) is
found or created as bench/fluid_step.py does; without it the comparison is skipped with a
message.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bubbling_bed_packing import example_packing
from grain_overlap import max_overlap_after
from mpi4py import MPI
from results_path import results_path

import meshes
from coupling.coupled import CoupledSimulation, CouplingConfig
from coupling.scene import Scene, TimeConfig
from fluid import BoundaryCondition, FluidConfig, Phase, SolverConfig
from fluid.config import Stabilisation
from grains.config import ContactConfig, GaussSeidelConfig, GrainsConfig, Material
from grains.state import GrainState

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "coupled_step.json"
#: the fluid's solver settings of the scene being built (``--linear``, ``--chord``, ``--newton``)
SOLVER = {"config": SolverConfig()}
#: PETSc's own block LU with nested dissection as the lagged factorisation (bench/fluid_step.py)
PETSC_LU = {"lu_pc_factor_mat_solver_type": "petsc", "lu_pc_factor_mat_ordering_type": "nd"}
LINEAR = ("mumps", "lagged_lu", "fieldsplit", "lagged_petsc_lu")

#: MigFlow 1.4's reference timings per step on this kind of machine (1 MKL thread, Pardiso), ms:
#: examples/depot.py (2,400 grains, 754 nodes), 2d_bubbling_fluidized_bed.py (3,819, 12,065)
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
        # the contacts stop at 1e-4 r per grain sub-step (GaussSeidelConfig.position_tolerance):
        # the grains overlap by at most 4.0e-5 r, MigFlow's by 1.6e-4 r at its 1e-8 m (4e-6 r;
        # max_overlap_m in the JSON); 2.4e-5 r at the velocity tolerance 1e-4 r / dt, with twice
        # the sweeps (29 against 15.6 per sub-step); after 100 steps either setting and 1e-5 r
        # differ by 1.7e-2 r in positions, 0.2 % in the mean settling velocity
        grains=GrainsConfig(
            materials=(Material("grain", rho_p),),
            gauss_seidel=GaussSeidelConfig(position_tolerance=1e-4 * r),
        ),
        coupling=CouplingConfig(),
        time=TimeConfig(dt=1e-3, t_end=1.0, grain_substeps=2),
    )
    return scene, state


def bubbling_bed(quick: bool):
    cm = 0.01
    width, height, nozzle, r, rho_p = 8 * cm, 25 * cm, 1.3 * cm, 0.05 * cm, 2500.0
    origin = (-width / 2, 0.0)
    x, y = example_packing(width, r, rho_p, origin)
    state = GrainState.from_radii(np.c_[x, y], r, rho_p)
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
        # the drag's rate in tau (fluid.config.Stabilisation.drag_in_tau; MigFlow's FluidProblem
        # has a drag_in_stab option, on by default): with the paper's tau (about dt/2 where the
        # bed's drag rate K / (rho phi) is 1-5 times 2/dt) the PSPG term's mass rate at an
        # opening void outgrows d(phi)/dt and the run blows up at step 64-70; with it, 320
        # steps (README)
        fluid=FluidConfig(
            phases=(Phase("nitrogen", 1.204, 2e-5),),
            boundaries=bcs,
            solver=SOLVER["config"],
            stabilisation=Stabilisation(drag_in_tau=True),
        ),
        # the contacts stop at 3e-3 r per grain sub-step (GaussSeidelConfig.position_tolerance),
        # by the depot's rule: the loosest of 1, 3, 10 x 10^k r whose largest grain overlaps
        # (max_overlap_m in the JSON) stay under a third of MigFlow's in both measured windows.
        # Steps 33-42 / 103-112, serial, sparge at 1e-3, 3e-3, 1e-2 r: 3.7e-7 / 1.6e-7,
        # 6.2e-7 / 5.6e-7, 2.2e-6 / 1.6e-6 m; MigFlow (its example's 1e-3 r) 2.1e-6 / 6.2e-6 m.
        # 1e-3 r cost 64 ms a step of contacts over steps 3-102, 3e-3 r 47 ms. The earlier
        # velocity tolerance 1e-4 r / dt cost 10 times 1e-3 r's in the plug of steps 50-100
        # (grains at 1.3-1.5 m/s, 20-25 sub-steps a step)
        grains=GrainsConfig(
            materials=(Material("glass", rho_p),),
            contact=ContactConfig(friction=0.3),
            gauss_seidel=GaussSeidelConfig(position_tolerance=3e-3 * r),
        ),
        # exact_exchange off, as the dense-bed demos (fluidized_bed, air_injection) set it, and
        # as MigFlow, which carries no momentum difference over: with the difference carried
        # (the default) the drag coefficient the fluid took (from u^n) and the one the grains
        # got (from u^{n+1}) differ by 10-40 % of the bed's drag in this gas flow, the carried
        # load flips sign every step (max |v| 1.8, 2.8, 1.8, ... m/s, 22-30 % of v changing
        # per step) and the run blows up at step 35-38 (5,000 m/s); without it v changes by
        # 1-3 % per step
        coupling=CouplingConfig(hele_shaw_gap=1.5 * cm, exact_exchange=False),
        time=TimeConfig(dt=1e-3, t_end=1.0),
    )
    return scene, state


SCENES = {"depot": depot, "bubbling_bed": bubbling_bed}
TIMERS = ("fluid", "coupling", "contacts")


def solver_config(name: str, chord: bool, newton: str, ksp_rtol: float = 1e-8) -> SolverConfig:
    """``NAME``, ``NAME:N`` (a lagged LU refactorised after a step with more than N FGMRES
    iterations, ``SolverConfig.lagged_lu_max_its``) or ``NAME:N:C`` (and its local correction
    at the relative change C, ``SolverConfig.lagged_lu_local``); ``ksp_rtol`` of the lagged
    LU's FGMRES."""
    name, _, rest = name.partition(":")
    max_its, _, local = rest.partition(":")
    common = {"reuse_factorisation": chord, "newton": newton, "ksp_rtol": ksp_rtol}
    if max_its:
        common["lagged_lu_max_its"] = int(max_its)
    if local:
        common["lagged_lu_local"] = float(local)
    if name == "lagged_petsc_lu":
        return SolverConfig(linear="lagged_lu", petsc_options=PETSC_LU, **common)
    return SolverConfig(linear=name, **common)


def _load_lazy_kernels() -> None:
    """Load the numba kernels that the warm-up steps may not have called: carrying impulses
    over to a new contact list runs at the first re-detection (step 24 of the depot, inside the
    timed window), and loading it from numba's cache took about 5 ms there (0.2 ms a step)."""
    from grains.kernels import transfer_impulses

    none = np.zeros(0, np.int64)
    transfer_impulses(1, none, none, np.zeros((0, 2)), none, none, np.zeros((0, 2)))


def measure(name: str, steps: int, warmup: int, quick: bool) -> dict:
    comm = MPI.COMM_WORLD
    scene, state = SCENES[name](quick)
    start = time.perf_counter()
    sim = CoupledSimulation(scene, comm, grains=state).initialise()
    setup = time.perf_counter() - start
    for _ in range(warmup):
        sim.step()
    _load_lazy_kernels()
    timer = sim.timer
    before = {k: timer.seconds.get(k, 0.0) for k in TIMERS}
    before_cpu = {k: timer.cpu_seconds.get(k, 0.0) for k in TIMERS}
    start, start_cpu = time.perf_counter(), time.process_time()
    newton = substeps = 0
    for _ in range(steps):
        stats = sim.step()
        newton += stats.fluid.newton_its
        substeps += sim.grain_substeps_last
    total, total_cpu = time.perf_counter() - start, time.process_time() - start_cpu
    after = {k: timer.seconds.get(k, 0.0) for k in TIMERS}
    after_cpu = {k: timer.cpu_seconds.get(k, 0.0) for k in TIMERS}
    overlap = max_overlap_after(sim.step, lambda: (sim.state.x, sim.state.r))

    def per_step(seconds, zero):
        return {k: comm.allreduce(1e3 * (seconds[k] - zero[k]) / steps, MPI.MAX) for k in TIMERS}

    nodes = sim.domain.mesh.topology.index_map(0).size_global
    factorisation = sim.fluid.factorisation
    return {
        "grains": int(sim.state.n),
        "mesh_nodes": int(nodes),
        "dt": scene.time.dt,
        "grain_substeps": scene.time.grain_substeps,
        "grain_substeps_mean": substeps / steps,
        "steps_timed": steps,
        "warmup_steps": warmup,
        "setup_s": setup,
        "ms_per_step": {
            "total": comm.allreduce(1e3 * total / steps, MPI.MAX),
            **per_step(after, before),
        },
        "cpu_ms_per_step": {
            "total": comm.allreduce(1e3 * total_cpu / steps, MPI.MAX),
            **per_step(after_cpu, before_cpu),
        },
        "newton_its_per_step": newton / steps,
        "factorisations": None if factorisation is None else factorisation.factorisations,
        "grain_max_speed": float(np.abs(sim.state.v).max()),
        "fluid_max_speed": sim.fluid.max_speed(),
        "max_overlap_m": comm.allreduce(overlap, MPI.MAX),
        "gauss_seidel_tolerance_m_per_s": sim.grain_solver.step_tolerance(
            scene.time.dt / max(sim.grain_substeps_last, 1)
        ),
    }


def migflow_python(path: str | None):
    """MigFlow's interpreter: ``path``, or bench/.migflow-venv found or created as
    bench/fluid_step.py does (None, with a message, when it cannot be set up)."""
    if path:
        return path
    sys.path.insert(0, str(HERE))
    from fluid_step import _migflow_python

    python = _migflow_python()
    return None if python is None else str(python)


def migflow_run(python: str, script: str, steps: int, *args: str) -> dict:
    env = dict(os.environ, MKL_NUM_THREADS="1", OMP_NUM_THREADS="1")
    out = subprocess.run(
        [python, str(HERE / "migflow" / script), str(steps), *args],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    line = next(x for x in out.stdout.splitlines() if x.startswith('{"grains"'))
    return json.loads(line)


def write_sparge_mesh(name: str, path: Path) -> None:
    """The gmsh mesh that sparge builds for ``name`` (meshes.build, the same options and one
    thread), written to ``path`` for MigFlow (rank 0 only)."""
    import gmsh

    from meshes.build import _make_model
    from meshes.gmsh_session import _close_session, _open_session

    spec = SCENES[name](False)[0].mesh
    previous = _open_session("sparge_for_migflow")
    try:
        _make_model(spec)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.write(str(path))
    finally:
        _close_session(previous)


def migflow_rounds(
    name: str, python: str, steps: int, mesh_file: Path | None, inflow: str = "example"
) -> dict:
    """MigFlow's runs of one round: {label: result}; ``inflow`` of the bubbling bed
    (bench/migflow/bubbling_bed.py ``--inflow``)."""
    if name == "depot":
        return {"migflow_live": migflow_run(python, "depot.py", steps)}
    bed = ("--inflow", inflow)
    same_mesh = migflow_run(python, "bubbling_bed.py", steps, "--msh", str(mesh_file), *bed)
    same_mesh["mesh"] = "sparge's (meshes.build, written to a .msh file)"
    return {
        "migflow_live": same_mesh,
        "migflow_live_example_mesh": migflow_run(python, "bubbling_bed.py", steps, *bed),
    }


def _median(values):
    return float(np.median(values))


def summarise(rounds: list[dict]) -> dict:
    """Medians over the rounds of each code's ms per step and of the per-round ratios."""
    out = {}
    for code in rounds[0]:
        if code == "load":
            continue
        out[code] = {
            kind: {k: _median([r[code][kind][k] for r in rounds]) for k in rounds[0][code][kind]}
            for kind in ("ms_per_step", "cpu_ms_per_step")
        }
        # each code's least contended round (the machine is shared: rounds swing by 1.5-2x)
        fastest = min(rounds, key=lambda r: r[code]["cpu_ms_per_step"]["total"])
        out[code]["fastest_round_cpu_ms_per_step"] = fastest[code]["cpu_ms_per_step"]
    for code in list(out):
        if code == "sparge":
            continue
        for kind, label in (("cpu_ms_per_step", "cpu"), ("ms_per_step", "wall")):
            out[f"ratio_{label}_sparge_over_{code}"] = {
                k: _median([r["sparge"][kind][k] / r[code][kind][k] for r in rounds])
                for k in ("total", *TIMERS)
                if all(r[code][kind].get(k, 0.0) > 0 for r in rounds)
            }
        best, theirs = (
            out["sparge"]["fastest_round_cpu_ms_per_step"],
            out[code]["fastest_round_cpu_ms_per_step"],
        )
        out[f"ratio_fastest_rounds_cpu_sparge_over_{code}"] = {
            k: best[k] / theirs[k] for k in ("total", *TIMERS) if theirs.get(k, 0.0) > 0
        }
        out[f"ratio_cpu_total_per_round_sparge_over_{code}"] = [
            r["sparge"]["cpu_ms_per_step"]["total"] / r[code]["cpu_ms_per_step"]["total"]
            for r in rounds
        ]
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="few steps, the depot scene only")
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--rounds", type=int, default=None, help="sparge / MigFlow rounds (3)")
    p.add_argument("--scenes", default=None, help="comma-separated: depot,bubbling_bed")
    p.add_argument("--migflow", default=None, help="python of MigFlow's venv (default: found)")
    p.add_argument("--no-migflow", action="store_true", help="sparge only")
    p.add_argument(
        "--migflow-inflow",
        choices=("example", "over_phi"),
        default="example",
        help="MigFlow's bubbling-bed inflow: its example's (half sparge's gas flux) or 1.71 / phi "
        "(sparge's superficial flux; bench/migflow/bubbling_bed.py --inflow)",
    )
    p.add_argument(
        "--linear",
        default="mumps",
        help=f"one of {', '.join(LINEAR)}[:N[:C]] (N: lagged_lu_max_its, C: lagged_lu_local), "
        "or per scene: depot=NAME,bubbling_bed=NAME",
    )
    p.add_argument("--chord", action="store_true", help="reuse_factorisation (chord Newton)")
    p.add_argument(
        "--newton",
        default="converged",
        choices=["converged", "single"],
        help="solver.newton: converged Newton or one iteration per step (MigFlow's)",
    )
    p.add_argument(
        "--ksp-rtol",
        default="1e-8",
        help="solver.ksp_rtol of the lagged LU's FGMRES (1e-3 with --newton single: "
        "bench/single_newton_tolerance.py), or per scene: depot=R,bubbling_bed=R",
    )
    p.add_argument("--out", default=None, help=f"JSON file (default {RESULTS})")
    args = p.parse_args(argv)
    out = results_path(RESULTS.name, args.quick, args.out)
    names = args.scenes.split(",") if args.scenes else (["depot"] if args.quick else list(SCENES))
    steps = args.steps or (5 if args.quick else 30)
    n_rounds = args.rounds or (1 if args.quick else 3)
    if "=" in args.linear:
        linear = dict(item.split("=", 1) for item in args.linear.split(","))
    else:
        linear = dict.fromkeys(SCENES, args.linear)
    try:
        if "=" in args.ksp_rtol:
            rtols = {k: float(v) for k, v in (i.split("=", 1) for i in args.ksp_rtol.split(","))}
        else:
            rtols = dict.fromkeys(SCENES, float(args.ksp_rtol))
        rtols = {name: rtols[name] for name in names}
    except (KeyError, ValueError):
        p.error(f"--ksp-rtol: a number, or one per scene of {names} (got {args.ksp_rtol!r})")
    for name in names:
        try:
            solver_config(str(linear.get(name)), args.chord, args.newton, rtols[name])
            valid = str(linear.get(name)).partition(":")[0] in LINEAR
        except ValueError:
            valid = False
        if not valid:
            p.error(
                f"--linear: {name}: one of {', '.join(LINEAR)}[:N[:C]] (got {linear.get(name)!r})"
            )
    comm = MPI.COMM_WORLD
    python = None
    if not args.no_migflow and comm.rank == 0:
        python = migflow_python(args.migflow)
    python = comm.bcast(python, root=0)
    results = {
        "benchmark": "coupled_step",
        "machine": platform.processor() or platform.machine(),
        "ranks": comm.size,
        "note": (
            "shared 2-core machine: compare the CPU-time ratios (each code single-threaded); "
            "ms per coupled step"
        ),
        "fluid_solver": {
            "linear": {name: linear[name] for name in names},
            "reuse_factorisation": args.chord,
            "newton": args.newton,
            "ksp_rtol": rtols,
        },
        "scenes": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            SOLVER["config"] = solver_config(linear[name], args.chord, args.newton, rtols[name])
            mesh_file = Path(tmp) / f"{name}.msh"
            if python and name == "bubbling_bed" and comm.rank == 0:
                write_sparge_mesh(name, mesh_file)
            rounds = []
            for index in range(n_rounds):
                entry = {"load": list(os.getloadavg())}
                entry["sparge"] = measure(name, steps, warmup=2, quick=args.quick)
                if python and comm.rank == 0:
                    entry |= migflow_rounds(name, python, steps, mesh_file, args.migflow_inflow)
                entry = comm.bcast(entry, root=0)
                rounds.append(entry)
                if comm.rank == 0:
                    brief = {k: v["cpu_ms_per_step"] for k, v in entry.items() if k != "load"}
                    print(name, "round", index, "cpu ms", json.dumps(brief), flush=True)
            results["scenes"][name] = {
                "fluid_solver": linear[name],
                "median": summarise(rounds),
                "rounds": rounds,
                "migflow_published_ms": MIGFLOW_PUBLISHED[name],
                "migflow_published_note": (
                    "MigFlow 1.4's reference timings (1 MKL thread, Pardiso): not measured here"
                ),
            }
            if comm.rank == 0:
                print(name, json.dumps(results["scenes"][name]["median"]), flush=True)
    if comm.rank == 0:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=2) + "\n")
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
