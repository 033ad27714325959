"""The hydrostatic part of the pressure, split off so that a fluid at rest stays at rest.

With a density jump inside a cell, rho(a) g is linear in the cell while the gradient of a P1
pressure is constant: no P1 pressure balances gravity there, and PSPG (which divides by the
light phase's density) turns the mismatch into currents of 1e-3 to 1e-1 m/s. So the pressure is
split, p = p' + p_h, with p_h in P2 the least-squares hydrostatic pressure of the previous
step's density,

    find p_h in P2, p_h(x_ref) = 0:   (grad p_h, grad r) = (rho(a_n) g, grad r)   for all r,

and the momentum equation carries the reduced gravity phi (rho g - grad p_h) instead of
phi rho g. Where rho g is a gradient that P2 represents (a stratified fluid on a layered mesh:
piecewise quadratic p_h) the reduced gravity vanishes at every quadrature point and v = 0 is an
exact discrete solution; elsewhere only the part of rho(a_h) g that is not a gradient, which
really drives a flow, is left. The Laplacian is factorised once (MUMPS); each step costs one
right-hand side and two triangular solves.
"""

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import ufl
from petsc4py import PETSc

from fluid.petsc_objects import HoldsPETScObjects


class HydrostaticPressure(HoldsPETScObjects):
    """p_h in P2 (and its P1 interpolant) from the density of a given concentration field."""

    petsc_objects = ("_ksp", "_A", "_b")

    def __init__(self, mesh, mixture, concentration, gravity, reference_point):
        self.P2 = dolfinx.fem.functionspace(mesh, ("Lagrange", 2))
        self.p_h = dolfinx.fem.Function(self.P2, name="hydrostatic_pressure")
        r, s = ufl.TestFunction(self.P2), ufl.TrialFunction(self.P2)
        rho, _ = mixture(concentration)
        dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 2})
        self._a = dolfinx.fem.form(ufl.inner(ufl.grad(s), ufl.grad(r)) * dx)
        self._L = dolfinx.fem.form(ufl.inner(rho * gravity, ufl.grad(r)) * dx)
        scale = 1 + np.abs(reference_point).max()
        dofs = dolfinx.fem.locate_dofs_geometrical(
            self.P2, lambda x: np.linalg.norm(x - reference_point[:, None], axis=0) < 1e-10 * scale
        )
        self._bcs = [dolfinx.fem.dirichletbc(PETSc.ScalarType(0.0), dofs, self.P2)]
        self._A = dolfinx.fem.petsc.assemble_matrix(self._a, bcs=self._bcs)
        self._A.assemble()
        self._b = dolfinx.fem.petsc.create_vector(self.P2)
        self._ksp = PETSc.KSP().create(mesh.comm)
        self._ksp.setOperators(self._A)
        self._ksp.setType("preonly")
        pc = self._ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")
        self._ksp.setOptionsPrefix("fluid_hydrostatic_")
        self._ksp.setFromOptions()

    def update(self) -> None:
        """Recompute p_h from the current values of the concentration field."""
        b = self._b
        with b.localForm() as local:
            local.set(0.0)
        dolfinx.fem.petsc.assemble_vector(b, self._L)
        dolfinx.fem.petsc.apply_lifting(b, [self._a], bcs=[self._bcs])
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        dolfinx.fem.petsc.set_bc(b, self._bcs)
        self._ksp.solve(b, self.p_h.x.petsc_vec)
        self.p_h.x.scatter_forward()
