"""What the coupling reads back from the fluid's fields each step, built once per mesh.

``PressureGradient``: the nodal (lumped L2) projection of grad p that the grains sample.
``FluidReceived``: the total of the implicit drag that the fluid takes inside its equations.

Both were one vector assembly (and one coefficient packing) per call, three a coupled step:
about 9 ms of the bubbling bed's 11.5 ms of coupling (10.6k nodes). The projection is linear in
the fluid's P1 pressure, so it is a product with a matrix assembled once, and the pressure
reaction's total follows from it; the drag's total needs only its integral over the domain: one
numba pass over the cells with the fluid's quadrature.
"""

import dolfinx
import numba
import numpy as np
import ufl
from mpi4py import MPI

from fluid.packing import CoefficientPacker


@numba.njit(cache=True)
def _csr_product(indptr, indices, data, x, stride, offset, out, components):
    """out[i * components + k] = sum_j A_k[i, j] x[j * stride + offset] for the matrices A_k
    stored with one sparsity (``data[k]``), over all local rows."""
    rows = indptr.size - 1
    for i in range(rows):
        for k in range(components):
            total = 0.0
            for jj in range(indptr[i], indptr[i + 1]):
                total += data[k, jj] * x[indices[jj] * stride + offset]
            out[i * components + k] = total


def _fluid_dx(fluid):
    return ufl.Measure(
        "dx", domain=fluid.mesh, metadata={"quadrature_degree": fluid.config.quadrature_degree}
    )


