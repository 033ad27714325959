"""The weak forms of equations (1)-(3) of docs/model.md, one named UFL term each.

Unknowns (equal-order P1): v (superficial velocity), p, and a with two fluids; tests w, q, b.
u = v / phi is the interstitial velocity; D/Dt is the backward Euler or BDF2 difference.

Momentum (3), per unit volume, with its strong residual R_v (sources included):

    R_v = rho (Dv/Dt + grad(v) u + v div u) + P grad p + G - f - f_g + K (u - u_s)

with the reduced gravity G = P grad p_h - phi rho g (fluid/hydrostatic.py: p is the pressure
less its hydrostatic part p_h; without the split, G = -phi rho g). P = phi + s_r when the
grains' pressure-gradient force is implicit: its reaction (1 - phi - s_r) grad p is then in the
equations, s_r (``responding_solid``, 0 by default) the solid fraction of grains that follow the
fluid within the step and so hand their pressure force back to it through their drag
(``coupling.response``); P = 1 otherwise.

    momentum.time        (rho Dv/Dt, w)
    momentum.convection  (rho (grad(v) u + v div u), w)    (= (div(rho v v/phi) - v u.grad rho, w))
    momentum.viscous     (2 mu phi sym(grad u), grad w)
    momentum.pressure    -(p, div w)
    momentum.grain_pressure -((1 - phi - s_r) grad p, w)   [grain_pressure_force = "implicit"]
    momentum.gravity     (G, w)
    momentum.body        -(f, w)                                  [a body force is given]
    momentum.drag        (K (u - u_s), w)                         [implicit grain drag]
    momentum.surface_tension -(P sigma kappa grad a, w)              [surface_tension > 0]
    momentum.capillary_pressure ((1 - phi - s_r) grad Psi_h, w)      [bed_capillarity, implicit]
    momentum.outlet      <(p_out - p_h) n, w> on outlets
    momentum.backflow    -<rho (u.n)_- u, w> on outlets            [stabilisation.backflow]
    momentum.supg        sum_e tau_s (R_v, grad(w) u)_e           [stabilisation.supg]
    momentum.lsic        sum_e rho tau_c (R_m, div w)_e           [stabilisation.lsic]

The surface tension (two fluids, fluid/capillarity.py) is the continuum surface force
sigma kappa grad a, kappa the interface's curvature from the previous step's a; it takes the
pressure's share P of the fluid, so that sigma kappa a with kappa constant is balanced exactly by
a P1 pressure; R_v then also holds -P sigma kappa grad a.

The bed's capillary-pressure closure (fluid/bed_capillarity.py) adds -grad Psi_h (= -X grad S_w,
Psi_h a P1 field of the previous step's a) to the pore-pressure gradient the grains feel; with the
implicit grain pressure force its reaction enters here like the pressure's, with the same solid
share (and in R_v); with ``"load"`` it reaches the fluid through the grains' nodal load.

The viscous part of R_v is left out: it vanishes for P1 with uniform phi and mu.
The nodal grain load f_n (a dual vector, N) is subtracted from the assembled momentum rows in
fluid/solver.py (the Galerkin part stays exactly conservative); R_v gets its lumped projection
f_g = f_n / V_n (N/m^3, ``stabilisation.load_in_residual``), so that a state in which the
grains' force balances the fluid's is a zero of R_v and PSPG adds no mass flux there.

Mass (2), in conservative (integrated) form so that q = 1 gives the exact volume balance,
with strong residual R_m = Dphi/Dt + div v - s_m:

    mass.time            (Dphi/Dt, q)
    mass.flux            -(v, grad q) + <v.n, q>
    mass.source          -(s_m, q)                                [a mass source is given]
    mass.pspg            sum_e (tau_p / rho) (R_v, grad q)_e      [stabilisation.pspg]
    mass.coupling        sum_e tau_a (R_m, u.grad q)_e            [two fluids, consistent]

Concentration (1), conservative, strong residual R_a = D(a phi)/Dt + div(a v) - s_a:

    concentration.time      (D(a phi)/Dt, b)
    concentration.flux      -(a J, grad b),  J = v - (tau_p/rho) R_v  (v without consistency)
    concentration.boundary  <a (v.n)_+ + a_in (v.n)_-, b> on inlets, outlets, velocity BCs
    concentration.diffusion (beta grad a, grad b)
    concentration.source    -(s_a, b)
    concentration.boundary_diffusion -<q_a.n, b>   [a diffusive boundary flux q_a is given;
                                                  otherwise beta grad a.n = 0 on the boundary]
    concentration.supg      sum_e tau_a (R_a, u.grad b)_e        [stabilisation.concentration_supg]
    concentration.dc        sum_e nu_dc (grad a, grad b)_e        [discontinuity_capturing]

Consistency (docs/model.md, section 3): with a = 1 (and a_in = 1, s_a = s_m) every concentration
term equals the mass term of the same name, so a = 1 solves the discrete concentration equation
exactly. b = 1 makes every stabilisation term vanish, so the integral of a phi changes only by
the boundary fluxes.
"""

