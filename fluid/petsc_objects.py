"""PETSc objects destroyed with the Python object that made them, as DOLFINx's problems do.

A petsc4py object that Python's garbage collector frees on more than one rank is not
destroyed: it is queued on its communicator for a collective clean-up
(``PETSc.garbage_cleanup(comm)``) that nothing here calls, and the communicators of a DOLFINx
mesh are gone by then. Each such object keeps its MPI communicators for good: a process that
built a few hundred fluids (a test suite, a parameter sweep in a notebook, a run that remeshes
often) ran out of them (MPICH has 2,048; 10 were kept for each fluid before this module).
"""


class HoldsPETScObjects:
    """Destroys the PETSc objects it made, named in ``petsc_objects``, with itself
    (``__del__``) or when asked (``free_petsc_objects()``, collective). (Not ``destroy``: a
    petsc4py Python context, such as a preconditioner's, is called by that name.)"""

    petsc_objects: tuple[str, ...] = ()

    def free_petsc_objects(self) -> None:
        for name in self.petsc_objects:
            obj = self.__dict__.get(name)
            if obj is not None:
                obj.destroy()

    def __del__(self):
        self.free_petsc_objects()
