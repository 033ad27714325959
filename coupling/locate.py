"""Point location of grain centres in the owned cells of an affine simplex mesh.

The grains are replicated on every rank. Each rank looks for every grain in its *owned* cells
(triangles or tetrahedra of a degree-1 dolfinx mesh): first by walking from the cell found at the
previous call (the grains move little between steps), then, when the walk fails or leaves the
owned cells, through a uniform background grid of cell bounding boxes. A grain found on several
ranks (it lies on an inter-process facet) is given to the lowest rank, so that every grain is
held by exactly one rank; grains held by no rank are outside the domain and are listed.

With distributed grains (``GrainLocator(mesh, replicated=False)``) each rank holds only the
grains it owns, which lie in its owned cells: ``locate`` is then local, and ``owners`` finds
the rank of the grains that have moved out of them (for ``grains.DistributedGrainSolver``).

Driver/kernel split: ``GrainLocator`` unpacks the mesh once into flat arrays (vertex coordinates,
the cell -> vertex geometry dofmap, the inverse affine maps, the cell neighbours across each
facet and the background grid); the ``@njit`` kernels see only those arrays.
"""

from dataclasses import dataclass

import numba
import numpy as np
from mpi4py import MPI

#: A point belongs to a cell when all its barycentric coordinates are >= -BARYCENTRIC_TOLERANCE.
BARYCENTRIC_TOLERANCE = 1e-12
#: a grid search stops at a cell where all barycentric coordinates exceed this
INTERIOR = 1e-9


@dataclass(frozen=True)
class GrainLocation:
    """Where the grains are, as seen by this rank (the result of ``GrainLocator.locate``).

    Attributes:
        cells: (n,) int32, the local index of the owned cell holding grain i on this rank, or -1
            where this rank does not hold grain i (another rank does, or no rank: outside).
        weights: (n, tdim+1) float64, barycentric coordinates of grain i in ``cells[i]`` = the P1
            shape functions N_j(x_i) of the cell's vertices in dofmap order; rows of zeros where
            ``cells[i] == -1``. Each held row sums to 1 to round-off.
        owned: (n,) bool, True where this rank holds grain i (exactly one rank per located grain).
        outside: (k,) int64, indices of the grains found in no cell on any rank (the same list on
            every rank). They take no part in porosity, sampling or loads. With distributed
            grains: this rank's grains found in none of its owned cells.
    """

    cells: np.ndarray
    weights: np.ndarray
    owned: np.ndarray
    outside: np.ndarray

    @property
    def num_grains(self) -> int:
        return self.cells.size


@numba.njit(cache=True, inline="always")
def _barycentric(points, i, c, affine, out):
    """Barycentric coordinates of point i in cell c into out[i]; returns (min value, its index).

    affine[c] = (origin x_0 of the cell, then the rows of the inverse Jacobian), one cache line.
    """
    tdim = points.shape[1]
    total = 0.0
    lowest = np.inf
    worst = 0
    for r in range(tdim):
        s = 0.0
        for k in range(tdim):
            s += affine[c, tdim * (r + 1) + k] * (points[i, k] - affine[c, k])
        out[i, r + 1] = s
        total += s
        if s < lowest:
            lowest = s
            worst = r + 1
    first = 1.0 - total
    out[i, 0] = first
    if first < lowest:
        lowest = first
        worst = 0
    return lowest, worst


