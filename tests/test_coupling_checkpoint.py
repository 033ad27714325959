"""Checkpoints: exact round trips at 1 and 2 ranks and across them, arrays and metadata (random
state included), a kill while writing leaves the previous checkpoint whole, another mesh is
refused, and the stored mesh comes back as a Domain with its named boundaries."""

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import dolfinx
import numpy as np
import pytest
from mpi4py import MPI

import coupling.checkpoint as checkpoint
from coupling.checkpoint import read_checkpoint, read_domain, write_checkpoint
from meshes import InletSpec, MeshSpec, build_mesh

SPEC = MeshSpec(dim=2, size=(0.02, 0.01), cell_size=2e-3, inlets=(InletSpec(width=1e-3),))
SPEC_3D = MeshSpec(dim=3, size=(0.01, 0.01, 0.01), cell_size=4e-3)
ROOT = Path(__file__).resolve().parents[1]


def scalar(x):
    return np.sin(317.0 * x[0]) * np.exp(50.0 * x[1]) + x[2]


def vector(x, gdim):
    return np.stack([np.cos(211.0 * x[a] + a) for a in range(gdim)])


def fields(domain):
    gdim = domain.gdim
    V = dolfinx.fem.functionspace(domain.mesh, ("Lagrange", 1))
    W = dolfinx.fem.functionspace(domain.mesh, ("Lagrange", 1, (gdim,)))
    p, v = dolfinx.fem.Function(V, name="p"), dolfinx.fem.Function(W, name="v")
    p.interpolate(scalar)
    v.interpolate(lambda x: vector(x, gdim))
    return {"p": p, "v": v}


def empty_like(functions):
    return {name: dolfinx.fem.Function(f.function_space) for name, f in functions.items()}


def grain_state():
    rng = np.random.default_rng(11)
    arrays = {
        "position": rng.uniform(0.0, 0.01, (50, 2)),
        "impulse_normal": rng.uniform(0.0, 1e-6, 30),
        "contacts": rng.integers(0, 50, (30, 2)).astype(np.int32),
    }
    rng.normal(size=7)  # a used generator: its state is what goes in the checkpoint
    metadata = {"time": 0.0125, "step": 25, "rng": rng.bit_generator.state}
    return arrays, metadata, rng


def nodal_values(functions) -> dict[str, np.ndarray]:
    """Each field's values at the mesh's nodes in input order (rank of the input index), the
    same array on every rank of the mesh."""
    out = {}
    for name, f in functions.items():
        mesh = f.function_space.mesh
        node_dofs, bs = checkpoint._p1_node_dofs(f)
        owned = mesh.geometry.index_map().size_local
        ids = mesh.geometry.input_global_indices[:owned]
        values = f.x.array.reshape(-1, bs)[node_dofs[:owned]]
        ids = np.concatenate(mesh.comm.allgather(ids))
        out[name] = np.concatenate(mesh.comm.allgather(values))[np.argsort(ids)]
    return out


def assert_same_values(read, written: dict[str, np.ndarray]):
    """Exactly the written values at the same input nodes."""
    got = nodal_values(read)
    assert set(got) == set(written)
    for name, values in written.items():
        assert got[name].shape == values.shape and np.array_equal(got[name], values), name


@pytest.mark.mpi
@pytest.mark.parametrize("spec", [SPEC, SPEC_3D], ids=["2d", "3d"])
def test_round_trip_on_the_same_ranks_is_exact(spec, mpi_tmp_path):
    domain = build_mesh(spec, MPI.COMM_WORLD)
    functions = fields(domain)
    arrays, metadata, rng = grain_state()
    path = write_checkpoint(
        mpi_tmp_path / "c.h5", functions=functions, arrays=arrays, metadata=metadata
    )
    read = empty_like(functions)
    got_arrays, got_metadata = read_checkpoint(path, functions=read)
    assert_same_values(read, nodal_values(functions))
    for name in functions:  # same mesh, same partition: the same dof arrays, ghosts included
        assert np.array_equal(read[name].x.array, functions[name].x.array), name
    assert set(got_arrays) == set(arrays)
    for name, array in arrays.items():
        assert got_arrays[name].dtype == array.dtype and np.array_equal(got_arrays[name], array)
    assert got_metadata["time"] == 0.0125 and got_metadata["step"] == 25
    restored = np.random.default_rng()
    restored.bit_generator.state = got_metadata["rng"]
    assert np.array_equal(restored.normal(size=5), rng.normal(size=5))


