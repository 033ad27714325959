"""Generated meshes: a rectangle (2D) or box (3D) with inlets on the bottom and refined bands.

The geometry uses gmsh's built-in kernel with every side a straight line or plane surface, so the
mesh covers the domain exactly (lengths, areas and volumes to rounding). Each inlet is its own
curve (2D) or square surface (3D): its width is exact and it always carries boundary vertices.

Cell sizes come from one background field only (no sizes from points, curvature or the
boundary): the Min of a constant ``cell_size``, a Distance + Threshold field per inlet (size
``inlet cell_size`` on the inlet, growing linearly to ``cell_size`` over ``growth``) and a Box
field per band (``band cell_size`` inside, back to ``cell_size`` over ``growth`` outside).
Triangles come from Frontal-Delaunay, tetrahedra from Delaunay, with gmsh's default optimisation,
on one thread, so the same spec always gives the same mesh whatever the number of MPI ranks.
"""

import math

import gmsh
import numpy as np
from mpi4py import MPI

from meshes.domain import Domain
from meshes.gmsh_session import domain_from_root
from meshes.load import load_msh
from meshes.spec import SIDE_NAMES, MeshSpec

#: gmsh's Frontal-Delaunay (2D) and Delaunay (3D) algorithms
_ALGORITHM_2D = 6
_ALGORITHM_3D = 1


def build_mesh(spec: MeshSpec, comm: MPI.Comm = MPI.COMM_WORLD, balance=None, cuts=None) -> Domain:
    """The distributed mesh of ``spec``, with its boundaries named (see ``meshes.spec``).

    Gmsh runs on rank 0 only; the mesh is distributed with ``dolfinx.io.gmsh.model_to_mesh``.
    When ``spec.file`` is set the mesh is read from that .msh file instead. ``balance``: point
    sets (each (n, dim), e.g. the grains' centres) that the ranks' cells are cut to share
    alike with the cells (``meshes.partition``); None: DOLFINx's graph partition of the cells.
    """
    if spec.file is not None:
        return load_msh(spec.file, comm, dim=spec.dim, balance=balance, cuts=cuts)
    return domain_from_root(
        comm, f"sparge_{spec.dim}d", lambda: _make_model(spec), balance=balance, cuts=cuts
    )


def _make_model(spec: MeshSpec) -> dict:
    """Geometry, physical groups, size field and mesh of ``spec`` in the current gmsh model."""
    surfaces_by_name = _box_geometry(spec) if spec.dim == 3 else _rectangle_geometry(spec)
    gmsh.model.geo.synchronize()
    boundaries = {}
    fdim = spec.dim - 1
    for tag, name in enumerate((*SIDE_NAMES[spec.dim], *spec.inlet_names), start=1):
        entities = surfaces_by_name.get(name, [])
        if entities:  # "bottom" is empty when inlets cover it
            gmsh.model.addPhysicalGroup(fdim, entities, tag, name=name)
            boundaries[name] = tag
    volumes = [tag for _, tag in gmsh.model.getEntities(spec.dim)]
    gmsh.model.addPhysicalGroup(spec.dim, volumes, 1, name="domain")
    _set_size_field(spec, [surfaces_by_name[name][0] for name in spec.inlet_names])
    gmsh.model.mesh.generate(spec.dim)
    _snap_to_planes(spec, surfaces_by_name)
    return {"gdim": spec.dim, "boundaries": boundaries}


def _snap_to_planes(spec: MeshSpec, entities_by_name: dict[str, list[int]]) -> None:
    """Put the nodes of each side and level exactly on its line or plane (gmsh's can be off by
    an ulp or so)."""
    lo, hi = spec.lower, spec.upper
    planes = {"bottom": (1, lo[1]), "top": (1, hi[1]), "left": (0, lo[0]), "right": (0, hi[0])}
    if spec.dim == 3:
        planes |= {"back": (2, lo[2]), "front": (2, hi[2])}
    planes |= {name: (1, lo[1]) for name in spec.inlet_names}
    targets = [
        (entity, axis, value)
        for name, (axis, value) in planes.items()
        for entity in entities_by_name.get(name, [])
    ]
    targets += [
        (entity, 1, float(y))
        for entity, y in zip(entities_by_name.get("levels", []), spec.levels, strict=True)
    ]
    for entity, axis, value in targets:
        tags, coords, _ = gmsh.model.mesh.getNodes(spec.dim - 1, entity, includeBoundary=True)
        coords = coords.reshape(-1, 3)
        off = np.flatnonzero(coords[:, axis] != value)
        coords[off, axis] = value
        for k in off:
            gmsh.model.mesh.setNode(int(tags[k]), coords[k].tolist(), [])


