"""Mesh adaptation along the gas-liquid interface: a new mesh refined where a = 0.5.

The paper's closing remark: the numerical diffusion of the interface comes mostly from the
stabilisation and shrinks with the cell size along the interface, but in the unresolved coupling
cells must stay larger than the grains. ``remesh`` builds a new mesh of the same geometry and
named boundaries (the builder's own code path, ``meshes.build``: inlets stay their own curves or
squares, the inlet and band sizes of the MeshSpec still apply), with the cell size

    h(d) = min_cell_size                      for d <= band_width,
           linear from min to max_cell_size   over band_width < d < band_width + growth,
           max_cell_size                      further away,

where d is the distance to the contour a = 0.5 of the concentration on the old mesh (and to
the other contours of ``AdaptSpec.levels``, and to the ``seeds`` points: the inlets).

How the distance reaches gmsh: each rank finds, in its owned cells, the points where the P1
field crosses 0.5 along the cell edges (linear interpolation) plus the mean of each cell's
crossings; rank 0 gathers them (rounded to 1e-9 of the domain size and sorted, so that the
mesh does not depend on the partition through round-off in a) into a uniform bin grid, and a
gmsh size callback (``gmsh.model.mesh.setSizeCallback``) returns ``min(lc, h(d))`` at every
point where gmsh asks for a size, ``lc`` being the builder's own size field. d is the distance to
that point set, so it is exact to within about a quarter of the old cell size at the contour.

Sizing is approximate: gmsh's Frontal-Delaunay triangles have edges between about 0.7 and 1.4
times the requested size. ``MIN_EDGE_FACTOR`` is the documented lower bound the tests check:
every cell's longest edge is at least ``MIN_EDGE_FACTOR * min_cell_size`` (measured: 0.76 to 0.81
in 2D, bench/remesh.py; 1.18 on a small 3D box).
"""

import logging
import math
import time
from dataclasses import dataclass

import gmsh
import numba
import numpy as np
from mpi4py import MPI

from meshes.build import _make_model
from meshes.domain import Domain
from meshes.gmsh_session import domain_from_root
from meshes.spec import MeshSpec

log = logging.getLogger(__name__)

#: the contour of the concentration that is the interface
INTERFACE_LEVEL = 0.5

#: lower bound on (longest edge of any cell) / min_cell_size that gmsh's sizing keeps
MIN_EDGE_FACTOR = 0.5

#: edges of a triangle and of a tetrahedron as pairs of local vertices
_EDGES = {
    2: np.array([[0, 1], [1, 2], [0, 2]]),
    3: np.array([[0, 1], [1, 2], [0, 2], [0, 3], [1, 3], [2, 3]]),
}


@dataclass(frozen=True)
class AdaptSpec:
    """When and how to remesh along the interface a = 0.5.

    Attributes:
        every: time steps between remeshes; 0 turns adaptation off.
        min_cell_size: cell size within ``band_width`` of the interface, m, > 0.
        max_cell_size: cell size far from the interface, m (None: the MeshSpec's cell_size; it
            may not exceed that, which stays the largest size of the mesh).
        band_width: distance from the interface within which cells have ``min_cell_size``, m.
        growth: distance beyond the band over which the size grows to ``max_cell_size``, m
            (None: 4 max cell sizes).
        min_cell_size_over_grain_diameter: the smallest allowed min_cell_size / grain diameter.
            The paper only requires cells larger than grains (> 1). The default 2 leaves each
            grain's P1 porosity share spread over a cell a few grains wide; cell-centred void
            fraction schemes in the unresolved CFD-DEM literature are usually run at 3 or more
            diameters, so raise it for such a deposition.
        levels: the contours of a refined along (default the interface a = 0.5); adding a
            level near 1 (0.9) also refines a diffuse plume of gas that has no a = 0.5 contour
            yet (a gas column one cell wide).
        at_start: remesh once before the first step too (the initial interface, the inlets).
        refine_inlets: the inlet boundaries count as interface (the other phase enters
            there), so that they stay refined before the gas has made an a = 0.5 contour.
    """

    every: int = 0
    min_cell_size: float = 1e-3
    max_cell_size: float | None = None
    band_width: float = 2e-3
    growth: float | None = None
    min_cell_size_over_grain_diameter: float = 2.0
    levels: tuple[float, ...] = (INTERFACE_LEVEL,)
    at_start: bool = False
    refine_inlets: bool = True

    def __post_init__(self):
        if not (isinstance(self.every, int) and self.every >= 0):
            raise ValueError(f"every: must be an integer >= 0 time steps (got {self.every!r})")
        if not (self.min_cell_size > 0 and math.isfinite(self.min_cell_size)):
            raise ValueError(f"min_cell_size: must be > 0 m (got {self.min_cell_size!r})")
        if self.max_cell_size is not None and not (
            math.isfinite(self.max_cell_size) and self.max_cell_size >= self.min_cell_size
        ):
            raise ValueError(
                f"max_cell_size: must be >= min_cell_size = {self.min_cell_size!r} m or None "
                f"(got {self.max_cell_size!r})"
            )
        if not (self.band_width >= 0 and math.isfinite(self.band_width)):
            raise ValueError(f"band_width: must be >= 0 m (got {self.band_width!r})")
        if self.growth is not None and not (self.growth > 0 and math.isfinite(self.growth)):
            raise ValueError(f"growth: must be > 0 m or None (got {self.growth!r})")
        if not self.levels or not all(0.0 < level < 1.0 for level in self.levels):
            raise ValueError(f"levels: must be values in (0, 1) (got {self.levels!r})")
        if not self.min_cell_size_over_grain_diameter >= 1.0:
            raise ValueError(
                "min_cell_size_over_grain_diameter: must be >= 1 (cells larger than grains) "
                f"(got {self.min_cell_size_over_grain_diameter!r})"
            )

    def sizes(self, mesh_spec: MeshSpec) -> tuple[float, float, float]:
        """(min size, max size, growth) in m for the mesh of ``mesh_spec``, after checks."""
        largest = self.max_cell_size if self.max_cell_size is not None else mesh_spec.cell_size
        if largest > mesh_spec.cell_size:
            raise ValueError(
                f"max_cell_size: must be <= the mesh's cell_size = {mesh_spec.cell_size!r} m "
                f"(got {largest!r})"
            )
        if self.min_cell_size > largest:
            raise ValueError(
                f"min_cell_size: must be <= max_cell_size = {largest!r} m "
                f"(got {self.min_cell_size!r})"
            )
        growth = self.growth if self.growth is not None else 4 * largest
        return self.min_cell_size, largest, growth


