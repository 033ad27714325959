"""Generated meshes: named boundaries exist, lengths/areas/volumes and inlet widths are exact,
sizes follow the size field, and the geometry does not depend on the partition."""

import numpy as np
import pytest
from mpi4py import MPI

from meshes import SIDE_NAMES, BandSpec, InletSpec, MeshSpec, build_mesh

EXACT = 1e-12

SPEC_2D = MeshSpec(
    dim=2,
    size=(0.03, 0.02),
    origin=(-0.01, 0.5),
    cell_size=2e-3,
    inlets=(
        InletSpec(center=(-0.0095,), width=1e-3),  # touches the left corner
        InletSpec(center=(0.0052,), width=7e-4, cell_size=1e-4, name="jet"),
        InletSpec(center=(0.0117,), width=1.3e-3),
    ),
    bands=(BandSpec(y_min=0.51, y_max=0.512, cell_size=5e-4),),
    levels=(0.505, 0.5105),
)

SPEC_3D = MeshSpec(
    dim=3,
    size=(0.02, 0.015, 0.01),
    origin=(0.0, -0.005, 0.002),
    cell_size=4e-3,
    inlets=(InletSpec(center=(0.006, 0.006), width=3e-3), InletSpec(center=(0.015, 0.007))),
    levels=(-0.001,),
)


def global_count(domain, name):
    fdim = domain.mesh.topology.dim - 1
    owned = domain.mesh.topology.index_map(fdim).size_local
    return domain.comm.allreduce(int(np.sum(domain.facets(name) < owned)), op=MPI.SUM)


def expected_sizes(spec):
    """Exact length/area of every boundary of a generated rectangle or box."""
    lx, ly = spec.size[:2]
    if spec.dim == 2:
        widths = dict(zip(spec.inlet_names, (i.width for i in spec.inlets), strict=True))
        sides = {"bottom": lx - sum(widths.values()), "top": lx, "left": ly, "right": ly}
    else:
        lz = spec.size[2]
        widths = dict(zip(spec.inlet_names, (i.width**2 for i in spec.inlets), strict=True))
        sides = {
            "bottom": lx * lz - sum(widths.values()),
            "top": lx * lz,
            "left": ly * lz,
            "right": ly * lz,
            "back": lx * ly,
            "front": lx * ly,
        }
    return sides | widths


@pytest.fixture(scope="module", params=[SPEC_2D, SPEC_3D], ids=["2d", "3d"])
def built(request):
    return request.param, build_mesh(request.param, MPI.COMM_WORLD)


@pytest.mark.mpi
def test_every_named_boundary_exists(built):
    spec, domain = built
    assert set(domain.boundaries) == set(SIDE_NAMES[spec.dim]) | set(spec.inlet_names)
    for name in domain.boundaries:
        assert global_count(domain, name) > 0, name
    assert domain.vertical_axis == 1 and domain.gdim == spec.dim


@pytest.mark.mpi
def test_boundary_sizes_and_volume_are_exact(built):
    spec, domain = built
    for name, exact in expected_sizes(spec).items():
        assert domain.boundary_size(name) == pytest.approx(exact, rel=EXACT, abs=0), name
    assert domain.volume() == pytest.approx(np.prod(spec.size), rel=EXACT, abs=0)
    # the sides cover the whole boundary: no facet is left untagged
    assert sum(domain.boundary_size(n) for n in domain.boundaries) == pytest.approx(
        sum(expected_sizes(spec).values()), rel=EXACT
    )


@pytest.mark.mpi
def test_inlet_width_is_exact(built):
    spec, domain = built
    axes = [0] if spec.dim == 2 else [0, 2]
    for i, name in enumerate(spec.inlet_names):
        vertices = domain.boundary_segments(name).reshape(-1, spec.dim)
        assert np.all(vertices[:, 1] == spec.lower[1])  # on the bottom
        for axis, center in zip(axes, spec.inlet_center(i), strict=True):
            lo, hi = vertices[:, axis].min(), vertices[:, axis].max()
            assert hi - lo == pytest.approx(spec.inlets[i].width, rel=EXACT, abs=0), name
            assert 0.5 * (lo + hi) == pytest.approx(center, rel=EXACT, abs=EXACT), name


@pytest.mark.mpi
def test_boundary_segments_are_partition_independent_and_outward(built):
    spec, domain = built
    world = domain.boundary_segments()
    serial = build_mesh(spec, MPI.COMM_SELF).boundary_segments()
    np.testing.assert_array_equal(world, serial)
    total = sum(global_count(domain, n) for n in domain.boundaries)
    assert world.shape == (total, spec.dim, spec.dim)
    assert np.unique(world.reshape(total, -1), axis=0).shape[0] == total  # no duplicates
    # outward normals: every facet's normal points away from the domain's centre
    edges = world[:, 1] - world[:, 0]
    if spec.dim == 2:
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
    else:
        normals = np.cross(edges, world[:, 2] - world[:, 0])
    centre = 0.5 * (np.array(spec.lower) + np.array(spec.upper))
    assert np.all(np.einsum("ij,ij->i", normals, world.mean(axis=1) - centre) > 0)
    # the bottom's facets have normal -y
    bottom = domain.boundary_segments(["bottom", *spec.inlet_names])
    e = bottom[:, 1] - bottom[:, 0]
    n = (
        np.stack([e[:, 1], -e[:, 0]], 1)
        if spec.dim == 2
        else np.cross(e, bottom[:, 2] - bottom[:, 0])
    )
    assert np.all(n[:, 1] < 0)