def _merge_close(values: list[float], tol: float) -> list[float]:
    """Sorted values with those closer than ``tol`` to the previous kept one dropped."""
    kept: list[float] = []
    for v in sorted(values):
        if not kept or v - kept[-1] > tol:
            kept.append(v)
    return kept


def _snap(value: float, kept: list[float]) -> float:
    return min(kept, key=lambda k: abs(k - value))


def _rectangle_geometry(spec: MeshSpec) -> dict[str, list[int]]:
    """The rectangle, its bottom split at the inlets' ends and its height at the levels, one
    surface per strip between levels; boundary name -> curve tags (``"levels"``: the lines)."""
    geo = gmsh.model.geo
    (x0, y0), (x1, y1) = spec.lower, spec.upper
    tol = 1e-12 * max(spec.size)
    spans = []
    for i, inlet in enumerate(spec.inlets):
        (xc,) = spec.inlet_center(i)
        spans.append((xc - 0.5 * inlet.width, xc + 0.5 * inlet.width, spec.inlet_names[i]))
    xs = _merge_close([x0, x1, *(v for a, b, _ in spans for v in (a, b))], tol)
    xs[0], xs[-1] = x0, x1  # the corners stay exact
    named = {(_snap(a, xs), _snap(b, xs)): name for a, b, name in spans}
    ys = [y0, *spec.levels, y1]
    lefts = [geo.addPoint(x0, y, 0.0) for y in ys[1:]]
    rights = [geo.addPoint(x1, y, 0.0) for y in ys[1:]]
    bottom_points = [geo.addPoint(x, y0, 0.0) for x in xs]
    lefts.insert(0, bottom_points[0])
    rights.insert(0, bottom_points[-1])
    curves: dict[str, list[int]] = {name: [] for name in (*SIDE_NAMES[2], *spec.inlet_names)}
    curves["levels"] = []
    below = []  # the curves under the current strip, left to right
    for k in range(len(xs) - 1):
        line = geo.addLine(bottom_points[k], bottom_points[k + 1])
        curves[named.get((xs[k], xs[k + 1]), "bottom")].append(line)
        below.append(line)
    for k in range(len(ys) - 1):
        right = geo.addLine(rights[k], rights[k + 1])
        left = geo.addLine(lefts[k + 1], lefts[k])
        last = k == len(ys) - 2
        above = geo.addLine(rights[k + 1], lefts[k + 1])  # right to left
        curves["right"].append(right)
        curves["left"].append(left)
        curves["top" if last else "levels"].append(above)
        geo.addPlaneSurface([geo.addCurveLoop([*below, right, above, left])])
        below = [-above]
    return curves


def _box_geometry(spec: MeshSpec) -> dict[str, list[int]]:
    """The box, square inlets cut out of its bottom face and one volume per strip between
    levels; boundary name -> surface tags (``"levels"``: the level planes)."""
    geo = gmsh.model.geo
    lo, hi = spec.lower, spec.upper
    ys = [lo[1], *spec.levels, hi[1]]

    def corner(ix: int, k: int, iz: int) -> tuple[float, float, float]:
        return (lo[0], hi[0])[ix], ys[k], (lo[2], hi[2])[iz]

    points: dict[tuple, int] = {}
    lines: dict[tuple, int] = {}

    def point(c: tuple) -> int:
        if c not in points:
            points[c] = geo.addPoint(*corner(*c))
        return points[c]

    def edge(a: tuple, b: tuple) -> int:
        """Signed line from corner a to corner b, each edge made once."""
        if (b, a) in lines:
            return -lines[(b, a)]
        if (a, b) not in lines:
            lines[(a, b)] = geo.addLine(point(a), point(b))
        return lines[(a, b)]

    def face(corners: tuple) -> int:
        ring = [*corners, corners[0]]
        return geo.addCurveLoop([edge(ring[k], ring[k + 1]) for k in range(4)])

    surfaces: dict[str, list[int]] = {name: [] for name in SIDE_NAMES[3]}
    surfaces["levels"] = []
    holes, inlet_surfaces = [], []
    for i, inlet in enumerate(spec.inlets):
        xc, zc = spec.inlet_center(i)
        h = 0.5 * inlet.width
        square = [(xc - h, zc - h), (xc + h, zc - h), (xc + h, zc + h), (xc - h, zc + h)]
        tags = [geo.addPoint(x, lo[1], z) for x, z in square]
        ring = [*tags, tags[0]]
        loop = geo.addCurveLoop([geo.addLine(ring[k], ring[k + 1]) for k in range(4)])
        holes.append(loop)
        inlet_surfaces.append(geo.addPlaneSurface([loop]))
        surfaces[spec.inlet_names[i]] = [inlet_surfaces[-1]]
    floor = geo.addPlaneSurface([face(_CUBE_FACES["bottom"]), *holes])
    surfaces["bottom"].append(floor)
    shell_below = [floor, *inlet_surfaces]
    for k in range(len(ys) - 1):

        def lifted(corners: tuple, k=k) -> tuple:
            return tuple((ix, k + iy, iz) for ix, iy, iz in corners)

        shell = list(shell_below)
        for name in ("left", "right", "back", "front"):
            surfaces[name].append(geo.addPlaneSurface([face(lifted(_CUBE_FACES[name]))]))
            shell.append(surfaces[name][-1])
        ceiling = geo.addPlaneSurface([face(lifted(_CUBE_FACES["top"]))])
        surfaces["top" if k == len(ys) - 2 else "levels"].append(ceiling)
        shell.append(ceiling)
        geo.addVolume([geo.addSurfaceLoop(shell)])
        shell_below = [ceiling]
    return surfaces


