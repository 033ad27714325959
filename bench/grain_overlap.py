"""The grain-grain interpenetration measure that bench/coupled_step.py applies to sparge and
bench/migflow/depot.py and bench/migflow/bubbling_bed.py to MigFlow 1.4, alike in both codes:
NumPy only, so both venvs import it."""

import numpy as np

#: untimed steps after the timed ones, at the end of each of which the overlap is measured
OVERLAP_STEPS = 10


def max_overlap_after(step, positions_and_radii, steps: int = OVERLAP_STEPS) -> float:
    """``steps`` untimed calls of ``step()``; the largest ``max_pair_overlap`` [m] of
    ``positions_and_radii()`` (x, r) at the end of each: both codes' benches measure it so."""
    worst = 0.0
    for _ in range(steps):
        step()
        worst = max(worst, max_pair_overlap(*positions_and_radii()))
    return worst


def max_pair_overlap(x, r):
    """The largest interpenetration r_i + r_j - |x_i - x_j| [m] among the grains (r > 0; MigFlow
    adds the boundary's mesh vertices as particles of radius 0), 0 if none: how far each code's
    contact tolerance lets grains overlap (MigFlow's is a distance, sparge's a velocity)."""
    grain = r[:, 0] > 0 if r.ndim == 2 else r > 0
    x, r = x[grain], (r[grain, 0] if r.ndim == 2 else r[grain])
    worst = 0.0
    for i in range(0, len(x), 512):  # blocks of rows: brute force, a few hundred MB at most
        d = np.linalg.norm(x[i : i + 512, None, :] - x[None, :, :], axis=2)
        s = r[i : i + 512, None] + r[None, :]
        d[np.arange(d.shape[0]), np.arange(i, i + d.shape[0])] = np.inf
        worst = max(worst, float((s - d).max()))
    return max(worst, 0.0)