def facet_lengths(segments):
    return np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1)


@pytest.mark.mpi
def test_cell_sizes_follow_the_size_field(comm):
    domain = build_mesh(SPEC_2D, comm)
    for i, name in enumerate(SPEC_2D.inlet_names):
        h = facet_lengths(domain.boundary_segments(name))
        target = SPEC_2D.inlet_cell_size(i)
        assert h.max() <= 1.3 * target, name  # refined on the inlet
        assert h.size >= round(SPEC_2D.inlets[i].width / target), name
    top = facet_lengths(domain.boundary_segments("top"))
    assert 0.7 * SPEC_2D.cell_size <= np.median(top) <= 1.3 * SPEC_2D.cell_size
    # the band: its cells are about its cell size, those far from it the mesh's
    tdim = domain.mesh.topology.dim
    owned = domain.mesh.topology.index_map(tdim).size_local
    from dolfinx.mesh import entities_to_geometry

    cells = np.arange(owned, dtype=np.int32)
    x = domain.mesh.geometry.x[entities_to_geometry(domain.mesh, tdim, cells)]
    y = x[:, :, 1].mean(axis=1)
    edge = np.linalg.norm(x[:, 1] - x[:, 0], axis=1)
    band = SPEC_2D.bands[0]
    in_band = comm.allgather(edge[(y > band.y_min) & (y < band.y_max)])
    far = comm.allgather(edge[y > band.y_max + 3 * SPEC_2D.cell_size])
    assert np.median(np.concatenate(in_band)) <= 1.3 * band.cell_size
    assert np.median(np.concatenate(far)) >= 0.7 * SPEC_2D.cell_size


def test_the_same_spec_gives_the_same_mesh():
    first = build_mesh(SPEC_2D, MPI.COMM_SELF)
    second = build_mesh(SPEC_2D, MPI.COMM_SELF)
    np.testing.assert_array_equal(first.mesh.geometry.x, second.mesh.geometry.x)
    np.testing.assert_array_equal(first.mesh.geometry.dofmaps[0], second.mesh.geometry.dofmaps[0])


@pytest.mark.mpi
def test_inlets_covering_the_whole_bottom_leave_no_bottom(comm):
    spec = MeshSpec(
        size=(0.004, 0.004),
        cell_size=1e-3,
        inlets=(InletSpec(center=(0.001,), width=2e-3), InletSpec(center=(0.003,), width=2e-3)),
    )
    domain = build_mesh(spec, comm)
    assert set(domain.boundaries) == {"top", "left", "right", "inlet", "inlet_2"}
    assert domain.boundary_size("inlet_2") == pytest.approx(2e-3, rel=EXACT)
    with pytest.raises(ValueError, match="^boundary 'bottom': not in this mesh"):
        domain.tag("bottom")


@pytest.mark.mpi
@pytest.mark.parametrize("dim", [2, 3])
def test_boundary_segments_of_any_tagged_mesh_are_outward(comm, dim):
    import dolfinx

    from meshes import tag_boundaries

    if dim == 2:
        mesh = dolfinx.mesh.create_unit_square(comm, 5, 4)
    else:
        mesh = dolfinx.mesh.create_unit_cube(comm, 3, 2, 2)
    domain = tag_boundaries(mesh, {"all": lambda x: np.full(x.shape[1], True)})
    segments = domain.boundary_segments("all")
    assert segments.shape[0] == (2 * (5 + 4) if dim == 2 else 4 * (6 + 6 + 4))
    edges = segments[:, 1] - segments[:, 0]
    if dim == 2:
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
    else:
        normals = np.cross(edges, segments[:, 2] - segments[:, 0])
    assert np.all(np.einsum("ij,ij->i", normals, segments.mean(axis=1) - 0.5) > 0)


def test_a_callers_gmsh_session_is_left_open():
    import gmsh

    gmsh.initialize(argv=[], readConfigFiles=False, interruptible=False)
    try:
        gmsh.model.add("mine")
        gmsh.model.add("other")
        gmsh.model.setCurrent("mine")
        domain = build_mesh(MeshSpec(size=(0.01, 0.01), cell_size=2e-3), MPI.COMM_SELF)
        assert domain.volume() == pytest.approx(1e-4, rel=EXACT)
        assert gmsh.isInitialized() and gmsh.model.getCurrent() == "mine"
    finally:
        gmsh.finalize()


@pytest.mark.mpi
@pytest.mark.parametrize(
    ("raised", "expected"), [(ValueError("x: bad"), ValueError), (Exception("oops"), RuntimeError)]
)
def test_an_error_on_rank_0_is_raised_on_every_rank(comm, raised, expected):
    from meshes.gmsh_session import domain_from_root

    def failing_model():
        raise raised

    with pytest.raises(expected):
        domain_from_root(comm, "failing", failing_model)
    import gmsh

    assert not gmsh.isInitialized()  # the session was closed


@pytest.mark.mpi
def test_levels_are_lines_of_vertices_that_no_cell_crosses(built):
    spec, domain = built
    mesh = domain.mesh
    x = mesh.geometry.x
    cells = mesh.geometry.dofmaps[0]
    owned = mesh.topology.index_map(mesh.topology.dim).size_local
    y = x[cells[:owned], 1]
    for level in spec.levels:
        crossing = np.sum((y.min(axis=1) < level) & (y.max(axis=1) > level))
        on_level = np.sum(np.any(y == level, axis=1))
        assert domain.comm.allreduce(int(crossing), op=MPI.SUM) == 0
        assert domain.comm.allreduce(int(on_level), op=MPI.SUM) > 0
