"""Fits of measured curves: the knee of a rise that levels off.

A packed bed under a growing through-flow carries a share of its weight that rises in proportion
to the superficial velocity U and levels off once the bed is lifted. The minimum fluidisation
velocity is the knee of that curve: where the fixed bed's line meets the plateau (the
construction of a pressure-drop curve in the fluidisation literature). Fitted over every sample,
the knee moves little when one sample does; the first crossing of a threshold that the plateau
only just reaches is ill-conditioned instead.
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
