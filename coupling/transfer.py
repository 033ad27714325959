"""Fields moved onto a new mesh after a remesh, with the gas and liquid volumes kept.

Every field is moved by dolfinx's non-matching interpolation (nodal values of the new mesh
evaluated on the old one, across ranks: ``dolfinx.fem.create_interpolation_data`` then
``Function.interpolate_nonmatching``). That is not conservative: the liquid volume
integral(a phi) changes by the interpolation error of a across the interface.
``conserve_product`` then restores it with an additive correction confined to the interface,

    a <- a + c w(a),    w(a) = 4 a (1 - a) for 0 <= a <= 1, 0 elsewhere,
    c = (target - integral(a phi)) / integral(w phi),

so pure gas (a = 0) and pure liquid (a = 1) are untouched, and for |c| <= 1/4 the map
a -> a + c w(a) is monotone on [0, 1], so values in [0, 1] stay in [0, 1]. Since the correction
is linear in c and integral(a phi) is exact for P1 x P1 (degree 2 quadrature), one step restores
the target to round-off.

Grains never enter here: the new mesh's porosity can be recomputed from the grains (by the
caller, for example with ``coupling.porosity.PorosityField`` on a new locator) before
``conserve_product`` fixes a against it. ``transfer_fluid`` does all of it for a whole
FluidSolver state (every time level), as ``CoupledSimulation.remesh`` uses it.
"""

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import dolfinx
import numpy as np
import ufl
from mpi4py import MPI

from meshes.adapt import AdaptSpec, remesh
from meshes.domain import Domain
from meshes.spec import MeshSpec

log = logging.getLogger(__name__)

#: largest |c| of the interface correction that keeps a -> a + c w(a) monotone on [0, 1]
MAX_CORRECTION = 0.25
#: integral(w phi) / |target| below which there is no interface to correct on (round-off)
NO_ROOM = 1e-12


def _padding(mesh) -> float:
    """Bounding-box padding for point location: a tiny fraction of the domain's extent, m."""
    x = mesh.geometry.x
    lo = x.min(axis=0) if x.size else np.full(3, np.inf)
    hi = -(x.max(axis=0) if x.size else np.full(3, -np.inf))
    bounds = np.concatenate([lo, hi])
    mesh.comm.Allreduce(MPI.IN_PLACE, bounds, op=MPI.MIN)
    return 1e-10 * float(np.max(-bounds[3:] - bounds[:3]))


def transfer(
    old_functions: Mapping[str, dolfinx.fem.Function],
    new_spaces: Mapping[str, dolfinx.fem.FunctionSpace],
) -> dict[str, dolfinx.fem.Function]:
    """Each old function interpolated into the new space of the same name. Collective.

    Raises:
        RuntimeError: a node of a new mesh lies outside the old mesh (different geometries).
    """
    missing = set(old_functions) ^ set(new_spaces)
    if missing:
        raise ValueError(f"new_spaces: must name the same fields as old_functions ({missing})")
    data: dict[tuple[int, int], object] = {}
    out = {}
    for name, old in old_functions.items():
        V = new_spaces[name]
        key = (id(V), id(old.function_space.mesh))
        if key not in data:
            tdim = V.mesh.topology.dim
            num_cells = V.mesh.topology.index_map(tdim).size_local
            cells = np.arange(num_cells, dtype=np.int32)
            ownership = dolfinx.fem.create_interpolation_data(
                V, old.function_space, cells, padding=_padding(old.function_space.mesh)
            )
            lost = V.mesh.comm.allreduce(int(np.sum(ownership.src_owner < 0)), op=MPI.SUM)
            if lost:
                raise RuntimeError(
                    f"{name}: {lost} nodes of the new mesh are outside the old mesh "
                    "(transfer needs the same geometry)"
                )
            data[key] = (cells, ownership)
        cells, ownership = data[key]
        new = dolfinx.fem.Function(V, name=old.name)
        new.interpolate_nonmatching(old, cells, ownership)
        new.x.scatter_forward()
        out[name] = new
    return out


def integral(*factors: dolfinx.fem.Function) -> float:
    """integral over the domain of the product of the factors (m^dim times their units)."""
    mesh = factors[0].function_space.mesh
    expr = factors[0]
    for f in factors[1:]:
        expr = expr * f
    local = dolfinx.fem.assemble_scalar(dolfinx.fem.form(expr * ufl.dx(domain=mesh)))
    return float(mesh.comm.allreduce(local, op=MPI.SUM))


@dataclass(frozen=True)
class ConservationReport:
    """Attributes:
    target: integral(a phi) to keep, m^dim.
    before: integral(a phi) after interpolation, before the correction.
    after: after the correction.
    correction: c of the module docstring (dimensionless).
    """

    target: float
    before: float
    after: float
    correction: float

    @property
    def error_before(self) -> float:
        """|before - target| / |target|."""
        return abs(self.before - self.target) / abs(self.target)

    @property
    def error_after(self) -> float:
        """|after - target| / |target|."""
        return abs(self.after - self.target) / abs(self.target)


