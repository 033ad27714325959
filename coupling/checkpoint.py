"""Checkpoints: P1 fields, replicated arrays and metadata in one HDF5 file, restartable on any
number of ranks, written atomically.

Layout (h5py, serial build: only rank 0 touches the file; everything is gathered there):

- ``/mesh/x`` (n_nodes, gdim) m, ``/mesh/cells`` (n_cells, tdim + 1): node coordinates and cells
  in the mesh's input order: nodes sorted by their original input index
  (``mesh.geometry.input_global_indices``), cells by their original cell index, cell entries as
  positions in that node order; ``/mesh/facets`` and ``/mesh/facet_values``: the tagged boundary
  facets (as node positions) and their tags; attributes ``sha256`` (of the canonical mesh: x, and
  the cells with their rows sorted, rows sorted), ``boundaries`` (JSON name -> tag), ``gdim``.
- ``/functions/NAME`` (n_nodes, block size): nodal values of each P1 field at the same nodes.
- ``/arrays/NAME``: arrays that are the same on every rank (grain state, warm-start impulses,
  contact lists...), written from rank 0 (ranks are checked to agree).
- ``/arrays/NAME`` for the ``rows`` of arrays split over the ranks (distributed grains): each
  rank's rows, in rank order, written by each rank in turn (never gathered on one rank); their
  per-rank counts are the dataset's attribute ``rank_counts``.
- root attribute ``metadata``: JSON (time, step counters, the random generator's state...).

The values are keyed by node, not by dof or rank, so a checkpoint written on N ranks is read on
M. Reading checks that the functions' mesh is the checkpoint's (same sha256) and refuses
another; ``read_domain`` rebuilds the stored mesh (for a run that remeshed) with its named
boundaries.

Atomicity: rank 0 writes ``PATH.tmp``, fsyncs it, ``os.replace``s it onto ``PATH`` and fsyncs the
folder, so a run killed while writing leaves the previous checkpoint whole (and at worst a stale
``PATH.tmp``, overwritten by the next write).
"""

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import basix.ufl
import dolfinx
import h5py
import numpy as np
import ufl
from mpi4py import MPI

from meshes.domain import Domain

ROOT = 0
FORMAT = "sparge-checkpoint"
VERSION = 1


def _on_root(comm: MPI.Comm, fn, *args):
    """Run ``fn(*args)`` on the root only and return its result there (None elsewhere); an
    error it raises is raised on every rank. Collective."""
    result, error = None, None
    if comm.rank == ROOT:
        try:
            result = fn(*args)
        except (OSError, ValueError, KeyError) as exc:
            error = (ValueError if isinstance(exc, KeyError) else type(exc), str(exc))
    error = comm.bcast(error, root=ROOT)
    if error is not None:
        raise error[0](error[1])
    return result


def _p1_node_dofs(function) -> tuple[np.ndarray, int]:
    """For each local geometry node, the dof of ``function`` there; and the block size."""
    V = function.function_space
    mesh = V.mesh
    geometry = mesh.geometry.dofmaps[0]
    dofs = V.dofmap.list
    if mesh.geometry.cmaps[0].degree != 1 or dofs.shape != geometry.shape:
        raise ValueError(f"{function.name}: must be a P1 field on a P1 mesh")
    node_dofs = np.full(mesh.geometry.x.shape[0], -1, dtype=np.int64)
    node_dofs[geometry.ravel()] = dofs.ravel()
    return node_dofs, V.dofmap.bs


