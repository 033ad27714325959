"""The fluid velocity at a grain without the grain's own disturbance (the undisturbed velocity).

A grain's force enters the fluid spread over the P1 basis of its cell, so the fluid it drags
along is in the velocity sampled at its centre: u_seen = u_undisturbed + u_self. In a closed box
at rest a settling grain then falls at its law's slip relative to a fluid that moves with it:
in 2D with cells of 25 diameters 30 % faster than its drag law's terminal velocity (a box 16
cells wide), in 3D with cells of 5 diameters 11 %. Like the corrections of Balachandar, Liu &
Lakhote (2019, J.
Comput. Phys. 376, 160) and Evrard, Denner & van Wachem (2020, J. Comput. Phys. X 8, 100078)
for Euler-Lagrange point particles, u_self is estimated as the steady disturbance at the centre
of a regularised point force F_f (the force on the fluid) of Gaussian width sigma, in the
grain's frame, with the undisturbed fluid streaming past at the slip w (Oseen) and screened by
the drag K of the other grains and of Hele-Shaw walls (Brinkman):

    u_self = M F_f,   M = I_d(Re_s, Da_s) / (mu sigma^(d - 2)),
    Re_s = rho |w| sigma / mu,   Da_s = K sigma^2 / mu,
    I_d = (2 pi)^-d int exp(-q^2) (1 - (q.e)^2 / q^2) (q^2 + Da_s)
                     / ((q^2 + Da_s)^2 + Re_s^2 (q.e)^2) d^d q,

the component along the slip's direction e (the drag is along it; q = sigma k). The angular
integral is closed-form (``_angular_2d``, ``_angular_3d``), the radial one a quadrature, and
I_d is tabulated once over log10 Re_s in [-4, 4] and log10 Da_s in [-6, 6] (bilinear in the
logarithms; I_d ~ 1 / Re_s and ~ 1 / Da_s beyond the table, constant below it). In 3D without
Re_s and Da_s, I_3 = 1 / (6 pi^(3/2)); in 2D I_2 grows without bound as both vanish (Stokes's
paradox), so there Da_s is kept at or above (sigma / L)^2, L the smallest side of the domain's
box.

sigma = kappa h, h = (d! |cell|)^(1/d) the size of the grain's cell (the side of the squares
or cubes a structured mesh splits into triangles or tetrahedra). kappa measures the width of
the P1 deposit and sampling together with the stabilised solver's response; it is fitted on
the solver (``SELF_DISTURBANCE_WIDTH``; the fit and its range: docs/verification.md, "One grain
in the box's frame").

The drag laws with a voidage function are written in the mean slip of a region holding many
grains, which the mesh gives where many grains share a cell. So the shift is weighted by the
grain's own share s_p = c_p sum_j N_j^2 / V_j over sum_j N_j K_g,j (K_g the grains' drag
coefficient field): 1 for a lone grain, about 1 / (grains per cell) in a bed (without it a
packed bed moves 7.7 % off Ergun).

The grains take u = u_seen + s_p M F_d with F_d the drag each received in the previous step
(the fluid's reaction F_f = -F_d), and the fluid's implicit drag pulls it towards v_p minus the
same shift: explicit, so the drag keeps its coefficient and the exchange stays exact. The lag
is stable while c M < 1 + dt c / m (a grain heavier than its drag's relaxation time feeds the
estimate back on itself); ``undisturbed_shift_kernel`` caps c M at ``STABILITY_MARGIN`` times
that bound.
"""

import math

import numba
import numpy as np

#: kappa = sigma / h by dimension, fitted on the solver (module text)
SELF_DISTURBANCE_WIDTH = {2: 0.25, 3: 0.32}
#: the largest c M kept, as a fraction of the lag's stability bound 1 + dt c / m
STABILITY_MARGIN = 0.8
#: the table's range and spacing in log10 Re_s and log10 Da_s
_LOG_RE = (-4.0, 4.0, 161)
_LOG_DA = (-6.0, 6.0, 121)
#: radial quadrature: q = exp(s), s uniform on this range
_QUADRATURE = (-16.0, 2.5, 500)