def conserve_product(
    a, phi, target: float, *, require_interface: bool = True
) -> ConservationReport:
    """Correct the P1 concentration ``a`` in place so that integral(a phi) = ``target``.

    Without an interface (no 0 < a < 1 beyond round-off: integral(w phi) below
    ``NO_ROOM`` |target|), nothing can be corrected: an error, or with
    ``require_interface=False`` a logged warning (unless it is off by round-off only) and ``a``
    left as it is.

    Raises:
        RuntimeError: no interface to correct on, or |c| > 1/4 (the fields moved too much).
    """
    before = integral(a, phi)
    values = a.x.array
    inside = (values >= 0.0) & (values <= 1.0)
    weight = dolfinx.fem.Function(a.function_space)
    weight.x.array[:] = np.where(inside, 4.0 * values * (1.0 - values), 0.0)
    room = integral(weight, phi)
    if before == target:
        return ConservationReport(target, before, before, 0.0)
    no_room = room <= NO_ROOM * abs(target)  # a = 1 - 1e-16 is no interface
    if no_room and not require_interface:
        off = abs(before - target) > 1e-12 * abs(target)
        if off and a.function_space.mesh.comm.rank == 0:
            log.warning("a: no interface, integral(a phi) left off by %.3g", before - target)
        return ConservationReport(target, before, before, 0.0)
    if no_room:
        raise RuntimeError(
            f"a: no interface (0 < a < 1) to carry the volume correction {target - before!r} m^dim"
        )
    c = (target - before) / room
    if abs(c) > MAX_CORRECTION:
        raise RuntimeError(
            f"a: the volume correction c = {c!r} exceeds {MAX_CORRECTION} (a would leave "
            "[0, 1]); the transfer lost too much: remesh more often or refine the band"
        )
    values += c * weight.x.array
    a.x.scatter_forward()
    return ConservationReport(target, before, integral(a, phi), c)


def conserve_porosity(phi, target: float, floor: float) -> float:
    """Correct the P1 porosity ``phi`` in place so that integral(phi) = ``target`` (m^dim):
    phi <- phi + c w(phi), w = 4 (phi - floor) (1 - phi) / (1 - floor)^2 on [floor, 1], so
    that nodes at the floor and free of grains keep their value and, for |c| <= 1/4, values in
    [floor, 1] stay there. Collective. Returns c.

    After a remesh the porosity recomputed from the grains misses what the old one held
    (clipping at the floor on the new nodal volumes, the relaxation's memory); this gives the
    fluid back the same pore volume, so that both integral(a phi) and integral((1 - a) phi)
    can be kept.

    Raises:
        RuntimeError: no node between the floor and 1, or |c| > 1/4.
    """
    before = integral(phi)
    if before == target:
        return 0.0
    values = phi.x.array
    inside = (values >= floor) & (values <= 1.0)
    weight = dolfinx.fem.Function(phi.function_space)
    weight.x.array[:] = np.where(inside, 4.0 * (values - floor) * (1.0 - values), 0.0)
    weight.x.array[:] /= (1.0 - floor) ** 2
    room = integral(weight)
    if room <= NO_ROOM * abs(target):
        raise RuntimeError(f"phi: no porosity between the floor {floor} and 1 to correct on")
    c = (target - before) / room
    if abs(c) > MAX_CORRECTION:
        raise RuntimeError(
            f"phi: the pore volume correction c = {c!r} exceeds {MAX_CORRECTION} (phi would "
            f"leave [{floor}, 1]): the porosity on the new mesh differs too much"
        )
    values += c * weight.x.array
    phi.x.scatter_forward()
    return c


@dataclass
class RemeshResult:
    """Attributes:
    domain: the new Domain.
    functions: the fields on the new mesh, by the names given.
    conservation: the integral(a phi) correction.
    """

    domain: Domain
    functions: dict[str, dolfinx.fem.Function]
    conservation: ConservationReport


def remesh_fields(
    domain: Domain,
    spec: AdaptSpec,
    mesh_spec: MeshSpec,
    functions: Mapping[str, dolfinx.fem.Function],
    *,
    concentration: str = "a",
    porosity: str = "phi",
    update_porosity: Callable[[Domain, dolfinx.fem.Function], None] | None = None,
) -> RemeshResult:
    """Remesh along ``functions[concentration] = 0.5``, move every field, keep integral(a phi).

    Args:
        domain, spec, mesh_spec: as for ``meshes.adapt.remesh``.
        functions: P1 fields on ``domain``'s mesh by name (velocity, pressure, a, phi, ...).
        concentration, porosity: names of a and phi among ``functions``.
        update_porosity: optional ``f(new_domain, phi_new)`` that overwrites the interpolated
            porosity (for example from the grains, by deposition) before a is corrected.
    """
    a_old, phi_old = functions[concentration], functions[porosity]
    target = integral(a_old, phi_old)
    new_domain = remesh(domain, spec, mesh_spec, a_old)
    spaces: dict[object, dolfinx.fem.FunctionSpace] = {}
    new_spaces = {}
    for name, f in functions.items():
        element = f.function_space.ufl_element()
        if element not in spaces:
            spaces[element] = dolfinx.fem.functionspace(new_domain.mesh, element)
        new_spaces[name] = spaces[element]
    moved = transfer(functions, new_spaces)
    if update_porosity is not None:
        update_porosity(new_domain, moved[porosity])
    report = conserve_product(
        moved[concentration], moved[porosity], target, require_interface=False
    )
    if domain.comm.rank == 0:
        log.info(
            "remesh: integral(a phi) off by %.3g before the correction, %.3g after (c = %.3g)",
            report.error_before, report.error_after, report.correction,
        )  # fmt: skip
    return RemeshResult(domain=new_domain, functions=moved, conservation=report)


