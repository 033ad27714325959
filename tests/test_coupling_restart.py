"""Coupled restart: N + N steps in one run equal N steps, a checkpoint, a new simulation restored
from it, N steps (fluid states, grains with their warm-start impulses, coupling debt and
counters); checkpoints written by ``CoupledSimulation.run`` every ``output.checkpoint_every``
steps; a checkpoint of another scene is refused; dry grains restart too.

Serially the restarted run is bitwise the uninterrupted one. On 2 ranks MUMPS is not bitwise
reproducible from run to run (its dynamic scheduling of the parallel fronts: two identical
uninterrupted 2-rank runs of the two-fluid scene already differ by ~1e-13 Pa after one step,
measured), so there the fields must agree to 1e-10 of their size and the grains to 1e-10 of
their scale.
"""

import numpy as np
import pytest
from mpi4py import MPI

import meshes
from coupling.coupled import CHECKPOINT_NAME, CoupledSimulation, CouplingConfig
from coupling.outputs import Run
from coupling.scene import OutputConfig, Scene, TimeConfig
from fluid import BoundaryCondition, FluidConfig, Phase
from fluid.config import TimeScheme
from grains.config import GrainsConfig, Material
from grains.state import GrainState

L = 0.02  # m
WATER = Phase("water", 1000.0, 1e-3)
AIR = Phase("air", 1.2, 1.8e-5)
N = 5  # steps before and after the checkpoint


def _scene(
    fluids: int = 1,
    *,
    coupled=True,
    grains=True,
    steps=2 * N,
    every=0,
    outlet: str = "",
    undisturbed=False,
):
    bcs = {n: BoundaryCondition("no_slip") for n in ("bottom", "left", "right", "top")}
    if outlet:
        bcs[outlet] = BoundaryCondition("outlet")
    fluid = FluidConfig(
        phases=(WATER, AIR)[:fluids],
        boundaries=bcs,
        time=TimeScheme(scheme="bdf2"),  # U_nm1 and the previous dt matter
        initial_concentration="y < 0.015" if fluids == 2 else "1",
    )
    return Scene(
        name="restart",
        dim=2,
        mesh=meshes.MeshSpec(dim=2, size=(L, L), cell_size=2.5e-3) if coupled else None,
        fluid=fluid if coupled else None,
        grains=GrainsConfig(materials=(Material(density=2500.0),)) if grains else None,
        coupling=CouplingConfig(undisturbed_velocity=undisturbed) if coupled and grains else None,
        time=TimeConfig(dt=1e-3, t_end=steps * 1e-3, grain_substeps=2),
        output=OutputConfig(checkpoint_every=every, fields=False, grains=False),
    )


def _grains() -> GrainState:
    """A row on the floor and a row settling onto it: contacts with warm-start impulses."""
    r, n = 3e-4, 8
    floor = np.c_[np.linspace(0.2 * L, 0.8 * L, n), np.full(n, r)]
    rng = np.random.default_rng(5)
    above = np.c_[floor[:, 0] + rng.uniform(-1e-4, 1e-4, n), np.full(n, 3 * r + 1e-5)]
    return GrainState.from_radii(np.r_[floor, above], r, 2500.0)


def _walls_for_dry_grains():
    from grains.walls import Walls

    return Walls.from_planes(np.array([[0.0, 0.0], [0.0, 0.0]]), np.array([[0, 1.0], [1.0, 0]]))


def _fluid_arrays(sim) -> dict[str, np.ndarray]:
    """Every state and input array of the fluid, gathered (owned dofs, rank order)."""
    fluid, comm = sim.fluid, sim.comm
    out = {}
    for name in ("U", "U_n", "U_nm1", "phi", "phi_n", "load", "drag", "grain_velocity", "p"):
        f = getattr(fluid, name)
        index_map, bs = f.function_space.dofmap.index_map, f.function_space.dofmap.bs
        out[name] = np.concatenate(comm.allgather(f.x.array[: index_map.size_local * bs]))
    if fluid.hydrostatic is not None:
        p_h = fluid.hydrostatic.p_h
        n = p_h.function_space.dofmap.index_map.size_local
        out["p_h"] = np.concatenate(comm.allgather(p_h.x.array[:n]))
    return out


def _ledger(sim) -> np.ndarray:
    return np.r_[sim.ledger.fluid, sim.ledger.grains, sim.ledger.lost]


