"""Diagnostics: measures of a running simulation, each with its own period and output, handed
to ``coupling.runner.run`` (``CoupledSimulation.run(run, diagnostics=[...])``).

- ``base``: the ``Diagnostic`` protocol, ``StateScalars`` (the simulation's own scalars),
  ``Series`` (named values collected at a period);
- ``contacts``: ``ContactConvergence``, one line per output interval on Gauss-Seidel steps that
  stopped at their cap;
- ``steps``: ``StepCounts``, Newton, linear and Gauss-Seidel iterations, fluid failures and the
  concentration's range;
- ``gas``: ``GasBalance``, ``InvadedRegion``, ``EmissionPoints`` (``EmissionPatches`` in
  3D) of a gas injected into a bed;
- ``grains``: ``GrainDisplacement``, displacements, fluidised and lifted grains;
- ``figures``: ``Figures``, PNG snapshots at given times drawn by a function of the demo's;
- ``interface``: ``InterfaceCurves``, curves read off the a = 0.5 interface of two fluids.
"""

from coupling.diagnostics.base import Diagnostic, Series, StateScalars
from coupling.diagnostics.contacts import ContactConvergence
from coupling.diagnostics.figures import Figures
from coupling.diagnostics.gas import (
    EmissionPatches,
    EmissionPoints,
    GasBalance,
    InvadedRegion,
    count_runs,
    label_patches,
    run_centres,
)
from coupling.diagnostics.grains import GrainDisplacement
from coupling.diagnostics.interface import InterfaceCurves
from coupling.diagnostics.steps import StepCounts

__all__ = [
    "ContactConvergence",
    "Diagnostic",
    "EmissionPatches",
    "EmissionPoints",
    "Figures",
    "GasBalance",
    "GrainDisplacement",
    "InterfaceCurves",
    "InvadedRegion",
    "Series",
    "StateScalars",
    "StepCounts",
    "count_runs",
    "label_patches",
    "run_centres",
]
