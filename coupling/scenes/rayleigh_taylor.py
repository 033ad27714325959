"""The Rayleigh–Taylor scene of Tryggvason (1988): a heavy fluid above a light one in a box of
width d and height 4d, the interface y = 2d + 0.1 d cos(2 pi x / d), density ratio 3, Re = 1000,
free-slip sides, no-slip top and bottom; the fluids alone (no grains).

The time step is the case's CFL number over the cell size at the free-fall velocity scale
sqrt(g d), reduced further when the flow is faster (``FluidSolver.suggest_dt``). ``simulate``
records the tip positions of the a = 0.5 crossing (y from the bottom) after every step.
"""

import math
from dataclasses import dataclass

from coupling.coupled import CoupledSimulation
from coupling.diagnostics.interface import InterfaceCurves
from coupling.scene import OutputConfig, Scene, TimeConfig
from fluid import BoundaryCondition, FluidConfig, Phase
from fluid.interface import interface_points
from fluid.validation import check
from meshes import MeshSpec


@dataclass(frozen=True)
class Case:
    """Tryggvason's set-up.

    Attributes:
        width: d, m. gravity: |g|, m/s^2. light_density: kg/m^3 (the heavy one is 3x).
        density_ratio: heavy / light, > 1. reynolds: rho_heavy g^1/2 d^3/2 / mu.
        cells_across: cells across the width. t_end: end time in units of sqrt(d / g).
        cfl: target Courant number of the adaptive step.
    """

    width: float = 1.0
    gravity: float = 9.81
    light_density: float = 1.0
    density_ratio: float = 3.0
    reynolds: float = 1000.0
    cells_across: int = 32
    t_end: float = 2.5
    cfl: float = 0.5

    def __post_init__(self):
        for name in ("width", "gravity", "light_density", "reynolds", "t_end", "cfl"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0 (got {getattr(self, name)!r})")
        check("density_ratio", self.density_ratio > 1, "> 1", self.density_ratio)
        check("cells_across", self.cells_across >= 4, ">= 4", self.cells_across)

    @property
    def time_unit(self) -> float:
        return math.sqrt(self.width / self.gravity)


def build_scene(case: Case, quick: bool) -> Scene:
    d, g = case.width, case.gravity
    n = 8 if quick else case.cells_across
    heavy = case.density_ratio * case.light_density
    mu = heavy * math.sqrt(g) * d**1.5 / case.reynolds
    width = 0.5 * d / n
    fluid = FluidConfig(
        phases=(Phase("heavy", heavy, mu), Phase("light", case.light_density, mu)),
        initial_concentration=f"0.5*(1 + tanh((y - {2 * d} - {0.1 * d}*cos(2*pi*x/{d}))/{width}))",
        boundaries={
            "bottom": BoundaryCondition("no_slip"),
            "top": BoundaryCondition("no_slip"),
            "left": BoundaryCondition("free_slip"),
            "right": BoundaryCondition("free_slip"),
        },
    )
    t_end = (0.5 if quick else case.t_end) * case.time_unit
    dt = case.cfl * (d / n) / math.sqrt(g * d)
    return Scene(
        name="rayleigh_taylor",
        dim=2,
        gravity=(0.0, -g),
        case=case,
        mesh=MeshSpec(dim=2, size=(d, 4 * d), cell_size=d / n),
        fluid=fluid,
        time=TimeConfig(dt=dt, t_end=t_end),
        output=OutputConfig(history_every=1, fields_every=0 if quick else 20, grains=False),
    )


class Tips(InterfaceCurves):
    """The bubble tip (highest) and spike tip (lowest) of the a = 0.5 crossing (m, with their
    times, s), the drift of the heavy phase's volume and the range of a. Collective."""

    name = "tips"
    CURVES = ("bubble_tip", "spike_tip")
    DRIFT_KEY = "heavy_phase_drift"

    def points(self, sim) -> dict[str, list[float]]:
        y = interface_points(sim.fluid.a)[:, 1]
        return {"bubble_tip": [sim.t, float(y.max())], "spike_tip": [sim.t, float(y.min())]}

    def columns(self, sim, stats, lo, hi) -> dict[str, float]:
        return {
            "dt": stats.dt, "bubble_tip": self.curves["bubble_tip"][-1][1],
            "spike_tip": self.curves["spike_tip"][-1][1], "a_min": lo, "a_max": hi,
            "max_speed": sim.fluid.max_speed(), "newton_its": stats.fluid.newton_its,
        }  # fmt: skip


def simulate(scene: Scene, run) -> dict:
    """Step the fluids with the CFL-limited step to ``t_end``; returns the summary."""
    sim = CoupledSimulation(scene, run.comm)

    def cfl_step(sim):
        return sim.fluid.suggest_dt(scene.time.dt)

    result = sim.run(run, diagnostics=[Tips()], step_size=cfl_step)
    out = {k: result[k] for k in ("bubble_tip", "spike_tip")}
    out["time_unit_s"] = scene.case.time_unit
    keys = ("a_extremes", "heavy_phase_drift", "steps")
    return out | {k: result[k] for k in keys}
