"""The coupling's fields on the fluid's mesh: the implicit drag K, u_s, the Hele-Shaw walls' K,
the pressure gradient the grains take and the forms that measure what the fluid received.

Built once per mesh (``CoupledSimulation`` rebuilds them after a remesh); see
``coupling.exchange`` for the nodal drag fields and ``coupling.fluid_sums`` for the gradient
and the received forces.
"""

import dolfinx
import numba
import numpy as np

from coupling.deposit import deposit
from coupling.exchange import hele_shaw_coefficient, implicit_drag_fields
from coupling.fluid_sums import FluidReceived, PressureGradient


class DragFields:
    """The drag and exchange objects of one fluid on its mesh.

    Args:
        fluid: the ``fluid.FluidSolver``.
        nodal_volume: the P1 nodal volumes V_n of the porosity space (m^3; 2D m^2).
        hele_shaw_gap: the gap (m) of Hele-Shaw walls, or None.

    Attributes:
        ones: the constant 1 on the porosity space (a = 1 of one phase, phi = 1 one-way).
        K_grains, us_grains: the grains' implicit drag fields (``exchange.implicit_drag_fields``).
        pressure: the nodal gradient of p (``fluid_sums.PressureGradient``).
        received: the forces the fluid took in its equations (``fluid_sums.FluidReceived``).
    """

    def __init__(self, fluid, nodal_volume, hele_shaw_gap: float | None):
        Q, V = fluid.phi.function_space, fluid.v.function_space
        self.fluid, self.hele_shaw_gap = fluid, hele_shaw_gap
        self.ones = dolfinx.fem.Function(Q)
        self.ones.x.array[:] = 1.0
        self.K_grains = dolfinx.fem.Function(Q)
        self.us_grains = dolfinx.fem.Function(V)
        self._us_weight = dolfinx.fem.Function(V)  # implicit_drag_fields' scratch
        self._K_wall = dolfinx.fem.Function(Q) if hele_shaw_gap is not None else None
        # node n of the vector space V is node q_of_v[n] of the scalar space Q
        self.q_of_v = np.empty(
            V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts, np.int64
        )
        self.q_of_v[V.dofmap.list.ravel()] = Q.dofmap.list.ravel()
        self.pressure = PressureGradient(fluid, nodal_volume[self.q_of_v])
        self.received = FluidReceived(fluid, self.K_grains, self.us_grains)
        self._solid = self._responding = None  # ``responding``'s scratch, built on first use

    def implicit(self, location, coefficient, velocity, nodal_volume) -> None:
        """The grains' K and u_s from their coefficients c_p (kg/s) and velocities (m/s)."""
        implicit_drag_fields(
            location, coefficient, velocity, nodal_volume, self.K_grains, self.us_grains,
            work=self._us_weight,
        )  # fmt: skip

    def responding(self, location, share, volume) -> None:
        """The fluid's s_r (``fluid.responding_solid``) from the grains' responding shares R_p
        (``coupling.response``) and volumes V_p (m^3; 2D m^2): at node n, (1 - phi_n) times
        sum_p R_p V_p N_n(x_p) / sum_p V_p N_n(x_p), so that 0 <= s_r <= 1 - phi. Collective."""
        fluid = self.fluid
        if self._solid is None:
            Q = fluid.phi.function_space
            self._solid, self._responding = dolfinx.fem.Function(Q), dolfinx.fem.Function(Q)
        deposit(location, volume, self._solid)
        deposit(location, share * volume, self._responding)
        _responding_kernel(
            self._solid.x.array, self._responding.x.array, fluid.phi.x.array,
            fluid.responding_solid.x.array,
        )  # fmt: skip

    def apply(self, enabled: bool, drag_parameters) -> None:
        """The fluid's K and u_s: the grains' (if ``enabled``) plus the Hele-Shaw walls'."""
        fluid = self.fluid
        if not enabled:
            self.K_grains.x.array[:] = 0.0
            self.us_grains.x.array[:] = 0.0
        K_total = self.K_grains.x.array  # Q numbering
        if self._K_wall is not None:
            a = fluid.a if fluid.a is not None else self.ones
            hele_shaw_coefficient(drag_parameters, self.hele_shaw_gap, a, fluid.phi, self._K_wall)
            K_total = K_total + self._K_wall.x.array
        # fluid.drag = K_total; u_s = K_g u_s,g / (K_g + K_w), node by node in V's numbering
        _fluid_drag_kernel(
            self.K_grains.x.array, K_total, self.us_grains.x.array, self.q_of_v,
            fluid.drag.x.array, fluid.grain_velocity.x.array,
        )  # fmt: skip


@numba.njit(cache=True)
def _fluid_drag_kernel(K_grains, K_total, us_grains, q_of_v, drag, grain_velocity):
    """drag = K_total; grain_velocity = us_grains K_g / K_total (0 where K_total is not > 0)
    at the Q node q_of_v[v] of each V node v, as ``DragFields.apply``'s NumPy did."""
    for q in range(K_total.shape[0]):
        drag[q] = K_total[q]
    dim = us_grains.shape[0] // q_of_v.shape[0]
    for v in range(q_of_v.shape[0]):
        q = q_of_v[v]
        share = K_grains[q] / K_total[q] if K_total[q] > 0 else 0.0
        for d in range(dim):
            grain_velocity[dim * v + d] = us_grains[dim * v + d] * share


@numba.njit(cache=True)
def _responding_kernel(solid, responding, phi, out):
    """out = (1 - phi) responding / solid where solid > 0, else 0 (shares clipped to [0, 1])."""
    for n in range(out.shape[0]):
        share = responding[n] / solid[n] if solid[n] > 0 else 0.0
        out[n] = (1.0 - phi[n]) * min(max(share, 0.0), 1.0)
