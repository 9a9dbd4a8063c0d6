"""What every strategy of the closed loop shares: the :class:`Situation` it replans in and the
:class:`Strategy` protocol (a replan returns a :data:`~geotrack.closedloop.references.Reference`:
an orbit or a flight path)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from geotrack.closedloop.flight import FlightState
    from geotrack.closedloop.observation import TargetEstimate
    from geotrack.closedloop.references import Reference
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
        The last orbit the fleet flew (the initial orbit at the start).
    reference : Reference or None
        What the fleet has been flying since the last replan: that orbit or a
        :class:`~geotrack.closedloop.references.FlightPath`; ``None`` means ``orbit``.
    """

    t_s: float
    estimate: TargetEstimate
    state: FlightState
    orbit: Orbit
    reference: Reference | None = None


class Strategy(Protocol):
    """A replanning strategy of the closed loop (one object per mission)."""

    def replan(self, now: Situation) -> Reference:
        """What to fly from ``now.t_s`` until the next replan: an orbit or a flight path."""
        ...
