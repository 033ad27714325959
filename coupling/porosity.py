"""Porosity of the grain bed on the P1 mesh nodes, and its rate of change.

Each grain's solid volume V_p is shared among the vertices of the cell holding its centre with
the P1 shape functions there (the same weights as sampling, coupling.deposit):

    S_n = sum_p V_p N_n(x_p),    phi_n = 1 - S_n / V_n,    V_n = integral of N_n = sum over the
                                                               cells c around n of |c| / (d + 1).

Because sum_n N_n(x) = 1, sum_n S_n = sum_p V_p (exactly, up to round-off): the solid volume is
conserved. In 2D everything is per unit depth: V_p = pi r^2 (the disk area, m^2 = m^3 per metre of
depth) and V_n is an area.

A node may hold more solid than it has room for, S_n > (1 - floor) V_n (a porosity below
``floor``; a node on a wall or an inlet has half an interior node's V_n and fills first). By
default (``PorosityParameters.redistribute``) that excess is moved to the neighbouring nodes
(``PorosityField._redistribute``), so that phi >= floor everywhere and sum_n (1 - phi_n) V_n =
sum_p V_p still holds to round-off; only when the redistribution cannot place it (the domain is
too full, or ``max_sweeps`` is reached) is the rest clipped, as without the redistribution:
phi_n set to ``floor``, which removes solid volume, logged as a warning, counted and reported.

Rates: ``rate_from_states`` is the difference of two successive porosity fields over dt (the one
consistent with a time-discrete mass equation); ``PorosityField.rate`` is the exact derivative
for grains moving at velocity u_p, dphi_n/dt = -sum_p V_p grad N_n(x_p) . u_p / V_n, which the
difference matches while the grains stay in their cells, and whose integral sum_n V_n dphi_n/dt
is zero (sum_n grad N_n = 0). Neither sees the redistribution (the rate of the deposit).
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


#: The redistribution's lines, as fractions of a node's capacity (1 - floor) V_n (the solid it
#: holds at the floor): a node holding more than (1 - OVER) of it is over, and is brought down to
#: (1 - TARGET) of it, its target; a node holding less than (1 - ROOM) of it has room, target -
#: S_n, and takes solid up to its target; the redistribution stops when no node is over. The
#: margins (1e-13 of the capacity, about 1000 round-offs) keep the round-off of the moves from
#: leaving a porosity below the floor, a node an ulp over (one more sweep) or an ulp short of its
#: target (room that is not there). A relieved node's porosity is floor + 2e-13 (1 - floor).
REDISTRIBUTION_OVER = 1e-13
REDISTRIBUTION_TARGET = 2e-13
REDISTRIBUTION_ROOM = 3e-13


@dataclass(frozen=True)
class PorosityParameters:
    """Attributes:
    floor: smallest porosity handed to the fluid (1).
    redistribute: a node whose porosity would fall below the floor hands its excess solid
        volume to its neighbours (``PorosityField._redistribute``): the solid volume is kept;
        False: the porosity is clipped to the floor, removing that solid volume (reported).
    max_sweeps: most sweeps of the redistribution in one update; if nodes are still over their
        capacity after them (or the whole domain has no room for the grains), the rest is clipped
        and reported as without the redistribution.
    """

    floor: float = 0.05
    redistribute: bool = True
    max_sweeps: int = 200

    def __post_init__(self):
        if not (0.0 <= self.floor < 1.0):
            raise ValueError(f"floor: must be in [0, 1) (got {self.floor!r})")
        if not isinstance(self.redistribute, bool | np.bool_):
            raise ValueError(f"redistribute: must be True or False (got {self.redistribute!r})")
        if isinstance(self.max_sweeps, bool) or not isinstance(self.max_sweeps, int | np.integer):
            raise ValueError(f"max_sweeps: must be an integer >= 1 (got {self.max_sweeps!r})")
        if self.max_sweeps < 1:
            raise ValueError(f"max_sweeps: must be an integer >= 1 (got {self.max_sweeps!r})")


@dataclass(frozen=True)
class PorosityReport:
    """Global results of one porosity update (the same on every rank).

    Attributes:
        solid_volume: sum over owned nodes of S_n = the volume of the located grains, m^3 (2D: m^2).
        clipped_nodes: number of nodes whose porosity was clipped to the floor, which removed
            solid volume: without the redistribution, every node below the floor; with it, those
            that it could not relieve (none, unless it fell back to clipping).
        clipped_volume: solid volume removed by that clipping, sum (floor - phi) V_n over those
            nodes (phi before the clipping), m^3 (2D: m^2): the solid volume lost.
        min_porosity: the smallest porosity of the deposit, before redistribution and clipping.
        redistributed_nodes: number of nodes below the floor in the deposit that the
            redistribution brought up to it (without it: 0).
        redistributed_volume: solid volume moved away from the nodes that lost solid, sum
            max(S_n - S'_n, 0) (S' after the redistribution), m^3 (2D: m^2); it stays in the
            porosity field.
        sweeps: sweeps the redistribution took (0: none needed, or it was off).
    """

    solid_volume: float
    clipped_nodes: int
    clipped_volume: float
    min_porosity: float
    redistributed_nodes: int = 0
    redistributed_volume: float = 0.0
    sweeps: int = 0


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


@numba.njit(cache=True)
def _over_kernel(solid, over_line, num_owned):
    """How many owned nodes hold more solid than ``over_line``."""
    over = 0
    for n in range(num_owned):
        if solid[n] > over_line[n]:
            over += 1
    return over


@numba.njit(cache=True, inline="always")
def _over_in_cell(dofs, c, solid, lines):
    """How many vertices of cell c are over (S_n > lines[0, n])."""
    k = 0
    for j in range(dofs.shape[1]):
        n = dofs[c, j]
        if solid[n] > lines[0, n]:
            k += 1
    return k


@numba.njit(cache=True)
def _active_cells_kernel(solid, lines, node_start, node_cells, mark, out):
    """The owned cells around the nodes without room (S_n >= lines[2, n], owned or ghost) into
    ``out``, each once (``mark``: a zeroed flag per owned cell); returns how many. The sweep's
    other kernels need only these: a cell all of whose vertices have room moves nothing."""
    k = 0
    for n in range(solid.shape[0]):
        if solid[n] < lines[2, n]:
            continue
        for i in range(node_start[n], node_start[n + 1]):
            c = node_cells[i]
            if mark[c] == 0:
                mark[c] = 1
                out[k] = c
                k += 1
    return k


@numba.njit(cache=True)
def _count_kernel(dofs, cells, solid, lines, count):
    """count[m] += the number of (cell, over vertex) pairs around each vertex m with room
    (S_m < lines[2, m]), over the cells of ``dofs``: the shares of its room that m offers its
    over neighbours."""
    width = dofs.shape[1]
    for i in range(cells.shape[0]):
        c = cells[i]
        k = _over_in_cell(dofs, c, solid, lines)
        if k == 0 or k == width:
            continue
        for j in range(width):
            m = dofs[c, j]
            if solid[m] < lines[2, m]:
                count[m] += k


@numba.njit(cache=True)
def _init_levels_kernel(solid, lines, num_owned, level):
    """level = 0 where a node has room (S < lines[2]), -1 (not known yet) elsewhere; returns how
    many owned nodes are over (S > lines[0]), whose levels the sweep needs."""
    over = 0
    for n in range(solid.shape[0]):
        if solid[n] < lines[2, n]:
            level[n] = 0.0
        else:
            level[n] = -1.0
            if n < num_owned and solid[n] > lines[0, n]:
                over += 1
    return over


@numba.njit(cache=True)
def _layer_kernel(dofs, cells, level, current, mark):
    """mark[n] += the number of (cell, vertex at level ``current``) pairs around each vertex n of
    unknown level (one layer of a breadth-first search from the nodes with room, through the
    nodes without)."""
    width = dofs.shape[1]
    for i in range(cells.shape[0]):
        c = cells[i]
        k = 0
        unknown = 0
        for j in range(width):
            v = level[dofs[c, j]]
            if v == current:
                k += 1
            elif v < 0.0:
                unknown += 1
        if k == 0 or unknown == 0:
            continue
        for j in range(width):
            n = dofs[c, j]
            if level[n] < 0.0:
                mark[n] += k


@numba.njit(cache=True)
def _assign_layer_kernel(mark, current, solid, lines, num_owned, level, count, found):
    """The owned nodes of unknown level with a mark get level current + 1 and count = their mark
    (the (cell, vertex one level down) pairs around them); found = (how many, how many of them
    over)."""
    found[:] = 0.0
    for n in range(num_owned):
        if level[n] < 0.0 and mark[n] > 0.0:
            level[n] = current + 1.0
            count[n] = mark[n]
            found[0] += 1.0
            if solid[n] > lines[0, n]:
                found[1] += 1.0


@numba.njit(cache=True)
def _offer_kernel(dofs, cells, solid, lines, count, offer):
    """offer[n] += the room a vertex m with room offers an over vertex n through each cell they
    share, (lines[1, m] - S_m) / count_m (``_count_kernel``): summed over its over neighbours,
    a node offers all its room, and no more."""
    width = dofs.shape[1]
    for i in range(cells.shape[0]):
        c = cells[i]
        k = _over_in_cell(dofs, c, solid, lines)
        if k == 0 or k == width:
            continue
        room = 0.0
        for j in range(width):
            m = dofs[c, j]
            if solid[m] < lines[2, m]:
                room += (lines[1, m] - solid[m]) / count[m]
        for j in range(width):
            n = dofs[c, j]
            if solid[n] > lines[0, n]:
                offer[n] += room


@numba.njit(cache=True)
def _move_kernel(dofs, cells, solid, lines, count, level, offer, delta):
    """One sweep of moves into ``delta`` (each move is added to one node and taken from another:
    sum(delta) = 0 to round-off). An over node n has the excess e_n = S_n - lines[1, n]; it
    takes the fraction min(1, e_n / offer_n) of every offer made to it (``_offer_kernel``) and
    passes what the offers cannot hold, max(e_n - offer_n, 0), one level down (``level``: the
    hops to the nearest node with room): 1 / count_n of it to each (cell, vertex one level
    lower) pair around it, never to a node as far from room as itself. A node of unknown
    level (no path to room) keeps it."""
    width = dofs.shape[1]
    for i in range(cells.shape[0]):
        c = cells[i]
        k = _over_in_cell(dofs, c, solid, lines)
        if k == 0:
            continue
        for j in range(width):
            n = dofs[c, j]
            if not solid[n] > lines[0, n]:
                continue
            excess = solid[n] - lines[1, n]
            available = offer[n]
            if available > excess:
                fraction = excess / available
                rest = 0.0
            else:
                fraction = 1.0
                rest = excess - available
            if k < width and available > 0.0:
                for q in range(width):
                    m = dofs[c, q]
                    if solid[m] < lines[2, m]:
                        p = fraction * (lines[1, m] - solid[m]) / count[m]
                        delta[m] += p
                        delta[n] -= p
            if rest > 0.0 and level[n] > 0.0:
                down = level[n] - 1.0
                p = rest / count[n]
                for q in range(width):
                    m = dofs[c, q]
                    if level[m] == down:
                        delta[m] += p
                        delta[n] -= p


@numba.njit(cache=True)
def _moved_kernel(raw, placed, nodal_volume, floor, num_owned):
    """Over the owned nodes: (how many were below the floor in ``raw`` and are not in ``placed``,
    the solid volume sum max(raw - placed, 0) moved away)."""
    relieved = 0
    moved = 0.0
    for n in range(num_owned):
        if raw[n] > placed[n]:
            moved += raw[n] - placed[n]
        v = nodal_volume[n]
        if 1.0 - raw[n] / v < floor and not 1.0 - placed[n] / v < floor:
            relieved += 1
    return relieved, moved


class PorosityField:
    """Porosity on the nodes of a scalar P1 space, from located grains.

    Args:
        V: scalar P1 function space (the fluid's porosity space) on the locator's mesh.
        locator: the GrainLocator of that mesh.
        parameters: PorosityParameters.

    Attributes:
        nodal_volume: (local nodes incl. ghosts,) V_n = integral of N_n, m^3 (2D: m^2).
        solid: P1 Function, S_n = sum_p V_p N_n(x_p) of the last ``update`` (the deposit,
            before any redistribution).
        placed: P1 Function, the solid volume per node that the porosity of the last ``update``
            holds before clipping, m^3 (2D: m^2): ``solid`` after the redistribution (a copy of
            it where none was needed).
        clip_events: how many updates clipped at least one node (lost solid volume);
            clipped_volume_total: their summed clipped volume.
        redistribution_events: how many updates redistributed solid volume;
            redistributed_volume_total: their summed ``PorosityReport.redistributed_volume``.
    """

    def __init__(self, V, locator: GrainLocator, parameters: PorosityParameters | None = None):
        self.parameters = parameters if parameters is not None else PorosityParameters()
        self.locator = locator
        self.solid = dolfinx.fem.Function(V, name="solid_volume")
        self.placed = dolfinx.fem.Function(V, name="placed_solid_volume")
        self._work = dolfinx.fem.Function(V)
        self._count = dolfinx.fem.Function(V)
        self._offer = dolfinx.fem.Function(V)
        self._level = dolfinx.fem.Function(V)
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
        # the redistribution's flat arrays: the owned cells' vertices (each cell is owned by one
        # rank: every cell's moves are made once), the owned cells around each local node (CSR)
        # and each node's lines (over, target, room: REDISTRIBUTION_OVER)
        self._owned_dofs = np.ascontiguousarray(owned_dofs)
        flat = self._owned_dofs.ravel()
        order = np.argsort(flat, kind="stable")
        self._node_cells = (order // (tdim + 1)).astype(np.int32)
        self._node_start = np.searchsorted(flat[order], np.arange(self.nodal_volume.size + 1))
        self._cell_mark = np.zeros(locator.num_owned_cells, dtype=np.uint8)
        self._active = np.empty(locator.num_owned_cells, dtype=np.int32)
        capacity = (1.0 - self.parameters.floor) * self.nodal_volume
        margins = (REDISTRIBUTION_OVER, REDISTRIBUTION_TARGET, REDISTRIBUTION_ROOM)
        self._lines = np.ascontiguousarray([capacity * (1.0 - m) for m in margins])
        self._capacity = locator.comm.allreduce(float(self._lines[1, : self.num_owned].sum()))
        self.clip_events = 0
        self.clipped_volume_total = 0.0
        self.redistribution_events = 0
        self.redistributed_volume_total = 0.0

    def _grain_volumes(self, location: GrainLocation, volumes) -> np.ndarray:
        vol = np.ascontiguousarray(volumes, dtype=np.float64)
        if vol.shape != (location.num_grains,):
            raise ValueError(f"volumes: must have shape ({location.num_grains},) (got {vol.shape})")
        return vol

    def update(self, location: GrainLocation, volumes: np.ndarray, phi) -> PorosityReport:
        """Deposit the grain volumes (n,) in m^3 (2D: m^2) and write the porosity into the P1
        Function ``phi`` (owned and ghost values), redistributing the solid of the nodes below
        the floor (``PorosityParameters.redistribute``) or clipping it. Collective."""
        deposit(location, self._grain_volumes(location, volumes), self.solid)
        params, comm = self.parameters, self.locator.comm
        floor, raw, placed = params.floor, self.solid.x.array, self.placed.x.array
        placed[:] = raw
        count, removed, lowest = _clip_kernel(
            placed, self.nodal_volume, floor, self.num_owned, phi.x.array
        )
        # nodes over their capacity (a clipped node is one: its solid is above (1 - floor) V_n)
        over = _over_kernel(placed, self._lines[0], self.num_owned) if params.redistribute else 0
        sums = np.array([float(count), removed, raw[: self.num_owned].sum(), float(over)])
        if comm.size > 1:  # (on one rank both are the identity)
            lowest = comm.allreduce(lowest, op=MPI.MIN)
            comm.Allreduce(MPI.IN_PLACE, sums, op=MPI.SUM)
        if sums[3] == 0:  # clipping only, or no node over its capacity: phi is final
            report = PorosityReport(
                solid_volume=float(sums[2]),
                clipped_nodes=int(round(sums[0])),
                clipped_volume=float(sums[1]),
                min_porosity=float(lowest),
            )
            return self._account(report)
        full = sums[2] > self._capacity  # (no room for all the grains: clip at once)
        sweeps = 0 if full else self._redistribute()
        count, removed, _ = _clip_kernel(
            placed, self.nodal_volume, floor, self.num_owned, phi.x.array
        )
        relieved, volume = _moved_kernel(raw, placed, self.nodal_volume, floor, self.num_owned)
        moved = np.array([float(count), removed, float(relieved), volume])
        if comm.size > 1:
            comm.Allreduce(MPI.IN_PLACE, moved, op=MPI.SUM)
        report = PorosityReport(
            solid_volume=float(sums[2]),
            clipped_nodes=int(round(moved[0])),
            clipped_volume=float(moved[1]),
            min_porosity=float(lowest),
            redistributed_nodes=int(round(moved[2])),
            redistributed_volume=float(moved[3]),
            sweeps=sweeps,
        )
        return self._account(report, full)

    def _redistribute(self) -> int:
        """Move the solid of the nodes over their capacity (1 - floor) V_n in ``placed`` to
        other nodes, sweep after sweep, until none is over (at most ``max_sweeps``); returns the
        number of sweeps. Collective.

        A sweep (``REDISTRIBUTION_OVER``, ``_TARGET``, ``_ROOM`` set what over, the target and
        room mean):

        1. the owned cells around the nodes without room (``_active_cells_kernel``): nothing
           moves in the others;
        2. each node with room splits it, target_m - S_m, equally among the (cell, over vertex)
           pairs around it (``_count_kernel``; assembled);
        3. levels: a breadth-first search from the nodes with room (level 0) through the nodes
           without, one layer per assembly, until every over node has one (its hops to the
           nearest room) and a count of the (cell, vertex one level lower) pairs around it;
        4. each over node gathers the offers of its neighbours with room (``_offer_kernel``;
           assembled);
        5. each over node takes the fraction min(1, e_n / offer_n) of every offer and passes the
           rest of its excess e_n = S_n - target_n one level down (``_move_kernel``); the moves
           are assembled onto the owners (scatter_reverse add), added to ``placed`` and copied to
           the ghosts (scatter_forward).

        Every move adds to one node what it takes from another: sum_n S_n is kept to round-off.
        No node takes more than its room through the offers, and what they cannot hold only goes
        down the levels, towards room, never back: a layer of over nodes next to nodes with room
        settles in one sweep, a packed region by a front that moves a cell per sweep (22 sweeps
        for the pressed heap of bench/porosity_redistribution.py). The sweep works on the owned
        cells and ghost-complete nodal values, as ``deposit`` does (every cell once over the
        ranks; an owned node's cells are not all local to its rank, as dolfinx ghosts the cells
        across facets only): the same moves on any number of ranks, summed in another order.
        """
        vectors = (self.placed.x, self._count.x, self._offer.x, self._level.x, self._work.x)
        placed, count, offer, level, delta = (v.array for v in vectors)  # (views, kept)
        placed_x, count_x, offer_x, level_x, delta_x = vectors
        dofs, lines, active, mark = self._owned_dofs, self._lines, self._active, self._cell_mark
        comm, num_owned = self.locator.comm, self.num_owned
        add, found = dolfinx.la.InsertMode.add, np.zeros(2)
        for sweep in range(1, self.parameters.max_sweeps + 1):
            count[:] = 0.0
            offer[:] = 0.0
            mark[:] = 0
            num_active = _active_cells_kernel(
                placed, lines, self._node_start, self._node_cells, mark, active
            )
            cells = active[:num_active]
            _count_kernel(dofs, cells, placed, lines, count)
            count_x.scatter_reverse(add)
            unknown = _init_levels_kernel(placed, lines, num_owned, level)
            if comm.size > 1:
                unknown = comm.allreduce(unknown)
            current = 0.0
            while unknown:  # levels, one layer at a time, until every over node has one
                delta[:] = 0.0
                _layer_kernel(dofs, cells, level, current, delta)
                delta_x.scatter_reverse(add)
                _assign_layer_kernel(delta, current, placed, lines, num_owned, level, count, found)
                level_x.scatter_forward()
                if comm.size > 1:
                    comm.Allreduce(MPI.IN_PLACE, found, op=MPI.SUM)
                if found[0] == 0:  # (over nodes with no path to room: they keep their excess)
                    break
                unknown -= int(found[1])
                current += 1.0
            count_x.scatter_forward()
            _offer_kernel(dofs, cells, placed, lines, count, offer)
            offer_x.scatter_reverse(add)
            offer_x.scatter_forward()
            delta[:] = 0.0
            _move_kernel(dofs, cells, placed, lines, count, level, offer, delta)
            delta_x.scatter_reverse(add)
            placed[:num_owned] += delta[:num_owned]
            placed_x.scatter_forward()
            over = _over_kernel(placed, lines[0], num_owned)
            if comm.size > 1:
                over = comm.allreduce(over)
            if over == 0:
                return sweep
        return self.parameters.max_sweeps

    def _account(self, report: PorosityReport, full: bool = False) -> PorosityReport:
        """Count the update in the event totals; warn when it lost solid volume."""
        params = self.parameters
        if report.redistributed_volume > 0.0:
            self.redistribution_events += 1
            self.redistributed_volume_total += report.redistributed_volume
        if report.clipped_nodes:
            self.clip_events += 1
            self.clipped_volume_total += report.clipped_volume
            if self.locator.comm.rank == 0:
                if not params.redistribute:
                    why = "clipped"
                elif full:
                    why = "clipped (no room for the grains' solid in the whole domain)"
                else:
                    why = f"clipped (still over after {report.sweeps} redistribution sweeps)"
                logger.warning(
                    "porosity: %d nodes below the floor %g (lowest %.4g) %s, removing a "
                    "solid volume %.4g (%.3g of the grains'); clipping events so far: %d",
                    report.clipped_nodes, params.floor, report.min_porosity, why,
                    report.clipped_volume,
                    report.clipped_volume / max(report.solid_volume, 1e-300), self.clip_events,
                )  # fmt: skip
        elif report.sweeps and self.locator.comm.rank == 0:
            logger.debug(
                "porosity: %d nodes below the floor %g (lowest %.4g): a solid volume %.4g "
                "moved to their neighbours in %d sweeps",
                report.redistributed_nodes, params.floor, report.min_porosity,
                report.redistributed_volume, report.sweeps,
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
