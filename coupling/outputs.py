"""What a run writes into its folder, and the object that demos write through.

Files in a run folder:
    scene.toml      the effective scene (every key, defaults included)
    history.csv     one row per output step of named scalar diagnostics (SI units)
    summary.json    named results of the run, with the timing table (s)
    fields.xdmf/.h5 fluid fields at the snapshot times, for ParaView (XDMF + HDF5)
    grains.h5/.xdmf grain centres, radii (m), velocities (m/s) per snapshot, for ParaView
                    (open grains.xdmf, apply the Glyph filter scaled by 'radius')
    *.png           snapshots

An existing non-empty folder is never written into: it is moved aside first (to
``DIR.previous-YYYYmmdd-HHMMSS``), so nothing already on disk is lost.
"""

import csv
import gc
import json
import logging
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from coupling.scene import Scene, save_scene
from coupling.timing import Progress, Timers

log = logging.getLogger("sparge")


def prepare_folder(path: str | Path, comm: MPI.Comm = MPI.COMM_WORLD) -> Path:
    """Create ``path`` for a new run; an existing non-empty one is moved aside (collective)."""
    path = Path(path)
    moved = None
    comm.barrier()  # no rank may still be reading what is about to move
    if comm.rank == 0:
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            stamp = time.strftime("%Y%m%d-%H%M%S")
            moved = path.with_name(f"{path.name}.previous-{stamp}")
            n = 1
            while moved.exists():
                moved = path.with_name(f"{path.name}.previous-{stamp}-{n}")
                n += 1
            path.rename(moved)
        path.mkdir(parents=True, exist_ok=True)
    moved = comm.bcast(moved, root=0)
    if moved is not None:
        log.warning("output folder %s existed: moved it to %s", path, moved)
    comm.barrier()
    return path


class History:
    """history.csv: columns fixed by the first row; written and flushed by rank 0."""

    def __init__(self, path: Path, comm: MPI.Comm):
        self.path = path
        self.comm = comm
        self.columns: list[str] | None = None
        self._file = None
        self._writer = None

    def record(self, step: int, t: float, **scalars) -> None:
        row = {"step": int(step), "t": float(t)}
        row.update({k: float(v) for k, v in scalars.items()})
        if self.columns is None:
            self.columns = list(row)
            if self.comm.rank == 0:
                self._file = open(self.path, "w", newline="")  # noqa: SIM115 (kept open)
                self._writer = csv.writer(self._file)
                self._writer.writerow(self.columns)
        elif list(row) != self.columns:
            raise ValueError(
                f"history row keys {list(row)} differ from the first row's {self.columns}"
            )
        if self._writer is not None:
            self._writer.writerow([repr(row[c]) for c in self.columns])
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def read_history(path: str | Path) -> dict[str, np.ndarray]:
    """history.csv as one float array per column."""
    with open(path, newline="") as file:
        rows = list(csv.reader(file))
    header, values = rows[0], np.array(rows[1:], dtype=float).reshape(-1, len(rows[0]))
    return {name: values[:, i] for i, name in enumerate(header)}


