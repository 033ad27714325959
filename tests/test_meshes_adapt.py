"""Mesh adaptation along a = 0.5: the parameters, the grain-size floor, the new mesh (names,
exact sides, sizes) and the transfer of fields (exact for P1 fields, integral(a phi) kept)."""

import dolfinx
import numpy as np
import pytest
from mpi4py import MPI

from coupling.locate import GrainLocator
from coupling.porosity import PorosityField, grain_volume
from coupling.transfer import conserve_product, integral, remesh_fields, transfer
from meshes import AdaptSpec, InletSpec, MeshSpec, build_mesh, check_against_grains
from meshes.adapt import MIN_EDGE_FACTOR, remesh

MESH = MeshSpec(
    dim=2, size=(0.1, 0.1), cell_size=1e-2, inlets=(InletSpec(width=4e-3, cell_size=4e-3),)
)
ADAPT = AdaptSpec(every=5, min_cell_size=2.5e-3, band_width=3e-3, growth=1e-2)
R, EPS = 0.025, 3e-3


def bubble(x):
    return 0.5 * (1.0 + np.tanh((np.hypot(x[0] - 0.05, x[1] - 0.05) - R) / EPS))


def global_cells(domain) -> int:
    return domain.comm.allreduce(domain.mesh.topology.index_map(2).size_local, op=MPI.SUM)


@pytest.fixture(scope="module")
def old():
    domain = build_mesh(MESH, MPI.COMM_WORLD)
    V = dolfinx.fem.functionspace(domain.mesh, ("Lagrange", 1))
    a, phi = dolfinx.fem.Function(V, name="a"), dolfinx.fem.Function(V, name="phi")
    a.interpolate(bubble)
    phi.interpolate(lambda x: 0.7 + 0.3 * np.sin(40 * x[0]) * np.cos(30 * x[1]))
    return domain, a, phi


@pytest.fixture(scope="module")
def adapted(old):
    domain, a, phi = old
    return remesh(domain, ADAPT, MESH, a)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"every": -1}, "every"),
        ({"min_cell_size": 0.0}, "min_cell_size"),
        ({"max_cell_size": 1e-4}, "max_cell_size"),
        ({"band_width": -1.0}, "band_width"),
        ({"growth": 0.0}, "growth"),
        ({"min_cell_size_over_grain_diameter": 0.5}, "min_cell_size_over_grain_diameter"),
        ({"levels": (0.5, 1.0)}, "levels"),
        ({"levels": ()}, "levels"),
    ],
)
def test_bad_parameters_name_their_field(kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field}: must be"):
        AdaptSpec(**kwargs)


def test_max_cell_size_may_not_exceed_the_mesh_cell_size():
    with pytest.raises(ValueError, match=r"^max_cell_size: must be <= the mesh's cell_size"):
        AdaptSpec(max_cell_size=2e-2).sizes(MESH)
    assert AdaptSpec(min_cell_size=1e-3).sizes(MESH) == (1e-3, 1e-2, 4e-2)


def test_min_cell_size_below_the_grain_multiple_is_refused():
    spec = AdaptSpec(min_cell_size=1.9e-4, min_cell_size_over_grain_diameter=2.0)
    with pytest.raises(
        ValueError, match=r"^min_cell_size: must be >= 2 x grain diameter = 0.0002 m"
    ):
        check_against_grains(spec, 1e-4)
    check_against_grains(AdaptSpec(min_cell_size=2e-4), 1e-4)  # exactly the multiple is fine


def test_a_mesh_from_a_file_cannot_be_remeshed(old):
    domain, a, _ = old
    with pytest.raises(ValueError, match=r"^file: a mesh read from a .msh file"):
        remesh(domain, ADAPT, MeshSpec(dim=2, file="x.msh"), a)


@pytest.mark.mpi
def test_remeshed_mesh_keeps_names_and_exact_sides(old, adapted):
    domain, _, _ = old
    assert adapted.boundaries == domain.boundaries
    lengths = {"bottom": 0.1 - 4e-3, "inlet": 4e-3, "top": 0.1, "left": 0.1, "right": 0.1}
    for name, exact in lengths.items():
        assert adapted.boundary_size(name) == pytest.approx(exact, rel=1e-12, abs=0), name
    assert adapted.volume() == pytest.approx(0.01, rel=1e-12, abs=0)
    assert global_cells(adapted) > 2 * global_cells(domain)


