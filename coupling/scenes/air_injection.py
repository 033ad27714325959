"""The air-injection scene: air through an inlet at the bottom of a quasi-2D (Hele-Shaw) bed of
polystyrene grains immersed in ethanol (Constant et al. 2021, section 3; docs/model.md).

Ethanol is the first phase (a = 1), air the second. The bottom and the sides are no-slip walls
with the inlet in the middle of the bottom (its own gmsh curve, refined to 0.7 of its width);
the top is an outlet at p = 0 where grains and gas leave. The injected flow rate Q (L/min) is
spread over a depth (``flow_depth``: the gap h, or 1 m for a rate per metre of depth) into a 2D
rate per unit depth; the gap adds the plates' friction 12 mu v / h^2 on the fluid; gas volumes
are the 2D areas times that depth (m^3). The bed
is a dry deposit (``grains.generation.deposit``, ``case.deposit``) in the mesh box.

Presets (``case.preset``; any case value left None comes from the preset, any value given wins):

- ``default``: the paper's materials with grains twenty times larger (mean radius 1e-3 m,
  +-10 %), about 380 grains in a bed 25 mm high, a 60 mm x 100 mm cell with 5 mm cells, a 6.4 mm
  inlet (its cells, 0.7 of its width, are two grain diameters), a 10 mm gap (4.5 of the largest
  grains), 0.06 L/min (Q / h = 1e-4 m^2/s), t_end = 3 s, dt = 2e-3 s, the drag seeing the
  3D-equivalent porosity of the disks (``drag_voidage = "hoomans"``, ``coupling.drag``). Before
  the gas reaches the surface, the liquid it displaces crosses the bed at Q / (h W); where that
  exceeds the bed's minimum fluidisation velocity u_mf the whole bed is lifted as a piston
  instead of being invaded. 2D disks pack to a porosity of about 0.2 and u_mf grows as d^2:
  the default's grains with the 3D-equivalent voidage have u_mf = 2.0e-3 m/s at the deposited
  bed's porosity 0.211 (``coupling.closed_forms``), against Q / (h W) = 1.7e-3 m/s. Plate
  friction (``plate_friction``) does not let the default take smaller grains: a uniform upflow
  unloads the contacts that load the plates, so it lifts a bed at its weight with or without
  them (``tests/test_grains_plates.py``); with grains of 0.5 mm radius (u_mf 3.0e-4 m/s, 5.6
  times below Q / (h W)) and plate friction 0.3, 136 of 1,522 grains were lifted above the bed
  and the mean displacement was 0.62 d by 1.5 s (180 s of wall time).
- ``fine``: mean radius 1e-4 m, about 2,400 grains in a bed 8 mm high in a 12 mm x 24 mm cell,
  1 mm inlet and cells, 1.2e-3 L/min, t_end = 0.3 s, the disks' own porosity in the drag; its
  Q / (h W) is about 280 u_mf: the displaced liquid lifts the whole bed (the tests of dense,
  lifted beds and of remeshing use it).
- ``paper``: the paper's grains (mean radius 0.495e-4 m, +-10 %), polystyrene 1050 kg/m^3,
  ethanol 789 kg/m^3 and 1.2e-3 Pa s, air 1.2 kg/m^3 and 1.8e-5 Pa s, 1 mm inlet, 0.2 L/min,
  t_end = 1.5 s; the paper does not give the cell's size, bed height or gap: a 40 mm x 60 mm
  cell, a 20 mm bed (about 80,000 grains), a 2 mm gap, 1 mm cells and the 3D-equivalent voidage.
  Its flow rate is per metre of depth (``flow_depth = 1``), as a 2D code counts it: read as the
  3D flow through the 2 mm gap, 1.5 s of 0.2 L/min would inject 5 mL, more than the whole cell
  (4.8 mL), and the displaced liquid would cross the bed at 0.042 m/s (36,000 u_mf, the bed
  blown out), where the paper speaks of a low flow rate and shows thin branches; per metre of
  depth it injects 5 mm^2 of gas in 1.5 s, the area of a few branches a few grains wide
  through a 20 mm bed, and the liquid crosses the bed at 8.3e-5 m/s (72 u_mf at the porosity
  0.137 of a seated bed of these grains: about one diameter of motion over 1.5 s).
- ``quick``: the default scene for 20 steps; with ``preset = "fine"`` an 8 mm x 16 mm cell, a
  4 mm bed of grains of mean radius 1.5e-4 m (about 360), 2 mm cells, 20 steps.

``simulate`` runs it with the diagnostics of ``coupling.diagnostics`` (gas balance, invaded
region, emission points, grain displacement, solver counts) and returns the summary.
"""

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

