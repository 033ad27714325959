"""Per-step array kernels around the Gauss–Seidel sweep: free velocity, packing the body rows,
contact geometry, unpacking, positions, and carrying impulses over to a new contact list."""

import numba
import numpy as np

from grains.geometry import closest_on_facet, facet_normal
from grains.neighbours import FACET, PAIR


@numba.njit(cache=True)
def free_velocity(
    v,
    omega,
    m,
    inertia,
    r,
    fixed,
    dt,
    gravity,
    force,
    torque,
    drag,
    u_fluid,
    v_out,
    w_out,
    wm_out,
    wi_out,
):
    """Free (contact-less) velocities with the drag implicit, and the compliances.

    v_free = (v + dt (g + F/m + K u_f)) / (1 + dt K), omega_free = omega + dt T / I; the
    effective inverse mass 1 / (m (1 + dt K)) is what the contacts see. Empty ``force``,
    ``torque``, ``drag`` arrays mean none. Fixed grains keep their velocity. ``omega`` and
    ``torque`` are (n, 1) in 2D, (n, 3) in 3D.
    """
    n, dim = v.shape
    has_f = force.shape[0] > 0
    has_t = torque.shape[0] > 0
    has_k = drag.shape[0] > 0
    for i in range(n):
        if fixed[i]:
            for d in range(dim):
                v_out[i, d] = v[i, d]
            for c in range(omega.shape[1]):
                w_out[i, c] = omega[i, c]
            wm_out[i] = 0.0
            wi_out[i] = 0.0
            continue
        k = drag[i] if has_k else 0.0
        den = 1.0 + dt * k
        for d in range(dim):
            a = gravity[d]
            if has_f:
                a += force[i, d] / m[i]
            if has_k:
                a += k * u_fluid[i, d]
            v_out[i, d] = (v[i, d] + dt * a) / den
        wm_out[i] = 1.0 / (m[i] * den)
        finite = np.isfinite(inertia[i])
        for c in range(omega.shape[1]):
            w_out[i, c] = omega[i, c]
            if has_t and finite:
                w_out[i, c] += dt * torque[i, c] / inertia[i]
        wi_out[i] = r[i] * r[i] / inertia[i] if finite else 0.0


@numba.njit(cache=True)
def pack_bodies(order, x, v, omega, r, wm, wi, wall_velocity, xs, B):
    """Sorted positions ``xs`` and body rows ``B`` (see gauss_seidel) from the caller's order;
    ``omega`` is (n, 1) in 2D and (n, 3) in 3D."""
    n = order.shape[0]
    dim = x.shape[1]
    col_w = 3 if dim == 2 else 6
    for p in range(n):
        i = order[p]
        for d in range(dim):
            xs[p, d] = x[i, d]
            B[p, d] = v[i, d]
        for c in range(omega.shape[1]):
            B[p, dim + c] = r[i] * omega[i, c]
        B[p, col_w] = wm[i]
        B[p, col_w + 1] = wi[i]
    for w in range(wall_velocity.shape[0]):
        for c in range(B.shape[1]):
            B[n + w, c] = 0.0
        for d in range(dim):
            B[n + w, d] = wall_velocity[w, d]


@numba.njit(cache=True)
def unpack_bodies(order, r, B, v, omega):
    """Velocities and angular velocities back into the caller's order."""
    n = order.shape[0]
    dim = v.shape[1]
    for p in range(n):
        i = order[p]
        for d in range(dim):
            v[i, d] = B[p, d]
        for c in range(omega.shape[1]):
            omega[i, c] = B[p, dim + c] / r[i]