@numba.njit(cache=True)
def _locate_kernel(
    points,
    start,
    affine,
    neighbours,
    lo,
    inv_h,
    shape,
    bin_start,
    bin_cells,
    tol,
    max_walk,
    cells_out,
    weights_out,
):
    """Walk from start[i] (if >= 0) towards point i; if that fails, search its grid bin.

    In a bin, several cells may qualify near a facet (within tol): the largest smallest
    coordinate wins; a cell where the point is clearly inside (> INTERIOR) ends the search.
    Returns how many points the walk found.
    """
    n, tdim = points.shape
    walked = 0
    for i in range(n):
        found = -1
        c = start[i]
        steps = 0
        while c >= 0 and steps < max_walk:
            m, worst = _barycentric(points, i, c, affine, weights_out)
            if m >= -tol:
                found = c
                break
            c = neighbours[c, worst]
            steps += 1
        if found >= 0:
            walked += 1
        else:
            flat = 0
            inside = True
            for k in range(3):
                b = 0
                if k < tdim:
                    b = int(np.floor((points[i, k] - lo[k]) * inv_h[k]))
                    if b < -1 or b > shape[k]:
                        inside = False
                    b = min(max(b, 0), shape[k] - 1)  # on (or within round-off of) a face
                flat = flat * shape[k] + b
            if inside:
                best_min = -np.inf
                last = -1
                for q in range(bin_start[flat], bin_start[flat + 1]):
                    c = bin_cells[q]
                    m, _ = _barycentric(points, i, c, affine, weights_out)
                    last = c
                    if m >= -tol and m > best_min:
                        found = c
                        best_min = m
                        if m > INTERIOR:
                            break
                if found >= 0 and found != last:
                    _barycentric(points, i, found, affine, weights_out)
        cells_out[i] = found
        if found < 0:
            for j in range(tdim + 1):
                weights_out[i, j] = 0.0
    return walked


@numba.njit(cache=True)
def _cell_bins(c, cell_lo, cell_hi, lo, inv_h, shape, tdim, b0, b1):
    for k in range(tdim):
        b0[k] = min(max(int(np.floor((cell_lo[c, k] - lo[k]) * inv_h[k])), 0), shape[k] - 1)
        b1[k] = min(max(int(np.floor((cell_hi[c, k] - lo[k]) * inv_h[k])), 0), shape[k] - 1) + 1


@numba.njit(cache=True)
def _fill_grid(cell_lo, cell_hi, lo, inv_h, shape, tdim):
    """CSR lists (start, cells) of the cells whose bounding box meets each grid bin."""
    ncells = cell_lo.shape[0]
    nbins = shape[0] * shape[1] * shape[2]
    b0 = np.zeros(3, np.int64)
    b1 = np.ones(3, np.int64)
    start = np.zeros(nbins + 1, np.int64)
    for c in range(ncells):
        _cell_bins(c, cell_lo, cell_hi, lo, inv_h, shape, tdim, b0, b1)
        for i0 in range(b0[0], b1[0]):
            for i1 in range(b0[1], b1[1]):
                for i2 in range(b0[2], b1[2]):
                    start[(i0 * shape[1] + i1) * shape[2] + i2 + 1] += 1
    for b in range(nbins):
        start[b + 1] += start[b]
    bin_cells = np.empty(start[nbins], np.int32)
    fill = start[:nbins].copy()
    for c in range(ncells):
        _cell_bins(c, cell_lo, cell_hi, lo, inv_h, shape, tdim, b0, b1)
        for i0 in range(b0[0], b1[0]):
            for i1 in range(b0[1], b1[1]):
                for i2 in range(b0[2], b1[2]):
                    flat = (i0 * shape[1] + i1) * shape[2] + i2
                    bin_cells[fill[flat]] = c
                    fill[flat] += 1
    return start, bin_cells


def _facet_neighbours(cell_nodes: np.ndarray) -> np.ndarray:
    """neighbours[c, j]: the cell across the facet opposite local vertex j of c, or -1."""
    ncells, nv = cell_nodes.shape
    keys = np.empty((ncells, nv, nv - 1), dtype=np.int64)
    for j in range(nv):
        keys[:, j, :] = np.delete(cell_nodes, j, axis=1)
    keys = np.sort(keys.reshape(ncells * nv, nv - 1), axis=1)
    order = np.lexsort(keys.T[::-1])
    sorted_keys = keys[order]
    same = np.all(sorted_keys[1:] == sorted_keys[:-1], axis=1)
    first = order[:-1][same]
    second = order[1:][same]
    neighbours = np.full(ncells * nv, -1, dtype=np.int32)
    neighbours[first] = second // nv
    neighbours[second] = first // nv
    return neighbours.reshape(ncells, nv)