import meshes
from coupling.config import CouplingConfig
from coupling.coupled import CoupledSimulation
from coupling.diagnostics import (
    EmissionPoints,
    Figures,
    GasBalance,
    GrainDisplacement,
    InvadedRegion,
    StepCounts,
)
from coupling.drag import VOIDAGES_2D
from coupling.scene import OutputConfig, Scene, TimeConfig
from fluid import BoundaryCondition, FluidConfig, Phase, TimeScheme
from fluid.validation import check
from grains.config import (
    ContactConfig,
    GaussSeidelConfig,
    GenerationConfig,
    GrainsConfig,
    Material,
    PlatesConfig,
)

#: preset name -> values of every Case field left at None
PRESETS = {
    "default": dict(
        width=0.06,
        height=0.1,
        bed_height=0.025,
        radius=1e-3,
        polydispersity=0.1,
        inlet_width=6.4e-3,
        gap=1e-2,
        flow_rate=0.06,
        t_end=3.0,
        dt=2e-3,
        cell_size=5e-3,
        drag_voidage="hoomans",
        bed_file="",
        contact_sweeps=5000,
        deposit="gravity",
        flow_depth=None,
    ),
    "fine": dict(
        width=0.012,
        height=0.024,
        bed_height=0.008,
        radius=1e-4,
        polydispersity=0.1,
        inlet_width=1e-3,
        gap=2e-3,
        flow_rate=1.2e-3,
        t_end=0.3,
        dt=1e-3,
        cell_size=1e-3,
        drag_voidage="area",
        bed_file="",
        contact_sweeps=200,
        deposit="gravity",
        flow_depth=None,
    ),
    "paper": dict(
        width=0.04,
        height=0.06,
        bed_height=0.02,
        radius=0.495e-4,
        polydispersity=0.1,
        inlet_width=1e-3,
        gap=2e-3,
        flow_rate=0.2,
        t_end=1.5,
        dt=2e-4,
        cell_size=1e-3,
        drag_voidage="hoomans",
        bed_file="out/beds/air_injection_paper.h5",
        contact_sweeps=200,
        deposit="sequential",
        flow_depth=1.0,
    ),
}


