"""Scenes: validation names the field, TOML round trips are exact, the demo command line works."""

import json
from dataclasses import dataclass

import numpy as np
import pytest

from coupling.cli import demo_main, make_scene
from coupling.config_io import SceneError, dumps_toml, loads_toml, parse_value
from coupling.outputs import read_grains, read_history
from coupling.scene import (
    OutputConfig,
    Scene,
    TimeConfig,
    load_scene,
    save_scene,
    scene_from_dict,
    scene_to_dict,
)


@dataclass(frozen=True)
class Case:
    """A toy demo case: a width (m) and a label."""

    width: float = 0.1
    count: int = 3
    label: str = "toy"
    sizes: tuple[float, ...] = (1.0, 2.0)

    def __post_init__(self):
        if not self.width > 0:
            raise ValueError(f"width: must be > 0 m (got {self.width!r})")
        if self.count < 1:
            raise ValueError(f"count: must be >= 1 (got {self.count!r})")


def build_scene(case: Case, quick: bool) -> Scene:
    return Scene(
        name="toy",
        case=case,
        time=TimeConfig(dt=0.01, t_end=0.05 if quick else 0.1),
        output=OutputConfig(png_times=(0.02,)),
    )


def simulate(scene: Scene, run) -> dict:
    rng = np.random.default_rng(1)
    x = rng.random((scene.case.count, 2))
    t = 0.0
    for step in range(1, scene.time.steps + 1):
        t = step * scene.time.dt
        with run.timer("work"):
            run.record(step, t, energy=t**2, count=scene.case.count)
        run.write_grains(t, x + t, np.full(scene.case.count, 0.01), v=np.ones_like(x))
        run.progress(t)
    return {"final_time": t, "x": x.tolist()}


BAD_INPUTS = [
    (["time.dt=0"], "time.dt: must be > 0"),
    (["time.dt=-1e-3"], "time.dt: must be > 0"),
    (["time.t_end=-1"], "time.t_end: must be > 0"),
    (["time.dt=1.0"], "time.dt: must be <= t_end"),
    (["time.grain_substeps=0"], "time.grain_substeps: must be >= 1"),
    (["time.grain_substeps=1.5"], "time.grain_substeps: must be an integer"),
    (["time.dt='fast'"], "time.dt: must be a number"),
    (["time.dt=nan"], "time.dt: must be a finite number"),
    (["time.dtt=1"], "time.dtt: unknown key in time; valid keys: dt, t_end, grain_substeps"),
    (["colour=1"], "colour: unknown key"),
    (["output.history_every=0"], "output.history_every: must be >= 1"),
    (["output.fields_every=-2"], "output.fields_every: must be >= 0"),
    (["output.checkpoint_every=-1"], "output.checkpoint_every: must be >= 0"),
    (["output.png_times=[0.1, -1]"], "output.png_times: must be times >= 0"),
    (["output.png_times=[0.1, 'a']"], "output.png_times[1]: must be a number"),
    (["output.fields=1"], "output.fields: must be true or false"),
    (["dim=4"], "dim: must be 2 or 3"),
    (["gravity=[0, 0, -9.81]"], "gravity: must have 2 components"),
    (["name='a b'"], "name: must be letters"),
    (["case.width=0"], "case.width: must be > 0"),
    (["case.count=0"], "case.count: must be >= 1"),
    (["case.sizes=3"], "case.sizes: must be a list"),
    (["case.nope=3"], "case.nope: unknown key in case; valid keys: width, count, label, sizes"),
    (["time=3"], "time: must be a table of TimeConfig keys"),
    (["time.dt"], "--set 'time.dt': expected dotted.key=value"),
    (["time.dt.x=1"], "time.dt: is a value, not a table"),
]


@pytest.mark.mpi
@pytest.mark.parametrize(("sets", "message"), BAD_INPUTS, ids=[b[1][:40] for b in BAD_INPUTS])
def test_bad_input_names_the_field(sets, message):
    with pytest.raises(SceneError) as error:
        make_scene(Case, build_scene, sets=sets)
    assert str(error.value).startswith(message), str(error.value)


def test_at_least_twenty_distinct_bad_inputs():
    assert len({m for _, m in BAD_INPUTS}) >= 20


