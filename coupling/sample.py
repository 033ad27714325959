"""The fluid seen by the grains: P1 fields sampled at the grain centres.

Each rank evaluates the grains it holds (``GrainLocation.owned``) from the P1 dof values of its
owned cells (ghost values made current with ``scatter_forward`` first); the other rows stay exact
zeros, and a sum-allreduce gives every rank every grain's values exactly once (bitwise the same
on every rank; equal to the serial values up to round-off, since a grain on an inter-process
facet may be evaluated from the cell on the other side, where the P1 field takes the same value).

Weights are the barycentric coordinates of the grain in its cell, i.e. the P1 shape functions
N_j(x_p) of the cell's vertices; the values are indexed through each Function's own P1 cell
dofmap (never the geometry dofmap). The gradient of a P1 field is constant in a cell.
"""

from dataclasses import dataclass

import numba
import numpy as np
from mpi4py import MPI

from coupling.locate import GrainLocation, GrainLocator


@dataclass(frozen=True)
class FluidAtGrains:
    """Fluid fields at the grain centres (same on every rank; zeros for outside grains).

    Attributes:
        v: (n, gdim) superficial velocity v(x_p), m/s.
        u: (n, gdim) interstitial velocity: the P1 interpolant of the nodal v_n / phi_n, m/s
            (the velocity the lumped implicit drag of the fluid uses, see coupling.drag).
        grad_p: (n, gdim) pressure gradient (cell-constant for P1 p), Pa/m.
        a: (n,) concentration of fluid 1 (not clamped), 1.
        phi: (n,) porosity, 1.
        found: (n,) bool, False for the grains outside the domain (their rows are zeros).
    """

    v: np.ndarray
    u: np.ndarray
    grad_p: np.ndarray
    a: np.ndarray
    phi: np.ndarray
    found: np.ndarray


def p1_dofmap(function, name: str) -> tuple[np.ndarray, int]:
    """The P1 cell dofmap (ncells, tdim+1) and block size of ``function``, after checks;
    kept on the function space (a space's dofmap never changes; a coupled step asks for it
    about 15 times, 2-5 us each)."""
    V = function.function_space
    known = getattr(V, _DOFMAP_ATTRIBUTE, None)
    if known is not None:
        return known
    dofs = V.dofmap.list
    tdim = V.mesh.topology.dim
    if dofs.shape[1] != tdim + 1:
        raise ValueError(f"{name}: must be a P1 function ({dofs.shape[1]} dofs per cell)")
    result = (np.ascontiguousarray(dofs, dtype=np.int32), V.dofmap.bs)
    try:
        setattr(V, _DOFMAP_ATTRIBUTE, result)
    except AttributeError:  # a space that takes no attributes: look it up every time
        pass
    return result


_DOFMAP_ATTRIBUTE = "_sparge_p1_dofmap"


@numba.njit(cache=True)
def _sample_kernel(cells, weights, dofs, bs, values, out, column):
    """out[i, column + k] = sum_j N_j(x_i) values[bs * dofs[c, j] + k] for held grains."""
    for i in range(cells.shape[0]):
        c = cells[i]
        if c < 0:
            continue
        for k in range(bs):
            s = 0.0
            for j in range(dofs.shape[1]):
                s += weights[i, j] * values[bs * dofs[c, j] + k]
            out[i, column + k] = s


@numba.njit(cache=True)
def _sample_ratio_kernel(cells, weights, vdofs, bs, v, pdofs, phi, out, column):
    """out[i, column + k] = sum_j N_j(x_i) v_jk / phi_j (the interpolated nodal ratio)."""
    for i in range(cells.shape[0]):
        c = cells[i]
        if c < 0:
            continue
        for k in range(bs):
            s = 0.0
            for j in range(vdofs.shape[1]):
                s += weights[i, j] * v[bs * vdofs[c, j] + k] / phi[pdofs[c, j]]
            out[i, column + k] = s


@numba.njit(cache=True)
def _gradient_kernel(cells, inverse_map, dofs, values, out, column):
    """out[i, column:column+tdim] = grad of the P1 field in the cell of grain i."""
    tdim = inverse_map.shape[1]
    for i in range(cells.shape[0]):
        c = cells[i]
        if c < 0:
            continue
        p0 = values[dofs[c, 0]]
        for k in range(tdim):
            s = 0.0
            for j in range(tdim):
                # grad lambda_{j+1} = row j of the inverse map; grad lambda_0 = -sum of rows
                s += (values[dofs[c, j + 1]] - p0) * inverse_map[c, j, k]
            out[i, column + k] = s


@numba.njit(cache=True)
def _sample_fluid_kernel(
    cells, weights, inverse_map, vd, v, pd, p, ad, a, phid, phi, v_out, u_out, g_out, a_out, phi_out
):
    """One pass over the grains: v, the interpolated nodal v/phi, grad p, a and phi (zeros for
    the grains this rank does not hold). Sums are kept in scalars (tdim is 2 or 3)."""
    tdim = inverse_map.shape[1]
    for i in range(cells.shape[0]):
        c = cells[i]
        v0 = v1 = v2 = u0 = u1 = u2 = g0 = g1 = g2 = sa = sphi = 0.0
        if c >= 0:
            for j in range(tdim + 1):
                w = weights[i, j]
                phi_j = phi[phid[c, j]]
                sa += w * a[ad[c, j]]
                sphi += w * phi_j
                base = tdim * vd[c, j]
                v0 += w * v[base]
                v1 += w * v[base + 1]
                u0 += w * v[base] / phi_j
                u1 += w * v[base + 1] / phi_j
                if tdim == 3:
                    v2 += w * v[base + 2]
                    u2 += w * v[base + 2] / phi_j
            p0 = p[pd[c, 0]]
            for j in range(tdim):
                dp = p[pd[c, j + 1]] - p0  # grad lambda_{j+1} = row j of the inverse map
                g0 += dp * inverse_map[c, j, 0]
                g1 += dp * inverse_map[c, j, 1]
                if tdim == 3:
                    g2 += dp * inverse_map[c, j, 2]
        v_out[i, 0], v_out[i, 1] = v0, v1
        u_out[i, 0], u_out[i, 1] = u0, u1
        g_out[i, 0], g_out[i, 1] = g0, g1
        if tdim == 3:
            v_out[i, 2], u_out[i, 2], g_out[i, 2] = v2, u2, g2
        a_out[i] = sa
        phi_out[i] = sphi


