"""A dense bed of the paper's grains at rest under its liquid stays at rest: no period 2.

The paper preset narrowed to a 4 mm cell with a 5 mm bed (2,071 polystyrene disks of radius
0.0495 mm +-10 % in ethanol, area porosity about 0.17, dt c_p / m_p about 5 at dt = 2e-4 s) and
no inflow. The fluid takes the grains' drag with the coefficient c_p (1 - R_p) of
``coupling.response``; if it takes nothing of the pressure force the grains then receive (their
response R_p), the staggered step multiplies the bed's velocity by
G = -m + S (1 + m)(1 - X / phi) per step (``coupling.response.needed_share``), below -1 in such a
bed: measured with ``pressure_response = "off"``, the grains' mean vertical velocity alternates in
sign every step from the first, their rms speed grows from 4e-5 m/s to 3.2e-3 m/s by step 100
and the bed comes apart within 0.03 s (0.86 d mean displacement, 555 grains lifted). With the
default ("needed": the fluid takes the share that brings G to -(1 + m) / 2) the rms speed stays
at 2.4-4.1e-5 m/s, the creep of the capped contact solve (the same grains dry reach 2-3e-4 m/s).
"""

import dataclasses

import numpy as np
import pytest
from mpi4py import MPI

from coupling.coupled import CoupledSimulation
from coupling.response import needed_share
from coupling.scenes import air_injection

STEPS = 100  # 0.02 s


@pytest.fixture(scope="module")
def bed_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("fine_bed") if MPI.COMM_WORLD.rank == 0 else None
    return MPI.COMM_WORLD.bcast(str(path), root=0) + "/bed.h5"


def rms_speeds(bed_file: str, steps: int = STEPS, **coupling) -> np.ndarray:
    """The grains' rms speed after each step (m/s)."""
    case = air_injection.Case(
        preset="paper", width=0.004, height=0.012, bed_height=0.005, cell_size=5e-4,
        flow_rate=1e-9, t_end=steps * 2e-4, bed_file=bed_file,
    )  # fmt: skip
    scene = air_injection.build_scene(case, quick=False)
    scene = dataclasses.replace(scene, coupling=dataclasses.replace(scene.coupling, **coupling))
    sim = CoupledSimulation(scene, MPI.COMM_WORLD).initialise()
    speeds = []
    for _ in range(steps):
        sim.step()
        speeds.append(np.sqrt((sim.state.v**2).sum(axis=1).mean()))
    assert sim.exchange.defect() < 1e-12
    return np.array(speeds)


@pytest.mark.mpi
@pytest.mark.parametrize("response", ["needed", "full"])
def test_a_dense_bed_of_fine_grains_stays_at_rest(bed_file, response):
    speeds = rms_speeds(bed_file, pressure_response=response)
    print(f"\nrms grain speed, every 10th step (m/s): {speeds[::10]}")
    assert speeds.max() < 3e-4, speeds
    assert speeds[-10:].mean() < 2 * speeds[:10].mean() + 1e-5, speeds


@pytest.mark.mpi
def test_without_the_pressure_response_the_same_bed_comes_apart(bed_file):
    speeds = rms_speeds(bed_file, pressure_response="off")
    print(f"\nrms grain speed, every 10th step (m/s): {speeds[::10]}")
    assert speeds[-1] > 1e-3, speeds


def step_gain(responding, phi, lag_gain, taken):
    """The one-mode gain G of ``needed_share``'s docstring, the fluid taking ``taken`` = beta R."""
    S, X = 1.0 - responding, responding * (1.0 - phi)
    beta = np.divide(taken, responding, out=np.zeros_like(taken), where=responding > 0)
    return -lag_gain + S * (1.0 + lag_gain) * (1.0 - X / (phi + beta * X))


def test_the_needed_share_is_the_smallest_that_damps_with_margin():
    rng = np.random.default_rng(3)
    R = rng.uniform(0.0, 1.0, 20_000)
    phi = rng.uniform(0.05, 1.0, R.size)
    m = rng.uniform(0.0, 0.95, R.size)
    taken = needed_share(R, phi, m)
    assert np.all((taken >= 0) & (taken <= R))
    target = -(1.0 + m) / 2
    G = step_gain(R, phi, m, taken)
    partial = (taken > 0) & (taken < R)
    assert partial.sum() > 1000 and (taken == 0).sum() > 1000
    # where the fluid takes a share, the gain sits at the target; where none, it is above it
    np.testing.assert_allclose(G[partial], target[partial], rtol=0, atol=1e-12)
    assert np.all(G[taken == 0] >= target[taken == 0] - 1e-12)
    # the full response always damps: G in (-m, 1)
    G_full = step_gain(R, phi, m, R)
    assert np.all((G_full > -m - 1e-12) & (G_full < 1 + 1e-12))
    # the paper's bed (R = 0.85, phi = 0.165, m = 0.8): -1.69 without, about half with
    G_off = step_gain(np.array([0.85]), np.array([0.165]), np.array([0.8]), np.array([0.0]))
    assert G_off[0] < -1.6
    share = needed_share([0.85], [0.165], [0.8])[0] / 0.85
    assert 0.3 < share < 0.7
    # a porosity lag unstable by itself (m > 1): no share reaches the target, the fluid takes all
    R, phi, m = np.array([0.92]), np.array([0.89]), np.array([2.25])
    assert needed_share(R, phi, m)[0] == R[0]
    assert step_gain(R, phi, m, R)[0] > step_gain(R, phi, m, 0 * R)[0]
