"""One grain settling in a closed box of water, run by MigFlow 1.4: the scene of
``coupling.reference_scenes.settle`` (2D, the case of bench/coupled_accuracy_cost.py).

Run in MigFlow's own Python 3.11 venv (bench/fluid_step.py's ``_migflow_python()`` makes it);
prints one JSON object on stdout:

    MKL_NUM_THREADS=1 bench/.migflow-venv/bin/python bench/migflow/settling.py \\
        --cell 2.5e-3 --dt 2e-3 --steps 60

The scene is sparge's: a glass disk (2500 kg/m^3, d = 100 um, mass pi d^2/4 rho_p per unit
depth) released at (width/2 + 0.0123 cell, 0.9 height) in a closed no-slip box of water
(1000 kg/m^3, 1e-3 Pa s), g = 9.81 m/s^2; the mesh is made by the same gmsh calls as
``meshes.build`` (geo rectangle, constant size field ``cell``, Frontal-Delaunay, optimised) with
the same gmsh (4.15.2), so both codes step the same mesh (the same node counts at 50 to 2.5 d;
identical node coordinates, checked at 6.25 d).

MigFlow's own stepping: ``time_integration.iterate`` with its defaults (no predictor-corrector),
``min_nsub`` grain sub-steps (1 as sparge's default; MigFlow adds more from the grain's speed),
gravity as the external force on the grain (the fluid adds the pressure-gradient force and the
drag). Walls no-slip as sparge's: ``set_wall_boundary`` (no normal flux) plus
``set_strong_boundary(velocity=[0, 0])``, as MigFlow's 2d_wheel.py; ``--walls weak`` keeps only
the first (no tangential condition), as its depot.py. No contact boundaries
(``load_msh_boundaries`` would add the boundary nodes as zero-radius particles): the grain falls
about 1 mm from 0.9 height and never nears a wall. MigFlow's ``@timeit`` prints timings to
stdout at exit: the JSON is the line that starts with ``{"code"``.

MigFlow's drag law (read from libmbfluid2.so's ``particle_drag_coeff``: its constants, and the
function called through ctypes against ``migflow_drag_coefficient`` below to 1e-15): per unit
depth in 2D, with d the diameter, c the porosity at the point (c' = max(c, 0.01) in the voidage
term), w the slip v_p - u at the point, Re = rho d c |w| / mu:

    F = gamma w,  gamma = (1/2) mu (0.63 sqrt(Re) + 4.8)^2 c'^-(2.8 - 0.65 exp(-(1.5 - ln Re')^2/2))

with Re' = rho d c' |w| / mu. (1/2) mu (0.63 sqrt(Re) + 4.8)^2 = (1/2) C_D rho d c |w| with
Dallavalle's C_D (0.63 + 4.8 / sqrt(Re))^2: Di Felice's form with the projected length d per
unit depth, as sparge's ``di_felice``, but a voidage exponent of -(1.8 - 0.65 exp(...)) on top
of the C_D rho d |w| term where sparge has Di Felice's -(1.7 - 0.65 exp(-(1.5 - log10 Re)^2 /
2)): natural log for log10, 2.8 for 2.7. At c = 1 (an isolated grain) both laws are the same
function of the slip, so the isolated-grain terminal velocity is the same number for both
codes (``isolated_terminal_velocity``); they differ only in how the local porosity next to the
grain (its own volume on the mesh) changes the drag. MigFlow spreads a 2D disk over the
triangles it overlaps (exact overlap areas), sparge over the P1 nodes of the cell holding it.

Measured, as sparge's ``settle``: the means over the last 30 % of the steps of the grain's
settling speed -v_p,y and of its slip u_y(x_p) - v_p,y (u from ``solution_at_coordinates`` at
the grain centre, after the step), their relative spreads (peak to peak over mean), the wall
and CPU time of the stepping (not of the set-up), and the mean porosity at the grain centre
(the P1 interpolant of MigFlow's nodal porosity) with the slip MigFlow's law gives there
(``porosity_terminal_velocity``).

``slip`` above takes the fluid at the grain's position after the step, x^{n+1}; MigFlow's drag
took it at x^n. Its drag (checked against ``get_forces_on_bodies`` to 1e-6, the rest being
the pressure force below) is D = sum_i (s_i / V_p) gamma_i (u^{n+1}(x_i) - v_p^{n+1}) over the
pieces i of the disk that ``set_particles`` cut at x^n (``bodies_csr_*``: areas s_i, centroids
x_i, one coefficient gamma_i each), and the fluid's force on the grain is D + P with
P = -sum_i s_i grad p^{n+1} (the cell-constant gradient of the P1 pressure in the piece's
triangle). ``drag_slip`` is the mean of sum_i (s_i / V_p) u^{n+1}_y(x_i) - v_p,y^{n+1}, the slip
that drag saw (sparge's ``settle`` reports that one: its drag and its slip take u^{n+1} at x^n).
``decomposition`` splits drag_slip / v_t - 1 step by step into exact parts (means over the
same steps; w(F, c) the slip where MigFlow's law at porosity c gives a drag F, W the buoyant
weight (rho_p - rho) V_p g, c the porosity at the grain centre x^n):
porosity w(W, c) / v_t - 1; pressure (w(W - dP, c) - w(W, c)) / v_t with dP = P_y - rho g V_p,
the buoyancy error (the grain's own pressure field sampled back); inertia
(w(D_y, c) - w(W - dP, c)) / v_t, D_y = W - dP + m dv_y/dt (the grain still accelerating);
coefficient drag_slip / v_t - w(D_y, c) / v_t (gamma taken at the old slip, and over the pieces'
porosity instead of c). ``--offset FX FY`` releases the grain at (width/2 + FX cell,
0.9 height + FY cell) (default 0.0123 0, sparge's ``settle``).
"""