class PressureGradient:
    """G: the P1 nodal projection of grad p, G_n = (1/V_n) integral of N_n grad p (lumped L2);
    with the bed's capillary closure, of the pore-pressure gradient grad p - X grad S_w
    (fluid/bed_capillarity.py), whose reaction the fluid takes with the same solid share.

    With the fluid's own quadrature, integral of (1 - phi) grad p = sum_n (1 - phi_n) V_n G_n =
    sum_p V_p G(x_p) whenever 1 - phi_n = S_n / V_n (no clipping): the pressure reaction the
    fluid takes in its equations is exactly minus the grains' -V_p G(x_p). p includes the
    hydrostatic part (P2) that the fluid splits off.

    The part of the P1 unknown p is B p, with B_k[n, m] = integral of N_n dN_m/dx_k assembled
    once (not finalised: each rank's rows hold its own cells' share, as an assembled vector
    before its reverse scatter); the hydrostatic part's projection is assembled again only when
    p_h changes (two fluids).
    """

    def __init__(self, fluid, nodal_volume):
        V = fluid.v.function_space
        Q = fluid.p.function_space
        dim = fluid.mesh.geometry.dim
        self.G = dolfinx.fem.Function(V, name="pressure_gradient")
        dx = _fluid_dx(fluid)
        p, q = ufl.TrialFunction(Q), ufl.TestFunction(Q)
        matrices = [
            dolfinx.fem.assemble_matrix(dolfinx.fem.form(p.dx(k) * q * dx)) for k in range(dim)
        ]
        for m in matrices[1:]:
            if not (
                np.array_equal(m.indptr, matrices[0].indptr)
                and np.array_equal(m.indices, matrices[0].indices)
            ):
                raise RuntimeError("pressure gradient: the component matrices differ in sparsity")
        rows, columns = matrices[0].index_map(0), matrices[0].index_map(1)
        nodes = Q.dofmap.index_map
        if not (rows.size_local == nodes.size_local and np.array_equal(rows.ghosts, nodes.ghosts)):
            raise RuntimeError("pressure gradient: the matrix rows are not the local nodes")
        # in parallel the column map extends the nodes' ghosts, for the columns that other ranks'
        # cells add to owned rows; this rank's own share there is zero (the matrix is not
        # finalised), and every column its cells touch is a local node
        data = np.array([m.data for m in matrices])
        local = nodes.global_to_local(columns.local_to_global(matrices[0].indices))
        foreign = local < 0
        if np.any(data[:, foreign] != 0.0):
            raise RuntimeError("pressure gradient: a local cell couples to a non-local node")
        local[foreign] = 0
        data[:, foreign] = 0.0
        self._indptr = matrices[0].indptr
        self._indices = local.astype(np.int32)
        self._data = data
        self._U = fluid.U.x.array
        self._stride = fluid.U.function_space.dofmap.index_map_bs
        self._offset = dim  # p follows the d velocity components at each node
        self._scale = np.repeat(1.0 / nodal_volume, dim)
        self._integral = np.zeros_like(self.G.x.array)
        self._owned = V.dofmap.index_map.size_local
        self._dim = dim
        hydrostatic = getattr(fluid, "hydrostatic", None)
        self._p_h = None if hydrostatic is None else hydrostatic.p_h
        if self._p_h is not None:
            w = ufl.TestFunction(V)
            self._hydrostatic_form = dolfinx.fem.form(ufl.inner(ufl.grad(self._p_h), w) * dx)
            self._hydrostatic_part = np.zeros_like(self.G.x.array)
        closure = getattr(fluid, "bed_capillarity", None)
        #: Psi_h, the closure's P1 potential whose gradient joins -grad p (B Psi_h, with B
        #: the same matrices as the pressure's), or None
        self._potential = None if closure is None else closure.potential.x.array
        if self._potential is not None:
            self._capillary_part = np.zeros_like(self.G.x.array)
        self._built_from = None
        self._comm = fluid.comm

    def update(self):
        """G of the fluid's current pressure; rebuilt only when the state changed since the
        last call (a coupled step samples G twice, before and after the fluid step, and the
        first finds the state of the previous step's second). Collective: the ranks decide
        together (a rank whose own entries did not change still joins the scatters)."""
        inputs = [self._U] + ([] if self._p_h is None else [self._p_h.x.array])
        if self._potential is not None:
            inputs.append(self._potential)
        same = self._built_from is not None and all(
            np.array_equal(a, b) for a, b in zip(inputs, self._built_from, strict=True)
        )
        if self._comm.size > 1:
            same = self._comm.allreduce(same, op=MPI.LAND)
        if same:
            return self.G
        previous, self._built_from = self._built_from, [a.copy() for a in inputs]
        if self._p_h is not None and (
            previous is None or not np.array_equal(previous[1], self._p_h.x.array)
        ):  # the (unscattered) integral of N_n grad p_h, again only when p_h changed
            self._hydrostatic_part[:] = 0.0
            dolfinx.fem.assemble_vector(self._hydrostatic_part, self._hydrostatic_form)
        b = self.G.x
        _csr_product(
            self._indptr, self._indices, self._data, self._U, self._stride, self._offset,
            b.array, self._dim,
        )  # fmt: skip
        if self._p_h is not None:
            b.array[:] += self._hydrostatic_part
        if self._potential is not None:
            _csr_product(
                self._indptr, self._indices, self._data, self._potential, 1, 0,
                self._capillary_part, self._dim,
            )  # fmt: skip
            b.array[:] -= self._capillary_part
        b.scatter_reverse(dolfinx.la.InsertMode.add)
        b.scatter_forward()
        self._integral[:] = b.array
        b.array[:] *= self._scale
        return self.G

    def reaction(self, phi, responding=None) -> np.ndarray:
        """The pressure reaction the fluid takes, integral of (1 - phi - s_r) grad p (N; 2D
        N/m), with ``phi`` the fluid's P1 porosity and ``responding`` its s_r (None: 0):
        sum_n (1 - phi_n - s_r,n) integral of N_n grad p. The same sum as the fluid's, for any
        quadrature: 1 - phi - s_r = sum_n (1 - phi_n - s_r,n) N_n at every point, and the
        projection uses the fluid's quadrature (collective)."""
        self.update()
        owned = self._owned
        solid = 1.0 - phi.x.array[:owned]
        if responding is not None:
            solid = solid - responding.x.array[:owned]
        local = (solid[:, None] * self._integral[: owned * self._dim]
                 .reshape(owned, self._dim)).sum(axis=0)  # fmt: skip
        return self._comm.allreduce(local, MPI.SUM) if self._comm.size > 1 else local


