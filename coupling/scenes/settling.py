"""The settling scene: grains released at rest in a closed box of liquid.

One grain (``count = 1``) accelerates until the fluid force balances its buoyant weight and
settles at its terminal velocity; ``count = N`` grains fill the box from the floor up at the
solid fraction ``solid_fraction`` (to the height N grains need, at most 0.9 of the box) and
settle together, slower than one grain alone (hindered settling: in a closed box the liquid the
grains displace flows up through them, so the slip is v / phi, and the bulk settles at
``coupling.closed_forms.hindered_settling_velocity``). One grain starts on the box's axis, a
tenth of the height below the top (slightly off the mesh's symmetry lines); a suspension is
placed by random sequential addition without overlaps. The terminal values are means over the
last 30 % of the steps; a suspension's bulk velocity is the mean over the grains in the band
0.3-0.6 of its height, away from the sediment and from the clear-liquid front.
"""

from dataclasses import dataclass

import numpy as np

import meshes
from coupling.closed_forms import (
    grain_volume,
    hindered_settling_velocity,
    reynolds,
    terminal_velocity,
)
from coupling.config import CouplingConfig
from coupling.coupled import CoupledSimulation
from coupling.diagnostics import Series, StateScalars
from coupling.drag import DRAG_LAWS
from coupling.scene import OutputConfig, Scene, TimeConfig
from fluid import BoundaryCondition, FluidConfig, Phase
from fluid.validation import check
from grains.config import GrainsConfig, Material
from grains.state import GrainState


@dataclass(frozen=True)
class Case:
    """Attributes:
    count: number of grains (1: a single grain; more: a suspension), >= 1.
    dim: 2 (disks per unit depth) or 3 (spheres).
    diameter: grain diameter, m.
    grain_density, fluid_density: kg/m^3; fluid_viscosity: Pa s.
    solid_fraction: volume fraction of the suspension (count > 1), in (0, 0.4].
    width: box width (and depth in 3D), m; 0: 16 cells for one grain (its own wake's return
        flow in a closed box slows it: 2D, 25 diameter cells, 4 cells wide: -12 %), 0.01 m for
        a suspension. aspect_ratio: height / width.
    cell_size: mesh cell size, m (larger than the grains).
    dt: fluid time step, s; duration: simulated time, s (shortened so grains fall at most
        half the box).
    drag_law: a coupling.drag law name.
    undisturbed_velocity: the drag takes the fluid velocity without the grain's own
        disturbance (``coupling.undisturbed_velocity``).
    seed: random placement of the suspension.
    """

    count: int = 1
    dim: int = 2
    diameter: float = 1e-4
    grain_density: float = 2500.0
    fluid_density: float = 1000.0
    fluid_viscosity: float = 1e-3
    solid_fraction: float = 0.05
    width: float = 0.0
    aspect_ratio: float = 2.0
    cell_size: float = 2.5e-3
    dt: float = 2e-3
    duration: float = 3.0
    drag_law: str = "di_felice"
    undisturbed_velocity: bool = True
    seed: int = 0

    def __post_init__(self):
        check("count", self.count >= 1, ">= 1", self.count)
        check("dim", self.dim in (2, 3), "2 or 3", self.dim)
        check("diameter", self.diameter > 0, "> 0", self.diameter)
        check("grain_density", self.grain_density > self.fluid_density,
              f"> fluid_density = {self.fluid_density}", self.grain_density)  # fmt: skip
        check("fluid_density", self.fluid_density > 0, "> 0", self.fluid_density)
        check("fluid_viscosity", self.fluid_viscosity > 0, "> 0", self.fluid_viscosity)
        check("solid_fraction", 0 < self.solid_fraction <= 0.4, "in (0, 0.4]", self.solid_fraction)
        check("width", self.width >= 0, ">= 0 (0: automatic)", self.width)
        check("aspect_ratio", self.aspect_ratio >= 1, ">= 1", self.aspect_ratio)
        check("cell_size", self.cell_size > 2 * self.diameter,
              f"> 2 diameters = {2 * self.diameter} m", self.cell_size)  # fmt: skip
        check("dt", self.dt > 0, "> 0", self.dt)
        check("duration", self.duration > 0, "> 0", self.duration)
        check("drag_law", self.drag_law in DRAG_LAWS, f"one of {sorted(DRAG_LAWS)}", self.drag_law)
        check("cell_size", self.cell_size <= 0.5 * self.box_width,
              f"<= half the box width {0.5 * self.box_width!r} m", self.cell_size)  # fmt: skip

    @property
    def box_width(self) -> float:
        """The box's width, m (``width``, resolved)."""
        if self.width > 0:
            return self.width
        return 16 * self.cell_size if self.count == 1 else 0.01

    @property
    def height(self) -> float:
        return self.box_width * self.aspect_ratio

    def predicted_velocity(self) -> float:
        """The drag law's terminal velocity of one isolated grain, m/s."""
        return terminal_velocity(
            self.drag_law, self.dim, self.diameter, self.grain_density, self.fluid_density,
            self.fluid_viscosity,
        )  # fmt: skip


