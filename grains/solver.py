"""One Moreau–Jean step of the grains: free velocity, candidate contacts, Gauss–Seidel, motion.

The solver keeps grains in cell order internally (``order``) for memory locality and hands
velocities back in the caller's order. Everything is deterministic: the same inputs give the
same bits on every MPI rank.
"""

import logging
import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from grains.config import GrainsConfig
from grains.gauss_seidel import (
    BODY_COLUMNS,
    CONTACT_COLUMNS,
    IMPULSE_COLUMNS,
    gauss_seidel_2d,
    gauss_seidel_3d,
    gauss_seidel_plates_2d,
)
from grains.kernels import finish_step, pack_and_geometry, prepare_step, transfer_impulses
from grains.neighbours import PAIR, cell_sort, facet_cells, find_candidates, make_grid
from grains.state import GrainState
from grains.walls import Walls

log = logging.getLogger("grains")


@dataclass(frozen=True)
class StepStats:
    """What one step did. ``residual`` [m/s]: the largest relative-velocity change of the last full
    sweep (with plate friction, also the grains' velocity changes on the plates), against
    ``tolerance`` [m/s], the step's stopping tolerance (``GrainSolver.step_tolerance``);
    ``iterations``: sweeps; ``solves``: local contact solves done; ``cg_iterations``:
    conjugate-gradient iterations of the normal corrections; ``cap_hit`` is True when the
    iteration stopped at the cap without converging. Times [s] are wall-clock;
    ``cpu_time_detection`` and ``cpu_time_gauss_seidel`` are the same phases in CPU time of the
    calling thread.
    """

    iterations: int
    residual: float
    solves: int
    cap_hit: bool
    contacts: int
    active_contacts: int
    redetected: bool
    time_detection: float
    time_gauss_seidel: float
    time_step: float
    cg_iterations: int = 0
    cpu_time_detection: float = 0.0
    cpu_time_gauss_seidel: float = 0.0
    tolerance: float = 0.0


@dataclass(frozen=True)
class Contacts:
    """Candidate contacts of the last step in the caller's numbering.

    i: grain; j: the other grain or -1; wall: wall index or -1; normal (nc, dim) from i towards
    j (or the wall); gap [m]; pn [N s] normal impulse; pt [N s] tangential impulse on j (2D:
    along (-ny, nx), shape (nc,); 3D: a vector (nc, 3)). Forces are impulses divided by dt.
    """

    i: np.ndarray
    j: np.ndarray
    wall: np.ndarray
    normal: np.ndarray
    gap: np.ndarray
    pn: np.ndarray
    pt: np.ndarray


