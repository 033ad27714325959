"""The knee of a rise that levels off (``coupling.fits.knee_fit``), the fluidised bed's u_mf; the
parabolic outline of a fluidised zone (``coupling.fits.parabola_fit``)."""

import numpy as np
import pytest

from coupling.fits import knee_fit


def test_the_knee_of_an_exact_broken_line_is_found_exactly():
    x = np.linspace(0.1, 4.0, 40)
    for knee in (0.73, 1.5, 2.0 + 1e-9, 3.21):
        fit = knee_fit(x, 0.9 * np.minimum(x, knee))
        assert fit.knee == pytest.approx(knee, rel=1e-12)
        assert fit.slope == pytest.approx(0.9, rel=1e-12)
        assert fit.plateau == pytest.approx(0.9 * knee, rel=1e-12)
        assert fit.rms < 1e-12 and fit.knee_std < 1e-10


def test_the_standard_error_is_the_spread_of_the_knee_under_noise():
    """Over 400 draws of noise of 2 % of the plateau, the knees spread as the fits say
    (within 20 %), around the true knee (within a tenth of that spread)."""
    rng = np.random.default_rng(3)
    x = np.linspace(0.05, 2.0, 40)
    knees, errors = [], []
    for _ in range(400):
        fit = knee_fit(x, np.minimum(x, 1.1) + 0.022 * rng.standard_normal(x.size))
        knees.append(fit.knee)
        errors.append(fit.knee_std)
    spread = np.std(knees)
    assert np.median(errors) == pytest.approx(spread, rel=0.2), (np.median(errors), spread)
    assert abs(np.mean(knees) - 1.1) < 0.1 * spread + 3 * spread / np.sqrt(400)


def test_a_small_change_of_one_sample_moves_the_knee_a_little():
    """Unlike a first crossing of the plateau, the knee is continuous in the samples: lifting
    the highest sample by 1 % of the plateau moves it by well under 1 %."""
    x = np.linspace(0.05, 2.0, 40)
    y = np.minimum(x, 1.1) * (1 + 0.01 * np.sin(7 * x))
    a, b = knee_fit(x, y), knee_fit(x, np.where(x == x[-1], y + 0.011, y))
    assert abs(b.knee - a.knee) < 2e-3 * a.knee


def test_without_a_plateau_there_is_no_knee():
    x = np.linspace(0.1, 2.0, 20)
    assert np.isnan(knee_fit(x, 0.5 * x).knee)  # fixed all along the ramp
    assert np.isnan(knee_fit(x[:5], x[:5]).knee)  # too few samples
    with pytest.raises(ValueError, match="x, y"):
        knee_fit(x, x[:5])


def _outline(half_width, heights, axis=0.3):
    """Points on both sides of an outline and a filling of it."""
    h = half_width(heights)
    rng = np.random.default_rng(0)
    inner = rng.uniform(-1, 1, heights.size) * h
    x = np.concatenate([axis - h, axis + h, axis + inner])
    return x, np.tile(heights, 3)


def test_a_parabolic_outline_gives_its_parabola():
    """Points on and inside h^2 = 2 kappa (y - y0), kappa = 2 mm, y0 = 5 mm: kappa and y0 to
    1e-9 and R^2 = 1; a wedge over the same heights (h linear in y) gives R^2 near 15/16."""
    from coupling.fits import parabola_fit

    kappa, y0 = 2e-3, 5e-3
    heights = np.linspace(y0, y0 + 0.02, 400)
    x, y = _outline(lambda y: np.sqrt(2 * kappa * (y - y0)), heights)
    fit = parabola_fit(x, y, 0.3, 1e-3)
    assert fit.kappa == pytest.approx(kappa, rel=1e-9)
    assert fit.vertex == pytest.approx(y0, rel=1e-9)
    assert fit.r2 == pytest.approx(1.0, abs=1e-12)
    assert fit.bands == 21 and fit.height == pytest.approx(0.02)  # the top point opens one
    x, y = _outline(lambda y: 0.5 * (y - y0), heights)
    wedge = parabola_fit(x, y, 0.3, 1e-3)
    assert wedge.r2 == pytest.approx(15 / 16, abs=0.01)


def test_too_few_bands_give_no_parabola():
    from coupling.fits import parabola_fit

    fit = parabola_fit([0.0, 1e-3], [0.0, 1e-4], 0.0, 1e-3)
    assert np.isnan(fit.kappa) and fit.bands == 1
    assert parabola_fit([], [], 0.0, 1e-3).bands == 0