def build_scene(case: Case, quick: bool) -> Scene:
    dim = case.dim
    width = case.box_width
    size = (width, case.height) + ((width,) if dim == 3 else ())
    sides = meshes.SIDE_NAMES[dim]
    fluid = FluidConfig(
        phases=(Phase("liquid", case.fluid_density, case.fluid_viscosity),),
        boundaries={name: BoundaryCondition("no_slip") for name in sides},
    )
    v_t = case.predicted_velocity()
    t_end = min(case.duration, 0.5 * case.height / v_t)
    if quick:
        t_end = min(t_end, 40 * case.dt)
    gravity = (0.0, -9.81) + ((0.0,) if dim == 3 else ())
    return Scene(
        name="settling",
        dim=dim,
        gravity=gravity,
        case=case,
        mesh=meshes.MeshSpec(dim=dim, size=size, cell_size=case.cell_size),
        fluid=fluid,
        grains=GrainsConfig(materials=(Material("grain", case.grain_density),)),
        coupling=CouplingConfig(
            drag_law=case.drag_law, undisturbed_velocity=case.undisturbed_velocity
        ),
        time=TimeConfig(dt=min(case.dt, t_end), t_end=t_end),
        output=OutputConfig(history_every=1, fields_every=0),
    )


def suspension_height(case: Case) -> float:
    """The height (m) that ``case.count`` grains fill at ``case.solid_fraction`` across the box
    less a grain diameter at each wall."""
    cross = (case.box_width - 4 * 0.5 * case.diameter) ** (case.dim - 1)
    return case.count * grain_volume(case.dim, case.diameter) / (case.solid_fraction * cross)


def place_grains(case: Case) -> np.ndarray:
    dim, r = case.dim, 0.5 * case.diameter
    top = 0.9 * case.height
    band = suspension_height(case)
    if case.count == 1:
        x = [0.5 * case.box_width + 0.0123 * case.cell_size, top]
        if dim == 3:
            x.append(0.5 * case.box_width + 0.0077 * case.cell_size)
        return np.array([x])
    if band > 0.9 * case.height:
        raise ValueError(
            f"count: {case.count} grains at solid_fraction {case.solid_fraction} fill "
            f"{band:.3g} m, more than 0.9 of the box's height ({case.height:.3g} m)"
        )
    rng = np.random.default_rng(case.seed)
    lo = np.full(dim, 2 * r)
    hi = np.full(dim, case.box_width - 2 * r)
    hi[1] = 2 * r + band  # above a clearance of a radius from the floor
    placed = np.empty((0, dim))
    tries = 0
    while placed.shape[0] < case.count:
        tries += 1
        if tries > 200 * case.count:
            raise ValueError(f"solid_fraction: could not place {case.count} grains without overlap")
        p = rng.uniform(lo, hi)
        if placed.shape[0] and np.min(np.sum((placed - p) ** 2, axis=1)) < (2.02 * r) ** 2:
            continue
        placed = np.vstack([placed, p])
    return placed


def simulate(scene: Scene, run) -> dict:
    """Place the grains, run the scene through ``run`` (``--restart`` honoured) and measure
    the settling velocities over the last 30 % of the steps; returns the summary."""
    case: Case = scene.case
    x = place_grains(case)
    state = GrainState.from_radii(x, 0.5 * case.diameter, case.grain_density)
    sim = CoupledSimulation(scene, run.comm, grains=state)
    sim.initialise()
    band = suspension_height(case)

    def measure(sim, stats):
        fluid_at_grains = sim.sample_fluid()
        y = sim.state.x[:, 1]
        bulk = (y > 0.3 * band) & (y < 0.6 * band)
        return {
            "velocity": -sim.grain_mean(sim.state.v[:, 1]),
            "bulk": -sim.grain_mean(sim.state.v[bulk, 1]),
            "slip": sim.grain_mean(fluid_at_grains.u[:, 1] - sim.state.v[:, 1]),
        }

    series = Series("settling", measure)
    sim.run(run, diagnostics=[StateScalars(), series])
    v = series["velocity"]
    tail = v[int(0.7 * v.size) :]
    slip = series["slip"][int(0.7 * v.size) :]
    v_t = case.predicted_velocity()
    measured = float(tail.mean())
    region = 1.0
    if case.count > 1:
        region = case.solid_fraction
    summary = {
        "terminal_velocity": measured if case.count == 1 else float("nan"),
        "terminal_slip": float(slip.mean()),
        "drag_law_terminal_velocity": v_t,
        "relative_error": measured / v_t - 1 if case.count == 1 else float("nan"),
        "reynolds": reynolds(case.fluid_density, case.diameter, v_t, case.fluid_viscosity),
        "solid_fraction": region if case.count > 1 else 0.0,
        "settling_velocity": measured,
        "steady_spread": float(np.ptp(tail) / max(abs(measured), 1e-300)),
        "count": case.count,
        "grains_removed": sim.removed_total,
    }
    bulk = series["bulk"][int(0.7 * v.size) :]
    if case.count > 1 and bulk.size and np.all(np.isfinite(bulk)):
        summary.update(_hindered(case, float(bulk.mean()), v_t))
    return summary


def _hindered(case: Case, bulk: float, v_t: float) -> dict:
    """The bulk's velocity against the model's closed form, and the exponents n of
    v / v_t = phi^n of each."""
    phi = 1.0 - case.solid_fraction
    closed = hindered_settling_velocity(
        case.drag_law, case.dim, case.diameter, case.grain_density, case.fluid_density,
        case.fluid_viscosity, phi,
    )  # fmt: skip
    return {
        "bulk_settling_velocity": bulk,
        "hindered_settling_velocity": closed,
        "bulk_relative_error": bulk / closed - 1,
        "fitted_exponent": float(np.log(bulk / v_t) / np.log(phi)),
        "model_exponent": float(np.log(closed / v_t) / np.log(phi)),
    }
