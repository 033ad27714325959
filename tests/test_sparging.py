"""The 3D sparging scene (coupling.scenes.sparging): scene checks before any work, the emission
patches of a plane, and the quick run serially and on 2 ranks, replicated or distributed."""

import json
from pathlib import Path

import numpy as np
import pytest

from coupling.cli import make_scene
from coupling.config_io import SceneError
from coupling.diagnostics import EmissionPatches, label_patches
from coupling.scenes import sparging


def scene(*sets, quick=True):
    return make_scene(sparging.Case, sparging.build_scene, quick=quick, sets=sets)


def test_label_patches_joins_through_sides_not_corners():
    mask = np.array(
        [
            [1, 1, 0, 0, 1],
            [0, 1, 0, 1, 0],  # (1, 3) touches (0, 4) by a corner only: two patches
            [0, 1, 1, 0, 0],
            [0, 0, 0, 0, 1],
        ],
        bool,
    )
    labels, count = label_patches(mask)
    assert count == 4
    assert sorted(np.bincount(labels[mask])[1:].tolist()) == [1, 1, 1, 5]
    assert label_patches(np.zeros((3, 3), bool))[1] == 0
    spiral = np.ones((9, 9), bool)  # a long winding patch takes many passes: still one
    spiral[1:8:2, :8] = False
    spiral[1:8:4, 8] = True
    spiral[3:8:4, 0] = True
    assert label_patches(spiral)[1] == 1


@pytest.mark.parametrize(
    "sets, field",
    [
        (["case.bed_height=0.03"], "case.bed_height"),
        (["case.cell_size=1e-3"], "case.cell_size"),
        (["case.inlet_width=0.05"], "case.inlet_width"),
        (["case.flow_rate=0.0"], "case.flow_rate"),
        (["case.grain_density=900.0"], "case.grain_density"),
        (["case.emission_gas_fraction=1.5"], "case.emission_gas_fraction"),
    ],
)
def test_bad_sparging_inputs_are_refused_before_any_work(sets, field):
    with pytest.raises(SceneError, match=field):
        scene(*sets, quick=False)


def test_the_scene_is_a_3d_column_with_a_square_inlet_and_spheres():
    s = scene(quick=False)
    case = s.case
    assert s.dim == 3 and s.mesh.dim == 3 and s.gravity == (0.0, -9.81, 0.0)
    assert s.mesh.size == (case.width, case.height, case.width)
    assert s.fluid.boundaries["inlet"].volume_rate == pytest.approx(case.flow_rate * 1e-3 / 60)
    solid = s.grains.generation.count * 4 / 3 * np.pi * case.radius**3
    assert solid / (case.width**2 * case.bed_height) == pytest.approx(0.6, rel=0.02)


@pytest.mark.mpi
def test_emission_patches_find_the_columns_of_gas_above_the_bed(comm):
    """Gas put by hand at the nodes of two separate vertical columns: two patches, centred on
    them."""
    from coupling.coupled import CoupledSimulation

    sim = CoupledSimulation(scene(), comm).initialise()
    patches = EmissionPatches(0.1)
    patches.start(sim, None)
    x = sim.fluid.a.function_space.tabulate_dof_coordinates()
    centres = np.array([[0.003, 0.003], [0.009, 0.008]])
    near = np.zeros(x.shape[0], bool)
    for cx, cz in centres:
        near |= np.maximum(abs(x[:, 0] - cx), abs(x[:, 2] - cz)) < 2e-3
    sim.fluid.a.x.array[:] = np.where(near, 0.0, 1.0)
    summary = patches.summary(sim)
    assert summary["emission_points_final"] == 2
    found = np.array(sorted(summary["emission_xz_final"]))
    # within half a cell: the gas spreads over the cells that hold the nodes (measured 1.0 mm)
    assert np.abs(found - centres).max() < 0.5 * sim.scene.mesh.cell_size


@pytest.fixture(scope="module")
def quick_runs(tmp_path_factory):
    """The quick run on the ranks of the suite, with replicated grains, with distributed grains
    on the same (graph) partition of the mesh, and with distributed grains on the partition
    that shares out the grains (the default, ``coupling.balance_grains``)."""
    from mpi4py import MPI

    from coupling.cli import demo_main

    world = MPI.COMM_WORLD
    root = world.bcast(str(tmp_path_factory.mktemp("sparging")) if world.rank == 0 else None)
    runs = {}
    for kind, distributed, balance in (("false", "false", "false"), ("true", "true", "false"),
                                       ("balanced", "true", "true")):  # fmt: skip
        out = f"{root}/distributed-{kind}"
        argv = ["--quick", "--out", out, "--set", f"coupling.distributed_grains={distributed}",
                "--set", f"coupling.balance_grains={balance}"]  # fmt: skip
        runs[kind] = (demo_main(sparging.Case, sparging.build_scene, sparging.simulate,
                                argv=argv), out)  # fmt: skip
    return runs


@pytest.mark.mpi
def test_quick_run_keeps_the_gas_and_the_grains(quick_runs, comm):
    summary, out = quick_runs["false"]
    assert summary["failure"] == "" and summary["finite"]
    assert summary["gas_volume_balance_error"] < 1e-10  # measured 3e-14 (1 rank), 9e-14 (2)
    assert summary["gas_injected"] == pytest.approx(summary["gas_injected_imposed"], rel=1e-9)
    assert summary["grains_conserved"] and summary["grains_removed"] == 0
    assert abs(summary["momentum_defect"]) < 1e-12
    assert 0.3 < summary["bed_porosity"] < 0.6  # a deposited bed of spheres
    assert summary["mean_displacement_over_diameter"] < 0.05  # the bed holds in 8 steps
    if comm.rank == 0:
        written = json.loads((Path(out) / "summary.json").read_text())
        assert written["grains_initial"] == summary["grains_initial"]
        for name in ("history.csv", "fields.xdmf", "grains.xdmf", "slices_t0.png"):
            assert (Path(out) / name).is_file(), name


@pytest.mark.mpi
def test_distributed_grains_give_the_replicated_run(quick_runs):
    """On the same partition, measured on 2 ranks: mean displacement equal to 2e-16 relative,
    the gas to 1e-15. On the partition by grains the mesh's ranks differ (the fluid's round-off)
    and contacts cross them (solved to their tolerance): measured, the displacements 6.6e-4
    relative, a_min 4.8e-4, a_max 6.8e-6, the gas 6e-11; bounded by 5e-3."""
    replicated, distributed = quick_runs["false"][0], quick_runs["true"][0]
    balanced = quick_runs["balanced"][0]
    assert distributed["grains_final"] == replicated["grains_final"] == balanced["grains_final"]
    for key in ("mean_displacement", "max_displacement", "gas_in_domain", "a_min", "a_max"):
        assert distributed[key] == pytest.approx(replicated[key], rel=1e-8), key
        assert balanced[key] == pytest.approx(replicated[key], rel=5e-3), key
