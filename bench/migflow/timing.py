"""Timing of MigFlow's coupled steps, shared by bench/migflow/depot.py and
bench/migflow/bubbling_bed.py (MigFlow's own venv: standard library and NumPy only)."""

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
