"""What a run writes into its folder, and the object that demos write through.

Files in a run folder:
    scene.toml      the effective scene (every key, defaults included)
    history.csv     one row per output step of named scalar diagnostics (SI units)
    summary.json    named results of the run, with the timing table (s)
    fields.xdmf     fluid fields at the snapshot times, for ParaView: one HDF5 file per
                    snapshot in fields/ (and one per mesh), written whole before it is listed
    grains.xdmf     grain centres, radii (m), velocities (m/s) per snapshot, for ParaView
                    (apply the Glyph filter scaled by 'radius'): one HDF5 file per snapshot
                    in grains/ (``read_grains``)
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
from xml.etree import ElementTree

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
    """history.csv as one float array per column (a last row cut short by a kill is left out);
    {} for a run that stopped before its first row (no file)."""
    if not Path(path).exists():
        return {}
    text = Path(path).read_text()
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    rows = list(csv.reader(text.splitlines()))
    if not rows:  # killed before its header was flushed
        return {}
    header, values = rows[0], np.array(rows[1:], dtype=float).reshape(-1, len(rows[0]))
    return {name: values[:, i] for i, name in enumerate(header)}


def _write_text_atomically(path: Path, text: str) -> None:
    """Readers, and a run killed at any moment, see the old text or the new, never part."""
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(text)
    os.replace(temporary, path)


def _temporal_xdmf(name: str, grids: list[str]) -> str:
    return (
        '<?xml version="1.0"?>\n<Xdmf Version="3.0"><Domain>'
        f'<Grid Name="{name}" GridType="Collection" CollectionType="Temporal">\n'
        + "\n".join(grids)
        + "\n</Grid></Domain></Xdmf>\n"
    )


class GrainWriter:
    """grains/NNNNNN.h5, one HDF5 file per snapshot, and grains.xdmf, their temporal collection.
    Replicated grains: rank 0 holds them all and writes. Distributed grains
    (``distributed=True``): rank 0 makes the file, then each rank writes its own rows in turn
    (rank order; the global ids in ``id``): the bed is never gathered on one rank.

    Each snapshot file is written under a temporary name and renamed when complete, and the
    XDMF is rewritten (atomically) after it: a run killed at any moment leaves every earlier
    snapshot readable and listed.
    """

    def __init__(self, folder: Path, comm: MPI.Comm):
        self.folder = folder / "grains"
        self.xdmf = folder / "grains.xdmf"
        self.comm = comm
        self.grids: list[str] = []

    def write(
        self, t: float, x: np.ndarray, r: np.ndarray, distributed: bool = False,
        **arrays: np.ndarray,
    ) -> None:  # fmt: skip
        """Store grain centres ``x`` (n, dim), radii ``r`` (n,) and named per-grain arrays
        (this rank's rows with ``distributed``; collective then)."""
        import h5py

        from coupling.checkpoint import row_layout, write_rows_in_turn

        comm = self.comm
        data = {"x": np.ascontiguousarray(x, dtype=float), "radius": np.asarray(r, dtype=float)}
        data |= {key: np.asarray(value) for key, value in arrays.items()}
        distributed = distributed and comm.size > 1
        if distributed:
            layout = row_layout(comm, data)
            counts = layout["x"][0]
        else:
            counts = [data["x"].shape[0]]
        if comm.rank != 0 and not distributed:
            return
        n, dim = sum(counts), data["x"].shape[1]
        name = f"{len(self.grids):06d}.h5"
        temporary = self.folder / (name + ".tmp")
        if comm.rank == 0:
            self.folder.mkdir(exist_ok=True)
            with h5py.File(temporary, "w") as file:
                file.attrs["time"] = t
                file.attrs["time_units"] = "s"
                for key, value in data.items():
                    file.create_dataset(key, shape=(n, *value.shape[1:]), dtype=value.dtype)
                file["x"].attrs["units"] = file["radius"].attrs["units"] = "m"
                if not distributed:
                    for key, value in data.items():
                        file[key][...] = value
        if distributed:
            write_rows_in_turn(comm, temporary, "/", data, layout)
            if comm.rank != 0:
                self.grids.append("")  # (the count of snapshots, kept on every rank)
                return
        os.replace(temporary, self.folder / name)
        h5 = f"{self.folder.name}/{name}"
        attributes = [("radius", "Scalar", (n,))]
        for key, value in arrays.items():
            shape = (n, *np.shape(value)[1:])
            kind = "Vector" if len(shape) == 2 and shape[1] in (2, 3) else "Scalar"
            attributes.append((key, kind, shape))
        attribute_xml = "".join(
            f'<Attribute Name="{key}" AttributeType="{kind}" Center="Node">'
            f'<DataItem Dimensions="{" ".join(map(str, shape))}" Format="HDF">'
            f"{h5}:/{key}</DataItem></Attribute>"
            for key, kind, shape in attributes
        )
        self.grids.append(
            f'<Grid Name="grains" GridType="Uniform"><Time Value="{t!r}"/>'
            f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>'
            f'<Geometry GeometryType="{"XY" if dim == 2 else "XYZ"}">'
            f'<DataItem Dimensions="{n} {dim}" Format="HDF">{h5}:/x</DataItem>'
            f"</Geometry>{attribute_xml}</Grid>"
        )
        _write_text_atomically(self.xdmf, _temporal_xdmf("grains", self.grids))


def read_grains(path: str | Path) -> list[dict[str, np.ndarray]]:
    """Every grain snapshot of a run, in time order: dicts of arrays with their 'time'.

    ``path``: the run folder, its ``grains.xdmf`` or its ``grains`` folder (a single
    ``grains.h5`` with one group per snapshot, as older runs wrote, is read as well).
    """
    import h5py

    path = Path(path)
    if path.suffix == ".h5":
        with h5py.File(path, "r") as file:
            return [_snapshot(file[name]) for name in sorted(file)]
    folder = path.parent / "grains" if path.suffix == ".xdmf" else path
    if (folder / "grains").is_dir():
        folder = folder / "grains"
    out = []
    for snapshot in sorted(folder.glob("[0-9]*.h5")):
        with h5py.File(snapshot, "r") as file:
            out.append(_snapshot(file))
    return out


def _snapshot(group) -> dict:
    snapshot = {key: group[key][()] for key in group}
    snapshot["time"] = float(group.attrs["time"])
    return snapshot


def read_fields(path: str | Path) -> list[dict[str, np.ndarray]]:
    """Every field snapshot that a run's ``fields.xdmf`` lists, in time order: dicts with the
    mesh's ``geometry`` (nodes, 3 in 2D as well), ``topology`` (cells, nodes per cell), each
    function's nodal values by name (P1, in the geometry's node order) and the ``time``.

    ``path``: the run folder or its ``fields.xdmf``.
    """
    import h5py

    path = Path(path)
    xdmf = path / "fields.xdmf" if path.is_dir() else path
    root = ElementTree.parse(xdmf).getroot()
    files: dict[str, h5py.File] = {}

    def data(item):
        name, dataset = item.text.strip().split(":", 1)
        if name not in files:
            files[name] = h5py.File(xdmf.parent / name, "r")
        return files[name][dataset][()]

    out = []
    try:
        for grid in root.iter("Grid"):
            if grid.get("GridType") != "Uniform":
                continue
            snapshot = {"time": float(grid.find("Time").get("Value"))}
            snapshot["topology"] = data(grid.find("Topology/DataItem"))
            snapshot["geometry"] = data(grid.find("Geometry/DataItem"))
            for attribute in grid.iter("Attribute"):
                snapshot[attribute.get("Name")] = data(attribute.find("DataItem"))
            out.append(snapshot)
    finally:
        for file in files.values():
            file.close()
    return out


class FieldWriter:
    """fields/NNNNNN.h5, one HDF5 file per snapshot of P1 dolfinx Functions, fields/mesh_K.h5,
    one per mesh, and fields.xdmf, their temporal collection (collective).

    dolfinx writes each file under a temporary name; once every rank has closed it, rank 0
    renames it and rewrites fields.xdmf (atomically) to list it: a run killed at any moment
    leaves every earlier snapshot readable and listed. After remeshing, the later snapshots
    name the new mesh's file.
    """

    def __init__(self, folder: Path, comm: MPI.Comm):
        self.folder = folder / "fields"
        self.xdmf = folder / "fields.xdmf"
        self.comm = comm
        self._mesh = None
        self._mesh_xml = ""
        self._meshes = self._snapshots = 0
        self.grids: list[str] = []  # rank 0's

    def write(self, t: float, functions) -> None:
        mesh = functions[0].function_space.mesh
        if self.comm.rank == 0:
            self.folder.mkdir(exist_ok=True)
        self.comm.barrier()
        if mesh is not self._mesh:
            name = f"mesh_{self._meshes}"
            grid = self._write(name, lambda file: file.write_mesh(mesh))
            if grid is not None:
                self._mesh_xml = "".join(
                    ElementTree.tostring(part, encoding="unicode")
                    for part in grid.find("Domain/Grid")
                    if part.tag in ("Topology", "Geometry")
                )
            self._mesh, self._meshes = mesh, self._meshes + 1

        def write_functions(file):
            import dolfinx.log

            level = dolfinx.log.get_log_level()
            dolfinx.log.set_log_level(dolfinx.log.LogLevel.ERROR)  # "no mesh in this file"
            try:
                for function in functions:
                    file.write_function(function, t)
            finally:
                dolfinx.log.set_log_level(level)

        grid = self._write(f"{self._snapshots:06d}", write_functions)
        self._snapshots += 1
        if grid is not None:
            attributes = "".join(
                ElementTree.tostring(a, encoding="unicode") for a in grid.iter("Attribute")
            )
            self.grids.append(
                f'<Grid Name="fields" GridType="Uniform"><Time Value="{t!r}"/>'
                f"{self._mesh_xml}{attributes}</Grid>"
            )
            _write_text_atomically(self.xdmf, _temporal_xdmf("fields", self.grids))
        self.comm.barrier()

    def _write(self, name: str, content):
        """Write ``content`` into fields/NAME.h5 (through a temporary XDMF/HDF5 pair, renamed
        when complete); returns (on rank 0, None elsewhere) the XDMF tree with its data paths
        relative to the run folder."""
        import dolfinx.io

        temporary = self.folder / f"{name}.tmp.xdmf"
        with dolfinx.io.XDMFFile(self.comm, str(temporary), "w") as file:
            content(file)
        self.comm.barrier()
        tree = None
        if self.comm.rank == 0:
            tree = ElementTree.parse(temporary).getroot()
            for item in tree.iter("DataItem"):
                item.text = item.text.strip().replace(
                    f"{name}.tmp.h5:", f"{self.folder.name}/{name}.h5:"
                )
            os.replace(temporary.with_suffix(".h5"), self.folder / f"{name}.h5")
            temporary.unlink()
        return tree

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
        self.grain_writer = GrainWriter(self.out, comm)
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
        _write_text_atomically(self.out / "status.json", json.dumps(record, indent=2) + "\n")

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

    def write_grains(self, t: float, x, r, distributed: bool = False, **arrays) -> None:
        """Write grain centres, radii and per-grain arrays (v, omega, ...) at time ``t``
        (``distributed``: this rank's grains; collective)."""
        if self.scene.output.grains:
            with self.timer("output"):
                self.grain_writer.write(t, x, r, distributed, **arrays)

    def save_png(self, name: str, figure, show: bool = True) -> None:
        """Save a matplotlib figure as NAME.png (rank 0; in a notebook also shown, unless
        ``show`` is False: an animation's frames) and close it."""
        import matplotlib.pyplot as plt

        if self.comm.rank == 0:
            figure.savefig(self.out / f"{name}.png", dpi=110, bbox_inches="tight")
            self.png_written.append(f"{name}.png")
            # the file written, whatever matplotlib's backend
            if show and "ipykernel" in sys.modules:
                from IPython.display import Image, display

                display(Image(filename=str(self.out / f"{name}.png")))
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
