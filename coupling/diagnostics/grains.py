"""Grain displacement: how far the grains moved, how many are fluidised or lifted, and the
shape of the fluidised zone."""

import numpy as np

from coupling.diagnostics.base import Diagnostic
from coupling.fits import parabola_fit
from fluid.validation import check

PEAKS = ("fluidised_grains", "fluidised_above_inlet", "lifted_grains")


class GrainDisplacement(Diagnostic):
    """From the grains' positions at the start of the run: mean and largest displacement (m),
    the grains faster than ``fluidised_speed`` (m/s; all, and ``fluidised_above_inlet`` in the
    middle third of the width), the grains risen by more than ``diameter`` (m), the grain
    count; in the summary also the displacement over ``diameter`` and the peaks over the run,
    and the fluidised zone (``fluidised_zone_*``): on squares two diameters wide, the share of
    the grains in a square that are fluidised, summed over the steps (a start-up that moves
    every grain for a few steps weighs little); the squares of the initial bed where it is at
    least one half are the zone, and the parabola
    h^2 = 2 kappa (y - y0) through their outline about the middle of the width, in bands two
    diameters high (``coupling.fits.parabola_fit``), its shape; with its R^2, extent and
    squares. Removed grains are left out (the survivors are matched by their radii, distinct
    when drawn at random)."""

    name = "grain_displacement"

    def __init__(self, fluidised_speed: float, diameter: float):
        check("fluidised_speed", fluidised_speed > 0, "> 0 m/s", fluidised_speed)
        self.fluidised_speed, self.diameter = fluidised_speed, diameter
        self.peak = dict.fromkeys(PEAKS, 0)
        self.x0 = self.r0 = None
        self.current: dict[str, float] = {}
        self.fluidised_count = self.grain_count = None
        self._sim = None  # the simulation it follows (``start``)

    def start(self, sim, run) -> None:
        self.x0, self.r0 = sim.state.x.copy(), sim.state.r.copy()
        self._sim = sim
        self._initial_sums(sim)
        if sim.distributed and (self, "x0") not in sim.carried:  # each start goes with its grain
            sim.carried += [(self, "x0"), (self, "r0")]

    def _initial_sums(self, sim) -> None:
        #: the grains at the start and their area pi r^2 summed (m^2; a 3D bed's too)
        self.initial_grains, self.initial_area = self.r0.size, float(np.sum(np.pi * self.r0**2))
        if sim.distributed:
            count, area = sim.grain_sum(np.array([self.initial_grains, self.initial_area]))
            self.initial_grains, self.initial_area = int(count), float(area)
        self._reset_counts(sim)

    def _reset_counts(self, sim) -> None:
        shape = self._squares(sim)[1]
        self.fluidised_count, self.grain_count = np.zeros(shape), np.zeros(shape)

    def _squares(self, sim):
        """The lower corner of the squares' grid and its shape (the mesh box's plane x-y)."""
        lo, hi = np.array(sim.scene.mesh.lower[:2]), np.array(sim.scene.mesh.upper[:2])
        side = 2.0 * self.diameter
        return lo, tuple(int(n) for n in np.maximum(np.ceil((hi - lo) / side), 1))

    def _count(self, sim, fluidised) -> None:
        if self.grain_count is None:
            self._reset_counts(sim)
        lo, shape = self._squares(sim)
        cell = np.floor((sim.state.x[:, :2] - lo) / (2.0 * self.diameter)).astype(np.int64)
        cell = np.clip(cell, 0, np.array(shape) - 1)
        np.add.at(self.grain_count, (cell[:, 0], cell[:, 1]), 1.0)
        np.add.at(self.fluidised_count, (cell[:, 0], cell[:, 1]), fluidised.astype(float))

    def measures(self, sim) -> dict[str, float]:
        if sim.distributed:
            return self._distributed_measures(sim)
        st = sim.state
        start = self.x0 if st.n == self.x0.shape[0] else self.x0[np.isin(self.r0, st.r)]
        disp = np.linalg.norm(st.x - start, axis=1) if st.n else np.zeros(1)
        fluidised = (
            np.linalg.norm(st.v, axis=1) > self.fluidised_speed if st.n else np.zeros(1, bool)
        )
        lo, hi = sim.scene.mesh.lower, sim.scene.mesh.upper
        middle = np.abs(st.x[:, 0] - 0.5 * (lo[0] + hi[0])) < (hi[0] - lo[0]) / 6
        self._fluidised = fluidised if st.n else np.zeros(0, bool)
        return {
            "mean_displacement": float(disp.mean()),
            "max_displacement": float(disp.max()),
            "fluidised_grains": int(np.count_nonzero(fluidised)),
            "fluidised_above_inlet": int(np.count_nonzero(fluidised & middle)),
            "lifted_grains": int(np.count_nonzero(st.x[:, 1] - start[:, 1] > self.diameter)),
            "grains": int(st.n),
        }

    def _distributed_measures(self, sim) -> dict[str, float]:
        """``measures`` over the ranks' own grains (their starts carried with them)."""
        st = sim.state
        disp = np.linalg.norm(st.x - self.x0, axis=1)
        fluidised = np.linalg.norm(st.v, axis=1) > self.fluidised_speed
        lo, hi = sim.scene.mesh.lower, sim.scene.mesh.upper
        middle = np.abs(st.x[:, 0] - 0.5 * (lo[0] + hi[0])) < (hi[0] - lo[0]) / 6
        lifted = st.x[:, 1] - self.x0[:, 1] > self.diameter
        self._fluidised = fluidised
        counts = [disp.sum(), fluidised.sum(), (fluidised & middle).sum(), lifted.sum(), st.n]
        total, fast, above, up, n = sim.grain_sum(np.array(counts, dtype=np.float64))
        return {
            "mean_displacement": float(total / n) if n else 0.0,
            "max_displacement": sim.grain_max(float(disp.max(initial=0.0))),
            "fluidised_grains": int(fast),
            "fluidised_above_inlet": int(above),
            "lifted_grains": int(up),
            "grains": int(n),
        }

    def after_step(self, sim, stats) -> None:
        self.current = self.measures(sim)
        if sim.state.n:
            self._count(sim, self._fluidised)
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
            **self.zone_shape(sim),
        }

    def zone_shape(self, sim) -> dict:
        lo, _ = self._squares(sim)
        side = 2.0 * self.diameter
        if self.grain_count is None:
            self._reset_counts(sim)
        grain_count, fluidised_count = self.grain_count, self.fluidised_count
        if sim.distributed:  # (each rank counted its own grains)
            grain_count, fluidised_count = sim.grain_sum(np.stack([grain_count, fluidised_count]))
        seen = grain_count > 0
        share = np.zeros_like(grain_count)
        share[seen] = fluidised_count[seen] / grain_count[seen]
        i, j = np.nonzero(share >= 0.5)
        centres = lo + side * (np.c_[i, j] + 0.5)
        top = float(np.max(self.x0[:, 1] + self.r0, initial=-np.inf))
        if sim.distributed:
            top = sim.grain_max(top)
        centres = centres[centres[:, 1] < top]  # in the bed
        axis = 0.5 * (sim.scene.mesh.lower[0] + sim.scene.mesh.upper[0])
        fit = parabola_fit(centres[:, 0], centres[:, 1], axis, side)
        return {
            "fluidised_zone_squares": int(centres.shape[0]),
            "fluidised_zone_kappa": fit.kappa,
            "fluidised_zone_vertex": fit.vertex,
            "fluidised_zone_r2": fit.r2,
            "fluidised_zone_bands": fit.bands,
            "fluidised_zone_height": fit.height,
            "fluidised_zone_width": fit.width,
        }

    def state(self) -> dict[str, np.ndarray]:
        """The diagnostic's state for a checkpoint (with distributed grains, the starts go with
        their grains, ``sim.carried``, and the squares' counts are summed over the ranks:
        collective)."""
        fluidised, grains = self.fluidised_count, self.grain_count
        distributed = self._sim is not None and self._sim.distributed
        if distributed and grains is not None:
            fluidised, grains = self._sim.grain_sum(np.stack([fluidised, grains]))
        none = grains is None
        return {
            "peak": np.array([self.peak[k] for k in PEAKS]),
            "initial": np.array([self.initial_grains, self.initial_area]),
            "fluidised_count": np.zeros(0) if none else fluidised,
            "grain_count": np.zeros(0) if none else grains,
        } | ({} if distributed else {"x0": self.x0, "r0": self.r0})

    def restore(self, arrays) -> None:
        self.x0 = np.array(arrays["x0"], dtype=np.float64)
        self.r0 = np.array(arrays["r0"], dtype=np.float64)
        self.initial_grains, self.initial_area = self.r0.size, float(np.sum(np.pi * self.r0**2))
        if "initial" in arrays:
            self.initial_grains, self.initial_area = int(arrays["initial"][0]), arrays["initial"][1]
        self.peak = {k: int(v) for k, v in zip(PEAKS, arrays["peak"], strict=True)}
        self.fluidised_count = self.grain_count = None  # none in the checkpoint: from here
        if "grain_count" in arrays and np.size(arrays["grain_count"]):
            self.fluidised_count = np.array(arrays["fluidised_count"], dtype=np.float64)
            self.grain_count = np.array(arrays["grain_count"], dtype=np.float64)
            sim = self._sim
            if sim is not None and sim.distributed and sim.comm.rank:  # (rank 0: the sums)
                self.fluidised_count[:] = self.grain_count[:] = 0.0
