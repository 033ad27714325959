"""The sparging scene: air through an inlet at the bottom of a 3D column of spheres immersed in
water (the real geometry of soil sparging and of gas escaping a seabed, without the Hele-Shaw
plates of ``air_injection``).

A square column (``width`` x ``width`` in x and z, ``height`` in y, gravity along -y) holds a
bed of glass spheres deposited under gravity (``grains.generation``, seeded) to about
``bed_height``; the liquid fills it, its top is an outlet at the liquid's pressure, the other
walls are no-slip. Air enters at ``flow_rate`` (L/min, a true volume rate) through a square
inlet of side ``inlet_width`` in the middle of the bottom. The grains (r = ``radius``, 1 mm,
twenty times the paper's) see the fluid through the porosity and the drag of the spheres' own
voidage. The cells (3.3 mm, 1.5 diameters) are as small as the porosity allows: a node on a
vertical edge of the column holds a quarter of a cell's volume, and with 2.5 mm cells a sphere in a
corner gave such a node more solid than its volume (a porosity of -0.48, mended by moving the
solid to its neighbours, and a fluid step that failed at t = 0).

``simulate`` writes the air-injection outputs in 3D: the fields for ParaView (``fields/``), the
grains (``grains.h5``), vertical slices through the inlet as PNG (gas fraction, and the grains
the plane cuts, at their cut radius), the gas balance (``coupling.diagnostics.GasBalance``:
3D volumes), the invaded region (volume, height and width below the bed surface), the
emission points on the bed surface (``EmissionPatches``: patches of a horizontal plane above
the bed where gas crosses it), the grains' displacement and the solver counts.

``quick``: a 13.2 mm column, an 8 mm bed (197 spheres), 8 steps.
"""

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

import meshes
from coupling.config import CouplingConfig
from coupling.coupled import CoupledSimulation
from coupling.diagnostics import (
    EmissionPatches,
    Figures,
    GasBalance,
    GrainDisplacement,
    InvadedRegion,
    StepCounts,
)
from coupling.scene import OutputConfig, Scene, TimeConfig
from fluid import BoundaryCondition, FluidConfig, Phase, TimeScheme
from fluid.validation import check
from grains.config import (
    ContactConfig,
    GaussSeidelConfig,
    GenerationConfig,
    GrainsConfig,
    Material,
)

#: the packing fraction a deposit of spheres reaches (random close packing, about)
SPHERE_PACKING = 0.6