def _differences(a, b) -> dict[str, float]:
    """Max differences between two simulations (global: the same on every rank), relative to
    each quantity's size (absolute where it is 0)."""
    pairs = {}
    if a.state is not None:
        pairs["x"] = (a.state.x, b.state.x)
        pairs["v"] = (a.state.v, b.state.v)
        pairs["omega"] = (a.state.omega, b.state.omega)
        pairs["impulse"] = (
            a.grain_solver.checkpoint()["contact_impulse"],
            b.grain_solver.checkpoint()["contact_impulse"],
        )
    if a.fluid is not None:
        fa, fb = _fluid_arrays(a), _fluid_arrays(b)
        pairs |= {name: (fa[name], fb[name]) for name in fa}
    if a.coupled:
        pairs["debt"] = (a.debt, b.debt)
        pairs["ledger"] = (_ledger(a), _ledger(b))
        if a.self_disturbance is not None:
            pairs["shift"] = (a.self_disturbance.shift, b.self_disturbance.shift)
    out = {}
    for name, (x, y) in pairs.items():
        assert x.shape == y.shape, name
        scale = max(float(np.abs(x).max(initial=0.0)), 1e-300)
        out[name] = float(np.abs(x - y).max(initial=0.0)) / scale
    return out


def _assert_close(saved: dict, restored: dict, comm):
    tolerance = 0.0 if comm.size == 1 else 1e-10  # see the module docstring
    for name, values in saved.items():
        scale = max(float(np.abs(values).max(initial=0.0)), 1e-300)
        assert np.abs(restored[name] - values).max(initial=0.0) <= tolerance * scale, name


def _assert_same(a, b, label: str):
    assert (a.t, a.steps_done) == (b.t, b.steps_done)
    diff = _differences(a, b)
    worst = max(diff.values())
    if a.comm.rank == 0:
        print(f"\n{label} on {a.comm.size} rank(s): worst relative difference {worst:.2e} {diff}")
    tolerance = 0.0 if a.comm.size == 1 else 1e-10  # see the module docstring
    assert worst <= tolerance, diff


@pytest.mark.mpi
@pytest.mark.parametrize(
    "fluids, undisturbed",
    [(1, False), (2, False), (2, True)],
    ids=["one_fluid", "two_fluids", "two_fluids_undisturbed_velocity"],
)
def test_restart_continues_the_run(fluids, undisturbed, mpi_tmp_path):
    comm = MPI.COMM_WORLD
    scene = _scene(fluids, undisturbed=undisturbed)
    whole = CoupledSimulation(scene, comm, grains=_grains()).initialise()
    for _ in range(N):
        whole.step()
    path = whole.write_checkpoint(mpi_tmp_path / "c.h5")
    saved = _fluid_arrays(whole)
    for _ in range(N):
        whole.step()
    assert np.abs(whole.grain_solver.checkpoint()["contact_impulse"]).max() > 0
    assert whole.fluid.max_speed() > 1e-6  # the grains stirred the fluid
    assert np.abs(whole.debt).max() > 0
    # a fresh simulation restored instead of initialised (its own grains are ignored)
    restarted = CoupledSimulation(scene, comm, grains=_grains()).restore(path)
    assert restarted.steps_done == N and restarted.fluid.steps_done == N
    # the fields as they were, the lagged hydrostatic pressure and the output p included
    _assert_close(saved, _fluid_arrays(restarted), comm)
    for _ in range(N):
        restarted.step()
    _assert_same(whole, restarted, f"{fluids} fluid(s), restored fresh")
    # an initialised one (as the demos build it) restored afterwards
    later = CoupledSimulation(scene, comm, grains=_grains()).initialise().restore(path)
    for _ in range(N):
        later.step()
    _assert_same(whole, later, f"{fluids} fluid(s), restored after initialise")


@pytest.mark.mpi
def test_run_writes_checkpoints_and_a_restored_run_finishes_it(mpi_tmp_path):
    comm = MPI.COMM_WORLD
    scene = _scene(every=3, steps=2 * N)
    whole = CoupledSimulation(scene, comm, grains=_grains())
    whole.run(Run(scene, mpi_tmp_path / "whole", comm))
    first = CoupledSimulation(scene.replace(time=TimeConfig(dt=1e-3, t_end=7e-3, grain_substeps=2)),
                              comm, grains=_grains())  # fmt: skip
    first.run(Run(first.scene, mpi_tmp_path / "first", comm))
    path = mpi_tmp_path / "first" / CHECKPOINT_NAME
    assert path.is_file() and not path.with_name(CHECKPOINT_NAME + ".tmp").exists()
    second = CoupledSimulation(scene, comm, grains=_grains()).restore(path)
    assert second.steps_done == 6  # the last multiple of checkpoint_every before step 7
    summary = second.run(Run(scene, mpi_tmp_path / "second", comm))
    assert summary["steps"] == 2 * N
    _assert_same(whole, second, "run, checkpoint_every = 3")


