"""MigFlow 1.4's examples/depot.py, timed: run in MigFlow's own Python 3.11 venv; prints JSON.

    MKL_NUM_THREADS=1 bench/.migflow-venv/bin/python bench/migflow/depot.py STEPS

The scene is the example's (2,400 disks r = 2.5 mm, 1500 kg/m^3, 0.4 x 0.6 m of water, mesh
size 2 cm, dt = 1 ms, min_nsub = 2); two untimed warm-up steps, then STEPS timed ones
split as ``time_integration.iterate`` (no predictor-corrector, one fluid) runs them, in the
same order: ``coupling`` = ``set_particles`` (porosity and grain location) + ``compute_node_force``
(the fluid force on each grain), ``fluid`` = ``FluidProblem.implicit_euler`` (assembly and
Pardiso solve), ``contacts`` = ``time_integration._advance_particles`` (free velocities,
sub-steps, NSCD contacts).
"""

import json
import sys
from pathlib import Path

import gmsh
import numpy as np
from migflow import fluid, scontact, time_integration
from timing import StepTimer

# bench/, after MigFlow's site-packages: the NumPy-only modules shared with sparge's side
sys.path.append(str(Path(__file__).resolve().parents[1]))
from grain_overlap import max_overlap_after  # noqa: E402


def main():
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    height, width, mesh_size = 0.6, 0.4, 0.02
    origin = np.array([-width / 2, -height / 2])
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("box")
    gmsh.model.occ.add_rectangle(origin[0], origin[1], 0, width, height)
    gmsh.model.occ.synchronize()

    def line(x0, x1, eps=1e-6):
        r = gmsh.model.get_entities_in_bounding_box(
            x0[0] - eps, x0[1] - eps, -eps, x1[0] + eps, x1[1] + eps, eps, 1
        )
        return [tag for _, tag in r]

    h, w = height, width
    gmsh.model.add_physical_group(1, line(origin, origin + [w, 0]), name="Bottom")
    gmsh.model.add_physical_group(1, line(origin + [0, h], origin + [w, h]), name="Top")
    gmsh.model.add_physical_group(1, line(origin, origin + [0, h]), name="Left")
    gmsh.model.add_physical_group(1, line(origin + [w, 0], origin + [w, h]), name="Right")
    gmsh.model.add_physical_group(2, [1], name="domain")
    gmsh.model.mesh.set_size_callback(lambda dim, tag, x, y, z, lc: mesh_size)
    gmsh.model.mesh.generate(2)
    p = scontact.ParticleProblem(2)
    p.load_msh_boundaries(None, ["Top", "Left", "Right", "Bottom"])
    r, rhop, eps = 2.5e-3, 1500.0, 1e-8
    x = np.arange(r - eps, w - r + eps, 2 * r) + origin[0]
    y = np.arange(-r, -1.5e-1, -2 * r) - origin[1]
    x, y = np.meshgrid(x, y)
    for xi, yi in zip(x.flat, y.flat, strict=True):
        p.add_particle((xi, yi), r, r**2 * np.pi * rhop)
    g = np.array([0, -9.81])
    rho, nu = 1000.0, 1e-6
    f = fluid.FluidProblem(2, g, nu * rho, rho)
    f.load_msh(None)
    nodes = int(gmsh.model.mesh.get_nodes()[0].size)
    for name in ("Bottom", "Left", "Right", "Top"):
        f.set_wall_boundary(name)
    f.set_mean_pressure(0)
    f.set_particles(
        p.delassus(), p.volume(), p.position(), p.velocity(), p.omega(), p.contact_forces()
    )
    dt = 1e-3
    forces = np.pi * p.r() ** 2 * rhop * g

    timed = StepTimer()

    def step():  # time_integration.iterate(f, p, dt, min_nsub=2, external_particles_forces=forces)
        timed(
            "coupling",
            lambda: f.set_particles(
                p.delassus(), p.volume(), p.position(), p.velocity(), p.omega(), p.contact_forces()
            ),
        )
        timed("fluid", lambda: f.implicit_euler(dt))
        f0 = timed("coupling", lambda: f.compute_node_force() + forces)
        timed.substeps.append(
            timed("contacts", lambda: time_integration._advance_particles(p, f0, dt, 2, 1e-8))
        )

    timing = timed.run(step, steps)
    overlap = max_overlap_after(step, lambda: (p.position(), p.r()))
    out = {
        # load_msh_boundaries adds the boundary's mesh vertices as particles of radius 0
        "grains": int(np.count_nonzero(p.r() > 0)),
        "particles": int(p.n_particles()),
        "mesh_nodes": nodes,
        **timing,
        "grain_max_speed": float(np.abs(p.velocity()).max()),
        "max_overlap_m": overlap,
        "note": "MigFlow 1.4 live, same machine and invocation, MKL_NUM_THREADS=1",
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
