"""The mesh partition that shares out grains with the cells (``meshes.partition``): the cuts'
shares and axes, exactly where they can be balanced; on 2 ranks, the mesh and a coupled scene
with distributed grains cut by them, and a restart that repeats them."""

import numpy as np
import pytest

from meshes.partition import apply_cuts, bisection_cuts, part_shares


def _grid(nx, ny, lo, hi):
    """Cell-centre-like points of an nx x ny grid over the box [lo, hi]."""
    x = lo[0] + (np.arange(nx) + 0.5) * (hi[0] - lo[0]) / nx
    y = lo[1] + (np.arange(ny) + 0.5) * (hi[1] - lo[1]) / ny
    X, Y = np.meshgrid(x, y)
    return np.c_[X.ravel(), Y.ravel()]


def test_a_bed_at_the_bottom_of_a_tall_cell_is_cut_through_its_height():
    """Cells over a 40 x 60 cell, grains over its bottom 20: a horizontal cut cannot share
    both (the one that halves the grains leaves 1/6 of the cells below it); the vertical
    cut at the middle halves both, exactly."""
    cells = _grid(40, 60, (0, 0), (40, 60))
    grains = _grid(80, 40, (0, 0), (40, 20))
    cuts = bisection_cuts([cells, grains], 2)
    assert len(cuts) == 1 and cuts[0][0] == 0 and cuts[0][1] == pytest.approx(20.0)
    for points in (cells, grains):
        assert np.array_equal(part_shares(apply_cuts(points, cuts, 2), 2), [0.5, 0.5])


def test_three_parts_share_both_sets_in_thirds():
    cells = _grid(60, 90, (0, 0), (60, 90))
    grains = _grid(120, 30, (0, 0), (60, 30))
    cuts = bisection_cuts([cells, grains], 3)
    assert len(cuts) == 2
    for points in (cells, grains):
        shares = part_shares(apply_cuts(points, cuts, 3), 3)
        assert np.allclose(shares, 1 / 3, atol=1e-12), shares


def test_the_axis_is_the_one_that_shares_every_set_not_the_longest():
    """In a 2 x 1 box with the grains in its left quarter, the best vertical cut (x = 0.4)
    leaves both sets 0.3 out of share, the horizontal cut at mid-height neither."""
    cells = _grid(80, 40, (0, 0), (2, 1))
    grains = _grid(20, 40, (0, 0), (0.5, 1))
    cuts = bisection_cuts([cells, grains], 2)
    assert cuts[0][0] == 1 and cuts[0][1] == pytest.approx(0.5)
    for points in (cells, grains):
        assert np.array_equal(part_shares(apply_cuts(points, cuts, 2), 2), [0.5, 0.5])


def test_equal_cuts_go_to_the_longest_extent():
    """Uniform points in a 2 x 1 box: both axes' middle cuts halve them; the vertical one is
    the shorter interface."""
    cuts = bisection_cuts([_grid(80, 40, (0, 0), (2, 1))], 2)
    assert cuts[0][0] == 0 and cuts[0][1] == pytest.approx(1.0)


def test_a_set_without_points_and_one_part():
    cells = _grid(10, 10, (0, 0), (1, 1))
    cuts = bisection_cuts([cells, np.zeros((0, 2))], 2)
    assert np.array_equal(part_shares(apply_cuts(cells, cuts, 2), 2), [0.5, 0.5])
    assert bisection_cuts([cells], 1) == []
    assert not apply_cuts(cells, [], 1).any()
    with pytest.raises(ValueError, match="nparts"):
        bisection_cuts([cells], 0)


def test_three_dimensional_points_are_cut_on_their_longest_balanced_axis():
    def grid(n, hi):
        axes = [(np.arange(k) + 0.5) * h / k for k, h in zip(n, hi, strict=True)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)

    cells = grid((10, 40, 20), (1, 4, 2))
    grains = grid((10, 10, 20), (1, 1, 2))  # the bottom quarter (y is up)
    cuts = bisection_cuts([cells, grains], 2)
    assert cuts[0] == (2, pytest.approx(1.0))  # x and z halve both, z is longer; y cannot
    for points in (cells, grains):
        assert np.array_equal(part_shares(apply_cuts(points, cuts, 2), 2), [0.5, 0.5])


