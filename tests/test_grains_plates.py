"""Friction of the grains on the plates of a Hele-Shaw cell (``grains.PlatesConfig``).

A grain's plate friction is at most 2 mu_p N, with N = K (r / 2 b) sum_c f_n (Janssen's
redirection of its in-plane load onto the plates): in a single-file column of disks of radius r
whose contact forces are F above and F' below, a (F + F') with a = mu_p K r / b. So the
sliding column's contact force obeys F' (1 + a) = F (1 - a) + m g from the top down, and in the
continuum limit Janssen's saturation F(z) = F_inf (1 - exp(-z / lambda)) with F_inf = m g / 2a
and lambda = b / (mu_p K).
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from grains import (
    ContactConfig,
    GaussSeidelConfig,
    GrainsConfig,
    GrainSolver,
    GrainState,
    PlatesConfig,
    Walls,
)

BENCH = Path(__file__).resolve().parents[1] / "bench"
R = 5e-4  # m
DENSITY = 1050.0  # kg/m^3
DT = 1e-4  # s
G = 9.81  # m/s^2


def column(n, plates, velocity=0.0):
    """n disks stacked on the floor between side walls one diameter apart; the grains and the
    floor moving at ``velocity`` [m/s] (vertical); contacts solved to 1e-10 m/s (an exactness
    test: at the default 1e-6 m/s the top of a 40-grain column lags the floor by 1 %)."""
    x = np.c_[np.full(n, R), R + 2 * R * np.arange(n)]
    state = GrainState.from_radii(x, R, DENSITY)
    state.v[:, 1] = velocity
    walls = Walls.box([0.0, 0.0], [2 * R, 1.0])
    floor = int(np.flatnonzero(walls.tag == 2)[0])
    walls.velocity[floor] = [0.0, velocity]
    config = GrainsConfig(
        contact=ContactConfig(friction=0.3),
        gauss_seidel=GaussSeidelConfig(tolerance=1e-10, max_iterations=100_000),
        plates=plates,
    )
    return state, GrainSolver(state, config, walls, gravity=np.array([0.0, -G]))


def forces_from_the_top(state, solver):
    """The normal force [N] of each grain-grain contact of a column, from the top down."""
    c = solver.contacts()
    pair = c.j >= 0
    lower = np.minimum(state.x[c.i[pair], 1], state.x[c.j[pair], 1])
    return (c.pn[pair] / DT)[np.argsort(-lower)]


def test_a_sliding_column_follows_janssen():
    mu_p, K, b = 0.3, 0.5, 2 * R
    state, solver = column(40, PlatesConfig(friction=mu_p, janssen=K, gap=b), velocity=-1e-3)
    for _ in range(3):
        stats = solver.step(DT)
        assert not stats.cap_hit
    assert np.allclose(state.v[:, 1], -1e-3, atol=2e-6)  # slides with the floor
    weight = state.m[0] * G
    F = forces_from_the_top(state, solver)
    a = mu_p * K * R / b
    above = np.r_[0.0, F[:-1]]
    assert np.allclose(F * (1 + a), above * (1 - a) + weight, rtol=1e-5)  # the discrete balance
    z = 2 * R * np.arange(1, F.size + 1)
    janssen = weight / (2 * a) * (1 - np.exp(-z / (b / (mu_p * K))))
    assert np.max(np.abs(F / janssen - 1)) < 0.05  # measured: 0.17 %
    assert F[-1] / (weight / (2 * a)) > 0.99  # saturated: the plates carry the rest
    plates = solver.plate_forces(DT)
    assert np.all(plates[:, 1] > 0) and np.allclose(plates[:, 0], 0.0, atol=1e-12 * weight)
    floor = -solver.wall_impulses()[:, 1].sum() / DT
    assert floor + plates[:, 1].sum() == pytest.approx(40 * weight, rel=1e-5)


def base_threshold(n, a, weight):
    """The upward force on the bottom grain of an n-grain column that just slides it up
    against the plates (friction down): F_k (1 - a) = F_{k+1} (1 + a) + m g from F_n = 0."""
    F = 0.0
    for _ in range(n - 1):
        F = (F * (1 + a) + weight) / (1 - a)
    return F * (1 + a) + weight


@pytest.mark.parametrize("factor, moves", [(0.95, False), (1.05, True)])
def test_a_column_pushed_from_below_moves_past_the_plates_threshold(factor, moves):
    mu_p, K, b, n = 0.3, 1.0, 2 * R, 10
    state, solver = column(n, PlatesConfig(friction=mu_p, janssen=K, gap=b))
    weight = state.m[0] * G
    threshold = base_threshold(n, mu_p * K * R / b, weight)
    assert threshold > 2 * n * weight  # the plates more than double what lifts the column
    push = np.zeros((n, 2))
    push[0, 1] = factor * threshold
    y0 = state.x[:, 1].copy()
    for _ in range(20):
        stats = solver.step(DT, force=push)
        assert not stats.cap_hit
    rise = state.x[:, 1] - y0
    if moves:
        assert np.all(state.v[:, 1] > 0) and np.all(rise > 1e-8)
    else:
        assert np.abs(state.v).max() < 1e-9 and np.abs(rise).max() < 1e-12


@pytest.mark.parametrize("factor, moves", [(0.95, False), (1.05, True)])
def test_a_uniform_lift_frees_the_bed_at_its_weight_whatever_the_plates(factor, moves):
    """A uniform upward force unloads the contacts, so the plates hold nothing: the bed
    lifts at its weight, as without them."""
    rows, across = 6, 6
    x = np.array([[R * (1 + 2 * i + (k % 2)), R * (1 + k * np.sqrt(3.0))]
                  for k in range(rows) for i in range(across - k % 2)])  # fmt: skip
    state = GrainState.from_radii(x, R, DENSITY)
    config = GrainsConfig(plates=PlatesConfig(friction=0.5, janssen=1.0, gap=2 * R))
    solver = GrainSolver(state, config, Walls.box([0, 0], [2 * R * across, 1.0]), [0.0, -G])
    lift = np.zeros_like(x)
    lift[:, 1] = factor * state.m * G
    for _ in range(20):
        assert not solver.step(DT, force=lift).cap_hit
    if moves:
        assert np.allclose(state.v[:, 1], 20 * DT * 0.05 * G, rtol=1e-6)
    else:
        assert np.abs(state.v).max() < 1e-9


def test_a_tall_bed_between_plates_rests_and_its_contacts_converge():
    """200 layers of seated disks (the paper's bed height): the plates carry the weight the
    floor does not, and every step meets the contact tolerance."""
    sys.path.insert(0, str(BENCH))
    from contacts_tall_beds import DENSITY as rho
    from contacts_tall_beds import RADIUS, sequential_bed

    radii, x, lo, hi, _ = sequential_bed(20, 200)
    state = GrainState.from_radii(x, radii, rho)
    config = GrainsConfig(
        contact=ContactConfig(friction=0.3, alert_distance=0.5 * RADIUS),
        plates=PlatesConfig(friction=0.3, janssen=1.0, gap=2.4 * RADIUS),
    )
    solver = GrainSolver(state, config, Walls.box(lo, hi), gravity=np.array([0.0, -G]))
    for _ in range(10):
        assert not solver.step(DT).cap_hit
    plates = solver.plate_forces(DT)[:, 1].sum()
    held = -solver.wall_impulses()[:, 1].sum() / DT + plates
    weight = state.m.sum() * G
    assert held == pytest.approx(weight, rel=0.01)
    assert plates > 0.9 * weight  # a Janssen length of 2.4 r: the plates carry nearly all
    assert np.abs(state.v).max() < 1e-8


def test_plate_impulses_restart_bit_for_bit():
    state, solver = column(12, PlatesConfig(friction=0.3, janssen=0.5, gap=2 * R), -1e-3)
    for _ in range(5):
        solver.step(DT)
    saved_state, saved_walls, saved = state.copy(), solver.walls.copy(), solver.checkpoint()
    assert np.any(saved["plate_impulse"] != 0)
    for _ in range(5):
        solver.step(DT)
    again = GrainSolver(saved_state, solver.config, saved_walls, gravity=solver.gravity)
    again.restore(saved)
    for _ in range(5):
        again.step(DT)
    assert np.array_equal(again.state.x, state.x) and np.array_equal(again.state.v, state.v)
    assert np.array_equal(again.plate_impulse, solver.plate_impulse)


def test_plate_impulses_are_in_a_checkpoint_before_any_detection():
    state, solver = column(3, PlatesConfig(friction=0.3, gap=2 * R))
    solver.plate_impulse[:] = [[1e-9, 2e-9]]
    saved = solver.checkpoint()  # no contact list yet: only the plate impulses
    assert set(saved) == {"plate_impulse"}
    again = GrainSolver(state.copy(), solver.config, solver.walls.copy(), gravity=solver.gravity)
    again.restore(saved)
    assert np.array_equal(again.plate_impulse, solver.plate_impulse)


def test_a_bed_file_key_holds_the_plates_only_when_they_rub():
    from grains.bed_file import bed_settings

    def key(plates):
        return bed_settings(GrainsConfig(plates=plates), [0, 0], [1, 1], [0, -G])

    assert key(PlatesConfig(janssen=0.5, gap=1e-3)) == key(PlatesConfig())
    assert key(PlatesConfig(friction=0.3, gap=1e-3)) != key(PlatesConfig())


@pytest.mark.parametrize(
    "settings, field",
    [
        ({"friction": -0.1, "gap": 1e-3}, "friction"),
        ({"friction": 0.3, "janssen": 0.0, "gap": 1e-3}, "janssen"),
        ({"friction": 0.3, "janssen": -1.0, "gap": 1e-3}, "janssen"),
        ({"friction": 0.3, "gap": 0.0}, "gap"),
        ({"friction": float("inf"), "gap": 1e-3}, "friction"),
        ({"friction": 0.3, "janssen": float("nan"), "gap": 1e-3}, "janssen"),
    ],
)
def test_bad_plates_are_refused(settings, field):
    with pytest.raises(ValueError, match=f"^{field}: must be"):
        PlatesConfig(**settings)


def test_plates_need_disks_and_a_gap():
    plates = GrainsConfig(plates=PlatesConfig(friction=0.3))
    disks = GrainState.from_radii(np.array([[0.0, 0.0]]), R, DENSITY)
    with pytest.raises(ValueError, match="^plates.gap: must be > 0 m"):
        GrainSolver(disks, plates)
    spheres = GrainState.from_radii(np.zeros((1, 3)), R, DENSITY)
    gapped = GrainsConfig(plates=PlatesConfig(friction=0.3, gap=1e-3))
    with pytest.raises(ValueError, match="^plates.friction: must be 0 for spheres"):
        GrainSolver(spheres, gapped)
