"""Porosity of the grain bed on the P1 mesh nodes, and its rate of change.

Each grain's solid volume V_p is shared among the vertices of the cell holding its centre with
the P1 shape functions there (the same weights as sampling, coupling.deposit):

    S_n = sum_p V_p N_n(x_p),    phi_n = 1 - S_n / V_n,    V_n = integral of N_n = sum over the
                                                               cells c around n of |c| / (d + 1).

Because sum_n N_n(x) = 1, sum_n S_n = sum_p V_p (exactly, up to round-off): the solid volume is
conserved. In 2D everything is per unit depth: V_p = pi r^2 (the disk area, m^2 = m^3 per metre of
depth) and V_n is an area. A porosity below ``floor`` is set to ``floor`` and reported (a logged
warning, a counter, and the solid volume removed), since clipping breaks the conservation above.

Rates: ``rate_from_states`` is the difference of two successive porosity fields over dt (the one
consistent with a time-discrete mass equation); ``PorosityField.rate`` is the exact derivative
for grains moving at velocity u_p, dphi_n/dt = -sum_p V_p grad N_n(x_p) . u_p / V_n, which the
difference matches while the grains stay in their cells, and whose integral sum_n V_n dphi_n/dt
is zero (sum_n grad N_n = 0).
"""

import logging
from dataclasses import dataclass

import dolfinx
import numba
import numpy as np
from mpi4py import MPI

from coupling.deposit import deposit
from coupling.locate import GrainLocation, GrainLocator
from coupling.sample import p1_dofmap

logger = logging.getLogger(__name__)


def grain_volume(radius: np.ndarray, gdim: int) -> np.ndarray:
    """Solid volume of each grain: 4/3 pi r^3 (3D sphere, m^3) or pi r^2 (2D disk: per unit
    depth, m^2 = m^3 per m)."""
    r = np.asarray(radius, dtype=np.float64)
    if gdim == 3:
        return 4.0 / 3.0 * np.pi * r**3
    if gdim == 2:
        return np.pi * r**2
    raise ValueError(f"gdim: must be 2 or 3 (got {gdim!r})")


@dataclass(frozen=True)
class PorosityParameters:
    """Attributes:
    floor: smallest porosity handed to the fluid (1); lower values are clipped and reported.
    """

    floor: float = 0.05

    def __post_init__(self):
        if not (0.0 <= self.floor < 1.0):
            raise ValueError(f"floor: must be in [0, 1) (got {self.floor!r})")


@dataclass(frozen=True)
class PorosityReport:
    """Global results of one porosity update (the same on every rank).

    Attributes:
        solid_volume: sum over owned nodes of S_n = the volume of the located grains, m^3 (2D: m^2).
        clipped_nodes: number of nodes where phi fell below the floor.
        clipped_volume: solid volume removed by clipping, sum (floor - phi_raw) V_n, m^3 (2D: m^2).
        min_porosity: the smallest porosity before clipping.
    """

    solid_volume: float
    clipped_nodes: int
    clipped_volume: float
    min_porosity: float


@numba.njit(cache=True)
def _rate_kernel(cells, inverse_map, dofs, volumes, velocities, out):
    """out[n] += -V_p grad N_n(x_p) . u_p for the held grains (grad N constant in the cell)."""
    tdim = inverse_map.shape[1]
    for i in range(cells.shape[0]):
        c = cells[i]
        if c < 0:
            continue
        total = 0.0
        for j in range(tdim):
            g = 0.0
            for k in range(tdim):
                g += inverse_map[c, j, k] * velocities[i, k]
            out[dofs[c, j + 1]] -= volumes[i] * g
            total += g
        out[dofs[c, 0]] += volumes[i] * total


@numba.njit(cache=True)
def _clip_kernel(solid, nodal_volume, floor, num_owned, phi):
    """phi = max(1 - S/V, floor); returns (clipped owned nodes, clipped volume, min raw phi)."""
    count = 0
    removed = 0.0
    lowest = np.inf
    for n in range(solid.shape[0]):
        raw = 1.0 - solid[n] / nodal_volume[n]
        if raw < floor:
            phi[n] = floor
            if n < num_owned:
                count += 1
                removed += (floor - raw) * nodal_volume[n]
        else:
            phi[n] = raw
        if n < num_owned and raw < lowest:
            lowest = raw
    return count, removed, lowest


