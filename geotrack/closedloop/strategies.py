"""The closed loop's replanning strategies beyond the planner's: registry and common input.

:func:`geotrack.closedloop.loop.run_strategy` replans every ``t_opt`` seconds.
The strategies ``centred``, ``paper`` and ``global`` are the planner's
(:mod:`geotrack.closedloop.loop`); the ones registered here are objects made once per
mission (:func:`make`) whose :meth:`Strategy.replan` receives a
:class:`Situation` — the time, the strategy's own :class:`TargetEstimate`, the
fleet's current flight state and the orbit it is flying — and returns the
orbit to fly until the next replan:

- ``visibility-volume`` (:mod:`geotrack.closedloop.visibility_volume`): the literature's
  occlusion-aware baseline for a Dubins tracker (Hague & Wolek 2025);
- ``horizon`` (:mod:`geotrack.closedloop.horizon`): receding-horizon choice among
  candidate orbits, scored by rolling the fleet's kinematics forward against
  the predicted target motion;
- ``oracle`` (:mod:`geotrack.closedloop.horizon`): the same candidates scored
  against the target's *true* future positions. Not a strategy a user can
  fly: an upper reference of what the candidates can achieve
  (:data:`geotrack.closedloop.config.REFERENCES`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from geotrack.errors import InputError

if TYPE_CHECKING:
    from geotrack.closedloop.config import SimConfig
    from geotrack.closedloop.flight import FlightState
    from geotrack.closedloop.observation import TargetEstimate
    from geotrack.closedloop.target import TargetTrack
    from geotrack.config import PlanConfig
    from geotrack.orbit import Orbit
    from geotrack.world import World

#: Strategies made here (the others are the planner's), in the order reports list them.
NAMES = ("visibility-volume", "horizon", "oracle")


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


def make(
    name: str,
    world: World,
    plan_config: PlanConfig,
    sim: SimConfig,
    track: TargetTrack,
) -> Strategy:
    """A fresh strategy object for one mission.

    Parameters
    ----------
    name : str
        One of :data:`NAMES`.
    world : World
        The scene.
    plan_config : PlanConfig
        Planner parameters (``t_opt_s`` is the replanning period, s).
    sim : SimConfig
        Loop parameters (aircraft, guidance, wind, dt).
    track : TargetTrack
        The target's true motion — given to the ``oracle`` only.

    Returns
    -------
    Strategy

    Raises
    ------
    InputError
        Unknown name.
    """
    if name == "visibility-volume":
        from geotrack.closedloop.visibility_volume import VisibilityVolume

        return VisibilityVolume(world, plan_config, sim)
    if name in ("horizon", "oracle"):
        from geotrack.closedloop.horizon import Horizon

        return Horizon(world, plan_config, sim, truth=track if name == "oracle" else None)
    raise InputError(f"unknown strategy {name!r}; choose from {', '.join(NAMES)}")
