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
