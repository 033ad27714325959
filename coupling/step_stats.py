"""What one step of a ``CoupledSimulation`` did."""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CoupledStepStats:
    """What one ``CoupledSimulation.step`` did (global values, the same on every rank).

    Attributes:
        t: time reached, s. fluid: the fluid's StepStats (None without a fluid). grains: the
        last grain sub-step's StepStats (None without grains). removed: grains removed this step.
        fluid_force: force the fluid received from the grains this step, N (2D N/m).
        grain_force: sum_p F̄_p, the force the grains received (sub-step average), N.
        debt: sum_p d_p after the step, N.
        dt: the step, s. contact_steps: grain (sub-)steps taken. contact_cap_hits: those whose
        Gauss-Seidel stopped at its cap. contact_worst_residual: the largest residual of
        those (m/s), contact_worst_ratio: over its tolerance (0 without cap hits).
    """

    t: float
    fluid: object
    grains: object
    removed: int
    fluid_force: np.ndarray
    grain_force: np.ndarray
    debt: np.ndarray
    dt: float = 0.0
    contact_steps: int = 0
    contact_cap_hits: int = 0
    contact_worst_residual: float = 0.0
    contact_worst_ratio: float = 0.0


class ContactTally:
    """The cap hits of a step's grain sub-steps (``CoupledStepStats.contact_*``)."""

    def __init__(self):
        self.steps = self.hits = 0
        self.residual = self.ratio = 0.0

    def add(self, stats) -> None:
        self.steps += 1
        if stats.cap_hit:
            self.hits += 1
            ratio = stats.residual / stats.tolerance if stats.tolerance > 0 else np.inf
            if ratio > self.ratio:
                self.ratio, self.residual = ratio, stats.residual

    def fields(self) -> dict:
        return {
            "contact_steps": self.steps, "contact_cap_hits": self.hits,
            "contact_worst_residual": self.residual, "contact_worst_ratio": self.ratio,
        }  # fmt: skip
