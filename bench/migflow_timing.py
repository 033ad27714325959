"""Timing of MigFlow's coupled steps, shared by bench/migflow_depot.py and
bench/migflow_bubbling_bed.py (MigFlow's own venv: standard library and NumPy only), and the
interpenetration measure that bench/coupled_step.py applies to both codes."""

import time

import numpy as np


class StepTimer:
    """Wall and CPU seconds per part of a step (``fluid``, ``coupling``, ``contacts``), and the
    grain sub-steps of each step (``substeps``, appended by the step)."""

    NAMES = ("fluid", "coupling", "contacts")

    def __init__(self):
        self.wall = dict.fromkeys(self.NAMES, 0.0)
        self.cpu = dict.fromkeys(self.NAMES, 0.0)
        self.substeps = []

    def __call__(self, name: str, fn):
        """fn(), its wall and CPU time added to ``name``."""
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        self.wall[name] += time.perf_counter() - w
        self.cpu[name] += time.process_time() - c
        return out

    def run(self, step, steps: int, warmup: int = 2) -> dict:
        """``warmup`` untimed calls of ``step()``, then ``steps`` timed ones: ms per step, wall
        and CPU, in total and per part, and the mean grain sub-steps."""
        for _ in range(warmup):
            step()
        for name in self.NAMES:
            self.wall[name] = self.cpu[name] = 0.0
        self.substeps.clear()
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            step()
        total, total_cpu = time.perf_counter() - w0, time.process_time() - c0
        return {
            "steps_timed": steps,
            "grain_substeps_mean": float(np.mean(self.substeps)),
            "ms_per_step": {
                "total": 1e3 * total / steps,
                **{k: 1e3 * v / steps for k, v in self.wall.items()},
            },
            "cpu_ms_per_step": {
                "total": 1e3 * total_cpu / steps,
                **{k: 1e3 * v / steps for k, v in self.cpu.items()},
            },
        }


#: untimed steps after the timed ones, at the end of each of which the overlap is measured
OVERLAP_STEPS = 10


def max_overlap_after(step, positions_and_radii, steps: int = OVERLAP_STEPS) -> float:
    """``steps`` untimed calls of ``step()``; the largest ``max_pair_overlap`` [m] of
    ``positions_and_radii()`` (x, r) at the end of each: both codes' benches measure it so."""
    worst = 0.0
    for _ in range(steps):
        step()
        worst = max(worst, max_pair_overlap(*positions_and_radii()))
    return worst


def max_pair_overlap(x, r):
    """The largest interpenetration r_i + r_j - |x_i - x_j| [m] among the grains (r > 0; MigFlow
    adds the boundary's mesh vertices as particles of radius 0), 0 if none: how far each code's
    contact tolerance lets grains overlap (MigFlow's is a distance, sparge's a velocity)."""
    grain = r[:, 0] > 0 if r.ndim == 2 else r > 0
    x, r = x[grain], (r[grain, 0] if r.ndim == 2 else r[grain])
    worst = 0.0
    for i in range(0, len(x), 512):  # blocks of rows: brute force, a few hundred MB at most
        d = np.linalg.norm(x[i : i + 512, None, :] - x[None, :, :], axis=2)
        s = r[i : i + 512, None] + r[None, :]
        d[np.arange(d.shape[0]), np.arange(i, i + d.shape[0])] = np.inf
        worst = max(worst, float((s - d).max()))
    return max(worst, 0.0)
