"""The capillary-pressure closure of the two fluids inside the bed (``fluid.bed_capillarity``).

The pores are far below the mesh: their menisci hold a pressure difference p_c between the
non-wetting and the wetting fluid that no cell sees. The closure gives it as a law of the wetting
saturation S_w (the wetting phase's share of the pore space: a, or 1 - a) scaled by Leverett's
sqrt(phi / k), k the Kozeny-Carman permeability d^2 phi^3 / (180 (1 - phi)^2):

    p_c(S_w, phi) = p_e(phi) s(S_w),    p_e(phi) = J sigma cos(theta) sqrt(180) (1 - phi) / (d phi)

J the Leverett function at entry (``leverett_j``), sigma the phase pair's surface tension,
theta the wetting phase's contact angle, d the grain diameter; s the law's shape:

    entry          s = 1                                  (a sharp entry pressure)
    brooks_corey   s = S_e^(-1/lambda)                    (Brooks and Corey 1964)
    van_genuchten  s = (S_e^(-1/m) - 1)^(1/n), m = 1 - 1/n (van Genuchten 1980; p_e is 1/alpha)

with S_e = (S_w - S_r) / (1 - S_r) kept in [``saturation_floor``, 1] (Brooks-Corey and van
Genuchten diverge as S_e -> 0; the floor caps p_c at s(floor) p_e).

The two fluids share one velocity, so p_c acts as a force: with the mean pore pressure p, the
fluids at rest satisfy grad p = -p_c grad S_w (the work of pushing the non-wetting fluid into the
pores), and the menisci pass the opposite to the solid. Per unit bulk volume the fluid takes
-phi p_c grad S_w = -(1 - phi) X grad S_w and the solid +(1 - phi) X grad S_w, with

    X(S_w) = phi p_c / (1 - phi) = J sigma cos(theta) sqrt(180) s(S_w) / d      (Pa)

independent of phi. X grad S_w is grad Psi(S_w), Psi the integral of X from 0 to S_w; the code
uses Psi_h, the P1 interpolant of Psi at the nodes' a of the previous step (``update``). So the
closure is a capillary part, -grad Psi_h, of the pore pressure's gradient that the grains feel
(coupling/fluid_sums.py), and its reaction enters the fluid like the grains' pressure force
(term ``momentum.capillary_pressure``, fluid/forms.py). Where there are no grains (phi = 1) the
fluid takes none of it.

A front across which S_w goes from 0 to 1 in a bed of porosity phi holds the jump
``front_pressure(phi) = p_e(phi) * integral_0^1 s(S_w) dS_w``: gas under a layer stays put while
its excess pressure is below that, and invades above it (tests/test_fluid_bed_capillarity.py).
The saturation is carried with the mixture (no relative flow of the phases), so a capillary
fringe does not rise by itself: the closure sets the pressure of a given saturation field.
"""

import math

import dolfinx
import numpy as np
import ufl

#: sqrt(180): Kozeny-Carman's sqrt(phi / k) = sqrt(180) (1 - phi) / (d phi)
KOZENY_ROOT = math.sqrt(180.0)