@dataclass(frozen=True)
class Case:
    """Attributes (None: the preset's value):
    preset: "default", "fine" or "paper" (the module's text).
    width, height: the cell's size, m; bed_height: target height of the deposited bed, m.
    radius: mean grain radius, m; polydispersity: radii uniform in radius (1 +- this), [0, 0.5).
    grain_density, liquid_density, gas_density: kg/m^3; liquid_viscosity, gas_viscosity: Pa s.
    friction: Coulomb friction between grains and with the walls.
    inlet_width: width of the inlet at the middle of the bottom, m.
    drag_voidage: "hoomans" (the drag sees the 3D-equivalent porosity of the disks, as for a
        Hele-Shaw bed many grains thick) or "area" (the disks' own area porosity, about 0.2
        in a packed bed); coupling.drag's module text.
    flow_rate: injected air, L/min, spread over ``flow_depth``; gap: Hele-Shaw gap, m.
    flow_depth: the depth the flow rate is spread over, m, > 0 (None: the preset's, which is
        the gap in the default and fine presets, the injected 3D flow through the cell, and 1
        in the paper preset, the rate per metre of depth, a 2D code's convention: the
        module's text). Gas volumes are the 2D areas times it.
    t_end: duration, s; dt: fluid step, s; substeps: grain steps per fluid step.
    cell_size: mesh size away from the inlet, m (cells must stay larger than the grains).
    snapshots: number of PNG snapshots (evenly spaced, the last at t_end).
    animation_frames: frames of an animation of the gas fraction with the grains (evenly
        spaced, the last at t_end; ``frame_NNNN.png`` and ``animation.gif``), >= 0 (0: none).
    fluidised_speed: a grain faster than this is counted as fluidised, m/s (None: a tenth of
        the terminal velocity of an isolated mean grain in the liquid, by the drag law).
    emission_gas_fraction: where the gas fraction on the line above the bed exceeds this, gas
        leaves the bed there (emission points), in (0, 1).
    seed: seed of the grain sizes.
    bed_file: the bed file the deposit is read from, or written to when it does not exist
        (``grains.bed_file``; "": none, the deposit is made at every run).
    contact_sweeps: the Gauss-Seidel's cap on sweeps per grain step (``grains.gauss_seidel.
        max_iterations``): 5,000 in the default preset, where the contacts then converge in
        99.7 % of the steps; 200 in the others, for speed: on the paper's grains in a 4 mm cell
        at the paper's rate 5,000 converge in 97.6 % of the steps at three times the wall time
        and lift the bed 30 % further by 1.5 s (docs/performance.md, "The contact cap on the
        paper's grains").
    deposit: how the bed is made (``grains.generation.method``): "gravity" (from a loose
        lattice) in the default and fine presets, "sequential" (grains seated one by one,
        then settled) in the paper preset, whose gravity deposit takes hours.
    plate_friction: Coulomb friction of the grains on the cell's two plates, >= 0 (0: none;
        ``grains.PlatesConfig``); janssen: the plates' normal stress over the grains' mean
        in-plane stress, > 0. The plates then hold the bed over about a Janssen length
        gap / (plate_friction janssen) (a column's; less in a bed), in the deposit as in the
        run.
    """

    preset: Literal["default", "fine", "paper"] = "default"
    width: float | None = None
    height: float | None = None
    bed_height: float | None = None
    radius: float | None = None
    polydispersity: float | None = None
    grain_density: float = 1050.0
    liquid_density: float = 789.0
    liquid_viscosity: float = 1.2e-3
    gas_density: float = 1.2
    gas_viscosity: float = 1.8e-5
    friction: float = 0.3
    inlet_width: float | None = None
    drag_voidage: Literal["area", "hoomans"] | None = None
    flow_rate: float | None = None
    gap: float | None = None
    t_end: float | None = None
    dt: float | None = None
    substeps: int = 1
    cell_size: float | None = None
    snapshots: int = 4
    animation_frames: int = 0
    fluidised_speed: float | None = None
    emission_gas_fraction: float = 0.1
    seed: int = 0
    bed_file: str | None = None
    contact_sweeps: int | None = None
    deposit: Literal["gravity", "sequential"] | None = None
    plate_friction: float = 0.0
    janssen: float = 1.0
    flow_depth: float | None = None

    def __post_init__(self):
        check("preset", self.preset in PRESETS, f"one of {sorted(PRESETS)}", self.preset)
        v = self.values()
        positive = (
            "width", "height", "bed_height", "radius", "grain_density", "liquid_density",
            "liquid_viscosity", "gas_density", "gas_viscosity", "inlet_width", "gap", "t_end",
            "dt", "cell_size",
        )  # fmt: skip
        for name in positive:
            if not (math.isfinite(v[name]) and v[name] > 0):
                raise ValueError(f"{name}: must be > 0 (got {v[name]!r})")
        check("flow_rate", v["flow_rate"] > 0, "> 0 L/min", v["flow_rate"])
        check("contact_sweeps", v["contact_sweeps"] >= 1, ">= 1", v["contact_sweeps"])
        deposit = v["deposit"]
        check("deposit", deposit in ("gravity", "sequential"), "'gravity' or 'sequential'", deposit)
        check("polydispersity", 0 <= v["polydispersity"] < 0.5, "in [0, 0.5)", v["polydispersity"])
        if not v["inlet_width"] < v["width"]:
            raise ValueError(
                f"inlet_width: must be < the cell's width {v['width']!r} m "
                f"(got {v['inlet_width']!r})"
            )
        if not v["bed_height"] <= 0.5 * v["height"]:
            raise ValueError(
                f"bed_height: the bed must fit in the lower half of the cell, <= "
                f"{0.5 * v['height']!r} m, so that the grains are generated inside the domain "
                f"(got {v['bed_height']!r})"
            )
        r_max = v["radius"] * (1 + v["polydispersity"])
        if not 4 * r_max <= v["bed_height"]:
            raise ValueError(
                f"bed_height: must hold at least two layers of grains, >= {4 * r_max!r} m "
                f"(got {v['bed_height']!r})"
            )
        if not v["cell_size"] > 2 * r_max:
            raise ValueError(
                f"cell_size: cells must be larger than the grains' diameter {2 * r_max!r} m "
                f"(got {v['cell_size']!r})"
            )
        check("dt", v["dt"] <= v["t_end"], f"<= t_end = {v['t_end']!r} s", v["dt"])
        if not self.grain_density > self.liquid_density:
            raise ValueError(
                f"grain_density: must be > liquid_density (got {self.grain_density!r})"
            )
        check("gas_density", self.gas_density < self.liquid_density,
              f"< liquid_density = {self.liquid_density!r} kg/m^3", self.gas_density)  # fmt: skip
        check("friction", self.friction >= 0, ">= 0", self.friction)
        check("plate_friction", self.plate_friction >= 0, ">= 0", self.plate_friction)
        depth = v["flow_depth"]
        check("flow_depth", depth is None or (math.isfinite(depth) and depth > 0),
              "> 0 m or None", depth)  # fmt: skip
        check("janssen", self.janssen > 0, "> 0", self.janssen)
        check("substeps", self.substeps >= 1, ">= 1", self.substeps)
        check("snapshots", self.snapshots >= 1, ">= 1", self.snapshots)
        check("animation_frames", self.animation_frames >= 0, ">= 0", self.animation_frames)
        if v["drag_voidage"] not in VOIDAGES_2D:
            raise ValueError(
                f"drag_voidage: must be one of {sorted(VOIDAGES_2D)} (got {v['drag_voidage']!r})"
            )
        if not 0.7 * v["inlet_width"] >= 4 * r_max:
            raise ValueError(
                f"inlet_width: the inlet's cells (0.7 of its width) must be at least two grain "
                f"diameters, inlet_width >= {4 * r_max / 0.7!r} m (got {v['inlet_width']!r})"
            )
        if not v["gap"] >= 2 * r_max:
            raise ValueError(
                f"gap: the grains must fit in the Hele-Shaw gap, >= their largest diameter "
                f"{2 * r_max!r} m (got {v['gap']!r})"
            )
        if not 0 < self.emission_gas_fraction < 1:
            raise ValueError(
                f"emission_gas_fraction: must be in (0, 1) (got {self.emission_gas_fraction!r})"
            )
        if self.fluidised_speed is not None and not self.fluidised_speed > 0:
            raise ValueError(
                f"fluidised_speed: must be > 0 m/s or None (got {self.fluidised_speed!r})"
            )

    def values(self) -> dict:
        """Every parameter, with the preset's values where the case leaves None."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for key, value in PRESETS[self.preset].items():
            if out[key] is None:
                out[key] = value
        return out

    def depth(self) -> float:
        """The depth the flow rate is spread over, m (``flow_depth``, else the gap)."""
        v = self.values()
        return v["gap"] if v["flow_depth"] is None else v["flow_depth"]

    def resolved(self) -> "Case":
        """The same case with every None replaced by the preset's value."""
        return dataclasses.replace(self, **self.values())

    def grain_count(self) -> int:
        """Grains for ``bed_height`` at a 2D packing fraction of 0.8 (disks)."""
        v = self.values()
        p = v["polydispersity"]
        mean_area = math.pi * v["radius"] ** 2 * (1 + p * p / 3)  # <r^2> of a uniform law
        return max(1, int(0.8 * v["width"] * v["bed_height"] / mean_area))

    def terminal_velocity(self) -> float:
        """Terminal velocity of an isolated mean grain in the liquid (the drag law's), m/s."""
        from coupling.closed_forms import terminal_velocity

        d = 2 * self.values()["radius"]
        return terminal_velocity("di_felice", 2, d, self.grain_density, self.liquid_density,
                                 self.liquid_viscosity)  # fmt: skip