_tables: dict[int, np.ndarray] = {}


@numba.njit(cache=True)
def _angular_2d(q, re, da):
    """int_0^(2 pi) sin^2(t) A / (A^2 + B^2 cos^2 t) dt, A = q^2 + Da, B = Re q."""
    a = q * q + da
    b = re * q
    if b < 1e-3 * a:
        return np.pi / a
    r = math.sqrt(a * a + b * b)
    return 2.0 * np.pi / r - (2.0 * np.pi * a / (b * b)) * (1.0 - a / r)


@numba.njit(cache=True)
def _angular_3d(q, re, da):
    """int over the unit sphere of sin^2(t) A / (A^2 + B^2 cos^2 t), A = q^2 + Da, B = Re q."""
    a = q * q + da
    b = re * q
    x = b / a
    if x < 1e-2:
        return 8.0 * np.pi / (3.0 * a) * (1.0 - 0.4 * x * x)
    return (
        2.0 * np.pi * a * ((2.0 / (a * b)) * math.atan(x) * (1.0 + 1.0 / (x * x)) - 2.0 / (b * b))
    )


@numba.njit(cache=True)
def _integral(dim, re, da, s0, s1, n):
    """I_d(Re_s, Da_s) by the trapezoidal rule in s = log q."""
    ds = (s1 - s0) / (n - 1)
    total = 0.0
    for i in range(n):
        q = math.exp(s0 + i * ds)
        if dim == 2:
            f = math.exp(-q * q) * _angular_2d(q, re, da) * q * q
        else:
            f = math.exp(-q * q) * _angular_3d(q, re, da) * q * q * q
        total += f if 0 < i < n - 1 else 0.5 * f
    return total * ds / (2.0 * np.pi) ** dim


@numba.njit(cache=True)
def _table_kernel(dim, log_re, log_da, s0, s1, n, out):
    for i in range(log_re.shape[0]):
        for j in range(log_da.shape[0]):
            out[i, j] = math.log(_integral(dim, 10.0 ** log_re[i], 10.0 ** log_da[j], s0, s1, n))


def mobility_table(dim: int) -> np.ndarray:
    """log I_d on the (log10 Re_s, log10 Da_s) grid (``_LOG_RE`` x ``_LOG_DA``), computed
    once per process (about 0.2 s)."""
    if dim not in _tables:
        log_re = np.linspace(*_LOG_RE)
        log_da = np.linspace(*_LOG_DA)
        out = np.empty((log_re.size, log_da.size))
        _table_kernel(dim, log_re, log_da, *_QUADRATURE, out)
        _tables[dim] = out
    return _tables[dim]


def dimensionless_mobility(dim: int, re: float, da: float) -> float:
    """I_d(Re_s, Da_s) from the table (module text)."""
    table = mobility_table(dim)
    return float(np.exp(_interpolate(table, np.log10(max(re, 1e-300)), np.log10(max(da, 1e-300)))))


@numba.njit(cache=True)
def _interpolate(table, x, y):
    """Bilinear log I at (x, y) = (log10 Re_s, log10 Da_s); beyond the top edges the
    asymptotes I ~ 1 / Re_s, 1 / Da_s (a decade is ln 10 in log I), below the bottom ones the
    edge value."""
    x0, x1, nx = _LOG_RE
    y0, y1, ny = _LOG_DA
    extra = 0.0
    if x > x1:
        extra -= (x - x1) * math.log(10.0)
        x = x1
    if y > y1:
        extra -= (y - y1) * math.log(10.0)
        y = y1
    x = max(x, x0)
    y = max(y, y0)
    fx = (x - x0) / (x1 - x0) * (nx - 1)
    fy = (y - y0) / (y1 - y0) * (ny - 1)
    i = min(int(fx), nx - 2)
    j = min(int(fy), ny - 2)
    tx = fx - i
    ty = fy - j
    value = (
        (1 - tx) * (1 - ty) * table[i, j]
        + tx * (1 - ty) * table[i + 1, j]
        + (1 - tx) * ty * table[i, j + 1]
        + tx * ty * table[i + 1, j + 1]
    )
    return value + extra