@pytest.mark.mpi
def test_cells_are_never_smaller_than_the_min_size_and_refined_at_the_interface(adapted):
    mesh = adapted.mesh
    owned = np.arange(mesh.topology.index_map(2).size_local, dtype=np.int32)
    h = mesh.h(2, owned)  # longest edge of each cell
    smallest = mesh.comm.allreduce(float(h.min()) if h.size else np.inf, op=MPI.MIN)
    assert smallest >= MIN_EDGE_FACTOR * ADAPT.min_cell_size
    # cells crossing the contour are close to the min size
    centers = dolfinx.mesh.compute_midpoints(mesh, 2, owned)
    r = np.hypot(centers[:, 0] - 0.05, centers[:, 1] - 0.05)
    near = h[np.abs(r - R) < 1e-3]
    largest_near = mesh.comm.allreduce(float(near.max()) if near.size else 0.0, op=MPI.MAX)
    assert largest_near <= 1.6 * ADAPT.min_cell_size


@pytest.mark.mpi
def test_transfer_is_exact_for_p1_fields(old, adapted):
    domain, _, _ = old
    V0 = dolfinx.fem.functionspace(domain.mesh, ("Lagrange", 1))
    W0 = dolfinx.fem.functionspace(domain.mesh, ("Lagrange", 1, (2,)))
    p, v = dolfinx.fem.Function(V0), dolfinx.fem.Function(W0)
    p.interpolate(lambda x: 2.0 * x[0] - 3.0 * x[1] + 1.0)
    v.interpolate(lambda x: np.stack([x[1], 5.0 * x[0] - x[1]]))
    V1 = dolfinx.fem.functionspace(adapted.mesh, ("Lagrange", 1))
    W1 = dolfinx.fem.functionspace(adapted.mesh, ("Lagrange", 1, (2,)))
    moved = transfer({"p": p, "v": v}, {"p": V1, "v": W1})
    p_exact, v_exact = dolfinx.fem.Function(V1), dolfinx.fem.Function(W1)
    p_exact.interpolate(lambda x: 2.0 * x[0] - 3.0 * x[1] + 1.0)
    v_exact.interpolate(lambda x: np.stack([x[1], 5.0 * x[0] - x[1]]))
    for name, exact in (("p", p_exact), ("v", v_exact)):
        error = np.max(np.abs(moved[name].x.array - exact.x.array), initial=0.0)
        assert MPI.COMM_WORLD.allreduce(error, op=MPI.MAX) < 1e-13, name


@pytest.mark.mpi
def test_remesh_keeps_integral_of_a_phi_and_bounds(old):
    domain, a, phi = old
    result = remesh_fields(domain, ADAPT, MESH, {"a": a, "phi": phi})
    report = result.conservation
    target = integral(a, phi)
    new_a, new_phi = result.functions["a"], result.functions["phi"]
    assert report.target == pytest.approx(target, rel=1e-14)
    assert abs(integral(new_a, new_phi) - target) / target < 1e-12  # the issue asks 1e-3
    assert report.error_before > 1e-9  # plain interpolation alone does not conserve it
    comm = MPI.COMM_WORLD
    assert comm.allreduce(float(new_a.x.array.min()), op=MPI.MIN) >= 0.0
    assert comm.allreduce(float(new_a.x.array.max()), op=MPI.MAX) <= 1.0 + 1e-15


def test_conservation_refuses_a_field_without_interface(old):
    domain, _, phi = old
    flat = dolfinx.fem.Function(phi.function_space)
    flat.x.array[:] = 1.0
    with pytest.raises(RuntimeError, match=r"^a: no interface"):
        conserve_product(flat, phi, 0.5 * integral(phi))
    report = conserve_product(flat, phi, 0.5 * integral(phi), require_interface=False)
    assert report.correction == 0.0 and np.all(flat.x.array == 1.0)


@pytest.mark.mpi
def test_grain_state_is_untouched_and_porosity_recomputed_from_grains(old):
    domain, a, phi = old
    rng = np.random.default_rng(3)
    positions = np.column_stack([rng.uniform(0.01, 0.09, (200, 2)), np.zeros(200)])
    radius = np.full(200, 4e-4)
    volumes = grain_volume(radius, 2)
    before = [arr.tobytes() for arr in (positions, radius, volumes)]

    def from_grains(mesh_domain, phi_out):
        locator = GrainLocator(mesh_domain.mesh)
        field = PorosityField(phi_out.function_space, locator)
        field.update(locator.locate(positions), volumes, phi_out)

    phi_grains = dolfinx.fem.Function(phi.function_space)
    from_grains(domain, phi_grains)
    fields = {"a": a, "phi": phi_grains}
    result = remesh_fields(domain, ADAPT, MESH, fields, update_porosity=from_grains)
    assert [arr.tobytes() for arr in (positions, radius, volumes)] == before
    new_phi = result.functions["phi"]
    solid = 0.01 - integral(new_phi)
    assert solid == pytest.approx(volumes.sum(), rel=1e-10)
    assert result.conservation.error_after < 1e-12