import argparse
import contextlib
import ctypes
import json
import math
import os
import sys
import time
from pathlib import Path

import gmsh
import migflow
import numpy as np
from migflow import fluid, scontact, time_integration

RHO, MU, RHO_P, G = 1000.0, 1e-3, 2500.0, 9.81


def migflow_drag_coefficient(w, d, c, rho=RHO, mu=MU):
    """gamma (kg/(m s), per unit depth) of MigFlow 1.4's 2D ``particle_drag_coeff``, for a slip
    |w| (m/s) at porosity c."""
    re = rho * d * c * w / mu
    gamma = 0.5 * mu * (0.63 * math.sqrt(re) + 4.8) ** 2
    cc = max(c, 0.01)
    re_v = rho * d * cc * w / mu
    return gamma * cc ** -(2.8 - 0.65 * math.exp(-0.5 * (1.5 - math.log(re_v)) ** 2))


def library_drag_coefficient(w, d, c, rho=RHO, mu=MU):
    """The same from the library itself (its exported ``particle_drag_coeff``)."""
    lib = ctypes.CDLL(str(Path(migflow.__file__).parent / "libmbfluid2.so"))
    f = lib.particle_drag_coeff
    f.restype = ctypes.c_double
    f.argtypes = [ctypes.POINTER(ctypes.c_double)] + [ctypes.c_double] * 4 + [ctypes.c_int]
    slip = (ctypes.c_double * 2)(0.0, w)
    return f(slip, mu, rho, 0.5 * d, c, 1)


def isolated_terminal_velocity(d, c=1.0):
    """Slip (m/s) where MigFlow's drag at porosity c balances the buoyant weight
    (rho_p - rho) pi d^2 / 4 g of one disk; bisection to 1e-13 relative."""
    return slip_for_force((RHO_P - RHO) * math.pi * d * d / 4 * G, d, c)


