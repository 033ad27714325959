"""Porosity from grains: exact solid volume conservation, clipping, the redistribution of the
solid below the floor (against a wall, over an inlet; 1 and 2 ranks), and dphi/dt."""

import logging

import dolfinx
import numpy as np
import pytest
from mpi4py import MPI

from coupling.locate import GrainLocator
from coupling.porosity import (
    PorosityField,
    PorosityParameters,
    grain_volume,
    rate_from_states,
)

COMM = MPI.COMM_WORLD


def setup(dim: int, floor: float = 0.05, redistribute: bool = True):
    if dim == 2:
        mesh = dolfinx.mesh.create_rectangle(COMM, [[0.0, 0.0], [2.0, 1.0]], [20, 10])
    else:
        mesh = dolfinx.mesh.create_box(COMM, [[0.0, 0.0, 0.0], [1.0, 1.0, 0.5]], [6, 6, 3])
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
    locator = GrainLocator(mesh)
    parameters = PorosityParameters(floor=floor, redistribute=redistribute)
    return mesh, V, locator, PorosityField(V, locator, parameters)


def owned_sum(field: PorosityField, values: np.ndarray) -> float:
    return field.locator.comm.allreduce(float(np.sum(values[: field.num_owned])))


def grains(dim: int, n: int, seed: int, radius: float):
    hi = np.array([2.0, 1.0]) if dim == 2 else np.array([1.0, 1.0, 0.5])
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 1.0, (n, dim)) * hi
    r = radius * rng.uniform(0.5, 1.5, n)
    return x, r


@pytest.mark.mpi
@pytest.mark.parametrize("dim", [2, 3])
def test_total_solid_volume_is_conserved(dim):
    mesh, V, locator, field = setup(dim)
    x, r = grains(dim, 4000, seed=dim, radius=0.006 if dim == 2 else 0.012)
    x[:5] = -1.0  # five grains outside: reported, not deposited
    volumes = grain_volume(r, dim)
    phi = dolfinx.fem.Function(V)
    location = locator.locate(x)
    np.testing.assert_array_equal(location.outside, np.arange(5))
    report = field.update(location, volumes, phi)
    expected = volumes[5:].sum()
    assert report.clipped_nodes == 0 and report.clipped_volume == 0.0
    assert abs(report.solid_volume - expected) <= 1e-12 * expected
    assert abs(owned_sum(field, field.solid.x.array) - expected) <= 1e-12 * expected
    # through the porosity itself: sum_n (1 - phi_n) V_n
    solid_from_phi = owned_sum(field, (1.0 - phi.x.array) * field.nodal_volume)
    assert abs(solid_from_phi - expected) <= 1e-12 * expected
    # V_n sums to the domain volume (area in 2D)
    domain = 2.0 if dim == 2 else 0.5
    assert abs(owned_sum(field, field.nodal_volume) - domain) <= 1e-13 * domain
    assert 0.05 < report.min_porosity < 0.95


def test_grain_volume_2d_is_area_per_unit_depth():
    np.testing.assert_allclose(grain_volume(np.array([0.5]), 2), [np.pi * 0.25], rtol=1e-15)
    np.testing.assert_allclose(grain_volume(np.array([0.5]), 3), [np.pi / 6.0], rtol=1e-15)
    with pytest.raises(ValueError, match="^gdim: must be 2 or 3"):
        grain_volume(np.array([1.0]), 1)


@pytest.mark.mpi
def test_clipping_is_counted_warned_and_its_volume_reported(caplog):
    mesh, V, locator, field = setup(2, floor=0.3, redistribute=False)
    # a dense heap in one corner: solid fraction well above 0.7 there
    rng = np.random.default_rng(2)
    x = rng.uniform(0.0, 0.3, (3000, 2))
    volumes = grain_volume(np.full(3000, 0.004), 2)
    phi = dolfinx.fem.Function(V)
    with caplog.at_level(logging.WARNING, logger="coupling.porosity"):
        report = field.update(locator.locate(x), volumes, phi)
    assert report.clipped_nodes > 0 and report.min_porosity < 0.3
    assert owned_sum(field, (phi.x.array < 0.3).astype(float)) == 0
    kept = owned_sum(field, (1.0 - phi.x.array) * field.nodal_volume)
    total = volumes.sum()
    assert abs(kept + report.clipped_volume - total) <= 1e-12 * total
    assert field.clip_events == 1 and field.clipped_volume_total == report.clipped_volume
    assert report.redistributed_nodes == 0 and report.redistributed_volume == 0.0
    assert report.sweeps == 0 and field.redistribution_events == 0
    if COMM.rank == 0:
        assert any("below the floor" in rec.getMessage() for rec in caplog.records)