@pytest.mark.mpi
def test_the_adapted_mesh_does_not_depend_on_the_number_of_ranks():
    # a fine band, where round-off in a (which differs with the partition) changed the mesh
    spec = MeshSpec(cell_size=5e-3, inlets=(InletSpec(width=2e-3, cell_size=2e-3),))
    adapt = AdaptSpec(min_cell_size=5e-4, band_width=4e-3)

    def tanh_bubble(x):
        return 0.5 * (1.0 + np.tanh((np.hypot(x[0] - 0.05, x[1] - 0.05) - 0.02) / 2e-3))

    def adapted_cells(comm):
        domain = build_mesh(spec, comm)
        a = dolfinx.fem.Function(dolfinx.fem.functionspace(domain.mesh, ("Lagrange", 1)))
        a.interpolate(tanh_bubble)
        return global_cells(remesh(domain, adapt, spec, a))

    world = MPI.COMM_WORLD
    cells = adapted_cells(world)
    serial = adapted_cells(MPI.COMM_SELF) if world.rank == 0 else None
    assert world.bcast(serial, root=0) == cells


@pytest.mark.mpi
def test_remesh_in_3d_keeps_names_volume_and_integral():
    spec = MeshSpec(dim=3, size=(0.02, 0.02, 0.02), cell_size=5e-3, inlets=(InletSpec(width=4e-3),))
    domain = build_mesh(spec, MPI.COMM_WORLD)
    V = dolfinx.fem.functionspace(domain.mesh, ("Lagrange", 1))
    a, phi = dolfinx.fem.Function(V), dolfinx.fem.Function(V)
    a.interpolate(lambda x: 0.5 * (1 + np.tanh((np.linalg.norm(x - 0.01, axis=0) - 6e-3) / 1e-3)))
    phi.x.array[:] = 0.9
    adapt = AdaptSpec(min_cell_size=2e-3, band_width=1e-3, growth=4e-3)
    result = remesh_fields(domain, adapt, spec, {"a": a, "phi": phi})
    new = result.domain
    assert new.boundaries == domain.boundaries
    assert new.volume() == pytest.approx(8e-6, rel=1e-12)
    assert new.boundary_size("inlet") == pytest.approx(1.6e-5, rel=1e-12)
    cells = new.comm.allreduce(new.mesh.topology.index_map(3).size_local, op=MPI.SUM)
    assert cells > new.comm.allreduce(domain.mesh.topology.index_map(3).size_local, op=MPI.SUM)
    assert result.conservation.error_after < 1e-12


@pytest.mark.mpi
def test_seeds_refine_where_there_is_no_interface_yet(old):
    domain, _, _ = old
    liquid = dolfinx.fem.Function(dolfinx.fem.functionspace(domain.mesh, ("Lagrange", 1)))
    liquid.x.array[:] = 1.0  # no a = 0.5 contour: only the seeds (the inlet) refine
    inlet = domain.boundary_segments("inlet")
    seeds = np.concatenate([inlet.reshape(-1, 2), inlet.mean(axis=1)])
    plain = remesh(domain, ADAPT, MESH, liquid)
    seeded = remesh(domain, ADAPT, MESH, liquid, seeds)
    assert global_cells(plain) == global_cells(domain)  # the builder's own mesh again
    assert global_cells(seeded) > global_cells(plain)
    mesh = seeded.mesh
    owned = np.arange(mesh.topology.index_map(2).size_local, dtype=np.int32)
    h = mesh.h(2, owned)
    centers = dolfinx.mesh.compute_midpoints(mesh, 2, owned)
    near = h[np.hypot(centers[:, 0] - 0.05, centers[:, 1]) < ADAPT.band_width]
    largest = mesh.comm.allreduce(float(near.max()) if near.size else 0.0, op=MPI.MAX)
    assert 0.0 < largest <= 1.6 * ADAPT.min_cell_size


@pytest.mark.mpi
def test_porosity_correction_restores_the_pore_volume_within_the_floor(old):
    from coupling.transfer import conserve_porosity

    _, _, phi = old
    floor = 0.05
    porosity = dolfinx.fem.Function(phi.function_space)
    porosity.interpolate(lambda x: np.clip(0.5 + 0.6 * np.sin(60 * x[0] * x[1]), floor, 1.0))
    before = porosity.x.array.copy()
    target = 0.999 * integral(porosity)
    c = conserve_porosity(porosity, target, floor)
    assert c != 0.0
    assert integral(porosity) == pytest.approx(target, rel=1e-13, abs=0)
    values = porosity.x.array
    assert np.all(values >= floor) and np.all(values <= 1.0)
    fixed = (before == floor) | (before == 1.0)
    assert np.all(values[fixed] == before[fixed])
    with pytest.raises(RuntimeError, match=r"^phi: the pore volume correction"):
        conserve_porosity(porosity, 0.5 * target, floor)
