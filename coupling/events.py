"""Runtime events of a simulation that a run's failure policy acts on (``coupling.runner``).

Configuration errors are ``ValueError``s naming the field, raised before any step; these are
what goes wrong while stepping:

- ``fluid.FluidSolverError``: a fluid step that did not converge, even with its retries;
- ``GrainsLeftMesh``: grains found in no cell where they may not leave
  (``coupling.remove_outside = false``);
- contacts that did not converge are not failures: each step's ``CoupledStepStats`` counts
  them (``contact_cap_hits``, ``contact_worst_residual``) and
  ``coupling.diagnostics.ContactConvergence`` reports them.
"""


class SimulationFailure(RuntimeError):
    """A step that cannot go on (raised on every rank)."""


class GrainsLeftMesh(SimulationFailure):
    """Grains found in no mesh cell after a step, with ``coupling.remove_outside = false``."""


def failures() -> tuple[type[BaseException], ...]:
    """The exception types a failure policy acts on."""
    from fluid import FluidSolverError

    return (FluidSolverError, SimulationFailure)
