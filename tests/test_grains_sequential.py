"""Sequential deposition (``grains.sequential``): exact seats of a few disks, no overlap, every
grain on a seat, and a deposit (``grains.generation.method = "sequential"``) that settles to
the gravity deposit's packing in a fraction of its steps."""

import numpy as np
import pytest
from test_grains_packing import bidisperse, min_gap_over_r

from grains import GenerationConfig, GrainsConfig, deposit
from grains.sequential import place


def test_a_disk_dropped_between_two_sits_in_their_pocket():
    """Two unit disks on the floor of a box 4 wide, at x = 1 and 3 (touching); the third sits
    on both at (2, 1 + sqrt 3), wherever it is dropped."""
    for drop in (0.0, 0.3, 0.5, 0.9, 1.0):
        x, unseated = place(np.ones(3), np.array([0.0, 1.0, drop]), 0.0, 4.0, 0.0)
        assert unseated == 0
        np.testing.assert_allclose(x, [[1, 1], [3, 1], [2, 1 + np.sqrt(3)]], rtol=0, atol=1e-12)


def test_a_disk_dropped_on_one_rolls_off_to_the_floor_beside_it():
    """On a lone disk in a wide box, off its top by 0.1 to the right: it rolls down that
    side and rests on the floor touching it."""
    drops = np.array([0.5, 0.5 + 0.1 / 8.0])  # x = 1 + drop (10 - 2)
    x, _ = place(np.ones(2), drops, 0.0, 10.0, 0.0)
    np.testing.assert_allclose(x, [[5, 1], [7, 1]], rtol=0, atol=1e-12)


def test_a_disk_rolls_onto_the_wall():
    """A box 3 wide: the first disk at the left wall, the second dropped at the right wall
    lands on it at x = 2 and rests there on it and the wall: (2, 1 + sqrt 3)."""
    x, _ = place(np.ones(2), np.array([0.0, 1.0]), 0.0, 3.0, 0.0)
    np.testing.assert_allclose(x[1], [2, 1 + np.sqrt(3)], rtol=0, atol=1e-12)


def test_a_disk_on_two_of_one_side_rolls_on():
    """Unit disks on the floor at x = 1 and 3.5 (a gap); a third of radius 1 dropped at 4.2
    lands on the second and rolls right, away from the first, to the floor."""
    r = np.ones(3)
    width = 20.0
    drops = (np.array([1.0, 3.5, 4.2]) - 1.0) / (width - 2.0)
    x, _ = place(r, drops, 0.0, width, 0.0)
    np.testing.assert_allclose(x[2], [5.5, 1.0], rtol=0, atol=1e-12)


def _seated(x, r, width, tol=1e-9):
    """Each grain touches the floor, or a wall and an earlier grain, or two earlier grains
    whose centres are on either side of its own."""
    for k in range(len(r)):
        if x[k, 1] - r[k] <= tol * r[k]:
            continue
        gaps = np.hypot(*(x[:k] - x[k]).T) - r[:k] - r[k]
        touching = np.flatnonzero(gaps <= tol * r[k])
        on_wall = min(x[k, 0] - r[k], width - x[k, 0] - r[k]) <= tol * r[k]
        sides = np.sign(x[touching, 0] - x[k, 0])
        below = touching[x[touching, 1] < x[k, 1]]
        if on_wall and below.size:
            continue
        if (sides < 0).any() and (sides > 0).any():
            continue
        return k
    return -1


def test_a_thousand_grains_seated_without_overlap():
    rng = np.random.default_rng(3)
    r = rng.uniform(0.9, 1.1, 1000)
    width = 40.0
    x, unseated = place(r, rng.random(r.size), 0.0, width, 0.0)
    assert unseated == 0
    assert _seated(x, r, width) == -1
    gaps = np.hypot(*(x[:, None] - x[None]).transpose(2, 0, 1)) - r[:, None] - r[None]
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min() > -1e-12
    assert (x[:, 0] - r).min() > -1e-12 and (width - x[:, 0] - r).min() > -1e-12
    assert (x[:, 1] - r).min() > -1e-12
    other, _ = place(r, np.random.default_rng(4).random(r.size), 0.0, width, 0.0)
    assert not np.array_equal(other, x)


def _with_method(cfg, method):
    gen = GenerationConfig(**{**cfg.generation.__dict__, "method": method})
    return GrainsConfig(contact=cfg.contact, generation=gen)


def test_a_sequential_deposit_settles_to_the_gravity_deposit():
    """600 bidisperse disks (radii 1 and 1.4 mm, 25 layers): the gravity deposit and the
    sequential one settle (the same criterion, no interpenetration) to packing fractions
    within 0.01 and tops within a mean diameter, the sequential one in fewer than a third of
    the steps (measured: 0.800 and 0.803, 61.1 and 62.5 mm, 1,200 and 260 steps)."""
    cfg, lo, hi = bidisperse(600, 2)
    gravity = deposit(cfg, lo, hi)
    sequential = deposit(_with_method(cfg, "sequential"), lo, hi)
    for d in (gravity, sequential):
        assert d.settled
        assert min_gap_over_r(d.state, lo, hi) > -1e-3
    assert abs(sequential.packing_fraction - gravity.packing_fraction) < 0.01
    assert abs(sequential.height - gravity.height) < 2.4e-3
    assert sequential.steps < gravity.steps / 3
    again = deposit(_with_method(cfg, "sequential"), lo, hi)
    assert np.array_equal(again.state.x, sequential.state.x)


def test_sequential_deposits_are_for_disks():
    cfg, lo, hi = bidisperse(20, 3)
    with pytest.raises(ValueError, match="grains.generation.method: 'sequential' is for disks"):
        deposit(_with_method(cfg, "sequential"), lo, hi)
    with pytest.raises(ValueError, match="method"):
        GenerationConfig(method="rain")


def test_a_bed_file_names_its_deposit_method(tmp_path):
    """The method is one of a bed file's settings: a sequential deposit's file is refused for
    a gravity deposit, naming the setting; a file that records no method is a gravity one."""
    from grains.bed_file import BedFileError, bed_settings, read_bed, write_bed

    cfg, lo, hi = bidisperse(3, 2)
    sequential = bed_settings(_with_method(cfg, "sequential"), lo, hi, (0.0, -9.81))
    gravity = bed_settings(cfg, lo, hi, (0.0, -9.81))
    x, r = np.zeros((3, 2)), np.ones(3)
    assert write_bed(tmp_path / "s.h5", x, r, np.zeros(3), sequential)
    with pytest.raises(BedFileError, match="grains.generation.method = 'sequential'"):
        read_bed(tmp_path / "s.h5", gravity)
    older = {k: v for k, v in gravity.items() if k != "grains.generation.method"}
    assert write_bed(tmp_path / "old.h5", x, r, np.zeros(3), older)
    read_bed(tmp_path / "old.h5", gravity)
    with pytest.raises(BedFileError, match="grains.generation.method"):
        read_bed(tmp_path / "old.h5", sequential)