#: the concentration of each time level of a FluidSolver checkpoint and the porosity it is
#: multiplied by in the fluid's d(a phi)/dt
_LEVELS = (("U_a", "phi"), ("U_n_a", "phi_n"), ("U_nm1_a", "phi_nm1"))


@dataclass(frozen=True)
class FluidTransferReport:
    """What ``transfer_fluid`` did (global values).

    Attributes:
        conservation: integral(a phi) correction per time level (``U_a``, ``U_n_a``,
            ``U_nm1_a``); empty with one fluid.
        phi_integral: integral(phi) before, after recomputing it from the grains (it
            changes where the new porosity is clipped at the floor, and by the relaxation's
            memory), and after ``conserve_porosity``, m^dim.
        porosity_correction: c of ``conserve_porosity`` (0 without ``update_porosity``).
        phi_jump: max |phi - phi(grains)| on the old mesh, the lag of the relaxed porosity that a
            recomputed porosity drops (0 without ``update_porosity``).
    """

    conservation: dict[str, ConservationReport]
    phi_integral: tuple[float, float, float]
    phi_jump: float
    porosity_correction: float

    @property
    def worst_error(self) -> float:
        """Largest relative integral(a phi) error after the correction (0 with one fluid)."""
        return max((r.error_after for r in self.conservation.values()), default=0.0)


def transfer_fluid(
    old,
    new,
    *,
    update_porosity: Callable[[dolfinx.fem.Function], None] | None = None,
    old_porosity: dolfinx.fem.Function | None = None,
    porosity_floor: float = 0.0,
) -> FluidTransferReport:
    """Move a FluidSolver's state onto a new FluidSolver of the same config on another mesh.

    Every field of ``old.checkpoint()`` (the three time levels of v, p - p_h and a, the three
    porosity levels, the drag inputs) is interpolated onto ``new``'s spaces (``transfer``);
    the nodal ``load`` (a dual vector, which interpolation would not keep) is zeroed: the
    coupling rebuilds it from its debt before every step. With ``update_porosity(phi_new)``
    the current porosity is recomputed (from the grains) instead, ``phi_n`` is set to it (both
    are the last accepted level), corrected to the old integral(phi) (``conserve_porosity``
    with ``porosity_floor``), and ``phi_nm1`` keeps the interpolated difference
    ``phi_nm1 - phi_n`` (the rate BDF2 sees). Then each level's a is corrected so that its
    integral(a phi) is the old one (``conserve_product``), and ``new.restore`` takes it all
    (time, step count, dt_prev). ``old_porosity``: the porosity the grains give on the old
    mesh, to report the relaxation lag dropped. Collective.
    """
    fields, scalars = old.checkpoint()
    spaces = {name: f.function_space for name, f in new.checkpoint()[0].items()}
    targets = {a: integral(fields[a], fields[phi]) for a, phi in _LEVELS if a in fields}
    phi_before = integral(fields["phi"])
    moved = transfer(fields, spaces)
    moved["load"].x.array[:] = 0.0
    jump = c_phi = 0.0
    recomputed = integral(moved["phi"])
    if update_porosity is not None:
        lag_nm1 = moved["phi_nm1"].x.array - moved["phi_n"].x.array
        update_porosity(moved["phi"])
        recomputed = integral(moved["phi"])
        c_phi = conserve_porosity(moved["phi"], phi_before, porosity_floor)
        moved["phi_n"].x.array[:] = moved["phi"].x.array
        moved["phi_nm1"].x.array[:] = moved["phi"].x.array + lag_nm1
        if old_porosity is not None:
            local = np.abs(fields["phi"].x.array - old_porosity.x.array).max(initial=0.0)
            jump = float(old.comm.allreduce(local, op=MPI.MAX))
    reports = {
        a: conserve_product(moved[a], moved[phi], targets[a], require_interface=False)
        for a, phi in _LEVELS
        if a in targets
    }
    new.restore(moved, scalars)
    integrals = (phi_before, recomputed, integral(moved["phi"]))
    return FluidTransferReport(reports, integrals, jump, c_phi)
