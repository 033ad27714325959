"""Parameters of the grain phase: frozen, validated dataclasses (the ``grains`` scene section).

Gravity is not here: the caller hands it to the solver (it belongs to the scene).
"""

from dataclasses import dataclass, field
from typing import Literal

import numpy as np


def _check(name: str, ok: bool, allowed: str, value) -> None:
    if not ok:
        raise ValueError(f"{name}: must be {allowed} (got {value!r})")


@dataclass(frozen=True)
class Material:
    """A grain or wall material. ``density`` in kg/m^3 (in 2D the disks are 1 m deep)."""

    name: str = "default"
    density: float = 2500.0

    def __post_init__(self):
        _check("name", bool(self.name), "a non-empty string", self.name)
        _check("density", self.density > 0, "> 0", self.density)


@dataclass(frozen=True)
class FrictionPair:
    """Coulomb friction coefficient between two named materials (symmetric)."""

    material_a: str = "default"
    material_b: str = "default"
    friction: float = 0.3

    def __post_init__(self):
        _check("friction", self.friction >= 0, ">= 0", self.friction)


@dataclass(frozen=True)
class ContactConfig:
    """Contact law: ``friction`` for every pair not listed in ``pairs``.

    ``alert_distance`` (m): a pair becomes a candidate contact when its gap is below it; the
    candidate list is kept while grains move less than it. ``None``: half the smallest radius.
    """

    friction: float = 0.3
    pairs: tuple[FrictionPair, ...] = ()
    alert_distance: float | None = None

    def __post_init__(self):
        _check("friction", self.friction >= 0, ">= 0", self.friction)
        if self.alert_distance is not None:
            _check("alert_distance", self.alert_distance > 0, "> 0 or None", self.alert_distance)


@dataclass(frozen=True)
class GaussSeidelConfig:
    """Stopping rule of the nonlinear Gauss–Seidel iteration.

    Attributes:
        tolerance: m/s, > 0: the sweeps stop when no contact changed its relative velocity by
            more than this.
        max_iterations: the cap on full sweeps, >= 1; a step that reaches it is counted
            (``GrainSolver.cap_hits``, ``StepStats.cap_hit``) and its residual reported.
        relaxation: the over-relaxation omega, in (0, 2), of the sweeps over the loaded contacts
            between two full sweeps (disks only; ``grains.gauss_seidel``). It changes how fast
            the iteration converges, not the stopping rule (full sweeps are plain) nor the fixed
            point; 1 is plain Gauss-Seidel, bit for bit. Where the cap stops most solves, the
            capped answer, and so the motion, depends on it.
        position_tolerance: m, > 0 or None: a grain step of length h stops at
            ``position_tolerance / h`` instead of ``tolerance``, the relative velocity that
            moves a contact by ``position_tolerance`` over the step, so that contact positions
            are settled to that distance per step whatever its length (MigFlow's contact
            tolerance is of this kind). The largest overlap is then about
            ``position_tolerance`` (``tests/test_grains_gauss_seidel.py``).

    Measured effects of ``relaxation`` and ``position_tolerance``: docs/performance.md,
    "Contact tolerance".
    """

    tolerance: float = 1e-6
    max_iterations: int = 5000
    relaxation: float = 1.0
    position_tolerance: float | None = None

    def __post_init__(self):
        _check("tolerance", self.tolerance > 0, "> 0", self.tolerance)
        if self.position_tolerance is not None:
            _check(
                "position_tolerance",
                self.position_tolerance > 0,
                "> 0 or None",
                self.position_tolerance,
            )
        _check("max_iterations", self.max_iterations >= 1, ">= 1", self.max_iterations)
        _check("relaxation", 0 < self.relaxation < 2, "in (0, 2)", self.relaxation)


