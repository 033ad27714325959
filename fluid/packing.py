"""Coefficient packing for the fluid's per-step forms, cheaper than dolfinx's generic one.

Before each assembly dolfinx packs every coefficient's cell values into one array per integral:
about 10 ms for the lid-driven cavity's Jacobian (24k triangles, 47 values per cell), a third
of its kernel time, and again for the residual and the cell-wise parameters. When no
coefficient's space needs dof transformations (Lagrange P1 and P2, DG0 on simplices), the packed
array is a gather of the coefficients' value arrays through an index built once: about 1 ms.

The layout is dolfinx's: per entity (cell, or the cell of an exterior facet) the coefficients in
the form's order, each as its cell dofs times its block size. dolfinx leaves at zero the
coefficients an integral does not use, where this packs their values; the kernels do not read
them, and the assembled tensors are the same bit for bit (tests/test_fluid_solvers.py).
"""

import dolfinx
import numba
import numpy as np


@numba.njit(cache=True)
def _gather(values, index, out):
    rows, columns = index.shape
    for i in range(rows):
        for j in range(columns):
            out[i, j] = values[index[i, j]]


class CoefficientPacker:
    """``pack()`` returns the packed coefficients of ``form`` (a ``dolfinx.fem.Form``) with
    the current values of its coefficients, for ``coeffs=`` of the assemblers; it falls back to
    ``dolfinx.fem.pack_coefficients`` for forms it cannot gather (``gathered`` is False)."""

    def __init__(self, form):
        self.form = form
        cpp = form._cpp_object
        self._coefficients = list(cpp.coefficients)
        reference = dolfinx.fem.pack_coefficients(form)
        cell, facet = dolfinx.fem.IntegralType.cell, dolfinx.fem.IntegralType.exterior_facet
        self.gathered = bool(self._coefficients) and all(
            key[0] in (cell, facet) for key in reference
        )
        self.gathered &= not any(
            c.function_space.element.needs_dof_transformations for c in self._coefficients
        )
        if not self.gathered:
            return
        sizes = [c.x.array.size for c in self._coefficients]
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self._values = np.empty(int(sum(sizes)), dtype=np.float64)
        self._index, self._out = {}, {}
        for key, packed in reference.items():
            entities = np.asarray(cpp.domains(key[0], key[1]))
            cells = entities if key[0] == cell else entities.reshape(-1, 2)[:, 0]
            columns = []
            for coefficient, start in zip(self._coefficients, starts, strict=True):
                dofmap = coefficient.function_space.dofmap
                bs = dofmap.bs
                dofs = dofmap.map()[cells].astype(np.int64)[:, :, None] * bs + np.arange(bs)
                columns.append((start + dofs).reshape(len(cells), dofs.shape[1] * bs))
            index = np.ascontiguousarray(np.concatenate(columns, axis=1))
            if index.shape != packed.shape:
                self.gathered = False
                return
            self._index[key] = index
            self._out[key] = np.empty(packed.shape, dtype=np.float64)

    def pack(self) -> dict:
        if not self.gathered:
            return dolfinx.fem.pack_coefficients(self.form)
        np.concatenate([c.x.array for c in self._coefficients], out=self._values)
        for key, index in self._index.items():
            _gather(self._values, index, self._out[key])
        return self._out