def _local_mesh(mesh, facet_tags) -> dict[str, np.ndarray]:
    """This rank's owned part of the mesh in input numbering (node ids, not positions)."""
    tdim = mesh.topology.dim
    ids = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)
    num_nodes = mesh.geometry.index_map().size_local
    num_cells = mesh.topology.index_map(tdim).size_local
    gdim = mesh.geometry.dim
    part = {
        "node_ids": ids[:num_nodes],
        "x": mesh.geometry.x[:num_nodes, :gdim],
        "cell_ids": np.asarray(mesh.topology.original_cell_index[:num_cells], dtype=np.int64),
        "cells": ids[mesh.geometry.dofmaps[0][:num_cells]],
        "facets": np.empty((0, tdim), np.int64),
        "facet_values": np.empty(0, np.int32),
    }
    if facet_tags is not None:
        fdim = tdim - 1
        mesh.topology.create_connectivity(fdim, tdim)
        owned = facet_tags.indices < mesh.topology.index_map(fdim).size_local
        facets = facet_tags.indices[owned].astype(np.int32)
        nodes = dolfinx.mesh.entities_to_geometry(mesh, fdim, facets)
        part["facets"] = ids[nodes].reshape(-1, tdim)
        part["facet_values"] = facet_tags.values[owned].astype(np.int32)
    return part


def _canonical(parts: list[dict]) -> dict[str, np.ndarray]:
    """The gathered mesh with nodes and cells in input order and entries as node positions."""
    node_ids = np.concatenate([p["node_ids"] for p in parts])
    order = np.argsort(node_ids, kind="stable")
    node_ids = node_ids[order]
    x = np.ascontiguousarray(np.concatenate([p["x"] for p in parts])[order], dtype=np.float64)
    cell_ids = np.concatenate([p["cell_ids"] for p in parts])
    cells = np.concatenate([p["cells"] for p in parts])[np.argsort(cell_ids, kind="stable")]
    facets = np.concatenate([p["facets"] for p in parts])
    values = np.concatenate([p["facet_values"] for p in parts])
    facets = np.searchsorted(node_ids, facets)
    key = np.sort(facets, axis=1)
    facet_order = np.lexsort(key.T[::-1]) if key.size else np.empty(0, np.int64)
    return {
        "node_ids": node_ids,
        "x": x,
        "cells": np.searchsorted(node_ids, cells).astype(np.int64),
        "facets": facets[facet_order].astype(np.int64),
        "facet_values": values[facet_order],
    }


def mesh_hash(x: np.ndarray, cells: np.ndarray) -> str:
    """sha256 of a mesh: its coordinates (input order) and its cells as sets, in any order."""
    rows = np.sort(cells, axis=1)
    rows = rows[np.lexsort(rows.T[::-1])] if rows.size else rows
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(x, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(rows, dtype=np.int64).tobytes())
    return digest.hexdigest()


def _check_replicated(comm: MPI.Comm, name: str, array: np.ndarray) -> None:
    digest = hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()
    digest += str(array.shape) + str(array.dtype)
    if len(set(comm.allgather(digest))) != 1:
        raise ValueError(f"arrays[{name!r}]: must be the same on every rank")


def _the_mesh(functions: Mapping[str, Any], domain: Domain | None, comm: MPI.Comm | None):
    """The one mesh of the functions (and domain), or None without either (comm then needed)."""
    meshes = {id(f.function_space.mesh): f.function_space.mesh for f in functions.values()}
    if domain is not None:
        meshes.setdefault(id(domain.mesh), domain.mesh)
    if not meshes and comm is None:
        raise ValueError("comm: must be given for a checkpoint without fields or mesh")
    if len(meshes) > 1:
        raise ValueError("functions: must all live on one mesh (the domain's, if given)")
    return next(iter(meshes.values())) if meshes else None


def _tmp_path(path: Path) -> Path:
    return path.with_name(path.name + ".tmp")


def row_layout(comm: MPI.Comm, rows: Mapping[str, np.ndarray]) -> dict[str, tuple]:
    """For this rank's ``rows`` of arrays split over the ranks: name -> (per-rank counts, the
    shape of one row, dtype), checked to agree between ranks. Collective."""
    mine = {name: (a.shape[1:], a.dtype.str) for name, a in rows.items()}
    every = comm.allgather(mine)
    counts = comm.allgather({name: a.shape[0] for name, a in rows.items()})
    if any(e != every[0] for e in every):
        raise ValueError("rows: must have the same names, row shapes and types on every rank")
    return {
        name: ([c[name] for c in counts], shape, np.dtype(dtype))
        for name, (shape, dtype) in every[0].items()
    }


