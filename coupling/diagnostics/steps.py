"""Solver counts of a run: Newton, linear and Gauss-Seidel iterations, fluid step failures and
the range of the concentration a."""

import numpy as np

from coupling.diagnostics.base import Diagnostic


class StepCounts(Diagnostic):
    """History columns ``a_min``, ``a_max`` (the step's, with two phases), ``newton_its`` and
    ``gauss_seidel_its`` (the last grain sub-step's); in the summary their totals, means and
    extremes, the fluid's failed (retried) steps and the steps whose last grain sub-step hit
    the Gauss-Seidel cap."""

    name = "steps"

    def __init__(self):
        self.newton, self.linear, self.gs = [], [], []
        self.fluid_failures = self.gs_cap = 0
        self.a_range = [np.inf, -np.inf]
        self.current: dict[str, float] = {}

    def after_step(self, sim, stats) -> None:
        f, g = stats.fluid, stats.grains
        current = {}
        if f is not None:
            self.newton.append(f.newton_its)
            self.linear.append(f.linear_its)
            self.fluid_failures += f.failures
        if g is not None:
            self.gs.append(g.iterations)
            self.gs_cap += int(g.cap_hit)
        if f is not None and sim.fluid.a is not None:
            lo, hi = sim.fluid.concentration_range()
            self.a_range = [min(self.a_range[0], lo), max(self.a_range[1], hi)]
            current |= {"a_min": lo, "a_max": hi}
        if f is not None:
            current["newton_its"] = f.newton_its
        current["gauss_seidel_its"] = g.iterations if g is not None else 0
        self.current = current

    def values(self, sim) -> dict[str, float]:
        return self.current

    def summary(self, sim) -> dict:
        out = {}
        if self.newton:
            newton = np.array(self.newton)
            out |= {
                "newton_total": int(newton.sum()),
                "newton_mean": float(newton.mean()),
                "newton_max": int(newton.max()),
                "linear_total": int(np.sum(self.linear)),
                "fluid_step_failures": self.fluid_failures,
            }
        gs = np.array(self.gs or [0])
        out |= {
            "gauss_seidel_mean": float(gs.mean()),
            "gauss_seidel_max": int(gs.max()),
            "gauss_seidel_cap_hits": self.gs_cap,
        }
        if np.isfinite(self.a_range[0]):
            out |= {"a_min": self.a_range[0], "a_max": self.a_range[1]}
        return out

    def state(self) -> dict[str, np.ndarray]:
        return {
            "newton": np.array(self.newton, dtype=np.int64),
            "linear": np.array(self.linear, dtype=np.int64),
            "gs": np.array(self.gs, dtype=np.int64),
            "counts": np.array([self.fluid_failures, self.gs_cap], dtype=np.int64),
            "a_range": np.array(self.a_range, dtype=np.float64),
        }

    def restore(self, arrays) -> None:
        self.newton = [int(v) for v in arrays["newton"]]
        self.linear = [int(v) for v in arrays["linear"]]
        self.gs = [int(v) for v in arrays["gs"]]
        self.fluid_failures, self.gs_cap = (int(v) for v in arrays["counts"])
        self.a_range = [float(v) for v in arrays["a_range"]]
