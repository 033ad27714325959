"""Scenes of the distributed grain solver with a known answer, shared by the tests and
``bench/grains_distributed.py``; each runs on the ranks of ``comm`` and returns the same dict
on every rank. Run as ``mpiexec -n N python -m grains.distributed_scenes OUT.json [NAME ...]``
to write those named (default: all; ``deposit_large``: 24 x 12 grains), the tests'
3-rank cases.

- ``column``: a vertical column of disks on a floor, cut by horizontal rank boundaries: at rest
  each contact carries the weight of the grains above it;
- ``collisions``: grains flying through each other without gravity or walls: total momentum;
- ``crossing``: a disk sliding on a frictionless floor across a rank boundary;
- ``deposit``: a random deposit in a box cut by vertical rank boundaries, against the serial
  ``GrainSolver`` run of the same grains (packing fraction, coordination); ``deposit_ensemble``
  the same by ensembles of realisations;
- ``junction``: a dense bed cut into three sectors that meet inside it (grains pushed by
  contacts on three ranks), its first step from zero impulses against the serial solve.
"""

import json
import sys
import time

import numpy as np

from grains.config import ContactConfig, GaussSeidelConfig, GenerationConfig, GrainsConfig
from grains.distributed import DistributedGrainSolver
from grains.partition import SlabPartition
from grains.solver import GrainSolver
from grains.state import GrainState
from grains.walls import Walls

GRAVITY = 9.81
DENSITY = 2500.0
#: the buoyant weight over the weight of glass in ethanol (1 - 789 / 2500)
BUOYANT_FRACTION = 1.0 - 789.0 / DENSITY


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


#: the initial velocity perturbation [m/s] of an ensemble member (``deposit(jitter=k)``)
JITTER = 1e-9


def _deposit_grains(columns, rows, seed, jitter):
    """Centres, radii and velocities of ``deposit``'s grains, and the box's width [m]."""
    rng = np.random.default_rng(seed)
    n = columns * rows
    width = columns * 2.5e-3
    idx = np.stack(np.meshgrid(np.arange(columns), np.arange(rows), indexing="ij"), -1)
    x = 1.25e-3 + 2.5e-3 * idx.reshape(-1, 2) + rng.uniform(-1e-4, 1e-4, (n, 2))
    r = rng.uniform(0.8e-3, 1.2e-3, n)
    v = rng.normal(0.0, 0.05, (n, 2))
    if jitter is not None:
        v += JITTER * np.random.default_rng([seed, jitter]).normal(size=v.shape)
    return x, r, v, width


def _packing(x, r, columns, width):
    """Solid fraction below the mean top of the highest ``columns`` grains."""
    top = np.sort(x[:, 1] + r)[-columns:].mean()
    return float(np.sum(np.pi * r**2) / (width * top))


def _serial_deposit(columns, rows, steps, dt, seed, jitter) -> dict:
    """``deposit``'s grains stepped by the serial ``GrainSolver``."""
    x, r, v, width = _deposit_grains(columns, rows, seed, jitter)
    state = GrainState.from_radii(x, r, DENSITY, v=v)
    walls = Walls.box([0.0, 0.0], [width, 1.0])
    serial = GrainSolver(state, _config(1e-6, max_iterations=5000), walls, gravity=(0.0, -GRAVITY))
    for _ in range(steps):
        serial.step(dt)
    contacts = serial.contacts()
    return {
        "packing_fraction": _packing(state.x, state.r, columns, width),
        "pn": contacts.pn[contacts.j >= 0],
        "cap_hits": int(serial.cap_hits),
    }


def deposit(
    comm, columns=16, rows=8, steps=800, dt=2e-4, block_sweeps=3, seed=3, jitter=None, **options
) -> dict:
    """``columns`` x ``rows`` disks (r 0.8-1.2 mm) dropped into a box with random velocities,
    ranks owning vertical slabs, and the same grains stepped by the serial ``GrainSolver``:
    packing fraction (below the mean top of the highest ``columns`` grains) and coordination
    (contacts carrying a force per grain, times 2) of both; ``seed`` draws the grains,
    ``jitter`` (an integer) perturbs their velocities by ``JITTER`` (another realisation of
    the same bed)."""
    x, r, v, width = _deposit_grains(columns, rows, seed, jitter)
    n = x.shape[0]
    config = _config(1e-6, max_iterations=5000)
    walls = Walls.box([0.0, 0.0], [width, 1.0])
    partition = SlabPartition(0.0, width, comm.size, axis=0)
    solver = _solver(
        comm, x, r, v, partition, config, walls, (0.0, -GRAVITY), block_sweeps=block_sweeps,
        **options,
    )  # fmt: skip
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
    serial = _serial_deposit(columns, rows, steps, dt, seed, jitter)
    serial_pn = serial["pn"]
    # contacts carrying more than 1e-3 of the mean pair force (not those at round-off)
    cut = 1e-3 * serial_pn[serial_pn > 0].mean()
    return {
        "ranks": comm.size,
        "packing_fraction": _packing(xd, rd, columns, width),
        "serial_packing_fraction": serial["packing_fraction"],
        "coordination": 2.0 * int(np.sum(pair_pn > 0)) / n,
        "serial_coordination": 2.0 * int(np.sum(serial_pn > 0)) / n,
        "coordination_above_1e-3": 2.0 * int(np.sum(pair_pn > cut)) / n,
        "serial_coordination_above_1e-3": 2.0 * int(np.sum(serial_pn > cut)) / n,
        "cap_hits": int(caps),
        "serial_cap_hits": serial["cap_hits"],
        "mean_exchanges": float(np.mean(exchanges)),
        "wall_time": float(max(comm.allgather(elapsed))),
    }


