"""The coupling's read-back of the fluid (coupling/fluid_sums.py) against direct assembly of
the forms it replaces: the nodal projection of grad p (P1 unknown plus the P2 hydrostatic part),
the pressure reaction integral (1 - phi) grad p and the implicit drag's total; 1 and 2 ranks."""

import dolfinx
import numpy as np
import pytest
import ufl
from mpi4py import MPI

from coupling.fluid_sums import FluidReceived, PressureGradient
from fluid import BoundaryCondition, FluidConfig, FluidSolver, Phase
from meshes import MeshSpec, build_mesh


def _fluid_with_fields():
    """A water box on an unstructured mesh with smooth non-trivial p, v, phi, K and u_s."""
    domain = build_mesh(MeshSpec(dim=2, size=(0.02, 0.03), cell_size=2.5e-3), MPI.COMM_WORLD)
    walls = {name: BoundaryCondition("no_slip") for name in ("bottom", "left", "right", "top")}
    fluid = FluidSolver(
        domain, FluidConfig(phases=(Phase("water", 1000.0, 1e-3),), boundaries=walls)
    )
    x = fluid.W.tabulate_dof_coordinates()
    U = fluid.U.x.array.reshape(-1, 3)
    U[:, 0] = np.sin(200 * x[:, 1])
    U[:, 1] = np.cos(150 * x[:, 0]) * x[:, 1]
    U[:, 2] = 1e3 * np.sin(300 * x[:, 0] + 100 * x[:, 1]) + 5e4 * x[:, 0] ** 2
    fluid.phi.interpolate(lambda x: 0.6 + 0.3 * np.sin(400 * x[0]) * np.cos(250 * x[1]))
    K = dolfinx.fem.Function(fluid.phi.function_space)
    K.interpolate(lambda x: 50.0 + 40.0 * np.cos(300 * x[0] * x[1] * 1e2))
    u_s = dolfinx.fem.Function(fluid.v.function_space)
    u_s.interpolate(lambda x: np.vstack([0.1 * x[1] * 30, -0.2 + 0 * x[0]]))
    return fluid, K, u_s


def _assembled(fluid, form):
    b = dolfinx.fem.assemble_vector(dolfinx.fem.form(form))
    b.scatter_reverse(dolfinx.la.InsertMode.add)
    b.scatter_forward()
    return b.array


def _projection_parts(fluid):
    """The velocity space, the fluid's cell measure, a test function and the nodal volumes V_n
    that the projections of grad p are checked with."""
    V = fluid.v.function_space
    dx = ufl.Measure("dx", domain=fluid.mesh, metadata={"quadrature_degree": 2})
    volume = _assembled(fluid, ufl.TestFunction(fluid.phi.function_space) * dx)
    return V, dx, ufl.TestFunction(V), volume


@pytest.mark.mpi
def test_pressure_gradient_and_reaction_equal_their_forms():
    fluid, K, u_s = _fluid_with_fields()
    assert fluid.hydrostatic is not None  # the P2 part is in
    comm = MPI.COMM_WORLD
    V, dx, w, volume = _projection_parts(fluid)
    p = fluid.parts()[1] + fluid.hydrostatic.p_h
    reference = _assembled(fluid, ufl.inner(ufl.grad(p), w) * dx) / np.repeat(volume, 2)
    gradient = PressureGradient(fluid, volume)
    G = gradient.update().x.array
    owned = V.dofmap.index_map.size_local * 2
    scale = comm.allreduce(float(np.abs(reference[:owned]).max()), MPI.MAX)
    error = comm.allreduce(float(np.abs(G - reference).max()), MPI.MAX)
    assert scale > 1e4 and error < 1e-13 * scale  # ghosts included
    # a new state is seen: G follows it
    fluid.U.x.array[2::3] *= -2.0
    G2 = gradient.update().x.array
    reference2 = _assembled(fluid, ufl.inner(ufl.grad(p), w) * dx) / np.repeat(volume, 2)
    assert comm.allreduce(float(np.abs(G2 - reference2).max()), MPI.MAX) < 1e-13 * 2 * scale

    reaction = gradient.reaction(fluid.phi)
    direct = [
        comm.allreduce(
            dolfinx.fem.assemble_scalar(dolfinx.fem.form((1 - fluid.phi) * p.dx(k) * dx)), MPI.SUM
        )
        for k in range(2)
    ]
    assert np.abs(reaction - direct).max() < 1e-12 * np.abs(direct).max()

    drag = FluidReceived(fluid, K, u_s).drag()
    v = fluid.parts()[0]
    direct = [
        comm.allreduce(
            dolfinx.fem.assemble_scalar(dolfinx.fem.form(-K * (v[k] / fluid.phi - u_s[k]) * dx)),
            MPI.SUM,
        )
        for k in range(2)
    ]
    assert np.abs(drag - direct).max() < 1e-12 * np.abs(direct).max()
    assert np.abs(direct).min() > 0