def test_floor_is_validated():
    with pytest.raises(ValueError, match="^floor: must be in"):
        PorosityParameters(floor=1.0)


@pytest.mark.mpi
@pytest.mark.parametrize("dim", [2, 3])
def test_rate_of_a_moving_grain_matches_finite_differences(dim):
    mesh, V, locator, field = setup(dim)
    x0 = np.array([[0.91, 0.47]]) if dim == 2 else np.array([[0.43, 0.52, 0.27]])
    velocity = np.array([[0.3, -0.2]]) if dim == 2 else np.array([[0.3, -0.2, 0.1]])
    volumes = grain_volume(np.array([0.01]), dim)
    dt = 1e-3
    phi0, phi1, rate, fd = (dolfinx.fem.Function(V) for _ in range(4))
    loc0 = locator.locate(x0)
    field.update(loc0, volumes, phi0)
    loc1 = locator.locate(x0 + dt * velocity)
    field.update(loc1, volumes, phi1)
    held = COMM.allreduce(int(loc0.owned[0]))
    assert held == 1 and COMM.allreduce(int(loc0.cells[0] == loc1.cells[0] and loc0.owned[0])) == 1
    field.rate(loc0, volumes, velocity, rate)
    rate_from_states(phi0, phi1, dt, fd)
    scale = COMM.allreduce(np.abs(rate.x.array).max(), op=MPI.MAX)
    assert scale > 0
    # P1 weights are linear in x inside the cell: the difference quotient is exact
    err = COMM.allreduce(np.abs(rate.x.array - fd.x.array).max(), op=MPI.MAX)
    assert err <= 1e-9 * scale
    integral = owned_sum(field, rate.x.array * field.nodal_volume)
    magnitude = owned_sum(field, np.abs(rate.x.array) * field.nodal_volume)
    assert abs(integral) <= 1e-14 * magnitude
    with pytest.raises(ValueError, match="^dt: must be > 0"):
        rate_from_states(phi0, phi1, 0.0, fd)


# ---------------------------------------------------------------- redistribution below the floor
def lattice(lo, hi, spacing: float) -> np.ndarray:
    """Centres of a square (cubic) lattice of the given spacing filling the box [lo, hi]."""
    axes = [np.arange(a + spacing / 2, b, spacing) for a, b in zip(lo, hi, strict=True)]
    return np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)


def wall_bed(dim: int):
    """A bed packed against the floor y = 0 (z = 0 in 3D): a lattice of grains filling the
    first layer of cells, of solid 1.07 per unit volume there (a pressed bed of grains smaller
    than the cells). The floor's nodes, whose hat functions lie in that layer, get their whole
    share of it: raw porosity between -0.14 and 0 (the bubbling bed's lowest is -0.074); the
    next layer of nodes, half covered, has room."""
    h = 0.1 if dim == 2 else 1.0 / 6.0
    spacing = h / 5 if dim == 2 else h / 4
    hi = [2.0, h] if dim == 2 else [1.0, 1.0, h]
    x = lattice([0.0] * dim, hi, spacing)
    return x, np.full(len(x), 1.07 * spacing**dim), h


def inlet_heap(where: str):
    """A heap of solid 4 per unit area over a small stretch of the 2D floor: an inlet in its
    middle (x in [0.9, 1.1]) or the corner (x in [0, 0.2]), one cell high. Its nodes hold up to
    4 times their room (raw porosity -3): the nodes next to them cannot take it all, so the
    solid is passed on over several sweeps."""
    lo = 0.9 if where == "inlet" else 0.0
    spacing = 0.02
    x = lattice([lo, 0.0], [lo + 0.2, 0.1], spacing)
    return x, np.full(len(x), 4.0 * spacing**2)


def raw_porosity(field: PorosityField) -> np.ndarray:
    return 1.0 - field.solid.x.array / field.nodal_volume


def owned_min(field: PorosityField, values: np.ndarray) -> float:
    return field.locator.comm.allreduce(float(np.min(values[: field.num_owned])), op=MPI.MIN)


