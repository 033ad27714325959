"""Scenes of the distributed grain solver with a known answer, shared by the tests and
``bench/grains_distributed.py``; each runs on the ranks of ``comm`` and returns the same dict
on every rank. Run as ``mpiexec -n N python -m grains.distributed_scenes OUT.json [NAME ...]``
to write those named (default: all four; ``deposit_large``: 24 x 12 grains), the tests'
3-rank cases.

- ``column``: a vertical column of disks on a floor, cut by horizontal rank boundaries: at rest
  each contact carries the weight of the grains above it;
- ``collisions``: grains flying through each other without gravity or walls: total momentum;
- ``crossing``: a disk sliding on a frictionless floor across a rank boundary;
- ``deposit``: a random deposit in a box cut by vertical rank boundaries, against the serial
  ``GrainSolver`` run of the same grains (packing fraction, coordination).
"""

import json
import sys
import time

import numpy as np

from grains.config import ContactConfig, GaussSeidelConfig, GrainsConfig
from grains.distributed import DistributedGrainSolver
from grains.partition import SlabPartition
from grains.solver import GrainSolver
from grains.state import GrainState
from grains.walls import Walls

GRAVITY = 9.81
DENSITY = 2500.0


def _config(tolerance, max_iterations=20000, friction=0.3):
    return GrainsConfig(
        contact=ContactConfig(friction=friction),
        gauss_seidel=GaussSeidelConfig(tolerance=tolerance, max_iterations=max_iterations),
    )


def _solver(comm, x, r, v, partition, config, walls, gravity, **options):
    mine = partition(x) == comm.rank
    state = GrainState.from_radii(x[mine], r[mine], DENSITY, v=v[mine])
    ids = np.flatnonzero(mine)
    return DistributedGrainSolver(
        comm, state, ids, config, walls, gravity, owner_of=partition, check=True, **options
    )


def column(comm, n=40, steps=200, dt=1e-4, block_sweeps=3, owner_of=None, dim=2) -> dict:
    """A column of ``n`` disks (or spheres, ``dim`` 3; r 1 mm) at x = 0 on a floor at y = 0,
    ranks owning horizontal slabs (or ``owner_of``'s parts): after ``steps`` steps, the floor's
    force over the column's weight and the largest relative error of a contact's force
    against the weight above it."""
    r = 1e-3
    x = np.zeros((n, dim))
    x[:, 1] = r + 2 * r * np.arange(n)
    rr = np.full(n, r)
    partition = owner_of or SlabPartition(0.0, 2 * r * n, comm.size, axis=1)
    up = np.eye(dim)[1]
    floor = Walls.from_planes([np.zeros(dim)], [up])
    solver = _solver(
        comm, x, rr, np.zeros((n, dim)), partition, _config(1e-7), floor, -GRAVITY * up,
        block_sweeps=block_sweeps,
    )  # fmt: skip
    weight = DENSITY * GRAVITY * (np.pi * r**2 if dim == 2 else 4.0 / 3.0 * np.pi * r**3)
    exchanges = []
    start = time.perf_counter()
    for _ in range(steps):
        exchanges.append(solver.step(dt).exchanges)
    elapsed = time.perf_counter() - start
    floor_force = -solver.wall_impulses()[0, 1] / dt  # weight: N (2D: per metre of depth)
    a, b, pn = solver.contact_impulses()
    pair = b >= 0
    # contact (a, a + 1) carries the n - a - 1 disks above it; the floor's, all n
    above = np.where(pair, n - a - 1, n - a)
    error = np.abs(pn / dt / (above * weight) - 1.0)
    return {
        "ranks": comm.size,
        "floor_force_over_weight": float(floor_force / (n * weight)),
        "largest_contact_error": float(max(comm.allgather(error.max() if error.size else 0.0))),
        "contacts": int(comm.allreduce(pn.size)),
        "mean_exchanges": float(np.mean(exchanges)),
        "first_step_exchanges": int(exchanges[0]),
        "wall_time": float(max(comm.allgather(elapsed))),
    }


def collisions(comm, side=12, steps=400, dt=1e-4) -> dict:
    """``side`` x ``side`` disks with random velocities, no gravity, no walls: momentum and
    kinetic energy before and after."""
    rng = np.random.default_rng(5)
    n = side * side
    idx = np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1)
    x = 1.25e-3 + 2.2e-3 * idx.reshape(-1, 2) + rng.uniform(-1e-4, 1e-4, (n, 2))
    r = rng.uniform(0.9e-3, 1.1e-3, n)
    v = rng.normal(0.0, 0.3, (n, 2))
    partition = SlabPartition(0.0, side * 2.2e-3, comm.size, axis=0)
    solver = _solver(comm, x, r, v, partition, _config(1e-9), None, None)
    p0 = solver.total_momentum()
    e0 = comm.allreduce(solver.state.kinetic_energy())
    migrated = 0
    for _ in range(steps):
        migrated += solver.step(dt).migrated
    return {
        "ranks": comm.size,
        "momentum_before": p0.tolist(),
        "momentum_after": solver.total_momentum().tolist(),
        "energy_before": float(e0),
        "energy_after": float(comm.allreduce(solver.state.kinetic_energy())),
        "migrated": int(migrated),
    }