@pytest.mark.mpi
def test_the_bed_closure_joins_the_pressure_gradient_the_grains_feel():
    """With the capillary-pressure closure, G is the projection of grad p - grad Psi_h (the
    grains get -V_p G: pushed towards the wetting fluid), and the reaction the fluid takes,
    integral of (1 - phi) (grad p - grad Psi_h), is its term momentum.capillary_pressure plus
    the pressure's: the exchange stays exact."""
    from fluid.config import BedCapillarity

    domain = build_mesh(MeshSpec(dim=2, size=(0.02, 0.03), cell_size=2.5e-3), MPI.COMM_WORLD)
    walls = {name: BoundaryCondition("no_slip") for name in ("bottom", "left", "right", "top")}
    closure = BedCapillarity(
        law="brooks_corey", grain_diameter=1e-4, leverett_j=0.5, pore_size_index=2.0
    )
    config = FluidConfig(
        phases=(Phase("ethanol", 790.0, 1.2e-3), Phase("air", 1.2, 1.8e-5)), boundaries=walls,
        surface_tension=0.022, resolved_surface_tension=False, bed_capillarity=closure,
    )  # fmt: skip
    fluid = FluidSolver(domain, config, porosity=lambda x: 0.4 + 0.2 * np.sin(300 * x[0]))
    fluid.set_state(a=lambda x: 0.5 * (1 + np.tanh((x[1] - 0.015) / 2e-3)))  # air below
    comm = MPI.COMM_WORLD
    V, dx, w, volume = _projection_parts(fluid)
    psi = fluid.bed_capillarity.potential
    p = fluid.parts()[1] + fluid.hydrostatic.p_h
    effective = ufl.grad(p) - ufl.grad(psi)
    reference = _assembled(fluid, ufl.inner(effective, w) * dx) / np.repeat(volume, 2)
    gradient = PressureGradient(fluid, volume)
    G = gradient.update().x.array
    scale = comm.allreduce(float(np.abs(reference).max()), MPI.MAX)
    assert comm.allreduce(float(np.abs(G - reference).max()), MPI.MAX) < 1e-12 * scale
    # inside the front (air below, ethanol above) the solid is pushed up, towards the liquid
    # the grains' share of -V_p G from the closure is +V_p grad Psi_h
    capillary = _assembled(fluid, ufl.inner(ufl.grad(psi), w) * dx).reshape(-1, 2)
    assert comm.allreduce(float(capillary[:, 1].max()), MPI.MAX) > 0
    assert comm.allreduce(float(capillary[:, 1].min()), MPI.MIN) >= -1e-12 * scale
    reaction = gradient.reaction(fluid.phi)
    term = dolfinx.fem.assemble_vector(dolfinx.fem.form(fluid.terms["momentum.capillary_pressure"]))
    term.scatter_reverse(dolfinx.la.InsertMode.add)
    bs = fluid.W.dofmap.index_map_bs
    owned = fluid.W.dofmap.index_map.size_local * bs
    for k in range(2):
        e = dolfinx.fem.Constant(fluid.mesh, np.eye(2)[k])
        direct = comm.allreduce(
            dolfinx.fem.assemble_scalar(dolfinx.fem.form(
                ufl.inner((1 - fluid.phi) * effective, e) * dx)), MPI.SUM,
        )  # fmt: skip
        assert abs(reaction[k] - direct) < 1e-12 * max(abs(direct), 1.0)
        # the fluid's term tested with w = e_k (the rows of component k summed) is the
        # closure's share of the reaction, -integral of (1 - phi) d Psi_h / dx_k, with its sign
        closure_share = comm.allreduce(
            dolfinx.fem.assemble_scalar(dolfinx.fem.form(
                (1 - fluid.phi) * psi.dx(k) * dx)), MPI.SUM,
        )  # fmt: skip
        rows = comm.allreduce(float(term.array[:owned][k::bs].sum()), MPI.SUM)
        assert abs(rows - closure_share) < 1e-12 * max(abs(closure_share), 1.0)
    assert abs(closure_share) > 1.0  # the y component: the front's push is there
