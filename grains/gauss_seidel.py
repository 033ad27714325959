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
velocity [m/s]). While it is ``tol`` or more:
  1. the normal impulses of the contacts that carry one (pn > 0) are solved together as
     equalities by conjugate gradients, the tangential impulses frozen, then projected back
     onto pn >= 0 and the friction cone (Gauss–Seidel alone needs O(layers^2) sweeps to carry
     a load through a deep bed, CG O(layers) iterations);
  2. those contacts are swept on their own until none of them changes by ``tol`` (at most
     ACTIVE_SWEEPS times), for disks over-relaxed by ``relaxation`` (omega, projected SOR:
     pn <- max(0, pn - omega m_n (u_n + gap/dt)), pt <- proj(pt - omega m_t u_t); the same
     fixed points as omega = 1) until half the cap, plainly after it; a relaxed change is
     omega times the plain step, so those sweeps stop below omega ``tol``;
  3. a full sweep again.
The iteration stops after a full sweep with a residual below ``tol``, or after ``max_iter``
sweeps of either kind (the cap). The answer is whatever the sweeps accept: steps 1 and 2 only
give them a better start, and the full sweeps that measure the residual are never relaxed,
so the stopping rule is the one of omega = 1. Returns (sweeps, residual of the last full
sweep, local solves, CG iterations).

Hele-Shaw plates (disks, ``gauss_seidel_plates_2d``): each grain also rubs on the two plates that
bound the cell, a Coulomb friction with its own cone. Its normal force on each plate follows
Janssen's redirection of the in-plane load: N = K (r / 2 b) sum_c f_n (K times the grain's mean
in-plane stress, from its contacts' normal forces f_n per metre of depth, over its share of the
plates; K the Janssen coefficient, b the gap). So the grain's plate impulse q (a vector in the
plane, on the grain) obeys |q| <= 2 mu_p N dt = ``plate`` sum_c pn, with ``plate`` = mu_p K r / b,
and its local solve (the limit frozen at the current pn) is

  q <- proj_{|q| <= plate sum_c pn} (q - m v)        (stick: v = 0, or slide against v)

A sweep over the grains follows every full sweep over the contacts and every sweep over the
loaded ones, and its largest velocity change enters the residual: the stopping rule holds for
the plates as for the contacts. With plates there is no normal correction (step 1 above): it
solves the loads with the plate impulses frozen, and the next plate sweep undoes it (a
30-grain column sliding down: still 1.6e-4 m/s after 5,000 sweeps with it, 1e-6 m/s in 446
without). Nor is it needed where the plates hold the bed: they carry a
load to the walls within about a Janssen length b / (mu_p K), so the sweeps need not carry it
through the bed (a 400-layer seated bed at mu_p K = 0.3: 2,865 sweeps from zero impulses,
then 1 a step; docs/performance.md, "Plate friction").

