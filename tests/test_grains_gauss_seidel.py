"""The numba Gauss–Seidel kernel equals a plain-Python sweep written in physical variables."""

import numpy as np
import pytest

from grains.config import ContactConfig, GaussSeidelConfig, GrainsConfig
from grains.gauss_seidel import full_sweep, gauss_seidel_2d, gauss_seidel_3d
from grains.solver import GrainSolver
from grains.state import GrainState
from grains.walls import Walls


def cross(a, b):
    """a x b, with 2D vectors embedded in 3D (angular quantities are scalars about z)."""
    return np.cross(np.r_[a, 0.0] if a.size == 2 else a, np.r_[b, 0.0] if b.size == 2 else b)


def reference_sweep(v, w, r, inv_m, inv_i, contacts, dt):
    """One Gauss–Seidel pass over ``contacts`` (dicts: i, j, n, gap, mu, pn, pt as a vector),
    updating the velocities ``v`` (nb, dim) and angular velocities ``w`` (nb, 3) in place."""
    dim = v.shape[1]
    for c in contacts:
        i, j, n = c["i"], c["j"], c["n"]
        n3 = np.r_[n, 0.0] if dim == 2 else n
        # contact-point velocities: v + w x (arm), arm = r_i n on i and -r_j n on j
        ui = np.r_[v[i], 0.0][:3] if dim == 2 else v[i].copy()
        uj = np.r_[v[j], 0.0][:3] if dim == 2 else v[j].copy()
        ui = ui + np.cross(w[i], r[i] * n3)
        uj = uj + np.cross(w[j], -r[j] * n3)
        u = uj - ui
        un = u @ n3
        ut = u - un * n3
        wn = inv_m[i] + inv_m[j]
        wt = wn + inv_i[i] * r[i] ** 2 + inv_i[j] * r[j] ** 2
        pn = max(0.0, c["pn"] - (un + c["gap"] / dt) / wn)
        pt = c["pt"] - ut / wt
        norm = np.linalg.norm(pt)
        if norm > c["mu"] * pn:
            pt = pt * (c["mu"] * pn / norm)
        apply_impulse(v, w, r, inv_m, inv_i, i, j, n3, (pn - c["pn"]) * n3 + (pt - c["pt"]))
        c["pn"], c["pt"] = pn, pt


def apply_impulse(v, w, r, inv_m, inv_i, i, j, n3, dp):
    """Impulse dp (3-vector) on body j at -r_j n, and -dp on body i at r_i n."""
    dim = v.shape[1]
    v[j] += inv_m[j] * dp[:dim]
    v[i] -= inv_m[i] * dp[:dim]
    w[j] += inv_i[j] * np.cross(-r[j] * n3, dp)
    w[i] += inv_i[i] * np.cross(r[i] * n3, -dp)


def small_problem(dim, seed, friction, n=40):
    """A random cluster of grains squeezed in a box, velocities and spins at random; the
    solver's own packed arrays after one step's preparation (no sweep yet)."""
    rng = np.random.default_rng(seed)
    side = 2.2 * n ** (1 / dim) * 1e-3
    x = rng.uniform(1e-3, side - 1e-3, (n, dim))
    r = rng.uniform(0.8e-3, 1.2e-3, n)
    st = GrainState.from_radii(x, r, 2500.0)
    st.v[:] = rng.normal(0, 0.05, st.v.shape)
    st.omega[:] = rng.normal(0, 30.0, st.omega.shape)
    st.fixed[0] = True
    config = GrainsConfig(
        contact=ContactConfig(friction=friction, alert_distance=0.3e-3),
        gauss_seidel=GaussSeidelConfig(tolerance=1e-30, max_iterations=1),
    )
    walls = Walls.box([0] * dim, [side] * dim) + Walls.from_facets(
        np.eye(dim) * side * 0.9, np.arange(dim)[None, :]
    )
    solver = GrainSolver(st, config, walls, gravity=np.r_[np.zeros(dim - 1), -9.81])
    return solver


