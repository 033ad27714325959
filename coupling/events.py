"""Runtime events of a simulation that a run's failure policy acts on (``coupling.runner``).

Configuration errors are ``ValueError``s naming the field, raised before any step; these are
what goes wrong while stepping:

- ``fluid.FluidSolverError``: a fluid step that did not converge, even with its retries;
- ``RunInterrupted``: Ctrl-C or SIGTERM, honoured after the step under way (never a policy's
  choice: it always ends the run);
- ``GrainsLeftMesh``: grains found in no cell where they may not leave
  (``coupling.remove_outside = false``);
- contacts that did not converge are not failures: each step's ``CoupledStepStats`` counts
  them (``contact_cap_hits``, ``contact_worst_residual``) and
  ``coupling.diagnostics.ContactConvergence`` reports them.
"""


class SimulationFailure(RuntimeError):
    """A step that cannot go on (raised on every rank)."""


class RunInterrupted(SimulationFailure):
    """The run was asked to stop (Ctrl-C or SIGTERM, on any rank): it stopped after a whole
    step, on every rank, with a checkpoint (``checkpoint``, or None without outputs)."""

    def __init__(self, message: str, checkpoint=None):
        super().__init__(message)
        self.checkpoint = checkpoint


class GrainsLeftMesh(SimulationFailure):
    """Grains found in no mesh cell after a step, with ``coupling.remove_outside = false``."""


def failures() -> tuple[type[BaseException], ...]:
    """The exception types a failure policy acts on."""
    from fluid import FluidSolverError

    return (FluidSolverError, SimulationFailure)
