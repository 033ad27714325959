"""A coupled simulation's checkpoint: what it stores and how it is read back.

Stored: the fluid's states and inputs (``FluidSolver.checkpoint``); the grain state, the walls
(they may move), the contact list with its Gauss-Seidel warm-start impulses
(``GrainSolver.checkpoint``) and the grain solver's counters; the coupling's debts and momentum
ledger, the drag response's held fractions, the porosity clip counters, the previous step's
record of the undisturbed-velocity estimate; time, step and removed-grain counters. The relaxed
porosity's previous level is the fluid's ``phi``. No random generator is drawn from while
stepping (grains are generated before step 0), so there is no random state to store. The file
format is ``coupling.checkpoint``'s (atomic .h5).

With distributed grains (``coupling.distributed_grains``) every per-grain array (the state
with the global ids, debts, held fractions, undisturbed-velocity records, the diagnostics'
per-grain rows ``sim.carried``) and the warm start (keyed by grain ids) are written as rows, by
each rank in turn; read back, each rank takes the grains its cells hold (on as many ranks as
wrote it: each its own block again, in order), so a checkpoint written on N ranks restarts on
M.
"""

import logging

import numpy as np

from grains.state import FIELDS as GRAIN_FIELDS  # (the checkpoint's grain arrays)

log = logging.getLogger("sparge")

WALL_FIELDS = ("facets", "planes", "velocity", "material", "tag")


def parts(scene) -> list[str]:
    """The scene's sections that make a simulation: fluid, grains, coupling."""
    return [name for name in ("fluid", "grains", "coupling") if getattr(scene, name)]


def write(sim, path, extra: dict[str, np.ndarray] | None = None):
    """Write ``sim``'s checkpoint to ``path``, atomically, with the arrays ``extra`` (the run's
    diagnostics, replicated; read back as ``sim.restored_extra``); returns its Path.
    Collective."""
    from coupling.checkpoint import write_checkpoint

    functions, arrays = {}, {}
    from coupling.scene import scene_to_toml

    metadata = {
        "scene": sim.scene.name,
        "scene_toml": scene_to_toml(sim.scene),
        "dim": sim.dim,
        "parts": parts(sim.scene),
        "t": sim.t,
        "dt": sim.scene.time.dt,
        "steps_done": sim.steps_done,
        "removed_total": sim.removed_total,
        "grain_substeps_last": sim.grain_substeps_last,
        "removed_through_walls": sim.removed_through_walls,
        "remeshes": sim.remeshes,
        "remeshed_at": sim.remeshed_at,
    }
    if sim.fluid is not None:
        fields, metadata["fluid"] = sim.fluid.checkpoint()
        functions = {f"fluid.{name}": f for name, f in fields.items()}
    per_grain = {}  # (rows with distributed grains)
    if sim.state is not None:
        solver = sim.grain_solver
        per_grain |= {f"grains.{k}": v for k, v in grain_arrays(sim.state).items()}
        arrays |= {f"walls.{k}": getattr(sim.walls, k) for k in WALL_FIELDS}
        per_grain |= {f"contacts.{k}": v for k, v in solver.checkpoint().items()}
        metadata["grain_solver"] = {"steps": solver.steps, "cap_hits": solver.cap_hits}
    if sim.coupled:
        per_grain["coupling.debt"] = sim.exchange.debt
        per_grain["coupling.held"] = sim.response.held
        arrays["coupling.ledger"] = sim.exchange.ledger.rows()
        if sim.self_disturbance is not None:
            for name, value in sim.self_disturbance.arrays().items():
                per_grain[f"coupling.self_disturbance.{name}"] = value
        metadata["porosity"] = {
            "clip_events": sim.porosity.clip_events,
            "clipped_volume_total": sim.porosity.clipped_volume_total,
        }
    rows = {}
    if sim.distributed:
        rows = per_grain | {"grains.id": sim.grain_ids}
        rows |= {f"carried.{holder.name}.{name}": getattr(holder, name)
                 for holder, name in sim.carried}  # fmt: skip
        metadata["distributed"] = {
            "grain_counts": sim.comm.allgather(sim.state.n),
            "migrated_total": sim.migrated_total,
            "mesh_cuts": sim.domain.cuts,
        }
        metadata["distributed"]["list_counts"] = {
            name: sim.comm.allgather(len(value))
            for name, value in rows.items()
            if name.startswith("contacts.list.")
        }
    else:
        arrays |= per_grain
    arrays |= {f"extra.{k}": np.asarray(v) for k, v in (extra or {}).items()}
    return write_checkpoint(
        path, functions=functions, arrays=arrays, metadata=metadata, domain=sim.domain,
        comm=sim.comm, rows=rows,
    )  # fmt: skip


