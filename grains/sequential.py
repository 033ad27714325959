"""Sequential deposition of disks (2D): each grain dropped in turn, resting where it first
finds a stable seat among those already placed.

A grain of radius r dropped at a random abscissa falls vertically onto the highest grain (or
the floor) under it; on a grain it rolls down that grain's rim, away from its top, until it
touches a second grain, a side wall or the floor. It rests when its centre lies between the
centres of its two supports (or on a wall and a grain, or on the floor): the seat of a
frictionless disk under gravity. Touching a second grain on the same side as the first, it
rolls on over the second; rolling past the side of a grain, it falls again
(Visscher & Bolsterli, Nature 239 (1972) 504, with walls and polydisperse radii). A grain
never overlaps one placed before it (up to round-off, ~1e-15 r): the bed is at rest without
a single contact impulse's worth of overlap to undo, and it takes O(N h) operations for N
grains in columns h grains high. A seat holds its own grain, not always the load of those
seated later: under the contact solver such a bed still compacts a little as it settles.

Grains are kept in vertical bins two largest radii wide, each a linked list of its grains.
"""

import numba
import numpy as np

FLOOR = -1
WALL = -2
NOTHING = -3
MAX_MOVES = 1000  # falls and rolls of one grain (a seat is found in a few)


@numba.njit(cache=True)
def _bin_range(x, reach, x0, width, nbins):
    lo = int(np.floor((x - reach - x0) / width))
    hi = int(np.floor((x + reach - x0) / width))
    return max(lo, 0), min(hi, nbins - 1)


@numba.njit(cache=True)
def _fall(cx, cy, r, xy, radii, head, following, x0, width, nbins, rmax, y0, skip):
    """Where a grain of radius r (centre cx, falling from cy) first touches a grain or the
    floor: (height of its centre, the grain touched or FLOOR)."""
    best, hit = y0 + r, FLOOR
    lo, hi = _bin_range(cx, r + rmax, x0, width, nbins)
    for b in range(lo, hi + 1):
        m = head[b]
        while m >= 0:
            if m != skip:
                dx = cx - xy[m, 0]
                reach = r + radii[m]
                if abs(dx) < reach:
                    y = xy[m, 1] + np.sqrt(reach * reach - dx * dx)
                    if best < y <= cy + 1e-12 * r:
                        best, hit = y, m
            m = following[m]
    return best, hit


@numba.njit(cache=True)
def _roll(cx, cy, r, j, s, xy, radii, head, following, x0, x1, width, nbins, rmax, y0):
    """A grain of radius r rolls on grain j's rim in the direction s (+1: towards +x, -1:
    towards -x), downwards, until the first event: (new cx, new cy, what it touched: a grain,
    WALL, FLOOR, or NOTHING when it reached the side of j and falls from there)."""
    px, py = xy[j, 0], xy[j, 1]
    big = r + radii[j]
    theta = np.arctan2(cy - py, cx - px)
    # travel tau >= 0 along the arc: theta = theta0 - s tau, down to 0 (s = +1) or pi (s = -1)
    end = theta if s > 0 else np.pi - theta
    end = max(end, 0.0)
    best, what = end, NOTHING
    # the side walls: the centre's abscissa reaches x0 + r or x1 - r
    xw = x1 - r if s > 0 else x0 + r
    c = (xw - px) / big
    if -1.0 <= c <= 1.0:
        tau = theta - np.arccos(c) if s > 0 else np.arccos(c) - theta
        if -1e-12 <= tau < best:  # already at the wall: it stops there
            best, what = max(tau, 0.0), WALL
    # the floor: the centre's height reaches y0 + r
    c = (y0 + r - py) / big
    if 0.0 < c <= 1.0:
        a = np.arcsin(c)
        for target in (a, np.pi - a):
            tau = s * (theta - target)
            if -1e-12 <= tau < best:
                best, what = max(tau, 0.0), FLOOR
    lo, hi = _bin_range(px, big + r + rmax, x0, width, nbins)
    for b in range(lo, hi + 1):
        m = head[b]
        while m >= 0:
            if m != j:
                qx, qy = xy[m, 0] - px, xy[m, 1] - py
                small = r + radii[m]
                d = np.sqrt(qx * qx + qy * qy)
                if abs(qy) < big + small and big - small < d < big + small and d > 0.0:
                    a = (big * big - small * small + d * d) / (2.0 * d)
                    h = np.sqrt(max(big * big - a * a, 0.0))
                    phi = np.arctan2(qy, qx)
                    half = np.arctan2(h, a)
                    for target in (phi - half, phi + half):
                        # the same angle within half a turn of theta
                        target = theta + (target - theta + np.pi) % (2.0 * np.pi) - np.pi
                        tau = s * (theta - target)
                        # the arc enters the grain there (distance decreasing along travel)
                        ang = target
                        ex, ey = big * np.cos(ang) - qx, big * np.sin(ang) - qy
                        entering = s * (ex * np.sin(ang) - ey * np.cos(ang)) < 0.0
                        if entering and -1e-12 <= tau < best:
                            best, what = max(tau, 0.0), m
            m = following[m]
    ang = theta - s * best
    return px + big * np.cos(ang), py + big * np.sin(ang), what


@numba.njit(cache=True)
def place(radii, drops, x0, x1, y0):
    """Centres (n, 2) [m] of disks of ``radii`` [m] dropped in that order at the abscissas
    ``x0 + r + drops (x1 - x0 - 2 r)`` (``drops`` in [0, 1)) into the box x0 <= x <= x1 over
    the floor y = y0; and the number of grains seated by the move cap rather than a seat."""
    n = radii.size
    rmax = radii.max()
    width = 2.0 * rmax
    nbins = max(int(np.ceil((x1 - x0) / width)), 1)
    head = np.full(nbins, -1, np.int64)
    following = np.full(n, -1, np.int64)
    xy = np.zeros((n, 2))
    unseated = 0
    for k in range(n):
        r = radii[k]
        cx = x0 + r + drops[k] * (x1 - x0 - 2.0 * r)
        cy = np.inf
        support, left = NOTHING, NOTHING  # left: the grain it last rolled off, not fallen on
        seated = False
        for _ in range(MAX_MOVES):
            if support == NOTHING:
                cy, support = _fall(
                    cx, cy, r, xy, radii, head, following, x0, width, nbins, rmax, y0, left
                )
                if support == FLOOR:
                    seated = True
                    break
                continue
            j = support
            dx = cx - xy[j, 0]
            if dx != 0.0:
                s = 1 if dx > 0.0 else -1
            else:  # balanced on top: away from the nearer wall
                s = 1 if cx - x0 < x1 - cx or (cx - x0 == x1 - cx and k % 2 == 0) else -1
            cx, cy, what = _roll(
                cx, cy, r, j, s, xy, radii, head, following, x0, x1, width, nbins, rmax, y0
            )
            if what == WALL or what == FLOOR:
                seated = True
                break
            if what == NOTHING:  # past the side of j: falls again
                support, left = NOTHING, j
                continue
            m = what
            if (xy[j, 0] - cx) * (xy[m, 0] - cx) < 0.0:  # between its two supports
                seated = True
                break
            # both supports on one side: it rolls on over the grain it has just touched
            support = m
        if not seated:
            unseated += 1
        xy[k, 0], xy[k, 1] = cx, cy
        b = min(max(int((cx - x0) / width), 0), nbins - 1)
        following[k] = head[b]
        head[b] = k
    return xy, unseated