@dataclass(frozen=True)
class Case:
    """Attributes (SI units; ``flow_rate`` in L/min):
    width: the column's side in x and z, m; height: its height, m.
    bed_height: the bed's height (the grain count fills it at a packing of 0.6), m, at most
        half the column.
    radius: mean grain radius, m; polydispersity: radii uniform in radius (1 -+ p).
    grain_density, liquid_density, gas_density: kg/m^3; liquid_viscosity, gas_viscosity: Pa s.
    friction: grain-grain and grain-wall friction coefficient.
    inlet_width: the side of the square inlet, m; flow_rate: injected air, L/min.
    t_end, dt: simulated time and fluid step, s; substeps: grain steps per fluid step.
    cell_size: mesh cell size, m (larger than a grain's diameter).
    snapshots: slice figures over the run; emission_gas_fraction: the gas fraction above which
        a point of the plane over the bed counts as gas leaving it.
    contact_sweeps: the Gauss-Seidel's sweep cap; seed: the deposit's draw.
    """

    width: float = 0.02
    height: float = 0.04
    bed_height: float = 0.012
    radius: float = 1e-3
    polydispersity: float = 0.1
    grain_density: float = 2500.0
    liquid_density: float = 1000.0
    liquid_viscosity: float = 1e-3
    gas_density: float = 1.2
    gas_viscosity: float = 1.8e-5
    friction: float = 0.3
    inlet_width: float = 5e-3
    flow_rate: float = 0.1
    t_end: float = 1.0
    dt: float = 2e-3
    substeps: int = 1
    cell_size: float = 3.3e-3
    snapshots: int = 4
    emission_gas_fraction: float = 0.1
    contact_sweeps: int = 5000
    seed: int = 0

    def __post_init__(self):
        positive = (
            "width", "height", "bed_height", "radius", "grain_density", "liquid_density",
            "liquid_viscosity", "gas_density", "gas_viscosity", "inlet_width", "flow_rate",
            "t_end", "dt", "cell_size",
        )  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            check(name, math.isfinite(value) and value > 0, "> 0", value)
        check("polydispersity", 0 <= self.polydispersity < 0.5, "in [0, 0.5)", self.polydispersity)
        r_max = self.radius * (1 + self.polydispersity)
        check("bed_height", 4 * r_max <= self.bed_height <= 0.5 * self.height,
              f"in [{4 * r_max!r}, {0.5 * self.height!r}] m (two layers of grains, at most "
              "half the column)", self.bed_height)  # fmt: skip
        check("cell_size", 2 * r_max < self.cell_size <= 0.25 * self.width,
              f"in ({2 * r_max!r}, {0.25 * self.width!r}] m (larger than a grain's diameter, "
              "four cells across)", self.cell_size)  # fmt: skip
        check("inlet_width", self.inlet_width < self.width, f"< width = {self.width!r} m",
              self.inlet_width)  # fmt: skip
        check("grain_density", self.grain_density > self.liquid_density,
              f"> liquid_density = {self.liquid_density!r} kg/m^3", self.grain_density)  # fmt: skip
        check("gas_density", self.gas_density < self.liquid_density,
              f"< liquid_density = {self.liquid_density!r} kg/m^3", self.gas_density)  # fmt: skip
        check("friction", self.friction >= 0, ">= 0", self.friction)
        check("dt", self.dt <= self.t_end, f"<= t_end = {self.t_end!r} s", self.dt)
        check("substeps", self.substeps >= 1, ">= 1", self.substeps)
        check("snapshots", self.snapshots >= 1, ">= 1", self.snapshots)
        check("emission_gas_fraction", 0 < self.emission_gas_fraction < 1, "in (0, 1)",
              self.emission_gas_fraction)  # fmt: skip
        check("contact_sweeps", self.contact_sweeps >= 1, ">= 1", self.contact_sweeps)

    def grain_count(self) -> int:
        """Spheres for ``bed_height`` at the packing fraction ``SPHERE_PACKING``."""
        p = self.polydispersity
        mean_volume = 4.0 / 3.0 * math.pi * self.radius**3 * (1 + p * p)  # <r^3>, uniform law
        bed = self.width * self.width * self.bed_height
        return max(1, int(SPHERE_PACKING * bed / mean_volume))

    def inlet_speed(self) -> float:
        """The injected air's mean speed through the inlet, m/s."""
        return self.flow_rate * 1e-3 / 60.0 / self.inlet_width**2


