"""What every strategy of the closed loop shares: the :class:`Situation` it replans in and the
:class:`Strategy` protocol."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from geotrack.closedloop.flight import FlightState
    from geotrack.closedloop.observation import TargetEstimate
    from geotrack.orbit import Orbit


@dataclass(frozen=True)
class Situation:
    """What a strategy knows when it replans.

    Attributes
    ----------
    t_s : float
        Now (s since the start of the mission).
    estimate : TargetEstimate
        The strategy's own observations of the target.
    state : FlightState
        The fleet now.
    orbit : Orbit
        The orbit the fleet has been flying (the initial orbit at the start).
    """

    t_s: float
    estimate: TargetEstimate
    state: FlightState
    orbit: Orbit


class Strategy(Protocol):
    """A replanning strategy of the closed loop (one object per mission)."""

    def replan(self, now: Situation) -> Orbit:
        """The orbit to fly from ``now.t_s`` until the next replan."""
        ...
