"""Ownership and halos of grains distributed over ranks, as plain arrays (no MPI here).

A grain belongs to the rank that owns the point at its centre (``owner_of``: the mesh
partition in a coupled scene, ``SlabPartition`` for grains alone). Ranks keep ghost copies of
their neighbours' grains within a halo: space is cut into cubes of the halo width ``h`` (at
least the contact reach 2 r_max + alert), and a grain is copied to every rank that owns a grain
in one of the 3^dim cubes around its own. Two grains that can touch (centres closer than
2 r_max + alert <= h) lie in neighbouring cubes, so each rank sees the other's grain.
"""

import numpy as np

_AXIS_SPAN = 1 << 20  # cube coordinates per axis in a cube key (a bed 1e6 halos wide)


class SlabPartition:
    """Ranks own equal slabs of ``[lo, hi]`` along ``axis``: ``owner_of(x)`` for grains
    without a mesh; points outside the interval belong to the first or the last slab."""

    def __init__(self, lo: float, hi: float, size: int, axis: int = 0):
        if not hi > lo:
            raise ValueError(f"hi: must be > lo (got lo {lo!r}, hi {hi!r})")
        if size < 1:
            raise ValueError(f"size: must be >= 1 (got {size!r})")
        self.lo, self.hi, self.size, self.axis = float(lo), float(hi), int(size), int(axis)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        s = (np.asarray(x)[:, self.axis] - self.lo) / (self.hi - self.lo)
        return np.clip(np.floor(s * self.size), 0, self.size - 1).astype(np.int32)


def cube_keys(x: np.ndarray, origin: np.ndarray, width: float) -> np.ndarray:
    """(n, 3) integer cube coordinates of the points ``x`` (n, dim) in cubes of ``width`` [m]
    from ``origin`` (missing axes 0)."""
    n, dim = x.shape
    c = np.zeros((n, 3), np.int64)
    c[:, :dim] = np.floor((x - origin) / width).astype(np.int64)
    if c.size and (c.min() < 0 or c.max() >= _AXIS_SPAN - 1):
        raise ValueError(f"halo: the bed spans more than {_AXIS_SPAN - 2} halo widths")
    return c


def linear_keys(c: np.ndarray) -> np.ndarray:
    """One int64 per row of cube coordinates (n, 3)."""
    return c[:, 0] + _AXIS_SPAN * (c[:, 1] + _AXIS_SPAN * c[:, 2])


def ghost_rows(
    cubes: np.ndarray, occupied: list[np.ndarray], rank: int, dim: int
) -> list[np.ndarray]:
    """For every rank q, the rows of this rank's grains (cube coordinates ``cubes``) that q
    keeps as ghosts: those with one of the 3^dim neighbouring cubes in ``occupied[q]`` (the
    sorted keys of the cubes that q's grains occupy); none for ``rank`` itself."""
    offsets = np.stack(np.meshgrid(*[np.arange(-1, 2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    if dim == 2:
        offsets = offsets[offsets[:, 2] == 0]
    # the test is made once per occupied cube (tens of grains share one), then spread to rows;
    # linear_keys is linear: the key of cube c + o is key(c) + key(o)
    own, grain_cube = np.unique(linear_keys(cubes), return_inverse=True)
    near = [own + linear_keys(o[None, :])[0] for o in offsets]
    rows = []
    for q, keys in enumerate(occupied):
        if q == rank or keys.size == 0 or cubes.shape[0] == 0:
            rows.append(np.zeros(0, np.int64))
            continue
        hit = np.zeros(own.shape[0], bool)
        for k in near:
            hit |= np.isin(k, keys)
        rows.append(np.flatnonzero(hit[grain_cube]))
    return rows


class ExchangePlan:
    """Rows moved between ranks with counts fixed for a step: ``forward`` sends rows stacked by
    destination (``send_counts[q]`` to rank q) and returns those received, stacked by source;
    ``reverse`` sends rows in the received layout back to their sources. One ``Alltoallv`` a
    move. ``comm`` is an mpi4py communicator (grains never import mpi4py: the caller brings
    it)."""

    def __init__(self, comm, send_counts):
        self.comm = comm
        self.send_counts = np.asarray(send_counts, np.int64)
        self.recv_counts = np.array(comm.alltoall(self.send_counts.tolist()), np.int64)

    def forward(self, rows: np.ndarray, width: int) -> np.ndarray:
        return self._move(rows, self.send_counts, self.recv_counts, width)

    def reverse(self, rows: np.ndarray, width: int) -> np.ndarray:
        return self._move(rows, self.recv_counts, self.send_counts, width)

    def _move(self, rows, send_counts, recv_counts, width):
        send = np.ascontiguousarray(rows, np.float64).reshape(-1, width)
        if self.comm.size == 1:
            return send.copy()
        recv = np.empty((int(recv_counts.sum()), width))
        sc, rc = send_counts * width, recv_counts * width
        sd = np.concatenate([[0], np.cumsum(sc)[:-1]])
        rd = np.concatenate([[0], np.cumsum(rc)[:-1]])
        self.comm.Alltoallv([send, (sc, sd)], [recv, (rc, rd)])
        return recv


def exchange(comm, blocks: list[np.ndarray], width: int) -> np.ndarray:
    """Send ``blocks[q]`` ((rows, width) float arrays) to every rank q once; returns the rows
    received, stacked by source rank."""
    plan = ExchangePlan(comm, [b.shape[0] for b in blocks])
    return plan.forward(np.concatenate([b.reshape(-1, width) for b in blocks]), width)
