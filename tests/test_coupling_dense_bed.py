"""A dense bed of stiffly dragged grains lifted by injected gas: a steady lift, no period 2.

The quick air-injection scene narrowed to a 6 mm cell with a 4 mm bed (about 600 polystyrene
disks of radius 0.1 mm in ethanol, porosity about 0.2, dt c_p / m_p about 40 at dt = 1 ms) and
the default flow rate: the displaced liquid crosses the bed at Q / W = 1.7 mm/s, far above its
minimum fluidisation velocity (about 3e-6 m/s), so the bed is lifted and should rise at about
Q / W. With the fluid's implicit drag locked to the grains' velocity of the step's start
(``grain_response`` off) the grains' mean vertical velocity alternates in sign every step (the
gain -(1 - phi) / phi of ``coupling.response.GrainResponse``), whatever the porosity
relaxation (measured: +1.0e-2, -5.3e-3, +1.7e-2, -5.7e-3, ... m/s at omega 0.5, the same pattern
at 0.1); with the porosity handed over unrelaxed (omega = 1, ``dense_relaxation`` off) it
alternates and grows to 1.5 m/s within 9 steps. With the defaults the alternation dies out within
a few steps and the bed rises at about Q / W (measured: steps 7 to 16 between 6.2e-4 and
2.0e-3 m/s, mean 0.83 Q / W).
"""

import dataclasses

import numpy as np
import pytest
from mpi4py import MPI

from coupling.coupled import CoupledSimulation
from coupling.scenes import air_injection


def lifted_bed(steps: int = 16, **coupling) -> tuple[np.ndarray, float]:
    """The grains' mean vertical velocity after each step (m/s), and Q / W (m/s)."""
    case = air_injection.Case(preset="fine", width=0.006, bed_height=0.004, t_end=steps * 1e-3)
    scene = air_injection.build_scene(case, quick=False)
    scene = dataclasses.replace(scene, coupling=dataclasses.replace(scene.coupling, **coupling))
    c = case.resolved()
    q_over_w = c.flow_rate * 1e-3 / 60 / c.gap / c.width
    sim = CoupledSimulation(scene, MPI.COMM_WORLD).initialise()
    vz = []
    for _ in range(steps):
        sim.step()
        vz.append(sim.state.v[:, 1].mean())
    return np.array(vz), q_over_w


@pytest.mark.mpi
def test_a_lifted_dense_bed_rises_without_a_period_two_oscillation():
    vz, q_over_w = lifted_bed()
    if MPI.COMM_WORLD.rank == 0:
        print(f"\nQ/W {q_over_w:.2e} m/s; mean vertical grain velocity per step (m/s):")
        print(" ".join(f"{v:+.2e}" for v in vz))
    late = vz[6:]
    assert np.all(late > 0), vz
    assert np.all(late < 3 * q_over_w), vz
    # the bed rises as a whole at the rate the injected gas displaces liquid
    assert 0.5 * q_over_w < late.mean() < 1.5 * q_over_w, vz