def crossing(comm, steps=150, dt=1e-4, speed=1.0) -> dict:
    """A disk (r 1 mm) sliding at ``speed`` [m/s] on a frictionless floor from x = 1 cm across
    the ranks' boundaries (slabs of [0, 2 cm] in x): its mass, speed and floor impulse when it
    changes rank, and the sweeps of the step after."""
    r = 1e-3
    x = np.array([[0.5e-2, r]])
    v = np.array([[speed, 0.0]])
    partition = SlabPartition(0.0, 2e-2, comm.size, axis=0)
    floor = Walls.from_planes([[0.0, 0.0]], [[0.0, 1.0]])
    config = _config(1e-9, friction=0.0)
    solver = _solver(comm, x, np.array([r]), v, partition, config, floor, (0.0, -GRAVITY))
    mass = DENSITY * np.pi * r**2
    owners, sweeps_after, masses, speeds, impulses = [], [], [], [], []
    for _ in range(steps):
        solver.step(dt)
        owner = max(comm.allgather(comm.rank if solver.state.n else -1))
        if owners and owner != owners[-1]:
            sweeps_after.append(solver.step(dt).iterations)
            here = comm.rank == owner
            masses.append(max(comm.allgather(float(solver.state.m[0]) if here else 0.0)))
            speeds.append(max(comm.allgather(float(solver.state.v[0, 0]) if here else 0.0)))
            _, _, pn = solver.contact_impulses()
            impulses.append(max(comm.allgather(float(pn.sum()))))
        owners.append(owner)
    return {
        "ranks": comm.size,
        "changes_of_rank": len(sweeps_after),
        "sweeps_after_change": sweeps_after,
        "mass_ratio": [m / mass for m in masses],
        "speed": speeds,
        "floor_impulse_over_weight": [p / (mass * GRAVITY * dt) for p in impulses],
    }


def deposit(
    comm, columns=16, rows=8, steps=800, dt=2e-4, block_sweeps=3, seed=3, **options
) -> dict:
    """``columns`` x ``rows`` disks (r 0.8-1.2 mm) dropped into a box with random velocities,
    ranks owning vertical slabs, and the same grains stepped by the serial ``GrainSolver``:
    packing fraction (below the mean top of the highest ``columns`` grains) and coordination
    (contacts carrying a force per grain, times 2) of both; ``seed`` draws the grains."""
    rng = np.random.default_rng(seed)
    n = columns * rows
    width = columns * 2.5e-3
    idx = np.stack(np.meshgrid(np.arange(columns), np.arange(rows), indexing="ij"), -1)
    x = 1.25e-3 + 2.5e-3 * idx.reshape(-1, 2) + rng.uniform(-1e-4, 1e-4, (n, 2))
    r = rng.uniform(0.8e-3, 1.2e-3, n)
    v = rng.normal(0.0, 0.05, (n, 2))
    config = _config(1e-6, max_iterations=5000)
    walls = Walls.box([0.0, 0.0], [width, 1.0])
    partition = SlabPartition(0.0, width, comm.size, axis=0)
    solver = _solver(
        comm,
        x,
        r,
        v,
        partition,
        config,
        walls.copy(),
        (0.0, -GRAVITY),
        block_sweeps=block_sweeps,
        **options,
    )
    caps, exchanges = 0, []
    start = time.perf_counter()
    for _ in range(steps):
        stats = solver.step(dt)
        caps += stats.cap_hit
        exchanges.append(stats.exchanges)
    elapsed = time.perf_counter() - start
    xd = np.concatenate(comm.allgather(solver.state.x))
    rd = np.concatenate(comm.allgather(solver.state.r))
    _, b, pn = solver.contact_impulses()
    pair_pn = np.concatenate(comm.allgather(pn[b >= 0]))
    loaded = int(np.sum(pair_pn > 0))
    serial_state = GrainState.from_radii(x, r, DENSITY, v=v)
    serial = GrainSolver(serial_state, config, walls.copy(), gravity=(0.0, -GRAVITY))
    for _ in range(steps):
        serial.step(dt)
    contacts = serial.contacts()
    serial_pn = contacts.pn[contacts.j >= 0]
    serial_loaded = int(np.sum(serial_pn > 0))
    # contacts carrying more than 1e-3 of the mean pair force (not those at round-off)
    cut = 1e-3 * serial_pn[serial_pn > 0].mean()

    def packing(xp, rp):
        top = np.sort(xp[:, 1] + rp)[-columns:].mean()
        return float(np.sum(np.pi * rp**2) / (width * top))

    return {
        "ranks": comm.size,
        "packing_fraction": packing(xd, rd),
        "serial_packing_fraction": packing(serial_state.x, serial_state.r),
        "coordination": 2.0 * loaded / n,
        "serial_coordination": 2.0 * serial_loaded / n,
        "coordination_above_1e-3": 2.0 * int(np.sum(pair_pn > cut)) / n,
        "serial_coordination_above_1e-3": 2.0 * int(np.sum(serial_pn > cut)) / n,
        "cap_hits": int(caps),
        "serial_cap_hits": int(serial.cap_hits),
        "mean_exchanges": float(np.mean(exchanges)),
        "wall_time": float(max(comm.allgather(elapsed))),
    }


SCENES = {"column": column, "collisions": collisions, "crossing": crossing, "deposit": deposit}


if __name__ == "__main__":
    from mpi4py import MPI

    world = MPI.COMM_WORLD
    names = sys.argv[2:] or list(SCENES)
    sizes = {"deposit_large": dict(columns=24, rows=12)}
    results = {
        name: SCENES[name.removesuffix("_large")](world, **sizes.get(name, {})) for name in names
    }
    if world.rank == 0:
        with open(sys.argv[1], "w") as f:
            json.dump(results, f, indent=1)
