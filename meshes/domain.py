"""A distributed mesh with its boundaries referred to by name."""

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import dolfinx
import numpy as np
import ufl
from mpi4py import MPI


@dataclass
class Domain:
    """A dolfinx mesh with named boundaries.

    Attributes:
        mesh: the distributed mesh (coordinates in m).
        facet_tags: facet markers; the tag of each named boundary is ``boundaries[name]``.
        boundaries: boundary name -> facet tag (``bottom``, ``top``, ``left``, ``inlet``, ...).
        cell_tags: optional cell markers (physical surfaces/volumes of a gmsh model).
        vertical_axis: index of the vertical (up) axis; 1 (y) for every mesh sparge makes.
        cuts: the planes (axis, coordinate) that cut the cells among the ranks when the
            partition shares out other loads (``meshes.partition``), else None (DOLFINx's
            graph partition); every rank's.
    """

    mesh: dolfinx.mesh.Mesh
    facet_tags: dolfinx.mesh.MeshTags
    boundaries: dict[str, int]
    cell_tags: dolfinx.mesh.MeshTags | None = None
    vertical_axis: int = 1
    cuts: list[tuple[int, float]] | None = None
    _ds: ufl.Measure | None = field(default=None, init=False, repr=False)

    @property
    def gdim(self) -> int:
        """Geometric dimension (2 or 3)."""
        return self.mesh.geometry.dim

    @property
    def comm(self):
        return self.mesh.comm

    def tag(self, name: str) -> int:
        """The facet tag of boundary ``name``; a clear error lists the names that exist."""
        if name not in self.boundaries:
            raise ValueError(
                f"boundary {name!r}: not in this mesh (boundaries: {sorted(self.boundaries)})"
            )
        return self.boundaries[name]

    def facets(self, name: str) -> np.ndarray:
        """Local indices of the facets of boundary ``name`` (owned and ghost)."""
        return self.facet_tags.find(self.tag(name))

    def ds(self, name: str | None = None) -> ufl.Measure:
        """The boundary measure restricted to ``name`` (the whole boundary when None)."""
        if self._ds is None:
            self._ds = ufl.Measure("ds", domain=self.mesh, subdomain_data=self.facet_tags)
        return self._ds if name is None else self._ds(self.tag(name))

    def boundary_size(self, name: str) -> float:
        """Length (2D, m) or area (3D, m^2) of boundary ``name``, summed over all ranks."""
        one = dolfinx.fem.Constant(self.mesh, dolfinx.default_scalar_type(1.0))
        local = dolfinx.fem.assemble_scalar(dolfinx.fem.form(one * self.ds(name)))
        return float(self.comm.allreduce(local, op=MPI.SUM))

    def volume(self) -> float:
        """Area (2D, m^2) or volume (3D, m^3) of the domain, summed over all ranks."""
        one = dolfinx.fem.Constant(self.mesh, dolfinx.default_scalar_type(1.0))
        local = dolfinx.fem.assemble_scalar(dolfinx.fem.form(one * ufl.dx(domain=self.mesh)))
        return float(self.comm.allreduce(local, op=MPI.SUM))

    def boundary_segments(self, names: str | Iterable[str] | None = None) -> np.ndarray:
        """Vertex coordinates of the facets of boundaries ``names`` (all when None), m.

        Returns the same array on every rank, shape ``(n_facets, dim, dim)``: facet ``k`` has
        vertices ``[k, 0]``, ``[k, 1]`` (and ``[k, 2]`` in 3D). Each facet appears once whatever
        the partition, and the order is canonical (facets sorted by their coordinates), so the
        array does not depend on the number of ranks. Facets are oriented so that their normal
        points out of the domain: in 2D the domain lies to the left of ``v0 -> v1``; in 3D
        ``(v1 - v0) x (v2 - v0)`` points outward. For walls of the grain solver.
        """
        if names is None:
            names = list(self.boundaries)
        elif isinstance(names, str):
            names = [names]
        mesh, gdim = self.mesh, self.gdim
        tdim = mesh.topology.dim
        fdim = tdim - 1
        mesh.topology.create_connectivity(fdim, tdim)
        owned = mesh.topology.index_map(fdim).size_local
        facets = np.unique(
            np.concatenate([self.facets(n) for n in names] + [np.empty(0, np.int32)])
        )
        facets = facets[facets < owned].astype(np.int32)
        x = mesh.geometry.x[:, :gdim]
        facet_nodes = dolfinx.mesh.entities_to_geometry(mesh, fdim, facets)[:, :tdim]
        f_to_c = mesh.topology.connectivity(fdim, tdim)
        cells = f_to_c.array[f_to_c.offsets[facets]].astype(np.int32)
        cell_nodes = dolfinx.mesh.entities_to_geometry(mesh, tdim, cells)[:, : tdim + 1]
        local = _outward(x[facet_nodes], x[cell_nodes].mean(axis=1))
        segments = np.concatenate(
            self.comm.allgather(local.reshape(-1, gdim * tdim)), axis=0
        ).reshape(-1, tdim, gdim)
        return _canonical_order(segments)


