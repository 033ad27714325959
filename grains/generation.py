"""Seeded polydisperse packings by deposition.

Grains drawn from the size distribution start on a loose jittered lattice filling the region
from its floor up (``method = "gravity"``), or seated one by one where each first rests
(``"sequential"``, disks: ``grains.sequential``), then fall and settle under gravity inside
the region's walls (floor and sides, a box of half-spaces) under the NSCD solver until their
rms speed is small.
"""

import logging
from dataclasses import dataclass, replace

import numpy as np

from grains.config import GenerationConfig, GrainsConfig
from grains.solver import GrainSolver
from grains.state import GrainState
from grains.walls import Walls

log = logging.getLogger("grains")


@dataclass(frozen=True)
class Deposit:
    """A settled packing. ``packing_fraction``: solid fraction of a bulk window (grains whose
    centre lies inside, 4 largest radii from the walls and from the free surface);
    ``height`` [m]: top of the packing above the floor (99th percentile of grain tops);
    ``settled``: the rms speed criterion was met before ``max_time``; ``max_speed`` is that
    rms speed [m/s] at the end."""

    state: GrainState
    packing_fraction: float
    height: float
    time: float
    steps: int
    settled: bool
    max_speed: float
    cap_hits: int


def draw_radii(gen: GenerationConfig, rng: np.random.Generator) -> np.ndarray:
    """``gen.count`` radii [m] from the configured distribution."""
    if gen.distribution == "uniform":
        return rng.uniform(gen.radius_min, gen.radius_max, gen.count)
    r = np.where(np.arange(gen.count) % 2 == 0, gen.radius_min, gen.radius_max)
    return rng.permutation(r)