def write_rows_in_turn(comm: MPI.Comm, path: Path, group: str, rows, layout) -> None:
    """Each rank in turn writes its ``rows`` into the datasets ``group/NAME`` of the existing
    HDF5 file ``path`` (made at full size, ``row_layout``'s ``layout``), at its offset in rank
    order. An error on one rank is raised on every rank. Collective."""
    error = None
    for turn in range(comm.size):
        comm.Barrier()
        if turn != comm.rank or error is not None:
            continue
        try:
            with h5py.File(path, "r+") as h5:
                for name, array in rows.items():
                    counts = layout[name][0]
                    start = sum(counts[: comm.rank])
                    if counts[comm.rank]:
                        h5[group][name][start : start + counts[comm.rank]] = array
        except OSError as exc:
            error = str(exc)
    errors = [e for e in comm.allgather(error) if e is not None]
    if errors:
        raise OSError(f"{path}: {errors[0]}")


def write_checkpoint(
    path: str | Path,
    *,
    functions: Mapping[str, dolfinx.fem.Function],
    arrays: Mapping[str, np.ndarray] | None = None,
    metadata: Mapping[str, Any] | None = None,
    domain: Domain | None = None,
    comm: MPI.Comm | None = None,
    rows: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Write a checkpoint atomically to ``path``. Collective.

    Args:
        path: the .h5 file; replaced only once the new one is complete.
        functions: P1 fields (scalar or vector) by name, all on one mesh; may be empty (then
            with no domain either, no mesh is stored: a checkpoint of grains alone).
        arrays: arrays by name, the same on every rank (checked).
        metadata: JSON-serialisable values (time, steps, ``rng.bit_generator.state``...).
        domain: the Domain of that mesh, to store its named boundaries (for ``read_domain``).
        comm: the mesh's communicator (default: the mesh's; needed without a mesh).
        rows: this rank's rows of arrays split over the ranks, by name (other names than
            ``arrays``'); read back as arrays of every rank's rows, in rank order.

    Returns:
        ``path`` as a Path.
    """
    path = Path(path)
    arrays = dict(arrays or {})
    metadata_text = json.dumps(dict(metadata or {}))
    mesh = _the_mesh(functions, domain, comm)
    comm = comm if comm is not None else mesh.comm
    for name, array in arrays.items():
        arrays[name] = np.asarray(array)
        _check_replicated(comm, name, arrays[name])
    rows = {name: np.ascontiguousarray(a) for name, a in (rows or {}).items()}
    if set(rows) & set(arrays):
        raise ValueError(f"rows: names also in arrays ({sorted(set(rows) & set(arrays))})")
    layout = row_layout(comm, rows)
    parts, gathered = None, {}
    if mesh is not None:
        num_nodes = mesh.geometry.index_map().size_local
        parts = comm.gather(_local_mesh(mesh, domain.facet_tags if domain else None), root=ROOT)
    for name, f in functions.items():
        f.x.scatter_forward()
        node_dofs, bs = _p1_node_dofs(f)
        values = f.x.array.reshape(-1, bs)[node_dofs[:num_nodes]]
        gathered[name] = comm.gather(values, root=ROOT)

    tmp = _tmp_path(path)

    def write() -> None:
        with h5py.File(tmp, "w") as h5:
            h5.attrs["format"], h5.attrs["version"] = FORMAT, VERSION
            h5.attrs["metadata"] = metadata_text
            h5.attrs["ranks"] = comm.size
            fields = h5.create_group("functions")
            if mesh is not None:
                canonical = _canonical(parts)
                order = np.argsort(np.concatenate([p["node_ids"] for p in parts]), kind="stable")
                group = h5.create_group("mesh")
                for key in ("x", "cells", "facets", "facet_values"):
                    group.create_dataset(key, data=canonical[key])
                group.attrs["sha256"] = mesh_hash(canonical["x"], canonical["cells"])
                group.attrs["gdim"] = mesh.geometry.dim
                boundaries = domain.boundaries if domain is not None else {}
                group.attrs["boundaries"] = json.dumps(boundaries)
                for name, values in gathered.items():
                    fields.create_dataset(name, data=np.concatenate(values)[order])
            stored = h5.create_group("arrays")
            for name, array in arrays.items():
                stored.create_dataset(name, data=array)
            for name, (counts, shape, dtype) in layout.items():
                dataset = stored.create_dataset(name, shape=(sum(counts), *shape), dtype=dtype)
                dataset.attrs["rank_counts"] = counts

    def finish() -> None:
        _fsync(tmp)
        os.replace(tmp, path)
        _fsync(path.parent, directory=True)

    _on_root(comm, write)
    if rows:
        write_rows_in_turn(comm, tmp, "arrays", rows, layout)
    _on_root(comm, finish)
    return path


def _fsync(path: Path, directory: bool = False) -> None:
    fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _open(path: Path) -> h5py.File:
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint: no such file {str(path)!r}")
    h5 = h5py.File(path, "r")
    if h5.attrs.get("format") != FORMAT:
        h5.close()
        raise ValueError(f"checkpoint: {str(path)!r} is not a sparge checkpoint")
    return h5


def read_checkpoint(
    path: str | Path,
    *,
    functions: Mapping[str, dolfinx.fem.Function],
    comm: MPI.Comm | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Fill ``functions`` (by name) from the checkpoint at ``path``; return (arrays, metadata).

    The functions must live on the checkpoint's mesh (the same input mesh, distributed in any
    way); another mesh is refused. Without functions (then ``comm`` is needed) only the arrays
    and metadata are read. Collective. The arrays come back on every rank.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a checkpoint, a different mesh, or a field missing or of another shape.
    """
    path = Path(path)
    mesh = _the_mesh(functions, None, comm)
    comm = comm if comm is not None else mesh.comm
    parts = wanted = None
    if mesh is not None:
        parts = comm.gather(_local_mesh(mesh, None), root=ROOT)
        ids = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)
        wanted = comm.gather(ids, root=ROOT)
    shapes = {name: _p1_node_dofs(f)[1] for name, f in functions.items()}

    def read():
        with _open(path) as h5:
            values, node_ids = ({}, None) if mesh is None else _read_fields(h5, path, parts, shapes)
            arrays = {name: h5["arrays"][name][...] for name in h5["arrays"]}
            metadata = json.loads(h5.attrs["metadata"])
        if mesh is None:
            return [{} for _ in range(comm.size)], arrays, metadata
        positions = [np.searchsorted(node_ids, w) for w in wanted]
        per_rank = [{n: v[p] for n, v in values.items()} for p in positions]
        return per_rank, arrays, metadata

    result = _on_root(comm, read)
    per_rank, arrays, metadata = result if comm.rank == ROOT else (None, None, None)
    local = comm.scatter(per_rank, root=ROOT)
    arrays, metadata = comm.bcast((arrays, metadata), root=ROOT)
    for name, f in functions.items():
        node_dofs, bs = _p1_node_dofs(f)
        f.x.array.reshape(-1, bs)[node_dofs] = local[name]
        f.x.scatter_forward()
    return arrays, metadata


