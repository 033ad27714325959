"""Grains that leave the mesh: located in no cell after a coupled step, they are removed and
counted, their debt counted as lost (``CouplingConfig.remove_outside``; False:
``coupling.events.GrainsLeftMesh``)."""

import logging

import numpy as np

from coupling.build import beyond_open_side, outside_error
from coupling.events import GrainsLeftMesh

log = logging.getLogger("sparge")


def relocate(sim, t: float) -> int:
    """Locate ``sim``'s grains at their new centres, reached at time ``t`` (s); remove those
    found in no cell. Returns how many were removed."""
    location = sim.locator.locate(sim.state.x)
    if location.outside.size == 0:
        sim.location = location
        return 0
    if not sim.config.remove_outside:
        raise GrainsLeftMesh(str(outside_error(location, sim.state.x, t)))
    keep = np.ones(sim.state.n, dtype=bool)
    keep[location.outside] = False
    through_walls = int(np.count_nonzero(~beyond_open_side(sim.scene, sim.state.x[~keep])))
    keep_grains(sim, keep)
    sim.location = sim.locator.locate(sim.state.x)
    removed = int((~keep).sum())
    _count_removed(sim, removed, through_walls, t)
    return removed


def migrate(sim, t: float) -> int:
    """``relocate`` for distributed grains: each rank's grains go to the rank whose owned
    cells hold their new centres (``GrainLocator.owners``), with their debts and drag
    response; those in no cell are removed. Returns how many were removed over all ranks.
    Collective."""
    from coupling.porosity import grain_volume

    solver, comm, st = sim.grain_solver, sim.comm, sim.state
    owner = sim.locator.owners(st.x)
    cells = np.where(owner == comm.rank, sim.locator.owner_cells, -1)
    out = owner < 0
    removed = int(comm.allreduce(int(out.sum())))
    if removed:
        if not sim.config.remove_outside:
            raise GrainsLeftMesh(f"grains: {removed} grain(s) outside the mesh at t = {t} s")
        through_walls = int(comm.allreduce(int(np.count_nonzero(
            ~beyond_open_side(sim.scene, st.x[out])))))  # fmt: skip
        keep = ~out
        solver.keep(keep)
        sim.exchange.keep(keep)
        sim.response.keep(keep)
        if sim.self_disturbance is not None:
            sim.self_disturbance.keep(keep)
        for holder, name in sim.carried:
            setattr(holder, name, getattr(holder, name)[keep])
        owner, cells = owner[keep], cells[keep]
        _count_removed(sim, removed, through_walls, t)
    rows = _per_grain_rows(sim)
    arrays = [cells] + [getattr(holder, name) for holder, name in rows]
    left, carried = solver.migrate(owner, arrays)
    sim.migrated_total += int(comm.allreduce(left))
    for (holder, name), value in zip(rows, carried[1:], strict=True):
        shape = getattr(holder, name).shape[1:]
        setattr(holder, name, np.ascontiguousarray(value.reshape(value.shape[0], *shape)))
    sim.state, sim.grain_ids = solver.state, solver.ids
    sim.grain_volume = grain_volume(sim.state.r, sim.dim)
    sim.location = sim.locator.locate(sim.state.x, start=carried[0][:, 0].astype(np.int32))
    lost = int(comm.allreduce(sim.location.outside.size))
    if lost:  # (owners and locate use the same search; arrivals walk from the grid)
        raise RuntimeError(f"grains: {lost} migrated grain(s) not found in their new rank's cells")
    return removed


def _per_grain_rows(sim) -> list[tuple[object, str]]:
    """The coupling's per-grain arrays that go with a migrating grain: (holder, attribute)."""
    rows = [(sim.exchange, "debt"), (sim.response, "held")]
    if sim.self_disturbance is not None:
        rows += [(sim.self_disturbance, name) for name in (*sim.self_disturbance.RECORDED, "shift")]
    return rows + sim.carried


def _count_removed(sim, removed: int, through_walls: int, t: float) -> None:
    sim.removed_total += removed
    sim.removed_through_walls += through_walls
    log.info("%d grain(s) left the domain at t = %.6g s (%d so far)", removed, t,
             sim.removed_total)  # fmt: skip
    if through_walls:
        log.warning(
            "%d grain(s) crossed a wall at t = %.6g s (%d so far): contacts too stiff or "
            "too fast for the grain step (fewer than grains_substeps?)",
            through_walls, t, sim.removed_through_walls,
        )  # fmt: skip


def keep_grains(sim, keep: np.ndarray) -> None:
    """Keep only the grains of the mask ``keep``: state, grain solver (its contact list made
    anew, the plate impulses kept), volumes, debts (the others' counted as lost), drag
    response, undisturbed-velocity record."""
    from grains.solver import GrainSolver

    sim.state = sim.state.select(keep)
    plates = sim.grain_solver.plate_impulse
    sim.grain_solver = GrainSolver(
        sim.state, sim.scene.grains, sim.walls, gravity=sim.scene.gravity
    )
    if plates is not None:  # the plates go on holding the grains that stay
        sim.grain_solver.plate_impulse = plates[keep].copy()
    sim.grain_volume = sim.grain_volume[keep]
    sim.exchange.keep(keep)
    sim.response.keep(keep)
    if sim.self_disturbance is not None:
        sim.self_disturbance.keep(keep)
    sim.locator.reset()
