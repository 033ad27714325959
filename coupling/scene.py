"""A scene: the declarative description of one simulation, saved and loaded as TOML.

A scene holds one section per subsystem and says by its presence which physics are built:
no ``fluid`` section means dry grains without a mesh, no ``grains`` section means a pure fluid
run without any coupling cost, a fluid with one phase has no concentration unknown.

Sections come from the packages that use them (``meshes.MeshSpec``, ``fluid.FluidConfig``,
``grains.GrainsConfig``, ``coupling.CouplingConfig``) and are imported only when present, so a
dry-grain scene never loads dolfinx. ``case`` is the demo's own dataclass of physical parameters
(a column's width, a flow rate), from which the demo derives the other sections.
"""

import dataclasses
import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coupling.config_io import SceneError, dumps_toml, from_dict, loads_toml, to_dict
from fluid.validation import check

#: section name -> "module:class", resolved on first use
SECTION_TYPES = {
    "mesh": "meshes.spec:MeshSpec",
    "fluid": "fluid.config:FluidConfig",
    "grains": "grains.config:GrainsConfig",
    "coupling": "coupling.config:CouplingConfig",
    "adapt": "meshes.adapt:AdaptSpec",
}


def section_type(name: str) -> type:
    """The dataclass of scene section ``name`` (imports its package)."""
    module, cls = SECTION_TYPES[name].split(":")
    try:
        return getattr(importlib.import_module(module), cls)
    except (ImportError, AttributeError) as error:
        raise SceneError(f"{name}: this section is not available ({error})") from error


@dataclass(frozen=True)
class TimeConfig:
    """Time stepping of the whole scene.

    Attributes:
        dt: time step, s (the fluid step in coupled scenes), > 0.
        t_end: final time, s, > 0.
        grain_substeps: grain steps per fluid step (>= 1) in coupled scenes.
    """

    dt: float = 1e-3
    t_end: float = 1.0
    grain_substeps: int = 1

    def __post_init__(self):
        check("dt", self.dt > 0, "> 0 s", self.dt)
        check("t_end", self.t_end > 0, "> 0 s", self.t_end)
        check("dt", self.dt <= self.t_end, f"<= t_end = {self.t_end} s", self.dt)
        check("grain_substeps", self.grain_substeps >= 1, ">= 1", self.grain_substeps)

    @property
    def steps(self) -> int:
        """Number of steps to reach t_end (the last one may end exactly at t_end)."""
        return max(1, round(self.t_end / self.dt))


@dataclass(frozen=True)
class OutputConfig:
    """What a run writes, and how often.

    Attributes:
        history_every: steps between rows of history.csv (>= 1).
        fields_every: steps between field/grain snapshots for ParaView (0: only the last).
        png_times: times (s) of the PNG snapshots; the final state is always drawn.
        fields: write the fluid fields (XDMF + HDF5, ``fields.xdmf``) for ParaView.
        grains: write grains (HDF5 + XDMF) for ParaView.
        checkpoint_every: steps between checkpoints (0: none).
    """

    history_every: int = 1
    fields_every: int = 0
    png_times: tuple[float, ...] = ()
    fields: bool = True
    grains: bool = True
    checkpoint_every: int = 0

    def __post_init__(self):
        check("history_every", self.history_every >= 1, ">= 1 step", self.history_every)
        check("fields_every", self.fields_every >= 0, ">= 0 steps", self.fields_every)
        if self.checkpoint_every < 0:
            raise ValueError(
                f"checkpoint_every: must be >= 0 steps (got {self.checkpoint_every!r})"
            )
        check(
            "png_times",
            all(t >= 0 for t in self.png_times),
            "times >= 0 s",
            self.png_times,
        )