from dataclasses import dataclass, field

import ufl

from fluid.config import FluidConfig
from fluid.stabilisation import CellwiseParameters, tau_parameters


@dataclass
class FormInputs:
    """UFL objects the forms are built from (Functions and Constants owned by the solver)."""

    config: FluidConfig
    mesh: object
    mixture: object  # fluid.mixture.MixtureLaw
    U: object  # current iterate (v, p[, a]) in the mixed space
    U_n: object  # previous step
    U_nm1: object  # two steps back (BDF2)
    phi: object
    phi_n: object
    phi_nm1: object
    dt: object  # Constant, s
    bdf: tuple  # Constants (c0, c1, c2): Dy/Dt = (c0 y + c1 y_n + c2 y_nm1) / dt
    gravity: object  # Constant vector, m/s^2
    drag: object  # K, kg m^-3 s^-1 (P1)
    grain_velocity: object  # u_s, m/s (P1 vector)
    #: s_r, the solid fraction whose pressure force returns to the fluid within the step (P1)
    responding_solid: object | None = None
    load_density: object | None = None  # f_g, the grain load's lumped projection, N/m^3
    body_force: object | None = None  # f, N/m^3 (UFL vector)
    mass_source: object | None = None  # s_m, 1/s
    concentration_source: object | None = None  # s_a, 1/s
    concentration_flux: object | None = None  # beta grad a prescribed on the boundary, m/s
    hydrostatic: object | None = None  # p_h, Pa (P2), split off the pressure
    open_boundaries: list = field(default_factory=list)  # (ds, a_in)
    outlets: list = field(default_factory=list)  # (ds, pressure Constant)
    source_degree: int = 4
    curvature: object | None = None  # kappa, 1/m (P1), with surface tension
    surface_tension: object | None = None  # sigma, N/m (Constant), with surface tension
    bed_capillarity: object | None = None  # fluid.bed_capillarity.BedCapillarity, or None
    #: set by build_terms with ``stabilisation.cellwise``: the DG0 parameters, whose
    #: ``update()`` the solver calls before each attempt (after setting dt and the states)
    cellwise: CellwiseParameters | None = None


def split(config: FluidConfig, U):
    """(v, p, a) of the state (a Function or TestFunction on the blocked space whose node
    values are (v_1..v_d, p[, a])); a is None with one fluid."""
    gdim = U.ufl_shape[0] - (2 if config.two_fluids else 1)
    v = ufl.as_vector([U[i] for i in range(gdim)])
    return v, U[gdim], (U[gdim + 1] if config.two_fluids else None)


