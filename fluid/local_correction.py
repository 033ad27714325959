"""The local correction of a lagged LU (``SolverConfig.lagged_lu_local``): an exact solve of
the current Jacobian on the nodes whose rows changed most since the factorised one.

Where grains move fast (the bubbling bed's plug) the Jacobian drifts by a lot but in few rows:
the nodes that the porosity and the drag changed at. A lagged LU there needs 24 FGMRES
iterations when two steps old and 158-229 when three or four, with or without the ILU(0)
correction; solving exactly on the nodes whose rows changed by more than 30 %, and one layer of
their neighbours (8.5-23 % of the nodes), keeps it at 5-6 (bench/lagged_lu_staleness.py at
commit b91c80b).
"""

import numba
import numpy as np
from petsc4py import PETSc

from fluid.petsc_objects import HoldsPETScObjects


@numba.njit(cache=True)
def changed_nodes(row_ptr, columns, values, base, threshold, first_row, block, layers=1):
    """Per owned node (``block`` rows each), whether max over its rows of |J - J_0| exceeds
    ``threshold`` times max over its rows of |J| (2-norms of the rows; ``values`` and ``base``
    on the same CSR pattern), grown by ``layers`` layers: each adds the owned nodes of the
    columns of a marked node's rows (``columns`` global, rows from ``first_row``)."""
    rows = row_ptr.size - 1
    nodes = rows // block
    change = np.zeros(nodes)
    size = np.zeros(nodes)
    for i in range(rows):
        d = 0.0
        v = 0.0
        for k in range(row_ptr[i], row_ptr[i + 1]):
            x = values[k]
            y = x - base[k]
            d += y * y
            v += x * x
        node = i // block
        change[node] = max(change[node], d)
        size[node] = max(size[node], v)
    marked = change > threshold * threshold * size
    for _ in range(layers):
        grown = marked.copy()
        for i in range(rows):
            if marked[i // block]:
                for k in range(row_ptr[i], row_ptr[i + 1]):
                    local = columns[k] - first_row
                    if 0 <= local < rows:
                        grown[local // block] = True
        marked = grown
    return marked


class LocalSolve(HoldsPETScObjects):
    """y += P S^-1 P^T (x - J y): S the Jacobian ``operator`` on the owned nodes ``nodes``
    (global node numbers, block size ``block``), factorised by ``solver`` (a PETSc
    MatSolverType) under the options prefix ``fluid_local_``."""

    petsc_objects = ("_scatter", "ksp", "_sub", "rows", "_residual", "_part", "_update")

    def __init__(self, operator, nodes: np.ndarray, block: int, solver: str):
        comm = operator.getComm()
        self.operator = operator
        self.rows = PETSc.IS().createBlock(block, nodes.astype(PETSc.IntType), comm=comm)
        self._sub = sub = operator.createSubMatrix(self.rows, self.rows)
        self.ksp = PETSc.KSP().create(comm)
        self.ksp.setOptionsPrefix("fluid_local_")
        self.ksp.setType(PETSc.KSP.Type.PREONLY)
        self.ksp.getPC().setType(PETSc.PC.Type.LU)
        self.ksp.getPC().setFactorSolverType(solver)
        self.ksp.setOperators(sub)
        self.ksp.setFromOptions()
        self.ksp.setUp()
        self._residual = operator.createVecLeft()
        self._part, self._update = sub.createVecs()
        self._scatter = PETSc.Scatter().create(self._residual, self.rows, self._part, None)

    def correct(self, x, y) -> None:
        r = self._residual
        self.operator.mult(y, r)
        r.aypx(-1.0, x)  # r = x - J y
        forward, reverse = PETSc.ScatterMode.FORWARD, PETSc.ScatterMode.REVERSE
        self._scatter.scatter(r, self._part, addv=PETSc.InsertMode.INSERT, mode=forward)
        self.ksp.solve(self._part, self._update)
        self._scatter.scatter(self._update, y, addv=PETSc.InsertMode.ADD, mode=reverse)