class GrainWriter:
    """grains.h5 with one group per snapshot and an XDMF wrapper; rank 0 writes.

    Grains are replicated on every rank, so rank 0 holds them all.
    """

    def __init__(self, path: Path, comm: MPI.Comm):
        self.path = path
        self.comm = comm
        self.snapshots: list[tuple[float, str, int, int, list]] = []

    def write(self, t: float, x: np.ndarray, r: np.ndarray, **arrays: np.ndarray) -> None:
        """Store grain centres ``x`` (n, dim), radii ``r`` (n,) and named per-grain arrays."""
        if self.comm.rank != 0:
            return
        import h5py

        x = np.ascontiguousarray(x, dtype=float)
        n, dim = x.shape
        name = f"snapshot_{len(self.snapshots):06d}"
        with h5py.File(self.path, "a") as file:
            group = file.create_group(name)
            group.attrs["time"] = t
            group.attrs["time_units"] = "s"
            group.create_dataset("x", data=x).attrs["units"] = "m"
            group.create_dataset("radius", data=np.asarray(r, dtype=float)).attrs["units"] = "m"
            for key, value in arrays.items():
                group.create_dataset(key, data=np.asarray(value))
        shapes = [(key, np.shape(value)) for key, value in arrays.items()]
        self.snapshots.append((t, name, n, dim, shapes))
        self._write_xdmf()

    def _write_xdmf(self) -> None:
        h5 = self.path.name
        grids = []
        for t, name, n, dim, shapes in self.snapshots:
            attrs = [("radius", "Scalar", (n,))]
            for key, shape in shapes:
                kind = "Vector" if len(shape) == 2 and shape[1] in (2, 3) else "Scalar"
                attrs.append((key, kind, shape))
            attr_xml = "".join(
                f'<Attribute Name="{key}" AttributeType="{kind}" Center="Node">'
                f'<DataItem Dimensions="{" ".join(map(str, shape))}" Format="HDF">'
                f"{h5}:/{name}/{key}</DataItem></Attribute>"
                for key, kind, shape in attrs
            )
            grids.append(
                f'<Grid Name="{name}" GridType="Uniform"><Time Value="{t!r}"/>'
                f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>'
                f'<Geometry GeometryType="{"XY" if dim == 2 else "XYZ"}">'
                f'<DataItem Dimensions="{n} {dim}" Format="HDF">{h5}:/{name}/x</DataItem>'
                f"</Geometry>{attr_xml}</Grid>"
            )
        xml = (
            '<?xml version="1.0"?>\n<Xdmf Version="3.0"><Domain>'
            '<Grid Name="grains" GridType="Collection" CollectionType="Temporal">'
            + "\n".join(grids)
            + "</Grid></Domain></Xdmf>\n"
        )
        temporary = self.path.with_suffix(".xdmf.tmp")
        temporary.write_text(xml)
        os.replace(temporary, self.path.with_suffix(".xdmf"))


def read_grains(path: str | Path) -> list[dict[str, np.ndarray]]:
    """Every snapshot of grains.h5: dicts of arrays with their 'time'."""
    import h5py

    out = []
    with h5py.File(path, "r") as file:
        for name in sorted(file):
            group = file[name]
            snapshot = {key: group[key][()] for key in group}
            snapshot["time"] = float(group.attrs["time"])
            out.append(snapshot)
    return out


class FieldWriter:
    """fields.xdmf/.h5: P1 dolfinx Functions at snapshot times (collective).

    The file is closed after each snapshot (and opened again to append the next), so that a
    run killed between snapshots leaves every snapshot written readable; a kill during a
    snapshot's write can still leave the file unreadable (dolfinx's XDMF/HDF5 pair is not
    written atomically). A new mesh (after remeshing) starts a new file ``fields_N.xdmf``.
    """

    def __init__(self, folder: Path, comm: MPI.Comm):
        self.folder = folder
        self.comm = comm
        self._path = None
        self._mesh = None
        self._count = 0

    def write(self, t: float, functions) -> None:
        import dolfinx.io

        mesh = functions[0].function_space.mesh
        mode = "a"
        if mesh is not self._mesh:
            stem = "fields" if self._count == 0 else f"fields_{self._count}"
            self._path = self.folder / f"{stem}.xdmf"
            self._mesh, mode = mesh, "w"
            self._count += 1
        with dolfinx.io.XDMFFile(self.comm, str(self._path), mode) as file:
            if mode == "w":
                file.write_mesh(mesh)
            for function in functions:
                file.write_function(function, t)

    def close(self) -> None:
        """Nothing is left open between snapshots."""


