"""The fluidised-bed scene: a bed of grains deposited on a porous floor, crossed by a uniform
upward flow whose superficial velocity U grows linearly in time after the bed has settled in the
liquid at rest.

The bed comes from ``grains.generation.deposit`` (dry gravity deposition); the inflow is a
``velocity`` boundary condition v_y = U_max min(max(t - T_s, 0) / T, 1) on the bottom, the top is
an outlet and the sides slip. For the first T_s (``settle_time``) the liquid is at rest: the dry
deposit is not at rest once immersed (docs/verification.md, "Fluidised bed"). The pressure on the
bottom and top boundaries is their mean value; the bed height is the 95th percentile of the
grain tops; the bed's porosity for Ergun is its solid volume over width x bed height. The
samples are taken along the ramp, every ramp steps / samples steps from its start.

The share of the bed's buoyant weight the fluid carries is the grains' force balance: the
vertical force they receive from the fluid in the step (drag and -V grad p), less the liquid at
rest's buoyancy, over the buoyant weight. It rises in proportion to U while the contacts hold the
bed and levels off at 1 once the fluid carries it; ``u_mf`` is the knee of that curve
(``coupling.fits.knee_fit``: the fixed bed's line meets the plateau), with its standard error;
``u_mf_pressure_drop`` is the same construction on dP / weight; ``carried_at_end`` is the mean
share over the last five samples.
"""

from dataclasses import dataclass, replace

import numpy as np

import meshes
from coupling.closed_forms import ergun_pressure_gradient, grain_volume
from coupling.config import CouplingConfig
from coupling.coupled import CoupledSimulation
from coupling.diagnostics import Series, StateScalars
from coupling.fits import knee_fit
from coupling.scene import OutputConfig, Scene, TimeConfig
from fluid import BoundaryCondition, FluidConfig, Phase, TimeScheme
from fluid.validation import check
from grains.config import GaussSeidelConfig, GenerationConfig, GrainsConfig, Material


