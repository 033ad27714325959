"""The scene's ``mesh`` section: a rectangle or box with inlets and refined bands, or a .msh file.

Axes: y is vertical (up) in 2D and in 3D, so that 2D and 3D code share "vertical = axis 1" and
gravity points along -y. In 3D, x and z span the horizontal bottom face.

Boundaries of a generated mesh, by name:

- ``bottom`` (y = y0, without its inlets), ``top`` (y = y0 + Ly),
- ``left`` (x = x0), ``right`` (x = x0 + Lx),
- 3D only: ``back`` (z = z0) and ``front`` (z = z0 + Lz; z points toward the viewer),
- one boundary per inlet (``inlet``, ``inlet_2``, ... unless named): a segment of the bottom in
  2D, a square of the bottom face in 3D (side = ``width``, so its width and area are exact).
"""

import math
from dataclasses import dataclass

#: names of the sides of a generated mesh, by dimension
SIDE_NAMES = {
    2: ("bottom", "top", "left", "right"),
    3: ("bottom", "top", "left", "right", "back", "front"),
}

#: the vertical axis (y) of every mesh in sparge
VERTICAL_AXIS = 1


@dataclass(frozen=True)
class InletSpec:
    """An inlet patch on the bottom boundary, meshed as its own curve (2D) or square (3D).

    Attributes:
        name: boundary name; several inlets left at the default ``"inlet"`` become ``inlet``,
            ``inlet_2``, ``inlet_3``, ... in order.
        center: centre of the patch on the bottom, m: ``(x,)`` in 2D, ``(x, z)`` in 3D;
            ``()`` is the middle of the bottom.
        width: width of the segment (2D) or side of the square (3D), m, > 0.
        cell_size: cell size on and next to the inlet, m (None: min(mesh cell_size, width) / 4).
        growth: distance from the inlet over which the cell size grows to the mesh's, m
            (None: 4 mesh cell sizes).
    """

    name: str = "inlet"
    center: tuple[float, ...] = ()
    width: float = 1e-3
    cell_size: float | None = None
    growth: float | None = None

    def __post_init__(self):
        if not self.name or not self.name.replace("_", "").isalnum():
            raise ValueError(f"name: must be letters, digits and '_' (got {self.name!r})")
        if len(self.center) not in (0, 1, 2):
            raise ValueError(
                f"center: must be (), (x,) in 2D or (x, z) in 3D (got {self.center!r})"
            )
        if not all(math.isfinite(c) for c in self.center):
            raise ValueError(f"center: must be finite, m (got {self.center!r})")
        if not self.width > 0:
            raise ValueError(f"width: must be > 0 m (got {self.width!r})")
        if self.cell_size is not None and not self.cell_size > 0:
            raise ValueError(f"cell_size: must be > 0 m or None (got {self.cell_size!r})")
        if self.growth is not None and not self.growth > 0:
            raise ValueError(f"growth: must be > 0 m or None (got {self.growth!r})")


@dataclass(frozen=True)
class BandSpec:
    """A horizontal band y_min <= y <= y_max meshed with its own cell size (an interface, a bed).

    Attributes:
        y_min, y_max: band limits, m (inside the domain, y_min < y_max).
        cell_size: cell size inside the band, m, > 0.
        growth: distance outside the band over which the size returns to the mesh's, m
            (None: 4 mesh cell sizes).
    """

    y_min: float = 0.0
    y_max: float = 0.01
    cell_size: float = 1e-3
    growth: float | None = None

    def __post_init__(self):
        if not (math.isfinite(self.y_min) and math.isfinite(self.y_max)):
            raise ValueError(f"y_min: y_min and y_max must be finite, m (got {self!r})")
        if not self.y_max > self.y_min:
            raise ValueError(f"y_max: must be > y_min = {self.y_min!r} m (got {self.y_max!r})")
        if not self.cell_size > 0:
            raise ValueError(f"cell_size: must be > 0 m (got {self.cell_size!r})")
        if self.growth is not None and not self.growth > 0:
            raise ValueError(f"growth: must be > 0 m or None (got {self.growth!r})")