@pytest.mark.mpi
def test_written_on_all_ranks_read_on_one_and_back(mpi_tmp_path):
    world = MPI.COMM_WORLD
    domain = build_mesh(SPEC, world)
    functions = fields(domain)
    written_world = nodal_values(functions)
    path_world = write_checkpoint(mpi_tmp_path / "world.h5", functions=functions)
    path_self = mpi_tmp_path / "self.h5"
    ok, written_self = True, None
    if world.rank == 0:  # a serial run inside the parallel one
        try:
            serial = fields(build_mesh(SPEC, MPI.COMM_SELF))
            read = empty_like(serial)
            read_checkpoint(path_world, functions=read)
            assert_same_values(read, written_world)
            for f in serial.values():
                f.x.array[:] *= -3.0  # other values for the way back
            written_self = nodal_values(serial)
            write_checkpoint(path_self, functions=serial)
        except Exception:
            ok = False
            raise
        finally:
            ok, written_self = world.bcast((ok, written_self), root=0)
    else:
        ok, written_self = world.bcast(None, root=0)
    assert ok, "rank 0 failed"
    read = empty_like(functions)
    read_checkpoint(path_self, functions=read)
    assert_same_values(read, written_self)


@pytest.mark.mpi
def test_another_mesh_is_refused(mpi_tmp_path):
    domain = build_mesh(SPEC, MPI.COMM_WORLD)
    path = write_checkpoint(mpi_tmp_path / "c.h5", functions=fields(domain))
    other = build_mesh(
        MeshSpec(dim=2, size=(0.02, 0.01), cell_size=1.9e-3, inlets=SPEC.inlets), MPI.COMM_WORLD
    )
    with pytest.raises(ValueError, match=r"^mesh: the checkpoint .* was written on another mesh"):
        read_checkpoint(path, functions=empty_like(fields(other)))
    with pytest.raises(ValueError, match=r"^functions: no field 'q'"):
        read_checkpoint(path, functions={"q": empty_like(fields(domain))["p"]})
    with pytest.raises(FileNotFoundError, match=r"^checkpoint: no such file"):
        read_checkpoint(mpi_tmp_path / "none.h5", functions=fields(domain))


@pytest.mark.mpi
def test_arrays_must_agree_across_ranks(mpi_tmp_path):
    world = MPI.COMM_WORLD
    if world.size == 1:
        pytest.skip("needs 2 ranks")
    domain = build_mesh(SPEC, world)
    with pytest.raises(ValueError, match=r"^arrays\['x'\]: must be the same on every rank"):
        write_checkpoint(
            mpi_tmp_path / "c.h5", functions=fields(domain), arrays={"x": np.full(3, world.rank)}
        )


@pytest.mark.mpi
def test_stored_mesh_comes_back_with_named_boundaries(mpi_tmp_path):
    domain = build_mesh(SPEC, MPI.COMM_WORLD)
    functions = fields(domain)
    path = write_checkpoint(mpi_tmp_path / "c.h5", functions=functions, domain=domain)
    rebuilt = read_domain(path, MPI.COMM_WORLD)
    assert rebuilt.boundaries == domain.boundaries
    for name in domain.boundaries:
        assert rebuilt.boundary_size(name) == pytest.approx(domain.boundary_size(name), rel=1e-14)
    assert rebuilt.volume() == pytest.approx(domain.volume(), rel=1e-14)
    read = empty_like(fields(rebuilt))
    read_checkpoint(path, functions=read)
    assert_same_values(read, nodal_values(functions))
    # and the rebuilt mesh checkpoints as the same mesh
    again = write_checkpoint(mpi_tmp_path / "again.h5", functions=read, domain=rebuilt)
    read_checkpoint(again, functions=empty_like(functions))


def test_a_failure_before_the_replace_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    domain = build_mesh(SPEC, MPI.COMM_SELF)
    functions = fields(domain)
    path = write_checkpoint(tmp_path / "c.h5", functions=functions, metadata={"step": 1})

    def interrupted(src, dst):
        raise OSError("killed")

    monkeypatch.setattr(checkpoint.os, "replace", interrupted)
    with pytest.raises(OSError, match="killed"):
        write_checkpoint(path, functions=functions, metadata={"step": 2})
    monkeypatch.undo()
    _, metadata = read_checkpoint(path, functions=empty_like(functions))
    assert metadata == {"step": 1}


