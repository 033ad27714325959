"""MigFlow 1.4's 2d_bubbling_fluidized_bed.py, timed: run in MigFlow's own Python 3.11 venv;
prints JSON.

    MKL_NUM_THREADS=1 bench/.migflow-venv/bin/python bench/migflow/bubbling_bed.py STEPS \
        [--msh FILE.msh] [--volume-ratio 1.0] [--inflow example|over_phi]

The scene of bench/coupled_step.py's ``bubbling_bed`` (which is the example's, input index 2):
3,819 glass disks of 1 mm (2500 kg/m^3) in a hexagonal packing with gaps r (the grains sorted
by height with a stable sort, as sparge's scene does, so that the same grains are kept), in
nitrogen (1.204 kg/m^3, 2e-5 Pa s) in an 8 x 25 cm box, 1.71 m/s through the bottom except a
1.3 cm no-slip nozzle, open top (p = 0), Hele-Shaw volume drag 12 mu / (1.5 cm)^2, friction
0.3, dt = 1 ms, one grain step per fluid step at least (MigFlow picks more from the grains' free
velocities), contact tolerance 1e-3 r. Differences from the example, to match sparge's scene:

- no heat transfer: the example's advection-diffusion problem and the density's temperature
  dependence (rho (1 - min(beta dT, 0.3))) are left out; the density stays 1.204;
- ``--volume-ratio`` (default 1, sparge's full disk volume; the example's 0.82) scales the grain
  volumes given to the fluid;
- grain-wall friction 0.3 like grain-grain (the example: 1.0);
- ``--msh FILE``: the mesh is read from FILE (sparge's own mesh, physical names bottom, top,
  left, right, nozzle, written by bench/coupled_step.py); without it the example's own gmsh
  mesh (lc = 1.5 mm, Mesh.Algorithm 2).

Two untimed warm-up steps, then STEPS timed ones, each split as MigFlow's loop runs it:
``fluid`` = ``FluidProblem.implicit_euler`` (assembly and Pardiso solve, porosity terms
included), ``coupling`` = ``set_particles`` (porosity and grain location) +
``compute_node_force`` (the fluid force on each grain), ``contacts`` =
``time_integration._advance_particles`` (free velocities, sub-steps, NSCD contacts).
"""

import argparse
import json
import sys
from pathlib import Path

import gmsh
import numpy as np
from migflow import fluid, scontact, time_integration
from timing import StepTimer

# bench/, after MigFlow's site-packages: the NumPy-only modules shared with sparge's side
sys.path.append(str(Path(__file__).resolve().parents[1]))
from bubbling_bed_packing import example_packing  # noqa: E402
from grain_overlap import max_overlap_after  # noqa: E402

CM = 0.01


def example_mesh(height, width, nozzle, lc, origin):
    """The example's gen_mesh, with sparge's boundary names."""
    o = np.asarray(origin)
    gmsh.model.add("box")
    p0 = gmsh.model.occ.add_point(o[0], o[1], 0, lc)
    p1 = gmsh.model.occ.add_point(o[0] + (width - nozzle) / 2, o[1], 0, lc)
    p2 = gmsh.model.occ.add_point(o[0] + (width + nozzle) / 2, o[1], 0, lc)
    p3 = gmsh.model.occ.add_point(o[0] + width, o[1], 0, lc)
    p4 = gmsh.model.occ.add_point(o[0] + width, o[1] + height, 0, lc)
    p5 = gmsh.model.occ.add_point(o[0], o[1] + height, 0, lc)
    lines = [
        gmsh.model.occ.add_line(a, b)
        for a, b in ((p0, p1), (p1, p2), (p2, p3), (p3, p4), (p4, p5), (p5, p0))
    ]
    loop = gmsh.model.occ.add_curve_loop(lines)
    gmsh.model.occ.add_plane_surface([loop])
    gmsh.model.occ.synchronize()
    l0, l1, l2, l3, l4, l5 = lines
    gmsh.model.add_physical_group(1, [l0, l2], name="bottom")
    gmsh.model.add_physical_group(1, [l4], name="top")
    gmsh.model.add_physical_group(1, [l5], name="left")
    gmsh.model.add_physical_group(1, [l3], name="right")
    gmsh.model.add_physical_group(1, [l1], name="nozzle")
    gmsh.model.add_physical_group(2, [1], name="domain")
    gmsh.option.setNumber("Mesh.Algorithm", 2)
    gmsh.model.mesh.generate(2)


