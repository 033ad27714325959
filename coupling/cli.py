"""The command line shared by every demo, the same under ``mpiexec -n N``.

    python demos/NAME.py [--quick] [--out DIR] [--set dotted.key=value ...]
                         [--scene FILE.toml] [--print-scene] [--restart CHECKPOINT.h5]

A demo supplies its ``Case`` dataclass (its physical parameters), ``build_scene(case, quick)``
that derives the whole scene from the case, and ``simulate(scene, run) -> summary``. ``--set
case.X=...`` changes the case before the scene is derived from it; any other ``--set`` changes
the derived scene afterwards. ``--scene FILE.toml`` takes a saved scene as it is (``--set``
still applies). Values use TOML syntax: ``1e-3``, ``true``, ``[0.1, 0.2]``, ``"text"``;
``none`` removes a key (an optional section or value). ``--restart`` goes on from a checkpoint
of the same scene (``output.checkpoint_every``; copied into the new run folder as
``restart.h5``): ``CoupledSimulation.run`` finds it as ``run.restart_from``.
"""

import argparse
import logging
import os
import shlex
import shutil
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from mpi4py import MPI

from coupling.build import check_bed_file
from coupling.config_io import (
    SceneError,
    from_dict,
    get_dotted,
    loads_toml,
    parse_value,
    set_dotted,
    to_dict,
)
from coupling.events import RunInterrupted
from coupling.outputs import Run, read_history
from coupling.restarts import RestartError, check_restart
from coupling.scene import Scene, scene_from_dict, scene_to_dict, scene_to_toml

log = logging.getLogger("sparge")


def parser(description: str | None = None) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="the small CI-sized version of the scene")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: out/NAME)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change one scene value, e.g. --set time.dt=5e-4 --set case.width=0.05",
    )
    p.add_argument("--scene", type=Path, default=None, help="run a saved scene (TOML)")
    p.add_argument(
        "--print-scene", action="store_true", help="print the effective scene as TOML and exit"
    )
    p.add_argument(
        "--restart",
        type=Path,
        default=None,
        metavar="CHECKPOINT.h5",
        help="go on from a checkpoint of the same scene (see output.checkpoint_every)",
    )
    return p


def _split_sets(sets: Sequence[str]) -> list[tuple[str, object]]:
    pairs = []
    for item in sets:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SceneError(f"--set {item!r}: expected dotted.key=value")
        pairs.append((key.strip(), parse_value(value.strip())))
    return pairs


def make_scene(
    case_type: type,
    build_scene: Callable[[object, bool], Scene],
    *,
    quick: bool = False,
    scene_file: Path | None = None,
    sets: Sequence[str] = (),
) -> Scene:
    """The effective scene of a demo run (validated; raises SceneError naming the field)."""
    pairs = _split_sets(sets)
    if scene_file is not None:
        if quick:
            raise SceneError("--quick: cannot be combined with --scene (the file is the scene)")
        if not scene_file.is_file():
            raise SceneError(f"--scene: {str(scene_file)!r} does not exist")
        data = loads_toml(scene_file.read_text())
        for key, value in pairs:
            set_dotted(data, key, value)
        return _checked(scene_from_dict(data, case_type))
    case_data = to_dict(case_type())
    for key, value in pairs:
        if key.startswith("case."):
            set_dotted(case_data, key.removeprefix("case."), value)
    case = from_dict(case_type, case_data, "case")
    try:
        scene = build_scene(case, quick)
    except SceneError:
        raise
    except ValueError as error:
        raise SceneError(str(error)) from error
    others = [(k, v) for k, v in pairs if not k.startswith("case.")]
    if others:
        data = scene_to_dict(scene)
        for key, value in others:
            built = get_dotted(data, key)
            if built is not None and built != value:
                # the scene records the case as given: say which derived value it no longer
                # follows
                log.warning(
                    "--set %s=%r replaces %r, the value built from the case", key, value, built
                )
            set_dotted(data, key, value)
        scene = scene_from_dict(data, case_type)
    return _checked(scene)


def _checked(scene: Scene) -> Scene:
    """The scene, after its case's own checks of the derived scene (``Case.check_scene``)."""
    check_scene = getattr(scene.case, "check_scene", None)
    if check_scene is not None:
        try:
            check_scene(scene)
        except ValueError as error:
            raise SceneError(str(error)) from error
    return scene