def test_toml_round_trip_is_exact(tmp_path):
    scene = make_scene(
        Case,
        build_scene,
        sets=["case.width=0.123456789012345", "case.label='a \"quoted\" name'", "time.dt=1e-7"],
    )
    path = tmp_path / "scene.toml"
    save_scene(scene, path)
    again = load_scene(path, Case)
    assert again == scene
    assert scene_to_dict(again) == scene_to_dict(scene)
    assert dumps_toml(scene_to_dict(again)) == dumps_toml(scene_to_dict(scene))
    assert again.case.width == 0.123456789012345


def test_toml_writer_handles_nested_tables_and_arrays_of_tables():
    data = {
        "a": 1,
        "b": {"c": [1.5, 2.0], "d": {"e": "x"}},
        "items": [{"k": 1}, {"k": 2, "sub": {"z": True}}],
        "weird key": -0.0,
    }
    assert loads_toml(dumps_toml(data)) == data


def test_command_line_values_use_toml_syntax():
    assert parse_value("1e-3") == 1e-3
    assert parse_value("[1, 2.5]") == [1, 2.5]
    assert parse_value("true") is True
    assert parse_value("plain words") == "plain words"
    assert parse_value("none") is None


def test_a_set_replacing_a_value_built_from_the_case_is_logged(caplog):
    """A non-case --set that changes a derived value says so, once, with both values; setting
    the value the case gave, or a key the scene did not have, says nothing."""
    with caplog.at_level("WARNING", logger="sparge"):
        scene = make_scene(Case, build_scene, sets=["time.dt=0.02", "time.t_end=0.1"])
    assert scene.time.dt == 0.02
    messages = [r.getMessage() for r in caplog.records]
    assert messages == ["--set time.dt=0.02 replaces 0.01, the value built from the case"]


