"""The bed's capillary-pressure closure (fluid/bed_capillarity.py): gas under a bed layer held
below the entry pressure and invading above it at the Darcy rate of the excess, a capillary-
gravity equilibrium that is an exact discrete rest state with its closed-form pressure, the laws'
front jumps in closed form, and the closure off leaving the residual bit for bit unchanged."""

import math

import dolfinx
import numpy as np
import pytest
import ufl
from mpi4py import MPI

from fluid import BoundaryCondition, FluidConfig, FluidSolver, Phase, Stabilisation, TimeScheme
from fluid.bed_capillarity import KOZENY_ROOT, BedCapillarity
from fluid.config import BedCapillarity as BedCapillarityConfig
from fluid.forms import residual
from meshes.domain import tag_boundaries

WIDTH, HEIGHT, ROWS = 0.05, 1.0, 50  # m, m, cells along the column
LAYER = (0.3, 0.7)  # m, the bed layer's extent
PHI = 0.4  # the layer's porosity
DRAG = 2e3  # kg m^-3 s^-1, the drag coefficient K everywhere
SIGMA = 0.02  # N/m
ENTRY = BedCapillarityConfig(law="entry", grain_diameter=1e-3, leverett_j=0.5)
BROOKS_COREY = BedCapillarityConfig(
    law="brooks_corey", grain_diameter=1e-3, leverett_j=0.5, pore_size_index=2.0
)


def _column(boundaries, closure, initial, porosity, gravity=(0.0, 0.0), dc_scale=2.0, rows=ROWS):
    mesh = dolfinx.mesh.create_rectangle(MPI.COMM_WORLD, [[0, 0], [WIDTH, HEIGHT]], [2, rows])
    domain = tag_boundaries(mesh, {
        "bottom": lambda x: np.isclose(x[1], 0.0), "top": lambda x: np.isclose(x[1], HEIGHT),
        "sides": lambda x: np.isclose(x[0], 0.0) | np.isclose(x[0], WIDTH),
    })  # fmt: skip
    config = FluidConfig(
        phases=(Phase("liquid", 1000.0, 1e-3), Phase("gas", 100.0, 1e-3)),
        gravity=gravity,
        initial_concentration=initial,
        boundaries={**boundaries, "sides": BoundaryCondition("free_slip")},
        surface_tension=SIGMA,
        resolved_surface_tension=False,
        bed_capillarity=closure,
        time=TimeScheme(scheme="bdf2"),
        stabilisation=Stabilisation(dc_scale=dc_scale),
    )
    fluid = FluidSolver(domain, config, porosity=porosity)
    fluid.drag.x.array[:] = DRAG
    return fluid


def _layer(x):
    low, high = LAYER
    step = 0.5 * (np.tanh((x[1] - low) / 0.01) - np.tanh((x[1] - high) / 0.01))
    return 1.0 - (1.0 - PHI) * step


def _mean_velocity(fluid):
    """The column's mean vertical superficial velocity over the owned nodes, m/s."""
    own = fluid.p.function_space.dofmap.index_map.size_local
    values = fluid.v.x.array.reshape(-1, 2)[:own, 1]
    comm = fluid.comm
    return comm.allreduce(float(values.sum()), MPI.SUM) / comm.allreduce(own, MPI.SUM)


def _front(fluid):
    """The highest node with a < 1/2 (the gas side of the front), m."""
    Q = fluid.a.function_space
    y = Q.tabulate_dof_coordinates()[:, 1]
    gas = fluid.a.x.array < 0.5
    return fluid.comm.allreduce(float(y[gas].max()) if gas.any() else 0.0, MPI.MAX)


def _darcy_resistance(fluid):
    """integral of K / phi^2 dy along the column (Pa s/m): at rest in the front's absence,
    phi grad p = -K v / phi, so a plug of superficial speed v loses that times v."""
    phi = fluid.phi
    form = dolfinx.fem.form(DRAG / phi**2 * ufl.dx(domain=fluid.mesh, degree=6))
    area = fluid.comm.allreduce(dolfinx.fem.assemble_scalar(form), MPI.SUM)
    return area / WIDTH


