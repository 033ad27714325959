"""A fluid dropped gives its MPI communicators back (``fluid.petsc_objects``): the PETSc objects
that Python's garbage collector frees on 2 ranks are only queued for a collective clean-up, and
each kept its communicators; 10 were lost per fluid, and the test suite's MPI half ran out of
MPICH's 2,048."""

import gc

import pytest
from mpi4py import MPI


def free_communicators(limit: int = 4096) -> int:
    """How many communicators this process can still make (made, counted, freed)."""
    MPI.COMM_SELF.Set_errhandler(MPI.ERRORS_RETURN)
    made = []
    try:
        while len(made) < limit:
            made.append(MPI.COMM_SELF.Dup())
    except MPI.Exception:
        pass
    finally:
        for c in made:
            c.Free()
        MPI.COMM_SELF.Set_errhandler(MPI.ERRORS_ARE_FATAL)
    return len(made)


@pytest.mark.mpi
@pytest.mark.parametrize("linear", ["mumps", "lagged_lu"])
def test_a_dropped_fluid_keeps_no_communicator(comm, linear):
    """Five two-fluid solvers (the settling suspension's quick mesh, one step each), built and
    dropped: the communicators free after them are those free before (measured 10 lost per
    fluid on 2 ranks before its PETSc objects were destroyed with it; 0 after)."""
    import meshes
    from coupling import build
    from coupling.cli import make_scene
    from coupling.distributed_checks import SUSPENSION
    from coupling.scenes import settling

    sets = [*SUSPENSION, f"fluid.solver.linear={linear}"]
    scene = make_scene(settling.Case, settling.build_scene, quick=True, sets=sets)

    def build_and_step():
        fluid = build.fluid_solver(scene, meshes.build_mesh(scene.mesh, comm))
        fluid.step(1e-4)

    build_and_step()  # (PETSc's first objects on the world's communicator stay)
    gc.collect()
    before = free_communicators()
    for _ in range(5):
        build_and_step()
        gc.collect()
    assert free_communicators() == before