def read_metadata(path: str | Path, comm: MPI.Comm = MPI.COMM_WORLD) -> dict[str, Any]:
    """The metadata of the checkpoint at ``path`` alone (to decide how to rebuild before
    reading the fields). Collective.

    Raises:
        FileNotFoundError: no such file.  ValueError: not a checkpoint.
    """
    path = Path(path)

    def read():
        with _open(path) as h5:
            return json.loads(h5.attrs["metadata"])

    return comm.bcast(_on_root(comm, read), root=ROOT)


def read_array_on_root(path: str | Path, name: str, comm: MPI.Comm) -> np.ndarray | None:
    """The stored array ``name`` of the checkpoint at ``path``, read on rank 0 only (None on
    the other ranks): a whole bed's rows without copying them to every rank."""
    path = Path(path)
    if comm.rank != ROOT:
        return None
    with _open(path) as h5:
        return h5["arrays"][name][...]


def _read_fields(h5, path: Path, parts: list[dict], shapes: dict[str, int]):
    """The stored nodal values of the fields named in ``shapes`` (after checking the mesh), and
    the input node ids of their rows."""
    canonical = _canonical(parts)
    if "mesh" not in h5:
        raise ValueError(f"mesh: the checkpoint {str(path)!r} stores no mesh (and no fields)")
    stored_hash = h5["mesh"].attrs["sha256"]
    here = mesh_hash(canonical["x"], canonical["cells"])
    if stored_hash != here:
        stored_n, stored_c = h5["mesh/x"].shape[0], h5["mesh/cells"].shape[0]
        raise ValueError(
            f"mesh: the checkpoint {str(path)!r} was written on another mesh "
            f"({stored_n} nodes, {stored_c} cells, sha256 {stored_hash[:12]}) than "
            f"this one ({canonical['x'].shape[0]} nodes, {canonical['cells'].shape[0]} "
            f"cells, sha256 {here[:12]}); rebuild it with read_domain"
        )
    values = {}
    for name, bs in shapes.items():
        if name not in h5["functions"]:
            raise ValueError(
                f"functions: no field {name!r} in {str(path)!r} (fields: {sorted(h5['functions'])})"
            )
        data = h5["functions"][name][...]
        if data.shape[1] != bs:
            raise ValueError(f"functions[{name!r}]: block size {bs} here, {data.shape[1]} stored")
        values[name] = data
    return values, canonical["node_ids"]


