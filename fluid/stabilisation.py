"""Stabilisation parameters tau_p = tau_s, tau_c and tau_a (Tezduyar & Osawa 2000), in UFL.

    tau_p = tau_s = [ (2/dt)^2 + (2|u|/h_UGN)^2 + (4 nu / h^2)^2 ]^(-1/2)
    tau_c = h |u| min(h |u| / (6 nu), 1/2)          (a kinematic viscosity, m^2/s)
    tau_a = [ (2/dt)^2 + (2|u|/h_UGN)^2 + (4 beta / h^2)^2 ]^(-1/2)

With ``stabilisation.drag_in_tau`` the drag's rate sigma = K / (rho phi) (1/s; K the implicit
drag coefficient of the grains on the fluid) joins the rates of tau_p = tau_s, as for a reaction
term (Codina 2001): tau_p = [ (2/dt)^2 + (2|u|/h_UGN)^2 + (4 nu / h^2)^2 + sigma^2 ]^(-1/2).
Without it (the paper's tau, the default) tau stays about dt/2 inside a bed where sigma is
larger than 2/dt, and the stabilisation terms, which carry the drag in R_v, then outweigh the
Galerkin terms there.

u = v / phi is the interstitial velocity, h the cell diameter, and 2|u|/h_UGN = sum_a |u.grad N_a|
the inverse advective time across the cell along u (computed from the inverse Jacobian of the
P1 map, so no division by |u|). The parameters are evaluated with the previous step's fields:
they do not enter the Newton linearisation, which keeps the Jacobian cheap and exact.

With ``stabilisation.cellwise`` (default) every lagged parameter is averaged once per attempt
over each cell into a DG0 field (``CellwiseParameters``): the classical per-element tau,
and the residual and Jacobian kernels read one value per cell instead of re-evaluating the
expressions at each quadrature point of each Newton iteration.
"""

import dolfinx
import numpy as np
import ufl

from fluid.jit import JIT_OPTIONS
from fluid.packing import CoefficientPacker


def advective_rate(mesh, u):
    """sum_a |u . grad N_a| over the P1 shape functions of the cell, 1/s."""
    K = ufl.JacobianInverse(mesh)
    dim = mesh.geometry.dim
    rows = [ufl.as_vector([K[i, j] for j in range(dim)]) for i in range(dim)]
    total = sum(ufl.dot(r, u) for r in rows)
    return sum(abs(ufl.dot(r, u)) for r in rows) + abs(total)


def tau_parameters(mesh, *, u, nu, beta, dt, dt_floor: float, drag_rate=None):
    """(tau_ps, tau_c, tau_a) as UFL expressions; ``dt`` is a Constant, s; ``drag_rate``
    (sigma, 1/s, or None) joins the rates of tau_ps."""
    h = ufl.CellDiameter(mesh)
    rate = advective_rate(mesh, u)
    dt_tau = ufl.max_value(dt, dt_floor) if dt_floor > 0 else dt
    rates = (2 / dt_tau) ** 2 + rate**2 + (4 * nu / h**2) ** 2
    if drag_rate is not None:
        rates = rates + drag_rate**2
    tau_ps = rates**-0.5
    speed = ufl.sqrt(ufl.dot(u, u))
    tau_c = h * speed * ufl.min_value(h * speed / (6 * nu), 0.5)
    tau_a = ((2 / dt_tau) ** 2 + rate**2 + (4 * beta / h**2) ** 2) ** -0.5
    return tau_ps, tau_c, tau_a


class CellwiseParameters:
    """Cell averages (DG0) of lagged UFL expressions, refreshed by ``update()``.

    The average over each cell (at the forms' quadrature degree) rather than the centroid
    value: the YZbeta viscosity holds |R|, whose centroid value vanishes wherever the residual
    changes sign inside the cell (measured: the dam-break undershoot doubled with centroids).
    ``fields[name]`` is the UFL view of one parameter (a component of one vector DG0 Function),
    to use in the forms in place of its expression.
    """

    def __init__(self, mesh, expressions: dict[str, ufl.core.expr.Expr], quadrature_degree: int):
        names = list(expressions)
        space = dolfinx.fem.functionspace(mesh, ("DG", 0, (len(names),)))
        self.values = dolfinx.fem.Function(space, name="stabilisation_parameters")
        w = ufl.TestFunction(space)
        dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": quadrature_degree})
        vector = ufl.as_vector([expressions[name] for name in names])
        self._integrals = dolfinx.fem.form(ufl.inner(vector, w) * dx, jit_options=JIT_OPTIONS)
        self._packer = CoefficientPacker(self._integrals)
        ones = ufl.as_vector([1.0] * len(names))
        volumes = dolfinx.fem.assemble_vector(dolfinx.fem.form(ufl.inner(ones, w) * dx)).array
        owned = space.dofmap.index_map.size_local * space.dofmap.index_map_bs
        self._owned = owned
        self._inverse_volume = 1.0 / volumes[:owned]
        self.fields = {name: self.values[i] for i, name in enumerate(names)}
        self.names = names

    @property
    def integrals(self):
        """The form whose assembly gives the cell integrals of the parameters."""
        return self._integrals

    @property
    def packer(self):
        """Its coefficient packer (``fluid.packing.CoefficientPacker``)."""
        return self._packer

    def column(self, name: str) -> np.ndarray:
        """A view of one parameter's cell values (owned and ghost cells)."""
        return self.values.x.array.reshape(-1, len(self.names))[:, self.names.index(name)]

    def hold(self) -> None:
        """Keep the current values through the next ``update()`` (set by the start-up)."""
        self._held = True

    def update(self) -> None:
        """Average the expressions with the current values of their inputs (collective)."""
        if getattr(self, "_held", False):
            self._held = False
            return
        integrals = dolfinx.fem.assemble_vector(self._integrals, coeffs=self._packer.pack()).array
        n = self._owned
        self.values.x.array[:n] = integrals[:n] * self._inverse_volume
        self.values.x.scatter_forward()
