"""The run loop of every simulation and demo: steps to ``scene.time.t_end`` with history,
snapshots, checkpoints and diagnostics, and a failure policy.

    sim = CoupledSimulation(scene, run.comm)
    result = sim.run(run, diagnostics=[GasBalance(gap), StepCounts()], failure="stop")

Per step: ``sim.step(dt)``; every diagnostic's ``after_step``; ``on_step(sim, stats)``; then,
with a ``run`` (``coupling.outputs.Run``): a ``history.csv`` row of the diagnostics' ``values``
every ``output.history_every`` steps, each diagnostic's ``output`` at its own period, the fluid
fields and grains every ``output.fields_every`` steps, a checkpoint (with the diagnostics'
states) every ``output.checkpoint_every`` steps. The last step always writes history and
snapshots. A run whose ``run.restart_from`` names a checkpoint (the demos' ``--restart``) goes
on from it, its diagnostics too.
"""

import contextlib
import logging
import signal
import threading

from mpi4py import MPI

from coupling.diagnostics import ContactConvergence, StateScalars
from coupling.events import RunInterrupted, failures
from coupling.persistence import prefixed

log = logging.getLogger("sparge")

#: the name of the checkpoint in a run folder (``output.checkpoint_every``)
CHECKPOINT_NAME = "checkpoint.h5"
#: what a failed step does: raise its exception, or stop the run there and report it
FAILURE_POLICIES = ("raise", "stop")


def run(sim, run=None, *, diagnostics=None, on_step=None, failure: str = "raise",
        step_size=None) -> dict:  # fmt: skip
    """Step ``sim`` to ``scene.time.t_end``; returns the diagnostics' summaries and ``steps``,
    ``t`` (s), ``grains_removed``, ``failure`` (the failed step's message, or "").

    Args:
        run: a ``coupling.outputs.Run`` to write through, or None (no outputs).
        diagnostics: ``coupling.diagnostics`` objects (None: ``StateScalars``, the
            simulation's own scalars); with grains, a ``ContactConvergence`` is added unless
            one is given.
        on_step: ``on_step(sim, stats)`` after every step (and the diagnostics).
        failure: what a step failing with ``fluid.FluidSolverError`` or a
            ``coupling.events.SimulationFailure`` does: "raise" (the exception goes on) or
            "stop" (logged; the fields and grains written as they are; the run returns).
        step_size: None (``scene.time.steps`` steps of ``scene.time.dt``) or a function
            ``step_size(sim) -> dt`` (s, for example a CFL limit), each step clipped to
            reach ``t_end`` exactly.
    """
    if failure not in FAILURE_POLICIES:
        raise ValueError(f"failure: must be one of {FAILURE_POLICIES} (got {failure!r})")
    diagnostics = [StateScalars()] if diagnostics is None else list(diagnostics)
    if sim.scene.grains is not None and not any(
        isinstance(d, ContactConvergence) for d in diagnostics
    ):
        diagnostics.append(ContactConvergence())
    names = [d.name for d in diagnostics]
    if len(set(names)) != len(names):
        raise ValueError(f"diagnostics: their names must differ (got {names})")
    if run is not None:
        sim.timer = run.timer
        restart = getattr(run, "restart_from", None)
        if restart is not None:
            sim.restore(restart)
            run.restart_from = None
    if not sim.initialised:
        sim.initialise()
    for d in diagnostics:
        d.start(sim, run)
        stored = prefixed(sim.restored_extra, f"{d.name}.")
        if stored:
            d.restore(stored)
    time = sim.scene.time
    message = ""
    with _stop_requests() as requested:
        while not _done(sim, step_size):
            dt = None if step_size is None else min(step_size(sim), time.t_end - sim.t)
            try:
                stats = sim.step(dt)
            except RunInterrupted:
                raise
            except failures() as error:
                if failure == "raise":
                    raise
                log.error("%s: stopped at t = %.6g s: %s", sim.scene.name, sim.t, error)
                message = str(error)
                if run is not None:
                    sim.write_snapshot(run)
                break
            for d in diagnostics:
                d.after_step(sim, stats)
            if on_step is not None:
                on_step(sim, stats)
            if run is not None:
                _write(sim, run, diagnostics, last=_done(sim, step_size))
            if sim.comm.allreduce(requested[0], op=MPI.LOR):
                _interrupt(sim, run, diagnostics)
    result = {"steps": sim.steps_done, "t": sim.t, "grains_removed": sim.removed_total}
    result["failure"] = message
    for d in diagnostics:
        result |= d.summary(sim)
    return result


@contextlib.contextmanager
def _stop_requests():
    """While the loop runs, Ctrl-C and SIGTERM set a flag that the loop reads after each step
    (a second Ctrl-C stops at once); outside the main thread, no handler."""
    requested = [False]
    if threading.current_thread() is not threading.main_thread():
        yield requested
        return

    def handler(signum, frame):
        if requested[0] and signum == signal.SIGINT:
            raise KeyboardInterrupt
        requested[0] = True

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield requested
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _interrupt(sim, run, diagnostics) -> None:
    """Stop the run after the step just made: a checkpoint, then ``RunInterrupted``."""
    path = None
    if run is not None:
        path = _checkpoint(sim, run, diagnostics)
    raise RunInterrupted(
        f"interrupted at step {sim.steps_done}, t = {sim.t:.6g} s", checkpoint=path
    )


def _done(sim, step_size) -> bool:
    time = sim.scene.time
    if step_size is None:
        return sim.steps_done >= time.steps
    return sim.t >= time.t_end * (1 - 1e-9)


def _write(sim, run, diagnostics, last: bool) -> None:
    out, k = sim.scene.output, sim.steps_done
    if k % out.history_every == 0 or last:
        row = {}
        for d in diagnostics:
            row |= d.values(sim)
        if row:
            run.record(k, sim.t, **row)
    for d in diagnostics:
        if (d.every and k % d.every == 0) or last:
            d.output(sim, run)
    if (out.fields_every and k % out.fields_every == 0) or last:
        sim.write_snapshot(run)
    run.progress(sim.t)
    if out.checkpoint_every and k % out.checkpoint_every == 0:
        with sim.timer("output"):
            _checkpoint(sim, run, diagnostics)


def _checkpoint(sim, run, diagnostics):
    """The run's checkpoint, the diagnostics' states stored under their names; its Path."""
    extra = {}
    for d in diagnostics:
        extra |= {f"{d.name}.{key}": value for key, value in d.state().items()}
    return sim.write_checkpoint(run.out / CHECKPOINT_NAME, extra=extra)