def restore(sim, path) -> None:
    """Bring ``sim`` (initialised or not, its mesh already the checkpoint's:
    ``remeshing.restore_mesh``) to the state stored at ``path``. Collective."""
    from coupling.checkpoint import read_checkpoint

    fields = sim.fluid.checkpoint()[0] if sim.fluid is not None else {}
    stored = {f"fluid.{name}": f for name, f in fields.items()}
    arrays, metadata = read_checkpoint(path, functions=stored, comm=sim.comm)
    if metadata.get("parts") != parts(sim.scene) or metadata.get("dim") != sim.dim:
        raise ValueError(
            f"checkpoint: {str(path)!r} holds a {metadata.get('dim')}D scene with "
            f"{metadata.get('parts')}, not this {sim.dim}D one with {parts(sim.scene)}"
        )
    if ("distributed" in metadata) != sim.distributed:
        raise ValueError(
            f"coupling.distributed_grains: the checkpoint {str(path)!r} was written with "
            f"{'distributed' if 'distributed' in metadata else 'replicated'} grains, this "
            f"scene has {'distributed' if sim.distributed else 'replicated'} ones"
        )
    ownership = (None, None)
    if sim.scene.grains is not None:
        from grains.state import GrainState

        grains = prefixed(arrays, "grains.")
        if sim.distributed:
            ownership = (grains.pop("id"), metadata["distributed"]["grain_counts"])
        state = GrainState(**grains)
        adopt_grains(sim, state, walls_from(prefixed(arrays, "walls."), sim.dim), *ownership)
    if not sim.initialised:
        sim.build(("grains", "locator", "porosity"))
        sim.initialised = True
    if sim.fluid is not None:
        sim.fluid.restore(fields, metadata["fluid"])
    if sim.state is not None:
        contacts = prefixed(arrays, "contacts.")
        if sim.distributed:
            contacts = _own_list(sim, contacts, *ownership, metadata["distributed"])
        sim.grain_solver.restore(contacts)
        sim.grain_solver.steps = int(metadata["grain_solver"]["steps"])
        sim.grain_solver.cap_hits = int(metadata["grain_solver"]["cap_hits"])
    if sim.distributed:
        arrays = _own_rows(sim, arrays, ownership[0])
        sim.migrated_total = int(metadata["distributed"]["migrated_total"])
    if sim.coupled:
        sim.exchange.debt = np.array(arrays["coupling.debt"], dtype=np.float64)
        sim.response.held = np.array(arrays["coupling.held"], dtype=np.float64)
        sim.exchange.ledger.set_rows(arrays["coupling.ledger"])
        sim.porosity.clip_events = int(metadata["porosity"]["clip_events"])
        sim.porosity.clipped_volume_total = float(metadata["porosity"]["clipped_volume_total"])
        recorded = prefixed(arrays, "coupling.self_disturbance.")
        if sim.self_disturbance is not None and recorded:
            sim.self_disturbance.record(**recorded)
    sim.t = float(metadata["t"])
    sim.steps_done = int(metadata["steps_done"])
    sim.removed_total = int(metadata["removed_total"])
    sim.grain_substeps_last = int(
        metadata.get("grain_substeps_last", sim.scene.time.grain_substeps)
    )
    sim.removed_through_walls = int(metadata.get("removed_through_walls", 0))
    sim.remeshes = int(metadata.get("remeshes", 0))
    sim.remeshed_at = int(metadata.get("remeshed_at", -1))
    sim.fluid_at_grains = None
    sim.restored_extra = prefixed(arrays, "extra.") | prefixed(arrays, "carried.")
    if metadata.get("dt") != sim.scene.time.dt:
        log.warning(
            "restore: the checkpoint's run stepped with dt = %s s, this scene with %s s: "
            "steps are still counted from %d (run() goes to scene.time.steps)",
            metadata.get("dt"), sim.scene.time.dt, sim.steps_done,
        )  # fmt: skip
    log.info("restored %s at step %d, t = %.6g s", path, sim.steps_done, sim.t)


