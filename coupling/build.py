"""What ``CoupledSimulation`` builds from its scene besides the solvers: generated grains,
walls from the mesh boundary, the drag parameters, and the checks made before any step."""

import dataclasses
import logging
from pathlib import Path

import numpy as np
from mpi4py import MPI

from coupling.drag import DragParameters

log = logging.getLogger("sparge")

#: the coordinate axis each side of a generated box is normal to
SIDE_AXES = {"left": 0, "right": 0, "bottom": 1, "top": 1, "back": 2, "front": 2}


def fluid_solver(scene, domain):
    """The scene's ``fluid.FluidSolver`` on ``domain`` (gravity the scene's unless its fluid
    section gives one)."""
    import dataclasses

    from fluid import FluidSolver

    config = scene.fluid
    if not config.gravity:
        config = dataclasses.replace(config, gravity=tuple(scene.gravity))
    return FluidSolver(domain, config)


def grains(scene, domain, state=None, walls=None):
    """(state, walls, ``grains.solver.GrainSolver``) of the scene's grains: ``state`` or a
    generated deposit, ``walls`` or the mesh boundary's (none without a mesh)."""
    from grains.solver import GrainSolver
    from grains.walls import Walls

    if state is None:
        state = generate_grains(scene, None if domain is None else domain.comm)
    if walls is None:
        walls = Walls.empty(scene.dim) if domain is None else mesh_walls(scene, domain)
    check_grains_inside(scene, state)
    return state, walls, GrainSolver(state, scene.grains, walls, gravity=scene.gravity)


def initial_porosity(sim) -> None:
    """The fluid's porosity from the grains at the start, at every time level."""
    cfg, fluid = sim.config, sim.fluid
    report = sim.porosity.update(sim.location, sim.grain_volume, fluid.phi)
    if report.min_porosity < cfg.porosity_floor:
        log.warning(
            "initial porosity %.3g is below the floor %.3g: %s",
            report.min_porosity, cfg.porosity_floor,
            "clipped" if report.clipped_nodes else "solid moved to neighbouring nodes",
        )  # fmt: skip
    for phi in (fluid.phi_n, fluid.phi_nm1):
        phi.x.array[:] = fluid.phi.x.array


def bed_file_settings(scene) -> dict:
    """What the scene's generated bed depends on (``grains.bed_file.bed_settings``)."""
    from grains.bed_file import bed_settings

    return bed_settings(scene.grains, scene.mesh.lower, scene.mesh.upper, scene.gravity)


def check_bed_file(scene, comm) -> str:
    """Why the scene's bed file cannot be read ("" when it can, or when there is none yet: the
    run will make it). Rank 0 reads; the answer is every rank's. Collective."""
    from grains.bed_file import BedFileError, check_bed_file

    path = scene.grains.generation.bed_file if scene.grains is not None else ""
    problem = ""
    if path and comm.rank == 0 and Path(path).exists():
        try:
            check_bed_file(path, bed_file_settings(scene))
        except BedFileError as error:
            problem = str(error)
    return comm.bcast(problem, root=0)


def generate_grains(scene, comm=None):
    """The scene's grains at rest: read from its bed file (``grains.generation.bed_file``)
    when that exists, else a gravity deposit (``grains.generation.deposit``) in its mesh box,
    written to the bed file when one is named (by rank 0 of ``comm``)."""
    from grains import generation
    from grains.bed_file import read_bed, write_bed
    from grains.state import GrainState

    if scene.mesh is None or scene.mesh.file is not None:
        raise ValueError("grains: give the initial grains (no generated mesh box to fill)")
    gen = scene.grains.generation
    density = scene.grains.materials[gen.material].density
    if gen.bed_file and Path(gen.bed_file).exists():
        x, r, material = read_bed(gen.bed_file, bed_file_settings(scene))
        log.info("grains: the bed read from %s", gen.bed_file)
        return GrainState.from_radii(x, r, density, material=material)
    state = _deposit(scene, generation.deposit)
    if gen.bed_file and (comm is None or comm.rank == 0):
        made_with = {"gauss_seidel": dataclasses.asdict(scene.grains.gauss_seidel)}
        if write_bed(gen.bed_file, state.x, state.r, state.material, bed_file_settings(scene),
                     made_with):  # fmt: skip
            log.info("grains: the bed written to %s", gen.bed_file)
    return state