def tag_boundaries(
    mesh: dolfinx.mesh.Mesh, locators: Mapping[str, Callable[[np.ndarray], np.ndarray]]
) -> Domain:
    """Mark exterior facets by geometric locators, in the order given (later names win).

    Args:
        mesh: a dolfinx mesh (for example from ``dolfinx.mesh.create_rectangle``).
        locators: boundary name -> function of coordinates ``x`` (shape (3, n)) returning a
            boolean mask, as for ``dolfinx.mesh.locate_entities_boundary``.
    """
    fdim = mesh.topology.dim - 1
    mesh.topology.create_connectivity(fdim, mesh.topology.dim)
    indices, values, boundaries = [], [], {}
    for tag, (name, locate) in enumerate(locators.items(), start=1):
        facets = dolfinx.mesh.locate_entities_boundary(mesh, fdim, locate)
        indices.append(facets)
        values.append(np.full(facets.size, tag, dtype=np.int32))
        boundaries[name] = tag
    indices = np.concatenate(indices) if indices else np.empty(0, np.int32)
    values = np.concatenate(values) if values else np.empty(0, np.int32)
    # later locators override earlier ones on shared facets (an inlet inside "bottom")
    order = np.argsort(indices, kind="stable")
    indices, values = indices[order], values[order]
    last = np.r_[indices[1:] != indices[:-1], True] if indices.size else np.empty(0, bool)
    tags = dolfinx.mesh.meshtags(mesh, fdim, indices[last].astype(np.int32), values[last])
    return Domain(mesh=mesh, facet_tags=tags, boundaries=boundaries)


def _outward(vertices: np.ndarray, cell_centers: np.ndarray) -> np.ndarray:
    """Facet vertices (n, dim, dim) reordered so each facet's normal points away from its cell."""
    vertices = vertices.copy()
    if vertices.shape[0] == 0:
        return vertices
    edge = vertices[:, 1] - vertices[:, 0]
    if vertices.shape[2] == 2:
        normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1)
    else:
        normal = np.cross(edge, vertices[:, 2] - vertices[:, 0])
    inward = np.einsum("ij,ij->i", normal, vertices.mean(axis=1) - cell_centers) < 0
    vertices[inward, 0], vertices[inward, 1] = vertices[inward, 1], vertices[inward, 0].copy()
    return vertices


def _canonical_order(segments: np.ndarray) -> np.ndarray:
    """Facets sorted by coordinates; in 3D each triangle starts at its smallest vertex."""
    n, nv, gdim = segments.shape
    if n == 0:
        return segments
    if nv == 3:
        flat = segments.reshape(-1, gdim)
        rank = np.empty(flat.shape[0], dtype=np.int64)
        rank[np.lexsort(flat.T[::-1])] = np.arange(flat.shape[0])
        start = rank.reshape(n, nv).argmin(axis=1)
        cyclic = (start[:, None] + np.arange(nv)) % nv  # a rotation keeps the orientation
        segments = segments[np.arange(n)[:, None], cyclic]
    keys = segments.reshape(n, -1)
    return np.ascontiguousarray(segments[np.lexsort(keys.T[::-1])])