def box_mesh(width, height, cell):
    """meshes.build's 2D rectangle (no inlets, bands or levels) in the current gmsh model."""
    geo = gmsh.model.geo
    left_top, right_top = geo.addPoint(0, height, 0), geo.addPoint(width, height, 0)
    b0, b1 = geo.addPoint(0, 0, 0), geo.addPoint(width, 0, 0)
    bottom, right = geo.addLine(b0, b1), geo.addLine(b1, right_top)
    left, top = geo.addLine(left_top, b0), geo.addLine(right_top, left_top)
    geo.addPlaneSurface([geo.addCurveLoop([bottom, right, top, left])])
    geo.synchronize()
    for tag, (name, curve) in enumerate(
        {"bottom": bottom, "top": top, "left": left, "right": right}.items(), start=1
    ):
        gmsh.model.addPhysicalGroup(1, [curve], tag, name=name)
    gmsh.model.addPhysicalGroup(2, [1], 1, name="domain")
    field = gmsh.model.mesh.field
    size = field.add("MathEval")
    field.setString(size, "F", repr(float(cell)))
    smallest = field.add("Min")
    field.setNumbers(smallest, "FieldsList", [size])
    field.setAsBackgroundMesh(smallest)
    for option, value in {
        "Mesh.MeshSizeExtendFromBoundary": 0,
        "Mesh.MeshSizeFromPoints": 0,
        "Mesh.MeshSizeFromCurvature": 0,
        "Mesh.MeshSizeMax": cell,
        "Mesh.Algorithm": 6,
        "Mesh.ElementOrder": 1,
        "Mesh.Optimize": 1,
    }.items():
        gmsh.option.setNumber(option, value)
    gmsh.model.mesh.generate(2)
    return int(gmsh.model.mesh.getNodes()[0].size)


def porosity_at(f, x):
    """MigFlow's nodal (P1) porosity interpolated at the point x (2,) of its mesh."""
    xy = f.coordinates()[:, :2]
    tri = xy[f.elements()]  # (n, 3, 2)
    a, b, c = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    det = b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0]
    r = x - a
    l1 = (r[:, 0] * c[:, 1] - r[:, 1] * c[:, 0]) / det
    l2 = (b[:, 0] * r[:, 1] - b[:, 1] * r[:, 0]) / det
    weights = np.c_[1 - l1 - l2, l1, l2]
    e = int(np.argmax(weights.min(axis=1)))  # the element holding x (largest min weight)
    return float(weights[e] @ f.porosity()[f.get_mapping("P1")[e], 0])


def slip_for_force(force, d, c):
    """w(F, c): the slip (m/s) where MigFlow's drag at porosity c is F (N/m); bisection to
    1e-13 relative."""
    lo, hi = 0.0, 1e-6
    while migflow_drag_coefficient(hi, d, c) * hi < force:
        lo, hi = hi, 2 * hi
    while hi - lo > 1e-13 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if migflow_drag_coefficient(mid, d, c) * mid < force else (lo, mid)
    return 0.5 * (lo + hi)


def body_pieces(f):
    """The pieces of the one body that MigFlow's drag integrates over, as cut by the last
    ``set_particles``: centroids (k, 2), areas (k,), triangles (k,) and coefficients gamma (k,)."""
    n = f.get_bodies_csr_size()
    element = f._get_matrix("bodies_csr_element_id", n, 1, ctypes.c_int)[:, 0].copy()
    xi = f._get_matrix("bodies_csr_xi", n, 2).copy()
    area = f._get_matrix("bodies_csr_surface", n, 1)[:, 0].copy()
    gamma = f._get_matrix("bodies_csr_gamma", n, 1)[:, 0].copy()
    tri = f.coordinates()[:, :2][f.elements()[element]]
    points = tri[:, 0] + xi[:, :1] * (tri[:, 1] - tri[:, 0]) + xi[:, 1:2] * (tri[:, 2] - tri[:, 0])
    return points, area, element, gamma


def pressure_gradient(f, element):
    """The cell-constant gradient of MigFlow's P1 pressure in the triangles ``element`` (k, 2)."""
    tri = f.coordinates()[:, :2][f.elements()[element]]  # (k, 3, 2)
    p = f.pressure()[:, 0][f.get_mapping("P1")[element]]  # (k, 3)
    jac = np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]], axis=1)  # rows: edges
    dp = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]], axis=1)
    return np.linalg.solve(jac, dp[:, :, None])[:, :, 0]


