"""Issue 4, point 4: the default air injection crosses the bed with little grain motion and
reaches its surface; ten times the flow rate lifts the grains above the inlet.

Both runs are the demo's default scene (2 mm polystyrene grains in ethanol, 60 mm x 100 mm
cell, 5 mm cells, 10 mm gap), shortened: the gas reaches the line above the bed at about 2.1 s
at the default 0.06 L/min, and at 0.6 L/min the fluidised zone above the inlet is formed by 0.5 s
(full runs: README, "Air injection").
"""

import pytest
from mpi4py import MPI

from coupling.cli import demo_main
from coupling.scenes import air_injection


def run(tmp_path, *sets):
    argv = ["--out", str(tmp_path), "--set", "case.snapshots=1"]
    for item in sets:
        argv += ["--set", item]
    return demo_main(
        air_injection.Case,
        air_injection.build_scene,
        air_injection.simulate,
        argv=argv,
        comm=MPI.COMM_SELF,
    )


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    return run(tmp_path_factory.mktemp("default"), "case.t_end=2.3")


@pytest.fixture(scope="module")
def ten_times_run(tmp_path_factory):
    return run(tmp_path_factory.mktemp("ten_times"), "case.t_end=0.5", "case.flow_rate=0.6")


def test_default_gas_crosses_the_bed_with_little_grain_motion(default_run):
    s = default_run
    assert s["failure"] == "" and s["finite"] and s["grains_conserved"]
    assert s["gas_volume_balance_error"] < 0.01
    # the gas has invaded the bed above the inlet and left it through its surface
    assert s["invaded_bed_fraction"] > 0.1, s["invaded_bed_fraction"]
    assert s["emission_points"] >= 1
    # ... while the grains moved a twelfth of a diameter on average (measured 0.084 at 3 s)
    assert s["mean_displacement_over_diameter"] < 0.25, s["mean_displacement_over_diameter"]
    assert s["fluidised_above_inlet"] <= 2 and s["lifted_grains"] == 0
    # the bed's contacts are solved: the Gauss-Seidel meets its tolerance in 99 % of the steps
    # at least (measured over the full 3 s: 1,495 of 1,500; with a cap of 200, 916 of 1,500)
    assert s["gauss_seidel_cap_hits"] <= 0.01 * s["steps"], s["gauss_seidel_cap_hits"]


def test_ten_times_the_flow_rate_lifts_the_grains_above_the_inlet(ten_times_run, default_run):
    s = ten_times_run
    assert s["failure"] == "" and s["finite"] and s["grains_conserved"]
    assert s["gas_volume_balance_error"] < 0.01
    # a fluidised zone above the inlet: most of the fast grains are in the middle third, and
    # grains are carried up by more than a diameter (measured at 0.49 s: 135 of 190, 81)
    assert s["fluidised_above_inlet"] >= 50, s["fluidised_above_inlet"]
    assert s["fluidised_above_inlet"] >= 0.5 * s["fluidised_grains"]
    assert s["lifted_grains"] >= 30, s["lifted_grains"]
    ratio = s["mean_displacement_over_diameter"] / default_run["mean_displacement_over_diameter"]
    assert ratio > 10, ratio
