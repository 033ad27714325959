"""Ctrl-C stops a run cleanly, serially and on 2 ranks: within seconds, with one line, a
checkpoint the run can go on from and a status file that says so; the run that goes on ends
where the uninterrupted one ends."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

DEMO = str(Path(__file__).resolve().parents[1] / "demos" / "air_injection.py")
#: 200 steps of the default scene: long enough to be interrupted while stepping
SHORT = ["--set", "case.t_end=0.4", "--set", "output.grains=false"]


def _interrupted(out: Path, launcher=(), delay: float = 0.0):
    """Start the run, send SIGINT ``delay`` seconds after it started stepping, return (exit
    status, seconds to stop, stderr)."""
    command = [*launcher, sys.executable, DEMO, "--out", str(out), *SHORT]
    process = subprocess.Popen(command, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                               text=True)  # fmt: skip
    history = out / "history.csv"
    start = time.monotonic()
    while time.monotonic() - start < 120 and process.poll() is None:
        if history.is_file() and len(history.read_text().splitlines()) > 3:
            break
        time.sleep(0.1)
    time.sleep(delay)
    assert process.poll() is None, "the run ended before it could be interrupted"
    process.send_signal(signal.SIGINT)
    sent = time.monotonic()
    try:
        _, stderr = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail("the interrupted run hung")
    return process.returncode, time.monotonic() - sent, stderr


def _status(out: Path) -> dict:
    return json.loads((out / "status.json").read_text())


def test_ctrl_c_stops_with_a_checkpoint_and_the_run_goes_on_from_it(tmp_path):
    from coupling.checkpoint import read_metadata
    from coupling.outputs import read_history

    status, seconds, stderr = _interrupted(tmp_path / "stopped")
    assert status == 130 and seconds < 10, (status, seconds, stderr[-2000:])
    assert stderr.count("sparge: air_injection interrupted at step") == 1, stderr[-2000:]
    assert "Traceback" not in stderr
    state = _status(tmp_path / "stopped")
    assert state["state"] == "interrupted"
    checkpoint = Path(state["checkpoint"])
    steps = read_metadata(checkpoint)["steps_done"]
    assert 0 < steps < 200
    run = [sys.executable, DEMO, *SHORT]
    again = subprocess.run([*run, "--out", str(tmp_path / "again"), "--restart", str(checkpoint)],
                           capture_output=True, text=True, timeout=300)  # fmt: skip
    whole = subprocess.run([*run, "--out", str(tmp_path / "whole")], capture_output=True,
                           text=True, timeout=300)  # fmt: skip
    assert again.returncode == 0 and whole.returncode == 0, again.stderr[-2000:]
    assert _status(tmp_path / "again")["state"] == "completed"
    ours, theirs = (read_history(tmp_path / d / "history.csv") for d in ("again", "whole"))
    for key in theirs:
        assert (ours[key] == theirs[key]).all(), key
    summaries = [
        json.loads((tmp_path / d / "summary.json").read_text()) for d in ("again", "whole")
    ]
    for key, value in summaries[1].items():
        if key not in ("timings", "ranks"):
            assert summaries[0][key] == value, key


def test_ctrl_c_on_two_ranks_never_hangs(tmp_path, two_ranks):
    """10 interruptions of a 2-rank run under mpiexec, at different moments."""
    for attempt in range(10):
        out = tmp_path / f"try{attempt}"
        delay = 0.15 * attempt  # from the first steps to about 40 % of the run
        status, seconds, stderr = _interrupted(out, launcher=two_ranks, delay=delay)
        assert status == 130 and seconds < 15, (attempt, status, seconds, stderr[-2000:])
        assert stderr.count("interrupted at step") == 1, stderr[-2000:]
        assert _status(out)["state"] == "interrupted"


#: every step's fields and grains written, a checkpoint every 7 steps: a kill often lands in a write
WRITING = ["--set", "case.t_end=0.4", "--set", "output.fields_every=1",
           "--set", "output.checkpoint_every=7"]  # fmt: skip


def _killed(out: Path, delay: float, launcher=()) -> None:
    """Start the run and SIGKILL it (all its processes) ``delay`` s after it started stepping."""
    import os

    command = [*launcher, sys.executable, DEMO, "--out", str(out), *WRITING]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)  # fmt: skip
    start = time.monotonic()
    while time.monotonic() - start < 120 and process.poll() is None:
        if (out / "history.csv").is_file() and (out / "fields.xdmf").is_file():
            break
        time.sleep(0.05)
    time.sleep(delay)
    assert process.poll() is None, "the run ended before it could be killed"
    os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=30)


def _every_file_left_opens(out: Path) -> int:
    """Open every file a killed run left (temporary ones aside); return the snapshots listed."""
    import tomllib

    import h5py

    from coupling.checkpoint import read_metadata
    from coupling.outputs import read_fields, read_grains, read_history

    fields = read_fields(out)
    grains = read_grains(out)
    assert len(fields) >= 1 and len(grains) >= 1
    assert [s["time"] for s in fields] == sorted(s["time"] for s in fields)
    for snapshot in fields:
        assert snapshot["v"].shape[0] == snapshot["geometry"].shape[0]
    for path in [*out.glob("fields/*.h5"), *out.glob("grains/*.h5")]:
        if ".tmp" in path.name:  # the write a kill cut short
            continue
        with h5py.File(path, "r") as file:
            assert len(file) > 0, path
    listed = len(list(out.glob("fields/0*.h5")))
    assert listed - len(fields) in (0, 1), (listed, len(fields))  # one written, not yet listed
    history = read_history(out / "history.csv")
    assert len(history["t"]) >= 1 and np.all(np.diff(history["t"]) > 0)
    tomllib.loads((out / "scene.toml").read_text())
    assert json.loads((out / "status.json").read_text())["state"] == "running"
    if (out / "checkpoint.h5").is_file():
        from mpi4py import MPI

        assert read_metadata(out / "checkpoint.h5", MPI.COMM_SELF)["steps_done"] > 0
    return len(fields)


@pytest.mark.parametrize("ranks", [1, 2])
def test_a_kill_at_any_moment_leaves_every_earlier_snapshot_readable(ranks, tmp_path, request):
    """10 SIGKILLs at random moments of a run writing fields, grains and checkpoints, serially
    and of every process of a 2-rank run: every file left opens, every snapshot listed reads."""
    launcher = () if ranks == 1 else request.getfixturevalue("two_ranks")
    delays = np.random.default_rng(19 + ranks).uniform(0.0, 2.5, 10)
    listed = []
    for attempt, delay in enumerate(delays):
        out = tmp_path / f"try{attempt}"
        _killed(out, delay, launcher)
        listed.append(_every_file_left_opens(out))
    assert max(listed) > min(listed)  # killed at different moments