class PorosityField:
    """Porosity on the nodes of a scalar P1 space, from located grains.

    Args:
        V: scalar P1 function space (the fluid's porosity space) on the locator's mesh.
        locator: the GrainLocator of that mesh.
        parameters: PorosityParameters.

    Attributes:
        nodal_volume: (local nodes incl. ghosts,) V_n = integral of N_n, m^3 (2D: m^2).
        solid: P1 Function, S_n = sum_p V_p N_n(x_p) of the last ``update``.
        clip_events: how many updates clipped at least one node; clipped_volume_total: their
            summed clipped volume.
    """

    def __init__(self, V, locator: GrainLocator, parameters: PorosityParameters | None = None):
        self.parameters = parameters if parameters is not None else PorosityParameters()
        self.locator = locator
        self.solid = dolfinx.fem.Function(V, name="solid_volume")
        self._work = dolfinx.fem.Function(V)
        self.dofs, bs = p1_dofmap(self.solid, "V")
        if bs != 1:
            raise ValueError(f"V: must be a scalar P1 space (got block size {bs})")
        if V.mesh.topology.index_map(V.mesh.topology.dim).size_local != locator.num_owned_cells:
            raise ValueError("V: must live on the mesh of the locator")
        self.num_owned = V.dofmap.index_map.size_local
        tdim = locator.tdim
        # |cell| = |det J| / tdim!, shared equally among the tdim + 1 vertices
        share = 1.0 / np.abs(np.linalg.det(locator.inverse_map)) / np.prod(np.arange(1, tdim + 2))
        volume = self._work
        volume.x.array[:] = 0.0
        owned_dofs = self.dofs[: locator.num_owned_cells]
        np.add.at(volume.x.array, owned_dofs.ravel(), np.repeat(share, tdim + 1))
        volume.x.scatter_reverse(dolfinx.la.InsertMode.add)
        volume.x.scatter_forward()
        self.nodal_volume = volume.x.array.copy()
        self.clip_events = 0
        self.clipped_volume_total = 0.0

    def _grain_volumes(self, location: GrainLocation, volumes) -> np.ndarray:
        vol = np.ascontiguousarray(volumes, dtype=np.float64)
        if vol.shape != (location.num_grains,):
            raise ValueError(f"volumes: must have shape ({location.num_grains},) (got {vol.shape})")
        return vol

    def update(self, location: GrainLocation, volumes: np.ndarray, phi) -> PorosityReport:
        """Deposit the grain volumes (n,) in m^3 (2D: m^2) and write the porosity into the P1
        Function ``phi`` (owned and ghost values). Collective."""
        deposit(location, self._grain_volumes(location, volumes), self.solid)
        floor = self.parameters.floor
        count, removed, lowest = _clip_kernel(
            self.solid.x.array, self.nodal_volume, floor, self.num_owned, phi.x.array
        )
        comm = self.locator.comm
        sums = np.array([float(count), removed, self.solid.x.array[: self.num_owned].sum()])
        if comm.size > 1:  # (on one rank both are the identity)
            lowest = comm.allreduce(lowest, op=MPI.MIN)
            comm.Allreduce(MPI.IN_PLACE, sums, op=MPI.SUM)
        report = PorosityReport(
            solid_volume=float(sums[2]),
            clipped_nodes=int(round(sums[0])),
            clipped_volume=float(sums[1]),
            min_porosity=float(lowest),
        )
        if report.clipped_nodes:
            self.clip_events += 1
            self.clipped_volume_total += report.clipped_volume
            if comm.rank == 0:
                logger.warning(
                    "porosity: %d nodes below the floor %g (lowest %.4g) clipped, removing a "
                    "solid volume %.4g (%.3g of the grains'); clipping events so far: %d",
                    report.clipped_nodes, floor, report.min_porosity, report.clipped_volume,
                    report.clipped_volume / max(report.solid_volume, 1e-300), self.clip_events,
                )  # fmt: skip
        return report

    def rate(self, location: GrainLocation, volumes: np.ndarray, velocities: np.ndarray, out):
        """Write dphi_n/dt = -sum_p V_p grad N_n(x_p) . u_p / V_n (1/s) for grain velocities
        u_p (n, gdim) in m/s into the P1 Function ``out``; returns it. Collective."""
        vol = self._grain_volumes(location, volumes)
        vel = np.ascontiguousarray(np.asarray(velocities, dtype=np.float64)[:, : self.locator.tdim])
        out.x.array[:] = 0.0
        _rate_kernel(location.cells, self.locator.inverse_map, self.dofs, vol, vel, out.x.array)
        out.x.scatter_reverse(dolfinx.la.InsertMode.add)
        out.x.scatter_forward()
        out.x.array[:] /= self.nodal_volume
        return out


def rate_from_states(phi_old, phi_new, dt: float, out):
    """dphi/dt = (phi_new - phi_old) / dt into the P1 Function ``out`` (1/s); returns it."""
    if not dt > 0:
        raise ValueError(f"dt: must be > 0 (got {dt!r})")
    out.x.array[:] = (phi_new.x.array - phi_old.x.array) / dt
    return out