def build_scene(case: Case, quick: bool) -> Scene:
    c = case
    if quick:
        c = dataclasses.replace(
            c, width=min(c.width, 0.0132), height=min(c.height, 0.03),
            bed_height=min(c.bed_height, 0.008), t_end=min(c.t_end, 8 * c.dt),
            snapshots=min(c.snapshots, 2),
        )  # fmt: skip
    r_min, r_max = c.radius * (1 - c.polydispersity), c.radius * (1 + c.polydispersity)
    boundaries = {name: BoundaryCondition("no_slip") for name in meshes.SIDE_NAMES[3]}
    boundaries["top"] = BoundaryCondition("outlet", phase="water")
    boundaries["inlet"] = BoundaryCondition("inlet", flow_rate=c.flow_rate, unit="L/min",
                                            phase="air")  # fmt: skip
    fluid = FluidConfig(
        phases=(
            Phase("water", c.liquid_density, c.liquid_viscosity),
            Phase("air", c.gas_density, c.gas_viscosity),
        ),
        initial_concentration="1",
        boundaries=boundaries,
        time=TimeScheme(adaptive=True, max_halvings=4),
    )
    mesh = meshes.MeshSpec(
        dim=3,
        size=(c.width, c.height, c.width),
        cell_size=c.cell_size,
        inlets=(meshes.InletSpec(name="inlet", width=c.inlet_width, cell_size=c.cell_size),),
    )
    grains = GrainsConfig(
        materials=(Material("glass", c.grain_density),),
        contact=ContactConfig(friction=c.friction),
        gauss_seidel=GaussSeidelConfig(tolerance=1e-5, max_iterations=c.contact_sweeps),
        generation=GenerationConfig(
            count=c.grain_count(), radius_min=r_min, radius_max=r_max, seed=c.seed,
            method="gravity",
        ),
    )  # fmt: skip
    steps = max(1, round(c.t_end / c.dt))
    return Scene(
        name="sparging",
        dim=3,
        gravity=(0.0, -9.81, 0.0),
        case=c,
        mesh=mesh,
        fluid=fluid,
        grains=grains,
        # exact_exchange off as in the air injection (coupling.config.CouplingConfig)
        coupling=CouplingConfig(exact_exchange=False),
        time=TimeConfig(dt=c.dt, t_end=c.t_end, grain_substeps=c.substeps),
        output=OutputConfig(
            history_every=max(1, steps // 300),
            fields_every=max(1, steps // c.snapshots),
            png_times=tuple(c.t_end * (k + 1) / c.snapshots for k in range(c.snapshots)),
        ),
    )


def diagnostics(case: Case, diameter: float) -> list:
    """The run's diagnostics, in the order of their history columns."""
    return [
        GasBalance(1.0, flow_rate=case.flow_rate),
        EmissionPatches(case.emission_gas_fraction),
        StepCounts(),
        InvadedRegion(1.0),
        GrainDisplacement(0.1 * case.inlet_speed(), diameter),
    ]


def vertical_slice(sim, axis: int, points: int = 120):
    """The gas fraction on the vertical plane through the column's middle normal to ``axis``
    (0: x, the plane y-z; 2: z, the plane x-y), on a grid of ``points`` across: (the plane's
    horizontal and vertical coordinates (m), gas (ny, nx)). Collective."""
    from coupling.locate import GrainLocator
    from coupling.sample import sample_field

    lo, hi = np.array(sim.scene.mesh.lower), np.array(sim.scene.mesh.upper)
    across = 2 if axis == 0 else 0
    h = (hi[across] - lo[across]) / points
    us = lo[across] + (np.arange(points) + 0.5) * h
    ys = lo[1] + (np.arange(int(np.ceil((hi[1] - lo[1]) / h))) + 0.5) * h
    uu, yy = np.meshgrid(us, ys)
    grid = np.zeros((uu.size, 3))
    grid[:, across], grid[:, 1], grid[:, axis] = uu.ravel(), yy.ravel(), 0.5 * (lo + hi)[axis]
    locator = GrainLocator(sim.fluid.mesh)
    gas = 1.0 - sample_field(locator, locator.locate(grid), sim.fluid.a)
    return us, ys, gas.reshape(uu.shape)


def slices(run, sim, label: str, bed_top: float) -> None:
    """The gas fraction on the two vertical mid-planes (x-y and z-y) with the grains they cut,
    drawn at their cut radius sqrt(r^2 - d^2), and the initial bed surface ``bed_top`` (m)
    dotted; saved through ``run`` as ``slices_<label>.png``. Collective."""
    cuts = [vertical_slice(sim, axis) for axis in (2, 0)]
    x, r = sim.grains_on_root(sim.state.x, sim.state.r)
    if run.comm.rank != 0:
        return
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection

    lo, hi = np.array(sim.scene.mesh.lower), np.array(sim.scene.mesh.upper)
    middle = 0.5 * (lo + hi)
    aspect = (hi[1] - lo[1]) / (hi[0] - lo[0])
    fig, axes = plt.subplots(1, 2, figsize=(7.0, 2.6 * aspect + 1.0), sharey=True)
    for ax, axis, (us, ys, gas) in zip(axes, (2, 0), cuts, strict=True):
        across = 2 if axis == 0 else 0
        h = 0.5 * (us[1] - us[0])
        image = ax.imshow(np.clip(gas, 0, 1), origin="lower", cmap="Blues_r", vmin=0, vmax=1,
                          extent=(us[0] - h, us[-1] + h, ys[0] - h, ys[-1] + h))  # fmt: skip
        d = np.abs(x[:, axis] - middle[axis])
        cut = d < r
        radius = np.sqrt(r[cut] ** 2 - d[cut] ** 2)
        disks = EllipseCollection(
            2 * radius, 2 * radius, np.zeros(radius.size), units="xy",
            offsets=np.c_[x[cut, across], x[cut, 1]], offset_transform=ax.transData,
            facecolors="#d9822b", edgecolors="none", alpha=0.85,
        )  # fmt: skip
        ax.add_collection(disks)
        ax.axhline(bed_top, color="k", lw=0.5, ls=":")
        name = "xyz"[across]
        ax.set_xlabel(f"{name} (m)")
        ax.set_title(f"plane {name}-y, {'xyz'[axis]} = {middle[axis]:.3g} m", fontsize=9)
        ax.set_aspect("equal")
        ax.locator_params(axis="x", nbins=4)
    axes[0].set_ylabel("y (m)")
    fig.suptitle(f"sparging, {sim.scene.case.flow_rate:g} L/min: t = {sim.t:.3f} s")
    fig.colorbar(image, ax=axes, label="gas fraction 1 - a", shrink=0.8)
    run.save_png(f"slices_{label}", fig)


def simulate(scene: Scene, run, draw=slices) -> dict:
    """Run the scene through ``run`` (a ``coupling.outputs.Run``; ``--restart`` honoured);
    returns the summary. ``draw(run, sim, label, bed_top)`` draws the slices at the start and
    at ``scene.output.png_times``; None: no figures."""
    case: Case = scene.case
    sim = CoupledSimulation(scene, run.comm)
    measures = diagnostics(case, 2 * case.radius)
    invaded = measures[3]
    figures = []
    if draw is not None:

        def at(run, sim, label):
            draw(run, sim, label, invaded.bed_top)

        figures.append(Figures(scene.output.png_times, at))
    result = sim.run(run, diagnostics=measures + figures, failure="stop")
    displacement = measures[4]
    lo, hi = np.array(scene.mesh.lower), np.array(scene.mesh.upper)
    solid = sim.grain_sum(float(np.sum(4.0 / 3.0 * np.pi * displacement.r0**3)))
    base = (hi[0] - lo[0]) * (hi[2] - lo[2])
    finite = sim.grain_sum(int(np.isfinite(sim.state.x).all())) == sim.grain_sum(1)
    n0 = displacement.initial_grains
    return {
        "flow_rate_L_per_min": case.flow_rate,
        "inlet_speed": case.inlet_speed(),
        "steps": result["steps"],
        "failure": result["failure"],
        "t_end": sim.t,
        "bed_top": invaded.bed_top,
        "bed_porosity": 1.0 - solid / (base * (invaded.bed_top - lo[1])),
        **{k: v for k, v in result.items() if k not in ("steps", "t", "failure")},
        "grains_initial": n0,
        "grains_final": sim.grain_count,
        "grains_removed": sim.removed_total,
        "grains_conserved": n0 == sim.grain_count + sim.removed_total,
        "finite": bool(np.isfinite(sim.fluid.v.x.array).all() and finite),
        "momentum_defect": sim.diagnostics().get("momentum_defect", float("nan")),
    }
