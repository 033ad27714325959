"""A mesh partition that shares out loads other than the cells: recursive coordinate bisection.

DOLFINx's graph partitioner balances cells. A scene whose grains fill one corner of the mesh
(a bed at the bottom of a tall cell) then hands every grain to one rank, and grains owned by
the ranks of their cells (``coupling.distributed_grains``) gain nothing from a second rank.
Here each cut is a plane normal to an axis and serves several point sets at once (the cells'
centroids and the grains' centres): each side gets its share of every set's points, as well
as one plane can give it. The axis is the one whose best plane leaves the worst set the least
out of share; planes of near-equal quality go to the longest extent (the shortest cut).
"""

import math
from collections.abc import Sequence

import numpy as np
from mpi4py import MPI

__all__ = ["apply_cuts", "balanced_cell_partitioner", "bisection_cuts", "part_shares"]

#: two axes whose best planes leave the worst set within this share of each other are equal
AXIS_TIE = 1e-3


def _best_plane(sets: Sequence[np.ndarray], axis: int, share: float) -> tuple[float, float]:
    """(worst set's distance from ``share``, plane coordinate) of the best plane normal to
    ``axis``: the points at or below it go to the first side."""
    coords = [np.sort(s[:, axis]) for s in sets if s.shape[0]]
    candidates = np.unique(np.concatenate(coords))
    worst = np.zeros(candidates.size)
    for c in coords:
        below = np.searchsorted(c, candidates, side="right") / c.size
        np.maximum(worst, np.abs(below - share), out=worst)
    k = int(np.argmin(worst))
    upper = candidates[k + 1] if k + 1 < candidates.size else candidates[k] + 1.0
    return float(worst[k]), 0.5 * (candidates[k] + upper)


def bisection_cuts(sets: Sequence[np.ndarray], nparts: int) -> list[tuple[int, float]]:
    """The cuts of a recursive bisection of point sets into ``nparts`` parts: (axis, plane)
    of every bisection, depth first (the first side before the second), for ``apply_cuts``.

    Args:
        sets: point sets, each an (n_i, dim) array (n_i may be 0); every cut serves them all.
        nparts: the number of parts (>= 1).
    """
    if nparts < 1:
        raise ValueError(f"nparts: must be at least 1 (got {nparts})")
    sets = [np.asarray(s, np.float64) for s in sets]
    cuts: list[tuple[int, float]] = []
    _bisect(sets, nparts, cuts)
    return cuts


def _bisect(points, nparts: int, cuts) -> None:
    if nparts == 1:
        return
    left = nparts // 2
    if not any(p.shape[0] for p in points):  # (no points: any cut)
        axis, plane = 0, math.inf
    else:
        share = left / nparts
        dim = next(p.shape[1] for p in points if p.shape[0])
        stacked = np.concatenate([p for p in points if p.shape[0]])
        extent = stacked.max(axis=0) - stacked.min(axis=0)
        planes = [(*_best_plane(points, axis, share), axis) for axis in range(dim)]
        least = min(worst for worst, _, _ in planes)
        ties = [(extent[axis], plane, axis) for worst, plane, axis in planes
                if worst <= least + AXIS_TIE]  # fmt: skip
        _, plane, axis = max(ties)
    cuts.append((int(axis), float(plane)))
    below = [p[:, axis] <= plane for p in points]
    _bisect([p[b] for p, b in zip(points, below, strict=True)], left, cuts)
    _bisect([p[~b] for p, b in zip(points, below, strict=True)], nparts - left, cuts)


def apply_cuts(points: np.ndarray, cuts: Sequence[tuple[int, float]], nparts: int) -> np.ndarray:
    """The part (int32, 0 .. nparts - 1) of every point (an (n, dim) array) under the cuts of
    ``bisection_cuts`` for ``nparts`` parts."""
    points = np.asarray(points, np.float64)
    parts = np.zeros(points.shape[0], np.int32)
    remaining = iter(cuts)

    def split(members: np.ndarray, first: int, n: int) -> None:
        if n == 1:
            parts[members] = first
            return
        axis, plane = next(remaining)
        below = points[members, int(axis)] <= plane
        split(members[below], first, n // 2)
        split(members[~below], first + n // 2, n - n // 2)

    split(np.arange(points.shape[0]), 0, nparts)
    return parts


def part_shares(parts: np.ndarray, nparts: int) -> np.ndarray:
    """Each part's share of the points (fractions summing to 1; zeros for no points)."""
    counts = np.bincount(parts, minlength=nparts).astype(np.float64)
    return counts / max(1.0, counts.sum())


def balanced_cell_partitioner(loads: Sequence[np.ndarray], cuts=None):
    """A DOLFINx cell partitioner (``dolfinx.io.gmsh.model_to_mesh``'s ``partitioner``) for a
    mesh whose cells all start on one rank: there the cells' centroids and the point sets
    ``loads`` (each (n, gdim), e.g. the grains' centres) are cut together by
    ``bisection_cuts``, or by the given ``cuts`` (a partition to repeat), and each cell goes
    to the part of its centroid.

    The returned callable needs the input nodes' coordinates on that rank before it is
    called (``set_nodes(x)``: an (n_nodes, gdim) array in the input node order the cells
    refer to); its ``cuts()`` are those it used there (None elsewhere)."""
    from dolfinx.cpp.graph import AdjacencyList_int32

    state = {"nodes": None, "cuts": None if cuts is None else [tuple(c) for c in cuts]}

    def partition(comm: MPI.Comm, nparts: int, cell_types, cells):
        destinations = [np.zeros(0, np.int32)]
        for cell_type, topology in zip(cell_types, cells, strict=True):
            topology = np.asarray(topology).reshape(-1, _vertices(cell_type))
            if topology.shape[0] == 0:
                continue
            x = state["nodes"]
            if x is None:
                raise RuntimeError("balanced_cell_partitioner: set_nodes was not called")
            centroids = x[topology].mean(axis=1)
            if state["cuts"] is None:
                state["cuts"] = bisection_cuts([centroids, *loads], nparts)
            destinations.append(apply_cuts(centroids, state["cuts"], nparts))
        dest = np.concatenate(destinations).astype(np.int32)
        return AdjacencyList_int32(dest, np.arange(dest.size + 1, dtype=np.int32))

    def set_nodes(x) -> None:
        state["nodes"] = np.asarray(x, np.float64)

    partition.set_nodes = set_nodes
    partition.cuts = lambda: state["cuts"]
    return partition


def _vertices(cell_type) -> int:
    from dolfinx.cpp.mesh import cell_num_vertices

    return int(cell_num_vertices(cell_type))
