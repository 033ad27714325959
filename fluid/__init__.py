"""The continuous phases: stabilised two-fluid porous Navier–Stokes and concentration (DOLFINx)."""

# The dolfinx-solver-real wheel loads MPI before dolfinx and petsc4py (Debian's has no such module).
try:
    import dolfinx_solver  # noqa: F401
except ImportError:
    pass
# h5py must load its own HDF5 before dolfinx.fem.petsc does, or h5py fails ("Not a datatype").
import h5py  # noqa: E402, F401

from fluid.config import (  # noqa: E402
    BoundaryCondition,
    FluidConfig,
    Phase,
    SolverConfig,
    Stabilisation,
    TimeScheme,
    inlet,
)
from fluid.solver import FluidSolver, FluidSolverError, StepStats  # noqa: E402

__all__ = [
    "BoundaryCondition",
    "FluidConfig",
    "FluidSolver",
    "FluidSolverError",
    "Phase",
    "SolverConfig",
    "Stabilisation",
    "StepStats",
    "TimeScheme",
    "inlet",
]
