"""The scene's ``coupling`` section: drag law, porosity and exchange options."""

from dataclasses import dataclass
from typing import Literal

import numpy as np

from coupling.drag import DRAG_LAWS, VOIDAGES_2D
from fluid.validation import check

#: how much of the grains' response the fluid takes (``CouplingConfig.pressure_response``)
PRESSURE_RESPONSES = ("needed", "full", "off")

DragLaw = Literal["di_felice", "schiller_naumann", "stokes", "ergun_wen_yu", "ergun"]


@dataclass(frozen=True)
class CouplingConfig:
    """The scene's ``coupling`` section.

    Attributes:
        drag_law: one of coupling.drag.DRAG_LAWS.
        porosity_floor: smallest porosity handed to the fluid, in [0.01, 1); the solid that
            would push a node below it goes to the neighbouring nodes
            (``porosity_redistribution``), clipped (logged, counted) only where they cannot
            take it.
        porosity_redistribution: move the solid that would push a node's porosity below the
            floor to its neighbours, keeping the solid volume
            (``coupling.porosity.PorosityParameters.redistribute``); False: clip it.
        hele_shaw_gap: gap h (m) of a Hele-Shaw cell: wall friction 12 mu v / h^2 on the fluid;
            None: no walls.
        implicit_drag: the grains' drag is implicit in the fluid (K (u - u_s) in its momentum
            equation); False: the fluid gets it as an explicit nodal load one step later (only
            stable while dt K / rho_f < 1).
        two_way: the fluid feels the grains (porosity, drag, load); False: one-way coupling,
            the fluid sees phi = 1 and no grain force (verification).
        drag_clamp_width: width w, in (0, 0.5], of the cubic clamp of the concentration a to
            [0, 1] in the drag's mixture density and viscosity (a kept on [w, 1 - w]); the
            fluid's own mixture laws use another clamp (``fluid.FluidConfig.clamp_width``).
        remove_outside: remove grains found in no cell (left through an open boundary); False:
            an error.
        exact_exchange: with an implicit drag, carry the difference between the drag the fluid
            took in its equations (with the grains' velocities of the step's start) and the drag
            the grains received (with their new velocities) into the next step's nodal load, so
            that momentum is exchanged exactly; False: drop that first-order difference (counted
            in ``MomentumLedger.lost``). In dense beds, where c_p is large and contacts change
            the grains' velocities abruptly, the carried load can feed an instability.
        porosity_relaxation: the largest omega in phi^{n+1} = phi^n + omega (phi(x^n) - phi^n),
            in (0, 1].
        dense_relaxation: cap omega node by node at ``coupling.relaxation.
            DENSE_RELAXATION_MARGIN`` phi / (1 - phi) (phi the fluid's current porosity there),
            the limit below which a dense bed lifted by a through-flow does not oscillate with
            period 2 (docs/model.md, section 5, "One coupled step"); dilute regions keep
            ``porosity_relaxation``.
        debt_delivery: the fraction theta of the debt delivered to the fluid each step, (0, 1].
        grain_response: the fluid's implicit drag coefficient includes the grains' response
            within the step (``coupling.response.GrainResponse``): stiff grains resist the fluid
            by their inertia instead of locking it to their velocity; False:
            ``coupling.response.LockedResponse``.
        pressure_response: with ``grain_response`` and ``fluid.grain_pressure_force =
            "implicit"``, the fluid's step also takes the share of the grains' weight and
            pressure-gradient force that the grains free to follow it hand back through their
            drag within the step (``coupling.response``). "full": all of it (a suspension locked
            to the fluid is carried by its pressure); "needed": as much as the step needs to
            damp its period-2 mode with margin (``coupling.response.needed_share``: none in
            dilute suspensions, about half in a dense bed of fine grains); "off": the fluid
            takes their drag alone, and a dense bed of grains whose h c_p / m_p is of order
            1-50 (fine grains, small steps) oscillates with period 2 and comes apart.
        drag_voidage_2d: the porosity a 2D run hands the drag law: "area" (the mesh porosity)
            or "hoomans" (its 3D-equivalent, for disks that stand for a quasi-2D bed many
            grains thick; coupling.drag's module text). No effect in 3D.
        undisturbed_velocity: the grains' drag takes the fluid velocity without each grain's
            own disturbance (``coupling.self_disturbance``): a grain falls at its drag law's
            terminal velocity in the box's frame, not relative to the fluid it drags along.
        self_disturbance_width: the width sigma of that disturbance over the cell size, > 0
            (None: ``coupling.self_disturbance.SELF_DISTURBANCE_WIDTH``, fitted on the solver).
        distributed_grains: each rank holds only the grains whose centre lies in its owned
            cells, with ghosts for the contacts (``grains.DistributedGrainSolver``); porosity,
            drag and the exchange are computed for its own grains (docs/parallel.md). False:
            every rank holds every grain. Not yet with plate friction, remeshing or
            checkpoints.
        balance_grains: with distributed grains on more than one rank, the mesh is cut by
            planes so that each rank holds its share of the cells and of the grains (a
            recursive coordinate bisection of the cells' centroids and the initial grains'
            centres, ``meshes.partition``). False: DOLFINx's graph partition, which balances
            the cells alone (a bed at the bottom of a tall cell then lies on one rank).
    """

    drag_law: DragLaw = "di_felice"
    porosity_floor: float = 0.05
    porosity_redistribution: bool = True
    hele_shaw_gap: float | None = None
    implicit_drag: bool = True
    two_way: bool = True
    drag_clamp_width: float = 0.01
    remove_outside: bool = True
    exact_exchange: bool = True
    porosity_relaxation: float = 1.0
    dense_relaxation: bool = True
    debt_delivery: float = 1.0
    grain_response: bool = True
    pressure_response: Literal["needed", "full", "off"] = "needed"
    drag_voidage_2d: Literal["area", "hoomans"] = "area"
    undisturbed_velocity: bool = False
    self_disturbance_width: float | None = None
    distributed_grains: bool = False
    balance_grains: bool = True

    def __post_init__(self):
        width = self.self_disturbance_width
        for name in ("porosity_redistribution", "implicit_drag", "two_way", "remove_outside",
                     "exact_exchange", "dense_relaxation", "grain_response",
                     "undisturbed_velocity", "distributed_grains", "balance_grains"):  # fmt: skip
            check(name, isinstance(getattr(self, name), bool), "true or false", getattr(self, name))
        check("drag_law", self.drag_law in DRAG_LAWS, f"one of {sorted(DRAG_LAWS)}", self.drag_law)
        check("pressure_response", self.pressure_response in PRESSURE_RESPONSES,
              f"one of {list(PRESSURE_RESPONSES)}", self.pressure_response)  # fmt: skip
        check("drag_voidage_2d", self.drag_voidage_2d in VOIDAGES_2D,
              f"one of {sorted(VOIDAGES_2D)}", self.drag_voidage_2d)  # fmt: skip
        check("porosity_floor", 0.01 <= self.porosity_floor < 1.0, "in [0.01, 1)",
              self.porosity_floor)  # fmt: skip
        gap = self.hele_shaw_gap
        check("hele_shaw_gap", gap is None or gap > 0, "> 0 m or None", gap)
        check("porosity_relaxation", 0.0 < self.porosity_relaxation <= 1.0, "in (0, 1]",
              self.porosity_relaxation)  # fmt: skip
        check("debt_delivery", 0.0 < self.debt_delivery <= 1.0, "in (0, 1]", self.debt_delivery)
        check("drag_clamp_width", 0.0 < self.drag_clamp_width <= 0.5, "in (0, 0.5]",
              self.drag_clamp_width)  # fmt: skip
        ok = width is None or (isinstance(width, int | float) and np.isfinite(width) and width > 0)
        check("self_disturbance_width", ok, "> 0 or None", width)
