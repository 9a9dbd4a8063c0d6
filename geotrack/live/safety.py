"""What ``geotrack track`` may command: safe circles only, and only vehicles it may take.

Every order is a circle the vehicle will fly (an orbit, or the loiter around a
guided point, where it stays if no newer order comes). :class:`SafetyCheck`
refuses a circle that leaves the map's coverage (obstacles unknown there),
leaves the DEM, crosses a no-fly zone or passes closer than the clearance to a
building or the terrain — the planner's own feasibility test
(:meth:`geotrack.planner.problem.OrbitProblem.feasible`, with its reasons).

:class:`ControlRule` decides which vehicles may be commanded. Without
``take_control``, a vehicle is commanded only from a mode that holds a position
under the autopilot's own control — ArduPlane GUIDED, LOITER or CIRCLE, PX4
LOITER (Hold) — never out of AUTO (a mission), RTL, a landing or a pilot's mode
(MANUAL, FBWA, ...). With ``take_control`` it is commanded from any mode. Either
way, once a vehicle flown by geotrack is switched out of the modes geotrack
puts it in to a mode not listed above (the pilot takes over), it is no longer
commanded until it is back in one of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from geotrack.config import PlanConfig
from geotrack.planner.checks import infeasibility_reasons
from geotrack.planner.problem import OrbitProblem

if TYPE_CHECKING:
    from geotrack.live.orders import Order
    from geotrack.live.vehicles import VehicleState
    from geotrack.world import World

#: Modes a vehicle may be commanded from without ``take_control``, by firmware.
HOLDING_MODES = {
    "ardupilot": frozenset({"GUIDED", "LOITER", "CIRCLE"}),
    "px4": frozenset({"LOITER"}),
}


class SafetyCheck:
    """Refuse circles outside the coverage, off the DEM, in a no-fly zone or below the clearance.

    Parameters
    ----------
    world : World
        The map (its coverage, DEM and obstacles).
    config : PlanConfig
        ``clearance_m`` (m) and ``no_fly`` (zones, World CRS).
    """

    def __init__(self, world: World, config: PlanConfig) -> None:
        self.world = world
        self.config = config
        self._problems: dict[float, OrbitProblem] = {}
        self._verdicts: dict[tuple, str | None] = {}

    def _problem(self, centre: np.ndarray, altitude_m: float) -> OrbitProblem:
        key = round(float(altitude_m), 2)
        if key not in self._problems:
            self._problems[key] = OrbitProblem(self.world, self.config, centre, key, 0)
        return self._problems[key]

    def refusal(self, order: Order) -> str | None:
        """Why the order's circle may not be flown (one phrase), or None when it may.

        Examples: ``"leaves the map's coverage (obstacles unknown there)"``,
        ``"crosses a no-fly zone"``, ``"passes 12.3 m from an obstacle (clearance 30 m)"``.
        """
        centre = np.asarray(order.centre_xy, float)
        key = (*np.round(centre, 3).tolist(), round(order.radius_m, 3), round(order.altitude_m, 3))
        if key not in self._verdicts:
            if len(self._verdicts) > 256:
                self._verdicts.clear()
            self._verdicts[key] = self._refusal(centre, order.radius_m, order.altitude_m)
        return self._verdicts[key]

    def _refusal(self, centre: np.ndarray, radius_m: float, altitude_m: float) -> str | None:
        prob = self._problem(centre, altitude_m)
        ring = prob.circle(centre, radius_m)[0]
        if not self.world.covered(ring[:, 0], ring[:, 1]).all():
            return "leaves the map's coverage (obstacles unknown there)"
        if prob.feasible(centre, radius_m)[0]:
            return None
        reasons = infeasibility_reasons(prob, centre, radius_m)
        return "; ".join(reasons) if reasons else "fails the clearance"


@dataclass
class Control:
    """Whether geotrack flies a vehicle now, and whether its pilot took it back."""

    taken: bool = False
    released: bool = False


@dataclass(frozen=True)
class ControlRule:
    """Which vehicles may be commanded (see the module docstring).

    Parameters
    ----------
    take_control : bool
        Command vehicles out of any mode (``--take-control``).
    """

    take_control: bool = False

    def holding(self, vehicle: VehicleState) -> bool:
        """The vehicle is in a mode it may be commanded from without ``take_control``."""
        return vehicle.mode in HOLDING_MODES.get(vehicle.firmware or "", frozenset())

    def observe(self, vehicle: VehicleState, control: Control) -> str | None:
        """Update ``control`` after a mode change; ``"released"`` when the pilot took over."""
        if control.taken and not self.holding(vehicle):
            control.taken, control.released = False, True
            return "released"
        if control.released and self.holding(vehicle):
            control.released = False
        return None

    def may_command(self, vehicle: VehicleState, control: Control) -> bool:
        """Whether the vehicle may be commanded now."""
        if vehicle.firmware is None or not vehicle.plane:
            return False
        if self.holding(vehicle):
            return True
        return self.take_control and not control.released
