"""Boundary conditions by boundary name: Dirichlet data for v, open boundaries for a and p.

Precedence where boundaries meet (a corner, the ends of an inlet): no-slip wins over free-slip,
which wins over inlets and prescribed velocities. The inlet profile is a plug along the inlet's
mean inward normal, scaled after that precedence so that the integral of the imposed v.n over
the inlet is exactly the flow rate; an inlet left without velocity dofs is an error.
"""

import logging
from dataclasses import dataclass, field

import dolfinx
import numpy as np
import ufl
from mpi4py import MPI

from fluid.config import BoundaryCondition, FluidConfig
from fluid.expression import compile_expression, depends_on_time

log = logging.getLogger(__name__)


@dataclass
class BoundarySetup:
    """What the solver needs from the boundary conditions."""

    bcs: list  # dolfinx DirichletBC on the mixed space, in precedence order
    open_boundaries: list  # (ds, a_in UFL expression) on inlets, outlets, velocity BCs
    outlets: list  # (ds, pressure Constant)
    updates: list = field(default_factory=list)  # callables(t) refreshing time-dependent data
    inlet_rates: dict = field(default_factory=dict)  # name -> imposed flow rate, m^3/s (2D m^2/s)
    inflow_concentration: dict = field(default_factory=dict)  # name -> a_in on open boundaries


def _axis_of_normal(domain, name: str) -> int:
    """The coordinate axis a plane boundary is normal to (free-slip and symmetry need one)."""
    mesh = domain.mesh
    n = ufl.FacetNormal(mesh)
    ds = domain.ds(name)
    comm = mesh.comm
    area = comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(1.0 * ds)), MPI.SUM)
    if area <= 0:
        raise ValueError(f"boundaries.{name}: the boundary has no facets")
    gdim = mesh.geometry.dim
    spread = []
    for i in range(gdim):
        mean = comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(n[i] * ds)), MPI.SUM)
        sq = comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(n[i] ** 2 * ds)), MPI.SUM)
        spread.append((abs(mean) / area, sq / area))
    for i, (_, mean_sq) in enumerate(spread):
        if mean_sq > 1 - 1e-8:
            return i
    raise ValueError(
        f"boundaries.{name}: free-slip and symmetry need a plane normal to a coordinate axis "
        f"(mean |n_i| per axis: {[round(s[0], 6) for s in spread]})"
    )


def concentration_in(config: FluidConfig, bc: BoundaryCondition, mesh, time):
    """a of the fluid entering through ``bc``, as a UFL expression (x, t)."""
    text = config.phase_concentration(bc.phase)
    try:
        return ufl.as_ufl(float(text))
    except ValueError:
        pass
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
    a_in = dolfinx.fem.Function(V)
    evaluate = compile_expression(text, "phase")
    a_in.interpolate(lambda x: evaluate(x, float(time.value)))
    if not depends_on_time(text):
        return a_in
    return a_in, (lambda t: a_in.interpolate(lambda x: evaluate(x, t)))


class _VelocityComponents:
    """Dirichlet conditions on the velocity components of the state space W (P1 with
    (v_1..v_d, p[, a]) per node) from data in the vector P1 space V (same node numbering)."""

    def __init__(self, W, V):
        self.V, self.gdim = V, V.dofmap.index_map_bs
        self.spaces = []
        for axis in range(self.gdim):
            Wi = W.sub(axis)
            Qi, to_W = Wi.collapse()
            nodes = np.asarray(to_W, dtype=np.int64) // W.dofmap.index_map_bs
            self.spaces.append((Wi, Qi, nodes))

    def condition(self, fdim, facets, axis: int, values=None):
        """v_axis = values (a Function on V, its component ``axis``; None: 0) on ``facets``."""
        Wi, Qi, nodes = self.spaces[axis]
        dofs = dolfinx.fem.locate_dofs_topological((Wi, Qi), fdim, facets)
        g = dolfinx.fem.Function(Qi)
        if values is not None:
            g.x.array[:] = values.x.array.reshape(-1, self.gdim)[nodes, axis]
        return dolfinx.fem.dirichletbc(g, dofs, Wi), g

    def copy(self, values, targets) -> None:
        """Refresh the component Functions ``targets`` from ``values`` (on V)."""
        array = values.x.array.reshape(-1, self.gdim)
        for axis, ((_, _, nodes), g) in enumerate(zip(self.spaces, targets, strict=True)):
            g.x.array[:] = array[nodes, axis]


