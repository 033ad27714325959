"""The run loop of every simulation: steps to ``scene.time.t_end`` with history, snapshots,
checkpoints and diagnostics."""

from coupling.coupled import CHECKPOINT_NAME


def run(sim, run=None, *, on_step=None) -> dict:
    """Step ``sim`` to ``scene.time.t_end``, writing through ``run`` (a coupling.outputs.Run) if
    given, with a checkpoint ``run.out / CHECKPOINT_NAME`` every ``output.checkpoint_every``
    steps; ``on_step(sim, stats)`` is called after every step. A restored simulation goes on
    from its step; so does one whose ``run.restart_from`` names a checkpoint (the demos'
    ``--restart``). Returns a small summary."""
    if run is not None:
        sim.timer = run.timer
        restart = getattr(run, "restart_from", None)  # --restart on the command line
        if restart is not None:
            sim.restore(restart)
            run.restart_from = None
    if not sim.initialised:
        sim.initialise()
    out = sim.scene.output
    steps = sim.scene.time.steps
    for _ in range(steps - sim.steps_done):  # a restored run goes on where it stopped
        stats = sim.step()
        if on_step is not None:
            on_step(sim, stats)
        if run is None:
            continue
        k = sim.steps_done
        if k % out.history_every == 0 or k == steps:
            run.record(k, sim.t, **sim.diagnostics())
        if (out.fields_every and k % out.fields_every == 0) or k == steps:
            sim.write_snapshot(run)
        run.progress(sim.t)
        if out.checkpoint_every and k % out.checkpoint_every == 0:
            with sim.timer("output"):
                sim.write_checkpoint(run.out / CHECKPOINT_NAME)
    return {"steps": sim.steps_done, "t": sim.t, "grains_removed": sim.removed_total}
