"""The normal correction of ``grains.gauss_seidel`` (step 1 of its iteration) over all ranks:
the loaded contacts' normal impulses solved together as equalities by Jacobi-preconditioned
conjugate gradients, the tangential ones frozen, then projected back onto pn >= 0 and the
friction cone.

Each rank holds the rows of its own contacts; a Delassus product scatters the direction's
impulses into its bodies' velocities (owned and ghost rows), sums the ghost rows onto their
owners and copies the owners' rows back (``accumulate``), then gathers the normal relative
velocities. Dot products and maxima are over all ranks (``total``, ``largest``). Without it a
load crosses a rank boundary only by block iterations, one exchange at a time (a 100-grain
column cut in two: about 80 exchanges a step at rest, 745 from zero impulses).
"""

import numpy as np


def _columns(dim):
    """(bias, m_n, mu, pn) columns of a contact row and the w_m, w_i columns of a body row."""
    return dim, dim + 1, dim + 3, dim + 4, (3, 4) if dim == 2 else (6, 7)


def normal_residual(B, C, ci, cj, active, dim):
    """r = -(u_n + gap / dt) of the ``active`` contacts [m/s]."""
    col_b = dim
    n = C[active, :dim]
    du = B[cj[active], :dim] - B[ci[active], :dim]
    return -(np.einsum("ij,ij->i", du, n) + C[active, col_b])


def apply_impulses(B, C, ci, cj, active, dpn, dpt, dim):
    """Add the impulse changes (normal ``dpn``, tangential ``dpt``: (m,) in 2D, (m, 3) in 3D)
    of the ``active`` contacts to their bodies' rows (as ``gauss_seidel._apply_2d/3d``)."""
    _, _, _, _, (cw, ck) = _columns(dim)
    i, j = ci[active], cj[active]
    n = C[active, :dim]
    if dim == 2:
        p = dpn[:, None] * n + dpt[:, None] * np.c_[-n[:, 1], n[:, 0]]
        turn = -dpt[:, None]  # both rims turn the same way
    else:
        p = dpn[:, None] * n + dpt
        turn = -np.cross(n, dpt)
    rows = np.concatenate([j, i])
    moves = np.concatenate([B[j, cw, None] * p, -B[i, cw, None] * p])
    np.add.at(B, (rows[:, None], np.arange(dim)[None, :]), moves)
    ns = turn.shape[1]
    spin = np.concatenate([B[j, ck, None] * turn, B[i, ck, None] * turn])
    np.add.at(B, (rows[:, None], dim + np.arange(ns)[None, :]), spin)


def normal_correction(B, C, ci, cj, tol, dim, accumulate, total, largest, max_iterations):
    """Correct the loaded contacts' normal impulses in ``C`` and the bodies' velocities in
    ``B`` together (all ranks call it); returns the CG iterations. ``accumulate(dv)`` makes
    body-row increments (nb, k) consistent over the ranks in place; ``total(values)`` and
    ``largest(values)`` reduce per-rank numbers over all ranks. Keeps the best iterate; undoes
    a correction that multiplies the largest normal residual by more than 100 (as the serial
    correction does, against a singular Delassus operator); returns -1 then."""
    _, col_mn, col_mu, col_pn, (cw, _) = _columns(dim)
    active = np.flatnonzero((C[:, col_pn] > 0.0) & (C[:, col_mn] > 0.0))
    i, j = ci[active], cj[active]
    n = C[active, :dim]
    m = C[active, col_mn]
    wi, wj = B[i, cw], B[j, cw]
    r = normal_residual(B, C, ci, cj, active, dim)
    r0 = largest(np.abs(r).max() if r.size else 0.0)
    if not r0 >= tol:
        return 0
    count = int(total(float(active.size)))
    max_cg = 20 * int(np.sqrt(count)) + 50
    if max_iterations is not None:
        max_cg = min(max_cg, max_iterations)
    z = m * r
    d = z.copy()
    rz = total(float(r @ z))
    x = np.zeros(active.size)
    x_best, best = x.copy(), r0
    nb = B.shape[0]
    dv = np.zeros((nb, dim))
    it = 0
    while it < max_cg:
        for c in range(dim):  # bincount: the scatter-add, 10-50 times np.add.at's speed
            dv[:, c] = np.bincount(j, wj * d * n[:, c], nb) - np.bincount(i, wi * d * n[:, c], nb)
        accumulate(dv)
        q = np.einsum("ij,ij->i", dv[j] - dv[i], n)
        dq = total(float(d @ q))
        if not dq > 0.0:
            break
        a = rz / dq
        x += a * d
        r -= a * q
        rmax = largest(np.abs(r).max() if r.size else 0.0)
        rz_new = total(float(r @ (m * r)))
        it += 1
        if rmax < best:
            best, x_best = rmax, x.copy()
        if rmax < tol or not rmax < 1e2 * best:
            break
        d = m * r + (rz_new / rz) * d
        rz = rz_new
    if not best < r0:
        return it
    saved_B, saved_C = B.copy(), C[active].copy()
    pn0 = C[active, col_pn]
    pn = np.maximum(0.0, pn0 + x_best)
    lim = C[active, col_mu] * pn
    if dim == 2:
        pt0 = C[active, 7]
        pt = np.clip(pt0, -lim, lim)
        C[active, 7] = pt
    else:
        pt0 = C[active, 8:11]
        norm = np.linalg.norm(pt0, axis=1)
        scale = np.where(norm > lim, lim / np.where(norm > 0, norm, 1.0), 1.0)
        pt = pt0 * scale[:, None]
        C[active, 8:11] = pt
    C[active, col_pn] = pn
    trial = B.copy()
    apply_impulses(trial, C, ci, cj, active, pn - pn0, pt - pt0, dim)
    increment = trial - B
    accumulate(increment)
    B += increment
    after = largest(np.abs(normal_residual(B, C, ci, cj, active, dim)).max() if r.size else 0.0)
    if not after <= 100.0 * r0 + tol:
        B[:] = saved_B
        C[active] = saved_C
        return -1
    return it