@pytest.mark.mpi
def test_the_mesh_cut_for_grains_gives_each_rank_its_share(comm):
    """On the ranks of ``comm``: each owned cell's centroid lies on its rank's side of the
    cuts, the cells and the grains split within 2 % of equal shares (the cut falls between
    cell centroids), and the graph partition of the same mesh leaves one rank without grains."""
    from dolfinx.mesh import compute_midpoints

    import meshes

    if comm.size == 1:
        pytest.skip("needs 2 ranks")
    spec = meshes.MeshSpec(dim=2, size=(0.04, 0.06), cell_size=2e-3)
    rng = np.random.default_rng(0)
    grains = np.c_[rng.uniform(0, 0.04, 20000), rng.uniform(0, 0.02, 20000)]
    for balance in ([grains], None):
        domain = meshes.build_mesh(spec, comm, balance=balance)
        mesh = domain.mesh
        owned = mesh.topology.index_map(2).size_local
        mid = compute_midpoints(mesh, 2, np.arange(owned, dtype=np.int32))[:, :2]
        cells = np.array(comm.allgather(owned), float)
        if balance is None:
            assert domain.cuts is None
            continue
        assert np.all(apply_cuts(mid, domain.cuts, comm.size) == comm.rank)
        assert np.abs(cells / cells.sum() - 1 / comm.size).max() < 0.02
        shares = part_shares(apply_cuts(grains, domain.cuts, comm.size), comm.size)
        assert np.abs(shares - 1 / comm.size).max() < 0.02


@pytest.mark.mpi
def test_distributed_grains_of_a_bed_are_shared_by_the_ranks_and_a_restart_cuts_alike(
    comm, mpi_tmp_path
):
    """The settling suspension's box three times as high as wide (10 x 30 mm, 2.5 mm cells)
    with 6 rows of grains on its floor, distributed over 2 ranks: with the balanced
    partition each rank holds about half of them; with DOLFINx's graph partition
    (``coupling.balance_grains = false``, the cut across the box) one rank holds most. A
    checkpoint restarted fresh on as many ranks cuts the mesh by the same planes, so each rank
    takes its own grains back."""
    from coupling.cli import make_scene
    from coupling.coupled import CoupledSimulation
    from coupling.distributed_checks import SUSPENSION
    from coupling.scenes import settling
    from grains.state import GrainState

    if comm.size == 1:
        pytest.skip("needs 2 ranks")
    held = {}
    for balance in ("true", "false"):
        sets = [*SUSPENSION, "case.aspect_ratio=3.0", "coupling.distributed_grains=true",
                f"coupling.balance_grains={balance}"]  # fmt: skip
        scene = make_scene(settling.Case, settling.build_scene, quick=True, sets=sets)
        lo, hi = scene.mesh.lower, scene.mesh.upper
        d = scene.case.diameter
        bed = _grid(int((hi[0] - lo[0]) / (1.2 * d)), 6, lo, (hi[0], lo[1] + 7.2 * d))
        state = GrainState.from_radii(bed, 0.5 * d, scene.case.grain_density)
        sim = CoupledSimulation(scene, comm, grains=state).initialise()
        held[balance] = np.array(comm.allgather(sim.state.n)) / state.n
        if balance == "true":
            sim.step()
            path = sim.write_checkpoint(mpi_tmp_path / "bed.h5")
            ids = sim.grain_ids.copy()
            again = CoupledSimulation(scene, comm).restore(path)
            assert again.mesh_partition == {"cuts": sim.domain.cuts}  # not cut anew
            assert again.domain.cuts == sim.domain.cuts
            assert np.array_equal(again.grain_ids, ids)
    assert np.abs(held["true"] - 0.5).max() < 0.05, held
    assert held["false"].max() > 0.9, held