@pytest.mark.mpi
def test_a_checkpoint_of_another_scene_is_refused(mpi_tmp_path):
    comm = MPI.COMM_WORLD
    sim = CoupledSimulation(_scene(), comm, grains=_grains()).initialise()
    sim.step()
    path = sim.write_checkpoint(mpi_tmp_path / "c.h5")
    dry = _scene(coupled=False)
    with pytest.raises(ValueError, match="holds a 2D scene with"):
        CoupledSimulation(dry, comm, grains=_grains(), walls=_walls_for_dry_grains()).restore(path)
    finer = _scene()
    finer = finer.replace(mesh=meshes.MeshSpec(dim=2, size=(L, L), cell_size=2e-3))
    with pytest.raises(ValueError, match="another mesh"):
        CoupledSimulation(finer, comm, grains=_grains()).restore(path)


def test_dry_grains_restart(tmp_path):
    scene = _scene(coupled=False)
    whole = CoupledSimulation(scene, grains=_grains(), walls=_walls_for_dry_grains()).initialise()
    for _ in range(N):
        whole.step()
    path = whole.write_checkpoint(tmp_path / "c.h5")
    for _ in range(N):
        whole.step()
    restarted = CoupledSimulation(scene, grains=_grains()).restore(path)
    assert restarted.walls.count == 2  # the stored walls, not the scene's (none)
    for _ in range(N):
        restarted.step()
    _assert_same(whole, restarted, "dry grains")


def test_demo_command_line_restart(tmp_path):
    """``--restart`` on the demos' command line: the settling demo stopped at step 25 with a
    checkpoint at step 20, restarted into the same folder, ends where the whole run ends, its
    history the whole run's."""
    from coupling.cli import demo_main
    from coupling.outputs import read_grains, read_history
    from coupling.scenes import settling as demo

    sets = ["--set", "case.count=2", "--set", "output.checkpoint_every=10"]

    def main(out, *more):
        argv = ["--quick", "--out", str(tmp_path / out), *sets, *more]
        demo_main(demo.Case, demo.build_scene, demo.simulate, argv=argv)
        return read_grains(tmp_path / out)[-1]

    whole = main("whole")  # 40 steps
    main("part", "--set", "time.t_end=0.05")  # 25 steps, checkpoints at 10 and 20
    checkpoint = tmp_path / "part" / CHECKPOINT_NAME
    assert checkpoint.is_file()
    again = main("part", "--restart", str(checkpoint))  # the folder is moved aside: still read
    assert (tmp_path / "part" / "restart.h5").is_file()
    history = read_history(tmp_path / "part" / "history.csv")
    # it went on from the checkpoint at step 20, its history continuing the stopped run's rows
    assert np.array_equal(history["step"], np.arange(1, 41))
    whole_history = read_history(tmp_path / "whole" / "history.csv")
    for key, column in whole_history.items():
        assert np.array_equal(history[key], column), key
    assert again["time"] == whole["time"]
    for key in ("x", "v"):
        assert np.array_equal(again[key], whole[key]), key


@pytest.mark.mpi
def test_restart_on_another_number_of_ranks(mpi_tmp_path):
    """Written on 2 ranks, restored on rank 0 alone: the fields are stored by mesh node, the
    grains are replicated; the difference is the round-off of another partition (a serial and a
    2-rank uninterrupted run differ by ~7e-13 in the grain velocities, measured)."""
    world = MPI.COMM_WORLD
    if world.size == 1:
        pytest.skip("needs 2 ranks")
    whole = CoupledSimulation(_scene(), world, grains=_grains()).initialise()
    for _ in range(N):
        whole.step()
    path = whole.write_checkpoint(mpi_tmp_path / "c.h5")
    for _ in range(N):
        whole.step()
    whole_speed = whole.fluid.max_speed()  # collective: outside the rank-0 block
    ok, worst = True, None
    if world.rank == 0:
        try:
            alone = CoupledSimulation(_scene(), MPI.COMM_SELF, grains=_grains()).restore(path)
            for _ in range(N):
                alone.step()
            diff = {  # relative
                "x": np.abs(alone.state.x - whole.state.x).max() / np.abs(whole.state.x).max(),
                "v": np.abs(alone.state.v - whole.state.v).max() / np.abs(whole.state.v).max(),
            }
            speed = alone.fluid.max_speed()
            diff["fluid_speed"] = abs(speed - whole_speed) / speed
            worst = float(max(diff.values()))
            print(
                f"\nwritten on 2 ranks, restored on 1: { ({k: float(v) for k, v in diff.items()}) }"
            )
        except Exception:
            ok = False
            raise
        finally:
            ok, worst = world.bcast((ok, worst), root=0)
    else:
        ok, worst = world.bcast(None, root=0)
    assert ok, "rank 0 failed"
    assert worst <= 1e-10