#: each side of the box as a ring of corners
_CUBE_FACES = {
    "bottom": ((0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1)),
    "top": ((0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0)),
    "left": ((0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 0)),
    "right": ((1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)),
    "back": ((0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)),
    "front": ((0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)),
}


def _set_size_field(spec: MeshSpec, inlet_entities: list[int]) -> None:
    """The background size field: Min(cell_size, inlet thresholds, band boxes)."""
    field = gmsh.model.mesh.field
    fields = [field.add("MathEval")]
    field.setString(fields[0], "F", repr(float(spec.cell_size)))
    for i, entity in enumerate(inlet_entities):
        inlet, h = spec.inlets[i], spec.inlet_cell_size(i)
        distance = field.add("Distance")
        field.setNumbers(distance, "CurvesList" if spec.dim == 2 else "SurfacesList", [entity])
        # sample the inlet finer than its cells so the distance is accurate next to it
        field.setNumber(distance, "Sampling", max(20, math.ceil(4 * inlet.width / h) + 1))
        threshold = field.add("Threshold")
        field.setNumber(threshold, "InField", distance)
        field.setNumber(threshold, "SizeMin", h)
        field.setNumber(threshold, "SizeMax", spec.cell_size)
        field.setNumber(threshold, "DistMin", 0.0)
        field.setNumber(threshold, "DistMax", spec.inlet_growth(i))
        fields.append(threshold)
    lo, hi = spec.lower, spec.upper
    margin = max(spec.size)
    for i, band in enumerate(spec.bands):
        box = field.add("Box")
        field.setNumber(box, "VIn", band.cell_size)
        field.setNumber(box, "VOut", spec.cell_size)
        field.setNumber(box, "XMin", lo[0] - margin)
        field.setNumber(box, "XMax", hi[0] + margin)
        field.setNumber(box, "YMin", band.y_min)
        field.setNumber(box, "YMax", band.y_max)
        field.setNumber(box, "ZMin", (lo[2] if spec.dim == 3 else 0.0) - margin)
        field.setNumber(box, "ZMax", (hi[2] if spec.dim == 3 else 0.0) + margin)
        field.setNumber(box, "Thickness", spec.band_growth(i))
        fields.append(box)
    smallest = field.add("Min")
    field.setNumbers(smallest, "FieldsList", fields)
    field.setAsBackgroundMesh(smallest)
    for option, value in {
        "Mesh.MeshSizeExtendFromBoundary": 0,
        "Mesh.MeshSizeFromPoints": 0,
        "Mesh.MeshSizeFromCurvature": 0,
        "Mesh.MeshSizeMax": spec.cell_size,
        "Mesh.Algorithm": _ALGORITHM_2D,
        "Mesh.Algorithm3D": _ALGORITHM_3D,
        "Mesh.ElementOrder": 1,
        "Mesh.Optimize": 1,
    }.items():
        gmsh.option.setNumber(option, value)