The local solve is written out inside the sweep loops: as a separate numba function it was
not inlined, and each call passed both arrays as 17 words on the stack (the same bits written
out; A/B sweep rates on the loaded 2-core machine: +17 % to +30 % in one run, within noise in
another; numba's inline="always" does the same at 5x the compile time).

Measured on 2,400 settling disks (bench/grains_step.py): a work-list (re-solving only the
contacts next to a change, as MigFlow's queue does) runs at ~5e6 solves/s against 5e7 for
plain sweeps and saves too few solves; without step 1 every step needs ~180 sweeps, and the
velocity error each step leaves (~tol / (1 - rho)) comes back at the next one.
"""

import numba
import numpy as np

BODY_COLUMNS = {2: 5, 3: 8}
CONTACT_COLUMNS = {2: 8, 3: 11}
IMPULSE_COLUMNS = {2: slice(6, 8), 3: slice(7, 11)}  # pn, then pt (3D: a vector)
ACTIVE_SWEEPS = 20  # sweeps over the loaded contacts between two full sweeps, at most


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


@numba.njit(cache=True, inline="always")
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
def warm_start(B, C, ci, cj):
    """Apply the impulses stored in ``C`` (those of the previous step) to the bodies."""
    if C.shape[1] == 8:  # 2D rows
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
def _sweep_2d(B, C, ci, cj, contacts, count, relax):
    """One local solve of each of ``contacts[:count]`` in that order; the largest change of a
    contact's relative velocity [m/s], measured as |dp| (w_i + w_j) (= |dp| / m, no
    division). Each row is read once and written once (not at all when the impulses do not
    change: an open candidate), the projections are selects (the friction clamp as two
    one-sided selects: as one nested conditional LLVM made it two data-dependent branches;
    the same bits, 3 % off the depot's Gauss-Seidel time). The indices are unsigned, so
    numba emits no negative-index wraparound on the body reads (the same bits).

    ``relax`` (omega) over-relaxes the local solve: pn <- max(0, pn - omega m_n (u_n +
    gap/dt)), pt <- proj(pt - omega m_t u_t), the projected SOR step, whose fixed points are
    those of omega = 1 (the contact conditions) for any omega > 0; omega = 1 is the plain
    local solve, bit for bit (1.0 * m_n = m_n)."""
    res = 0.0
    for e in range(count):
        k = np.uint64(contacts[e])
        i = np.uint64(ci[k])
        j = np.uint64(cj[k])
        nx = C[k, 0]
        ny = C[k, 1]
        vix = B[i, 0]
        viy = B[i, 1]
        si = B[i, 2]
        wi = B[i, 3]
        ki = B[i, 4]
        vjx = B[j, 0]
        vjy = B[j, 1]
        sj = B[j, 2]
        wj = B[j, 3]
        kj = B[j, 4]
        dvx = vjx - vix
        dvy = vjy - viy
        un = dvx * nx + dvy * ny
        ut = dvy * nx - dvx * ny - (si + sj)
        pn0 = C[k, 6]
        pt0 = C[k, 7]
        pn = pn0 - (relax * C[k, 3]) * (un + C[k, 2])
        pn = 0.0 if pn < 0.0 else pn
        lim = C[k, 5] * pn
        pt = pt0 - (relax * C[k, 4]) * ut
        pt = lim if pt > lim else pt
        pt = -lim if pt < -lim else pt
        dpn = pn - pn0
        dpt = pt - pt0
        if dpn == 0.0 and dpt == 0.0:
            continue
        C[k, 6] = pn
        C[k, 7] = pt
        px = dpn * nx - dpt * ny
        py = dpn * ny + dpt * nx
        B[j, 0] = vjx + wj * px
        B[j, 1] = vjy + wj * py
        B[j, 2] = sj - kj * dpt
        B[i, 0] = vix - wi * px
        B[i, 1] = viy - wi * py
        B[i, 2] = si - ki * dpt
        wn = wi + wj
        du = max(abs(dpn) * wn, abs(dpt) * (wn + ki + kj))
        if du > res:
            res = du
    return res


@numba.njit(cache=True)
def _sweep_3d(B, C, ci, cj, contacts, count):
    """As ``_sweep_2d`` for spheres (75 % of the settling lattice's candidates stay open).

    A candidate that stays open (pn stays 0, no tangential impulse) is left as soon as its
    normal impulse is known: the friction projection would give pt = 0 anyway (lim = 0),
    so the same bits without a square root and a division. The indices are unsigned, so
    numba emits no negative-index wraparound on the 2 x 8 body reads (the same bits;
    12,000 settling spheres, sweeps from zero impulses: 4.8e7 -> 6.6e7 updates per CPU s
    from the early exit, -> 7.5e7 with unsigned indices)."""
    res = 0.0
    for e in range(count):
        k = np.uint64(contacts[e])
        i = np.uint64(ci[k])
        j = np.uint64(cj[k])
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
        pn0 = C[k, 7]
        pn = pn0 - C[k, 4] * (un + C[k, 3])
        pn = 0.0 if pn < 0.0 else pn
        q0 = C[k, 8]
        q1 = C[k, 9]
        q2 = C[k, 10]
        if pn == 0.0 and pn0 == 0.0 and q0 == 0.0 and q1 == 0.0 and q2 == 0.0:
            continue
        mt = C[k, 5]
        p0 = q0 - mt * (u0 - un * n0)
        p1 = q1 - mt * (u1 - un * n1)
        p2 = q2 - mt * (u2 - un * n2)
        lim = C[k, 6] * pn
        norm2 = p0 * p0 + p1 * p1 + p2 * p2
        if norm2 > lim * lim:
            scale = lim / np.sqrt(norm2)
            p0 *= scale
            p1 *= scale
            p2 *= scale
        dpn = pn - pn0
        t0 = p0 - q0
        t1 = p1 - q1
        t2 = p2 - q2
        if dpn == 0.0 and t0 == 0.0 and t1 == 0.0 and t2 == 0.0:
            continue
        C[k, 7] = pn
        C[k, 8] = p0
        C[k, 9] = p1
        C[k, 10] = p2
        _apply_3d(B, i, j, n0, n1, n2, dpn, t0, t1, t2)
        wi = B[i, 6]
        wj = B[j, 6]
        ki = B[i, 7]
        kj = B[j, 7]
        wn = wi + wj
        du = max(abs(dpn) * wn, np.sqrt(t0 * t0 + t1 * t1 + t2 * t2) * (wn + ki + kj))
        if du > res:
            res = du
    return res


@numba.njit(cache=True)
def _sweep(B, C, ci, cj, dim, contacts, count):
    """Solve ``contacts[:count]`` once in that order; the largest change [m/s]."""
    if dim == 2:
        return _sweep_2d(B, C, ci, cj, contacts, count, 1.0)
    return _sweep_3d(B, C, ci, cj, contacts, count)


@numba.njit(cache=True)
def _sweep_relaxed(B, C, ci, cj, dim, contacts, count, relax):
    """``_sweep`` with the local solves over-relaxed by ``relax`` (disks; spheres: plain)."""
    if dim == 2:
        return _sweep_2d(B, C, ci, cj, contacts, count, relax)
    return _sweep_3d(B, C, ci, cj, contacts, count)


def full_sweep(B, C, ci, cj, dim):
    """Solve every contact once in memory order; the largest change [m/s]."""
    return _sweep(B, C, ci, cj, dim, np.arange(C.shape[0]), C.shape[0])


@numba.njit(cache=True)
def _gather_normals_3d(B, C, ci, cj, active, count):
    """The active contacts' bodies, normals (count, 3) and inverse masses (count, 2: body i,
    body j), contiguous in the order of ``active`` (spheres)."""
    col_w = 6
    ai = np.empty(count, np.int64)
    aj = np.empty(count, np.int64)
    nrm = np.zeros((count, 3))
    w = np.empty((count, 2))
    for e in range(count):
        k = active[e]
        i = ci[k]
        j = cj[k]
        ai[e] = i
        aj[e] = j
        for c in range(3):
            nrm[e, c] = C[k, c]
        w[e, 0] = B[i, col_w]
        w[e, 1] = B[j, col_w]
    return ai, aj, nrm, w


@numba.njit(cache=True)
def _normal_delassus(ai, aj, nrm, w, d, dv, q):
    """q = W d: the normal relative velocities that normal impulses ``d`` give (normals pass
    through the centres, so no spin); ``dv`` (bodies, 3) is scratch."""
    count = ai.shape[0]
    for e in range(count):
        i = ai[e]
        j = aj[e]
        dv[i, 0] = 0.0
        dv[i, 1] = 0.0
        dv[i, 2] = 0.0
        dv[j, 0] = 0.0
        dv[j, 1] = 0.0
        dv[j, 2] = 0.0
    for e in range(count):
        i = ai[e]
        j = aj[e]
        p0 = d[e] * nrm[e, 0]
        p1 = d[e] * nrm[e, 1]
        p2 = d[e] * nrm[e, 2]
        wi = w[e, 0]
        wj = w[e, 1]
        dv[j, 0] += wj * p0
        dv[j, 1] += wj * p1
        dv[j, 2] += wj * p2
        dv[i, 0] -= wi * p0
        dv[i, 1] -= wi * p1
        dv[i, 2] -= wi * p2
    for e in range(count):
        i = ai[e]
        j = aj[e]
        q[e] = (
            (dv[j, 0] - dv[i, 0]) * nrm[e, 0]
            + (dv[j, 1] - dv[i, 1]) * nrm[e, 1]
            + (dv[j, 2] - dv[i, 2]) * nrm[e, 2]
        )


@numba.njit(cache=True)
def _normal_residual(B, C, ci, cj, active, count, dim):
    """The largest violation [m/s] of the normal conditions of the active contacts: |u_n +
    gap/dt| where pn > 0, the approach -(u_n + gap/dt) > 0 where pn = 0 (inf if not finite)."""
    col_b = dim
    col_pn = dim + 4
    worst = 0.0
    for e in range(count):
        k = active[e]
        un = C[k, col_b]
        for c in range(dim):
            un += (B[cj[k], c] - B[ci[k], c]) * C[k, c]
        value = abs(un) if C[k, col_pn] > 0.0 else max(0.0, -un)
        if not np.isfinite(value):
            return np.inf
        worst = max(worst, value)
    return worst


@numba.njit(cache=True)
def _normal_correction_3d(B, C, ci, cj, active, count, tol, dv):
    """Solve the normal impulses of the active contacts of spheres as equalities (u_n +
    gap/dt = 0, the tangential impulses frozen) by Jacobi-preconditioned conjugate gradients
    until every normal residual is below ``tol`` [m/s], then apply the change projected back
    onto pn >= 0 and the friction cone. Returns the CG iterations. Disks:
    ``_normal_correction_2d``."""
    dim = 3
    col_b = dim
    col_mn = dim + 1
    col_mu = dim + 3
    col_pn = dim + 4
    ai, aj, nrm, w = _gather_normals_3d(B, C, ci, cj, active, count)
    m = np.empty(count)
    r = np.empty(count)
    x = np.zeros(count)
    z = np.empty(count)
    d = np.empty(count)
    q = np.empty(count)
    rz = 0.0
    r0 = 0.0
    for e in range(count):
        k = active[e]
        m[e] = C[k, col_mn]
        un = 0.0
        for c in range(dim):
            un += (B[cj[k], c] - B[ci[k], c]) * C[k, c]
        r[e] = -(un + C[k, col_b])
        z[e] = m[e] * r[e]
        d[e] = z[e]
        rz += r[e] * z[e]
        r0 = max(r0, abs(r[e]))
    max_cg = 20 * int(np.sqrt(count)) + 50
    it = 0
    best = r0
    x_best = np.zeros(count)
    while it < max_cg and r0 >= tol:
        _normal_delassus(ai, aj, nrm, w, d, dv, q)
        dq = 0.0
        for e in range(count):
            dq += d[e] * q[e]
        if not dq > 0.0:
            break
        a = rz / dq
        rmax = 0.0
        for e in range(count):
            x[e] += a * d[e]
            r[e] -= a * q[e]
            rmax = max(rmax, abs(r[e]))
        it += 1
        if rmax < best:
            best = rmax
            x_best[:] = x
        # singular W (redundant contacts) with an inconsistent right-hand side: CG runs off;
        # stop there and keep the best iterate
        if rmax < tol or not rmax < 1e2 * best:
            break
        rz_new = 0.0
        for e in range(count):
            z[e] = m[e] * r[e]
            rz_new += r[e] * z[e]
        beta = rz_new / rz
        rz = rz_new
        for e in range(count):
            d[e] = z[e] + beta * d[e]
    if not best < r0:
        return it
    for e in range(count):
        k = active[e]
        pn0 = C[k, col_pn]
        pn = max(0.0, pn0 + x_best[e])
        lim = C[k, col_mu] * pn
        q0 = C[k, 8]
        q1 = C[k, 9]
        q2 = C[k, 10]
        norm = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
        scale = lim / norm if norm > lim else 1.0
        if pn != pn0 or scale != 1.0:
            C[k, 7] = pn
            C[k, 8] = scale * q0
            C[k, 9] = scale * q1
            C[k, 10] = scale * q2
            f = scale - 1.0
            _apply_3d(B, ci[k], cj[k], C[k, 0], C[k, 1], C[k, 2], pn - pn0, f * q0, f * q1, f * q2)
    return it


@numba.njit(cache=True)
def _normal_correction_2d(B, C, ci, cj, active, count, tol, dv):
    """``_normal_correction_3d`` for disks, in fewer passes (the same bits as the generic
    version's 2D branch it replaced): the active contacts' bodies (unsigned), normals, inverse
    masses and m_n gathered once into flat arrays; the Delassus product's gather fused with
    d.q, the x, r update with the next r.z (the same sums in the same order). The depot of
    bench/coupled_step.py, 162 corrections of about 4,200 contacts over 30 steps: 37-40 ->
    25-30 us per CG iteration. Three passes per iteration instead of five and a copy: the
    new direction d is scattered into dv as it is formed, dv is cleared in the x, r pass
    (after the q pass read it), and the best iterate is saved lazily, x_best[e] = x[e] just
    before x changes when x was the best (the same sums in the same order; the depot's
    corrections 24.5 -> 22.5 us per CG iteration, 0.91x)."""
    ai = np.empty(count, np.uint64)
    aj = np.empty(count, np.uint64)
    n0 = np.empty(count)
    n1 = np.empty(count)
    wi = np.empty(count)
    wj = np.empty(count)
    m = np.empty(count)
    r = np.empty(count)
    x = np.zeros(count)
    d = np.empty(count)
    q = np.empty(count)
    rz = 0.0
    r0 = 0.0
    for e in range(count):
        k = np.uint64(active[e])
        i = np.uint64(ci[k])
        j = np.uint64(cj[k])
        ai[e] = i
        aj[e] = j
        a0 = C[k, 0]
        a1 = C[k, 1]
        n0[e] = a0
        n1[e] = a1
        wi[e] = B[i, 3]
        wj[e] = B[j, 3]
        mm = C[k, 3]
        m[e] = mm
        un = 0.0
        un += (B[j, 0] - B[i, 0]) * a0
        un += (B[j, 1] - B[i, 1]) * a1
        re = -(un + C[k, 2])
        r[e] = re
        ze = mm * re
        d[e] = ze
        rz += re * ze
        r0 = max(r0, abs(re))
    max_cg = 20 * int(np.sqrt(count)) + 50
    it = 0
    best = r0
    x_best = np.zeros(count)
    x_is_best = True  # x (not x_best) holds the best iterate; x_best is saved lazily
    if it < max_cg and r0 >= tol:
        for e in range(count):
            i = ai[e]
            j = aj[e]
            dv[i, 0] = 0.0
            dv[i, 1] = 0.0
            dv[j, 0] = 0.0
            dv[j, 1] = 0.0
        for e in range(count):
            i = ai[e]
            j = aj[e]
            p0 = d[e] * n0[e]
            p1 = d[e] * n1[e]
            a = wj[e]
            b = wi[e]
            dv[j, 0] += a * p0
            dv[j, 1] += a * p1
            dv[i, 0] -= b * p0
            dv[i, 1] -= b * p1
    while it < max_cg and r0 >= tol:
        dq = 0.0
        for e in range(count):
            i = ai[e]
            j = aj[e]
            qe = (dv[j, 0] - dv[i, 0]) * n0[e] + (dv[j, 1] - dv[i, 1]) * n1[e]
            q[e] = qe
            dq += d[e] * qe
        if not dq > 0.0:
            break
        a = rz / dq
        rmax = 0.0
        rz_new = 0.0
        save = x_is_best
        for e in range(count):
            xe = x[e]
            if save:
                x_best[e] = xe
            x[e] = xe + a * d[e]
            re = r[e] - a * q[e]
            r[e] = re
            rmax = max(rmax, abs(re))
            rz_new += re * (m[e] * re)
            i = ai[e]
            j = aj[e]
            dv[i, 0] = 0.0
            dv[i, 1] = 0.0
            dv[j, 0] = 0.0
            dv[j, 1] = 0.0
        it += 1
        x_is_best = rmax < best
        if x_is_best:
            best = rmax
        # as in _normal_correction_3d: stop where CG runs off, keep the best iterate
        if rmax < tol or not rmax < 1e2 * best:
            break
        beta = rz_new / rz
        rz = rz_new
        for e in range(count):
            de = m[e] * r[e] + beta * d[e]
            d[e] = de
            i = ai[e]
            j = aj[e]
            p0 = de * n0[e]
            p1 = de * n1[e]
            a = wj[e]
            b = wi[e]
            dv[j, 0] += a * p0
            dv[j, 1] += a * p1
            dv[i, 0] -= b * p0
            dv[i, 1] -= b * p1
    if x_is_best:
        x_best = x
    if not best < r0:
        return it
    for e in range(count):
        k = active[e]
        pn0 = C[k, 6]
        pn = max(0.0, pn0 + x_best[e])
        lim = C[k, 5] * pn
        pt0 = C[k, 7]
        pt = min(max(pt0, -lim), lim)
        if pn != pn0 or pt != pt0:
            C[k, 6] = pn
            C[k, 7] = pt
            _apply_2d(B, ci[k], cj[k], C[k, 0], C[k, 1], pn - pn0, pt - pt0)
    return it


@numba.njit(cache=True)
def _normal_start_2d(B, C, ci, cj, active, count):
    """The largest normal residual |u_n + gap/dt| of the active contacts with the arithmetic
    of ``_normal_correction_2d``'s first pass: below tol, that correction does no iteration
    and changes nothing, so the iteration skips it and the residual checks around it (one
    pass instead of five; the same bits)."""
    r0 = 0.0
    for e in range(count):
        k = np.uint64(active[e])
        i = np.uint64(ci[k])
        j = np.uint64(cj[k])
        un = 0.0
        un += (B[j, 0] - B[i, 0]) * C[k, 0]
        un += (B[j, 1] - B[i, 1]) * C[k, 1]
        r0 = max(r0, abs(-(un + C[k, 2])))
    return r0


@numba.njit(cache=True)
def _plate_sweep(B, C, ci, cj, plate, Q, load):
    """One local solve of each grain's friction against the Hele-Shaw plates (disks; see the
    module docstring); the largest change of a grain's velocity [m/s]. ``plate[b]``: the
    grain's limit per unit of in-plane normal impulse (0: none, walls and fixed grains);
    ``Q[b]``: its plate impulse [N s]; ``load``: work array (bodies)."""
    load[:] = 0.0
    for k in range(C.shape[0]):
        load[ci[k]] += C[k, 6]
        load[cj[k]] += C[k, 6]
    res = 0.0
    for b in range(plate.shape[0]):
        c = plate[b]
        if c == 0.0:
            continue
        w = B[b, 3]
        qx0 = Q[b, 0]
        qy0 = Q[b, 1]
        qx = qx0 - B[b, 0] / w
        qy = qy0 - B[b, 1] / w
        lim = c * load[b]
        size = np.sqrt(qx * qx + qy * qy)
        if size > lim:
            f = lim / size
            qx *= f
            qy *= f
        dqx = qx - qx0
        dqy = qy - qy0
        if dqx == 0.0 and dqy == 0.0:
            continue
        Q[b, 0] = qx
        Q[b, 1] = qy
        B[b, 0] += w * dqx
        B[b, 1] += w * dqy
        du = w * np.sqrt(dqx * dqx + dqy * dqy)
        if du > res:
            res = du
    return res


@numba.njit(cache=True)
def _loaded_and_corrected(B, C, ci, cj, tol, dim, active, use_cg, dv, B_saved, p_saved):
    """Step 1 of the module docstring: the loaded contacts (pn > 0, m_n > 0) into ``active``,
    then, with ``use_cg``, their normal correction (undone where it runs off); returns
    (their count, CG iterations, whether to correct again)."""
    nc = C.shape[0]
    col_mn = dim + 1
    col_pn = dim + 4
    ncol = C.shape[1]
    count = 0
    for k in range(nc):
        if C[k, col_pn] > 0.0 and C[k, col_mn] > 0.0:
            active[count] = k
            count += 1
    cg = 0
    # with redundant contacts (a hyperstatic packing) the Delassus matrix is singular and
    # CG can run off (measured: 6e26 m/s in the quick air-injection bed, 7e157 on a
    # frictionless pile with far candidates): a correction that multiplies the normal
    # residual by more than 100 is undone and the rest of the solve is plain sweeps
    # (a factor 2 undid useful corrections: a dense bed no longer settled within the cap)
    if use_cg and not (dim == 2 and _normal_start_2d(B, C, ci, cj, active, count) < tol):
        before = _normal_residual(B, C, ci, cj, active, count, dim)
        B_saved[:] = B
        for e in range(count):  # the correction only changes the active impulses
            for c in range(col_pn, ncol):
                p_saved[e, c - col_pn] = C[active[e], c]
        if dim == 2:
            cg += _normal_correction_2d(B, C, ci, cj, active, count, tol, dv)
        else:
            cg += _normal_correction_3d(B, C, ci, cj, active, count, tol, dv)
        if not _normal_residual(B, C, ci, cj, active, count, dim) <= 100.0 * before + tol:
            B[:] = B_saved
            for e in range(count):
                for c in range(col_pn, ncol):
                    C[active[e], c] = p_saved[e, c - col_pn]
            use_cg = False
    return count, cg, use_cg


@numba.njit(cache=True)
def _iterate(B, C, ci, cj, tol, max_iter, dim, relaxation, plate, Q):
    nc = C.shape[0]
    col_pn = dim + 4
    ncol = C.shape[1]
    everything = np.arange(nc)
    active = np.empty(nc, np.int64)
    dv = np.zeros((B.shape[0], 3))
    B_saved = np.empty_like(B)
    p_saved = np.empty((nc, ncol - col_pn))
    sweeps = 0
    solves = 0
    cg = 0
    res = 0.0
    plates = plate.shape[0] > 0
    use_cg = not plates  # with plates, no normal correction (the module docstring)
    load = np.zeros(plate.shape[0])
    while sweeps < max_iter:
        res = _sweep(B, C, ci, cj, dim, everything, nc)
        if plates:
            res = max(res, _plate_sweep(B, C, ci, cj, plate, Q, load))
        sweeps += 1
        solves += nc
        if res < tol or sweeps >= max_iter:
            break
        count, corrected, use_cg = _loaded_and_corrected(
            B, C, ci, cj, tol, dim, active, use_cg, dv, B_saved, p_saved
        )
        cg += corrected
        # over-relaxed (disks), until half the cap: past it, plain sweeps (omega = 1) as a
        # fallback should the relaxation ever keep a solve from converging
        relax = relaxation if 2 * sweeps < max_iter else 1.0
        for _ in range(ACTIVE_SWEEPS):
            if sweeps >= max_iter:
                break
            sub = _sweep_relaxed(B, C, ci, cj, dim, active, count, relax)
            if plates:
                sub = max(sub, _plate_sweep(B, C, ci, cj, plate, Q, load))
            sweeps += 1
            solves += count
            # a relaxed change is omega times the plain step: stop where that is below tol
            if sub < relax * tol:
                break
    return sweeps, res, solves, cg


@numba.njit(cache=True)
def loaded_contacts(B, C, ci, cj, tol, dim, use_cg):
    """Step 1 of the module docstring on its own, for a caller that drives the sweeps (the
    rounds of ``grains.distributed``): returns (the loaded contacts' indices, their count,
    CG iterations, whether to correct again)."""
    nc = C.shape[0]
    active = np.empty(nc, np.int64)
    dv = np.zeros((B.shape[0], 3))
    B_saved = np.empty_like(B) if use_cg else np.empty((0, B.shape[1]))
    p_saved = np.empty((nc if use_cg else 0, C.shape[1] - dim - 4))
    count, cg, use_cg = _loaded_and_corrected(
        B, C, ci, cj, tol, dim, active, use_cg, dv, B_saved, p_saved
    )
    return active, count, cg, use_cg


@numba.njit(cache=True)
def sweep_contacts(B, C, ci, cj, dim, contacts, count, relax, max_sweeps, tol):
    """Up to ``max_sweeps`` sweeps over ``contacts[:count]`` over-relaxed by ``relax``
    (disks), stopping after one whose largest change is below ``relax`` ``tol``; returns
    (sweeps, that last change [m/s])."""
    sub = 0.0
    sweeps = 0
    while sweeps < max_sweeps:
        sub = _sweep_relaxed(B, C, ci, cj, dim, contacts, count, relax)
        sweeps += 1
        if sub < relax * tol:
            break
    return sweeps, sub


@numba.njit(cache=True)
def iterate(B, C, ci, cj, tol, max_iter, dim, relaxation, plate, Q):
    """The iteration of the module docstring from the velocities in ``B`` and impulses in
    ``C`` as they are (no warm start): one block of the distributed solver
    (``grains.distributed``). Returns (sweeps, residual, local solves, CG iterations)."""
    return _iterate(B, C, ci, cj, tol, max_iter, dim, relaxation, plate, Q)


@numba.njit(cache=True)
def gauss_seidel_2d(B, C, ci, cj, tol, max_iter, relaxation=1.0):
    """Warm start from the impulses in ``C``, then sweep (see the module docstring);
    ``relaxation``: omega of the sweeps over the loaded contacts."""
    warm_start(B, C, ci, cj)
    return _iterate(B, C, ci, cj, tol, max_iter, 2, relaxation, np.zeros(0), np.zeros((0, 2)))


@numba.njit(cache=True)
def gauss_seidel_plates_2d(B, C, ci, cj, tol, max_iter, relaxation, plate, Q):
    """``gauss_seidel_2d`` with each grain's friction against the Hele-Shaw plates:
    ``plate[b]`` [-] its limit per unit of in-plane normal impulse, ``Q[b]`` [N s] its plate
    impulse (the previous step's on entry, a warm start; this step's on return)."""
    warm_start(B, C, ci, cj)
    for b in range(plate.shape[0]):
        if plate[b] != 0.0:
            B[b, 0] += B[b, 3] * Q[b, 0]
            B[b, 1] += B[b, 3] * Q[b, 1]
    return _iterate(B, C, ci, cj, tol, max_iter, 2, relaxation, plate, Q)


@numba.njit(cache=True)
def gauss_seidel_3d(B, C, ci, cj, tol, max_iter, relaxation=1.0):
    """Warm start from the impulses in ``C``, then sweep (see the module docstring);
    ``relaxation`` has no effect on spheres (plain sweeps)."""
    warm_start(B, C, ci, cj)
    return _iterate(B, C, ci, cj, tol, max_iter, 3, relaxation, np.zeros(0), np.zeros((0, 2)))
