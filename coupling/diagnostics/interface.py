"""Two fluids without grains: curves read off the a = 0.5 interface after every step, the
range of a and the drift of the first fluid's volume."""

import numpy as np

from coupling.diagnostics.base import Diagnostic


class InterfaceCurves(Diagnostic):
    """After every step (and at the start): ``points(sim)`` gives the named curve points
    ``{name: [x, y]}`` (``CURVES`` names them, in the summary's order); ``columns(sim, stats,
    lo, hi)`` the history row, with ``lo, hi`` the step's range of a. The summary holds the
    curves, ``a_extremes`` and the largest relative drift of integral(a phi) under
    ``DRIFT_KEY``. Collective."""

    CURVES: tuple[str, ...] = ()
    DRIFT_KEY = "drift"

    def points(self, sim) -> dict[str, list[float]]:
        raise NotImplementedError

    def columns(self, sim, stats, lo: float, hi: float) -> dict[str, float]:
        raise NotImplementedError

    def start(self, sim, run) -> None:
        self.volume0 = sim.fluid.integral_aphi()
        self.curves = {name: [] for name in self.CURVES}
        self.extremes, self.drift = [1.0, 0.0], 0.0
        self._record(sim)

    def _record(self, sim) -> None:
        for name, point in self.points(sim).items():
            self.curves[name].append(point)

    def after_step(self, sim, stats) -> None:
        fluid = sim.fluid
        lo, hi = fluid.concentration_range()
        self.extremes = [min(self.extremes[0], lo), max(self.extremes[1], hi)]
        self.drift = max(self.drift, abs(fluid.integral_aphi() - self.volume0) / self.volume0)
        self._record(sim)
        self.row = self.columns(sim, stats, lo, hi)

    def values(self, sim) -> dict[str, float]:
        return self.row

    def summary(self, sim) -> dict:
        return self.curves | {"a_extremes": self.extremes, self.DRIFT_KEY: self.drift}

    def state(self) -> dict[str, np.ndarray]:
        arrays = {name: np.array(curve) for name, curve in self.curves.items()}
        return arrays | {"scalars": np.array([self.volume0, self.drift, *self.extremes])}

    def restore(self, arrays) -> None:
        self.curves = {name: np.asarray(arrays[name]).tolist() for name in self.CURVES}
        self.volume0, self.drift, low, high = (float(v) for v in arrays["scalars"])
        self.extremes = [low, high]
