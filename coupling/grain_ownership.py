"""Which rank owns a grain: the one that owns the mesh cell holding its centre (DOLFINx's
partition), the ``owner_of`` of ``grains.distributed.DistributedGrainSolver``."""

import numpy as np
from dolfinx.geometry import determine_point_ownership
from mpi4py import MPI


class MeshOwnership:
    """``owner_of(x)`` for points x (n, dim) [m] on the ranks of ``mesh``: the rank owning the
    cell that contains each point (``dolfinx.geometry.determine_point_ownership``, bounding boxes
    padded by ``padding`` [m], default 1e-6 of the mesh's extent, so that a centre on a facet
    finds a cell). Collective: every rank calls it with its own points. A
    point in no cell raises, on every rank, naming how many grains lie outside the mesh."""

    def __init__(self, mesh, padding: float | None = None):
        self.mesh = mesh
        x = mesh.geometry.x
        local = np.ptp(x, axis=0).max() if x.size else 0.0
        extent = mesh.comm.allreduce(float(local), op=MPI.MAX)
        self.padding = 1e-6 * extent if padding is None else float(padding)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, np.float64)
        points = np.zeros((x.shape[0], 3))
        points[:, : x.shape[1]] = x
        data = determine_point_ownership(self.mesh, points, self.padding)  # 3 columns, as x
        owner = np.asarray(data.src_owner, np.int64)
        outside = self.mesh.comm.allreduce(int(np.sum(owner < 0)))
        if outside:
            raise ValueError(
                f"grains: {outside} grain centres lie outside the mesh (state.x: every grain "
                "must start inside the fluid domain)"
            )
        return owner