def split_drag_slip_error(rows, d, v_t, weight, buoyancy, slip_for_force) -> dict:
    """Means over the per-step ``rows`` (keys porosity, pressure_force, drag, drag_slip) of the
    parts of drag_slip / v_t - 1 (module text: porosity, pressure, inertia, coefficient);
    ``weight`` W and ``buoyancy`` rho g V_p in N/m, ``slip_for_force(F, d, phi)`` the law's
    w(F, phi) in m/s, ``d`` the diameter (m), ``v_t`` (m/s)."""
    parts = {k: [] for k in ("porosity", "pressure", "inertia", "coefficient")}
    for row in rows:
        phi, dP = row["porosity"], row["pressure_force"] - buoyancy
        w_phi = slip_for_force(weight, d, phi)
        w_p = slip_for_force(weight - dP, d, phi)
        w_d = slip_for_force(row["drag"], d, phi)
        parts["porosity"].append(w_phi / v_t - 1)
        parts["pressure"].append((w_p - w_phi) / v_t)
        parts["inertia"].append((w_d - w_p) / v_t)
        parts["coefficient"].append((row["drag_slip"] - w_d) / v_t)
    return {k: float(np.mean(v)) for k, v in parts.items()}


def decompose(rows, d, v_t):
    """The exact split of drag_slip / v_t - 1 (module text) for per-step rows (means)."""
    V = math.pi * d * d / 4
    W = (RHO_P - RHO) * V * G
    out = split_drag_slip_error(rows, d, v_t, W, RHO * G * V, slip_for_force)
    out["total"] = float(np.mean([r["drag_slip"] for r in rows]) / v_t - 1)
    out["pressure_excess_over_weight"] = float(
        np.mean([r["pressure_force"] - RHO * G * V for r in rows]) / W
    )
    out["inertia_over_weight"] = float(np.mean([r["inertia"] for r in rows]) / W)
    return out


