"""A uniform suspension in a closed box: its volume balance and its hindered settling velocity.

With this model's force split (drag on the interstitial slip, the grains' pressure-gradient
force from the suspension's own pressure, zero net volume flux in a closed box) a uniform
suspension settles at ``closed_forms.hindered_settling_velocity``: phi^2 v_t with ``stokes``,
about phi^(chi + 1) v_t with ``di_felice``. ``coupling.reference_scenes.suspension`` fills the box
with a lattice of grains and measures in a strip of the bulk.

The stabilised mass equation carries the PSPG flux (tau_p / rho) R_v besides v. Without the
grains' load in R_v (``stabilisation.load_in_residual = false``) that flux is of order
(dt / 2) (1 - phi) (rho_p - rho_f) g / rho: measured in the 2D box below at C = 0.2, the
mixture's strip-averaged volume flux is 1.66 times the grains' own and the suspension settles
48 % fast; with the load in R_v it is 0.9 % and 0.4 %. What remains grows with C (3 % of the
grains' flux at C = 0.3, 6 % at 0.4): R_v still lacks the viscous and stabilisation terms that
only the Galerkin rows have (with free-slip side walls the leak at C = 0.4 halves).
"""

import pytest

from coupling.closed_forms import hindered_settling_velocity
from coupling.reference_scenes import GLASS, WATER, suspension
from fluid import FluidConfig
from fluid.config import Stabilisation

# dim: (grain diameter m, box width m, height m, cell m, steps of 2e-3 s)
BOXES = {2: (1e-4, 0.01, 0.02, 2.5e-3, 50), 3: (2e-4, 4e-3, 8e-3, 1e-3, 40)}


def _suspension(dim, solid_fraction, law="di_felice", fluid=None):
    d, width, height, cell, steps = BOXES[dim]
    return suspension(
        dim, WATER, d, solid_fraction, width=width, height=height, cell=cell, dt=2e-3,
        steps=steps, law=law, fluid=fluid,
    )  # fmt: skip


@pytest.mark.mpi
def test_the_mixture_keeps_its_volume_in_a_settling_suspension():
    run = _suspension(2, 0.2)
    leak = run.mixture_flux / run.solid_flux
    print(f"mixture flux / grains' flux: {leak:+.4f} (PSPG {run.pspg_flux / run.solid_flux:+.4f})")
    assert abs(leak) < 0.01
    without = _suspension(
        2, 0.2, fluid=FluidConfig(stabilisation=Stabilisation(load_in_residual=False))
    )
    leak_without = without.mixture_flux / without.solid_flux
    print(f"without the load in R_v: {leak_without:+.4f}")
    assert leak_without > 1.0  # the leak this guards against: more than the grains' own flux


@pytest.mark.parametrize("law", ["di_felice", "stokes"])
@pytest.mark.parametrize("dim, solid_fraction", [(2, 0.05), (2, 0.3), (3, 0.05), (3, 0.3)])
def test_a_uniform_suspension_settles_at_the_model_closed_form(dim, solid_fraction, law):
    run = _suspension(dim, solid_fraction, law)
    d = BOXES[dim][0]
    porosity = 1 - run.solid_fraction
    expected = hindered_settling_velocity(
        law, dim, d, GLASS, WATER.density, WATER.viscosity, porosity
    )
    error = -run.grain_velocity / expected - 1
    print(f"{dim}D {law} C={run.solid_fraction:.3f}: v/v_h - 1 = {error:+.4f}")
    assert abs(error) < 0.03
