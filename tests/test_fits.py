"""The knee of a rise that levels off (``coupling.fits.knee_fit``), the fluidised bed's u_mf."""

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