@numba.njit(cache=True)
def contact_geometry(xs, rs, B, ci, cj, kind, facets, planes, dt, C, gap):
    """Normal, gap, bias and the Delassus terms of every candidate contact at the current
    positions (the friction and impulse columns of ``C`` are kept)."""
    n, dim = xs.shape
    nf = facets.shape[0]
    col_w = 3 if dim == 2 else 6
    col_b = dim  # bias, then m_n, m_t
    q = np.empty(dim)
    nrm = np.empty(dim)
    for k in range(ci.shape[0]):
        i = ci[k]
        j = cj[k]
        if kind[k] == PAIR:
            dist2 = 0.0
            for d in range(dim):
                nrm[d] = xs[j, d] - xs[i, d]
                dist2 += nrm[d] * nrm[d]
            dist = np.sqrt(dist2)
            for d in range(dim):
                nrm[d] /= dist
            g = dist - rs[i] - rs[j]
        elif kind[k] == FACET:
            f = j - n
            closest_on_facet(xs[i], facets[f], q)
            dist2 = 0.0
            for d in range(dim):
                nrm[d] = q[d] - xs[i, d]
                dist2 += nrm[d] * nrm[d]
            dist = np.sqrt(dist2)
            if dist > 0.0:
                for d in range(dim):
                    nrm[d] /= dist
            else:
                facet_normal(facets[f], nrm)
            g = dist - rs[i]
        else:
            w = j - n - nf
            g = -rs[i]
            for d in range(dim):
                g += (xs[i, d] - planes[w, 0, d]) * planes[w, 1, d]
                nrm[d] = -planes[w, 1, d]
        for d in range(dim):
            C[k, d] = nrm[d]
        C[k, col_b] = g / dt
        wn = B[i, col_w] + B[j, col_w]
        wt = wn + B[i, col_w + 1] + B[j, col_w + 1]
        C[k, col_b + 1] = 1.0 / wn if wn > 0.0 else 0.0
        C[k, col_b + 2] = 1.0 / wt if wt > 0.0 else 0.0
        if dim == 3:
            # keep the warm-start tangential impulse in the new tangent plane
            pn_t = C[k, 8] * nrm[0] + C[k, 9] * nrm[1] + C[k, 10] * nrm[2]
            for d in range(3):
                C[k, 8 + d] -= pn_t * nrm[d]
        gap[k] = g


@numba.njit(cache=True)
def advance_positions(x, v, omega, angle, fixed, dt):
    """x += dt v for every grain (fixed ones move with their prescribed velocity); 2D angles."""
    n, dim = x.shape
    for i in range(n):
        for d in range(dim):
            x[i, d] += dt * v[i, d]
    if angle.shape[0] == n:
        for i in range(n):
            angle[i] += dt * omega[i, 0]


@numba.njit(cache=True)
def max_displacement(x, x_ref):
    """Largest |x - x_ref| over the rows."""
    best = 0.0
    for i in range(x.shape[0]):
        s = 0.0
        for d in range(x.shape[1]):
            s += (x[i, d] - x_ref[i, d]) ** 2
        best = max(best, s)
    return np.sqrt(best)


@numba.njit(cache=True)
def max_speed(v):
    """Largest |v| over the rows (the row sums of squares in NumPy's order)."""
    best = 0.0
    for i in range(v.shape[0]):
        s = 0.0
        for d in range(v.shape[1]):
            s += v[i, d] * v[i, d]
        best = max(best, s)
    return np.sqrt(best)


@numba.njit(cache=True)
def wall_reach(facets, facets_ref, planes_point, planes_ref, velocity, dt):
    """Largest sqrt(dim) |moved| + dt |velocity| over the walls (facets first, then planes),
    |moved| the largest coordinate change since the reference positions; 0 without walls."""
    nf, dim = facets.shape[0], planes_point.shape[1]
    root = np.sqrt(float(dim))
    best = -np.inf
    for w in range(nf + planes_point.shape[0]):
        moved = 0.0
        if w < nf:
            for a in range(facets.shape[1]):
                for b in range(dim):
                    moved = max(moved, abs(facets[w, a, b] - facets_ref[w, a, b]))
        else:
            for b in range(dim):
                moved = max(moved, abs(planes_point[w - nf, b] - planes_ref[w - nf, b]))
        s = 0.0
        for b in range(dim):
            s += velocity[w, b] * velocity[w, b]
        best = max(best, root * moved + dt * np.sqrt(s))
    return best if nf + planes_point.shape[0] else 0.0


