"""The diagnostic protocol of ``coupling.runner.run``.

A diagnostic is an object with any of these methods (``Diagnostic`` gives the defaults):

- ``start(sim, run)``: once, before the first step of the run (after a restore too);
- ``after_step(sim, stats)``: after every step (``stats``: ``CoupledStepStats``);
- ``values(sim) -> dict``: named scalars (SI units), written as columns of ``history.csv`` every
  ``scene.output.history_every`` steps and at the last step;
- ``output(sim, run)``: its own output, every ``every`` steps (0: never) and at the last step;
- ``summary(sim) -> dict``: named results for ``summary.json`` at the end;
- ``state() -> dict[str, np.ndarray]`` and ``restore(arrays)``: what it has accumulated, stored
  in the run's checkpoints under ``diagnostics.<name>.`` so that a restarted run gives the
  continuous run's results.
"""

import numpy as np


class Diagnostic:
    """Defaults of the protocol (module text): nothing measured, nothing written."""

    #: the key of its arrays in a checkpoint (unique among a run's diagnostics)
    name = "diagnostic"
    #: steps between calls of ``output`` (0: only at the last step if ``output`` is defined)
    every = 0

    def start(self, sim, run) -> None:
        pass

    def after_step(self, sim, stats) -> None:
        pass

    def values(self, sim) -> dict[str, float]:
        return {}

    def output(self, sim, run) -> None:
        pass

    def summary(self, sim) -> dict:
        return {}

    def state(self) -> dict[str, np.ndarray]:
        return {}

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        pass


class StateScalars(Diagnostic):
    """The simulation's own scalars, ``CoupledSimulation.diagnostics()``, as history columns:
    the run's default history."""

    name = "state"

    def values(self, sim) -> dict[str, float]:
        return sim.diagnostics()


class Series(Diagnostic):
    """Named values ``measure(sim, stats) -> dict`` collected after the steps ``when(sim)``
    says (default: every step); ``series[key]`` is the array of a value over those steps.

    Args:
        name: the key in checkpoints.
        measure: the function of the simulation and the step's stats (collective where it
            samples the fluid).
        when: which steps to measure after (a function of the simulation; None: every step).
    """

    def __init__(self, name: str, measure, when=None):
        self.name, self.measure, self.when = name, measure, when
        self._values: dict[str, list[float]] = {}

    def after_step(self, sim, stats) -> None:
        if self.when is not None and not self.when(sim):
            return
        for key, value in self.measure(sim, stats).items():
            self._values.setdefault(key, []).append(value)

    def __getitem__(self, key: str) -> np.ndarray:
        return np.array(self._values.get(key, []), dtype=np.float64)

    def state(self) -> dict[str, np.ndarray]:
        return {key: self[key] for key in self._values}

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        self._values = {key: [float(v) for v in values] for key, values in arrays.items()}