def grain_arrays(state) -> dict[str, np.ndarray]:
    return {k: getattr(state, k) for k in GRAIN_FIELDS if getattr(state, k) is not None}


def walls_from(arrays: dict[str, np.ndarray], dim: int):
    from grains.walls import Walls

    walls = Walls(dim, *(arrays[k] for k in WALL_FIELDS))
    walls.planes[:] = arrays["planes"]  # as stored: not normalised a second time
    return walls


def prefixed(arrays: dict[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    return {k.removeprefix(prefix): v for k, v in arrays.items() if k.startswith(prefix)}


def _own_list(sim, contacts, ids, grain_counts, stored) -> dict[str, np.ndarray]:
    """The stored warm start, with this rank's block of the stored contact lists and halos
    where every rank holds its own grains of the checkpoint in their order (the same ranks);
    without the lists otherwise. Collective."""
    comm = sim.comm
    listed = {k for k in contacts if k.startswith("list.")}
    out = {k: v for k, v in contacts.items() if k not in listed}
    ours = False
    if listed and len(grain_counts) == comm.size:
        start = sum(grain_counts[: comm.rank])
        ours = np.array_equal(ids[start : start + grain_counts[comm.rank]], sim.grain_ids)
    if comm.allreduce(int(not ours)):
        return out
    for name in listed:
        counts = stored["list_counts"][f"contacts.{name}"]
        start = sum(counts[: comm.rank])
        out[name] = contacts[name][start : start + counts[comm.rank]]
    return out


def _own_rows(sim, arrays: dict[str, np.ndarray], ids: np.ndarray) -> dict[str, np.ndarray]:
    """The stored per-grain arrays of every rank (in the order of their ``ids``) cut to this
    rank's grains, in its order (``sim.grain_ids``); the warm start as its solver takes it."""
    sorter = np.argsort(ids)
    rows = sorter[np.searchsorted(ids, sim.grain_ids, sorter=sorter)]
    per_grain = ("coupling.debt", "coupling.held", "coupling.self_disturbance.", "carried.")
    return {
        k: np.ascontiguousarray(v[rows]) if k.startswith(per_grain) else v
        for k, v in arrays.items()
    }


def adopt_grains(sim, state, walls, ids=None, rank_counts=None) -> None:
    """Take ``state`` and ``walls`` as the grains (a restore); before ``initialise``, as
    the initial grains. With distributed grains: all the grains with their global ``ids``
    and how many each rank held, in order (``build.distribute_grains``)."""
    if not sim.initialised:
        sim.set_initial_grains(state, walls, ids, rank_counts)
        return
    from grains.solver import GrainSolver

    sim.state, sim.walls = state, walls
    if sim.distributed:
        from coupling.build import distribute_grains

        distribute_grains(sim, ids, rank_counts)
        state = sim.state
    else:
        sim.grain_solver = GrainSolver(state, sim.scene.grains, walls, gravity=sim.scene.gravity)
    if sim.coupled:
        from coupling.porosity import grain_volume

        sim.grain_volume = grain_volume(state.r, sim.dim)
        sim.exchange.reset(state.n)
        sim.response.reset(state.n)
        if sim.self_disturbance is not None:
            sim.self_disturbance.reset(state.n)
        sim.locator.reset()
        sim.locate()