class Run:
    """A run folder and everything a demo writes through, with timers and progress.

    Args:
        scene: the effective scene (written to scene.toml at once).
        out: the run folder (an existing non-empty one is moved aside).
        comm: the communicator of the run.
    """

    def __init__(self, scene: Scene, out: str | Path, comm: MPI.Comm = MPI.COMM_WORLD):
        self.scene = scene
        self.comm = comm
        self.out = prepare_folder(out, comm)
        #: a checkpoint to continue from (set by the demo command line's ``--restart``)
        self.restart_from: Path | None = None
        if comm.rank == 0:
            save_scene(scene, self.out / "scene.toml")
        self.timer = Timers()
        self.history = History(self.out / "history.csv", comm)
        self.grain_writer = GrainWriter(self.out / "grains.h5", comm)
        self.field_writer = FieldWriter(self.out, comm)
        self._progress: Progress | None = None
        self.png_written: list[str] = []
        self.set_status("running")

    def set_status(self, state: str, **details) -> None:
        """Write ``status.json``, atomically (rank 0): ``state`` ("running", "completed",
        "failed", "interrupted"), the time it was written and ``details`` (a failure's reason,
        the step and time reached, the checkpoint to go on from). A folder whose status still
        says "running" after its run ended was killed."""
        if self.comm.rank != 0:
            return
        record = {"state": state, "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        record |= {key: _json_ready(value) for key, value in details.items()}
        temporary = self.out / "status.json.tmp"
        temporary.write_text(json.dumps(record, indent=2) + "\n")
        os.replace(temporary, self.out / "status.json")

    def progress(self, t: float, **postfix) -> None:
        """Advance the rank-0 progress bar to simulated time ``t`` (s)."""
        if self._progress is None:
            self._progress = Progress(self.scene.time.t_end, self.comm, desc=self.scene.name)
        self._progress.update(t, **postfix)

    def record(self, step: int, t: float, **scalars) -> None:
        """Add a row to history.csv (global scalars: the same on every rank)."""
        self.history.record(step, t, **scalars)

    def write_fields(self, t: float, functions) -> None:
        """Write P1 Functions (named) to fields.xdmf at time ``t`` (collective)."""
        if self.scene.output.fields:
            with self.timer("output"):
                self.field_writer.write(t, functions)

    def write_grains(self, t: float, x, r, **arrays) -> None:
        """Write grain centres, radii and per-grain arrays (v, omega, ...) at time ``t``."""
        if self.scene.output.grains:
            with self.timer("output"):
                self.grain_writer.write(t, x, r, **arrays)

    def save_png(self, name: str, figure) -> None:
        """Save a matplotlib figure as NAME.png (rank 0; in a notebook also shown) and close it."""
        import matplotlib.pyplot as plt

        if self.comm.rank == 0:
            figure.savefig(self.out / f"{name}.png", dpi=110, bbox_inches="tight")
            self.png_written.append(f"{name}.png")
            if "ipykernel" in sys.modules:
                from IPython.display import display

                display(figure)
        plt.close(figure)

    def finish(self, summary: dict) -> dict:
        """Write summary.json (with timings), close files, log the timing table (collective)."""
        # whatever the run left in reference cycles (a demo's first plot keeps its frames in
        # matplotlib's caught exceptions) is freed here, at the same point on every rank:
        # PETSc objects must be destroyed collectively
        gc.collect()
        if self._progress is not None:
            self._progress.close()
        self.history.close()
        self.field_writer.close()
        timings = self.timer.summary(self.comm)
        table = self.timer.table(self.comm)
        full = dict(summary)
        full["timings"] = timings
        full["ranks"] = self.comm.size
        if self.comm.rank == 0:
            (self.out / "summary.json").write_text(
                json.dumps(_json_ready(full), indent=2, allow_nan=True) + "\n"
            )
            log.info("timings (s, max over ranks):\n%s", table)
            log.info("outputs in %s", self.out.resolve())
        failure = full.get("failure") or ""
        self.set_status("failed" if failure else "completed", reason=failure)
        self.comm.barrier()
        return full


def _json_ready(value):
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else value
    if isinstance(value, Path):
        return str(value)
    return value
