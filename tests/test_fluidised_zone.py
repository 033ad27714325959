"""The fluidised zone of ``coupling.diagnostics.GrainDisplacement``: the squares where most
grains are fluidised over the second half of a run, and the parabola of their outline."""

from types import SimpleNamespace

import numpy as np
import pytest

from coupling.diagnostics import GrainDisplacement

D = 1e-3  # grain diameter, m


def _sim(x, v, t, t_end=1.0):
    mesh = SimpleNamespace(lower=(0.0, 0.0), upper=(0.06, 0.1))
    scene = SimpleNamespace(mesh=mesh, time=SimpleNamespace(t_end=t_end))
    state = SimpleNamespace(x=x, v=v, r=np.full(len(x), 0.5 * D), n=len(x))
    return SimpleNamespace(scene=scene, state=state, t=t, distributed=False)


def _bed():
    """A square lattice of grains one diameter apart, 40 mm high across the 60 mm cell."""
    gx, gy = np.meshgrid(np.arange(0.5, 60) * D, np.arange(0.5, 40) * D, indexing="ij")
    return np.c_[gx.ravel(), gy.ravel()]


def test_a_parabolic_fluidised_zone_is_found_with_its_parabola():
    """Grains moving inside h^2 = 2 kappa (y - y0) (kappa = 4 mm, y0 = 2 mm, about x = 30
    mm), at rest elsewhere: the zone's parabola has kappa and y0 within a square's size
    (2 mm) and R^2 above 0.97, after a start-up of 10 steps in 100 when every grain moves."""
    x = _bed()
    kappa, y0 = 4e-3, 2e-3
    inside = (x[:, 0] - 0.03) ** 2 <= 2 * kappa * (x[:, 1] - y0)
    moving = np.where(inside[:, None], 0.1, 0.0) * np.array([0.0, 1.0])
    d = GrainDisplacement(fluidised_speed=0.01, diameter=D)
    d.start(_sim(x, np.zeros_like(x), 0.0), None)
    for t in np.linspace(0.01, 1.0, 100):
        v = np.full_like(x, 0.1) if t < 0.1 else moving
        d.after_step(_sim(x, v, t), None)
    zone = d.summary(_sim(x, moving, 1.0))
    assert zone["fluidised_zone_kappa"] == pytest.approx(kappa, abs=2e-3)
    assert zone["fluidised_zone_vertex"] == pytest.approx(y0, abs=2e-3)
    assert zone["fluidised_zone_r2"] > 0.97
    # the outline at the bed top: 2 sqrt(2 kappa (38 mm - y0)) = 34 mm, to a square either side
    assert zone["fluidised_zone_width"] == pytest.approx(0.034, abs=4e-3), zone


def test_no_fluidised_grains_no_zone():
    x = _bed()
    d = GrainDisplacement(fluidised_speed=0.01, diameter=D)
    d.start(_sim(x, np.zeros_like(x), 0.0), None)
    for t in (0.6, 0.8, 1.0):
        d.after_step(_sim(x, np.zeros_like(x), t), None)
    zone = d.summary(_sim(x, np.zeros_like(x), 1.0))
    assert zone["fluidised_zone_squares"] == 0 and np.isnan(zone["fluidised_zone_kappa"])
