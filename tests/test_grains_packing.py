"""Gravity-deposited packings: reproducible, no interpenetration, packing fractions within the
published ranges (2D frictional disks about 0.80-0.84, 3D spheres about 0.58-0.64)."""

import numpy as np
import pytest

from grains import ContactConfig, GenerationConfig, GrainsConfig, deposit
from grains.neighbours import cell_sort, find_candidates, make_grid


def min_gap_over_r(state, lo, hi):
    """Smallest gap (negative: overlap) between grains and with the box, over the smaller radius,
    from a fresh neighbour search."""
    x, r = state.x, state.r
    n, dim = x.shape
    alert = r.min()
    glo, inv_h, dims = make_grid(x, 2 * r.max() + alert, 4 * n + 64)
    order, start = cell_sort(x, glo, inv_h, dims)
    empty = np.zeros((0, dim, dim))
    ci, cj, _ = find_candidates(
        x[order],
        r[order],
        np.zeros(n, bool),
        start,
        glo,
        inv_h,
        dims,
        alert,
        empty,
        np.zeros((0, 2, dim)),
        np.zeros(int(np.prod(dims)) + 1, np.int64),
        np.zeros(0, np.int64),
    )
    i, j = order[ci], order[cj]
    gaps = np.linalg.norm(x[i] - x[j], axis=1) - r[i] - r[j]
    worst = np.min(gaps / np.minimum(r[i], r[j]))
    walls = np.r_[
        (x[:, :] - lo).ravel() / np.repeat(r, dim) - 1,
        (hi[:-1] - x[:, :-1]).ravel() / np.repeat(r, dim - 1) - 1,
    ]
    return min(worst, walls.min())


def bidisperse(count, dim, seed=1, friction=0.3):
    r = 1e-3
    gen = GenerationConfig(
        count=count, radius_min=r, radius_max=1.4 * r, distribution="bidisperse", seed=seed
    )
    cfg = GrainsConfig(contact=ContactConfig(friction=friction), generation=gen)
    across = 2.4 * r * (np.sqrt(count) if dim == 2 else count ** (1 / 3))
    lo, hi = np.zeros(dim), np.r_[np.full(dim - 1, across), 1.0]
    return cfg, lo, hi


def test_small_deposit_is_reproducible_without_overlap():
    cfg, lo, hi = bidisperse(120, 2)
    a = deposit(cfg, lo, hi)
    b = deposit(cfg, lo, hi)
    assert np.array_equal(a.state.x, b.state.x)
    assert a.cap_hits == 0
    assert a.settled
    assert min_gap_over_r(a.state, lo, hi) > -1e-3
    assert 0.5 < a.packing_fraction < 0.95 or np.isnan(a.packing_fraction)
    c = deposit(
        GrainsConfig(
            contact=cfg.contact,
            generation=GenerationConfig(**{**cfg.generation.__dict__, "seed": 2}),
        ),
        lo,
        hi,
    )
    assert not np.array_equal(a.state.x, c.state.x)


def test_relative_tolerance_deposit_settles_without_overlap():
    """A tolerance relative to the grains' speed changes the run (another packing) but not
    its outcome: settled, no cap hit, no interpenetration, a packing fraction alike."""
    cfg, lo, hi = bidisperse(120, 2)
    a = deposit(cfg, lo, hi)
    b = deposit(cfg, lo, hi, relative_tolerance=0.1)
    assert not np.array_equal(a.state.x, b.state.x)
    assert b.settled and b.cap_hits == 0
    assert min_gap_over_r(b.state, lo, hi) > -1e-3
    assert abs(b.packing_fraction - a.packing_fraction) < 0.05 or np.isnan(a.packing_fraction)


@pytest.mark.slow
def test_5000_disks_deposit_without_interpenetration():
    """The falling, colliding bed solved to 10 % of its rms speed (at most 1e-4 r_min / dt:
    a step's overlap error stays below 1e-4 r_min), the settling one to the default
    tolerance; with the default tolerance all along (5e-5 m/s against speeds of 0.6 m/s) the
    collapse of the 91-layer lattice needs up to the 5,000-sweep cap per step (> 25 min)."""
    cfg, lo, hi = bidisperse(5000, 2)
    d = deposit(cfg, lo, hi, relative_tolerance=0.1)
    gap = min_gap_over_r(d.state, lo, hi)
    print(
        f"2D: settled={d.settled} after {d.time:.3f} s, {d.steps} steps, cap hits "
        f"{d.cap_hits}, packing fraction {d.packing_fraction:.4f}, smallest gap {gap:.3g} r"
    )
    assert d.state.n == 5000
    assert d.settled and d.cap_hits == 0
    assert gap > -1e-3


@pytest.mark.slow
def test_bidisperse_disk_packing_fraction():
    cfg, lo, hi = bidisperse(1000, 2)
    d = deposit(cfg, lo, hi)
    print(f"2D bidisperse packing fraction {d.packing_fraction:.4f}, settled={d.settled}")
    assert min_gap_over_r(d.state, lo, hi) > -1e-3
    assert 0.80 <= d.packing_fraction <= 0.84


@pytest.mark.slow
def test_sphere_packing_fraction():
    cfg, lo, hi = bidisperse(1000, 3)
    d = deposit(cfg, lo, hi)
    print(f"3D packing fraction {d.packing_fraction:.4f}, settled={d.settled}")
    assert min_gap_over_r(d.state, lo, hi) > -1e-3
    assert 0.58 <= d.packing_fraction <= 0.64