def layer_invasion(closure, ratio, dc_scale=2.0, rows=ROWS, t_end=10.0, dt=0.05):
    """Gas that has entered the layer's first 4 cells, held at ``ratio`` times the layer's front
    pressure above the outlet (no gravity): (front at the start, m; front at t_end, m; mean
    speeds after each step, m/s; the column's Darcy resistance, Pa s/m)."""
    threshold = BedCapillarity(closure, SIGMA, wetting_first=True).front_pressure(PHI)
    start = LAYER[0] + 4.0 / rows
    initial = f"0.5 * (1 + tanh((y - {start}) / {1.0 / rows}))"
    boundaries = {
        "bottom": BoundaryCondition("outlet", pressure=ratio * threshold, phase="gas"),
        "top": BoundaryCondition("outlet", pressure=0.0),
    }
    fluid = _column(boundaries, closure, initial, _layer, dc_scale=dc_scale, rows=rows)
    front_start = _front(fluid)
    speeds = []
    for _ in range(int(round(t_end / dt))):
        fluid.step(dt)
        speeds.append(_mean_velocity(fluid))
    return front_start, _front(fluid), np.array(speeds), _darcy_resistance(fluid)


@pytest.mark.mpi
def test_gas_under_a_layer_is_held_below_its_entry_pressure_and_invades_above_it():
    """Gas has entered the first cells of the layer; the inlet holds it at a pressure of
    0.95 or 1.05 times the layer's entry pressure p_e(0.4) above the outlet (no gravity).
    Below: the front recedes to the layer's edge and stops. Above: it invades at the Darcy
    speed of the excess, and the threshold fitted from that speed is p_e within 5 %.

    The front here is a few cells wide (``dc_scale`` 0.5); at the default 2, discontinuity
    capturing smears it over the layer's lower edge within seconds, the front no longer holds
    the whole jump, and the held front creeps (docs/verification.md, "Capillarity in the bed").
    """
    threshold = BedCapillarity(ENTRY, SIGMA, wetting_first=True).front_pressure(PHI)
    assert threshold == pytest.approx(0.5 * SIGMA * KOZENY_ROOT / 1e-3 * 0.6 / 0.4, rel=1e-12)
    results = {ratio: layer_invasion(ENTRY, ratio, dc_scale=0.5) for ratio in (0.95, 1.05)}
    resistance = results[1.05][3]
    excess_speed = 0.05 * threshold / resistance  # m/s: the Darcy speed of a 5 % excess
    start_held, end_held, speeds_held, _ = results[0.95]
    assert abs(speeds_held[-1]) < 0.05 * excess_speed  # stopped
    assert speeds_held[:20].mean() < -0.5 * excess_speed  # it first receded, as it should
    assert abs(end_held - start_held) <= 3.0 / ROWS + 1e-9
    start_open, end_open, speeds_open, _ = results[1.05]
    steady = speeds_open[-50:].mean()
    assert steady > 0 and np.ptp(speeds_open[-50:]) < 0.05 * steady  # a steady invasion
    assert end_open - start_open > 0.05
    fitted = 1.05 * threshold - steady * resistance
    assert abs(fitted / threshold - 1) < 0.05