@pytest.mark.mpi
def test_fluid_only_restart(mpi_tmp_path):
    """Two fluids, no grains: the interface moves (the hydrostatic split is lagged)."""
    comm = MPI.COMM_WORLD
    scene = _scene(2, grains=False)
    whole = CoupledSimulation(scene, comm).initialise()
    for _ in range(N):
        whole.step()
    path = whole.write_checkpoint(mpi_tmp_path / "c.h5")
    for _ in range(N):
        whole.step()
    assert whole.fluid.max_speed() > 1e-3
    restarted = CoupledSimulation(scene, comm).restore(path)
    for _ in range(N):
        restarted.step()
    _assert_same(whole, restarted, "two fluids, no grains")


KILLED = """
import os, signal, sys
import dolfinx_solver
from mpi4py import MPI
import coupling.checkpoint as checkpoint
from coupling.coupled import CoupledSimulation
from coupling.outputs import Run
from tests.test_coupling_restart import _grains, _scene

create = checkpoint.h5py.Group.create_dataset
calls = []

def dies_in_the_second_write(self, name, *args, **kwargs):
    calls.append(name)
    if len(calls) > 1 and calls.count(name) == 2 and name.startswith("grains."):
        os.kill(os.getpid(), signal.SIGKILL)  # half of the file written
    return create(self, name, *args, **kwargs)

checkpoint.h5py.Group.create_dataset = dies_in_the_second_write
scene = _scene(every=3)
CoupledSimulation(scene, grains=_grains()).run(Run(scene, sys.argv[1]))
"""


def test_a_run_killed_while_writing_a_checkpoint_restarts_from_the_previous_one(tmp_path):
    """A run killed (SIGKILL) half-way through writing its second checkpoint (step 6): the
    first one (step 3) is whole, and a run restored from it ends as the uninterrupted run."""
    import os
    import signal
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    if MPI.COMM_WORLD.size > 1:
        pytest.skip("spawns a serial process")
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root))
    out = tmp_path / "killed"
    child = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(KILLED), str(out)], env=env, capture_output=True
    )
    assert child.returncode == -signal.SIGKILL, child.stderr.decode()[-2000:]
    assert (out / (CHECKPOINT_NAME + ".tmp")).is_file()  # the half-written one
    restarted = CoupledSimulation(_scene(), grains=_grains()).restore(out / CHECKPOINT_NAME)
    assert restarted.steps_done == 3
    for _ in range(2 * N - 3):
        restarted.step()
    whole = CoupledSimulation(_scene(), grains=_grains()).initialise()
    for _ in range(2 * N):
        whole.step()
    _assert_same(whole, restarted, "killed while writing, restored from the previous checkpoint")


@pytest.mark.mpi
def test_restart_after_grains_left(mpi_tmp_path):
    """A grain leaves through the open top in the first steps: the checkpoint holds the 16
    grains left and the removed count; a simulation built with all 17 adopts them."""
    scene = _scene(outlet="top")
    start = _grains()
    leaving = GrainState.from_radii(np.array([[0.5 * L, L - 4e-4]]), 3e-4, 2500.0)
    leaving.v[0, 1] = 1.0  # m/s: out within a step
    start = GrainState(
        **{k: np.concatenate([getattr(start, k), getattr(leaving, k)]) for k in _FIELDS}
    )
    whole = CoupledSimulation(scene, grains=start.copy()).initialise()
    for _ in range(N):
        whole.step()
    assert whole.removed_total == 1 and whole.state.n == 16
    path = whole.write_checkpoint(mpi_tmp_path / "c.h5")
    for _ in range(N):
        whole.step()
    assert np.abs(whole.ledger.lost).max() > 0  # the debt the grain took with it
    restarted = CoupledSimulation(scene, grains=start.copy()).initialise().restore(path)
    assert restarted.removed_total == 1 and restarted.state.n == 16
    for _ in range(N):
        restarted.step()
    _assert_same(whole, restarted, "after a grain left")


_FIELDS = ("x", "v", "omega", "r", "m", "inertia", "material", "fixed", "angle")