def _deposit(scene, deposit):
    dim = scene.dim
    lo, hi = np.array(scene.mesh.lower), np.array(scene.mesh.upper)
    # the generator's vertical is the last axis; sparge's is y
    order = [a for a in range(dim) if a != 1] + [1]
    g = float(np.linalg.norm(scene.gravity))
    packed = deposit(scene.grains, lo[order], hi[order], gravity=g)
    state = packed.state
    back = np.argsort(order)
    state.x = np.ascontiguousarray(state.x[:, back])
    state.v = np.ascontiguousarray(state.v[:, back])
    state.v[:] = 0.0
    state.omega[:] = 0.0
    return state


def is_outlet(scene, name: str) -> bool:
    """Whether the boundary ``name`` is a fluid outlet (grains leave through it)."""
    fluid = scene.fluid
    bc = None if fluid is None else fluid.boundaries.get(name)
    return bc is not None and bc.kind == "outlet"


def box_sides(scene):
    """(name, axis, upper, a point of its plane, is an outlet) for each side of the scene's
    generated box."""
    from meshes import SIDE_NAMES

    spec = scene.mesh
    lo, hi = np.array(spec.lower), np.array(spec.upper)
    for name in SIDE_NAMES[scene.dim]:
        upper = name in ("right", "top", "front")
        yield name, SIDE_AXES[name], upper, hi if upper else lo, is_outlet(scene, name)


def mesh_walls(scene, domain):
    """Walls on every boundary but the outlets: half-planes for a generated box (its sides
    are axis planes; an inlet is part of the bottom), the boundary facets for a file."""
    from grains.walls import Walls

    dim = scene.dim
    if scene.mesh.file is None:
        points, normals = [], []
        for _, axis, upper, plane, outlet in box_sides(scene):
            if outlet:
                continue
            normal = np.zeros(dim)
            normal[axis] = -1.0 if upper else 1.0
            points.append(plane)
            normals.append(normal)
        if not points:
            return Walls.empty(dim)
        return Walls.from_planes(np.array(points), np.array(normals))
    names = [name for name in domain.boundaries if not is_outlet(scene, name)]
    facets = domain.boundary_segments(names)
    return Walls(dim, facets, np.zeros((0, 2, dim)), 0.0, 0, 0)


def beyond_open_side(scene, x: np.ndarray) -> np.ndarray:
    """Whether each point lies beyond a side of a generated box that is not a wall (an
    outlet); points of a file mesh count as beyond one (no walls to tell)."""
    if scene.mesh.file is not None:
        return np.ones(x.shape[0], dtype=bool)
    beyond = np.zeros(x.shape[0], dtype=bool)
    for _, axis, upper, plane, outlet in box_sides(scene):
        if outlet:
            beyond |= x[:, axis] > plane[axis] if upper else x[:, axis] < plane[axis]
    return beyond


def check_grains_inside(scene, state) -> None:
    """Refuse grain centres outside a generated mesh box."""
    if scene.mesh is None or state.n == 0 or scene.mesh.file is not None:
        return
    lo, hi = np.array(scene.mesh.lower), np.array(scene.mesh.upper)
    out = np.any((state.x < lo) | (state.x > hi), axis=1)
    if np.any(out):
        raise ValueError(f"grains: {int(out.sum())} grain centre(s) outside the mesh box")


def check_scales(mesh, comm, state) -> None:
    """Unresolved coupling needs cells larger than the grains: refuse grains larger than
    every cell, warn about grains larger than the smallest ones."""
    tdim = mesh.topology.dim
    cells = np.arange(mesh.topology.index_map(tdim).size_local, dtype=np.int32)
    h = mesh.h(tdim, cells) if cells.size else np.zeros(0)
    h_min = comm.allreduce(float(h.min(initial=np.inf)), MPI.MIN)
    h_max = comm.allreduce(float(h.max(initial=0.0)), MPI.MAX)
    d_max = 2.0 * float(state.r.max(initial=0.0))
    if d_max > h_max:
        raise ValueError(
            f"grains: a grain diameter {d_max:.3g} m exceeds every mesh cell (largest "
            f"{h_max:.3g} m); the unresolved coupling needs cells larger than the grains"
        )
    if d_max > h_min:
        log.warning(
            "grain diameter %.3g m exceeds the smallest cells (%.3g m): porosity and drag "
            "are unreliable there",
            d_max,
            h_min,
        )