def check_redistributed(field, report, phi, volumes, floor=0.05):
    """The redistribution's promises: nothing clipped, phi >= floor, the solid volume kept."""
    total = volumes.sum()
    assert report.clipped_nodes == 0 and report.clipped_volume == 0.0
    assert owned_min(field, phi.x.array) >= floor
    kept = owned_sum(field, (1.0 - phi.x.array) * field.nodal_volume)
    assert abs(kept - total) <= 1e-12 * total
    assert abs(owned_sum(field, field.placed.x.array) - total) <= 1e-12 * total
    # the nodes below the floor were brought to it, and gave up exactly their excess
    raw = raw_porosity(field)
    below = raw < floor
    assert report.redistributed_nodes == owned_sum(field, below.astype(float)) > 0
    excess = owned_sum(field, np.where(below, (floor - raw) * field.nodal_volume, 0.0))
    assert abs(report.redistributed_volume - excess) <= 1e-9 * excess
    np.testing.assert_allclose(phi.x.array[below], floor, rtol=0.0, atol=1e-12)
    assert field.clip_events == 0 and field.redistribution_events == 1


def check_clipped_loses(V, locator, location, volumes, redistributed_phi, floor=0.05):
    """Without the redistribution the same grains lose solid volume (so the test above is not
    passed by a redistribution that does nothing)."""
    field = PorosityField(V, locator, PorosityParameters(floor=floor, redistribute=False))
    phi = dolfinx.fem.Function(V)
    report = field.update(location, volumes, phi)
    total = volumes.sum()
    kept = owned_sum(field, (1.0 - phi.x.array) * field.nodal_volume)
    assert report.clipped_volume > 1e-3 * total and report.redistributed_volume == 0.0
    assert abs(kept + report.clipped_volume - total) <= 1e-12 * total
    assert total - kept > 1e-3 * total
    # the redistributed field holds that solid at the neighbours: their porosity is lower
    assert COMM.allreduce(float(np.max(phi.x.array - redistributed_phi.x.array)), op=MPI.MAX) > 0.01
    return report


@pytest.mark.mpi
@pytest.mark.parametrize("dim", [2, 3])
def test_bed_packed_against_a_wall_keeps_its_solid(dim):
    mesh, V, locator, field = setup(dim)
    x, volumes, h = wall_bed(dim)
    location = locator.locate(x)
    phi = dolfinx.fem.Function(V)
    report = field.update(location, volumes, phi)
    height = V.tabulate_dof_coordinates()[: field.num_owned, dim - 1]
    raw = raw_porosity(field)[: field.num_owned]
    # the scene: the floor's nodes, and only they, are below the floor
    assert report.min_porosity < -0.05
    assert np.all(np.abs(height[raw < 0.05]) < 1e-12)
    assert owned_sum(field, (raw < 0.05).astype(float)) > 10
    check_redistributed(field, report, phi, volumes)
    # the excess went to the next layer of nodes in one sweep; the nodes above it are untouched
    assert report.sweeps == 1
    far = height > 1.5 * h
    assert far.any() and np.all(phi.x.array[: field.num_owned][far] == 1.0)
    lost = check_clipped_loses(V, locator, location, volumes, phi)
    assert lost.clipped_nodes == report.redistributed_nodes
    assert lost.clipped_volume == pytest.approx(report.redistributed_volume, rel=1e-9)


@pytest.mark.mpi
@pytest.mark.parametrize("where", ["inlet", "corner"])
def test_heap_over_an_inlet_keeps_its_solid(where):
    mesh, V, locator, field = setup(2)
    x, volumes = inlet_heap(where)
    location = locator.locate(x)
    phi = dolfinx.fem.Function(V)
    report = field.update(location, volumes, phi)
    assert report.min_porosity < -2.5
    check_redistributed(field, report, phi, volumes)
    # more than one ring of neighbours can hold: passed on over several sweeps, but kept near
    # the heap (it needs about 8 interior nodes' room; nothing 0.5 or more away changes)
    assert report.sweeps >= 3
    xy = V.tabulate_dof_coordinates()[: field.num_owned, :2]
    centre = np.array([1.0 if where == "inlet" else 0.0, 0.0])
    far = np.linalg.norm(xy - centre, axis=1) > 0.5
    assert np.all(phi.x.array[: field.num_owned][far] == 1.0)
    check_clipped_loses(V, locator, location, volumes, phi)


def _gathered_field(field: PorosityField, phi) -> np.ndarray:
    """The owned porosity values of every rank, in the order of their node coordinates."""
    n = field.num_owned
    xyz = field.solid.function_space.tabulate_dof_coordinates()[:n]
    comm = field.locator.comm
    xyz = np.concatenate(comm.allgather(xyz))
    values = np.concatenate(comm.allgather(phi.x.array[:n]))
    return values[np.lexsort(np.round(xyz, 9).T[::-1])]