@pytest.mark.mpi
def test_a_capillary_gravity_equilibrium_is_an_exact_rest_state_with_its_closed_form():
    """Liquid under gas in a bed of porosity 0.4, a smooth saturation profile between them,
    gravity, closed walls, Brooks-Corey: at rest, phi grad p = phi rho g - (1 - phi) grad Psi,
    so p(y) = p(0) - integral_0^y rho g - ((1 - phi) / phi) (Psi(a(y)) - Psi(a(0))). The
    discrete state (P1 Psi, P2 hydrostatic part of rho linear in each cell) is exactly that."""
    closure = BedCapillarity(BROOKS_COREY, SIGMA, wetting_first=True)
    initial = "0.5 * (1 - tanh((y - 0.5) / 0.15))"
    walls = {"bottom": BoundaryCondition("free_slip"), "top": BoundaryCondition("free_slip")}
    fluid = _column(walls, BROOKS_COREY, initial, PHI, gravity=(0.0, -9.81))
    for _ in range(5):
        fluid.step(0.05)
    assert fluid.comm.allreduce(float(np.abs(fluid.v.x.array).max()), MPI.MAX) < 1e-9
    Q = fluid.p.function_space
    own = Q.dofmap.index_map.size_local
    y = Q.tabulate_dof_coordinates()[:own, 1]
    a = fluid.a.x.array[:own]
    p = fluid.p.x.array[:own]
    # rho(a) is linear in a (a within [0, 1] here) and a is linear on each cell: the hydrostatic
    # integral is exact with the trapezoid rule on the column's node levels
    gathered = fluid.comm.allgather((y, a, p))
    ys = np.concatenate([g[0] for g in gathered])
    levels, index = np.unique(np.round(ys, 12), return_index=True)
    a_level = np.concatenate([g[1] for g in gathered])[index]
    p_level = np.concatenate([g[2] for g in gathered])[index]
    assert a_level.min() >= 0.0 and a_level.max() <= 1.0
    rho = 100.0 + 900.0 * a_level
    weight = np.concatenate([[0.0], np.cumsum(0.5 * (rho[1:] + rho[:-1]) * np.diff(levels))])
    psi = closure.stress_scale * closure.shape_integral(a_level)
    closed = p_level[0] - 9.81 * weight - (1 - PHI) / PHI * (psi - psi[0])
    capillary_rise = (1 - PHI) / PHI * (psi[-1] - psi[0])  # Pa, the capillary part's range
    assert abs(capillary_rise) > 100.0
    assert np.abs(p_level - closed).max() < 1e-8 * np.abs(p_level).max()


def test_front_jumps_of_the_laws_in_closed_form():
    """integral_0^1 s: 1 (entry); floor^(1 - 1/l) + (1 - floor^(1 - 1/l)) / (1 - 1/l)
    (Brooks-Corey with S_r = 0); van Genuchten's Beta-function value for S_r = 0 and a floor
    small enough to be felt below 1e-6."""
    for config, expected in [
        (ENTRY, 1.0),
        (BROOKS_COREY, 0.1 + 2.0 * (1.0 - 0.1)),
    ]:
        closure = BedCapillarity(config, SIGMA, True)
        assert closure.front_pressure(PHI) == pytest.approx(
            expected * closure.entry_pressure(PHI), rel=1e-9
        )
    # van Genuchten, n = 3 (m = 2/3): integral_0^1 (S^(-1/m) - 1)^(1/n) dS = m B(1 - 2/n, 1 + 1/n)
    n, m = 3.0, 2.0 / 3.0
    genuchten = BedCapillarityConfig(
        law="van_genuchten", grain_diameter=1e-3, leverett_j=0.5, van_genuchten_n=n,
        saturation_floor=1e-12,
    )  # fmt: skip
    closure = BedCapillarity(genuchten, SIGMA, True)
    beta = math.gamma(1 - 2 / n) * math.gamma(1 + 1 / n) / math.gamma(2 - 1 / n)
    assert closure.front_pressure(PHI) == pytest.approx(
        m * beta * closure.entry_pressure(PHI), rel=1e-5
    )
    # wetting second phase: S_w = 1 - a
    second = BedCapillarity(BROOKS_COREY, SIGMA, False)
    assert second.wetting(np.array([0.25])) == pytest.approx([0.75])
    # the entry pressure follows Leverett's sqrt(phi / k) with the contact angle
    tilted = BedCapillarity(
        BedCapillarityConfig(law="entry", grain_diameter=1e-3, leverett_j=0.5, contact_angle=60.0),
        SIGMA, True,
    )  # fmt: skip
    assert tilted.entry_pressure(PHI) == pytest.approx(0.5 * closure.entry_pressure(PHI))