class BedCapillarity:
    """The closure of ``config`` (a ``fluid.config.BedCapillarity``) for surface tension
    ``sigma`` (N/m), the wetting phase's fraction being ``a`` (``wetting_first``) or 1 - a.

    With a P1 ``space``, ``potential`` is the P1 interpolant of Psi(S_w) = integral_0^S_w X,
    Pa, at the nodes' a (``update``): -grad Psi_h = -X grad S_w where S_w is linear, and a P1
    pressure balances (1 - phi) grad Psi_h exactly wherever phi is uniform, so a front at rest
    holds exactly the jump of Psi between its sides (a jump the nodes' values fix, however the
    front is smeared), and no residual drives a spurious PSPG flux through it.
    """

    def __init__(self, config, sigma: float, wetting_first: bool, space=None):
        self.config = config
        self.wetting_first = wetting_first
        c = config
        #: X at s = 1, Pa: J sigma cos(theta) sqrt(180) / d
        self.stress_scale = (
            c.leverett_j * float(sigma) * math.cos(math.radians(c.contact_angle)) * KOZENY_ROOT
            / c.grain_diameter
        )  # fmt: skip
        self._table = self._integral_table()
        self.potential = None
        if space is not None:
            self.potential = dolfinx.fem.Function(space, name="capillary_potential")

    # ------------------------------------------------------------------ the law
    def entry_pressure(self, phi):
        """p_e(phi), Pa (numbers or numpy arrays)."""
        return self.stress_scale * (1.0 - np.asarray(phi)) / np.asarray(phi)

    def _effective(self, wetting):
        c = self.config
        s_e = (wetting - c.residual_saturation) / (1.0 - c.residual_saturation)
        return np.clip(s_e, c.saturation_floor, 1.0)

    def shape(self, wetting):
        """s(S_w), dimensionless, for numpy arrays of S_w."""
        c = self.config
        s_e = self._effective(np.asarray(wetting, dtype=float))
        if c.law == "entry":
            return np.ones_like(s_e)
        if c.law == "brooks_corey":
            return s_e ** (-1.0 / c.pore_size_index)
        m = 1.0 - 1.0 / c.van_genuchten_n
        return (s_e ** (-1.0 / m) - 1.0) ** (1.0 / c.van_genuchten_n)

    def _integral_table(self):
        """(S_w, integral_0^S_w s) on a grid refined towards the law's kinks (the floor, the
        residual saturation) and S_w = 0: an 8-point Gauss rule per interval, exact to ~1e-10
        relative for these shapes."""
        c = self.config
        floor = c.residual_saturation + c.saturation_floor * (1.0 - c.residual_saturation)
        knots = {0.0, 1.0, c.residual_saturation, floor}
        knots = np.array(sorted(k for k in knots if 0.0 <= k <= 1.0))
        grids = [a + (b - a) * np.concatenate([[0.0], np.geomspace(1e-9, 1.0, 2000)])
                 for a, b in zip(knots[:-1], knots[1:], strict=True)]  # fmt: skip
        edges = np.unique(np.concatenate(grids))
        nodes, weights = np.polynomial.legendre.leggauss(8)
        mid, half = 0.5 * (edges[1:] + edges[:-1]), 0.5 * np.diff(edges)
        points = mid[:, None] + half[:, None] * nodes[None, :]
        intervals = (half[:, None] * weights[None, :] * self.shape(points)).sum(axis=1)
        return edges, np.concatenate([[0.0], np.cumsum(intervals)])

    def shape_integral(self, wetting):
        """integral_0^S_w s, dimensionless (numpy; S_w clipped to [0, 1])."""
        edges, integral = self._table
        return np.interp(np.clip(wetting, 0.0, 1.0), edges, integral)

    def front_pressure(self, phi) -> float:
        """The pressure jump across a front from S_w = 0 to 1 at porosity phi, Pa:
        p_e(phi) times the integral of s over [0, 1]."""
        return float(self.entry_pressure(phi)) * float(self._table[1][-1])

    def wetting(self, a):
        """S_w of concentrations a (numpy)."""
        return np.asarray(a) if self.wetting_first else 1.0 - np.asarray(a)

    # ------------------------------------------------------------------ on the mesh
    def update(self, a_nodal) -> None:
        """Psi_h at the nodes from their a (every local node, ghosts included)."""
        self.potential.x.array[:] = self.stress_scale * self.shape_integral(self.wetting(a_nodal))

    def solid_gradient(self):
        """The capillary part of the pore-pressure gradient the solid feels, -grad Psi_h
        (= -X grad S_w), Pa/m (UFL): the grains receive -V_p times it, the fluid (1 - phi)."""
        return -ufl.grad(self.potential)