class RankFilter(logging.Filter):
    """Under MPI every rank logs the same collective events: only rank 0's records pass, and on
    the other ranks those marked rank-local (``log.warning(..., extra={"rank_local": True})``),
    which carry the rank in their prefix."""

    def __init__(self, rank: int):
        super().__init__()
        self.rank = rank

    def filter(self, record: logging.LogRecord) -> bool:
        return self.rank == 0 or getattr(record, "rank_local", False)


class RateLimit(logging.Filter):
    """Lets through the first ``limit`` warnings (and worse) of each message template and
    counts the rest; ``summarise`` logs one line per template that was cut."""

    def __init__(self, limit: int = 5):
        super().__init__()
        self.limit = limit
        self.counts: dict[tuple, int] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < logging.WARNING:
            return True
        key = (record.name, record.levelno, str(record.msg))
        self.counts[key] = self.counts.get(key, 0) + 1
        return self.counts[key] <= self.limit

    def summarise(self) -> None:
        for (name, level, msg), count in list(self.counts.items()):
            if count > self.limit:
                logging.getLogger(name).log(
                    level, "%d more message(s) like '%s...' were not shown (%d in all)",
                    count - self.limit, msg[:60], count,
                )  # fmt: skip


def configure_logging(comm: MPI.Comm = MPI.COMM_WORLD, limit: int = 5) -> RateLimit:
    """INFO, one copy of each message (rank 0's; rank-local ones with their rank), at most
    ``limit`` of each warning; returns the rate limit (``RateLimit.summarise`` at the end)."""
    fmt = "%(levelname)s %(name)s: %(message)s"
    if comm.size > 1:
        fmt = f"[rank {comm.rank}] " + fmt
    logging.basicConfig(level=logging.INFO, format=fmt, stream=sys.stderr, force=True)
    handler = logging.getLogger().handlers[0]
    rate = RateLimit(limit)
    handler.addFilter(RankFilter(comm.rank))
    handler.addFilter(rate)
    return rate


#: environment variable holding a notebook's demo options (``demo_main``)
NOTEBOOK_ARGS = "SPARGE_ARGS"