@numba.njit(cache=True)
def _drag_integral(nodes, geometry, x, shape, weights, K, phi, U, stride, u_s, out):
    """out[k] = -sum over the cells of sum_q w_q |det J| K (v_k / phi - u_s,k) at the
    quadrature points, K, phi, v (in U) and u_s P1 on an affine simplex mesh."""
    cells, vertices = nodes.shape
    dim = out.size
    points = weights.size
    jacobian = np.empty((dim, dim))
    for c in range(cells):
        for i in range(dim):
            for j in range(dim):
                jacobian[i, j] = x[geometry[c, j + 1], i] - x[geometry[c, 0], i]
        if dim == 2:
            det = jacobian[0, 0] * jacobian[1, 1] - jacobian[0, 1] * jacobian[1, 0]
        else:
            det = (
                jacobian[0, 0] * (jacobian[1, 1] * jacobian[2, 2] - jacobian[1, 2] * jacobian[2, 1])
                - jacobian[0, 1]
                * (jacobian[1, 0] * jacobian[2, 2] - jacobian[1, 2] * jacobian[2, 0])
                + jacobian[0, 2]
                * (jacobian[1, 0] * jacobian[2, 1] - jacobian[1, 1] * jacobian[2, 0])
            )
        scale = abs(det)
        for q in range(points):
            Kq = 0.0
            phiq = 0.0
            for a in range(vertices):
                Kq += shape[q, a] * K[nodes[c, a]]
                phiq += shape[q, a] * phi[nodes[c, a]]
            for k in range(dim):
                vq = 0.0
                usq = 0.0
                for a in range(vertices):
                    vq += shape[q, a] * U[nodes[c, a] * stride + k]
                    usq += shape[q, a] * u_s[nodes[c, a] * dim + k]
                out[k] -= weights[q] * scale * Kq * (vq / phiq - usq)


class FluidReceived:
    """The total of the implicit drag that the fluid takes inside its own equations,
    -integral K_g (v/phi - u_s) (N; 2D N/m), with the fluid's quadrature (v / phi is not
    polynomial: the total must use the quadrature of the fluid's forms to balance the grains'
    share to round-off): one numba pass over the owned cells of an affine simplex mesh (the
    form, assembled into one value per cell, otherwise; 1.0 against 1.6 ms for the bubbling
    bed's 20.7k triangles)."""

    def __init__(self, fluid, K, u_s):
        import basix

        self.comm = fluid.comm
        mesh = fluid.mesh
        dim = mesh.geometry.dim
        self.dim = dim
        self._fields = (K.x.array, fluid.phi.x.array, fluid.U.x.array, u_s.x.array)
        self._stride = fluid.U.function_space.dofmap.index_map_bs
        cells = mesh.topology.index_map(mesh.topology.dim).size_local
        degree = fluid.config.quadrature_degree
        affine = mesh.geometry.cmaps[0].degree == 1 and mesh.topology.cell_name() in (
            "triangle",
            "tetrahedron",
        )
        if affine:
            cell = basix.CellType.triangle if dim == 2 else basix.CellType.tetrahedron
            points, self._weights = basix.make_quadrature(cell, degree)
            self._shape = np.column_stack([1.0 - points.sum(axis=1), points])
            self._nodes = np.ascontiguousarray(fluid.phi.function_space.dofmap.list[:cells])
            self._geometry = np.ascontiguousarray(mesh.geometry.dofmaps[0][:cells])
            self._x = np.ascontiguousarray(mesh.geometry.x[:, :dim])
            self._form = None
            return
        space = dolfinx.fem.functionspace(mesh, ("DG", 0, (dim,)))
        self._owned = space.dofmap.index_map.size_local
        self._cell_values = dolfinx.fem.Function(space)
        w = ufl.TestFunction(space)
        v = fluid.parts()[0]
        drag = -K * (v / fluid.phi - u_s)
        self._form = dolfinx.fem.form(ufl.inner(drag, w) * _fluid_dx(fluid))
        self._pack = CoefficientPacker(self._form)

    def drag(self) -> np.ndarray:
        """The total with the current fields (collective)."""
        if self._form is None:
            local = np.zeros(self.dim)
            K, phi, U, u_s = self._fields
            _drag_integral(
                self._nodes, self._geometry, self._x, self._shape, self._weights,
                K, phi, U, self._stride, u_s, local,
            )  # fmt: skip
        else:
            b = self._cell_values.x.array
            b[:] = 0.0
            dolfinx.fem.assemble_vector(b, self._form, coeffs=self._pack.pack())
            local = b[: self._owned * self.dim].reshape(-1, self.dim).sum(axis=0)
        return self.comm.allreduce(local, MPI.SUM) if self.comm.size > 1 else local
