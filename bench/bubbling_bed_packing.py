"""The grains of MigFlow's 2d_bubbling_fluidized_bed example, shared by bench/coupled_step.py
and bench/porosity_redistribution.py (sparge, its venv) and bench/migflow/bubbling_bed.py
(MigFlow, its own Python 3.11 venv): NumPy only, so both can import it."""

import numpy as np


def example_packing(width: float, r: float, rho_p: float, origin) -> tuple[np.ndarray, np.ndarray]:
    """Centres (x, y), m, of the example's grains: 75 g of grains of radius r (m) and density
    rho_p (kg/m^3) in a 1.5 cm deep cell, on a staggered lattice with gaps r across a cell of
    width ``width`` (m), bottom row a radius above ``origin[1]``, the lowest first."""
    depth = 0.015
    n_p = int(int(75e-3 / rho_p / (4 / 3 * np.pi * r**3)) / int(depth / (2 * r)))
    gap = r
    step = 2 * r + gap
    x1 = np.arange(-width / 2, width / 2 - 2 * r, step)
    y1 = np.arange(r + gap, 1.0 - r - gap, np.sqrt(3) * step)
    x2 = np.arange(-width / 2 + r, width / 2 - 2 * r, step)
    y2 = y1 + np.sqrt(3) * step / 2
    X1, Y1 = np.meshgrid(x1, y1)
    X2, Y2 = np.meshgrid(x2, y2)
    x = np.concatenate([X1.ravel(), X2.ravel()])
    y = np.concatenate([Y1.ravel(), Y2.ravel()])
    x += (width - (x.max() - x.min())) / 2
    y -= y.min() - origin[1] - r
    order = np.argsort(y, kind="stable")[:n_p]
    return x[order], y[order]