@pytest.mark.mpi
@pytest.mark.parametrize("case", ["wall", "inlet"])
def test_redistribution_is_the_same_on_any_number_of_ranks(case):
    """On 2 ranks, every rank also builds the mesh alone (COMM_SELF): the distributed update
    gives the serial one's solid volume, lowest porosity, sweeps and field, to round-off."""
    x, volumes = wall_bed(2)[:2] if case == "wall" else inlet_heap("inlet")
    results = []
    for comm in (MPI.COMM_SELF, COMM):
        mesh = dolfinx.mesh.create_rectangle(comm, [[0.0, 0.0], [2.0, 1.0]], [20, 10])
        V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
        locator = GrainLocator(mesh)
        field = PorosityField(V, locator)
        phi = dolfinx.fem.Function(V)
        report = field.update(locator.locate(x), volumes, phi)
        check_redistributed(field, report, phi, volumes)
        kept = owned_sum(field, (1.0 - phi.x.array) * field.nodal_volume)
        lowest = owned_min(field, phi.x.array)
        moved = field.placed.x.array[: field.num_owned] != field.solid.x.array[: field.num_owned]
        results.append(
            (report, kept, lowest, _gathered_field(field, phi), comm.allgather(bool(moved.any())))
        )
    (serial, kept_1, low_1, phi_1, _), (parallel, kept_n, low_n, phi_n, moved_on) = results
    total = volumes.sum()
    assert abs(kept_n - kept_1) <= 1e-12 * total
    assert abs(low_n - low_1) <= 1e-12 and abs(parallel.min_porosity - serial.min_porosity) <= 1e-12
    assert parallel.sweeps == serial.sweeps
    assert parallel.redistributed_nodes == serial.redistributed_nodes
    assert parallel.redistributed_volume == pytest.approx(serial.redistributed_volume, rel=1e-12)
    assert phi_n.shape == phi_1.shape
    assert np.max(np.abs(phi_n - phi_1)) <= 1e-12
    if case == "wall":  # the floor runs across every rank: each one moved solid
        assert all(moved_on)


@pytest.mark.mpi
def test_redistribution_falls_back_to_clipping_and_reports_it(caplog):
    mesh, V, locator, _ = setup(2)
    x, volumes = inlet_heap("inlet")
    location = locator.locate(x)
    total = volumes.sum()
    # one sweep is not enough for this heap: what is still over after it is clipped
    field = PorosityField(V, locator, PorosityParameters(max_sweeps=1))
    phi = dolfinx.fem.Function(V)
    with caplog.at_level(logging.WARNING, logger="coupling.porosity"):
        report = field.update(location, volumes, phi)
    plain = PorosityField(V, locator, PorosityParameters(redistribute=False))
    plain_report = plain.update(location, volumes, dolfinx.fem.Function(V))
    assert report.sweeps == 1 and report.clipped_nodes > 0
    assert 0.0 < report.clipped_volume < 0.5 * plain_report.clipped_volume
    kept = owned_sum(field, (1.0 - phi.x.array) * field.nodal_volume)
    assert abs(kept + report.clipped_volume - total) <= 1e-12 * total
    assert owned_min(field, phi.x.array) >= 0.05
    assert field.clip_events == 1 and field.clipped_volume_total == report.clipped_volume
    if COMM.rank == 0:
        assert any("still over after 1 redistribution" in r.getMessage() for r in caplog.records)
    # no room for the grains anywhere: clipped at once, without sweeps
    caplog.clear()
    x = lattice([0.0, 0.0], [2.0, 1.0], 0.05)
    volumes = np.full(len(x), 0.97 * 0.05**2)  # more than the domain's room, 0.95 of its area
    field = PorosityField(V, locator)
    with caplog.at_level(logging.WARNING, logger="coupling.porosity"):
        report = field.update(locator.locate(x), volumes, phi)
    assert report.sweeps == 0 and report.clipped_nodes > 0 and report.redistributed_volume == 0.0
    if COMM.rank == 0:
        assert any("no room for the grains" in r.getMessage() for r in caplog.records)


def test_redistribution_parameters_are_validated():
    with pytest.raises(ValueError, match="^redistribute: must be True or False"):
        PorosityParameters(redistribute="yes")
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="^max_sweeps: must be an integer >= 1"):
            PorosityParameters(max_sweeps=bad)
    assert PorosityParameters().redistribute is True


def test_the_coupling_switch_of_the_redistribution_is_checked():
    from coupling.coupled import CouplingConfig

    assert CouplingConfig().porosity_redistribution is True
    with pytest.raises(ValueError, match="porosity_redistribution"):
        CouplingConfig(porosity_redistribution="yes")