def build_terms(f: FormInputs) -> dict[str, ufl.Form]:
    """All active terms of the residual, by name; their sum is the monolithic residual."""
    cfg, stab, mesh = f.config, f.config.stabilisation, f.mesh
    W = f.U.function_space
    w, q, b = split(cfg, ufl.TestFunction(W))
    v, p, a = split(cfg, f.U)
    v_n, _, a_n = split(cfg, f.U_n)
    v_nm1, _, a_nm1 = split(cfg, f.U_nm1)
    phi, phi_n, phi_nm1 = f.phi, f.phi_n, f.phi_nm1
    c0, c1, c2 = f.bdf

    def ddt(y, y_n, y_nm1):
        return (c0 * y + c1 * y_n + c2 * y_nm1) / f.dt

    deg = cfg.quadrature_degree
    dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": deg})
    dx_src = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": f.source_degree})
    ds_all = ufl.Measure("ds", domain=mesh, metadata={"quadrature_degree": deg})
    n = ufl.FacetNormal(mesh)

    rho, mu = f.mixture(a)
    rho_n, mu_n = f.mixture(a_n)
    u = v / phi
    u_prev = v_n / phi_n
    tau_ps, tau_c, tau_a = tau_parameters(
        mesh,
        u=u_prev,
        nu=mu_n / rho_n,
        beta=f.mixture.beta,
        dt=f.dt,
        dt_floor=stab.tau_dt_floor,
        drag_rate=f.drag / (rho_n * phi_n) if stab.drag_in_tau else None,
    )
    lagged = {"tau_ps": tau_ps, "tau_c": tau_c}
    if a is not None:
        lagged["tau_a"] = tau_a
        if stab.discontinuity_capturing:
            lagged["nu_dc"] = _yz_beta_viscosity(f, mesh, a_n, a_nm1, v_n, phi_n, phi_nm1)
    if stab.cellwise:
        f.cellwise = CellwiseParameters(mesh, lagged, deg)
        f.cellwise.update()
        lagged = f.cellwise.fields
    tau_ps, tau_c = lagged["tau_ps"], lagged["tau_c"]
    tau_a = lagged.get("tau_a")
    g = f.gravity
    zero = ufl.as_ufl(0.0)
    s_m = f.mass_source if f.mass_source is not None else zero
    s_a = f.concentration_source if f.concentration_source is not None else zero
    body = f.body_force

    implicit_grain_pressure = cfg.grain_pressure_force == "implicit"
    s_r = f.responding_solid if implicit_grain_pressure else None
    # the solid share that keeps its pressure force (and the closure's), whose reaction the
    # fluid takes in its equations
    held_solid = (1 - phi if s_r is None else 1 - phi - s_r) if implicit_grain_pressure else None

    def pressure_force(pressure):
        if not implicit_grain_pressure:
            return ufl.grad(pressure)
        return (phi if s_r is None else phi + s_r) * ufl.grad(pressure)

    p_h = f.hydrostatic
    reduced_gravity = -phi * rho * g if p_h is None else pressure_force(p_h) - phi * rho * g
    inertia = rho * (ddt(v, v_n, v_nm1) + ufl.dot(ufl.grad(v), u) + v * ufl.div(u))
    R_v = inertia + pressure_force(p) + reduced_gravity + f.drag * (u - f.grain_velocity)
    if body is not None:
        R_v = R_v - body
    if f.load_density is not None:
        R_v = R_v - f.load_density
    capillary = None
    if f.curvature is not None and a is not None:
        share = (phi if s_r is None else phi + s_r) if implicit_grain_pressure else 1
        capillary = share * f.surface_tension * f.curvature * ufl.grad(a)
        R_v = R_v - capillary
    capillary_pressure = None
    if f.bed_capillarity is not None and a is not None and implicit_grain_pressure:
        capillary_pressure = held_solid * f.bed_capillarity.solid_gradient()
        R_v = R_v - capillary_pressure
    R_m = ddt(phi, phi_n, phi_nm1) + ufl.div(v) - s_m

    terms: dict[str, ufl.Form] = {}
    terms["momentum.time"] = ufl.inner(rho * ddt(v, v_n, v_nm1), w) * dx
    terms["momentum.convection"] = (
        ufl.inner(rho * (ufl.dot(ufl.grad(v), u) + v * ufl.div(u)), w) * dx
    )
    terms["momentum.viscous"] = ufl.inner(2 * mu * phi * ufl.sym(ufl.grad(u)), ufl.grad(w)) * dx
    terms["momentum.pressure"] = -p * ufl.div(w) * dx
    if implicit_grain_pressure:
        terms["momentum.grain_pressure"] = -ufl.inner(held_solid * ufl.grad(p), w) * dx
    terms["momentum.gravity"] = ufl.inner(reduced_gravity, w) * dx
    if body is not None:
        terms["momentum.body"] = -ufl.inner(body, w) * dx_src
    terms["momentum.drag"] = f.drag * ufl.inner(u - f.grain_velocity, w) * dx
    if capillary is not None:
        terms["momentum.surface_tension"] = -ufl.inner(capillary, w) * dx
    if capillary_pressure is not None:
        terms["momentum.capillary_pressure"] = -ufl.inner(capillary_pressure, w) * dx
    for ds_out, pressure in f.outlets:
        terms.setdefault("momentum.outlet", 0)
        p_out = pressure if p_h is None else pressure - p_h
        terms["momentum.outlet"] += p_out * ufl.inner(n, w) * ds_out
        if stab.backflow:
            un_minus = 0.5 * (ufl.dot(u, n) - abs(ufl.dot(u, n)))
            terms.setdefault("momentum.backflow", 0)
            terms["momentum.backflow"] += -rho * un_minus * ufl.inner(u, w) * ds_out
    if stab.supg:
        terms["momentum.supg"] = tau_ps * ufl.inner(R_v, ufl.dot(ufl.grad(w), u)) * dx
    if stab.lsic:
        terms["momentum.lsic"] = rho * tau_c * R_m * ufl.div(w) * dx

    terms["mass.time"] = ddt(phi, phi_n, phi_nm1) * q * dx
    terms["mass.flux"] = -ufl.inner(v, ufl.grad(q)) * dx + ufl.dot(v, n) * q * ds_all
    if f.mass_source is not None:
        terms["mass.source"] = -s_m * q * dx_src
    if stab.pspg:
        terms["mass.pspg"] = (tau_ps / rho) * ufl.inner(R_v, ufl.grad(q)) * dx

    if a is None:
        return terms

    consistent = stab.consistent_coupling
    if consistent and stab.concentration_supg:
        terms["mass.coupling"] = tau_a * R_m * ufl.inner(u, ufl.grad(q)) * dx
    J = v - (tau_ps / rho) * R_v if (consistent and stab.pspg) else v
    aphi, aphi_n, aphi_nm1 = a * phi, a_n * phi_n, a_nm1 * phi_nm1
    R_a = ddt(aphi, aphi_n, aphi_nm1) + ufl.div(a * v) - s_a
    terms["concentration.time"] = ddt(aphi, aphi_n, aphi_nm1) * b * dx
    terms["concentration.flux"] = -a * ufl.inner(J, ufl.grad(b)) * dx
    for ds_open, a_in in f.open_boundaries:
        vn = ufl.dot(v, n)
        flux = a * 0.5 * (vn + abs(vn)) + a_in * 0.5 * (vn - abs(vn))
        terms.setdefault("concentration.boundary", 0)
        terms["concentration.boundary"] += flux * b * ds_open
    if cfg.beta > 0:
        terms["concentration.diffusion"] = f.mixture.beta * ufl.inner(ufl.grad(a), ufl.grad(b)) * dx
    if f.concentration_source is not None:
        terms["concentration.source"] = -s_a * b * dx_src
    if f.concentration_flux is not None:
        ds_src = ufl.Measure("ds", domain=mesh, metadata={"quadrature_degree": f.source_degree})
        terms["concentration.boundary_diffusion"] = -ufl.dot(f.concentration_flux, n) * b * ds_src
    if stab.concentration_supg:
        terms["concentration.supg"] = tau_a * R_a * ufl.inner(u, ufl.grad(b)) * dx
    if stab.discontinuity_capturing:
        terms["concentration.dc"] = (
            stab.dc_scale * lagged["nu_dc"] * ufl.inner(ufl.grad(a), ufl.grad(b)) * dx
        )
    return terms