def drag_parameters(config, phases) -> DragParameters:
    """The drag law's parameters for a ``CouplingConfig`` and the fluid's one or two phases."""
    second = phases[1] if len(phases) == 2 else phases[0]
    return DragParameters(
        law=config.drag_law,
        rho1=phases[0].density,
        rho2=second.density,
        mu1=phases[0].viscosity,
        mu2=second.viscosity,
        clamp_width=config.drag_clamp_width,
        voidage_2d=config.drag_voidage_2d,
    )


def check_distributed(sim) -> None:
    """Refuse, on every rank before any work, what distributed grains
    (``coupling.distributed_grains``) do not do yet, naming the field."""
    if not sim.distributed:
        return
    scene, problems = sim.scene, []
    if sim.adapt is not None:
        problems.append("adapt: must be absent (no remeshing)")
    if scene.grains.plates.active:
        problems.append("grains.plates.friction: must be 0")
    if problems:
        raise ValueError(
            "coupling.distributed_grains = true: " + "; ".join(problems) + " with distributed "
            "grains (docs/parallel.md)"
        )


def distribute_grains(sim, ids=None, rank_counts=None) -> None:
    """Keep on each rank the grains of its owned cells (the lowest rank's where a centre lies
    on a boundary between ranks), under a ``grains.DistributedGrainSolver`` whose grains
    migrate with the mesh's owners (``GrainLocator.owners``). Collective.

    Args:
        ids: the grains' global ids (default: their positions in ``sim.state``).
        rank_counts: how many of the grains, in order, each rank held (a checkpoint's): on as
            many ranks, each takes its own block back where its cells hold all of it.
    """
    from grains.distributed import DistributedGrainSolver

    st, comm = sim.state, sim.comm
    mine = None
    if rank_counts is not None and len(rank_counts) == comm.size:
        start = sum(rank_counts[: comm.rank])
        mine = np.zeros(st.n, bool)
        mine[start : start + rank_counts[comm.rank]] = True
        cells, _ = sim.locator.locate_local(st.x[mine])
        if comm.allreduce(int(np.count_nonzero(cells < 0))):
            mine = None
    if mine is None:
        mine, outside = sim.locator.split(st.x)
        if outside.size:
            raise ValueError(
                f"grains: {outside.size} grain(s) outside the mesh at the start (first: "
                f"{int(outside[0])} at {st.x[outside[0]]})"
            )
    state, ids = st.select(mine), np.flatnonzero(mine) if ids is None else ids[mine]
    # no global normal correction: in a settling bed of 2,400 or 9,600 disks cut by 2 ranks its
    # Python-level conjugate gradients (about 40 exchanges a sub-step) cost 2.5-4 times the
    # blocks' own extra exchanges (docs/parallel.md, "Cost of the coupled step")
    sim.grain_solver = DistributedGrainSolver(
        comm, state, ids, sim.scene.grains, sim.walls,
        sim.scene.gravity, owner_of=sim.locator.owners, correction_iterations=0,
    )  # fmt: skip
    sim.state, sim.grain_ids = sim.grain_solver.state, sim.grain_solver.ids


def outside_error(location, x, t: float) -> ValueError:
    """The error for grains found in no cell where they may not leave."""
    first = int(location.outside[0])
    return ValueError(
        f"grains: {location.outside.size} grain(s) outside the mesh at t = {t} s "
        f"(first: {first} at {x[first]})"
    )


def check_explicit_drag(sim) -> None:
    """Refuse up front an explicit drag that cannot be stable: dt K_n / rho_f >= 1."""
    if sim.config.implicit_drag or not sim.config.two_way or sim.grain_count == 0:
        return
    forces = sim.forces(sim.sample_fluid(), sim.state.v)
    sim.set_implicit_drag(forces.coefficient)
    k_max = sim.drag_fields.K_grains.x.array.max(initial=0.0)
    k_max = sim.comm.allreduce(float(k_max), MPI.MAX)
    rho_min = min(sim.drag_parameters.rho1, sim.drag_parameters.rho2)
    ratio = sim.scene.time.dt * k_max / rho_min
    if ratio >= 1.0:
        raise ValueError(
            f"coupling.implicit_drag: an explicit drag needs dt K / rho_f < 1 "
            f"(got {ratio:.3g} with dt = {sim.scene.time.dt} s); set implicit_drag = true"
        )
