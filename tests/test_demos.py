"""Every demo runs as a user runs it, ``python demos/NAME.py --quick`` in a subprocess: it
exits cleanly, writes its summary, history and figures, and prints its closing check."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

DEMOS = Path(__file__).resolve().parents[1] / "demos"

#: demo -> (extra arguments, files it writes, summary keys it reports)
EXPECTED = {
    "air_injection": (
        [],
        ["snapshot_t0.png", "gas_volumes.png", "fields.xdmf", "grains.xdmf"],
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
    "dam_break": ([], ["front_and_height.png"], ["front", "column_height", "water_drift"]),
    "column_collapse": (
        [],
        ["grains_t0.000.png", "grains_final.png", "spreading.png", "grains.xdmf"],
        ["runout", "final_height"],
    ),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_demo_runs_quick_from_the_command_line(name, tmp_path):
    extra, files, keys = EXPECTED[name]
    out = tmp_path / name
    command = [sys.executable, str(DEMOS / f"{name}.py"), "--quick", "--out", str(out), *extra]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "check:" in done.stdout, done.stdout[-2000:]
    for file in ["summary.json", "history.csv", "scene.toml", *files]:
        assert (out / file).is_file(), file
    assert json.loads((out / "status.json").read_text())["state"] == "completed"
    summary = json.loads((out / "summary.json").read_text())
    for key in keys:
        assert key in summary, key
    if name == "settling":
        assert summary["terminal_velocity"] > 0.5 * summary["drag_law_terminal_velocity"]
    if name in ("air_injection", "rayleigh_taylor", "dam_break"):  # conservation checks
        assert "FAILS" not in done.stdout and "holds" in done.stdout, done.stdout[-2000:]


def test_a_two_rank_run_logs_each_message_once(tmp_path):
    """``mpiexec -n 2`` of the quick air injection: no line from rank 1 (every message is
    collective there), the contact summaries as many as serially."""
    import shutil

    mpiexec = Path(sys.executable).parent / "mpiexec"
    mpiexec = str(mpiexec) if mpiexec.exists() else shutil.which("mpiexec")
    if mpiexec is None:
        pytest.skip("no mpiexec")
    demo = str(DEMOS / "air_injection.py")

    def stderr(*launcher, out):
        command = [*launcher, sys.executable, demo, "--quick", "--out", str(tmp_path / out)]
        done = subprocess.run(command, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
        return done.stderr

    serial, parallel = stderr(out="serial"), stderr(mpiexec, "-n", "2", out="parallel")
    assert "[rank 1]" not in parallel, parallel[-2000:]
    assert parallel.count("contacts: Gauss-Seidel") == serial.count("contacts: Gauss-Seidel") > 0


#: demo -> (its quick run's checkpoint period, in steps: the last checkpoint before t_end)
CHECKPOINT_EVERY = {
    "air_injection": 7,
    "settling": 15,
    "fluidized_bed": 100,
    "rayleigh_taylor": 3,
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
            assert again[key] == value, key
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