def build_scene(case: Case, quick: bool) -> Scene:
    c = case.resolved()
    if quick and c.preset == "default":  # already small: the same scene, 20 steps
        c = dataclasses.replace(c, t_end=min(c.t_end, 20 * c.dt), snapshots=min(c.snapshots, 2))
    elif quick:
        c = dataclasses.replace(
            c,
            width=min(c.width, 0.008),
            height=min(c.height, 0.016),
            bed_height=min(c.bed_height, 0.004),
            radius=max(c.radius, 1.5e-4),
            t_end=min(c.t_end, 20 * c.dt),
            cell_size=max(c.cell_size, 2e-3),
            snapshots=min(c.snapshots, 2),
        )
    r_min, r_max = c.radius * (1 - c.polydispersity), c.radius * (1 + c.polydispersity)
    inlet = BoundaryCondition("inlet", flow_rate=c.flow_rate, unit="L/min", depth=c.depth(),
                              phase="air")  # fmt: skip
    boundaries = {
        "bottom": BoundaryCondition("no_slip"),
        "left": BoundaryCondition("no_slip"),
        "right": BoundaryCondition("no_slip"),
        "top": BoundaryCondition("outlet", phase="ethanol"),
        "inlet": inlet,
    }
    fluid = FluidConfig(
        phases=(
            Phase("ethanol", c.liquid_density, c.liquid_viscosity),
            Phase("air", c.gas_density, c.gas_viscosity),
        ),
        initial_concentration="1",
        boundaries=boundaries,
        time=TimeScheme(adaptive=True, max_halvings=4),
    )
    mesh = meshes.MeshSpec(
        dim=2,
        size=(c.width, c.height),
        cell_size=c.cell_size,
        inlets=(
            meshes.InletSpec(
                name="inlet",
                width=c.inlet_width,
                cell_size=min(0.7 * c.inlet_width, c.cell_size),
                growth=c.cell_size,
            ),
        ),
    )
    grains = GrainsConfig(
        materials=(Material("polystyrene", c.grain_density),),
        contact=ContactConfig(friction=c.friction),
        gauss_seidel=GaussSeidelConfig(tolerance=1e-5, max_iterations=c.contact_sweeps),
        generation=GenerationConfig(
            count=c.grain_count(),
            radius_min=r_min,
            radius_max=r_max,
            seed=c.seed,
            bed_file=c.bed_file,
            method=c.deposit,
        ),
        plates=PlatesConfig(
            friction=c.plate_friction,
            janssen=c.janssen,
            gap=c.gap if c.plate_friction > 0 else None,
        ),
    )
    steps = max(1, round(c.t_end / c.dt))
    times = tuple(c.t_end * (k + 1) / c.snapshots for k in range(c.snapshots))
    return Scene(
        name="air_injection",
        dim=2,
        gravity=(0.0, -9.81),
        case=c,  # resolved: scene.toml records every value
        mesh=mesh,
        fluid=fluid,
        grains=grains,
        # exact_exchange off as in the fluidised-bed demo: the carried drag difference feeds an
        # instability in dense beds (coupling.config.CouplingConfig)
        coupling=CouplingConfig(
            hele_shaw_gap=c.gap, exact_exchange=False, drag_voidage_2d=c.drag_voidage
        ),
        time=TimeConfig(dt=c.dt, t_end=c.t_end, grain_substeps=c.substeps),
        output=OutputConfig(
            history_every=max(1, steps // 300),
            fields_every=max(1, steps // c.snapshots),
            png_times=times,
        ),  # fmt: skip
    )


def _gather_triangles(fluid):
    """Every owned cell's vertex coordinates (n, 3, 2) and gas fraction (n, 3) on rank 0."""
    a = fluid.a
    Q = a.function_space
    mesh = fluid.mesh
    n_cells = mesh.topology.index_map(2).size_local
    dofs = Q.dofmap.list[:n_cells]
    coords = Q.tabulate_dof_coordinates()[:, :2]
    tri = coords[dofs]
    gas = 1.0 - a.x.array[dofs]
    comm = fluid.comm
    tris, gases = comm.gather(tri, root=0), comm.gather(gas, root=0)
    if comm.rank != 0:
        return None, None
    return np.concatenate(tris), np.concatenate(gases)


def _draw_gas_and_grains(ax, tri, gas, grains):
    """The gas fraction 1 - a as a colour map on the mesh's triangles ``tri`` (n, 3, 2) and the
    grains (centres, radii) as disks at their true size; returns the colour map's image."""
    from matplotlib.collections import EllipseCollection
    from matplotlib.tri import Triangulation

    points = tri.reshape(-1, 2)
    triangulation = Triangulation(
        points[:, 0], points[:, 1], np.arange(points.shape[0]).reshape(-1, 3)
    )
    image = ax.tripcolor(triangulation, np.clip(gas.ravel(), 0, 1), shading="gouraud",
                         cmap="Blues_r", vmin=0.0, vmax=1.0)  # fmt: skip
    x, r = grains
    disks = EllipseCollection(
        2 * r, 2 * r, np.zeros(r.size), units="xy", offsets=x,
        offset_transform=ax.transData, facecolors="#d9822b", edgecolors="none", alpha=0.85,
    )  # fmt: skip
    ax.add_collection(disks)
    return image


def snapshot(run, sim, label: str, bed_top: float, name: str = "snapshot") -> None:
    """In the style of the paper's Figure 1: the gas fraction 1 - a as a colour map on the
    mesh, the grains as disks at their true size, the initial bed surface ``bed_top`` (m)
    dotted; saved through ``run`` as ``<name>_<label>.png``. Collective."""
    case = sim.scene.case
    tri, gas = _gather_triangles(sim.fluid)
    grains = sim.grains_on_root(sim.state.x, sim.state.r)
    if run.comm.rank != 0:
        return
    import matplotlib.pyplot as plt

    lo, hi = sim.scene.mesh.lower, sim.scene.mesh.upper
    aspect = (hi[1] - lo[1]) / (hi[0] - lo[0])
    fig, ax = plt.subplots(figsize=(4.2, 4.2 * aspect * 0.9 + 0.6))
    image = _draw_gas_and_grains(ax, tri, gas, grains)
    ax.axhline(bed_top, color="k", lw=0.5, ls=":")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"air injection, {case.flow_rate:g} L/min: t = {sim.t:.3f} s")
    fig.colorbar(image, ax=ax, label="gas fraction 1 - a", shrink=0.8)
    run.save_png(f"{name}_{label}", fig, show=name != "frame")


def surface_profile(x, r, lower: float, upper: float, width: float):
    """The bed's top, m: in columns of ``width`` (m) from ``lower`` to ``upper``, the highest
    grain top y + r of each (NaN where a column holds no grain); returns (column middles,
    tops)."""
    n = max(1, int(np.ceil((upper - lower) / width)))
    column = np.clip(((x[:, 0] - lower) / width).astype(np.int64), 0, n - 1)
    tops = np.full(n, -np.inf)
    np.maximum.at(tops, column, x[:, 1] + r)
    tops[~np.isfinite(tops)] = np.nan
    return lower + (np.arange(n) + 0.5) * width, tops


def surface_figure(run, sim, emission, displacement, bed_top: float) -> None:
    """In the style of the paper's Figure 2: the upper part of the bed at the end of the run
    (gas fraction and grains at their true size), its surface profile there and at the start
    (``displacement``'s initial grains), the initial surface ``bed_top`` (m), and the places
    where gas left the bed (``emission``: open triangles where it ever did, filled where it
    does at the end); saved as ``bed_surface.png``. Collective."""
    tri, gas = _gather_triangles(sim.fluid)
    emitted = emission.summary(sim)  # collective
    grains = sim.grains_on_root(sim.state.x, sim.state.r)
    start = sim.grains_on_root(displacement.x0, displacement.r0)
    column = 4.0 * sim.grain_mean(displacement.r0)
    if run.comm.rank != 0:
        return
    import matplotlib.pyplot as plt

    lo, hi = sim.scene.mesh.lower, sim.scene.mesh.upper
    depth = bed_top - lo[1]
    y_line = emission.line[0, 1]
    y_lo = lo[1] + 0.5 * depth
    y_hi = min(hi[1], max(bed_top + 0.5 * depth, y_line + 0.1 * depth))
    aspect = (y_hi - y_lo) / (hi[0] - lo[0])
    fig, ax = plt.subplots(figsize=(6.0, 6.0 * aspect + 1.2))
    image = _draw_gas_and_grains(ax, tri, gas, grains)
    for (x, r), style, label in (
        (start, ":", "surface at t = 0"),
        (grains, "-", f"surface at t = {sim.t:.3f} s"),
    ):
        middles, tops = surface_profile(x, r, lo[0], hi[0], column)
        ax.plot(middles, tops, "k" + style, lw=0.8, label=label)
    ax.axhline(bed_top, color="0.4", lw=0.5, ls="--", label="initial surface (the bed's top)")
    ever, now = emitted["emission_x"], emitted["emission_x_final"]
    ax.plot(ever, np.full(len(ever), y_line), "v", mfc="none", mec="crimson", ms=8,
            label=f"gas left the bed ({len(ever)})")  # fmt: skip
    ax.plot(now, np.full(len(now), y_line), "v", color="crimson", ms=8,
            label=f"gas leaves it at the end ({len(now)})")  # fmt: skip
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(y_lo, y_hi)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"the bed's surface at t = {sim.t:.3f} s")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    fig.colorbar(image, ax=ax, label="gas fraction 1 - a", shrink=0.8)
    run.save_png("bed_surface", fig)