def build_boundaries(domain, config: FluidConfig, W, V, time) -> BoundarySetup:
    """Dirichlet conditions and open-boundary data for every named boundary of ``domain``
    (W: the state space; V: the vector P1 space of v)."""
    mesh = domain.mesh
    fdim = mesh.topology.dim - 1
    gdim = mesh.geometry.dim
    missing = sorted(set(domain.boundaries) - set(config.boundaries))
    unknown = sorted(set(config.boundaries) - set(domain.boundaries))
    if unknown:
        raise ValueError(
            f"boundaries: {unknown} are not boundaries of the mesh "
            f"(it has {sorted(domain.boundaries)})"
        )
    if missing:
        raise ValueError(f"boundaries: no condition given for {missing}")
    components = _VelocityComponents(W, V)
    setup = BoundarySetup(bcs=[], open_boundaries=[], outlets=[])
    no_slip, slip, given = [], [], []

    for name, bc in config.boundaries.items():
        facets = domain.facets(name)
        if bc.kind == "no_slip":
            bcs = [components.condition(fdim, facets, axis)[0] for axis in range(gdim)]
            no_slip.append((bcs, facets))
        elif bc.kind in ("free_slip", "symmetry"):
            axis = _axis_of_normal(domain, name)
            slip.append((components.condition(fdim, facets, axis)[0], axis, facets))
        elif bc.kind == "outlet":
            pressure = dolfinx.fem.Constant(mesh, float(bc.pressure))
            setup.outlets.append((domain.ds(name), pressure))
        elif bc.kind in ("inlet", "velocity"):
            given.append((name, bc, facets))
        if bc.kind in ("inlet", "outlet", "velocity") and config.two_fluids:
            a_in = concentration_in(config, bc, mesh, time)
            if isinstance(a_in, tuple):
                a_in, update = a_in
                setup.updates.append(update)
            setup.open_boundaries.append((domain.ds(name), a_in))
            setup.inflow_concentration[name] = a_in

    # dofs fixed by walls, to zero the inlet profile there before measuring its flux
    n_dofs = V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts
    wall_value = np.ones((n_dofs, V.dofmap.index_map_bs))
    for _, facets in no_slip:
        wall_value[dolfinx.fem.locate_dofs_topological(V, fdim, facets), :] = 0.0
    for _, axis, facets in slip:
        dofs = dolfinx.fem.locate_dofs_topological(V, fdim, facets)
        wall_value[dofs, axis] = 0.0

    velocity_bcs = []
    for name, bc, facets in given:
        g = dolfinx.fem.Function(V)
        if bc.kind == "inlet":
            rate = bc.volume_rate
            blocks = dolfinx.fem.locate_dofs_topological(V, fdim, facets)
            _plug_inlet(domain, name, g, blocks, wall_value, rate)
            setup.inlet_rates[name] = rate
        else:
            evaluators = [
                compile_expression(e, f"velocity[{i}]") for i, e in enumerate(bc.velocity)
            ]
            if len(evaluators) != gdim:
                raise ValueError(
                    f"boundaries.{name}.velocity: needs {gdim} components (got {len(evaluators)})"
                )

        pairs = [components.condition(fdim, facets, axis, g) for axis in range(gdim)]
        velocity_bcs += [bc_axis for bc_axis, _ in pairs]
        if bc.kind == "velocity":
            targets = [g_axis for _, g_axis in pairs]

            def update(t, g=g, evaluators=evaluators, targets=targets):
                g.interpolate(lambda x: np.stack([e(x, t) for e in evaluators]))
                components.copy(g, targets)

            update(float(time.value))
            if any(depends_on_time(e) for e in bc.velocity):
                setup.updates.append(update)

    setup.bcs = velocity_bcs + [s[0] for s in slip] + [b for s in no_slip for b in s[0]]
    return setup


def _plug_inlet(domain, name, g, blocks, wall_value, rate):
    """Fill ``g`` with a plug along the mean inward normal at the dof ``blocks``, zero it where
    walls win, and scale it so that the integral of -g.n over the inlet is ``rate``."""
    mesh = domain.mesh
    comm = mesh.comm
    ds = domain.ds(name)
    n = ufl.FacetNormal(mesh)
    gdim = mesh.geometry.dim
    mean_n = np.array(
        [
            comm.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(n[i] * ds)), MPI.SUM)
            for i in range(gdim)
        ]
    )
    norm = np.linalg.norm(mean_n)
    if norm == 0:
        raise ValueError(f"boundaries.{name}: the inlet has no facets on this mesh")
    direction = -mean_n / norm
    values = g.x.array.reshape(-1, gdim)
    values[:] = 0.0
    values[blocks] = direction
    values *= wall_value
    g.x.scatter_forward()
    flux = comm.allreduce(
        dolfinx.fem.assemble_scalar(dolfinx.fem.form(ufl.dot(g, n) * ds)), MPI.SUM
    )
    if not flux < -1e-14 * max(norm, 1e-300):
        raise ValueError(
            f"boundaries.{name}: the inlet carries no free velocity dofs on this mesh (imposed "
            f"flux {flux:.3g}); refine the mesh at the inlet or make it its own gmsh curve"
        )
    values *= rate / -flux
    g.x.scatter_forward()
    log.info("inlet %s: flow rate %.6g m^3/s, plug speed %.6g m/s", name, rate, rate / -flux)
