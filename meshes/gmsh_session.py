"""Gmsh on one rank: build (or read) a model on rank 0, distribute its mesh to every rank.

The model is made inside a gmsh session on the root rank only; its outcome (an error message or
a small picklable description) is then broadcast, so every rank either raises the same error or
enters ``dolfinx.io.gmsh.model_to_mesh`` together. No collective call happens on one rank alone.
"""

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

import gmsh
import numpy as np
from dolfinx.io.gmsh import MeshData, model_to_mesh
from mpi4py import MPI

from meshes.domain import Domain
from meshes.spec import VERTICAL_AXIS

log = logging.getLogger(__name__)

ROOT = 0

#: errors raised on the root rank and re-raised, with the same type, on every rank
_FORWARDED = (ValueError, FileNotFoundError)


def _open_session(model_name: str) -> str | None:
    """Start gmsh quietly, or reuse the caller's session: None, or the caller's current model.

    Options set here are global to the session, so a caller's session keeps them.
    """
    previous = gmsh.model.getCurrent() if gmsh.isInitialized() else None
    if previous is None:
        gmsh.initialize(argv=[], readConfigFiles=False, interruptible=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setNumber("General.Verbosity", 2)
    # one thread: the same input gives the same mesh on every run
    gmsh.option.setNumber("General.NumThreads", 1)
    gmsh.model.add(model_name)
    gmsh.model.setCurrent(model_name)
    return previous


def _close_session(previous: str | None) -> None:
    if previous is None:
        gmsh.finalize()
    else:
        gmsh.model.remove()
        gmsh.model.setCurrent(previous)


def domain_from_root(
    comm: MPI.Comm,
    model_name: str,
    make_model: Callable[[], dict[str, Any]],
    balance: Sequence[np.ndarray] | None = None,
    cuts: Sequence[tuple[int, float]] | None = None,
) -> Domain:
    """Run ``make_model()`` on rank 0 in a gmsh session and distribute the mesh it leaves.

    ``make_model`` builds or reads the current gmsh model (meshed, with physical groups) and
    returns ``{"gdim": int, "boundaries": {name: facet physical tag}}``. A ``ValueError`` or
    ``FileNotFoundError`` it raises is raised on every rank; other errors become
    ``RuntimeError`` on every rank. ``balance``: point sets (each (n, gdim), read on rank 0)
    whose shares the ranks' cells are cut to hold alike, by ``meshes.partition`` (None:
    DOLFINx's graph partitioner, which balances the cells alone); ``cuts``: the planes of such
    a partition to repeat (``Domain.cuts`` of a mesh on as many ranks).
    """
    info, error, previous = None, None, None
    if comm.rank == ROOT:
        start = time.perf_counter()
        previous = _open_session(model_name)
        try:
            info = make_model()
        except Exception as exc:  # noqa: BLE001  (forwarded to every rank below)
            kind = next((k for k in _FORWARDED if isinstance(exc, k)), RuntimeError)
            error = (kind, str(exc) if kind is not RuntimeError else f"gmsh: {exc}")
            _close_session(previous)
        else:
            log.info("gmsh model %r made in %.3f s", model_name, time.perf_counter() - start)
    error, info = comm.bcast((error, info), root=ROOT)
    if error is not None:
        kind, message = error
        raise kind(message)
    partitioner = None
    if (balance is not None or cuts is not None) and comm.size > 1:
        from dolfinx.io.gmsh import extract_geometry

        from meshes.partition import balanced_cell_partitioner

        partitioner = balanced_cell_partitioner(list(balance or ()), cuts)
        if comm.rank == ROOT:
            partitioner.set_nodes(extract_geometry(gmsh.model)[:, : info["gdim"]])
    try:
        data: MeshData = model_to_mesh(
            gmsh.model if comm.rank == ROOT else None,
            comm,
            ROOT,
            gdim=info["gdim"],
            partitioner=partitioner,
        )
    finally:
        if comm.rank == ROOT:
            _close_session(previous)
    if data.facet_tags is None:
        raise ValueError(f"{model_name}: the mesh has no tagged boundary facets")
    data.facet_tags.name = "boundaries"
    used = None
    if partitioner is not None:
        used = comm.bcast(partitioner.cuts() if comm.rank == ROOT else None, root=ROOT)
    return Domain(
        mesh=data.mesh,
        facet_tags=data.facet_tags,
        boundaries=dict(info["boundaries"]),
        cell_tags=data.cell_tags,
        vertical_axis=VERTICAL_AXIS,
        cuts=used,
    )