class GrainSolver:
    """NSCD solver for a ``GrainState`` among ``Walls``, under a uniform ``gravity`` [m/s^2].

    ``step(dt, force, torque, drag_coefficient, fluid_velocity)`` advances the state in place.
    """

    def __init__(
        self, state: GrainState, config: GrainsConfig, walls: Walls | None = None, gravity=None
    ):
        self.state = state
        self.config = config
        self.dim = state.dim
        self.walls = Walls.empty(self.dim) if walls is None else walls
        if self.walls.dim != self.dim:
            raise ValueError(f"walls: must be {self.dim}D like the grains (got {self.walls.dim}D)")
        g = np.zeros(self.dim) if gravity is None else np.asarray(gravity, np.float64)
        if g.shape != (self.dim,):
            raise ValueError(f"gravity: must have shape ({self.dim},) (got {g.shape})")
        self.gravity = g
        nmat = len(config.materials)
        for name, mats in (
            ("state.material", state.material),
            ("walls.material", self.walls.material),
        ):
            if mats.size and (mats.min() < 0 or mats.max() >= nmat):
                raise ValueError(f"{name}: must be in [0, {nmat}) (got {mats.min()}..{mats.max()})")
        self.friction = config.friction_matrix()
        plates = config.plates
        plates.check_for(self.dim, "plates.")
        #: plate impulses [N s] of the last step, (n, 2) in the caller's order (None: no plates)
        self.plate_impulse = np.zeros((state.n, 2)) if plates.active else None
        alert = config.contact.alert_distance
        if alert is None:  # half the smallest radius (no grain left: nothing to detect)
            alert = 0.5 * float(state.r.min()) if state.n else 0.0
        self.alert = float(alert)
        self.tolerance = config.gauss_seidel.tolerance
        self.position_tolerance = config.gauss_seidel.position_tolerance
        self.max_iterations = config.gauss_seidel.max_iterations
        self.relaxation = config.gauss_seidel.relaxation
        self.cap_hits = 0
        self.steps = 0
        n, nw = state.n, self.walls.count
        ncol_w = 1 if self.dim == 2 else 3
        self._v_free = np.empty((n, self.dim))
        self._w_free = np.empty((n, ncol_w))
        self._wm = np.empty(n)
        self._wi = np.empty(n)
        self._xs = np.empty((n, self.dim))
        self._B = np.empty((n + nw, BODY_COLUMNS[self.dim]))
        self._empty2 = np.zeros((0, self.dim))
        self._empty1 = np.zeros(0)
        self.order = np.arange(n, dtype=np.int64)
        self._ci = np.zeros(0, np.int64)
        self._cj = np.zeros(0, np.int64)
        self._kind = np.zeros(0, np.int8)
        self._C = np.zeros((0, CONTACT_COLUMNS[self.dim]))
        self._gap = np.zeros(0)
        self._x_ref = None
        self._walls_ref = None

    # ------------------------------------------------------------------ contacts
    def invalidate(self) -> None:
        """Force a new contact detection at the next step (after moving grains by hand)."""
        self._x_ref = None

    def _keys(self, ci, cj, kind):
        """Contact keys in the caller's numbering: (a, b) with a < b for pairs, and whether
        the stored orientation (i -> j) is the reverse of (a -> b)."""
        n = self.state.n
        gi = self.order[ci]
        gj = np.where(kind == PAIR, self.order[np.minimum(cj, n - 1)], cj)
        swap = (kind == PAIR) & (gj < gi)
        a = np.where(swap, gj, gi)
        b = np.where(swap, gi, gj)
        return a, b, swap

    def _impulse_columns(self):
        return IMPULSE_COLUMNS[self.dim]

    def _canonical_impulses(self, C, swap):
        p = C[:, self._impulse_columns()].copy()
        if self.dim == 3:
            p[swap, 1:] *= -1.0  # tangential impulse on the other body
        return p

    def _detect(self) -> None:
        st = self.state
        old = self._keys(self._ci, self._cj, self._kind) if self._ci.size else None
        old_p = self._canonical_impulses(self._C, old[2]) if old is not None else None
        cell = 2.0 * float(st.r.max()) + self.alert
        lo, inv_h, dims = make_grid(st.x, cell, max_cells=4 * st.n + 64)
        order, start = cell_sort(st.x, lo, inv_h, dims)
        xs = np.ascontiguousarray(st.x[order])
        rs = np.ascontiguousarray(st.r[order])
        fixed_s = np.ascontiguousarray(st.fixed[order])
        reach = float(st.r.max()) + self.alert
        wstart, witems = facet_cells(self.walls.facets, reach, lo, inv_h, dims)
        ci, cj, kind = find_candidates(
            xs,
            rs,
            fixed_s,
            start,
            lo,
            inv_h,
            dims,
            self.alert,
            self.walls.facets,
            self.walls.planes,
            wstart,
            witems,
        )
        self.order = order
        self._rs = rs
        self._ci, self._cj, self._kind = ci, cj, kind
        nc = ci.size
        C = np.zeros((nc, CONTACT_COLUMNS[self.dim]))
        mat_i = st.material[order[ci]]
        n = st.n
        mat_j = np.where(
            kind == PAIR,
            st.material[order[np.minimum(cj, n - 1)]],
            self.walls.material[np.maximum(cj - n, 0)] if self.walls.count else 0,
        )
        C[:, 5 if self.dim == 2 else 6] = self.friction[mat_i, mat_j]
        if old is not None:
            a, b, swap = self._keys(ci, cj, kind)
            new_p = np.zeros((nc, old_p.shape[1]))
            transfer_impulses(n, old[0], old[1], old_p, a, b, new_p)
            if self.dim == 3:
                new_p[swap, 1:] *= -1.0
            C[:, self._impulse_columns()] = new_p
        self._C = C
        self._gap = np.zeros(nc)
        self._x_ref = st.x.copy()
        self._walls_ref = (self.walls.facets.copy(), self.walls.planes[:, 0].copy())

    # ------------------------------------------------------------------ step
    @property
    def work(self) -> SimpleNamespace:
        """The step's work arrays, shared with its numba kernels (for kernel-level tests and
        benchmarks; writing into them changes the next step): ``v_free``, ``w_free`` (free
        velocities), ``wm``, ``wi`` (inverse masses and inertias), ``xs``, ``rs`` (centres and
        radii in contact order), ``B`` (bodies), ``C`` (contact table), ``ci``, ``cj`` (contact
        pairs), ``kind`` (pair kinds), ``gap`` (gaps, m)."""
        names = ("v_free", "w_free", "wm", "wi", "xs", "rs", "B", "C", "ci", "cj", "kind", "gap")
        return SimpleNamespace(**{name: getattr(self, f"_{name}") for name in names})

    def step(
        self, dt: float, force=None, torque=None, drag_coefficient=None, fluid_velocity=None
    ) -> StepStats:
        """Advance the grains by ``dt`` [s] under gravity, per-grain ``force`` [N] (n, dim),
        ``torque`` [N m] ((n,) in 2D, (n, 3) in 3D), and an implicit drag
        ``drag_coefficient`` K [1/s] (n,) towards ``fluid_velocity`` [m/s] (n, dim):
        v_free = (v + dt (g + F/m + K u_f)) / (1 + dt K)."""
        if not dt > 0:
            raise ValueError(f"dt: must be > 0 (got {dt!r})")
        t0 = time.perf_counter()
        st = self.state
        n, dim = st.n, self.dim
        if n == 0:  # every grain has left: only the walls move
            self.walls.advance(dt)
            self.steps += 1
            return StepStats(0, 0.0, 0, False, 0, 0, False, 0.0, 0.0, time.perf_counter() - t0)
        ncol_w = 1 if dim == 2 else 3
        force = self._empty2 if force is None else np.ascontiguousarray(force, np.float64)
        torque = (
            self._empty2[:, :ncol_w]
            if torque is None
            else np.ascontiguousarray(torque, np.float64).reshape(n, ncol_w)
        )
        if drag_coefficient is None:
            drag, u_f = self._empty1, self._empty2
        else:
            drag = np.ascontiguousarray(drag_coefficient, np.float64)
            if fluid_velocity is None:
                u_f = np.zeros((n, dim))
            else:
                u_f = np.ascontiguousarray(fluid_velocity, np.float64)
            if drag.shape != (n,) or u_f.shape != (n, dim):
                raise ValueError(
                    f"drag_coefficient, fluid_velocity: must have shapes ({n},), ({n}, {dim})"
                )
        if force.shape[0] and force.shape != (n, dim):
            raise ValueError(f"force: must have shape ({n}, {dim}) (got {force.shape})")
        omega = st.omega.reshape(n, ncol_w)
        walls = self.walls
        has_ref = self._x_ref is not None
        facets_ref, planes_ref = self._walls_ref if has_ref else (walls.facets, walls.planes[:, 0])
        ok, reach, walls_reach = prepare_step(
            st.v, omega, st.m, st.inertia, st.r, st.fixed, dt, self.gravity, force, torque, drag,
            u_f, self._v_free, self._w_free, self._wm, self._wi, st.x,
            self._x_ref if has_ref else self._empty2, walls.facets, facets_ref,
            walls.planes[:, 0], planes_ref, walls.velocity, has_ref,
        )  # fmt: skip
        if not ok:
            raise ValueError("drag_coefficient: must be >= 0")
        t1, c1 = time.perf_counter(), time.thread_time()
        redetected = not has_ref or 2.0 * reach >= self.alert or reach + walls_reach >= self.alert
        if redetected:
            self._detect()
        t2, c2 = time.perf_counter(), time.thread_time()
        pack_and_geometry(
            self.order, st.x, self._v_free, self._w_free, st.r, self._wm, self._wi,
            walls.velocity, self._xs, self._B, self._rs, self._ci, self._cj, self._kind,
            walls.facets, walls.planes, dt, self._C, self._gap,
        )  # fmt: skip
        t3, c3 = time.perf_counter(), time.thread_time()
        tolerance = self.step_tolerance(dt)
        if self.plate_impulse is not None:
            plate, Q = self._plate_rows()
            iterations, residual, solves, cg_iterations = gauss_seidel_plates_2d(
                self._B, self._C, self._ci, self._cj, tolerance, self.max_iterations,
                self.relaxation, plate, Q,
            )  # fmt: skip
            self.plate_impulse[self.order] = Q[:n]
        else:
            sweep = gauss_seidel_2d if dim == 2 else gauss_seidel_3d
            iterations, residual, solves, cg_iterations = sweep(
                self._B, self._C, self._ci, self._cj, tolerance, self.max_iterations,
                self.relaxation,
            )  # fmt: skip
        t4, c4 = time.perf_counter(), time.thread_time()
        active = finish_step(
            self.order, st.r, self._B, st.v, omega, st.x, st.angle if dim == 2 else self._empty1,
            st.fixed, dt, walls.facets, walls.planes, walls.velocity, self._C, 6 if dim == 2 else 7,
        )  # fmt: skip
        cap_hit = residual >= tolerance
        self.steps += 1
        if cap_hit:
            self.cap_hits += 1
            log.debug(
                "Gauss-Seidel hit its cap (%d sweeps) at grain step %d: residual %.3g m/s, "
                "%.3g times its tolerance (%d cap hits so far)",
                iterations, self.steps, residual, residual / tolerance, self.cap_hits,
            )  # fmt: skip
        t5 = time.perf_counter()
        return StepStats(
            iterations=int(iterations),
            residual=float(residual),
            solves=int(solves),
            cg_iterations=int(cg_iterations),
            cap_hit=bool(cap_hit),
            contacts=int(self._ci.size),
            active_contacts=int(active),
            redetected=bool(redetected),
            time_detection=t2 - t1,
            time_gauss_seidel=t4 - t3,
            time_step=t5 - t0,
            cpu_time_detection=c2 - c1,
            cpu_time_gauss_seidel=c4 - c3,
            tolerance=float(tolerance),
        )

    def _plate_rows(self):
        """Per body row: the plate limit per unit of in-plane normal impulse, mu_p K r / b
        (0 for walls and fixed grains), and the plate impulses of the last step."""
        n, nb = self.state.n, self._B.shape[0]
        plates = self.config.plates
        plate = np.zeros(nb)
        free = ~self.state.fixed[self.order]
        plate[:n] = np.where(free, plates.friction * plates.janssen * self._rs / plates.gap, 0.0)
        Q = np.zeros((nb, 2))
        Q[:n] = np.where(free[:, None], self.plate_impulse[self.order], 0.0)
        return plate, Q

    def plate_forces(self, dt: float) -> np.ndarray:
        """(n, dim) force [N] of the plates on each grain over the last step of ``dt`` s
        (zeros without plate friction)."""
        if self.plate_impulse is None:
            return np.zeros((self.state.n, self.dim))
        return self.plate_impulse / dt

    def step_tolerance(self, dt: float) -> float:
        """The Gauss-Seidel stopping tolerance of a step of ``dt`` s [m/s]: ``tolerance``, or
        ``position_tolerance / dt`` when that is set (GaussSeidelConfig)."""
        if self.position_tolerance is None:
            return self.tolerance
        return self.position_tolerance / dt

    # ------------------------------------------------------------------ outputs
    def contacts(self) -> Contacts:
        """The candidate contacts of the last step, with their impulses."""
        n, dim = self.state.n, self.dim
        ci, cj, kind = self._ci, self._cj, self._kind
        pair = kind == PAIR
        pt = self._C[:, 7] if dim == 2 else self._C[:, 8:11]
        return Contacts(
            i=self.order[ci],
            j=np.where(pair, self.order[np.minimum(cj, n - 1)], -1),
            wall=np.where(pair, -1, cj - n),
            normal=self._C[:, :dim].copy(),
            gap=self._gap.copy(),
            pn=self._C[:, 6 if dim == 2 else 7].copy(),
            pt=pt.copy(),
        )

    def wall_impulses(self) -> np.ndarray:
        """(n_walls, dim) impulse [N s] that the grains gave each wall during the last step
        (divide by dt for the force)."""
        c = self.contacts()
        dim = self.dim
        on_wall = c.wall >= 0
        p = c.pn[on_wall, None] * c.normal[on_wall]
        if dim == 2:
            t = np.c_[-c.normal[on_wall, 1], c.normal[on_wall, 0]]
            p = p + c.pt[on_wall, None] * t
        else:
            p = p + c.pt[on_wall]
        out = np.zeros((self.walls.count, dim))
        np.add.at(out, c.wall[on_wall], p)
        return out

    def checkpoint(self) -> dict[str, np.ndarray]:
        """Arrays that make a restarted run continue bit for bit: the contact list, its
        warm-start impulses, the cell order and the reference positions of the detection;
        with plate friction, the plate impulses (also before any detection)."""
        plates = {} if self.plate_impulse is None else {"plate_impulse": self.plate_impulse.copy()}
        if self._x_ref is None:
            return plates
        return {
            "order": self.order.copy(),
            "contact_i": self._ci.copy(),
            "contact_j": self._cj.copy(),
            "contact_kind": self._kind.copy(),
            "contact_impulse": self._C[:, self._impulse_columns()].copy(),
            "contact_friction": self._C[:, 5 if self.dim == 2 else 6].copy(),
            "x_ref": self._x_ref.copy(),
            "wall_facets_ref": self._walls_ref[0].copy(),
            "wall_planes_ref": self._walls_ref[1].copy(),
        } | plates

    def restore(self, data: dict[str, np.ndarray]) -> None:
        """Load what ``checkpoint`` returned (with the state and walls of the same instant)."""
        if self.plate_impulse is not None and "plate_impulse" in data:
            self.plate_impulse = np.array(data["plate_impulse"], np.float64)
        if "order" not in data:
            self._x_ref = None
            return
        self.order = np.asarray(data["order"], np.int64)
        self._rs = np.ascontiguousarray(self.state.r[self.order])
        self._ci = np.asarray(data["contact_i"], np.int64)
        self._cj = np.asarray(data["contact_j"], np.int64)
        self._kind = np.asarray(data["contact_kind"], np.int8)
        self._C = np.zeros((self._ci.size, CONTACT_COLUMNS[self.dim]))
        self._C[:, self._impulse_columns()] = data["contact_impulse"]
        self._C[:, 5 if self.dim == 2 else 6] = data["contact_friction"]
        self._gap = np.zeros(self._ci.size)
        self._x_ref = np.array(data["x_ref"], np.float64)
        self._walls_ref = (np.array(data["wall_facets_ref"]), np.array(data["wall_planes_ref"]))
