"""Contacts that did not converge: one line per output interval instead of one per step."""

import logging

import numpy as np

from coupling.diagnostics.base import Diagnostic
from fluid.validation import check

log = logging.getLogger("sparge")


class ContactConvergence(Diagnostic):
    """Counts the grain steps whose Gauss-Seidel stopped at its cap of sweeps and reports them
    once per interval (WARNING), with the worst residual and what it means for the result: the
    last sweep still changed a contact's relative velocity by that residual (m/s), so the
    contact velocities of those steps are settled only to about it, and contacts may move by
    up to residual times the grain step, against the tolerance's share of that. The per-step
    detail is logged by ``grains.solver`` at DEBUG. ``coupling.runner.run`` adds one to every
    run with grains.

    Args:
        every: steps between reports (None: ``scene.output.fields_every``, or a tenth of the
            run when that is 0).
    """

    name = "contacts"

    def __init__(self, every: int | None = None):
        check(
            "every",
            every is None or (isinstance(every, int) and every >= 1),
            "an integer >= 1 or None",
            every,
        )
        self._every = every
        self._reset_interval(0.0)
        self.total_hits = self.total_steps = 0

    def _reset_interval(self, t: float) -> None:
        self.hits = self.steps = 0
        self.worst_ratio = self.worst_residual = self.worst_move = 0.0
        self.since = t

    def start(self, sim, run) -> None:
        scene = sim.scene
        self.every = self._every or scene.output.fields_every or max(1, scene.time.steps // 10)
        self.cap = scene.grains.gauss_seidel.max_iterations if scene.grains else 0
        self.since = sim.t

    def after_step(self, sim, stats) -> None:
        self.steps += stats.contact_steps
        self.total_steps += stats.contact_steps
        self.hits += stats.contact_cap_hits
        self.total_hits += stats.contact_cap_hits
        if stats.contact_cap_hits and stats.contact_worst_ratio > self.worst_ratio:
            self.worst_ratio = stats.contact_worst_ratio
            self.worst_residual = stats.contact_worst_residual
            self.worst_move = stats.contact_worst_residual * stats.dt / max(stats.contact_steps, 1)

    def output(self, sim, run) -> None:
        if self.hits:
            r = sim.grain_mean(sim.state.r) if sim.state is not None else np.nan
            log.warning(
                "contacts: Gauss-Seidel stopped at its cap of %d sweeps in %d of %d grain "
                "steps over t = %.4g-%.4g s; the worst residual, %.3g m/s, is %.3g times the "
                "tolerance: those steps' contact velocities are settled only to about that, "
                "and their contacts may move by up to %.3g m in a grain step (%.2g of the mean "
                "radius) from where converged contacts would be",
                self.cap, self.hits, self.steps, self.since, sim.t, self.worst_residual,
                self.worst_ratio, self.worst_move, self.worst_move / r,
            )  # fmt: skip
        self._reset_interval(sim.t)

    def state(self) -> dict[str, np.ndarray]:
        return {
            "interval": np.array([self.hits, self.steps, self.total_hits, self.total_steps]),
            "worst": np.array([self.worst_ratio, self.worst_residual, self.worst_move, self.since]),
        }

    def restore(self, arrays) -> None:
        self.hits, self.steps, self.total_hits, self.total_steps = (
            int(v) for v in arrays["interval"]
        )
        self.worst_ratio, self.worst_residual, self.worst_move, self.since = (
            float(v) for v in arrays["worst"]
        )