@pytest.mark.mpi
def test_a_checkpoint_without_fields_holds_arrays_and_metadata(mpi_tmp_path):
    """Dry grains have no mesh: only arrays and metadata are stored."""
    world = MPI.COMM_WORLD
    arrays, metadata, _ = grain_state()
    with pytest.raises(ValueError, match="^comm: must be given"):
        write_checkpoint(mpi_tmp_path / "c.h5", functions={}, arrays=arrays)
    path = write_checkpoint(
        mpi_tmp_path / "c.h5", functions={}, arrays=arrays, metadata=metadata, comm=world
    )
    got_arrays, got_metadata = read_checkpoint(path, functions={}, comm=world)
    assert set(got_arrays) == set(arrays) and got_metadata == metadata
    for name, array in arrays.items():
        assert np.array_equal(got_arrays[name], array), name
    with pytest.raises(ValueError, match="^mesh: the checkpoint .* stores no mesh"):
        read_domain(path, world)
    with pytest.raises(ValueError, match="^mesh: the checkpoint .* stores no mesh"):
        read_checkpoint(path, functions=fields(build_mesh(SPEC, world)))


CHILD = """
import os, signal, sys
import dolfinx_solver
from mpi4py import MPI
import coupling.checkpoint as checkpoint
from tests.test_coupling_checkpoint import SPEC, fields
from meshes import build_mesh

def die(src, dst):
    os.kill(os.getpid(), signal.SIGKILL)

checkpoint.os.replace = die
functions = fields(build_mesh(SPEC, MPI.COMM_SELF))
functions["p"].x.array[:] = -1.0
checkpoint.write_checkpoint(sys.argv[1], functions=functions, metadata={"step": 2})
"""


def test_a_killed_writer_leaves_the_previous_checkpoint_whole(tmp_path):
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("spawns a serial process")
    domain = build_mesh(SPEC, MPI.COMM_SELF)
    functions = fields(domain)
    path = write_checkpoint(tmp_path / "c.h5", functions=functions, metadata={"step": 1})
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    child = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(CHILD), str(path)], env=env, capture_output=True
    )
    assert child.returncode == -signal.SIGKILL, child.stderr.decode()[-2000:]
    assert (tmp_path / "c.h5.tmp").is_file()  # the half-done write was under another name
    read = empty_like(functions)
    _, metadata = read_checkpoint(path, functions=read)
    assert metadata == {"step": 1}
    assert_same_values(read, nodal_values(functions))
    write_checkpoint(path, functions=functions, metadata={"step": 3})  # over the stale .tmp
    assert read_checkpoint(path, functions=read)[1] == {"step": 3}
    assert not (tmp_path / "c.h5.tmp").exists()


@pytest.mark.mpi
def test_a_remeshed_run_restarts_from_the_stored_mesh(mpi_tmp_path):
    from coupling.transfer import remesh_fields
    from meshes import AdaptSpec

    domain = build_mesh(SPEC, MPI.COMM_WORLD)
    functions = fields(domain)
    a = dolfinx.fem.Function(functions["p"].function_space, name="a")
    a.interpolate(
        lambda x: 0.5 * (1 + np.tanh((np.hypot(x[0] - 0.01, x[1] - 0.005) - 3e-3) / 1e-3))
    )
    phi = dolfinx.fem.Function(functions["p"].function_space, name="phi")
    phi.x.array[:] = 0.8
    spec = AdaptSpec(min_cell_size=7e-4, band_width=1e-3)
    result = remesh_fields(domain, spec, SPEC, {"a": a, "phi": phi, "v": functions["v"]})
    path = write_checkpoint(mpi_tmp_path / "c.h5", functions=result.functions, domain=result.domain)
    with pytest.raises(ValueError, match=r"^mesh: "):  # not the mesh the run started on
        read_checkpoint(path, functions=empty_like(functions))
    rebuilt = read_domain(path, MPI.COMM_WORLD)
    assert rebuilt.boundaries == result.domain.boundaries
    assert rebuilt.boundary_size("inlet") == pytest.approx(1e-3, rel=1e-12)
    V = dolfinx.fem.functionspace(rebuilt.mesh, ("Lagrange", 1))
    W = dolfinx.fem.functionspace(rebuilt.mesh, ("Lagrange", 1, (2,)))
    read = {"a": dolfinx.fem.Function(V), "phi": dolfinx.fem.Function(V)}
    read["v"] = dolfinx.fem.Function(W)
    read_checkpoint(path, functions=read)
    assert_same_values(read, nodal_values(result.functions))
