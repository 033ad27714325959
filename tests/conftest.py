"""One suite, run serially (`pytest`) and under `mpiexec -n 2 python -m mpi4py -m pytest -m mpi`.

Fixtures give every rank the same temporary folder; teardown collects garbage and waits at a
barrier so that ranks leave each test together.
"""

import gc
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

try:
    import dolfinx_solver  # noqa: F401  (orders MPI before petsc4py, for the PyPI wheel)
except ImportError:
    pass
import h5py  # noqa: F401  (before dolfinx.fem.petsc, whose HDF5 would break h5py's)
from mpi4py import MPI


@pytest.fixture(scope="session")
def comm():
    """The world communicator."""
    return MPI.COMM_WORLD


@pytest.fixture(scope="session")
def two_ranks():
    """The launcher of a 2-rank subprocess, [mpiexec, "-n", "2"]: the venv's mpiexec (the mpich
    wheel's), else the one on PATH; a test that asks for it is skipped where there is none."""
    mpiexec = Path(sys.executable).parent / "mpiexec"
    mpiexec = str(mpiexec) if mpiexec.exists() else shutil.which("mpiexec")
    if mpiexec is None:
        pytest.skip("no mpiexec")
    return [mpiexec, "-n", "2"]


@pytest.fixture
def mpi_tmp_path(request):
    """A temporary folder shared by all ranks: made on rank 0, its path broadcast, removed after."""
    world = MPI.COMM_WORLD
    path = None
    if world.rank == 0:
        path = tempfile.mkdtemp(prefix=f"sparge-{request.node.name[:40]}-")
    path = Path(world.bcast(path, root=0))
    yield path
    world.barrier()
    if world.rank == 0:
        shutil.rmtree(path, ignore_errors=True)


@pytest.fixture(autouse=True)
def _keep_ranks_in_step():
    yield
    world = MPI.COMM_WORLD
    if world.size > 1:  # PETSc objects must be destroyed collectively, in the same order
        gc.collect()
        world.barrier()
