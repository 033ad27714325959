"""Every demo runs as a user runs it, ``python demos/NAME.py --quick`` in a subprocess: it
exits cleanly, writes its summary, history and figures, and prints its closing check."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rank_agreement import RANK_TOLERANCES, agree, identical

DEMOS = Path(__file__).resolve().parents[1] / "demos"

#: demo -> (extra arguments, files it writes, summary keys it reports)
EXPECTED = {
    "air_injection": (
        [],
        ["snapshot_t0.png", "gas_volumes.png", "invaded_region.png", "fields.xdmf", "grains.xdmf"],
        ["gas_volume_balance_error", "invaded_volume", "emission_points", "mean_displacement"],
    ),
    "settling": (
        ["--set", "case.count=1", "--set", "output.grains=false"],
        ["settling_velocity.png"],
        ["terminal_velocity", "drag_law_terminal_velocity", "solid_fraction"],
    ),
    "fluidized_bed": (
        ["--set", "output.grains=false"],
        ["pressure_drop.png"],
        ["pressure_drop", "bed_weight", "u_mf"],
    ),
    "rayleigh_taylor": ([], ["tips.png"], ["bubble_tip", "spike_tip", "heavy_phase_drift"]),
    "sparging": (
        [],
        ["slices_t0.png", "gas_volumes.png", "fields.xdmf", "grains.xdmf"],
        ["gas_volume_balance_error", "invaded_volume", "emission_points", "mean_displacement"],
    ),
    "dam_break": ([], ["front_and_height.png"], ["front", "column_height", "water_drift"]),
    "column_collapse": (
        [],
        ["grains_t0.000.png", "grains_final.png", "spreading.png", "grains.xdmf"],
        ["runout", "final_height"],
    ),
}


_RUNS: dict = {}


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """quick_run(name, launcher=()): the quick demo run once per module as a user runs it,
    ``python demos/NAME.py --quick`` (after ``launcher``, the ``two_ranks`` fixture's for 2
    ranks): (its output folder, the finished process)."""

    def run(name, launcher=()):
        key = (name, tuple(launcher))
        if key not in _RUNS:
            extra = EXPECTED[name][0]
            out = tmp_path_factory.mktemp(f"{name}-{len(_RUNS)}") / name
            command = [*launcher, sys.executable, str(DEMOS / f"{name}.py"), "--quick", "--out",
                       str(out), *extra]  # fmt: skip
            done = subprocess.run(command, capture_output=True, text=True, timeout=600)
            assert done.returncode == 0, done.stderr[-3000:]
            _RUNS[key] = (out, done)
        return _RUNS[key]

    yield run
    _RUNS.clear()


def _summary(out: Path) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    return {key: value for key, value in summary.items() if key not in ("timings", "ranks")}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_demo_runs_quick_from_the_command_line(name, quick_run):
    _, files, keys = EXPECTED[name]
    out, done = quick_run(name)
    assert "check:" in done.stdout, done.stdout[-2000:]
    for file in ["summary.json", "history.csv", "scene.toml", *files]:
        assert (out / file).is_file(), file
    assert json.loads((out / "status.json").read_text())["state"] == "completed"
    summary = json.loads((out / "summary.json").read_text())
    for key in keys:
        assert key in summary, key
    if name == "settling":
        assert summary["terminal_velocity"] > 0.5 * summary["drag_law_terminal_velocity"]
    if name in ("air_injection", "rayleigh_taylor", "dam_break", "fluidized_bed", "sparging"):
        assert "FAILS" not in done.stdout and "holds" in done.stdout, done.stdout[-2000:]


def test_a_two_rank_run_logs_each_message_once(tmp_path, two_ranks):
    """``mpiexec -n 2`` of the quick air injection with a Gauss-Seidel cap low enough to be
    reported: no line from rank 1 (every message is collective there), the contact summaries
    as many as serially."""
    demo = [sys.executable, str(DEMOS / "air_injection.py"), "--quick", "--set",
            "case.contact_sweeps=20"]  # fmt: skip

    def stderr(*launcher, out):
        command = [*launcher, *demo, "--out", str(tmp_path / out)]
        done = subprocess.run(command, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
        return done.stderr

    serial, parallel = stderr(out="serial"), stderr(*two_ranks, out="parallel")
    assert "[rank 1]" not in parallel, parallel[-2000:]
    assert parallel.count("contacts: Gauss-Seidel") == serial.count("contacts: Gauss-Seidel") > 0


def test_a_run_that_stops_at_its_first_step_says_so(tmp_path):
    """A fluid step that fails at its smallest dt at the first step (a flow rate 1e4 times the
    default's): the outputs up to there, status "failed" with the reason, exit status 1, one
    "stopped early" line and no traceback (the plots of an empty history are skipped)."""
    out = tmp_path / "stopped"
    command = [sys.executable, str(DEMOS / "air_injection.py"), "--quick", "--out", str(out),
               "--set", "case.flow_rate=1000.0"]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert done.returncode == 1, done.stderr[-3000:]
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    assert "sparge: air_injection stopped early (fluid: Newton failed" in done.stderr
    status = json.loads((out / "status.json").read_text())
    assert status["state"] == "failed" and "Newton failed at step 1" in status["reason"]
    assert (out / "summary.json").exists()


#: demo -> (its quick run's checkpoint period, in steps: the last checkpoint before t_end)
CHECKPOINT_EVERY = {
    "air_injection": 7,
    "settling": 15,
    "fluidized_bed": 100,
    "rayleigh_taylor": 3,
    "sparging": 5,
    "dam_break": 5,
    "column_collapse": 1000,
}


def _scene_module(name):
    import importlib

    return importlib.import_module(f"coupling.scenes.{name}")


def _main(name, out, *argv):
    from mpi4py import MPI

    from coupling.cli import demo_main

    module = _scene_module(name)
    argv = ["--quick", "--out", str(out), "--set", "output.grains=false", *argv]
    return demo_main(module.Case, module.build_scene, module.simulate, argv=argv,
                     comm=MPI.COMM_SELF)  # fmt: skip


@pytest.mark.parametrize("name", sorted(CHECKPOINT_EVERY))
def test_restart_from_the_last_checkpoint_equals_the_continuous_run(name, tmp_path):
    """Every demo goes on from its run's last checkpoint to the continuous run's summary and
    history, bit for bit (the measurements' running state travels with the checkpoint)."""
    from coupling.outputs import read_history

    every = ["--set", f"output.checkpoint_every={CHECKPOINT_EVERY[name]}"]
    whole = _main(name, tmp_path / "whole", *every)
    checkpoint = tmp_path / "whole" / "checkpoint.h5"
    again = _main(name, tmp_path / "again", *every, "--restart", str(checkpoint))
    for key, value in whole.items():
        if key not in ("timings", "ranks"):
            assert identical(again[key], value), key
    ours, theirs = (read_history(tmp_path / d / "history.csv") for d in ("again", "whole"))
    assert list(ours) == list(theirs)
    for key in theirs:
        assert (ours[key] == theirs[key]).all(), key


@pytest.fixture(scope="module")
def settling_checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("settling") / "run"
    _main("settling", out, "--set", "output.checkpoint_every=15")
    return out / "checkpoint.h5"


BAD_RESTARTS = [
    ("truncated", "is not a readable checkpoint"),
    ("random bytes", "is not a readable checkpoint"),
    ("empty", "is not a readable checkpoint"),
    ("case.count=5", "case.count: the checkpoint's scene has 1, this one 5"),
    ("case.grain_density=3000.0", "case.grain_density"),
    ('case.drag_law="stokes"', "case.drag_law"),
    ("time.t_end=0.03", "at or past time.t_end"),
]


@pytest.mark.parametrize("bad, message", BAD_RESTARTS)
def test_a_bad_restart_is_refused_before_any_work(bad, message, settling_checkpoint, tmp_path,
                                                  capsys):  # fmt: skip
    """Unreadable, of another scene, or with no time left: exit status 2, one line naming the
    reason, and the output folder untouched."""
    checkpoint, sets = settling_checkpoint, []
    if bad in ("truncated", "random bytes", "empty"):
        data = checkpoint.read_bytes()
        checkpoint = tmp_path / "bad.h5"
        content = {"truncated": data[: len(data) // 2], "random bytes": bytes(range(256)) * 64,
                   "empty": b""}[bad]  # fmt: skip
        checkpoint.write_bytes(content)
    else:
        sets = ["--set", bad]
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("the user's")
    with pytest.raises(SystemExit) as exit_status:
        _main("settling", out, *sets, "--restart", str(checkpoint))
    assert exit_status.value.code == 2
    error = capsys.readouterr().err
    assert "sparge: error: --restart: " in error and message in error, error
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]
    assert not list(tmp_path.glob("out.previous-*"))


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_the_quick_summary_is_the_same_on_1_and_2_ranks(name, quick_run, two_ranks):
    """Headline values included: a threshold that round-off could flip is reported as a fit
    with its uncertainty (the fluidised bed's u_mf)."""
    serial, parallel = (_summary(quick_run(name, launcher)[0]) for launcher in ((), two_ranks))
    assert sorted(parallel) == sorted(serial)
    printed = quick_run(name, two_ranks)[1].stdout
    assert printed.count("check:") == 1, printed[-2000:]  # rank 0 speaks for the run
    tolerances = RANK_TOLERANCES[name]
    for key, value in serial.items():
        if key in ("u_mf", "u_mf_pressure_drop"):
            error = 2 * np.hypot(serial[f"{key}_std"], parallel[f"{key}_std"])
            assert abs(parallel[key] - value) <= error, (key, parallel[key], value, error)
            continue
        rtol, atol = tolerances.get(key, (1e-9, 0))
        assert agree(parallel[key], value, rtol, atol), (key, parallel[key], value)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_the_demo_runs_as_a_notebook(name, quick_run, tmp_path, monkeypatch):
    """The demo made a notebook by jupytext and executed as it is (the options in SPARGE_ARGS,
    ``coupling.cli.demo_main``): it shows every figure it saves inline and writes the command
    line's outputs, with the same summary."""
    import shlex

    import jupytext
    import nbclient

    notebook = jupytext.read(DEMOS / f"{name}.py")
    out = tmp_path / name
    monkeypatch.setenv(
        "SPARGE_ARGS", shlex.join(["--quick", "--out", str(out), *EXPECTED[name][0]])
    )
    # a kernel of this Python, whatever kernels the machine has
    spec = tmp_path / "jupyter" / "kernels" / "sparge"
    spec.mkdir(parents=True)
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    (spec / "kernel.json").write_text(json.dumps({"argv": argv, "language": "python",
                                                  "display_name": "sparge"}))  # fmt: skip
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))
    client = nbclient.NotebookClient(notebook, timeout=600, kernel_name="sparge",
                                     resources={"metadata": {"path": str(tmp_path)}})  # fmt: skip
    client.execute()
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs]
    shown = sum("image/png" in o.get("data", {}) for o in outputs)
    printed = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    script, _ = quick_run(name)
    pngs = sorted(p.name for p in script.glob("*.png"))
    assert shown == len(pngs) > 0, (shown, pngs)
    assert "check:" in printed, printed[-2000:]
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in script.iterdir())
    same = [json.dumps(_summary(folder), sort_keys=True) for folder in (out, script)]
    assert same[0] == same[1]