def check_against_grains(spec: AdaptSpec, grain_diameter: float) -> None:
    """Refuse a min_cell_size below ``min_cell_size_over_grain_diameter`` grain diameters (m)."""
    if not (grain_diameter > 0 and math.isfinite(grain_diameter)):
        raise ValueError(f"grain_diameter: must be > 0 m (got {grain_diameter!r})")
    k = spec.min_cell_size_over_grain_diameter
    smallest = k * grain_diameter
    if spec.min_cell_size < smallest:
        raise ValueError(
            f"min_cell_size: must be >= {k:g} x grain diameter = {smallest!r} m (the unresolved "
            f"coupling needs cells larger than grains) (got {spec.min_cell_size!r})"
        )


def interface_points(indicator, level: float = INTERFACE_LEVEL) -> np.ndarray:
    """Points of the contour ``indicator = level`` in this rank's owned cells, (n, 3) in m.

    The crossings of the P1 field along every cell edge, vertices exactly at ``level``, and the
    mean of each crossed cell's crossings. Not collective (ghost values must be up to date).
    """
    V = indicator.function_space
    mesh = V.mesh
    tdim = mesh.topology.dim
    dofs = V.dofmap.list
    if V.dofmap.bs != 1 or dofs.shape[1] != tdim + 1:
        raise ValueError("indicator: must be a scalar P1 function")
    owned = mesh.topology.index_map(tdim).size_local
    dofs = dofs[:owned]
    x = V.tabulate_dof_coordinates()
    f = indicator.x.array[dofs] - level  # (cells, tdim + 1)
    edges = _EDGES[tdim]
    fi, fj = f[:, edges[:, 0]], f[:, edges[:, 1]]
    crossed = fi * fj < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crossed, fi / (fi - fj), 0.0)
    xi, xj = x[dofs[:, edges[:, 0]]], x[dofs[:, edges[:, 1]]]
    points = xi + t[..., None] * (xj - xi)  # (cells, edges, 3)
    on_edges = points[crossed]
    count = crossed.sum(axis=1)
    has = count > 0
    means = (points * crossed[..., None]).sum(axis=1)[has] / count[has, None]
    at_level = x[np.unique(dofs[f == 0.0])]
    return np.concatenate([on_edges, means, at_level]).reshape(-1, 3)


@numba.njit(cache=True)
def _bin_points(points, lo, inv_h, shape):
    """Points sorted by bin of a uniform grid: (order, offsets) with bin b holding
    order[offsets[b]:offsets[b + 1]]."""
    n = points.shape[0]
    keys = np.empty(n, np.int64)
    for i in range(n):
        key = 0
        for a in range(3):
            k = int((points[i, a] - lo[a]) * inv_h)
            k = min(max(k, 0), shape[a] - 1)
            key = key * shape[a] + k
        keys[i] = key
    order = np.argsort(keys, kind="mergesort")
    offsets = np.zeros(shape[0] * shape[1] * shape[2] + 1, np.int64)
    for i in range(n):
        offsets[keys[i] + 1] += 1
    for b in range(offsets.size - 1):
        offsets[b + 1] += offsets[b]
    return order, offsets


