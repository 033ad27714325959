"""A fluid at rest stays at rest: over a porosity jump, and with a density jump of 1000 in it."""

import dolfinx
import numpy as np
import pytest
from mpi4py import MPI

from fluid import BoundaryCondition, FluidConfig, FluidSolver, Phase
from fluid.expression import compile_expression
from meshes import MeshSpec, build_mesh
from meshes.domain import tag_boundaries

WATER = Phase("water", 1000.0, 1e-3)
AIR = Phase("air", 1.0, 1.8e-5)
L = 0.1  # m


def _box(n, dim, perturb=0.0):
    comm = MPI.COMM_WORLD
    if dim == 2:
        mesh = dolfinx.mesh.create_rectangle(comm, [[0, 0], [L, L]], [n, n])
    else:
        mesh = dolfinx.mesh.create_box(comm, [[0, 0, 0], [L, L, L]], [n, n, n])
    if perturb:
        # a deterministic function of the coordinates, so ranks agree on shared nodes
        x, h = mesh.geometry.x, L / n
        inside = np.all((x[:, :dim] > 1e-12) & (x[:, :dim] < L - 1e-12), axis=1)
        xi = x[inside]
        x[inside, 0] += perturb * h * np.sin(91.7 * xi[:, 0] / h + 37.3 * xi[:, 1] / h)
        x[inside, 1] += perturb * h * np.sin(53.1 * xi[:, 0] / h - 71.9 * xi[:, 1] / h)
    return tag_boundaries(mesh, {"walls": lambda x: np.full(x.shape[1], True)})


def _hydrostatic_error(solver, rho):
    """max |p - p_exact| / max |p_exact| with p_exact = rho g (y_ref - y) (p = 0 at y_ref)."""
    Q = solver.p.function_space
    n = Q.dofmap.index_map.size_local
    y = Q.tabulate_dof_coordinates()[:n, 1]
    y_ref = solver.pressure_reference_point[1]
    exact = rho * 9.81 * (y_ref - y)
    comm = solver.comm
    err = comm.allreduce(float(np.abs(solver.p.x.array[:n] - exact).max()), MPI.MAX)
    scale = comm.allreduce(float(np.abs(exact).max()), MPI.MAX)
    return err / scale


@pytest.mark.mpi
@pytest.mark.parametrize("dim, n, steps", [(2, 16, 200), (3, 4, 200)])
def test_one_fluid_at_rest_over_porosity_jump(dim, n, steps):
    domain = _box(n, dim)
    config = FluidConfig(phases=(WATER,), boundaries={"walls": BoundaryCondition("no_slip")})
    solver = FluidSolver(domain, config, porosity=lambda x: np.where(x[1] < 0.5 * L, 0.4, 1.0))
    for _ in range(steps):
        solver.step(1e-2)
    speed = solver.max_speed()
    error = _hydrostatic_error(solver, WATER.density)
    if solver.comm.rank == 0:
        print(f"\n{dim}D one fluid over phi 0.4 | 1: max|v| = {speed:.3e} m/s, p error {error:.3e}")
    assert speed < 1e-10
    assert error < 1e-10


def _two_fluid_rest(n, dim, perturb, steps=200, dt=1e-3, width=0.005, domain=None, profile=None):
    domain = domain or _box(n, dim, perturb)
    profile = profile or f"0.5*(1 - tanh((y - {0.5 * L})/{width}))"
    walls = [name for name in domain.boundaries if name != "domain"]
    config = FluidConfig(
        phases=(WATER, AIR),
        initial_concentration=profile,
        boundaries={name: BoundaryCondition("no_slip") for name in walls},
    )
    a0 = compile_expression(profile)
    # water (a = 1) in the bed below (phi = 0.4), air above (phi = 1), both jumps together
    solver = FluidSolver(domain, config, porosity=lambda x: 1.0 - 0.6 * a0(x))
    for _ in range(steps):
        solver.step(dt)
    return solver.max_speed()


@pytest.mark.mpi
def test_two_fluids_at_rest_in_porosity_jump_layered_meshes():
    """Layered (structured) meshes: the stratified state is an exact discrete equilibrium."""
    speeds = [_two_fluid_rest(n, 2, 0.0) for n in (10, 20, 40)]
    if MPI.COMM_WORLD.rank == 0:
        print("\nwater|air at rest in phi 0.4|1, layered meshes 10, 20, 40: max|v| =", speeds)
    assert max(speeds) < 1e-10


@pytest.mark.mpi
def test_two_fluids_at_rest_3d_small():
    speed = _two_fluid_rest(4, 3, 0.0, steps=20)
    assert speed < 1e-10


@pytest.mark.mpi
def test_two_fluids_at_rest_perturbed_meshes_decrease():
    """Perturbed meshes: the P1 interpolant of the flat interface is wavy and sloshes; the
    velocity must decrease under refinement (measured, not an equilibrium)."""
    speeds = [_two_fluid_rest(n, 2, 0.2, steps=50) for n in (10, 20, 40)]
    if MPI.COMM_WORLD.rank == 0:
        print("\nwater|air at rest, perturbed meshes 10, 20, 40: max|v| =", speeds)
    assert speeds[0] > speeds[1] > speeds[2]


@pytest.mark.mpi
def test_two_fluids_at_rest_unstructured_meshes_with_levels():
    """Unstructured (gmsh) meshes whose edges follow the two ends of a flat interface of
    thickness 2 delta (``MeshSpec.levels``): a, rho(a) and phi = 1 - 0.6 a are linear in y in
    every cell, so the P2 hydrostatic split balances gravity and rest is a discrete solution."""
    y0, delta = 0.5 * L, 0.0025
    profile = f"clip(({y0 + delta} - y) / {2 * delta}, 0, 1)"
    speeds = []
    for n in (10, 20, 40):
        spec = MeshSpec(dim=2, size=(L, L), cell_size=L / n, levels=(y0 - delta, y0 + delta))
        domain = build_mesh(spec, MPI.COMM_WORLD)
        speeds.append(_two_fluid_rest(n, 2, 0.0, domain=domain, profile=profile))
    if MPI.COMM_WORLD.rank == 0:
        print("\nwater|air at rest in phi 0.4|1, unstructured meshes h = L/10, L/20, L/40 with")
        print("levels at the interface ends: max|v| after 200 steps =", speeds)
    assert max(speeds) < 1e-10