def superficial_inflow(problem, v_b):
    """The bottom's velocity v_b / phi(x) for MigFlow's (interstitial) unknown, phi the nodal
    porosity interpolated along the bottom at each call: the superficial inflow v_b of sparge's
    scene (bench/coupled_step.py's ``bubbling_bed``)."""

    def value(x):
        X = problem.coordinates()
        bottom = np.flatnonzero(np.abs(X[:, 1]) < 1e-9)
        order = bottom[np.argsort(X[bottom, 0])]
        phi = np.interp(x[:, 0], X[order, 0], problem.porosity()[order, 0])
        return v_b / phi

    return value


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("steps", type=int, nargs="?", default=20)
    ap.add_argument("--msh", default=None, help="mesh file (sparge's); default: the example's")
    ap.add_argument("--volume-ratio", type=float, default=1.0)
    ap.add_argument(
        "--inflow",
        choices=("example", "over_phi"),
        default="example",
        help="example: 1.71 m/s on MigFlow's velocity unknown at the bottom (its example, half "
        "sparge's gas flux); over_phi: 1.71 / phi(x), phi the porosity along the bottom (sparge's "
        "superficial inflow)",
    )
    args = ap.parse_args()
    height, width, nozzle, lc = 25 * CM, 8 * CM, 1.3 * CM, 0.15 * CM
    origin = np.array([-width / 2, 0.0])
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    if args.msh:
        gmsh.open(args.msh)
    else:
        example_mesh(height, width, nozzle, lc, origin)
    nodes = int(gmsh.model.mesh.get_nodes()[0].size)

    r, rho_p, friction = 0.05 * CM, 2500.0, 0.3
    p = scontact.ParticleProblem(2)
    for xi, yi in zip(*example_packing(width, r, rho_p, origin), strict=True):
        p.add_particle((xi, yi), r, np.pi * r**2 * rho_p, material="particle")
    bl, br = origin, origin + [width, 0]
    tl, tr = origin + [0, height], origin + [width, height]
    p.add_boundary_segment(bl, br, "bottom", "wall")
    p.add_boundary_segment(bl, tl, "left", "wall")
    p.add_boundary_segment(tl, tr, "top", "wall")
    p.add_boundary_segment(br, tr, "right", "wall")
    p.set_friction_coefficient(friction, "particle", "wall")
    p.set_friction_coefficient(friction, "particle", "particle")

    g = np.array([0, -9.81])
    rho, mu, depth, v_b = 1.204, 2.0e-5, 1.5 * CM, 1.71
    f = fluid.FluidProblem(
        2, g, mu, rho, volume_drag=12 * mu / depth**2, density_element=b"triangle_p1"
    )
    f.load_msh(None)
    inflow = v_b if args.inflow == "example" else superficial_inflow(f, v_b)
    f.set_open_boundary("bottom", velocity=[0, inflow])
    f.set_open_boundary("top", pressure=0)
    f.set_wall_boundary("nozzle")
    f.set_wall_boundary(["left", "right"])
    f.set_strong_boundary("bottom", velocity=[0, inflow])
    f.set_strong_boundary("nozzle", velocity=[0, 0])
    dt = 1e-3
    weight = g * (np.pi * p.r() ** 2 * rho_p)
    timed = StepTimer()

    def step():
        timed(
            "coupling",
            lambda: f.set_particles(
                p.delassus(),
                args.volume_ratio * p.volume(),
                p.position(),
                p.velocity(),
                p.omega(),
                p.contact_forces(),
            ),
        )
        timed("fluid", lambda: f.implicit_euler(dt))
        fext = timed("coupling", lambda: weight + f.compute_node_force())
        timed.substeps.append(
            timed("contacts", lambda: time_integration._advance_particles(p, fext, dt, 1, 1e-3 * r))
        )

    timing = timed.run(step, args.steps)
    overlap = max_overlap_after(step, lambda: (p.position(), p.r()))
    out = {
        "grains": int(p.n_particles()),
        "mesh_nodes": nodes,
        "mesh": args.msh or "the example's (gmsh Mesh.Algorithm 2, lc 1.5 mm)",
        "volume_ratio": args.volume_ratio,
        "inflow": args.inflow,
        **timing,
        "grain_max_speed": float(np.abs(p.velocity()).max()),
        "max_overlap_m": overlap,
        "note": "MigFlow 1.4 live, same machine and invocation, MKL_NUM_THREADS=1, no heat",
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
