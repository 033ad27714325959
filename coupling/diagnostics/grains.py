"""Grain displacement: how far the grains moved, how many are fluidised or lifted."""

import numpy as np

from coupling.diagnostics.base import Diagnostic
from fluid.validation import check

PEAKS = ("fluidised_grains", "fluidised_above_inlet", "lifted_grains")


class GrainDisplacement(Diagnostic):
    """From the grains' positions at the start of the run: mean and largest displacement (m),
    the grains faster than ``fluidised_speed`` (m/s; all, and ``fluidised_above_inlet`` in the
    middle third of the width), the grains risen by more than ``diameter`` (m), the grain
    count; in the summary also the displacement over ``diameter`` and the peaks over the run.
    Removed grains are left out (the survivors are matched by their radii, distinct when
    drawn at random)."""

    name = "grain_displacement"

    def __init__(self, fluidised_speed: float, diameter: float):
        check("fluidised_speed", fluidised_speed > 0, "> 0 m/s", fluidised_speed)
        self.fluidised_speed, self.diameter = fluidised_speed, diameter
        self.peak = dict.fromkeys(PEAKS, 0)
        self.x0 = self.r0 = None
        self.current: dict[str, float] = {}

    def start(self, sim, run) -> None:
        self.x0, self.r0 = sim.state.x.copy(), sim.state.r.copy()

    def measures(self, sim) -> dict[str, float]:
        st = sim.state
        start = self.x0 if st.n == self.x0.shape[0] else self.x0[np.isin(self.r0, st.r)]
        disp = np.linalg.norm(st.x - start, axis=1) if st.n else np.zeros(1)
        fluidised = (
            np.linalg.norm(st.v, axis=1) > self.fluidised_speed if st.n else np.zeros(1, bool)
        )
        lo, hi = sim.scene.mesh.lower, sim.scene.mesh.upper
        middle = np.abs(st.x[:, 0] - 0.5 * (lo[0] + hi[0])) < (hi[0] - lo[0]) / 6
        return {
            "mean_displacement": float(disp.mean()),
            "max_displacement": float(disp.max()),
            "fluidised_grains": int(np.count_nonzero(fluidised)),
            "fluidised_above_inlet": int(np.count_nonzero(fluidised & middle)),
            "lifted_grains": int(np.count_nonzero(st.x[:, 1] - start[:, 1] > self.diameter)),
            "grains": int(st.n),
        }

    def after_step(self, sim, stats) -> None:
        self.current = self.measures(sim)
        for key in PEAKS:
            self.peak[key] = max(self.peak[key], self.current[key])

    def values(self, sim) -> dict[str, float]:
        return self.current

    def summary(self, sim) -> dict:
        grains = self.measures(sim)
        return grains | {
            "mean_displacement_over_diameter": grains["mean_displacement"] / self.diameter,
            **{f"{key}_peak": value for key, value in self.peak.items()},
            "fluidised_speed": self.fluidised_speed,
        }

    def state(self) -> dict[str, np.ndarray]:
        return {"x0": self.x0, "r0": self.r0, "peak": np.array([self.peak[k] for k in PEAKS])}

    def restore(self, arrays) -> None:
        self.x0 = np.array(arrays["x0"], dtype=np.float64)
        self.r0 = np.array(arrays["r0"], dtype=np.float64)
        self.peak = {k: int(v) for k, v in zip(PEAKS, arrays["peak"], strict=True)}