@dataclass(frozen=True)
class Scene:
    """One simulation, declared.

    Attributes:
        name: a short name, used for output folders.
        dim: 2 (disks, triangles, per unit depth) or 3 (spheres, tetrahedra).
        case: the demo's own parameters (a frozen dataclass) or None.
        mesh: the fluid mesh (``meshes.MeshSpec``); needed by a fluid, absent for dry grains.
        fluid: one or two fluid phases (``fluid.FluidConfig``) or None.
        grains: the discrete phase (``grains.GrainsConfig``) or None.
        coupling: drag law and coupling options (``coupling.CouplingConfig``); only with
            both fluid and grains.
        adapt: remeshing along the interface a = 0.5 (``meshes.AdaptSpec``: ``adapt.every``
            steps, cell sizes, band); only with a generated mesh and a fluid.
        gravity: gravitational acceleration, m/s^2, one component per dimension.
        time: time stepping.
        output: what is written.
    """

    name: str = "scene"
    dim: int = 2
    gravity: tuple[float, ...] = (0.0, -9.81)
    case: Any = None
    mesh: Any = None
    fluid: Any = None
    grains: Any = None
    coupling: Any = None
    adapt: Any = None
    time: TimeConfig = field(default_factory=TimeConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def __post_init__(self):
        check(
            "name",
            bool(self.name) and all(c.isalnum() or c in "_-." for c in self.name),
            "letters, digits, '_', '-' or '.'",
            self.name,
        )
        check("dim", self.dim in (2, 3), "2 or 3", self.dim)
        if len(self.gravity) != self.dim:
            raise ValueError(
                f"gravity: must have {self.dim} components for dim = {self.dim} "
                f"(got {self.gravity!r})"
            )
        for name in ("mesh", "fluid", "grains", "coupling", "adapt"):
            value = getattr(self, name)
            if value is not None and not dataclasses.is_dataclass(value):
                raise ValueError(f"{name}: must be a section dataclass or None (got {value!r})")
        if self.mesh is not None and getattr(self.mesh, "dim", self.dim) != self.dim:
            raise ValueError(
                f"mesh.dim: must equal the scene's dim = {self.dim} (got {self.mesh.dim!r})"
            )
        if self.fluid is not None and self.mesh is None:
            raise ValueError("mesh: a scene with a fluid needs a mesh section")
        if self.coupling is not None and (self.fluid is None or self.grains is None):
            raise ValueError("coupling: needs both a fluid and a grains section")
        if self.grains is not None and self.dim != 2:
            method = self.grains.generation.method
            check("grains.generation.method", method == "gravity", "'gravity' in 3D", method)
        if self.grains is not None and self.grains.plates.active:
            _check_plates(self)
        _check_between_sections(self)

    @property
    def has_fluid(self) -> bool:
        return self.fluid is not None

    @property
    def has_grains(self) -> bool:
        return self.grains is not None

    @property
    def is_coupled(self) -> bool:
        return self.fluid is not None and self.grains is not None

    def replace(self, **changes) -> "Scene":
        """A copy with some sections replaced (validated again)."""
        return dataclasses.replace(self, **changes)


def _mesh_boundary_names(mesh) -> set[str] | None:
    """Boundary names a built mesh will have (None for a user's .msh: known once loaded)."""
    if getattr(mesh, "file", None):
        return None
    names = {"bottom", "top", "left", "right"} | ({"back", "front"} if mesh.dim == 3 else set())
    return names | set(mesh.inlet_names)


def _check_plates(scene: "Scene") -> None:
    """Plate friction is for the disks of a 2D Hele-Shaw cell with a gap, the fluid's own."""
    plates = scene.grains.plates
    plates.check_for(scene.dim, "grains.plates.")
    if scene.coupling is not None:
        cell = scene.coupling.hele_shaw_gap
        check("coupling.hele_shaw_gap", cell is not None,
              "> 0 m when grains.plates.friction > 0", cell)  # fmt: skip
        check("grains.plates.gap", plates.gap == cell,
              f"equal to coupling.hele_shaw_gap = {cell!r} (the fluid's Hele-Shaw gap)",
              plates.gap)  # fmt: skip


def _check_between_sections(scene: "Scene") -> None:
    """Consistency of sections with each other (each section checks itself)."""
    mesh, fluid, grains = scene.mesh, scene.fluid, scene.grains
    if fluid is not None:
        if fluid.gravity and tuple(fluid.gravity) != tuple(scene.gravity):
            raise ValueError(
                f"fluid.gravity: must be empty or equal the scene's gravity {scene.gravity} "
                f"(got {fluid.gravity!r})"
            )
        names = _mesh_boundary_names(mesh)
        if names is not None:
            for name, bc in fluid.boundaries.items():
                if name not in names:
                    raise ValueError(
                        f"fluid.boundaries.{name}: the mesh has no boundary {name!r} "
                        f"(boundaries: {', '.join(sorted(names))})"
                    )
                if bc.velocity and len(bc.velocity) != scene.dim:
                    raise ValueError(
                        f"fluid.boundaries.{name}.velocity: must have {scene.dim} components "
                        f"(got {len(bc.velocity)})"
                    )
    if grains is not None and mesh is not None and not getattr(mesh, "file", None):
        diameter = 2 * grains.generation.radius_max
        if diameter >= min(mesh.size):
            raise ValueError(
                f"grains.generation.radius_max: a grain must fit in the domain: diameter "
                f"< {min(mesh.size)} m (got diameter {diameter} m)"
            )
    if scene.adapt is not None:
        _check_adapt(scene)
    if fluid is not None and fluid.interface_force:
        _check_capillary_step(scene)


def _check_capillary_step(scene: "Scene") -> None:
    """With surface tension and no adaptive step, the scene's step must be within the capillary
    limit (``fluid.capillarity``) of its smallest generated cell size, estimated from the mesh
    spec (the fluid solver checks again on the mesh itself at its first step)."""
    fluid, mesh = scene.fluid, scene.mesh
    if fluid.time.adaptive or fluid.time.cfl_substeps or mesh is None or mesh.file:
        return
    from fluid.capillarity import capillary_time_step

    sizes = [mesh.cell_size] + [s.cell_size for s in (*mesh.inlets, *mesh.bands) if s.cell_size]
    p1, p2 = fluid.phases
    limit = capillary_time_step(p1.density, p2.density, fluid.surface_tension, min(sizes))
    check("time.dt", scene.time.dt <= limit,
          f"<= the capillary limit {limit:.3g} s of fluid.surface_tension = "
          f"{fluid.surface_tension} N/m on cells of {min(sizes)} m (or set "
          f"fluid.time.adaptive = true)", scene.time.dt)  # fmt: skip


def _check_adapt(scene: "Scene") -> None:
    """Remeshing needs a generated mesh and a fluid (whose a it follows), sizes the mesh allows,
    and cells of at least the allowed multiple of the largest generated grain diameter."""
    adapt, mesh = scene.adapt, scene.mesh
    if mesh is None or scene.fluid is None:
        raise ValueError("adapt: needs a mesh and a fluid section (it follows the fluid's a)")
    if getattr(mesh, "file", None):
        raise ValueError(
            f"adapt: a mesh read from a .msh file cannot be remeshed (got mesh.file = "
            f"{mesh.file!r})"
        )
    if not scene.fluid.two_fluids:
        raise ValueError("adapt: needs two fluid phases (it follows the concentration a)")
    from meshes.adapt import check_against_grains

    try:
        adapt.sizes(mesh)
        if scene.grains is not None:
            check_against_grains(adapt, 2 * scene.grains.generation.radius_max)
    except ValueError as error:
        raise ValueError(f"adapt.{error}") from error


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """The full scene as plain values (every key, defaults included)."""
    return to_dict(scene)


def scene_from_dict(data: dict[str, Any], case_type: type | None = None) -> Scene:
    """Build and validate a scene from plain values.

    Args:
        data: nested tables as read from TOML.
        case_type: the dataclass of the ``case`` table (the demo's Case).
    """
    types_ = {name: section_type(name) | None for name in SECTION_TYPES if name in data}
    if "case" in data:
        if case_type is None:
            raise SceneError("case: this scene has a case table but no demo to read it")
        types_["case"] = case_type | None
    return from_dict(Scene, data, "", types_)


def save_scene(scene: Scene, path: str | Path) -> None:
    """Write the scene as TOML (serial: call on one rank)."""
    header = f"# sparge scene '{scene.name}' (units: SI; see the section dataclasses' docs)\n"
    Path(path).write_text(header + dumps_toml(scene_to_dict(scene)))


def scene_to_toml(scene: Scene) -> str:
    return dumps_toml(scene_to_dict(scene))


def load_scene(path: str | Path, case_type: type | None = None) -> Scene:
    """Read and validate a TOML scene file."""
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"scene file: {str(path)!r} does not exist")
    return scene_from_dict(loads_toml(path.read_text()), case_type)
