"""Grains that leave the mesh: located in no cell after a coupled step, they are removed and
counted, their debt counted as lost (``CouplingConfig.remove_outside``; False:
``coupling.events.GrainsLeftMesh``)."""

import logging

import numpy as np

from coupling.build import beyond_open_side, outside_error
from coupling.events import GrainsLeftMesh
from coupling.persistence import GRAIN_FIELDS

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
    return removed


def keep_grains(sim, keep: np.ndarray) -> None:
    """Keep only the grains of the mask ``keep``: state, grain solver (its contact list made
    anew, the plate impulses kept), volumes, debts (the others' counted as lost), drag
    response, undisturbed-velocity record."""
    from grains.solver import GrainSolver
    from grains.state import GrainState

    st = sim.state
    sim.state = GrainState(
        **{k: None if getattr(st, k) is None else getattr(st, k)[keep].copy() for k in GRAIN_FIELDS}
    )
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