def unpack(solver):
    """Physical arrays (per body: grains in sorted order then walls) from the packed rows."""
    dim = solver.dim
    st = solver.state
    B, C = solver.work.B, solver.work.C
    nb = B.shape[0]
    n = st.n
    r = np.ones(nb)
    r[:n] = st.r[solver.order]
    col = 3 if dim == 2 else 6
    inv_m = B[:, col].copy()
    inv_i = B[:, col + 1] / r**2
    v = B[:, :dim].copy()
    w = np.zeros((nb, 3))
    if dim == 2:
        w[:, 2] = B[:, 2] / r
    else:
        w[:] = B[:, 3:6] / r[:, None]
    contacts = []
    for k in range(C.shape[0]):
        nrm = C[k, :dim]
        if dim == 2:
            t = np.array([-nrm[1], nrm[0], 0.0])
            pn, pt, mu = C[k, 6], C[k, 7] * t, C[k, 5]
        else:
            pn, pt, mu = C[k, 7], C[k, 8:11].copy(), C[k, 6]
        contacts.append(
            dict(
                i=solver.work.ci[k],
                j=solver.work.cj[k],
                n=nrm.copy(),
                gap=solver.work.gap[k],
                mu=mu,
                pn=pn,
                pt=pt,
            )
        )
    return v, w, r, inv_m, inv_i, contacts