@numba.njit(cache=True)
def transfer_impulses(n_keys, old_a, old_b, old_p, new_a, new_b, new_p):
    """Copy the impulses of contacts present in both lists (keys (a, b), a < n_keys), O(N)."""
    start = np.zeros(n_keys + 1, np.int64)
    for k in range(old_a.shape[0]):
        start[old_a[k] + 1] += 1
    for a in range(n_keys):
        start[a + 1] += start[a]
    fill = start[:-1].copy()
    idx = np.empty(old_a.shape[0], np.int64)
    for k in range(old_a.shape[0]):
        idx[fill[old_a[k]]] = k
        fill[old_a[k]] += 1
    found = 0
    for k in range(new_a.shape[0]):
        a = new_a[k]
        for e in range(start[a], start[a + 1]):
            o = idx[e]
            if old_b[o] == new_b[k]:
                for c in range(new_p.shape[1]):
                    new_p[k, c] = old_p[o, c]
                found += 1
                break
    return found


# ---------------------------------------------------------------------- one sub-step, fused
# ``GrainSolver.step`` calls these three instead of the nine kernels and NumPy operations they
# are made of: after the Gauss-Seidel sweeps (a working set of ~0.5 MB) every Python-level
# operation runs cache-cold, 10-45 us each (measured in the depot of bench/coupled_step.py:
# ``Walls.advance``, two tiny NumPy updates, 45 us a sub-step there against 3 us warm). The
# arithmetic is that of the kernels they call, in the same order: the same bits.


@numba.njit(cache=True)
def prepare_step(
    v, omega, m, inertia, r, fixed, dt, gravity, force, torque, drag, u_fluid, v_out, w_out,
    wm_out, wi_out, x, x_ref, facets, facets_ref, planes_point, planes_ref, wall_velocity,
    has_ref,
):  # fmt: skip
    """``free_velocity``, then the motion since the last detection: returns (ok, reach,
    walls_reach) with reach = max |x - x_ref| + dt max |v_free| and walls_reach =
    ``wall_reach`` (both 0 without a reference, ``has_ref`` False); ok is False (and nothing
    computed) when a drag coefficient is not >= 0."""
    for i in range(drag.shape[0]):
        if not drag[i] >= 0.0:
            return False, 0.0, 0.0
    free_velocity(
        v, omega, m, inertia, r, fixed, dt, gravity, force, torque, drag, u_fluid, v_out,
        w_out, wm_out, wi_out,
    )  # fmt: skip
    if not has_ref:
        return True, 0.0, 0.0
    reach = max_displacement(x, x_ref)
    reach += dt * max_speed(v_out)
    walls_reach = wall_reach(facets, facets_ref, planes_point, planes_ref, wall_velocity, dt)
    return True, reach, walls_reach


@numba.njit(cache=True)
def pack_and_geometry(
    order, x, v, omega, r, wm, wi, wall_velocity, xs, B, rs, ci, cj, kind, facets, planes, dt,
    C, gap,
):  # fmt: skip
    """``pack_bodies`` then ``contact_geometry``."""
    pack_bodies(order, x, v, omega, r, wm, wi, wall_velocity, xs, B)
    contact_geometry(xs, rs, B, ci, cj, kind, facets, planes, dt, C, gap)


@numba.njit(cache=True)
def finish_step(
    order, r, B, v, omega, x, angle, fixed, dt, facets, planes, wall_velocity, C, col_pn
):
    """``unpack_bodies``, ``advance_positions``, ``Walls.advance`` (facets, then the planes'
    points, += dt velocity) in one pass each; returns how many contacts carry a normal impulse
    (C[:, col_pn] != 0)."""
    unpack_bodies(order, r, B, v, omega)
    advance_positions(x, v, omega, angle, fixed, dt)
    nf = facets.shape[0]
    for f in range(nf):
        for a in range(facets.shape[1]):
            for d in range(facets.shape[2]):
                facets[f, a, d] += dt * wall_velocity[f, d]
    for w in range(planes.shape[0]):
        for d in range(planes.shape[2]):
            planes[w, 0, d] += dt * wall_velocity[nf + w, d]
    active = 0
    for k in range(C.shape[0]):
        if C[k, col_pn] != 0.0:
            active += 1
    return active