@numba.njit(cache=True)
def _distance(x, y, z, points, order, offsets, lo, inv_h, shape, reach):
    """Distance from (x, y, z) to the nearest point, capped at ``reach`` (one bin ring: the bin
    side is >= reach)."""
    q = (x, y, z)
    k = np.empty(3, np.int64)
    for a in range(3):
        k[a] = min(max(int((q[a] - lo[a]) * inv_h), 0), shape[a] - 1)
    best = reach * reach
    for i in range(max(k[0] - 1, 0), min(k[0] + 2, shape[0])):
        for j in range(max(k[1] - 1, 0), min(k[1] + 2, shape[1])):
            for m in range(max(k[2] - 1, 0), min(k[2] + 2, shape[2])):
                b = (i * shape[1] + j) * shape[2] + m
                for s in range(offsets[b], offsets[b + 1]):
                    p = order[s]
                    dx, dy, dz = points[p, 0] - x, points[p, 1] - y, points[p, 2] - z
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 < best:
                        best = d2
    return math.sqrt(best)


class InterfaceSize:
    """The size h(d) of the module docstring, d the distance to a set of interface points.

    Args:
        points: (n, 3) interface points, m (may be empty: then h = max everywhere).
        smallest, largest: cell sizes in and far from the band, m.
        band_width, growth: m, as in AdaptSpec.
    """

    def __init__(self, points, smallest: float, largest: float, band_width: float, growth: float):
        self.smallest, self.largest = float(smallest), float(largest)
        self.band_width, self.growth = float(band_width), float(growth)
        self.reach = self.band_width + self.growth
        points = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        self.points = points
        if points.shape[0]:
            self.lo = points.min(axis=0)
            extent = points.max(axis=0) - self.lo
            self.inv_h = 1.0 / self.reach
            self.shape = np.maximum(np.ceil(extent * self.inv_h).astype(np.int64), 1)
            self.order, self.offsets = _bin_points(points, self.lo, self.inv_h, self.shape)

    def distance(self, x: float, y: float, z: float) -> float:
        """Distance to the nearest interface point, capped at band_width + growth, m."""
        if not self.points.shape[0]:
            return self.reach
        return _distance(
            x, y, z, self.points, self.order, self.offsets, self.lo, self.inv_h, self.shape,
            self.reach,
        )  # fmt: skip

    def __call__(self, dim: int, tag: int, x: float, y: float, z: float, lc: float) -> float:
        """gmsh's size callback: min(lc, h(d))."""
        d = self.distance(x, y, z)
        if d <= self.band_width:
            h = self.smallest
        else:
            s = min((d - self.band_width) / self.growth, 1.0)
            h = self.smallest + s * (self.largest - self.smallest)
        return min(lc, h)


def gather_interface_points(
    indicator, root: int = 0, levels: tuple[float, ...] = (INTERFACE_LEVEL,)
) -> np.ndarray | None:
    """All ranks' points of the contours ``levels`` on ``root`` ((n, 3), m), None elsewhere.
    Collective."""
    indicator.x.scatter_forward()
    local = np.concatenate([interface_points(indicator, level) for level in levels])
    gathered = indicator.function_space.mesh.comm.gather(local, root=root)
    return None if gathered is None else np.concatenate(gathered)


def remesh(domain: Domain, spec: AdaptSpec, mesh_spec: MeshSpec, indicator, seeds=None) -> Domain:
    """A new mesh of ``mesh_spec``'s geometry refined along ``indicator = 0.5``. Collective.

    Args:
        domain: the current domain (its communicator is reused; the mesh itself is not read).
        spec: the adaptation parameters.
        mesh_spec: the generated mesh's spec (geometry, named boundaries, inlet and band sizes);
            a .msh file cannot be remeshed.
        indicator: the concentration a, a scalar P1 Function on the current mesh.
        seeds: more points (n, gdim or 3), m, refined as if on the interface (the inlets), the
            same on every rank (rank 0's are used); None: none.

    Returns:
        The new Domain, with the same boundary names and tags as ``build_mesh(mesh_spec)``.
    """
    if mesh_spec.file is not None:
        raise ValueError(
            f"file: a mesh read from a .msh file cannot be remeshed (no geometry) "
            f"(got {mesh_spec.file!r})"
        )
    smallest, largest, growth = spec.sizes(mesh_spec)
    comm: MPI.Comm = domain.comm
    start = time.perf_counter()
    points = gather_interface_points(indicator, levels=spec.levels)
    size = None
    if comm.rank == 0 and seeds is not None:
        seeds = np.asarray(seeds, dtype=np.float64)
        padded = np.zeros((seeds.shape[0], 3))
        padded[:, : seeds.shape[1]] = seeds
        points = np.concatenate([points, padded])
    if comm.rank == 0:
        # round off the last bits (a partition changes a by an ulp or so) and sort, so that the
        # same field gives the same mesh whatever the number of ranks
        quantum = 1e-9 * max(mesh_spec.size)
        points = np.unique(np.round(points / quantum) * quantum, axis=0)
        size = InterfaceSize(points, smallest, largest, spec.band_width, growth)

    def make_model() -> dict:
        size.distance(0.0, 0.0, 0.0)  # compiles the kernel before gmsh calls it
        gmsh.model.mesh.setSizeCallback(size)
        return _make_model(mesh_spec)

    new = domain_from_root(comm, f"sparge_{mesh_spec.dim}d_adapted", make_model)
    if comm.rank == 0:
        log.info(
            "remeshed along %d interface points in %.3f s",
            points.shape[0], time.perf_counter() - start,
        )  # fmt: skip
    return new