def prepared(dim, seed, friction, dt, n=40):
    """A solver stopped just before its sweeps: run the step's preparation by hand."""
    solver = small_problem(dim, seed, friction, n)
    # one step with a single sweep builds the contact list and warm-start impulses
    solver.step(dt)
    from grains.kernels import contact_geometry, free_velocity, pack_bodies

    st = solver.state
    ncol = 1 if dim == 2 else 3
    omega = st.omega.reshape(st.n, ncol)
    e2, e1 = np.zeros((0, dim)), np.zeros(0)
    free_velocity(
        st.v,
        omega,
        st.m,
        st.inertia,
        st.r,
        st.fixed,
        dt,
        solver.gravity,
        e2,
        e2[:, :ncol],
        e1,
        e2,
        solver.work.v_free,
        solver.work.w_free,
        solver.work.wm,
        solver.work.wi,
    )
    pack_bodies(
        solver.order,
        st.x,
        solver.work.v_free,
        solver.work.w_free,
        st.r,
        solver.work.wm,
        solver.work.wi,
        solver.walls.velocity,
        solver.work.xs,
        solver.work.B,
    )
    contact_geometry(
        solver.work.xs,
        solver.work.rs,
        solver.work.B,
        solver.work.ci,
        solver.work.cj,
        solver.work.kind,
        solver.walls.facets,
        solver.walls.planes,
        dt,
        solver.work.C,
        solver.work.gap,
    )
    return solver


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("friction", [0.0, 0.4])
def test_one_sweep_equals_reference(dim, seed, friction):
    dt = 1e-4
    solver = prepared(dim, seed, friction, dt)
    assert solver.work.ci.size > 20
    v, w, r, inv_m, inv_i, contacts = unpack(solver)
    assert any(c["pn"] > 0 for c in contacts)  # warm start present
    # reference: warm start, then one sweep in memory order
    for c in contacts:
        n3 = np.r_[c["n"], 0.0] if dim == 2 else c["n"]
        apply_impulse(v, w, r, inv_m, inv_i, c["i"], c["j"], n3, c["pn"] * n3 + c["pt"])
    reference_sweep(v, w, r, inv_m, inv_i, contacts, dt)
    kernel = gauss_seidel_2d if dim == 2 else gauss_seidel_3d
    sweeps, res, solves, cg = kernel(
        solver.work.B, solver.work.C, solver.work.ci, solver.work.cj, 1e-30, 1
    )
    assert sweeps == 1 and solves == len(contacts) and cg == 0
    v2, w2, *_, contacts2 = unpack(solver)
    scale = np.abs(v).max()
    np.testing.assert_allclose(v2, v, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(w2, w, rtol=0, atol=1e-12 * np.abs(w).max())
    pn_ref = np.array([c["pn"] for c in contacts])
    pn_num = np.array([c["pn"] for c in contacts2])
    np.testing.assert_allclose(pn_num, pn_ref, rtol=1e-12, atol=1e-15 * pn_ref.max())
    pt_ref = np.array([c["pt"] for c in contacts])
    pt_num = np.array([c["pt"] for c in contacts2])
    np.testing.assert_allclose(pt_num, pt_ref, rtol=1e-12, atol=1e-12 * pn_ref.max())


@pytest.mark.parametrize("relaxation", [1.0, 1.4])
@pytest.mark.parametrize("dim", [2, 3])
def test_converged_frictionless_equals_reference_fixed_point(dim, relaxation):
    """Frictionless: the velocities of the contact problem are unique, so the sweep
    iteration (its loaded-contact sweeps over-relaxed or not) and plain sweeps repeated to
    convergence must agree."""
    dt = 1e-4
    solver = prepared(dim, 5, 0.0, dt, n=16)
    v, w, r, inv_m, inv_i, contacts = unpack(solver)
    assert len(contacts) > 10
    for c in contacts:  # the reference starts cold
        c["pn"], c["pt"] = 0.0, np.zeros(3)
    solver.work.C[:, 6 if dim == 2 else 7 :] = 0.0
    for _ in range(5000):
        before = v.copy()
        reference_sweep(v, w, r, inv_m, inv_i, contacts, dt)
        if np.abs(v - before).max() < 1e-13:
            break
    kernel = gauss_seidel_2d if dim == 2 else gauss_seidel_3d
    B, C, ci, cj = solver.work.B, solver.work.C, solver.work.ci, solver.work.cj
    sweeps, res, solves, cg = kernel(B, C, ci, cj, 1e-10, 100000, relaxation)
    assert res < 1e-10
    v2, *_ = unpack(solver)
    np.testing.assert_allclose(v2, v, rtol=0, atol=1e-8)


@pytest.mark.parametrize("dim", [2, 3])
def test_deep_column_converges_in_few_sweeps(dim):
    """A column of 200 touching grains on a floor, from a cold start: Gauss–Seidel alone needs
    O(200^2) sweeps to carry the weight down; the conjugate-gradient normal correction makes it
    a handful, and the answer is the static one (every grain at rest)."""
    r, n, dt = 1e-3, 200, 1e-4
    x = np.zeros((n, dim))
    x[:, -1] = r + 2 * r * np.arange(n)
    st = GrainState.from_radii(x, r, 2500.0)
    g = np.zeros(dim)
    g[-1] = -9.81
    floor = Walls.from_planes(np.zeros(dim), np.eye(dim)[-1])
    config = GrainsConfig(gauss_seidel=GaussSeidelConfig(tolerance=1e-9, max_iterations=2000))
    solver = GrainSolver(st, config, floor, gravity=g)
    for _ in range(3):
        stats = solver.step(dt)
        assert not stats.cap_hit and stats.residual < 1e-9
        assert stats.iterations < 40
    assert stats.iterations <= 2  # warm-started from an exact answer
    assert np.abs(st.v).max() < 1e-9
    # the floor carries the whole column's weight
    pn = solver.contacts().pn
    assert abs(pn.max() / dt - n * st.m[0] * 9.81) < 1e-6 * n * st.m[0] * 9.81


@pytest.mark.parametrize("seed", [0, 1])
def test_relaxed_iteration_stops_at_a_plain_sweep_fixed_point(seed):
    """With friction and an over-relaxation, the answer the iteration accepts is one that a
    further plain sweep (omega = 1) changes by less than the tolerance, as without it, and
    it takes no more sweeps on this pile than plain Gauss-Seidel."""
    dt, tol = 1e-4, 1e-8
    counts = {}
    for relaxation in (1.0, 1.4):
        solver = prepared(2, seed, 0.4, dt)
        B, C, ci, cj = solver.work.B, solver.work.C, solver.work.ci, solver.work.cj
        sweeps, res, solves, cg = gauss_seidel_2d(B, C, ci, cj, tol, 100000, relaxation)
        assert res < tol
        assert full_sweep(B, C, ci, cj, 2) < tol
        counts[relaxation] = sweeps
    assert counts[1.4] <= counts[1.0], counts


@pytest.mark.parametrize("relaxation", [0.0, 2.0, -1.0])
def test_relaxation_outside_zero_two_is_refused(relaxation):
    with pytest.raises(ValueError, match="relaxation"):
        GaussSeidelConfig(relaxation=relaxation)


def falling_pile(gauss_seidel, n=150, seed=0):
    """``n`` disks of r in [0.9, 1] mm in loose rows, falling at 0.3 m/s onto the floor of a
    3 cm wide box, friction 0.3."""
    rng = np.random.default_rng(seed)
    r0, side = 1e-3, 3e-2
    cols = int(side / (2.2 * r0))
    k = np.arange(n)
    x = np.c_[(k % cols + 0.5) * side / cols, 2.2 * r0 * (k // cols) + 1.5 * r0]
    x[:, 0] += rng.uniform(-0.05, 0.05, n) * r0
    st = GrainState.from_radii(x, rng.uniform(0.9, 1.0, n) * r0, 2500.0)
    st.v[:, 1] = -0.3
    config = GrainsConfig(contact=ContactConfig(friction=0.3), gauss_seidel=gauss_seidel)
    return GrainSolver(st, config, Walls.box([0, 0], [side, 1.0]), gravity=np.r_[0, -9.81])


def largest_overlap(st):
    d = np.linalg.norm(st.x[:, None] - st.x[None], axis=2)
    np.fill_diagonal(d, np.inf)
    return max(0.0, float((st.r[:, None] + st.r[None] - d).max()))


def test_position_tolerance_is_a_velocity_tolerance_of_distance_over_step():
    """position_tolerance p stops a step of dt at p / dt: the same bits as tolerance = p / dt."""
    p = 1e-7
    for dt in (1e-4, 4e-4):
        by_distance = falling_pile(GaussSeidelConfig(position_tolerance=p))
        by_velocity = falling_pile(GaussSeidelConfig(tolerance=p / dt))
        for _ in range(20):
            a, b = by_distance.step(dt), by_velocity.step(dt)
            assert a.tolerance == b.tolerance == pytest.approx(p / dt, rel=1e-15)
            assert a.iterations == b.iterations and not a.cap_hit
        assert np.array_equal(by_distance.state.x, by_velocity.state.x)
        assert np.array_equal(by_distance.state.v, by_velocity.state.v)


@pytest.mark.parametrize("dt", [1e-4, 4e-4])
def test_position_tolerance_bounds_the_overlap_of_a_falling_pile(dt):
    """A pile falling onto a floor, 50 ms: whatever the step, the largest interpenetration
    after each step is of the order of position_tolerance (0.8-1.1 p measured for p = 1e-3 r
    to 1e-5 r and these two steps), and ten times smaller with a ten times smaller p."""
    worst = {}
    for p in (1e-6, 1e-7):
        solver = falling_pile(GaussSeidelConfig(position_tolerance=p, max_iterations=100000))
        overlaps = []
        for _ in range(int(round(0.05 / dt))):
            assert not solver.step(dt).cap_hit
            overlaps.append(largest_overlap(solver.state))
        worst[p] = max(overlaps)
        assert 0.1 * p < worst[p] <= 1.5 * p, (p, worst[p] / p)
    assert worst[1e-7] < 0.3 * worst[1e-6]


@pytest.mark.parametrize("value", [0.0, -1e-6])
def test_position_tolerance_must_be_positive(value):
    with pytest.raises(ValueError, match="position_tolerance"):
        GaussSeidelConfig(position_tolerance=value)


def test_cap_hits_are_counted_and_logged_per_step_at_debug_only(caplog):
    """Every step of a pile capped at 2 sweeps hits the cap: counted each time, one DEBUG line
    each with its residual, nothing at WARNING (the run loop summarises them per output
    interval: coupling.diagnostics.ContactConvergence)."""
    solver = falling_pile(GaussSeidelConfig(tolerance=1e-12, max_iterations=2))
    for _ in range(5):  # into contact with the floor
        solver.step(4e-4)
    hits_before = solver.cap_hits
    caplog.clear()
    with caplog.at_level("DEBUG", logger="grains"):
        for _ in range(20):
            assert solver.step(4e-4).cap_hit
    assert solver.cap_hits == hits_before + 20
    reported = [r for r in caplog.records if "hit its cap" in r.getMessage()]
    assert len(reported) == 20 and all(r.levelname == "DEBUG" for r in reported)
    assert f"({solver.cap_hits} cap hits so far)" in reported[-1].getMessage()
