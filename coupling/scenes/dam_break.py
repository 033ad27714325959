"""The dam-break scene of Martin & Moyce (1952): a water column of width a and height 2a
against the left wall of a tank of air collapses under gravity; the fluids alone (no grains).

A gmsh rectangle of the tank, a sharp (one-cell) initial interface, the adaptive step from the
CFL target; ``simulate`` reads the front Z = x_front / a against T = t sqrt(2 g / a) and the
height at the wall H = h / (2a) against tau = t sqrt(g / a) from the a = 0.5 crossings after
every step.
"""

import math
from dataclasses import dataclass

from coupling.coupled import CoupledSimulation
from coupling.diagnostics.interface import InterfaceCurves
from coupling.scene import OutputConfig, Scene, TimeConfig
from fluid import BoundaryCondition, FluidConfig, Phase, TimeScheme
from fluid.interface import interface_points
from fluid.validation import check
from meshes import MeshSpec


@dataclass(frozen=True)
class Case:
    """Column and tank.

    Attributes:
        a: column width, m (height 2a). tank_length: in units of a, >= 5.
        tank_height: in units of a, > 2. cells_per_a: cells across the column width.
        t_end: end time in units of sqrt(a / g). cfl: target Courant number.
    """

    a: float = 0.05
    tank_length: float = 5.0
    tank_height: float = 3.0
    cells_per_a: int = 16
    t_end: float = 3.0
    cfl: float = 0.4

    def check_scene(self, scene) -> None:
        """The water column (a x 2a against the left wall) must fit in the scene's tank."""
        width, height = scene.mesh.size
        check("mesh.size", width > self.a and height > 2 * self.a,
              f"a tank larger than the water column {self.a!r} x {2 * self.a!r} m",
              scene.mesh.size)  # fmt: skip

    def __post_init__(self):
        check("a", self.a > 0, "> 0 m", self.a)
        if not self.tank_length >= 5:
            raise ValueError(
                f"tank_length: must be >= 5 (column widths) (got {self.tank_length!r})"
            )
        check("tank_height", self.tank_height > 2, "> 2 (column widths)", self.tank_height)
        check("cells_per_a", self.cells_per_a >= 4, ">= 4", self.cells_per_a)
        for name in ("t_end", "cfl"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0 (got {getattr(self, name)!r})")


G = 9.81


def build_scene(case: Case, quick: bool) -> Scene:
    a = case.a
    n = 6 if quick else case.cells_per_a
    fluid = FluidConfig(
        phases=(Phase("water", 1000.0, 1e-3), Phase("air", 1.2, 1.8e-5)),
        initial_concentration=f"where((x <= {a}) & (y <= {2 * a}), 1.0, 0.0)",
        boundaries={
            name: BoundaryCondition("free_slip") for name in ("bottom", "top", "left", "right")
        },
        time=TimeScheme(adaptive=True, cfl_target=case.cfl),
    )
    t_end = (0.6 if quick else case.t_end) * math.sqrt(a / G)
    h = a / n
    return Scene(
        name="dam_break",
        dim=2,
        gravity=(0.0, -G),
        case=case,
        mesh=MeshSpec(dim=2, size=(case.tank_length * a, case.tank_height * a), cell_size=h),
        fluid=fluid,
        time=TimeConfig(dt=case.cfl * h / math.sqrt(2 * G * 2 * a), t_end=t_end),
        output=OutputConfig(history_every=1, fields_every=0 if quick else 20, grains=False),
    )


class FrontAndHeight(InterfaceCurves):
    """The water front Z and the wall height H (non-dimensional, with their non-dimensional
    times), the water volume's drift and the range of a. Collective."""

    name = "front_and_height"
    CURVES = ("front", "column_height")
    DRIFT_KEY = "water_drift"

    def points(self, sim) -> dict[str, list[float]]:
        a, h = sim.scene.case.a, sim.scene.mesh.cell_size
        points = interface_points(sim.fluid.a)
        x_front = float(points[:, 0].max())
        at_wall = points[points[:, 0] <= 0.5 * h]
        wall_height = float(at_wall[:, 1].max()) if len(at_wall) else float("nan")
        return {
            "front": [sim.t * math.sqrt(2 * G / a), x_front / a],
            "column_height": [sim.t * math.sqrt(G / a), wall_height / (2 * a)],
        }

    def columns(self, sim, stats, lo, hi) -> dict[str, float]:
        return {
            "dt": stats.dt, "front": self.curves["front"][-1][1],
            "column_height": self.curves["column_height"][-1][1], "a_min": lo, "a_max": hi,
            "newton_its": stats.fluid.newton_its, "failures": stats.fluid.failures,
        }  # fmt: skip


def simulate(scene: Scene, run) -> dict:
    """Step the fluids with the CFL-limited step to ``t_end``; returns the summary."""
    sim = CoupledSimulation(scene, run.comm)

    def cfl_step(sim):
        return sim.fluid.suggest_dt(scene.time.dt)

    result = sim.run(run, diagnostics=[FrontAndHeight()], step_size=cfl_step)
    keys = ("front", "column_height", "a_extremes", "water_drift", "steps")
    return {k: result[k] for k in keys}