def _combine(locator, block: np.ndarray) -> np.ndarray:
    """Every grain's values on every rank (replicated grains: each rank sampled the grains
    in its cells, zeros elsewhere); distributed grains keep their own."""
    if locator.replicated and locator.comm.size > 1:
        comm = locator.comm
        comm.Allreduce(MPI.IN_PLACE, block, op=MPI.SUM)
    return block


def sample_field(locator: GrainLocator, location: GrainLocation, function) -> np.ndarray:
    """One P1 Function (scalar or vector) at the grain centres: (n,) or (n, bs). Collective."""
    dofs, bs = p1_dofmap(function, "function")
    function.x.scatter_forward()
    out = np.zeros((location.num_grains, bs))
    _sample_kernel(location.cells, location.weights, dofs, bs, function.x.array, out, 0)
    out = _combine(locator, out)
    return out[:, 0] if bs == 1 else out


def sample_gradient(locator: GrainLocator, location: GrainLocation, function) -> np.ndarray:
    """The (cell-constant) gradient of a scalar P1 Function at the grain centres. Collective."""
    dofs, bs = p1_dofmap(function, "function")
    if bs != 1:
        raise ValueError(f"function: must be scalar (got block size {bs})")
    function.x.scatter_forward()
    out = np.zeros((location.num_grains, locator.tdim))
    _gradient_kernel(location.cells, locator.inverse_map, dofs, function.x.array, out, 0)
    return _combine(locator, out)


def sample_fluid(
    locator: GrainLocator, location: GrainLocation, *, v, p, a, phi, gradient=None
) -> FluidAtGrains:
    """Superficial and interstitial velocity, pressure gradient, concentration and porosity of
    the fluid at every grain centre (one sum-allreduce per field under MPI). Collective.

    Args: P1 Functions ``v`` (vector, m/s), ``p`` (Pa), ``a`` (1), ``phi`` (1) on the mesh of
    ``locator``; ``gradient``: a vector P1 Function whose values at the grains are taken as
    the pressure gradient instead of the cell gradient of ``p`` (as ``sample_field`` samples
    it: the same bits, in the same pass). Their ghost values are updated here
    (``scatter_forward``).
    """
    d = locator.tdim
    vd, vbs = p1_dofmap(v, "v")
    if vbs != d:
        raise ValueError(f"v: must be a vector P1 function of size {d} (got block size {vbs})")
    fields = {"p": p, "a": a, "phi": phi}
    maps = {}
    for name, f in fields.items():
        maps[name], bs = p1_dofmap(f, name)
        if bs != 1:
            raise ValueError(f"{name}: must be a scalar P1 function (got block size {bs})")
    if gradient is not None:
        gd, gbs = p1_dofmap(gradient, "gradient")
        if gbs != d:
            raise ValueError(f"gradient: must be a vector P1 function of size {d} (got {gbs})")
    for f in (v, p, a, phi) if gradient is None else (v, p, a, phi, gradient):
        f.x.scatter_forward()
    n = location.num_grains
    res = {"v": np.empty((n, d)), "u": np.empty((n, d)), "grad_p": np.empty((n, d))}
    res["a"], res["phi"] = np.empty(n), np.empty(n)
    _sample_fluid_kernel(
        location.cells, location.weights, locator.inverse_map, vd, v.x.array, maps["p"],
        p.x.array, maps["a"], a.x.array, maps["phi"], phi.x.array, *res.values(),
    )  # fmt: skip
    if gradient is not None:
        res["grad_p"][:] = 0.0
        _sample_kernel(location.cells, location.weights, gd, d, gradient.x.array, res["grad_p"], 0)
    for values in res.values():
        _combine(locator, values)
    found = np.ones(n, dtype=bool)
    found[location.outside] = False
    return FluidAtGrains(**res, found=found)


class CentreSampling:
    """The default sampling of ``CoupledSimulation`` (its ``sampling`` argument): the fluid at
    the grains' centres, u = v / phi interpolated in P1, a, phi, p and the nodal pressure
    gradient G (``sample_fluid``); phi = 1 in a one-way coupling, a = 1 with one phase.

    A sampling is a callable ``sampling(sim) -> FluidAtGrains`` at ``sim.location``.
    """

    def __call__(self, sim) -> FluidAtGrains:
        fluid, fields = sim.fluid, sim.drag_fields
        a = fluid.a if fluid.a is not None else fields.ones
        phi = fluid.phi if sim.config.two_way else fields.ones
        G = fields.pressure.update()  # grad p: G sampled in sample_fluid's pass
        return sample_fluid(
            sim.locator, sim.location, v=fluid.v, p=fluid.p, a=a, phi=phi, gradient=G
        )