@dataclass(frozen=True)
class MeshSpec:
    """How to make the mesh: a generated rectangle/box, or a user's .msh file.

    Attributes:
        dim: geometric dimension, 2 or 3.
        size: (Lx, Ly) or (Lx, Ly, Lz), m, each > 0 (y is vertical).
        origin: lower corner (x0, y0[, z0]), m; ``()`` is the origin.
        cell_size: cell size away from inlets and bands, m, > 0.
        inlets: inlet patches on the bottom (non-overlapping).
        bands: horizontal bands with their own cell size.
        levels: heights y, m, strictly inside the domain, at which the mesh has a horizontal
            line (2D) or plane (3D) of cell edges or faces. A field that depends on y only and
            is linear between levels (a flat interface of set thickness, a flat bed surface)
            is then exactly a P1 function, so a stratified fluid is a discrete rest state.
        file: path of a gmsh .msh file; when set, the geometry and the boundary names come from
            its physical groups (its dimension must be ``dim``), size, origin and cell_size are
            not used, and inlets and bands must be empty.
    """

    dim: int = 2
    size: tuple[float, ...] = (0.1, 0.1)
    origin: tuple[float, ...] = ()
    cell_size: float = 5e-3
    inlets: tuple[InletSpec, ...] = ()
    bands: tuple[BandSpec, ...] = ()
    levels: tuple[float, ...] = ()
    file: str | None = None

    def __post_init__(self):
        if self.dim not in (2, 3):
            raise ValueError(f"dim: must be 2 or 3 (got {self.dim!r})")
        if self.file is not None:
            if not self.file:
                raise ValueError(f"file: must be a path to a .msh file or None (got {self.file!r})")
            if self.inlets or self.bands or self.levels:
                raise ValueError(
                    "file: inlets, bands and levels must be empty when file is set (the file's "
                    f"physical groups name the boundaries) (got {self.file!r})"
                )
            return
        if len(self.size) != self.dim:
            raise ValueError(f"size: must have dim = {self.dim} entries, m (got {self.size!r})")
        if not all(s > 0 and math.isfinite(s) for s in self.size):
            raise ValueError(f"size: every length must be > 0 and finite, m (got {self.size!r})")
        if len(self.origin) not in (0, self.dim) or not all(map(math.isfinite, self.origin)):
            raise ValueError(
                f"origin: must be () or {self.dim} finite coordinates, m (got {self.origin!r})"
            )
        if not (self.cell_size > 0 and math.isfinite(self.cell_size)):
            raise ValueError(f"cell_size: must be > 0 m (got {self.cell_size!r})")
        if self.cell_size > min(self.size):
            raise ValueError(
                f"cell_size: must be <= the box's smallest side {min(self.size)!r} m "
                f"(got {self.cell_size!r})"
            )
        self._check_inlets()
        self._check_bands()
        self._check_levels()

    @property
    def lower(self) -> tuple[float, ...]:
        """The lower corner (x0, y0[, z0]), m."""
        return tuple(float(c) for c in self.origin) if self.origin else (0.0,) * self.dim

    @property
    def upper(self) -> tuple[float, ...]:
        """The upper corner (x0 + Lx, y0 + Ly[, z0 + Lz]), m."""
        return tuple(a + s for a, s in zip(self.lower, self.size, strict=True))

    @property
    def inlet_names(self) -> tuple[str, ...]:
        """Boundary name of each inlet, in order (``inlet``, ``inlet_2``, ... for defaults)."""
        names, count = [], 0
        for inlet in self.inlets:
            if inlet.name == "inlet":
                count += 1
                names.append("inlet" if count == 1 else f"inlet_{count}")
            else:
                names.append(inlet.name)
        return tuple(names)

    def inlet_center(self, i: int) -> tuple[float, ...]:
        """Centre of inlet ``i`` on the bottom, m: (x,) in 2D, (x, z) in 3D."""
        center = self.inlets[i].center
        if center:
            return tuple(float(c) for c in center)
        lo, hi = self.lower, self.upper
        middle = tuple(0.5 * (lo[a] + hi[a]) for a in range(self.dim) if a != VERTICAL_AXIS)
        return middle

    def inlet_cell_size(self, i: int) -> float:
        """Cell size at inlet ``i``, m."""
        inlet = self.inlets[i]
        if inlet.cell_size is not None:
            return inlet.cell_size
        return min(self.cell_size, inlet.width) / 4

    def inlet_growth(self, i: int) -> float:
        """Distance over which the size grows from inlet ``i``'s to the mesh's, m."""
        growth = self.inlets[i].growth
        return growth if growth is not None else 4 * self.cell_size

    def band_growth(self, i: int) -> float:
        """Distance outside band ``i`` over which the size returns to the mesh's, m."""
        growth = self.bands[i].growth
        return growth if growth is not None else 4 * self.cell_size

    def _check_inlets(self):
        horizontal = [a for a in range(self.dim) if a != VERTICAL_AXIS]
        lo, hi = self.lower, self.upper
        names = self.inlet_names
        seen = set(SIDE_NAMES[self.dim])
        for i, inlet in enumerate(self.inlets):
            field = f"inlets[{i}]"
            if names[i] in seen:
                raise ValueError(
                    f"{field}.name: must differ from the sides and the other inlets "
                    f"{sorted(seen)} (got {names[i]!r})"
                )
            seen.add(names[i])
            if len(inlet.center) not in (0, self.dim - 1):
                raise ValueError(
                    f"{field}.center: must be () or {self.dim - 1} coordinate(s) "
                    f"({'(x,)' if self.dim == 2 else '(x, z)'}), m (got {inlet.center!r})"
                )
            center = self.inlet_center(i)
            half = 0.5 * inlet.width
            for axis, c in zip(horizontal, center, strict=True):
                extent = hi[axis] - lo[axis]
                axis_name = "xyz"[axis]
                if inlet.width > extent:
                    raise ValueError(
                        f"{field}.width: must be <= the bottom's {axis_name} extent {extent!r} m "
                        f"(got {inlet.width!r})"
                    )
                # in 2D an inlet may touch a corner; in 3D a square must lie strictly inside
                tol = 1e-12 * extent
                inside = (
                    lo[axis] - tol <= c - half and c + half <= hi[axis] + tol
                    if self.dim == 2
                    else lo[axis] + tol < c - half and c + half < hi[axis] - tol
                )
                if not inside:
                    where = "inside" if self.dim == 2 else "strictly inside"
                    raise ValueError(
                        f"{field}.center: the inlet [{c - half!r}, {c + half!r}] along "
                        f"{axis_name} must lie {where} the bottom "
                        f"[{lo[axis]!r}, {hi[axis]!r}] m (got center {inlet.center!r})"
                    )
            if inlet.cell_size is not None and inlet.cell_size > min(inlet.width, self.cell_size):
                raise ValueError(
                    f"{field}.cell_size: must be <= width = {inlet.width!r} m and <= cell_size = "
                    f"{self.cell_size!r} m (inlets refine) (got {inlet.cell_size!r})"
                )
        for i in range(len(self.inlets)):
            for j in range(i):
                if self._inlets_overlap(i, j):
                    raise ValueError(
                        f"inlets[{i}].center: inlet {names[i]!r} overlaps inlet {names[j]!r}"
                        + (" (in 3D inlets may not touch)" if self.dim == 3 else "")
                        + f" (got centers {self.inlet_center(i)!r} and {self.inlet_center(j)!r})"
                    )

    def _inlets_overlap(self, i: int, j: int) -> bool:
        ci, cj = self.inlet_center(i), self.inlet_center(j)
        reach = 0.5 * (self.inlets[i].width + self.inlets[j].width)
        gaps = [abs(a - b) - reach for a, b in zip(ci, cj, strict=True)]
        # 2D segments may touch (share an end point, to rounding); 3D squares must keep a gap
        tol = 1e-12 * max(self.size)
        return max(gaps) < -tol if self.dim == 2 else max(gaps) <= tol

    def _check_bands(self):
        y_lo, y_hi = self.lower[VERTICAL_AXIS], self.upper[VERTICAL_AXIS]
        for i, band in enumerate(self.bands):
            if not (y_lo <= band.y_min and band.y_max <= y_hi):
                raise ValueError(
                    f"bands[{i}].y_min: the band [{band.y_min!r}, {band.y_max!r}] must lie inside "
                    f"the domain's y range [{y_lo!r}, {y_hi!r}] m"
                )
            if band.cell_size > self.cell_size:
                raise ValueError(
                    f"bands[{i}].cell_size: must be <= cell_size = {self.cell_size!r} m "
                    f"(bands refine) (got {band.cell_size!r})"
                )

    def _check_levels(self):
        y_lo, y_hi = self.lower[VERTICAL_AXIS], self.upper[VERTICAL_AXIS]
        levels = self.levels
        if not all(isinstance(y, (int, float)) and math.isfinite(y) for y in levels):
            raise ValueError(f"levels: must be finite heights y, m (got {levels!r})")
        # closer than a thousandth of a cell they would make slivers
        gap = 1e-3 * self.cell_size
        if not all(y_lo + gap < y < y_hi - gap for y in levels):
            raise ValueError(
                f"levels: every height must lie strictly inside the domain's y range "
                f"({y_lo!r}, {y_hi!r}) m, at least {gap!r} m from its ends (got {levels!r})"
            )
        if any(b - a <= gap for a, b in zip(levels, levels[1:], strict=False)):
            raise ValueError(
                f"levels: heights must increase, each more than {gap!r} m above the previous "
                f"(got {levels!r})"
            )