@dataclass(frozen=True)
class Case:
    """Attributes:
    dim: 2 or 3. width: box width (and depth in 3D), m; height: box height, m.
    bed_height: target height of the deposited bed (sets the number of grains), m.
    diameter: grain diameter, m; polydispersity: radii uniform in r (1 +- this), in [0, 0.5).
    grain_density, fluid_density: kg/m^3; fluid_viscosity: Pa s.
    max_velocity: inflow velocity at the end of the ramp, m/s (0: 6 u_mf of Ergun at eps 0.2|0.4).
    ramp_time: duration of the linear ramp, s.
    settle_time: the inflow is zero this long before the ramp (the run lasts settle_time +
        ramp_time), s: the dry deposit settles in the liquid (module text).
    cell_size: mesh cell size, m; dt: fluid time step, s; substeps: grain steps per fluid step.
    samples: number of (U, dP, bed height) samples along the ramp (none while settling).
    """

    dim: int = 2
    width: float = 0.02
    height: float = 0.06
    bed_height: float = 0.01
    diameter: float = 5e-4
    polydispersity: float = 0.2
    grain_density: float = 2500.0
    fluid_density: float = 1000.0
    fluid_viscosity: float = 1e-3
    max_velocity: float = 0.0
    ramp_time: float = 0.5
    settle_time: float = 0.05
    cell_size: float = 4e-3
    dt: float = 1e-3
    substeps: int = 1
    samples: int = 40
    seed: int = 0

    def __post_init__(self):
        check("dim", self.dim in (2, 3), "2 or 3", self.dim)
        for name in ("width", "height", "bed_height", "diameter", "ramp_time", "cell_size", "dt"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0 (got {getattr(self, name)!r})")
        check("bed_height", self.bed_height < 0.5 * self.height, "< height / 2", self.bed_height)
        check("polydispersity", 0 <= self.polydispersity < 0.5, "in [0, 0.5)", self.polydispersity)
        check(
            "grain_density",
            self.grain_density > self.fluid_density,
            "> fluid_density",
            self.grain_density,
        )
        check("settle_time", self.settle_time >= 0, ">= 0 s", self.settle_time)
        check("max_velocity", self.max_velocity >= 0, ">= 0 m/s", self.max_velocity)
        check("samples", self.samples >= 2, ">= 2", self.samples)

    def grain_count(self) -> int:
        """Grains for ``bed_height`` at a packing fraction of 0.6 (0.8 for 2D disks)."""
        packing = 0.8 if self.dim == 2 else 0.6
        area = self.width ** (self.dim - 1)
        return max(1, int(packing * area * self.bed_height / grain_volume(self.dim, self.diameter)))


def ergun_u_mf(case: Case, eps: float) -> float:
    """U where Ergun's pressure gradient equals the buoyant weight per height, m/s."""
    weight = (1 - eps) * (case.grain_density - case.fluid_density) * 9.81
    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        grad = ergun_pressure_gradient(
            mid, eps, case.diameter, case.fluid_density, case.fluid_viscosity
        )
        lo, hi = (mid, hi) if grad < weight else (lo, mid)
    return 0.5 * (lo + hi)


def build_scene(case: Case, quick: bool) -> Scene:
    dim = case.dim
    if quick:
        # a ramp to 10.8 u_mf of Ergun at eps 0.2 whose first four samples lie where the bed
        # is fixed (docs/verification.md, "Fluidised bed: the choices of its scene")
        case = replace(case, width=min(case.width, 0.01), bed_height=min(case.bed_height, 4e-3))
        case = replace(case, ramp_time=min(case.ramp_time, 240 * case.dt), samples=40)
        case = replace(case, max_velocity=case.max_velocity or 10.8 * ergun_u_mf(case, 0.2))
    size = (case.width, case.height) + ((case.width,) if dim == 3 else ())
    u_max = case.max_velocity or 6.0 * ergun_u_mf(case, 0.2 if dim == 2 else 0.4)
    ramp = f"{u_max!r}*minimum(maximum(t - {case.settle_time!r}, 0)/{case.ramp_time!r}, 1)"
    inflow = ("0", ramp) + (("0",) if dim == 3 else ())
    boundaries = {name: BoundaryCondition("free_slip") for name in meshes.SIDE_NAMES[dim]}
    boundaries["bottom"] = BoundaryCondition("velocity", velocity=inflow)
    boundaries["top"] = BoundaryCondition("outlet")
    r = 0.5 * case.diameter
    generation = GenerationConfig(
        count=case.grain_count(),
        radius_min=r * (1 - case.polydispersity),
        radius_max=r * (1 + case.polydispersity),
        seed=case.seed,
    )
    gravity = (0.0, -9.81) + ((0.0,) if dim == 3 else ())
    return Scene(
        name="fluidized_bed",
        dim=dim,
        gravity=gravity,
        case=case,
        mesh=meshes.MeshSpec(dim=dim, size=size, cell_size=case.cell_size),
        fluid=FluidConfig(
            phases=(Phase("water", case.fluid_density, case.fluid_viscosity),),
            boundaries=boundaries,
            time=TimeScheme(adaptive=True),  # halve the step where Newton fails
        ),
        grains=GrainsConfig(
            materials=(Material("glass", case.grain_density),),
            generation=generation,
            # a velocity error of 1e-5 r_min / dt, an overlap error of 1e-5 r_min per step: small
            # beside the slip the drag acts on (docs/verification.md)
            gauss_seidel=GaussSeidelConfig(
                tolerance=1e-5 * generation.radius_min / case.dt, max_iterations=20000
            ),
        ),
        # the carried drag difference destabilises this dense bed (CouplingConfig.exact_exchange)
        coupling=CouplingConfig(exact_exchange=False),
        time=TimeConfig(
            dt=case.dt, t_end=case.settle_time + case.ramp_time, grain_substeps=case.substeps
        ),
        output=OutputConfig(
            history_every=max(1, round((case.settle_time + case.ramp_time) / case.dt) // 200)
        ),
    )


def simulate(scene: Scene, run) -> dict:
    """Run the scene through ``run`` (``--restart`` honoured), sampling the pressure drop and
    the bed height along the ramp; returns the summary."""
    import dolfinx
    from mpi4py import MPI

    case: Case = scene.case
    sim = CoupledSimulation(scene, run.comm).initialise()
    domain, fluid = sim.domain, sim.fluid
    forms = {name: dolfinx.fem.form(fluid.p * domain.ds(name)) for name in ("bottom", "top")}
    sizes = {name: domain.boundary_size(name) for name in forms}
    area = case.width ** (case.dim - 1)
    g = 9.81
    solid = float(sim.grain_sum(sim.grain_volume.sum()))
    weight = (case.grain_density - case.fluid_density) * solid * g / area
    height0 = _bed_height(sim)
    eps = 1 - solid / (area * height0)
    total = scene.time.steps
    settled = round(case.settle_time / scene.time.dt)  # steps before the ramp starts
    every = max(1, (total - settled) // case.samples)
    buoyancy = case.fluid_density * solid * g  # N (2D N/m): the liquid at rest's part
    column = case.fluid_density * case.height  # kg/m^2: weight and inertia of the fluid column

    def along_ramp(sim):
        k = sim.steps_done - settled
        return k > 0 and (k % every == 0 or sim.steps_done == total)

    def sample(sim, stats):
        p = {
            n: run.comm.allreduce(dolfinx.fem.assemble_scalar(f), MPI.SUM) / sizes[n]
            for n, f in forms.items()
        }
        drop = p["bottom"] - p["top"] - column * (g + _ramp_rate(scene, sim.t))
        carried = (stats.grain_force[1] - buoyancy) / (weight * area)
        return {
            "u": _inflow(scene, sim.t), "drop": drop, "height": _bed_height(sim),
            "carried": carried,
        }  # fmt: skip

    series = Series("ramp", sample, when=along_ramp)
    sim.run(run, diagnostics=[StateScalars(), series])
    u_arr, dp, heights = series["u"], series["drop"], series["height"].tolist()
    carried = knee_fit(u_arr, series["carried"])
    by_drop = knee_fit(u_arr, dp / weight)
    return {
        "superficial_velocity": u_arr.tolist(),
        "pressure_drop": dp.tolist(),
        "bed_height": heights,
        "bed_weight": weight,
        "carried_fraction": series["carried"].tolist(),
        "u_mf": carried.knee,
        "u_mf_std": carried.knee_std,
        "carried_plateau": carried.plateau,
        "carried_at_end": float(np.mean(series["carried"][-5:])),
        "u_mf_pressure_drop": by_drop.knee,
        "u_mf_pressure_drop_std": by_drop.knee_std,
        "u_mf_ergun": ergun_u_mf(case, eps),
        "bed_porosity": eps,
        "grains": sim.grain_count,
        "grains_removed": sim.removed_total,
    }


def _inflow(scene, t):
    """The imposed superficial velocity v_y on the bottom at time t, m/s."""
    from fluid.expression import compile_expression

    f = compile_expression(scene.fluid.boundaries["bottom"].velocity[1], "velocity")
    return float(f(np.zeros((3, 1)), t)[0])


def _ramp_rate(scene, t, h=1e-9):
    """dU/dt of the inflow at t, m/s^2 (the fluid column's inertia, rho_f H dU/dt, is removed
    from the pressure drop; it matters only for quick ramps)."""
    return (_inflow(scene, t) - _inflow(scene, max(t - h, 0.0))) / h if t > h else 0.0


def _bed_height(sim) -> float:
    tops = sim.every_grain(sim.state.x[:, 1] + sim.state.r)
    return float(np.quantile(tops, 0.95) - sim.scene.mesh.lower[1])