def _residual(config):
    mesh = dolfinx.mesh.create_rectangle(MPI.COMM_WORLD, [[0, 0], [WIDTH, HEIGHT]], [2, 10])
    domain = tag_boundaries(mesh, {"walls": lambda x: np.full(x.shape[1], True)})
    fluid = FluidSolver(domain, config, porosity=_layer)
    fluid.drag.x.array[:] = DRAG
    fluid.set_state(a=lambda x: 0.5 * (1 - np.tanh((x[1] - 0.5) / 0.1)))
    b = dolfinx.fem.assemble_vector(dolfinx.fem.form(residual(fluid.terms)))
    b.scatter_reverse(dolfinx.la.InsertMode.add)
    return set(fluid.terms), b.array.copy()


@pytest.mark.mpi
def test_the_closure_off_leaves_the_residual_bit_for_bit_unchanged():
    base = FluidConfig(
        phases=(Phase("liquid", 1000.0, 1e-3), Phase("gas", 100.0, 1e-3)),
        boundaries={"walls": BoundaryCondition("no_slip")},
    )
    names, reference = _residual(base)
    # sigma with the resolved force off and no closure; a closure's parameters with law none
    for changes in (
        {"surface_tension": SIGMA, "resolved_surface_tension": False},
        {"bed_capillarity": BedCapillarityConfig(grain_diameter=1e-3, leverett_j=0.5)},
    ):
        other_names, other = _residual(FluidConfig(**{**base.__dict__, **changes}))
        assert other_names == names
        assert np.array_equal(other, reference)
    on_names, on = _residual(FluidConfig(**{
        **base.__dict__, "surface_tension": SIGMA, "resolved_surface_tension": False,
        "bed_capillarity": BROOKS_COREY,
    }))  # fmt: skip
    assert on_names == names | {"momentum.capillary_pressure"}
    assert not np.array_equal(on, reference)
    load_names, _ = _residual(FluidConfig(**{
        **base.__dict__, "surface_tension": SIGMA, "bed_capillarity": BROOKS_COREY,
        "grain_pressure_force": "load", "resolved_surface_tension": False,
    }))  # fmt: skip
    assert load_names == names - {"momentum.grain_pressure"}  # the nodal load carries both


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"bed_capillarity": BROOKS_COREY}, "bed_capillarity.law"),  # no sigma
        (
            {
                "surface_tension": SIGMA,
                "phases": (Phase("liquid", 1000.0, 1e-3),),
                "bed_capillarity": BROOKS_COREY,
            },
            "surface_tension",
        ),  # fmt: skip
        (
            {
                "surface_tension": SIGMA,
                "bed_capillarity": BedCapillarityConfig(
                    law="entry", grain_diameter=1e-3, leverett_j=0.5, wetting_phase="oil"
                ),
            },
            "bed_capillarity.wetting_phase",
        ),  # fmt: skip
    ],
)
def test_a_closure_without_what_it_needs_is_refused(changes, field):
    base = {"phases": (Phase("liquid", 1000.0, 1e-3), Phase("gas", 1.0, 1e-5))}
    with pytest.raises(ValueError, match=f"^{field}"):
        FluidConfig(**{**base, **changes})


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"contact_angle": 190.0}, "contact_angle"),
        ({"contact_angle": -1.0}, "contact_angle"),
        ({"law": "entry", "leverett_j": 0.5}, "grain_diameter"),
        ({"law": "entry", "grain_diameter": 1e-3}, "leverett_j"),
        ({"law": "brooks_corey", "grain_diameter": 1e-3, "leverett_j": 0.5}, "pore_size_index"),
        (
            {
                "law": "van_genuchten",
                "grain_diameter": 1e-3,
                "leverett_j": 0.5,
                "van_genuchten_n": 1.0,
            },
            "van_genuchten_n",
        ),  # fmt: skip
        ({"residual_saturation": 1.0}, "residual_saturation"),
        ({"saturation_floor": 0.0}, "saturation_floor"),
        ({"law": "linear"}, "law"),
    ],
)
def test_bad_closure_parameters_are_refused(changes, field):
    with pytest.raises(ValueError, match=f"^{field}"):
        BedCapillarityConfig(**changes)