@dataclass(frozen=True)
class PlatesConfig:
    """Friction of the grains on the two plates of a Hele-Shaw cell (disks only).

    Attributes:
        friction: Coulomb coefficient mu_p of a grain on each plate, >= 0; 0: no plate friction.
        janssen: K > 0, the plates' normal stress over the grains' mean in-plane stress
            (Janssen's redirection coefficient; ``grains.gauss_seidel``, "Hele-Shaw plates").
        gap: b, the distance between the plates [m], > 0; needed when ``friction`` > 0 (in a
            coupled scene, equal to ``coupling.hele_shaw_gap``).

    The 2D bed stands for a slab of grains b thick; the plates are at rest. A column of grains
    between plates carries its weight to them over the Janssen length b / (mu_p K) (a bed
    whose in-plane stress is isotropic, over half that).
    """

    friction: float = 0.0
    janssen: float = 1.0
    gap: float | None = None

    def __post_init__(self):
        _check("friction", 0 <= self.friction < np.inf, ">= 0 and finite", self.friction)
        _check("janssen", 0 < self.janssen < np.inf, "> 0 and finite", self.janssen)
        if self.gap is not None:
            _check("gap", 0 < self.gap < np.inf, "> 0 m and finite, or None", self.gap)

    @property
    def active(self) -> bool:
        return self.friction > 0

    def check_for(self, dim: int, prefix: str = "") -> None:
        """``ValueError`` naming ``prefix`` + the field unless these plates suit a ``dim``-D
        scene: plate friction needs disks and a gap."""
        disks = "0 for spheres (the plates bound a 2D Hele-Shaw cell of disks)"
        _check(f"{prefix}friction", not self.active or dim == 2, disks, self.friction)
        gapped = not self.active or self.gap is not None
        _check(f"{prefix}gap", gapped, f"> 0 m when {prefix}friction > 0", self.gap)


@dataclass(frozen=True)
class GenerationConfig:
    """A seeded polydisperse packing made by deposition (``grains.generation.deposit``).

    ``count`` grains with radii (m) in [radius_min, radius_max]: ``uniform`` draws them uniformly,
    ``bidisperse`` gives half the grains each radius. ``material`` is an index into materials.
    ``bed_file``: a bed file (``grains.bed_file``) to read the deposit from when it exists (made
    with the same settings, else refused), or to write it into when it does not; "": none.
    ``method``: ``gravity``, the grains fall from a loose lattice and settle under the contact
    solver; ``sequential`` (disks only), each grain is seated in turn where it first rests
    (``grains.sequential``), then the bed settles under the solver from there: the same
    packing fraction in a small fraction of the steps.
    """

    count: int = 1000
    radius_min: float = 1e-3
    radius_max: float = 1e-3
    distribution: Literal["uniform", "bidisperse"] = "uniform"
    seed: int = 0
    material: int = 0
    bed_file: str = ""
    method: Literal["gravity", "sequential"] = "gravity"

    def __post_init__(self):
        _check("count", self.count >= 1, ">= 1", self.count)
        _check(
            "method", self.method in ("gravity", "sequential"), "'gravity' or 'sequential'",
            self.method,
        )  # fmt: skip
        _check("radius_min", self.radius_min > 0, "> 0", self.radius_min)
        _check("radius_max", self.radius_max >= self.radius_min, ">= radius_min", self.radius_max)
        _check(
            "distribution",
            self.distribution in ("uniform", "bidisperse"),
            "'uniform' or 'bidisperse'",
            self.distribution,
        )
        _check("material", self.material >= 0, ">= 0", self.material)


@dataclass(frozen=True)
class GrainsConfig:
    """The ``grains`` scene section."""

    materials: tuple[Material, ...] = (Material(),)
    contact: ContactConfig = field(default_factory=ContactConfig)
    gauss_seidel: GaussSeidelConfig = field(default_factory=GaussSeidelConfig)
    generation: GenerationConfig = field(default_factory=GenerationConfig)
    plates: PlatesConfig = field(default_factory=PlatesConfig)

    def __post_init__(self):
        _check("materials", len(self.materials) >= 1, "at least one material", self.materials)
        names = [m.name for m in self.materials]
        _check("materials", len(set(names)) == len(names), "uniquely named", names)
        for pair in self.contact.pairs:
            for name in (pair.material_a, pair.material_b):
                _check("contact.pairs", name in names, f"materials among {names}", name)
        _check(
            "generation.material",
            self.generation.material < len(self.materials),
            f"< {len(self.materials)} (the number of materials)",
            self.generation.material,
        )

    def material_index(self, name: str) -> int:
        """Index of the material called ``name``."""
        names = [m.name for m in self.materials]
        if name not in names:
            raise ValueError(f"material: must be one of {names} (got {name!r})")
        return names.index(name)

    def friction_matrix(self) -> np.ndarray:
        """Symmetric (n_materials, n_materials) array of friction coefficients."""
        n = len(self.materials)
        mu = np.full((n, n), self.contact.friction)
        for pair in self.contact.pairs:
            a, b = self.material_index(pair.material_a), self.material_index(pair.material_b)
            mu[a, b] = mu[b, a] = pair.friction
        return mu