def loose_lattice(radii, lo, hi, rng: np.random.Generator) -> np.ndarray:
    """Centres on a jittered square/cubic lattice of pitch 2.2 r_max over the region's width,
    rows stacked from its floor up (as high as needed)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    dim = lo.size
    rmax = radii.max()
    pitch = 2.2 * rmax
    across = np.maximum(np.floor((hi[:-1] - lo[:-1] - 2 * rmax) / pitch).astype(int) + 1, 1)
    per_layer = int(np.prod(across))
    layers = -(-radii.size // per_layer)
    grids = np.meshgrid(*[np.arange(k) for k in across], np.arange(layers), indexing="ij")
    # layer-major order: fill the bottom layer first
    idx = np.stack([g.transpose(dim - 1, *range(dim - 1)).ravel() for g in grids], axis=1)
    idx = idx[: radii.size]
    x = lo + rmax + pitch * idx
    x += rng.uniform(-0.05 * rmax, 0.05 * rmax, x.shape)
    return x


def bulk_fraction(x, r, lo, hi, top, margin) -> float:
    """Solid fraction of grains whose centre is inside the box [lo + margin, hi - margin]
    horizontally and [floor + margin, top - margin] vertically (volume of those grains over
    the window's volume)."""
    dim = x.shape[1]
    wlo = np.asarray(lo, np.float64) + margin
    whi = np.asarray(hi, np.float64) - margin
    whi[dim - 1] = top - margin
    if np.any(whi <= wlo):
        return float("nan")
    inside = np.all((x >= wlo) & (x <= whi), axis=1)
    vol = np.pi * r[inside] ** 2 if dim == 2 else 4.0 / 3.0 * np.pi * r[inside] ** 3
    return float(vol.sum() / np.prod(whi - wlo))


def deposit(
    config: GrainsConfig,
    lo,
    hi,
    gravity: float = 9.81,
    *,
    dt: float | None = None,
    max_time: float | None = None,
    settle_speed: float | None = None,
    tolerance: float | None = None,
    relative_tolerance: float = 0.0,
    damping: float = 1.0,
) -> Deposit:
    """Deposit ``config.generation`` grains into the box [lo, hi] (the last axis is vertical,
    gravity [m/s^2] points down it, the top is open). ``dt`` defaults to a step in which the
    fastest falling grain moves a quarter of the smallest radius (from the lattice's top, or
    for seated grains over a largest diameter); the run stops when the rms speed is below
    ``settle_speed`` (default 1e-2 sqrt(g r_min); seated grains, which start at rest, also
    need 20 steps in a row whose contacts met their tolerance) or at ``max_time`` (default
    6 t_fall + 0.05 s). The grains fall through a viscous medium: an implicit drag
    K = damping / t_fall towards rest, with t_fall the free-fall time of the bed's height (it
    shortens the creep after impact, it does not change the contact law). The Gauss–Seidel
    ``tolerance`` [m/s] defaults to min(1e-4 r_min / dt, 0.05 g dt); while the grains move,
    each step's tolerance is ``relative_tolerance`` times their rms speed of the previous step
    when that is larger (at most 1e-4 r_min / dt: a step's overlap error stays below
    1e-4 r_min), so that the falling, colliding bed is solved to a relative accuracy and the
    settling one to ``tolerance`` (0 turns this off)."""
    gen = config.generation
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    dim = lo.size
    rng = np.random.default_rng(gen.seed)
    radii = draw_radii(gen, rng)
    seated = gen.method == "sequential"
    if seated:
        if dim != 2:
            raise ValueError("grains.generation.method: 'sequential' is for disks (2D) only")
        from grains.sequential import place

        x, unseated = place(radii, rng.random(radii.size), lo[0], hi[0], lo[1])
        if unseated:
            log.warning("deposit: %d grains without a seat (left where they stopped)", unseated)
    else:
        x = loose_lattice(radii, lo, hi, rng)
    density = config.materials[gen.material].density
    state = GrainState.from_radii(x, radii, density, material=np.full(radii.size, gen.material))
    walls = Walls.box(lo, hi, open_top=True, material=gen.material)
    g = np.zeros(dim)
    g[-1] = -gravity
    height = float(x[:, -1].max() - lo[-1])
    # the largest fall of a grain (seated grains: about a diameter while the bed takes its load)
    fall = 2.0 * float(radii.max()) if seated else height
    v_fall = np.sqrt(2.0 * gravity * max(fall, radii.min()))
    rmin = float(radii.min())
    if dt is None:
        dt = 0.25 * rmin / v_fall
    if tolerance is None:
        tolerance = min(1e-4 * rmin / dt, 0.05 * gravity * dt)
    gs = replace(config.gauss_seidel, tolerance=tolerance, position_tolerance=None)
    solver = GrainSolver(state, replace(config, gauss_seidel=gs), walls, gravity=g)
    t_fall = np.sqrt(2.0 * height / gravity)  # the bed's: it settles (and compacts) in a few
    if max_time is None:
        max_time = 6.0 * t_fall + 0.05
    if settle_speed is None:
        settle_speed = 1e-2 * np.sqrt(gravity * rmin)
    t, steps, speed, settled = 0.0, 0, np.inf, False
    # a viscous medium (implicit drag towards rest) ends the post-impact creep sooner
    drag = np.full(radii.size, damping / t_fall)
    ceiling = max(tolerance, 1e-4 * rmin / dt)
    caps_before = 0
    while t < max_time:
        if relative_tolerance > 0.0:
            rms = np.sqrt(np.mean(np.sum(state.v**2, axis=1)))
            solver.tolerance = min(ceiling, max(tolerance, relative_tolerance * rms))
        solver.step(dt, drag_coefficient=drag)
        t += dt
        steps += 1
        if (t > t_fall or seated) and steps % 20 == 0:  # seated grains fall no height
            speed = float(np.sqrt(np.mean(np.sum(state.v**2, axis=1))))
            # seated grains start at rest: slow proves nothing while their contacts are capped
            converged = not seated or solver.cap_hits == caps_before
            caps_before = solver.cap_hits
            if speed < settle_speed and converged:
                settled = True
                break
    if not settled:
        speed = float(np.sqrt(np.mean(np.sum(state.v**2, axis=1))))
        log.warning("deposit: not settled after %.3g s (max speed %.3g m/s)", t, speed)
    if solver.cap_hits:
        log.info(
            "deposit: %d of %d steps stopped at the Gauss-Seidel cap (%d sweeps)",
            solver.cap_hits, steps, solver.max_iterations,
        )  # fmt: skip
    tops = state.x[:, -1] + state.r
    top = float(np.quantile(tops, 0.99))
    fraction = bulk_fraction(state.x, state.r, lo, hi, top, 4.0 * radii.max())
    return Deposit(
        state=state,
        packing_fraction=fraction,
        height=top - lo[-1],
        time=t,
        steps=steps,
        settled=settled,
        max_speed=speed,
        cap_hits=solver.cap_hits,
    )