def _yz_beta_viscosity(f: FormInputs, mesh, a_n, a_nm1, v_n, phi_n, phi_nm1):
    """YZbeta (Tezduyar 2003) with Y = 1, averaged over beta = 1 and beta = 2, m^2/s; lagged
    (from the previous step's residual) so that Newton stays quadratic."""
    h = ufl.CellDiameter(mesh)
    s_a = f.concentration_source if f.concentration_source is not None else ufl.as_ufl(0.0)
    grad_n = ufl.grad(a_n)
    grad_norm = ufl.sqrt(ufl.inner(grad_n, grad_n) + 1e-12 / h**2)
    residual_n = abs((a_n * phi_n - a_nm1 * phi_nm1) / f.dt + ufl.div(a_n * v_n) - s_a) / phi_n
    nu_dc = 0.5 * (residual_n * h / (2 * grad_norm) + residual_n * (h / 2) ** 2)
    # a sharpness sensor: on for fronts (a jumps by more than ~0.1 across a cell), off as a
    # smooth field is resolved (it vanishes like h^2), so that convergence rates survive
    jump2 = ufl.inner(grad_n, grad_n) * h**2
    return nu_dc * jump2 / (jump2 + 0.01)


def residual(terms: dict[str, ufl.Form]) -> ufl.Form:
    """The monolithic residual: the sum of the terms."""
    return sum(terms.values())
