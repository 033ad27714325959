"""Run MigFlow 1.4's contact solver (migflow.scontact) on a stored packing; prints JSON.

Run by bench/grains_step.py in MigFlow's own Python 3.11 venv:
    python bench/migflow/contacts.py PACKING.npz DT TOL_DISTANCE STEPS FRICTION
The packing holds x (n, dim), r (n,), density, lo, hi (box walls: floor and sides, open top).
Prints per-step times (wall, and CPU time of the thread), iterations, largest and rms grain
speeds [m/s], and the final positions.
MigFlow's ``tol`` is a distance: a contact counts as converged when dt times the change of its
relative velocity is below it (its queue of contacts then stops growing).
"""

import json
import sys
import time

import numpy as np
from migflow import scontact


def box_segments(p, lo, hi):
    (x0, y0), (x1, y1) = lo, hi
    top = y1
    p.add_boundary_segment(np.array([x0, y0]), np.array([x1, y0]), "bottom")
    p.add_boundary_segment(np.array([x0, y0]), np.array([x0, top]), "left")
    p.add_boundary_segment(np.array([x1, y0]), np.array([x1, top]), "right")


def box_triangles(p, lo, hi):
    c = [
        np.array([x, y, z]) for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])
    ]
    faces = {
        "bottom": (0, 1, 3, 2),
        "left": (0, 2, 6, 4),
        "right": (1, 3, 7, 5),
        "front": (0, 1, 5, 4),
        "back": (2, 3, 7, 6),
    }
    for tag, (a, b, cc, d) in faces.items():
        p.add_boundary_triangle(c[a], c[b], c[cc], tag)
        p.add_boundary_triangle(c[a], c[cc], c[d], tag)


def main():
    path, dt, tol, steps, friction = sys.argv[1:6]
    dt, tol, steps, friction = float(dt), float(tol), int(steps), float(friction)
    data = np.load(path)
    x, r, rho = data["x"], data["r"], float(data["density"])
    lo, hi = data["lo"], data["hi"]
    dim = x.shape[1]
    p = scontact.ParticleProblem(dim)
    (box_segments if dim == 2 else box_triangles)(p, lo, hi)
    vol = np.pi * r**2 if dim == 2 else 4.0 / 3.0 * np.pi * r**3
    for xi, ri, vi in zip(x, r, vol, strict=True):
        p.add_particle(xi, ri, vi * rho)
    p.set_friction_coefficient(friction)
    g = np.zeros(dim)
    g[-1] = -9.81
    forces = (vol * rho)[:, None] * g[None, :]
    iters, t_solve, t_step, cpu_step, v_max, v_rms = [], [], [], [], [], []
    for _ in range(steps):
        t0, c0 = time.perf_counter(), time.thread_time()
        ok = p.iterate(dt, forces, tol=tol)
        t_step.append(time.perf_counter() - t0)
        cpu_step.append(time.thread_time() - c0)
        t_solve.append(p.get_time_contacts_solve())
        iters.append(p.get_iters_contacts_solve())
        if not ok:
            iters[-1] = -abs(iters[-1])
        speed = np.linalg.norm(p.velocity(), axis=1)
        v_max.append(float(speed.max()))
        v_rms.append(float(np.sqrt(np.mean(speed**2))))
    print(
        json.dumps(
            {
                "steps": steps,
                "time_step": t_step,
                "cpu_time_step": cpu_step,
                "time_contacts_solve": t_solve,
                "iterations": iters,
                "contacts": int(p.contacts().shape[0]) if hasattr(p.contacts(), "shape") else None,
                "v_max": v_max,
                "v_rms": v_rms,
                "x_final": p.position().tolist(),
            }
        )
    )


if __name__ == "__main__":
    main()
