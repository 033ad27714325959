"""The pieces of a coupled step, each alone: the momentum exchange's books, the drag response,
the relaxed porosity update and the sub-step rule (the loop that strings them together:
test_coupling_loop.py)."""

from types import SimpleNamespace

import numpy as np
import pytest
from mpi4py import MPI

from coupling.drag import DragParameters
from coupling.ledger import MomentumExchange
from coupling.relaxation import DENSE_RELAXATION_MARGIN, RelaxedPorosity
from coupling.response import GrainResponse, LockedResponse, held_fraction
from coupling.substeps import MAX_GRAIN_SUBSTEPS, FixedSubsteps, SpeedSubsteps


def _settled(exact: bool, held=None, pressure=True, seed=0):
    """One step's settlement of 5 grains with random forces; returns the exchange."""
    rng = np.random.default_rng(seed)
    n, dim, n_sub = 5, 2, 3
    exchange = MomentumExchange(n, dim)
    exchange.debt[:] = rng.normal(size=(n, dim))  # owed from earlier steps
    at = SimpleNamespace(u=rng.normal(size=(n, dim)), found=np.ones(n, dtype=bool))
    held = np.ones(n, dtype=bool) if held is None else held
    K = rng.uniform(1.0, 2.0, n)
    delivered = exchange.debt[held].sum(axis=0)  # as if send() had delivered all of it
    exchange.debt[held] = 0.0
    exchange.settle(
        rng.normal(size=(n, dim)), n_sub, rng.normal(size=(n, dim)), at, two_way=True,
        implicit=True, fluid_coefficient=K, u_s=rng.normal(size=(n, dim)),
        volume=rng.uniform(1.0, 2.0, n), delivered=delivered, held=held,
        drag_taken=rng.normal(size=dim), pressure_taken=rng.normal(size=dim) if pressure else None,
        exact=exact,
    )  # fmt: skip
    return exchange, delivered


@pytest.mark.parametrize("exact", [True, False])
@pytest.mark.parametrize("pressure", [True, False])
def test_the_exchange_books_balance_whatever_the_forces(exact, pressure):
    """Force the fluid received + debts + lost + force the grains received = the debts owed
    before the step (delivered this step): to round-off, for any forces and assembled totals,
    whether the first-order drag difference is kept (exact) or counted as lost."""
    exchange, delivered = _settled(exact, pressure=pressure)
    ledger = exchange.ledger
    books = ledger.fluid + exchange.debt.sum(axis=0) + ledger.lost + ledger.grains
    assert np.allclose(books, delivered, rtol=0, atol=1e-13), books - delivered
    assert (np.abs(ledger.lost).max() > 0) == (not exact)


def test_a_total_no_grain_can_take_is_counted_as_lost():
    exchange = MomentumExchange(3, 2)
    out = np.zeros((3, 2))
    exchange.spread(np.array([1.0, -2.0]), np.ones(3), np.zeros(3, dtype=bool), out)
    assert np.all(out == 0) and np.array_equal(exchange.ledger.lost, [1.0, -2.0])
    exchange.spread(np.array([3.0, 0.0]), np.array([1.0, 2.0, 0.0]), np.ones(3, bool), out)
    assert np.allclose(out[:, 0], [1.0, 2.0, 0.0]) and np.allclose(out[:, 1], 0.0)


def test_removed_grains_take_their_debt_into_the_lost_total():
    exchange = MomentumExchange(3, 2)
    exchange.debt[:] = [[1.0, 0.0], [0.0, 2.0], [3.0, 3.0]]
    exchange.keep(np.array([True, False, True]))
    assert exchange.debt.shape == (2, 2) and np.array_equal(exchange.ledger.lost, [0.0, 2.0])


def test_grain_response_limits():
    """A held grain (h = 1) resists with its whole c_p; a free stiff grain with one sub-step
    with c_p / (1 + dt c_p / m), about m / dt; n >= 8 sub-steps take NumPy's mean of r^j."""
    c, m, dt = np.array([1e6, 2.0]), np.array([1.0, 1.0]), 1e-3
    response = GrainResponse()
    response.reset(2)
    assert np.allclose(response.coefficient(c, dt, m, 1), c, rtol=1e-15)
    response.held[:] = 0.0
    free = response.coefficient(c, dt, m, 1)
    assert np.allclose(free, c / (1 + dt * c / m), rtol=1e-14)
    assert free[0] == pytest.approx(m[0] / dt, rel=2e-3)  # 999.0 against 1000
    n = 10
    r = 1.0 / (1.0 + (dt / n) * c / m)
    S = np.mean(r[:, None] ** np.arange(1, n + 1), axis=1)
    assert np.array_equal(response.coefficient(c, dt, m, n), c * S)
    locked = LockedResponse()
    locked.reset(2)
    assert np.array_equal(locked.coefficient(c, dt, m, 4), c)


def test_held_fraction_is_what_the_contacts_took():
    v0 = np.zeros((4, 2))
    free = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0], [0.0, 0.0]])
    after = np.array([[1.0, 0.0], [0.0, 0.0], [0.5, 0.5], [0.3, 0.0]])  # free, held, half, none
    previous = np.full(4, 0.7)
    assert np.allclose(held_fraction(v0, free, after, previous), [0.0, 1.0, 0.5, 0.7])


