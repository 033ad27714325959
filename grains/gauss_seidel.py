"""Nonlinear Gauss–Seidel over contacts (Moreau–Jean, inelastic, Coulomb friction).

Bodies and contacts are rows of two packed arrays, so that one contact update reads two body
rows and one contact row.

Body rows ``B`` (grains in sorted order, then one row per wall):
  2D: vx, vy, s, w_m, w_i;   3D: vx, vy, vz, sx, sy, sz, w_m, w_i
with ``s = r * omega`` (the rim velocity), ``w_m`` the inverse (effective) mass and
``w_i = r^2 / I`` the rotational compliance at the rim. Walls and fixed grains have w = 0.

Contact rows ``C`` (normal ``n`` from body i to body j):
  2D: nx, ny, bias, m_n, m_t, mu, pn, pt;   3D: nx, ny, nz, bias, m_n, m_t, mu, pn, ptx, pty, ptz
with ``bias = gap / dt``, ``m_n = 1 / (w_m,i + w_m,j)``, ``m_t = 1 / (m_n^-1 + w_i,i + w_i,j)``
(the Delassus operator of two disks or spheres is diagonal in the contact frame), ``pn``, ``pt``
the impulses [N s] on body j (the opposite on body i); in 2D the tangent is (-ny, nx).

One local solve (exact for that contact, all others frozen):
  u_n = (v_j - v_i) . n,  u_t = tangential part of (v_j - v_i) - (s_i + s_j) x n
  pn <- max(0, pn - m_n (u_n + gap/dt))           (g + dt u_n >= 0, complementary to pn)
  pt <- proj_{|pt| <= mu pn} (pt - m_t u_t)       (stick, or slide against the slip)

Iteration: sweeps over the contacts in memory order (grains and their contacts are in cell
order, so the two body rows of a contact are near the rows of the previous one). A full sweep
over every candidate contact measures the residual (the largest change of a contact's relative
velocity [m/s]); while it is ``tol`` or more, the contacts that carry an impulse (pn > 0) are
swept on their own until none of them changes by ``tol``, then a full sweep again. The
iteration stops after a full sweep with a residual below ``tol``, or after ``max_iter``
sweeps of either kind (the cap). Returns (sweeps, residual of the last full sweep, local
solves).

A work-list variant (re-solving only the contacts next to a change, as MigFlow's queue does)
was measured slower: its random access runs at ~5e6 solves/s against 5e7 for the plain sweep,
and it saves too few solves to make up for it (bench/grains_step.py, 2,400 disks).
"""

import numba
import numpy as np

BODY_COLUMNS = {2: 5, 3: 8}
CONTACT_COLUMNS = {2: 8, 3: 11}


@numba.njit(cache=True)
def _apply_2d(B, i, j, nx, ny, dpn, dpt):
    px = dpn * nx - dpt * ny
    py = dpn * ny + dpt * nx
    wj = B[j, 3]
    wi = B[i, 3]
    B[j, 0] += wj * px
    B[j, 1] += wj * py
    B[j, 2] -= B[j, 4] * dpt
    B[i, 0] -= wi * px
    B[i, 1] -= wi * py
    B[i, 2] -= B[i, 4] * dpt


@numba.njit(cache=True)
def _solve_2d(B, C, k, i, j):
    """One local solve of contact k; returns the relative velocity change [m/s]."""
    nx = C[k, 0]
    ny = C[k, 1]
    dvx = B[j, 0] - B[i, 0]
    dvy = B[j, 1] - B[i, 1]
    un = dvx * nx + dvy * ny
    ut = dvy * nx - dvx * ny - (B[i, 2] + B[j, 2])
    mn = C[k, 3]
    mt = C[k, 4]
    pn0 = C[k, 6]
    pt0 = C[k, 7]
    pn = pn0 - mn * (un + C[k, 2])
    if pn < 0.0:
        pn = 0.0
    lim = C[k, 5] * pn
    pt = pt0 - mt * ut
    if pt > lim:
        pt = lim
    elif pt < -lim:
        pt = -lim
    dpn = pn - pn0
    dpt = pt - pt0
    if dpn == 0.0 and dpt == 0.0:
        return 0.0
    C[k, 6] = pn
    C[k, 7] = pt
    _apply_2d(B, i, j, nx, ny, dpn, dpt)
    # an update implies m_n, m_t > 0 (both are 0 only between two fixed bodies)
    return max(abs(dpn) / mn, abs(dpt) / mt)


@numba.njit(cache=True)
def _apply_3d(B, i, j, n0, n1, n2, dpn, t0, t1, t2):
    px = dpn * n0 + t0
    py = dpn * n1 + t1
    pz = dpn * n2 + t2
    # n x dpt
    cx = n1 * t2 - n2 * t1
    cy = n2 * t0 - n0 * t2
    cz = n0 * t1 - n1 * t0
    wj = B[j, 6]
    kj = B[j, 7]
    B[j, 0] += wj * px
    B[j, 1] += wj * py
    B[j, 2] += wj * pz
    B[j, 3] -= kj * cx
    B[j, 4] -= kj * cy
    B[j, 5] -= kj * cz
    wi = B[i, 6]
    ki = B[i, 7]
    B[i, 0] -= wi * px
    B[i, 1] -= wi * py
    B[i, 2] -= wi * pz
    B[i, 3] -= ki * cx
    B[i, 4] -= ki * cy
    B[i, 5] -= ki * cz