def demo_main(
    case_type: type,
    build_scene: Callable[[object, bool], Scene],
    simulate: Callable[[Scene, Run], dict],
    argv: Sequence[str] | None = None,
    description: str | None = None,
    comm: MPI.Comm | None = None,
) -> dict | None:
    """Parse the common command line, build the scene, run it, write its outputs.

    Returns the summary (None with ``--print-scene``). A bad scene value ends the program on
    every rank with exit status 2 and one message naming the field, before any work. A run
    that stops early (``summary["failure"]``: a fluid step that fails at its smallest dt)
    writes its outputs up to there; from the command line (``argv`` None) it then exits with
    status 1. ``comm``
    (default COMM_WORLD) is the communicator of the run: COMM_SELF runs it serially on each rank.
    In a notebook the kernel's command line is not the demo's: ``argv`` defaults to the words
    of the environment variable ``SPARGE_ARGS`` (none when unset; ``SPARGE_ARGS=--quick
    jupyter lab`` runs every demo notebook at its quick size), or give the options as
    ``argv=["--quick", ...]``.
    """
    comm = MPI.COMM_WORLD if comm is None else comm
    if argv is None and "ipykernel" in sys.modules:  # a notebook: the kernel's own arguments
        argv = shlex.split(os.environ.get(NOTEBOOK_ARGS, ""))
    args = parser(description).parse_args(argv)
    rate = configure_logging(comm)
    try:
        scene = make_scene(
            case_type, build_scene, quick=args.quick, scene_file=args.scene, sets=args.set
        )
    except SceneError as error:
        if comm.rank == 0:
            print(f"sparge: error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    if args.print_scene:
        if comm.rank == 0:
            print(scene_to_toml(scene), end="")
        return None
    out = args.out or Path("out") / (scene.name + ("-quick" if args.quick else ""))
    problem = _bad_output_folder(out)
    if problem:
        if comm.rank == 0:
            print(f"sparge: error: --out: {problem}", file=sys.stderr)
        raise SystemExit(2)
    if args.restart is not None and not args.restart.is_file():
        if comm.rank == 0:
            print(
                f"sparge: error: --restart: {str(args.restart)!r} does not exist", file=sys.stderr
            )
        raise SystemExit(2)
    problem = "" if args.restart is not None else check_bed_file(scene, comm)
    if problem:
        if comm.rank == 0:
            print(f"sparge: error: grains.generation.bed_file: {problem}", file=sys.stderr)
        raise SystemExit(2)
    earlier, held = [], None
    if args.restart is not None:
        try:
            metadata = check_restart(args.restart, scene, comm)
        except RestartError as error:
            if comm.rank == 0:
                print(f"sparge: error: {error}", file=sys.stderr)
            raise SystemExit(2) from None
        earlier = _earlier_history(args.restart, int(metadata["steps_done"]), comm)
        held = _hold_checkpoint(args.restart, out, comm)
    run = Run(scene, out, comm)
    run.restart_from = _into_run(held, run) if held is not None else None
    for row in earlier:  # the stopped run's history up to its checkpoint
        run.record(int(row.pop("step")), row.pop("t"), **row)
    log.info("scene %s: %s, %d rank(s); outputs in %s", scene.name, _physics(scene), comm.size, out)
    try:
        summary = run.finish(simulate(scene, run))
    except RunInterrupted as stop:
        run.set_status("interrupted", reason=str(stop), checkpoint=stop.checkpoint)
        if comm.rank == 0:
            print(f"sparge: {scene.name} {stop}; go on with --restart {stop.checkpoint}",
                  file=sys.stderr)  # fmt: skip
        raise SystemExit(130) from None
    except Exception as error:
        run.set_status("failed", reason=f"{type(error).__name__}: {error}")
        raise
    if run.restart_from is not None:
        log.warning("--restart: this demo does not step through CoupledSimulation.run: ignored")
    rate.summarise()
    failure = summary.get("failure") or ""
    if comm.rank == 0:
        done = f"stopped early ({failure})" if failure else "finished"
        print(f"sparge: {scene.name} {done}; outputs in {run.out.resolve()}",
              file=sys.stderr if failure else sys.stdout)  # fmt: skip
    if failure and argv is None:  # the command line's exit status says so
        raise SystemExit(1)
    return summary


#: the project's root: no run may move it (or a folder holding it) aside
PROJECT_ROOT = Path(__file__).resolve().parents[1]


def _bad_output_folder(out: Path) -> str:
    """Why ``out`` cannot be a run folder (a run moves an existing one aside), or ""."""
    path = Path(out).resolve()
    if path.exists() and not path.is_dir():
        return f"{str(out)!r} is a file, not a folder"
    for name, held in (("the working directory", Path.cwd()), ("the project", PROJECT_ROOT)):
        if path == held or path in held.parents:
            return f"{str(out)!r} is {name} or holds it: name a folder for the run's outputs"
    return ""


def _earlier_history(checkpoint: Path, steps: int, comm: MPI.Comm) -> list[dict]:
    """The rows up to step ``steps`` of the ``history.csv`` beside ``checkpoint`` (none if it
    has none). Collective."""
    rows = None
    if comm.rank == 0:
        path = Path(checkpoint).parent / "history.csv"
        rows = []
        if path.is_file():
            history = read_history(path)
            keep = history["step"] <= steps
            rows = [{k: float(v[i]) for k, v in history.items()} for i in np.flatnonzero(keep)]
    return comm.bcast(rows, root=0)


def _hold_checkpoint(path: Path, out: Path, comm: MPI.Comm) -> Path:
    """A copy of the checkpoint beside ``out`` (which the new run moves aside). Collective."""
    held = out.with_name(out.name + ".restart.h5")
    if comm.rank == 0:
        held.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, held)
    comm.barrier()
    return held


def _into_run(held: Path, run: Run) -> Path:
    """The held checkpoint moved into the run folder as restart.h5. Collective."""
    path = run.out / "restart.h5"
    if run.comm.rank == 0:
        os.replace(held, path)
    run.comm.barrier()
    return path


def _physics(scene: Scene) -> str:
    parts = []
    if scene.fluid is not None:
        phases = getattr(scene.fluid, "phases", ())
        parts.append(f"{len(phases) or 'a'} fluid phase(s)")
    if scene.grains is not None:
        parts.append("grains")
    if scene.coupling is not None:
        parts.append("coupled")
    return ", ".join(parts) or "nothing to simulate"