def test_scene_file_plus_set(tmp_path):
    path = tmp_path / "s.toml"
    save_scene(make_scene(Case, build_scene), path)
    scene = make_scene(Case, build_scene, scene_file=path, sets=["case.count=7", "time.dt=0.02"])
    assert scene.case.count == 7 and scene.time.dt == 0.02
    with pytest.raises(SceneError, match="--quick: cannot be combined"):
        make_scene(Case, build_scene, scene_file=path, quick=True)
    with pytest.raises(SceneError, match="--scene: .* does not exist"):
        make_scene(Case, build_scene, scene_file=tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("time = [")
    with pytest.raises(SceneError, match="scene file: invalid TOML"):
        make_scene(Case, build_scene, scene_file=tmp_path / "bad.toml")


def test_a_case_table_without_a_demo_is_refused():
    data = scene_to_dict(make_scene(Case, build_scene))
    with pytest.raises(SceneError, match="case: this scene has a case table"):
        scene_from_dict(data)


def test_sections_declare_the_physics():
    scene = make_scene(Case, build_scene)
    assert not scene.has_fluid and not scene.has_grains and not scene.is_coupled
    with pytest.raises(ValueError, match="coupling: needs both a fluid and a grains section"):
        Scene(coupling=TimeConfig())


@pytest.mark.mpi
def test_demo_run_writes_and_reads_back(mpi_tmp_path, comm, capsys):
    out = mpi_tmp_path / "run"
    summary = demo_main(Case, build_scene, simulate, ["--quick", "--out", str(out)])
    assert summary["final_time"] == pytest.approx(0.05)
    comm.barrier()
    assert load_scene(out / "scene.toml", Case) == make_scene(Case, build_scene, quick=True)
    written = json.loads((out / "summary.json").read_text())
    assert written["final_time"] == summary["final_time"]
    assert written["x"] == summary["x"]
    assert written["timings"]["work"]["calls"] == 5
    assert written["ranks"] == comm.size
    history = read_history(out / "history.csv")
    np.testing.assert_array_equal(history["step"], [1, 2, 3, 4, 5])
    np.testing.assert_allclose(history["energy"], history["t"] ** 2, rtol=0, atol=0)
    snapshots = read_grains(out)
    assert len(snapshots) == 5
    x0 = np.array(summary["x"])
    for snap in snapshots:
        np.testing.assert_array_equal(snap["x"], x0 + snap["time"])
        np.testing.assert_array_equal(snap["v"], np.ones_like(x0))
    xdmf = (out / "grains.xdmf").read_text()
    assert xdmf.count('<Grid Name="grains" GridType="Uniform"') == 5 and "Polyvertex" in xdmf
    assert sorted(q.name for q in (out / "grains").iterdir()) == [f"{k:06d}.h5" for k in range(5)]

    # a second run into the same folder keeps the first one
    demo_main(Case, build_scene, simulate, ["--quick", "--out", str(out)])
    comm.barrier()
    kept = sorted(p.name for p in mpi_tmp_path.iterdir())
    assert len(kept) == 2 and kept[0] == "run" and kept[1].startswith("run.previous-")


def test_print_scene_prints_every_key(capsys):
    assert (
        demo_main(Case, build_scene, simulate, ["--print-scene", "--set", "case.count=4"]) is None
    )
    text = capsys.readouterr().out
    data = loads_toml(text)
    assert data["case"] == {"width": 0.1, "count": 4, "label": "toy", "sizes": [1.0, 2.0]}
    assert set(data["time"]) == {"dt", "t_end", "grain_substeps"}
    assert set(data["output"]) >= {"history_every", "png_times", "checkpoint_every"}


def test_bad_value_exits_with_status_two(capsys):
    with pytest.raises(SystemExit) as stop:
        demo_main(Case, build_scene, simulate, ["--set", "time.dt=0"])
    assert stop.value.code == 2
    assert "time.dt: must be > 0" in capsys.readouterr().err


@dataclass(frozen=True)
class FullCase:
    """A toy case with every section: a 2D box of water and air over grains."""

    height: float = 0.02


def build_full_scene(case: FullCase, quick: bool) -> Scene:
    from fluid.config import BoundaryCondition, FluidConfig, Phase
    from grains.config import GenerationConfig, GrainsConfig
    from meshes import InletSpec, MeshSpec

    mesh = MeshSpec(
        dim=2, size=(0.01, case.height), cell_size=1e-3, inlets=(InletSpec(width=1e-3),)
    )
    walls = {name: BoundaryCondition(kind="no_slip") for name in ("bottom", "left", "right")}
    fluid = FluidConfig(
        phases=(Phase("water", 1000.0, 1e-3), Phase("air", 1.2, 1.8e-5)),
        initial_concentration="y < 0.01",
        boundaries=walls
        | {
            "inlet": BoundaryCondition(kind="inlet", flow_rate=1e-6, phase="air"),
            "top": BoundaryCondition(kind="outlet"),
        },
    )
    grains = GrainsConfig(generation=GenerationConfig(count=10, radius_min=1e-4, radius_max=1e-4))
    return Scene(name="full", case=case, mesh=mesh, fluid=fluid, grains=grains)


FULL_BAD_INPUTS = [
    (
        ["fluid.phases=[{name='water', density=-1.0, viscosity=1e-3}]"],
        "fluid.phases[0].density: must be > 0",
    ),
    (
        ["fluid.boundaries.outlet={kind='outlet'}"],
        "fluid.boundaries.outlet: the mesh has no boundary 'outlet'",
    ),
    (["fluid.boundaries.inlet.flow_rate=-1e-6"], "fluid.boundaries.inlet.flow_rate: must be > 0"),
    (["mesh.inlets=[{center=[0.02], width=1e-3}]"], "mesh.inlets[0]"),
    (["mesh.inlets=[{width=0.5}]"], "mesh.inlets[0]"),
    (["mesh.dim=3"], "mesh."),
    (["mesh.cell_size=0"], "mesh.cell_size: must be > 0"),
    (
        ["grains.generation.radius_max=0.006", "grains.generation.radius_min=0.006"],
        "grains.generation.radius_max: a grain must fit",
    ),
    (["grains.contact.friction=-0.1"], "grains.contact.friction: must be >= 0"),
    (["grains.generation.radius_min=-1e-4"], "grains.generation.radius_min: must be > 0"),
    (
        ["grains.generation.method='rain'"],
        "grains.generation.method: must be one of 'gravity', 'sequential'",
    ),
    (["fluid.gravity=[0.0, -1.0]"], "fluid.gravity: must be empty or equal the scene's gravity"),
    (["mesh=none"], "mesh: a scene with a fluid needs a mesh section"),
    (["fluid.beta=-1"], "fluid.beta: must be >= 0"),
]


@pytest.mark.parametrize(
    ("sets", "message"), FULL_BAD_INPUTS, ids=[b[1][:40] for b in FULL_BAD_INPUTS]
)
def test_bad_section_input_names_the_field(sets, message):
    make_scene(FullCase, build_full_scene)  # the unchanged scene is valid
    with pytest.raises(SceneError) as error:
        make_scene(FullCase, build_full_scene, sets=sets)
    assert str(error.value).startswith(message), str(error.value)


def test_full_scene_round_trip_is_exact(tmp_path):
    scene = make_scene(
        FullCase, build_full_scene, sets=["fluid.solver.petsc_options={ksp_monitor=''}"]
    )
    save_scene(scene, tmp_path / "scene.toml")
    assert load_scene(tmp_path / "scene.toml", FullCase) == scene
    assert scene.fluid.solver.petsc_options == {"ksp_monitor": ""}


@pytest.mark.mpi
def test_written_fields_read_back(mpi_tmp_path, comm):
    """fields.xdmf lists the P1 values at the written times, in the file's node order."""
    import dolfinx

    from coupling.outputs import Run, read_fields

    mesh = dolfinx.mesh.create_unit_square(comm, 6, 5)
    space = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
    vectors = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (2,)))
    p = dolfinx.fem.Function(space, name="p")
    v = dolfinx.fem.Function(vectors, name="v")
    run = Run(make_scene(Case, build_scene), mpi_tmp_path / "fields", comm)
    for t in (0.0, 0.5):
        p.interpolate(lambda x, t=t: 1.0 + x[0] + 2.0 * x[1] + t)
        v.interpolate(lambda x, t=t: np.vstack([x[1] * t, -x[0]]))
        run.write_fields(t, [p, v])
    run.finish({})
    comm.barrier()
    snapshots = read_fields(mpi_tmp_path / "fields")
    assert [snapshot["time"] for snapshot in snapshots] == [0.0, 0.5]
    for snapshot in snapshots:
        x, t = snapshot["geometry"], snapshot["time"]
        assert x.shape[0] == 42  # (6 + 1) * (5 + 1) vertices, gathered from every rank
        assert snapshot["topology"].shape == (60, 3)
        p_t = 1.0 + x[:, 0] + 2.0 * x[:, 1] + t
        np.testing.assert_allclose(snapshot["p"].ravel(), p_t, atol=1e-14)
        np.testing.assert_allclose(snapshot["v"][:, 0], x[:, 1] * t, atol=1e-14)
        np.testing.assert_allclose(snapshot["v"][:, 1], -x[:, 0], atol=1e-14)
    # one file per snapshot and one for the mesh, nothing temporary left
    names = sorted(q.name for q in (mpi_tmp_path / "fields" / "fields").iterdir())
    assert names == ["000000.h5", "000001.h5", "mesh_0.h5"], names


