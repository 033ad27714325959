"""``stabilisation.drag_in_tau``: the drag's rate sigma = K / (rho phi) joins the rates of
tau_p = tau_s, and nothing else changes."""

import numpy as np
import pytest
from mpi4py import MPI

from fluid import BoundaryCondition, FluidConfig, FluidSolver, Phase, TimeScheme
from fluid.config import Stabilisation
from meshes import MeshSpec, build_mesh

WATER = Phase("water", 1000.0, 1e-3)


def _cell_tau(drag_in_tau: bool, K: float, phi: float, dt: float = 2e-3) -> np.ndarray:
    """tau_ps per cell (s) of a box of water at rest, porosity ``phi``, drag coefficient K."""
    domain = build_mesh(MeshSpec(dim=2, size=(0.02, 0.02), cell_size=2e-3), MPI.COMM_WORLD)
    config = FluidConfig(
        phases=(WATER,),
        boundaries={n: BoundaryCondition("no_slip") for n in ("bottom", "left", "right", "top")},
        stabilisation=Stabilisation(drag_in_tau=drag_in_tau),
        time=TimeScheme(),
    )
    fluid = FluidSolver(domain, config)
    fluid.dt.value = dt
    fluid.phi_n.x.array[:] = phi
    fluid.drag.x.array[:] = K
    fluid.cellwise.update()
    return fluid.cellwise.column("tau_ps").copy()


@pytest.mark.mpi
def test_the_drag_rate_joins_the_rates_of_tau():
    K, phi = 3.0e6, 0.4  # kg m^-3 s^-1: sigma = 7.5e3 1/s against 2/dt = 1e3 1/s
    sigma = K / (WATER.density * phi)
    paper = _cell_tau(False, K, phi)
    with_drag = _cell_tau(True, K, phi)
    assert np.allclose(with_drag**-2 - paper**-2, sigma**2, rtol=1e-10)
    assert np.all(with_drag < 0.2 * paper)
    # no drag: the paper's tau, bit for bit
    assert np.array_equal(_cell_tau(True, 0.0, phi), _cell_tau(False, 0.0, phi))
