"""Fits of measured curves: the knee of a rise that levels off; a parabolic outline.

A packed bed under a growing through-flow carries a share of its weight that rises in proportion
to the superficial velocity U and levels off once the bed is lifted. The minimum fluidisation
velocity is the knee of that curve: where the fixed bed's line meets the plateau (the
construction of a pressure-drop curve in the fluidisation literature). Fitted over every sample,
the knee moves little when one sample does; the first crossing of a threshold that the plateau
only just reaches is ill-conditioned instead.

A fluidised zone above an inlet is bounded by a parabola with its vertex at the bottom (Varas,
Geminard & Vidal, Granular Matter 15 (2013) 801): its half-width h at height y has
h^2 = 2 kappa (y - y0). ``parabola_fit`` fits that line to the squared half-widths of a cloud
of points in height bands; its R^2 is 1 for a parabola and 15/16 for a wedge (h linear in y
over the same heights).
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Knee:
    """y = slope min(x, knee): the fitted line through the origin and its plateau.

    Attributes:
        knee: x where the line meets the plateau (NaN when fewer than ``min_side`` samples lie
            on either side). knee_std: its standard error, from the residuals (the
            linearised covariance of the least-squares fit; model misfit included).
        slope: dy/dx below the knee. plateau: slope * knee. rms: root-mean-square residual.
        below: number of samples below the knee.
    """

    knee: float
    knee_std: float
    slope: float
    plateau: float
    rms: float
    below: int


def knee_fit(x, y, min_side: int = 3) -> Knee:
    """Least-squares fit of y = s min(x, k) over (s, k), x increasing and positive.

    For the knee between samples j and j + 1 the best s and k are in closed form (k = B C /
    (A m) with A = sum_{i<=j} x_i y_i, C = sum_{i<=j} x_i^2, B = sum_{i>j} y_i, m the count
    above), so every interval is tried and the least sum of squares kept. The knee counts only
    with at least ``min_side`` samples on each side: a line that never levels off has none.
    """
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x, y: must be 1D of one length (got {x.shape}, {y.shape})")
    n = x.size
    if n < 2 * min_side or not (np.all(np.diff(x) > 0) and x[0] > 0):
        return _no_knee(n)
    best = (np.inf, np.nan, np.nan)
    for j in range(n - 1):
        a, c = float(y[: j + 1] @ x[: j + 1]), float(x[: j + 1] @ x[: j + 1])
        b, m = float(y[j + 1 :].sum()), n - j - 1
        candidates = [x[j], x[j + 1]]
        if a > 0 and x[j] < b * c / (a * m) < x[j + 1]:
            candidates.append(b * c / (a * m))
        for k in candidates:
            basis = np.minimum(x, k)
            s = float(y @ basis / (basis @ basis))
            sse = float(np.sum((y - s * basis) ** 2))
            if sse < best[0]:
                best = (sse, float(k), s)
    sse, k, s = best
    below = int(np.count_nonzero(x < k))
    if not np.isfinite(k) or below < min_side or n - below < min_side:
        return _no_knee(n)
    jacobian = np.stack([np.minimum(x, k), s * (x > k)], axis=1)
    covariance = sse / (n - 2) * np.linalg.inv(jacobian.T @ jacobian)
    return Knee(
        knee=k, knee_std=float(np.sqrt(covariance[1, 1])), slope=s, plateau=s * k,
        rms=float(np.sqrt(sse / n)), below=below,
    )  # fmt: skip


def _no_knee(n: int) -> Knee:
    nan = float("nan")
    return Knee(knee=nan, knee_std=nan, slope=nan, plateau=nan, rms=nan, below=n)


@dataclass(frozen=True)
class Parabola:
    """h^2 = 2 kappa (y - y0) fitted to a zone's half-widths h (about ``axis``) in height bands.

    Attributes:
        kappa: the parabola's semi-latus rectum [m], h = sqrt(2 kappa (y - y0)); NaN with
            fewer than ``min_bands`` bands.
        vertex: y0 [m]. r2: coefficient of determination of the line h^2(y).
        bands: number of bands with points. height, width: the zone's extent [m].
    """

    kappa: float
    vertex: float
    r2: float
    bands: int
    height: float
    width: float


def parabola_fit(x, y, axis: float, band: float, min_bands: int = 3) -> Parabola:
    """The parabola through the outline of the points (x, y) [m]: in each band of height
    ``band`` [m], the point farthest from ``axis`` gives a half-width and its height."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if x.size == 0:
        return Parabola(np.nan, np.nan, np.nan, 0, 0.0, 0.0)
    index = np.floor((y - y.min()) / band).astype(np.int64)
    bands = np.unique(index)
    half, middle = np.empty(bands.size), np.empty(bands.size)
    for k, b in enumerate(bands):
        inside = np.flatnonzero(index == b)
        far = inside[np.argmax(np.abs(x[inside] - axis))]
        half[k], middle[k] = abs(x[far] - axis), y[far]
    extent = dict(height=float(np.ptp(y)), width=float(np.ptp(x)))
    if bands.size < min_bands:
        return Parabola(np.nan, np.nan, np.nan, int(bands.size), **extent)
    slope, intercept = np.polyfit(middle, half**2, 1)
    fitted = slope * middle + intercept
    spread = np.sum((half**2 - np.mean(half**2)) ** 2)
    r2 = 1.0 - np.sum((half**2 - fitted) ** 2) / spread if spread > 0 else np.nan
    kappa = 0.5 * slope
    vertex = -intercept / slope if slope != 0 else np.nan
    return Parabola(float(kappa), float(vertex), float(r2), int(bands.size), **extent)
