"""Grain state: one contiguous array per quantity (struct of arrays), SI units."""

from dataclasses import dataclass

import numpy as np

#: the per-grain arrays of a state, in its constructor's order
FIELDS = ("x", "v", "omega", "r", "m", "inertia", "material", "fixed", "angle")


@dataclass(eq=False)
class GrainState:
    """Positions, velocities and properties of ``n`` disks (2D) or spheres (3D).

    x: (n, dim) centres [m]; v: (n, dim) velocities [m/s];
    omega: angular velocity [rad/s], (n,) in 2D (about z), (n, 3) in 3D;
    angle: (n,) rotation angle in 2D [rad] (None in 3D: spheres need no orientation);
    r: (n,) radii [m]; m: (n,) masses [kg] (2D: per metre of depth);
    inertia: (n,) moments of inertia [kg m^2] (``inf`` locks the rotation: a sliding block);
    material: (n,) int index into ``GrainsConfig.materials``;
    fixed: (n,) bool, a fixed grain keeps its own velocity (usually zero) and acts as a wall.
    """

    x: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    r: np.ndarray
    m: np.ndarray
    inertia: np.ndarray
    material: np.ndarray
    fixed: np.ndarray
    angle: np.ndarray | None = None

    def __post_init__(self):
        self.x = np.ascontiguousarray(self.x, dtype=np.float64)
        if self.x.ndim != 2 or self.x.shape[1] not in (2, 3):
            raise ValueError(f"x: must have shape (n, 2) or (n, 3) (got {self.x.shape})")
        n, dim = self.x.shape
        shapes = {
            "v": (n, dim),
            "omega": (n,) if dim == 2 else (n, 3),
            "r": (n,),
            "m": (n,),
            "inertia": (n,),
        }
        for name, shape in shapes.items():
            value = np.ascontiguousarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"{name}: must have shape {shape} (got {value.shape})")
            setattr(self, name, value)
        self.material = np.ascontiguousarray(self.material, dtype=np.int32)
        self.fixed = np.ascontiguousarray(self.fixed, dtype=np.bool_)
        for name in ("material", "fixed"):
            if getattr(self, name).shape != (n,):
                raise ValueError(
                    f"{name}: must have shape {(n,)} (got {getattr(self, name).shape})"
                )
        if dim == 2:
            angle = np.zeros(n) if self.angle is None else self.angle
            self.angle = np.ascontiguousarray(angle, dtype=np.float64)
            if self.angle.shape != (n,):
                raise ValueError(f"angle: must have shape {(n,)} (got {self.angle.shape})")
        else:
            self.angle = None
        if n and not np.all(self.r > 0):
            raise ValueError(f"r: must be > 0 (got min {self.r.min()!r})")
        if n and not np.all(self.m > 0):
            raise ValueError(f"m: must be > 0 (got min {self.m.min()!r})")
        if n and not np.all(self.inertia > 0):
            raise ValueError(f"inertia: must be > 0 or inf (got min {self.inertia.min()!r})")

    @property
    def n(self) -> int:
        """Number of grains."""
        return self.x.shape[0]

    @property
    def dim(self) -> int:
        """Space dimension, 2 or 3."""
        return self.x.shape[1]

    @classmethod
    def from_radii(
        cls,
        x,
        r,
        density: float | np.ndarray,
        *,
        v=None,
        material=None,
        fixed=None,
    ) -> "GrainState":
        """Grains at rest of solid density ``density`` [kg/m^3]: disks 1 m deep or spheres."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        n, dim = x.shape
        r = np.ascontiguousarray(np.broadcast_to(np.asarray(r, dtype=np.float64), (n,)))
        rho = np.broadcast_to(np.asarray(density, dtype=np.float64), (n,))
        if dim == 2:
            m = rho * np.pi * r**2
            inertia = 0.5 * m * r**2
        else:
            m = rho * 4.0 / 3.0 * np.pi * r**3
            inertia = 0.4 * m * r**2
        return cls(
            x=x,
            v=np.zeros((n, dim)) if v is None else v,
            omega=np.zeros(n) if dim == 2 else np.zeros((n, 3)),
            r=r,
            m=m,
            inertia=inertia,
            material=np.zeros(n, np.int32) if material is None else material,
            fixed=np.zeros(n, bool) if fixed is None else fixed,
        )

    def volume(self) -> np.ndarray:
        """Grain volumes [m^3] (2D: areas times 1 m of depth)."""
        return np.pi * self.r**2 if self.dim == 2 else 4.0 / 3.0 * np.pi * self.r**3

    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy of the free grains [J]."""
        free = ~self.fixed
        e = 0.5 * np.sum(self.m[free] * np.sum(self.v[free] ** 2, axis=1))
        finite = free & np.isfinite(self.inertia)
        w2 = self.omega**2 if self.dim == 2 else np.sum(self.omega**2, axis=1)
        return float(e + 0.5 * np.sum(self.inertia[finite] * w2[finite]))

    def copy(self) -> "GrainState":
        """A deep copy."""
        return GrainState(
            **{k: (None if getattr(self, k) is None else getattr(self, k).copy()) for k in FIELDS}
        )

    def select(self, rows) -> "GrainState":
        """The grains of ``rows`` (a boolean mask (n,) or indices), copied."""
        return GrainState(
            **{k: (None if getattr(self, k) is None else getattr(self, k)[rows]) for k in FIELDS}
        )