@numba.njit(cache=True)
def _solve_3d(B, C, k, i, j):
    """One local solve of contact k; returns the relative velocity change [m/s]."""
    n0 = C[k, 0]
    n1 = C[k, 1]
    n2 = C[k, 2]
    # relative velocity u = v_j - v_i - (s_i + s_j) x n
    sx = B[i, 3] + B[j, 3]
    sy = B[i, 4] + B[j, 4]
    sz = B[i, 5] + B[j, 5]
    u0 = B[j, 0] - B[i, 0] - (sy * n2 - sz * n1)
    u1 = B[j, 1] - B[i, 1] - (sz * n0 - sx * n2)
    u2 = B[j, 2] - B[i, 2] - (sx * n1 - sy * n0)
    un = u0 * n0 + u1 * n1 + u2 * n2
    ut0 = u0 - un * n0
    ut1 = u1 - un * n1
    ut2 = u2 - un * n2
    mn = C[k, 4]
    mt = C[k, 5]
    pn0 = C[k, 7]
    pn = pn0 - mn * (un + C[k, 3])
    if pn < 0.0:
        pn = 0.0
    q0 = C[k, 8]
    q1 = C[k, 9]
    q2 = C[k, 10]
    p0 = q0 - mt * ut0
    p1 = q1 - mt * ut1
    p2 = q2 - mt * ut2
    lim = C[k, 6] * pn
    norm2 = p0 * p0 + p1 * p1 + p2 * p2
    if norm2 > lim * lim:
        scale = lim / np.sqrt(norm2)
        p0 *= scale
        p1 *= scale
        p2 *= scale
    dpn = pn - pn0
    d0 = p0 - q0
    d1 = p1 - q1
    d2 = p2 - q2
    if dpn == 0.0 and d0 == 0.0 and d1 == 0.0 and d2 == 0.0:
        return 0.0
    C[k, 7] = pn
    C[k, 8] = p0
    C[k, 9] = p1
    C[k, 10] = p2
    _apply_3d(B, i, j, n0, n1, n2, dpn, d0, d1, d2)
    return max(abs(dpn) / mn, np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) / mt)


@numba.njit(cache=True)
def warm_start(B, C, ci, cj):
    """Apply the impulses stored in ``C`` (those of the previous step) to the bodies."""
    if B.shape[1] == 5:  # 2D rows
        for k in range(C.shape[0]):
            if C[k, 6] != 0.0 or C[k, 7] != 0.0:
                _apply_2d(B, ci[k], cj[k], C[k, 0], C[k, 1], C[k, 6], C[k, 7])
    else:
        for k in range(C.shape[0]):
            if C[k, 7] != 0.0 or C[k, 8] != 0.0 or C[k, 9] != 0.0 or C[k, 10] != 0.0:
                _apply_3d(
                    B, ci[k], cj[k], C[k, 0], C[k, 1], C[k, 2], C[k, 7], C[k, 8], C[k, 9], C[k, 10]
                )


@numba.njit(cache=True)
def _sweep(B, C, ci, cj, dim, contacts, count):
    """Solve ``contacts[:count]`` once in that order; the largest change [m/s]."""
    res = 0.0
    if dim == 2:
        for e in range(count):
            k = contacts[e]
            du = _solve_2d(B, C, k, ci[k], cj[k])
            if du > res:
                res = du
    else:
        for e in range(count):
            k = contacts[e]
            du = _solve_3d(B, C, k, ci[k], cj[k])
            if du > res:
                res = du
    return res


@numba.njit(cache=True)
def _iterate(B, C, ci, cj, tol, max_iter, dim):
    nc = C.shape[0]
    col_pn = 6 if dim == 2 else 7
    everything = np.arange(nc)
    active = np.empty(nc, np.int64)
    sweeps = 0
    solves = 0
    res = 0.0
    while sweeps < max_iter:
        res = _sweep(B, C, ci, cj, dim, everything, nc)
        sweeps += 1
        solves += nc
        if res < tol:
            break
        count = 0
        for k in range(nc):
            if C[k, col_pn] > 0.0:
                active[count] = k
                count += 1
        while sweeps < max_iter:
            sub = _sweep(B, C, ci, cj, dim, active, count)
            sweeps += 1
            solves += count
            if sub < tol:
                break
    return sweeps, res, solves


@numba.njit(cache=True)
def gauss_seidel_2d(B, C, ci, cj, tol, max_iter):
    """Warm start from the impulses in ``C``, then sweep (see the module docstring)."""
    warm_start(B, C, ci, cj)
    return _iterate(B, C, ci, cj, tol, max_iter, 2)


@numba.njit(cache=True)
def gauss_seidel_3d(B, C, ci, cj, tol, max_iter):
    """Warm start from the impulses in ``C``, then sweep (see the module docstring)."""
    warm_start(B, C, ci, cj)
    return _iterate(B, C, ci, cj, tol, max_iter, 3)