def test_logging_keeps_one_copy_and_cuts_repeated_warnings():
    """Under MPI only rank 0's records pass (and rank-local ones); the sixth and later
    warnings of one template are counted and summarised in one line."""
    import logging

    from coupling.cli import RankFilter, RateLimit

    def record(msg, level=logging.WARNING, **extra):
        r = logging.LogRecord("sparge", level, __file__, 1, msg, (), None)
        r.__dict__.update(extra)
        return r

    assert RankFilter(0).filter(record("a")) and not RankFilter(1).filter(record("a"))
    assert RankFilter(1).filter(record("a", rank_local=True))
    rate = RateLimit(limit=5)
    passed = [rate.filter(record("grains crossed a wall at t = %g s")) for _ in range(8)]
    assert passed == [True] * 5 + [False] * 3
    assert all(rate.filter(record("progress", level=logging.INFO)) for _ in range(8))
    seen = []
    handler = logging.Handler()
    handler.emit = seen.append
    logger = logging.getLogger("sparge")
    logger.addHandler(handler)
    try:
        rate.summarise()
    finally:
        logger.removeHandler(handler)
    assert len(seen) == 1 and "3 more message(s)" in seen[0].getMessage()


def test_in_a_notebook_the_kernel_arguments_are_not_the_demos(monkeypatch, tmp_path):
    """Run from a Jupyter kernel (its own ``-f kernel.json`` on sys.argv), ``demo_main`` with
    no ``argv`` takes the demo's defaults instead of failing on the kernel's arguments."""
    import sys
    import types

    monkeypatch.setitem(sys.modules, "ipykernel", types.ModuleType("ipykernel"))
    monkeypatch.setattr(sys, "argv", ["ipykernel_launcher.py", "-f", "/tmp/kernel-1.json"])
    monkeypatch.chdir(tmp_path)
    summary = demo_main(Case, build_scene, simulate)
    assert summary["final_time"] > 0 and len(summary["x"]) == Case().count
