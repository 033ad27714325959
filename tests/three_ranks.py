"""Runs a module's scenes on 3 (or other numbers of) ranks in a subprocess (3 are oversubscribed
on 2 cores: slow, the answers hold) and reads back the JSON it writes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest


def run_on_three_ranks(module: str, tmp_path: Path, *names: str) -> dict:
    """``mpiexec -n 3 python -m MODULE OUT.json NAMES``; its JSON (skips where the venv has no
    mpiexec)."""
    return run_on_ranks(3, module, tmp_path, *names)


def run_on_ranks(ranks: int, module: str, tmp_path: Path, *names: str) -> dict:
    """``mpiexec -n RANKS python -m MODULE OUT.json NAMES``; its JSON (skips where the venv has
    no mpiexec)."""
    mpiexec = Path(sys.executable).parent / "mpiexec"
    if not mpiexec.exists():
        pytest.skip("no mpiexec")
    out = tmp_path / f"ranks-{ranks}.json"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PMI", "MPI", "HYDRA"))}
    command = [str(mpiexec), "-n", str(ranks), sys.executable, "-m", module, str(out), *names]
    subprocess.run(command, check=True, env=env, timeout=1800)
    return json.loads(out.read_text())