def cell_sizes(mesh) -> np.ndarray:
    """h = (d! |cell|)^(1/d) of every local cell (owned and ghost), m."""
    import dolfinx

    tdim = mesh.topology.dim
    index_map = mesh.topology.index_map(tdim)
    cells = np.arange(index_map.size_local + index_map.num_ghosts, dtype=np.int32)
    geometry = mesh.geometry.x[:, :tdim]
    nodes = dolfinx.mesh.entities_to_geometry(mesh, tdim, cells)
    edges = geometry[nodes[:, 1:]] - geometry[nodes[:, :1]]
    return np.abs(np.linalg.det(edges)) ** (1.0 / tdim)  # |det| = d! |cell|


@numba.njit(cache=True)
def undisturbed_shift_kernel(
    table, dim, kappa, box, h_cell, cells, weights, kdofs, K_nodes, grain_sum, nodal_volume,
    coefficient, last_coefficient, mass, dt, rho, mu, slip, drag, out,
):  # fmt: skip
    """out[p] = s_p M_p drag[p] (module text) for every located grain; 0 elsewhere.
    ``K_nodes``: the fluid's whole drag coefficient (the
    screening, less the grain's own share); ``grain_sum``: sum_q c_q N_n(x_q) of the grains'
    ``last_coefficient`` (the own share s_p); ``coefficient``: c_p (the stability bound)."""
    for p in range(cells.shape[0]):
        cell = cells[p]
        for k in range(dim):
            out[p, k] = 0.0
        if cell < 0:
            continue
        sigma = kappa * h_cell[cell]
        own = 0.0
        total = 0.0
        grains = 0.0
        for j in range(kdofs.shape[1]):
            n = kdofs[cell, j]
            w = weights[p, j]
            own += w * (last_coefficient[p] * w / nodal_volume[n])
            total += w * K_nodes[n]
            grains += w * grain_sum[n] / nodal_volume[n]
        share = min(own / grains, 1.0) if grains > own else 1.0
        screening = total - own
        da = max(screening, 0.0) * sigma * sigma / mu[p]
        if dim == 2:
            da = max(da, (sigma / box) ** 2)
        re = rho[p] * slip[p] * sigma / mu[p]
        log_i = _interpolate(table, math.log10(max(re, 1e-300)), math.log10(da))
        M = math.exp(log_i) / (mu[p] * sigma ** (dim - 2))
        bound = STABILITY_MARGIN * (1.0 + dt * coefficient[p] / mass[p])
        if coefficient[p] * M > bound:
            M = bound / coefficient[p]
        for k in range(dim):
            out[p, k] = share * M * drag[p, k]


