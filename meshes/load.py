"""A user's gmsh .msh file as a Domain whose boundaries are the file's named physical groups.

Physical groups of dimension ``dim - 1`` with a name become boundaries (by that name); unnamed
ones are kept in the facet tags but cannot be referred to. The cells must all belong to physical
groups of dimension ``dim``, or to none (then every cell is put in one group named ``domain``).
A 2D mesh must lie in the plane z = 0. As for generated meshes, y is the vertical axis.
"""

import logging
from pathlib import Path

import gmsh
import numpy as np
from mpi4py import MPI

from meshes.domain import Domain
from meshes.gmsh_session import domain_from_root

log = logging.getLogger(__name__)


def load_msh(
    path: str | Path,
    comm: MPI.Comm = MPI.COMM_WORLD,
    dim: int | None = None,
    balance=None,
    cuts=None,
) -> Domain:
    """Read ``path`` on rank 0 and distribute it; boundaries are the file's physical names.

    Args:
        path: a gmsh .msh file (any version gmsh reads).
        comm: the communicator of the mesh.
        dim: expected dimension (2 or 3); None takes the file's.
        balance: point sets the ranks' cells share alike (``meshes.build.build_mesh``).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: it has no named boundary groups, or its dimension is not ``dim``.
    """
    path = Path(path)
    return domain_from_root(
        comm, f"msh:{path.name}", lambda: _read_model(path, dim), balance=balance, cuts=cuts
    )


def _read_model(path: Path, dim: int | None) -> dict:
    if not path.is_file():
        raise FileNotFoundError(f"file: no such .msh file {str(path)!r}")
    gmsh.merge(str(path))
    tdim = gmsh.model.getDimension()
    if tdim not in (2, 3):
        raise ValueError(f"file: {str(path)!r} holds no 2D or 3D mesh (dimension {tdim})")
    element_tags = gmsh.model.mesh.getElements(tdim)[1]
    if sum(len(tags) for tags in element_tags) == 0:
        raise ValueError(
            f"file: {str(path)!r} has no {tdim}D cells (put them in a physical group, or save "
            "with Mesh.SaveAll = 1)"
        )
    if dim is not None and dim != tdim:
        raise ValueError(f"dim: must match the mesh of {str(path)!r}, which is {tdim}D (got {dim})")
    # dolfinx expects node tags 1..N
    gmsh.model.mesh.renumberNodes()
    gmsh.model.mesh.renumberElements()
    groups = gmsh.model.getPhysicalGroups()
    boundaries, unnamed = {}, []
    for gdim_, tag in groups:
        if gdim_ != tdim - 1:
            continue
        name = gmsh.model.getPhysicalName(gdim_, tag)
        if name:
            boundaries[name] = tag
        else:
            unnamed.append(tag)
    if not boundaries:
        raise ValueError(
            f"file: {str(path)!r} has no named boundaries (physical groups of dimension "
            f'{tdim - 1} with a name, e.g. Physical Curve("wall") = {{...}} in a .geo file)'
        )
    if unnamed:
        log.warning("%s: unnamed boundary groups %s cannot be referred to", path, unnamed)
    if not any(d == tdim for d, _ in groups):
        cells = [tag for _, tag in gmsh.model.getEntities(tdim)]
        gmsh.model.addPhysicalGroup(tdim, cells, name="domain")
    gdim = tdim
    if tdim == 2:
        _, x, _ = gmsh.model.mesh.getNodes()
        if np.any(x[2::3] != 0.0):
            raise ValueError(f"file: the 2D mesh of {str(path)!r} must lie in the plane z = 0")
    return {"gdim": gdim, "boundaries": boundaries}