def read_domain(path: str | Path, comm: MPI.Comm = MPI.COMM_WORLD) -> Domain:
    """The mesh stored in a checkpoint, distributed over ``comm``, with its named boundaries.

    Rank 0 reads the nodes and cells and ``dolfinx.mesh.create_mesh`` distributes them; the
    boundary facets are tagged again from their stored nodes. Its input order is the stored one,
    so ``read_checkpoint`` accepts it. Collective.
    """
    path = Path(path)

    def read():
        with _open(path) as h5:
            if "mesh" not in h5:
                raise ValueError(f"mesh: the checkpoint {str(path)!r} stores no mesh")
            group = h5["mesh"]
            return {
                "x": group["x"][...],
                "cells": group["cells"][...],
                "facets": group["facets"][...],
                "facet_values": group["facet_values"][...],
                "boundaries": json.loads(group.attrs["boundaries"]),
            }

    data = _on_root(comm, read)
    shape = comm.bcast(
        (data["x"].shape[1], data["cells"].shape[1]) if comm.rank == ROOT else None, root=ROOT
    )
    gdim, per_cell = shape
    if comm.rank != ROOT:
        data = {
            "x": np.empty((0, gdim), np.float64),
            "cells": np.empty((0, per_cell), np.int64),
            "facets": np.empty((0, per_cell - 1), np.int64),
            "facet_values": np.empty(0, np.int32),
            "boundaries": None,
        }
    cell = {3: "triangle", 4: "tetrahedron"}[per_cell]
    element = basix.ufl.element("Lagrange", cell, 1, shape=(gdim,))
    mesh = dolfinx.mesh.create_mesh(comm, data["cells"], ufl.Mesh(element), data["x"])
    tdim = mesh.topology.dim
    fdim = tdim - 1
    entities, values = dolfinx.io.distribute_entity_data(
        mesh, fdim, data["facets"], data["facet_values"].astype(np.int32)
    )
    mesh.topology.create_connectivity(fdim, tdim)
    tags = dolfinx.mesh.meshtags_from_entities(
        mesh, fdim, dolfinx.graph.adjacencylist(entities), values.astype(np.int32)
    )
    tags.name = "boundaries"
    boundaries = comm.bcast(data["boundaries"], root=ROOT)
    return Domain(mesh=mesh, facet_tags=tags, boundaries=dict(boundaries))