class SelfDisturbance:
    """The per-grain undisturbed-velocity shift M_p F_d,p of a coupled simulation (module
    text) and what it needs from the previous step.

    Args: mesh: the fluid's mesh; box: the smallest side of the domain's box, m; kappa: sigma
    / h (None: ``SELF_DISTURBANCE_WIDTH``); n: the number of grains.
    """

    def __init__(self, mesh, box: float, kappa: float | None, n: int):
        self.dim = mesh.geometry.dim
        self.kappa = SELF_DISTURBANCE_WIDTH[self.dim] if kappa is None else float(kappa)
        self.box = float(box)
        self.table = mobility_table(self.dim)
        self.cell_size = cell_sizes(mesh)
        self._grain_sum = None
        self.reset(n)

    @classmethod
    def on_mesh(cls, mesh, comm, kappa: float | None, n: int, previous=None) -> "SelfDisturbance":
        """The estimate on ``mesh`` (distributed over ``comm``), its box measured from the
        mesh's vertices; one rebuilt by a remesh keeps what ``previous`` recorded."""
        from mpi4py import MPI

        dim = mesh.geometry.dim
        x = mesh.geometry.x[:, :dim]
        lo, hi = np.empty(dim), np.empty(dim)
        comm.Allreduce(x.min(axis=0, initial=np.inf), lo, op=MPI.MIN)
        comm.Allreduce(x.max(axis=0, initial=-np.inf), hi, op=MPI.MAX)
        new = cls(mesh, float(np.min(hi - lo)), kappa, n)
        if previous is not None and previous.drag.shape[0] == n:
            new.record(**previous.arrays())
        return new

    #: what a step records for the next one (and a checkpoint stores)
    RECORDED = ("drag", "slip", "coefficient", "fluid_coefficient", "concentration")

    def reset(self, n: int) -> None:
        """Forget the previous step (a new set of grains): no shift until a step has been
        made."""
        self.drag = np.zeros((n, self.dim))
        self.slip = np.zeros(n)
        self.coefficient = np.zeros(n)
        self.fluid_coefficient = np.zeros(n)
        self.concentration = np.ones(n)
        self.shift = np.zeros((n, self.dim))

    def keep(self, keep: np.ndarray) -> None:
        """Keep the rows of the grains in the mask ``keep``."""
        for name in (*self.RECORDED, "shift"):
            setattr(self, name, getattr(self, name)[keep])

    def record(self, drag, slip, coefficient, fluid_coefficient, concentration) -> None:
        """The step's drag on each grain F_d (N; 2D N/m), slip |w| (m/s), drag coefficient c_p,
        the coefficient the fluid's implicit drag took (kg/s; 2D kg/(m s)) and the
        concentration a of fluid 1 at the grain."""
        for name, value in zip(
            self.RECORDED, (drag, slip, coefficient, fluid_coefficient, concentration), strict=True
        ):
            setattr(self, name, np.array(value, dtype=np.float64))

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded step, by name (for a checkpoint)."""
        return {name: getattr(self, name) for name in self.RECORDED}

    def update(self, location, K, nodal_volume, parameters, mass, dt, comm):
        """The shift for the coming step, (n, gdim) m/s, the same on every rank (collective;
        ``comm`` None: distributed grains, each rank its own):
        from the recorded step, the fluid's drag coefficient field ``K`` (scalar P1 Function,
        kg/(m^3 s)), the nodal volumes of its nodes, the fluids (``coupling.drag.
        DragParameters``: the mixture's density and viscosity at the grains), the grains'
        masses (kg; 2D kg/m) and the step dt (s)."""
        from mpi4py import MPI

        from coupling.deposit import deposit
        from coupling.drag import mixture_kernel
        from coupling.sample import p1_dofmap

        a, width = self.concentration, parameters.clamp_width
        rho, mu = np.empty_like(a), np.empty_like(a)
        mixture_kernel(a, width, parameters.rho1, parameters.rho2, rho)
        mixture_kernel(a, width, parameters.mu1, parameters.mu2, mu)
        kdofs, _ = p1_dofmap(K, "K")
        if self._grain_sum is None or self._grain_sum.function_space != K.function_space:
            import dolfinx

            self._grain_sum = dolfinx.fem.Function(K.function_space)
        deposit(location, self.fluid_coefficient, self._grain_sum)  # at x^n, from the record
        local = np.empty_like(self.drag)
        undisturbed_shift_kernel(
            self.table, self.dim, self.kappa, self.box, self.cell_size, location.cells,
            location.weights, kdofs, K.x.array, self._grain_sum.x.array, nodal_volume,
            self.coefficient, self.fluid_coefficient, mass, dt, rho, mu, self.slip, self.drag,
            local,
        )  # fmt: skip
        if comm is None:
            self.shift = local
            return self.shift
        self.shift = np.empty_like(local)
        comm.Allreduce(local, self.shift, op=MPI.SUM)
        return self.shift
