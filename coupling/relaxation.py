"""The porosity update of a coupled step: phi^{n+1} = phi^n + omega (phi(x^n) - phi^n).

The fluid learns the grains' motion one step late, through the porosity change, while grains
with a stiff drag follow the fluid at once: for a dense bed lifted by a through-flow that is a
gain of -omega (1 - phi) / phi per step on the grains' velocity, a period-2 oscillation that
grows once it exceeds 1 in size (below phi = 0.5 at omega = 1). ``RelaxedPorosity`` caps omega
node by node at ``DENSE_RELAXATION_MARGIN`` phi / (1 - phi) (docs/model.md, section 5).

A porosity update is a strategy of ``CoupledSimulation`` (its ``porosity_update`` argument): a
callable ``update(field, location, grain_volume, phi)`` that overwrites the fluid's porosity
function ``phi`` with phi^{n+1}.
"""

import numba
import numpy as np

#: dense_relaxation's omega = this times phi / (1 - phi) (1 would be the stability limit)
DENSE_RELAXATION_MARGIN = 0.8


class RelaxedPorosity:
    """phi^{n+1} = phi^n + omega (phi(x^n) - phi^n) node by node.

    Args:
        relaxation: the largest omega, in (0, 1] (``CouplingConfig.porosity_relaxation``).
        dense: cap omega at ``margin`` phi^n / (1 - phi^n) (``CouplingConfig.dense_relaxation``).
        margin: that cap's factor, in (0, 1].
    """

    def __init__(self, relaxation: float = 1.0, dense: bool = True,
                 margin: float = DENSE_RELAXATION_MARGIN):  # fmt: skip
        if not 0.0 < relaxation <= 1.0:
            raise ValueError(f"relaxation: must be in (0, 1] (got {relaxation!r})")
        if not 0.0 < margin <= 1.0:
            raise ValueError(f"margin: must be in (0, 1] (got {margin!r})")
        self.relaxation, self.dense, self.margin = float(relaxation), bool(dense), float(margin)

    @classmethod
    def from_config(cls, config) -> "RelaxedPorosity":
        """The update a ``CouplingConfig`` asks for."""
        return cls(config.porosity_relaxation, config.dense_relaxation)

    def lag_gain(self, phi) -> np.ndarray:
        """m = omega (1 - phi) / phi, the gain of the porosity lag on a dense bed's velocity,
        with this update's omega at porosity ``phi`` (an array; 0 where phi >= 1)."""
        phi = np.ascontiguousarray(phi, dtype=np.float64)
        out = np.empty_like(phi)
        _lag_kernel(phi, self.relaxation, self.dense, self.margin, out)
        return out

    def __call__(self, field, location, grain_volume, phi) -> None:
        """Overwrite ``phi`` (the fluid's porosity, a dolfinx Function) with phi^{n+1}, from
        the grains at ``location`` (``coupling.porosity.PorosityField.update``)."""
        values = phi.x.array
        old = values.copy()
        field.update(location, grain_volume, phi)
        _relax_kernel(old, values, self.relaxation, self.dense, self.margin)


@numba.njit(cache=True)
def _omega(phi, relaxation, dense_relaxation, margin):
    """omega at porosity phi: ``relaxation``, capped at margin phi / (1 - phi) where phi < 1 if
    ``dense_relaxation``."""
    if dense_relaxation and phi < 1.0:
        return min(relaxation, margin * phi / (1.0 - phi))
    return relaxation


@numba.njit(cache=True)
def _relax_kernel(old, phi, relaxation, dense_relaxation, margin):
    """phi <- old + omega (phi - old), omega = ``_omega(old)``."""
    for n in range(old.shape[0]):
        omega = _omega(old[n], relaxation, dense_relaxation, margin)
        phi[n] = old[n] + omega * (phi[n] - old[n])


@numba.njit(cache=True)
def _lag_kernel(phi, relaxation, dense_relaxation, margin, out):
    """out = _omega(phi) (1 - phi) / phi where 0 < phi < 1, else 0."""
    for n in range(phi.shape[0]):
        f = phi[n]
        out[n] = 0.0
        if 0.0 < f < 1.0:
            out[n] = _omega(f, relaxation, dense_relaxation, margin) * (1.0 - f) / f