def settle(*, d, width, height, cell, dt, steps, min_nsub=1, walls="no_slip", offset=(0.0123, 0.0)):
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setNumber("General.NumThreads", 1)
    gmsh.model.add("settle")
    nodes = box_mesh(width, height, cell)
    g = np.array([0.0, -G])
    r = 0.5 * d
    with contextlib.redirect_stdout(sys.stderr):  # MigFlow prints its timings every step
        p = scontact.ParticleProblem(2)
        x0 = (0.5 * width + offset[0] * cell, 0.9 * height + offset[1] * cell)
        p.add_particle(x0, r, math.pi * r * r * RHO_P)
        f = fluid.FluidProblem(2, g, MU, RHO)
        f.load_msh(None)
        for name in ("bottom", "top", "left", "right"):
            f.set_wall_boundary(name)
            if walls == "no_slip":
                f.set_strong_boundary(name, velocity=[0.0, 0.0])
        f.set_mean_pressure(0)
        f.set_particles(
            p.delassus(), p.volume(), p.position(), p.velocity(), p.omega(), p.contact_forces()
        )
        mass = math.pi * r * r * RHO_P
        forces = mass * g.reshape(1, 2)
        v, slip, porosity, rows = [], [], [], []
        wall = cpu = 0.0
        for _ in range(steps):
            x_start, v_start = p.position()[0].copy(), p.velocity()[0].copy()
            c_start = porosity_at(f, x_start)  # the porosity the fluid step will see
            w0, c0 = time.perf_counter(), time.process_time()
            time_integration.iterate(
                f, p, dt, min_nsub=min_nsub, external_particles_forces=forces,
                use_predictor_corrector=False,
            )  # fmt: skip
            wall += time.perf_counter() - w0
            cpu += time.process_time() - c0
            x = p.position()
            u = f.solution_at_coordinates(np.ascontiguousarray(x))[0, :2]
            vp = p.velocity()[0]
            v.append(-vp[1])
            slip.append(u[1] - vp[1])
            porosity.append(porosity_at(f, x[0]))
            points, area, element, gamma = body_pieces(f)  # cut at x_start
            share = area / area.sum()
            u_pieces = f.solution_at_coordinates(np.ascontiguousarray(points))[:, 1]
            total = f.get_forces_on_bodies()[0, 1]
            pressure = -float(area @ pressure_gradient(f, element)[:, 1])
            rows.append({
                "drag_slip": float(share @ u_pieces - vp[1]), "porosity": c_start,
                "pressure_force": pressure, "drag": total - pressure,
                "inertia": mass * (vp[1] - v_start[1]) / dt,
                "drag_model": float((share * gamma) @ (u_pieces - vp[1])),
                "fluid_at_grain": float(share @ u_pieces),
                "pieces": int(area.size),
            })  # fmt: skip
    gmsh.finalize()
    tail = slice(int(0.7 * steps), steps)
    v, slip = np.array(v[tail]), np.array(slip[tail])
    rows = rows[tail]
    v_t = isolated_terminal_velocity(d)
    drag = np.array([r["drag"] for r in rows])
    model = np.array([r["drag_model"] for r in rows])
    return {
        "offset": list(offset),
        "drag_slip": float(np.mean([r["drag_slip"] for r in rows])),
        "drag_error": abs(float(np.mean([r["drag_slip"] for r in rows])) / v_t - 1),
        "drag_porosity": float(np.mean([r["porosity"] for r in rows])),
        "fluid_at_grain_over_v_t": -float(np.mean([r["fluid_at_grain"] for r in rows])) / v_t,
        "drag_model_check": float(np.max(np.abs(model / drag - 1))),
        "pieces_mean": float(np.mean([r["pieces"] for r in rows])),
        "decomposition": decompose(rows, d, v_t),
        "mesh_nodes": nodes, "steps": steps, "min_nsub": min_nsub, "walls": walls,
        "velocity": float(v.mean()), "velocity_spread": float(np.ptp(v) / v.mean()),
        "slip": float(slip.mean()), "slip_spread": float(np.ptp(slip) / slip.mean()),
        "height": float(x[0, 1]), "porosity": float(np.mean(porosity[tail])),
        "wall_s": wall, "cpu_s": cpu, "s_per_step": wall / steps, "cpu_s_per_step": cpu / steps,
    }  # fmt: skip


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--d", type=float, default=1e-4, help="grain diameter, m")
    parser.add_argument("--width", type=float, default=0.01)
    parser.add_argument("--height", type=float, default=0.02)
    parser.add_argument("--cell", type=float, default=2.5e-3, help="mesh size, m")
    parser.add_argument("--dt", type=float, default=2e-3)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--min-nsub", type=int, default=1, help="MigFlow's grain sub-steps")
    parser.add_argument(
        "--walls", choices=("no_slip", "weak"), default="no_slip",
        help="no_slip: strong zero velocity on the weak walls (sparge's no_slip); weak: "
        "set_wall_boundary alone (no normal flux, no tangential condition: MigFlow's examples)",
    )  # fmt: skip
    parser.add_argument(
        "--offset", type=float, nargs=2, default=(0.0123, 0.0), metavar=("FX", "FY"),
        help="release at (width/2 + FX cell, 0.9 height + FY cell)",
    )  # fmt: skip
    args = parser.parse_args()
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    run = settle(
        d=args.d, width=args.width, height=args.height, cell=args.cell, dt=args.dt,
        steps=args.steps, min_nsub=args.min_nsub, walls=args.walls, offset=tuple(args.offset),
    )  # fmt: skip
    v_t = isolated_terminal_velocity(args.d)
    check = library_drag_coefficient(v_t, args.d, 0.9) / migflow_drag_coefficient(v_t, args.d, 0.9)
    out = {
        "code": "MigFlow 1.4", "cell": args.cell, "cell_over_d": args.cell / args.d,
        "dt": args.dt, **run,
        "isolated_terminal_velocity": v_t,
        "error": abs(run["slip"] / v_t - 1),
        "velocity_error": abs(run["velocity"] / v_t - 1),
        "porosity_terminal_velocity": isolated_terminal_velocity(args.d, run["porosity"]),
        "law_check": check - 1,
        "law": (
            "MigFlow 2D: gamma = mu/2 (0.63 sqrt(Re) + 4.8)^2 c^-(2.8 - 0.65 exp(-(1.5 - ln Re)^2"
            "/2)), Re = rho d c |w| / mu, per unit depth; equal to sparge's di_felice at c = 1"
        ),
    }  # fmt: skip
    print(json.dumps(out))


if __name__ == "__main__":
    main()
