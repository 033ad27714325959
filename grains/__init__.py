"""The discrete phase: rigid disks (2D) and spheres (3D) by non-smooth contact dynamics (numba).

Never imports dolfinx or mpi4py: grains run on their own (dry granular flows, no mesh). The
distributed solver (``grains.distributed``) takes the caller's mpi4py communicator.

    state = GrainState.from_radii(x, r, density)
    solver = GrainSolver(state, GrainsConfig(), Walls.box(lo, hi), gravity=(0, -9.81))
    stats = solver.step(dt, force=None, torque=None, drag_coefficient=None, fluid_velocity=None)
"""

from grains.config import (
    ContactConfig,
    FrictionPair,
    GaussSeidelConfig,
    GenerationConfig,
    GrainsConfig,
    Material,
    PlatesConfig,
)
from grains.distributed import DistributedGrainSolver, DistributedStepStats
from grains.generation import Deposit, deposit
from grains.partition import SlabPartition
from grains.solver import Contacts, GrainSolver, StepStats
from grains.state import GrainState
from grains.walls import Walls

__all__ = [
    "ContactConfig",
    "Contacts",
    "Deposit",
    "DistributedGrainSolver",
    "DistributedStepStats",
    "FrictionPair",
    "GaussSeidelConfig",
    "GenerationConfig",
    "GrainSolver",
    "GrainState",
    "GrainsConfig",
    "Material",
    "PlatesConfig",
    "SlabPartition",
    "StepStats",
    "Walls",
    "deposit",
]