def deposit_ensemble(
    comm, members=4, serial_members=8, columns=24, rows=12, steps=800, dt=2e-4, seed=3
) -> dict:
    """Realisations of one deposit (``deposit(jitter=k)``): the bed is chaotic (velocities
    perturbed by 1e-9 m/s move the serial packing fraction by 0.8 % and the coordination by
    2 %), so the distributed solver is compared with the serial one by ensemble means:
    ``members`` distributed runs and ``serial_members`` serial ones (shared out over the
    ranks): the means, standard deviations and each member's values."""
    runs = [deposit(comm, columns, rows, steps, dt, seed=seed, jitter=k) for k in range(members)]
    mine = [
        _serial_deposit(columns, rows, steps, dt, seed, jitter=k)
        for k in range(serial_members)
        if k % comm.size == comm.rank
    ]
    n = columns * rows
    serial = sum(comm.allgather([(s["packing_fraction"], 2.0 * int(np.sum(s["pn"] > 0)) / n)
                                 for s in mine]), [])  # fmt: skip
    out = {"ranks": comm.size, "members": members, "serial_members": serial_members}
    for name, values, serial_values in (
        ("packing_fraction", [run["packing_fraction"] for run in runs], [s[0] for s in serial]),
        ("coordination", [run["coordination"] for run in runs], [s[1] for s in serial]),
    ):
        out[name] = values
        out[f"serial_{name}"] = serial_values
        for label, sample in (("", values), ("serial_", serial_values)):
            out[f"{label}{name}_mean"] = float(np.mean(sample))
            out[f"{label}{name}_std"] = float(np.std(sample, ddof=1))
    out["cap_hits"] = [run["cap_hits"] for run in runs]
    out["mean_exchanges"] = [run["mean_exchanges"] for run in runs]
    return out


class _Sectors:
    """Owner ranks of points: equal angular sectors about ``centre`` (a triple junction there
    on 3 ranks)."""

    def __init__(self, centre, size):
        self.centre, self.size = np.asarray(centre, np.float64), size

    def __call__(self, x):
        d = np.asarray(x) - self.centre
        turn = (np.arctan2(d[:, 1], d[:, 0]) / (2.0 * np.pi)) % 1.0
        return np.minimum((turn * self.size).astype(np.int64), self.size - 1)


def junction(comm, centre=(5.0e-3, 2.0e-3), dt=1e-3, max_iterations=40000) -> dict:
    """The fluidised-bed demo's bed (162 disks, r 0.2-0.3 mm, deposited in a 10 x 8.5 mm box)
    under its buoyant weight (0.68 of its weight: glass in ethanol), cut into ``comm.size``
    sectors about ``centre`` [m]; one step of ``dt`` [s] from zero impulses (the hardest:
    9,870 serial sweeps), against the serial solve of the same step: sweeps, the largest
    velocity difference [m/s], and the walls' impulse over the buoyant weight's."""
    from grains.generation import deposit as make_bed

    config = GrainsConfig(
        contact=ContactConfig(friction=0.3),
        generation=GenerationConfig(count=162, radius_min=2e-4, radius_max=3e-4, seed=2),
        gauss_seidel=GaussSeidelConfig(tolerance=2e-6, max_iterations=max_iterations),
    )
    lo, hi = [0.0, 0.0], [0.01, 0.0085]
    bed = make_bed(config, lo, hi, gravity=GRAVITY).state
    x, r = bed.x, bed.r
    lift = (1.0 - BUOYANT_FRACTION) * GRAVITY  # [m/s^2] the liquid's push per unit mass
    partition = _Sectors(centre, comm.size)
    mine = partition(x) == comm.rank
    state = GrainState.from_radii(x[mine], r[mine], DENSITY)
    walls = Walls.box(lo, hi, open_top=True)
    solver = DistributedGrainSolver(
        comm, state, np.flatnonzero(mine), config, walls.copy(), (0.0, -GRAVITY),
        owner_of=partition,
    )  # fmt: skip
    with np.errstate(all="ignore"):  # (a diverging solve is reported, not raised)
        stats = solver.step(dt, np.c_[np.zeros(state.n), lift * state.m])
    v = np.concatenate(comm.allgather(solver.state.v))
    ids = np.concatenate(comm.allgather(solver.ids))
    serial_state = GrainState.from_radii(x, r, DENSITY)
    serial = GrainSolver(serial_state, config, walls.copy(), gravity=(0.0, -GRAVITY))
    serial_stats = serial.step(dt, np.c_[np.zeros(x.shape[0]), lift * serial_state.m])
    buoyant = float(np.sum(serial_state.m)) * BUOYANT_FRACTION * GRAVITY * dt
    return {
        "ranks": comm.size,
        "grains_on_each_rank": [int(k) for k in comm.allgather(state.n)],
        "sweeps": int(stats.iterations),
        "converged": bool(stats.residual < stats.tolerance),
        "serial_sweeps": int(serial_stats.iterations),
        "tolerance": float(stats.tolerance),
        "largest_velocity_difference": float(np.abs(v - serial_state.v[ids]).max()),
        "walls_over_buoyant_weight": float(-solver.wall_impulses()[:, 1].sum() / buoyant),
    }


SCENES = {
    "column": column,
    "collisions": collisions,
    "crossing": crossing,
    "deposit": deposit,
    "deposit_ensemble": deposit_ensemble,
    "junction": junction,
}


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