def _porosity_update(update, old, target):
    phi = SimpleNamespace(x=SimpleNamespace(array=np.array(old, dtype=np.float64)))

    class Field:  # writes the grains' porosity phi(x^n), as PorosityField.update does
        def update(self, location, volume, function):
            function.x.array[:] = target

    update(Field(), None, None, phi)
    return phi.x.array


def test_relaxed_porosity_caps_omega_where_the_bed_is_dense():
    old, target = [0.2, 0.6, 1.0], [0.6, 0.2, 0.5]
    full = _porosity_update(RelaxedPorosity(), old, target)
    omega = [min(1.0, DENSE_RELAXATION_MARGIN * p / (1 - p)) for p in old[:2]] + [1.0]
    expected = [p + w * (t - p) for p, w, t in zip(old, omega, target, strict=True)]
    assert np.allclose(full, expected, rtol=1e-15)  # 0.28, 0.2, 0.5
    assert np.allclose(_porosity_update(RelaxedPorosity(dense=False), old, target), target)
    half = _porosity_update(RelaxedPorosity(0.5, dense=False), old, target)
    assert np.allclose(half, [0.4, 0.4, 0.75])
    with pytest.raises(ValueError, match="^relaxation: must be in"):
        RelaxedPorosity(0.0)


def _fake_sim(speed: float, alert: float, n: int = 3):
    """Fixed grains moving at ``speed`` (their contact-free speed is exactly it)."""
    v = np.zeros((n, 2))
    v[:, 0] = speed
    state = SimpleNamespace(
        n=n, v=v, m=np.ones(n), r=np.full(n, 1e-4), fixed=np.ones(n, dtype=bool)
    )
    at = SimpleNamespace(u=np.zeros((n, 2)), a=np.ones(n), phi=np.ones(n),
                         grad_p=np.zeros((n, 2)), found=np.ones(n, dtype=bool))  # fmt: skip
    sim = SimpleNamespace(
        state=state, drag_parameters=DragParameters(), grain_volume=np.full(n, 4e-9),
        scene=SimpleNamespace(gravity=(0.0, -9.81)), comm=MPI.COMM_SELF,
        grain_solver=SimpleNamespace(alert=alert), distributed=False,
    )  # fmt: skip
    return sim, at


def test_sub_steps_follow_the_contact_free_speed():
    """n = ceil(dt speed / (0.25 alert)), at least the scene's, at most MAX_GRAIN_SUBSTEPS;
    the rule hands back the coefficients it computed for the first sub-step."""
    dt = 1e-3
    sim, at = _fake_sim(speed=1.9, alert=1e-3)
    n, c = SpeedSubsteps()(sim, dt, 1, at)
    assert n == 8 and c.shape == (3,) and np.all(np.isfinite(c))  # ceil(1e-3 * 1.9 / 2.5e-4)
    assert SpeedSubsteps()(sim, dt, 12, at)[0] == 12
    assert SpeedSubsteps(fraction=0.5)(sim, dt, 1, at)[0] == 4
    fast, at = _fake_sim(speed=2.0, alert=1e-5)
    assert SpeedSubsteps()(fast, dt, 1, at)[0] == MAX_GRAIN_SUBSTEPS
    assert FixedSubsteps()(fast, dt, 3, at) == (3, None)


def test_the_coupling_section_reaches_the_drag_law():
    """``coupling.drag_clamp_width`` and ``coupling.drag_voidage_2d`` are the drag's: the
    coefficient of a 2D grain at porosity 0.4 falls with the 3D-equivalent voidage (0.51, a
    looser bed for the law), and a clamp wider than a = 0.05 bends it below a, towards the
    gas, lowering the coefficient (measured: 0.0097 against 0.0057 kg/(m s) at width 0.2)."""
    from coupling.build import drag_parameters
    from coupling.config import CouplingConfig
    from coupling.drag import drag_coefficients
    from coupling.sample import FluidAtGrains
    from fluid import Phase

    phases = (Phase("water", 1000.0, 1e-3), Phase("air", 1.2, 1.8e-5))

    def coefficient(a, **coupling):
        parameters = drag_parameters(CouplingConfig(**coupling), phases)
        n = 1
        at = FluidAtGrains(
            v=np.zeros((n, 2)), u=np.array([[0.0, 0.01]]), grad_p=np.zeros((n, 2)),
            a=np.array([a]), phi=np.array([0.4]), found=np.ones(n, bool),
        )  # fmt: skip
        return drag_coefficients(parameters, at, diameter=np.array([1e-3]),
                                 velocity=np.zeros((n, 2)))[0]  # fmt: skip

    area, hoomans = coefficient(1.0), coefficient(1.0, drag_voidage_2d="hoomans")
    assert hoomans < area  # the 3D-equivalent of 0.4 is looser than 0.4
    narrow, wide = coefficient(0.05), coefficient(0.05, drag_clamp_width=0.2)
    assert wide < 0.75 * narrow, (wide, narrow)