class GrainLocator:
    """Locates replicated grains in the owned cells of an affine simplex mesh, incrementally.

    Args:
        mesh: a dolfinx mesh of triangles or tetrahedra with a degree-1 coordinate element
            (coordinates in m). Only owned cells are searched.
        bins_per_cell: background grid bins per owned cell (about 1: one to a few candidate cells
            per bin).
        max_walk: the most neighbour steps tried from the previous cell before the grid is used.
        replicated: every rank holds every grain (True), or each rank its own grains, which lie
            in its owned cells (False: distributed grains; ``locate`` is then not collective).

    ``locate(points)`` remembers the cells it found and starts the next call from them when the
    number of points is the same (the grains of one simulation); ``reset()`` forgets them.
    """

    def __init__(
        self, mesh, *, bins_per_cell: float = 1.0, max_walk: int = 32, replicated: bool = True
    ):
        if not bins_per_cell > 0:
            raise ValueError(f"bins_per_cell: must be > 0 (got {bins_per_cell!r})")
        if not (isinstance(max_walk, int) and max_walk >= 0):
            raise ValueError(f"max_walk: must be an integer >= 0 (got {max_walk!r})")
        tdim, gdim = mesh.topology.dim, mesh.geometry.dim
        if tdim != gdim or tdim not in (2, 3):
            raise ValueError(
                f"mesh: must be a 2D or 3D mesh of its own dimension (got tdim={tdim}, gdim={gdim})"
            )
        if mesh.geometry.cmaps[0].degree != 1:
            raise ValueError(f"mesh: must be affine (got degree {mesh.geometry.cmaps[0].degree})")
        cell_nodes = mesh.geometry.dofmaps[0]
        if cell_nodes.shape[1] != tdim + 1:
            raise ValueError(f"mesh: must be simplicial (got {cell_nodes.shape[1]} nodes per cell)")
        self.comm = mesh.comm
        self.replicated = bool(replicated)
        self.tdim = tdim
        self.max_walk = max_walk
        self.num_owned_cells = mesh.topology.index_map(tdim).size_local
        nodes = np.ascontiguousarray(cell_nodes[: self.num_owned_cells], dtype=np.int32)
        coords = np.ascontiguousarray(mesh.geometry.x[:, :gdim], dtype=np.float64)
        vertices = coords[nodes]  # (ncells, tdim+1, gdim)
        self.origin = np.ascontiguousarray(vertices[:, 0, :])
        jacobian = np.transpose(vertices[:, 1:, :] - vertices[:, :1, :], (0, 2, 1))
        self.inverse_map = np.ascontiguousarray(np.linalg.inv(jacobian))
        self.affine = np.ascontiguousarray(
            np.concatenate([self.origin, self.inverse_map.reshape(-1, tdim * tdim)], axis=1)
        )
        self.neighbours = _facet_neighbours(nodes)
        self._build_grid(vertices, bins_per_cell)
        self._previous = np.empty(0, np.int32)
        self.walk_hits = 0  # how many points the last locate found by walking
        self.owner_cells = np.empty(0, np.int32)  # the last owners call's own cells (-1: none)

    def _build_grid(self, vertices: np.ndarray, bins_per_cell: float) -> None:
        tdim = self.tdim
        ncells = vertices.shape[0]
        if ncells == 0:
            cell_lo = cell_hi = np.zeros((0, tdim))
            lo, hi = np.zeros(tdim), np.ones(tdim)
        else:
            cell_lo, cell_hi = vertices.min(axis=1), vertices.max(axis=1)
            lo, hi = cell_lo.min(axis=0), cell_hi.max(axis=0)
        extent = np.maximum(hi - lo, 1e-300)
        h = (np.prod(extent) / max(ncells * bins_per_cell, 1.0)) ** (1.0 / tdim)
        shape = np.maximum(np.ceil(extent / h), 1).astype(np.int64)
        self.grid_lo = lo.astype(np.float64)
        self.grid_inv_h = (shape / extent).astype(np.float64)
        self.grid_shape = np.ones(3, np.int64)
        self.grid_shape[:tdim] = shape
        self.bin_start, self.bin_cells = _fill_grid(
            np.ascontiguousarray(cell_lo), np.ascontiguousarray(cell_hi), self.grid_lo,
            self.grid_inv_h, self.grid_shape, tdim,
        )  # fmt: skip

    def reset(self) -> None:
        """Forget the cells of the previous call (the next call searches the grid only)."""
        self._previous = np.empty(0, np.int32)

    def locate_local(self, points: np.ndarray, start: np.ndarray | None = None):
        """Owned cells of this rank holding ``points`` (-1 where none), and barycentric weights.

        Not collective. Args: points (n, gdim) in m (extra columns ignored); start (n,) int32
        cells to walk from (-1: use the grid). Returns (cells (n,) int32, weights (n, tdim+1)).
        """
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64)[:, : self.tdim])
        n = pts.shape[0]
        if start is None or start.shape[0] != n:
            start = np.full(n, -1, np.int32)
        cells = np.empty(n, np.int32)
        weights = np.empty((n, self.tdim + 1), np.float64)
        self.walk_hits = _locate_kernel(
            pts, np.ascontiguousarray(start, dtype=np.int32), self.affine, self.neighbours,
            self.grid_lo, self.grid_inv_h, self.grid_shape, self.bin_start,
            self.bin_cells, BARYCENTRIC_TOLERANCE, self.max_walk, cells, weights,
        )  # fmt: skip
        return cells, weights

    def locate(self, points: np.ndarray, start: np.ndarray | None = None) -> GrainLocation:
        """Locate the grain centres ``points`` (n, gdim) in m, the same on every rank. Collective
        (with distributed grains: this rank's grains in its owned cells, not collective).

        Walks from ``start`` (n,) cells where given (-1: use the grid), else from the previous
        call's cells when the number of grains is unchanged.
        """
        cells, weights = self.locate_local(points, self._previous if start is None else start)
        self._previous = cells.copy()
        if not self.replicated:
            outside = np.flatnonzero(cells < 0)
            return GrainLocation(cells=cells, weights=weights, owned=cells >= 0, outside=outside)
        holder = np.where(cells >= 0, self.comm.rank, self.comm.size).astype(np.int32)
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, holder, op=MPI.MIN)
        owned = holder == self.comm.rank
        if self.comm.size > 1:
            lost = (cells >= 0) & ~owned
            cells[lost] = -1
            weights[lost] = 0.0
        outside = np.flatnonzero(holder == self.comm.size)
        return GrainLocation(cells=cells, weights=weights, owned=owned, outside=outside)

    def split(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Of replicated ``points`` (n, gdim) in m, the mask of those this rank takes (the
        lowest rank whose owned cells hold a point takes it) and the indices of those in no
        cell (the same on every rank): the start of distributed grains. Collective."""
        cells, _ = self.locate_local(points)
        holder = np.where(cells >= 0, self.comm.rank, self.comm.size).astype(np.int32)
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, holder, op=MPI.MIN)
        return holder == self.comm.rank, np.flatnonzero(holder == self.comm.size)

    def owners(self, points: np.ndarray) -> np.ndarray:
        """The rank whose owned cells hold each of this rank's ``points`` (n, gdim) in m (-1:
        none, the point left the mesh): this rank where its own cells hold the point, else the
        lowest rank that finds it among the points that left their rank (gathered on every
        rank: a few per step). Keeps this rank's cells of the points as ``owner_cells``, to walk
        from after the migration. Collective; distributed grains only."""
        if self.replicated:
            raise ValueError("owners: only for distributed grains (GrainLocator(replicated=False))")
        comm = self.comm
        cells, _ = self.locate_local(points, self._previous)
        self.owner_cells = cells
        owner = np.where(cells >= 0, comm.rank, -1).astype(np.int64)
        if comm.size == 1:
            return owner
        lost = np.flatnonzero(cells < 0)
        moving = np.ascontiguousarray(np.asarray(points, np.float64)[lost, : self.tdim])
        every = comm.allgather(moving)
        counts = [block.shape[0] for block in every]
        if sum(counts):
            found, _ = self.locate_local(np.concatenate(every))
            holder = np.where(found >= 0, comm.rank, comm.size).astype(np.int32)
            comm.Allreduce(MPI.IN_PLACE, holder, op=MPI.MIN)
            start = sum(counts[: comm.rank])
            mine = holder[start : start + lost.size]
            owner[lost] = np.where(mine == comm.size, -1, mine)
        return owner