def write_animation(folder, name: str = "animation.gif", frame_seconds: float = 0.2) -> None:
    """``name`` (a GIF) in ``folder`` from its ``frame_NNNN.png`` files in order, each frame
    shown ``frame_seconds`` (s) and scaled to the first one's size; none without frames. A
    restarted run's folder holds the frames from its restart on, and so does its animation.
    Pillow comes with matplotlib."""
    from pathlib import Path

    from PIL import Image

    images = []
    for path in sorted(Path(folder).glob("frame_*.png")):
        with Image.open(path) as image:
            images.append(image.convert("RGB"))
    if not images:
        return
    size = images[0].size
    images = [im if im.size == size else im.resize(size) for im in images]
    images[0].save(Path(folder) / name, save_all=True, append_images=images[1:],
                   duration=int(1000 * frame_seconds), loop=0)  # fmt: skip


def diagnostics(case: "Case") -> list:
    """The run's diagnostics, in the order of their history columns."""
    return [
        GasBalance(case.depth(), flow_rate=case.flow_rate),
        EmissionPoints(case.emission_gas_fraction),
        StepCounts(),
        InvadedRegion(case.depth()),
        GrainDisplacement(
            case.fluidised_speed or 0.1 * case.terminal_velocity(), 2 * case.radius
        ),  # fmt: skip
    ]


