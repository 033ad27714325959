"""Grains owned by the rank that owns the mesh cell holding their centre
(coupling.grain_ownership), on 1 and 2 ranks."""

import dolfinx
import numpy as np
import pytest

from coupling.grain_ownership import MeshOwnership
from grains import distributed_scenes as scenes


def _strip(comm):
    """A 2 cm x 8 cm strip around the 40 disks of ``distributed_scenes.column`` (x = 0)."""
    corners = [np.array([-1e-2, -1e-3]), np.array([1e-2, 8.1e-2])]
    return dolfinx.mesh.create_rectangle(comm, corners, (4, 16))


@pytest.mark.mpi
def test_grains_belong_to_the_rank_of_their_cell(comm):
    mesh = _strip(comm)
    owner_of = MeshOwnership(mesh)
    rng = np.random.default_rng(2)
    x = np.c_[rng.uniform(-9e-3, 9e-3, 200), rng.uniform(0.0, 8e-2, 200)]
    mine = x[comm.rank :: comm.size]  # any rank may ask about any point
    owner = owner_of(mine)
    # each point lies in a cell owned by the rank named (the owned cells come first locally)
    tree = dolfinx.geometry.bb_tree(mesh, mesh.topology.dim)
    for rank in range(comm.size):
        asked = np.concatenate(comm.allgather(mine[owner == rank]))
        if comm.rank == rank:
            points = np.c_[asked, np.zeros(len(asked))]
            candidates = dolfinx.geometry.compute_collisions_points(tree, points)
            cells = dolfinx.geometry.compute_colliding_cells(mesh, candidates, points)
            owned = mesh.topology.index_map(mesh.topology.dim).size_local
            for i in range(len(asked)):
                assert np.any(cells.links(i) < owned)
    assert comm.allreduce(owner.size) == 200


@pytest.mark.mpi
def test_a_column_over_the_mesh_partition_carries_its_weight(comm):
    res = scenes.column(comm, owner_of=MeshOwnership(_strip(comm)))
    assert res["contacts"] == 40
    assert abs(res["floor_force_over_weight"] - 1.0) < 0.01
    assert res["largest_contact_error"] < 0.01


@pytest.mark.mpi
def test_grains_outside_the_mesh_are_refused_on_every_rank(comm):
    owner_of = MeshOwnership(_strip(comm))
    with pytest.raises(ValueError, match="outside the mesh"):
        owner_of(np.array([[0.5, 0.5]]) if comm.rank == 0 else np.zeros((0, 2)))
