"""Bed files (``grains.bed_file``): a deposit made once and read by every later run of the same
bed; a file made for another bed, or a damaged one, is refused before any work on every rank,
naming the setting; a bed file is never overwritten."""

import json
from pathlib import Path

import pytest
from mpi4py import MPI
from rank_agreement import RANK_TOLERANCES, agree

from coupling.cli import demo_main
from coupling.scenes import air_injection


def _run(out: Path, bed: Path, *sets, comm=MPI.COMM_WORLD):
    argv = ["--quick", "--out", str(out), "--set", f'case.bed_file="{bed}"']
    for item in sets:
        argv += ["--set", item]
    return demo_main(air_injection.Case, air_injection.build_scene, air_injection.simulate,
                     argv=argv, comm=comm)  # fmt: skip


def _shared(path_factory) -> Path:
    comm = MPI.COMM_WORLD
    return Path(comm.bcast(str(path_factory.mktemp("bed")) if comm.rank == 0 else None))


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """The quick air injection run that made its bed file: (bed file, its bytes, summary)."""
    folder = _shared(tmp_path_factory)
    bed = folder / "beds" / "quick.h5"
    summary = _run(folder / "first", bed)
    return bed, bed.read_bytes(), summary


def _without_timings(summary: dict) -> str:
    return json.dumps({k: v for k, v in summary.items() if k != "timings"}, sort_keys=True)


@pytest.mark.mpi
def test_a_later_run_reads_the_bed_instead_of_depositing_it(made, mpi_tmp_path, monkeypatch):
    """The second run makes no deposit (it would raise) and gives the first run's summary bit
    for bit; the file is not written again."""
    import grains.generation

    bed, data, first = made

    def no_deposit(*args, **kwargs):
        raise AssertionError("deposited again")

    monkeypatch.setattr(grains.generation, "deposit", no_deposit)
    again = _run(mpi_tmp_path / "again", bed)
    if MPI.COMM_WORLD.size == 1:
        assert _without_timings(again) == _without_timings(first)
    else:  # two 2-rank runs agree to round-off only (the fluid's parallel sums)
        tolerances = RANK_TOLERANCES["air_injection"]
        for key, value in first.items():
            if key != "timings":
                rtol, atol = tolerances.get(key, (1e-9, 0))
                assert agree(again[key], value, rtol, atol), (key, again[key], value)
    assert bed.read_bytes() == data
    assert not [p for p in bed.parent.iterdir() if p.name != bed.name]  # no temporary left


def test_the_bed_read_is_the_bed_deposited(tmp_path):
    """The grains read from a bed file are the deposit's, bit for bit."""
    import dataclasses

    from coupling.build import generate_grains

    scene = air_injection.build_scene(air_injection.Case(bed_file=str(tmp_path / "b.h5")), True)
    made, read = generate_grains(scene), generate_grains(scene)
    for name in ("x", "v", "omega", "r", "m", "inertia", "material", "fixed"):
        assert (getattr(made, name) == getattr(read, name)).all(), name
    assert dataclasses.asdict(scene.grains.generation)["bed_file"] == str(tmp_path / "b.h5")


def _refused(out: Path, bed: Path, sets, capsys, comm=MPI.COMM_WORLD) -> list[str]:
    if comm.rank == 0:
        out.mkdir(parents=True)
        (out / "mine.txt").write_text("the user's")
    comm.barrier()
    with pytest.raises(SystemExit) as status:
        _run(out, bed, *sets, comm=comm)
    assert status.value.code == 2
    comm.barrier()
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]
    assert not list(out.parent.glob(out.name + ".previous-*"))
    return [line for line in capsys.readouterr().err.splitlines() if "error" in line.lower()]


OTHER_BEDS = [
    (["case.seed=1"], "grains.generation.seed = 0; this scene has grains.generation.seed = 1"),
    (["case.polydispersity=0.05"], "grains.generation.radius_min"),
    (["case.width=0.07"], "box.upper"),
    (["case.friction=0.5"], "grains.contact.friction"),
    (["case.grain_density=1100.0"], "grains.material.density"),
]


@pytest.mark.mpi
@pytest.mark.parametrize(("sets", "message"), OTHER_BEDS)
def test_a_bed_file_of_another_bed_is_refused_naming_the_setting(sets, message, made,
                                                                 mpi_tmp_path, capsys):  # fmt: skip
    bed, data, _ = made
    errors = _refused(mpi_tmp_path / "out", bed, sets, capsys)
    expected = 1 if MPI.COMM_WORLD.rank == 0 else 0
    assert len(errors) == expected, errors
    assert all(e.startswith("sparge: error: grains.generation.bed_file: ") for e in errors)
    assert all(message in e for e in errors), errors
    assert bed.read_bytes() == data  # never overwritten


@pytest.mark.parametrize("damage", ["truncated", "random bytes", "empty", "another HDF5 file"])
def test_a_damaged_bed_file_is_refused(damage, made, tmp_path, capsys):
    import h5py

    _, data, _ = made
    bed = tmp_path / "bed.h5"
    if damage == "another HDF5 file":
        with h5py.File(bed, "w") as file:
            file["x"] = [1.0]
    else:
        content = {"truncated": data[: len(data) // 2], "random bytes": bytes(range(256)) * 64,
                   "empty": b""}[damage]  # fmt: skip
        bed.write_bytes(content)
    before = bed.read_bytes()
    errors = _refused(tmp_path / "out", bed, [], capsys, comm=MPI.COMM_SELF)
    assert len(errors) == 1 and "grains.generation.bed_file: " in errors[0], errors
    assert "not a readable bed file" in errors[0] or "not a bed file" in errors[0], errors
    assert bed.read_bytes() == before


def test_writing_never_replaces_a_file(tmp_path):
    """Two runs making the same bed at once: the second finds the name taken and writes
    nothing."""
    import numpy as np

    from grains.bed_file import read_bed, write_bed

    settings = {"dim": 2, "grains.generation.count": 2}
    x, r, material = np.zeros((2, 2)), np.ones(2), np.zeros(2, int)
    assert write_bed(tmp_path / "bed.h5", x, r, material, settings)
    assert not write_bed(tmp_path / "bed.h5", x + 1, r, material, settings)
    assert (read_bed(tmp_path / "bed.h5", settings)[0] == 0).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bed.h5"]