def simulate(scene: Scene, run, draw=snapshot) -> dict:
    """Run the scene through ``run`` (a ``coupling.outputs.Run``; ``--restart`` honoured);
    returns the summary. ``draw(run, sim, label, bed_top)`` draws the PNG snapshots at the start
    and at ``scene.output.png_times`` (``bed_top``: the initial bed surface, m); with any
    ``draw`` the run also writes ``bed_surface.png`` and, with ``case.animation_frames``, the
    frames (``snapshot``'s) and ``animation.gif``. None: no figures at all."""
    case: Case = scene.case.resolved()
    sim = CoupledSimulation(scene, run.comm)
    measures = diagnostics(case)
    figures = []
    if draw is not None:
        invaded = measures[3]

        def at(run, sim, label):
            draw(run, sim, label, invaded.bed_top)

        figures.append(Figures(scene.output.png_times, at))
        frames = case.animation_frames
        if frames:
            t_end = scene.time.t_end
            times = np.array([t_end * (k + 1) / frames for k in range(frames)])

            def frame(run, sim, label):
                # the frame times this step reached: an index that restarts keep
                index = int(np.count_nonzero(times <= sim.t + 1e-9 * scene.time.dt))
                snapshot(run, sim, f"{index:04d}", invaded.bed_top, name="frame")

            figures.append(Figures(times.tolist(), frame, name="animation_frames"))
    result = sim.run(run, diagnostics=measures + figures, failure="stop")
    emission, invaded, displacement = measures[1], measures[3], measures[4]
    animation = None
    if draw is not None:
        surface_figure(run, sim, emission, displacement, invaded.bed_top)
        if case.animation_frames:
            animation = "animation.gif"
            if run.comm.rank == 0:
                write_animation(run.out, animation)
    lo, hi = scene.mesh.lower, scene.mesh.upper
    bed_top = invaded.bed_top
    n0, solid0 = displacement.initial_grains, displacement.initial_area
    finite_grains = sim.grain_sum(int(np.isfinite(sim.state.x).all())) == sim.grain_sum(1)
    n_final = sim.grain_count
    return {
        "preset": case.preset,
        "flow_rate_L_per_min": case.flow_rate,
        "flow_depth": case.depth(),
        "steps": result["steps"],
        "failure": result["failure"],
        "t_end": sim.t,
        "bed_top": bed_top,
        # the disks' area porosity of the initial bed below bed_top
        "bed_porosity": 1.0 - solid0 / ((hi[0] - lo[0]) * (bed_top - lo[1])),
        **{k: v for k, v in result.items() if k not in ("steps", "t", "failure")},
        "grains_initial": n0,
        "grains_final": n_final,
        "grains_removed": sim.removed_total,
        "grains_through_walls": sim.removed_through_walls,
        "grains_conserved": n0 == n_final + sim.removed_total and sim.removed_through_walls == 0,
        "finite": bool(np.isfinite(sim.fluid.v.x.array).all() and finite_grains),
        "momentum_defect": sim.diagnostics().get("momentum_defect", float("nan")),
        # mesh adaptation (--set adapt.every=N ...): remeshes and the worst relative change of
        # integral(a phi) across one (after the interface correction)
        "remeshes": sim.remeshes,
        "remesh_aphi_error_max": max((r["aphi_error"] for r in sim.remesh_log), default=0.0),
        "animation": animation,
    }
