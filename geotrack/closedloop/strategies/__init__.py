"""The closed loop's replanning strategies: one protocol, one registry.

:func:`geotrack.closedloop.loop.run_strategy` replans every ``t_opt`` seconds.
Every strategy is an object made once per
mission (:func:`make`) whose :meth:`~base.Strategy.replan` receives a
:class:`Situation` — the time, the strategy's own :class:`TargetEstimate`, the
fleet's current flight state and what it is flying — and returns the
reference to fly until the next replan (an orbit, or a flight path):

- ``centred``, ``paper``, ``global`` (:mod:`~geotrack.closedloop.strategies.planner_orbits`):
  the planner's orbits around the observed target;
- ``visibility-volume`` (:mod:`geotrack.closedloop.strategies.visibility_volume`): the literature's
  occlusion-aware baseline for a Dubins tracker (Hague & Wolek 2025);
- ``horizon`` (:mod:`geotrack.closedloop.strategies.horizon`): receding-horizon choice among
  candidate orbits, scored by rolling the fleet's kinematics forward against
  the predicted target motion;
- ``pursuit`` (:mod:`geotrack.closedloop.strategies.pursuit`): free-form paths, a receding
  horizon over the fixed-wing's motion primitives (beam search), scored against the predicted
  target motion, flown by path following;
- ``oracle`` (:mod:`geotrack.closedloop.strategies.horizon`): the same candidates scored
  against the target's *true* future positions. Not a strategy a user can
  fly: an upper reference of what the candidates can achieve
  (:data:`geotrack.closedloop.config.REFERENCES`);
- ``oracle-path`` (:mod:`geotrack.closedloop.strategies.oracle_path`): each UAV's best path over
  its state lattice knowing the target's whole true track, a dynamic programme (the UAVs one
  after the other, each for what the earlier ones miss). Also an upper reference, of what
  free-form paths can achieve.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from geotrack.closedloop.strategies.base import Situation, Strategy
from geotrack.closedloop.strategies.horizon import Horizon
from geotrack.closedloop.strategies.oracle_path import OraclePath
from geotrack.closedloop.strategies.planner_orbits import Centred, Planned
from geotrack.closedloop.strategies.pursuit import Pursuit
from geotrack.closedloop.strategies.visibility_volume import VisibilityVolume
from geotrack.errors import InputError

if TYPE_CHECKING:
    from geotrack.closedloop.config import SimConfig
    from geotrack.config import PlanConfig
    from geotrack.io.tracks import TargetTrack
    from geotrack.world import World

__all__ = ["FLYABLE", "REGISTRY", "UPPER_REFERENCES", "Situation", "Strategy", "make"]

#: A flyable strategy's factory: ``(world, plan_config, sim) -> Strategy``.
Factory = Callable[["World", "PlanConfig", "SimConfig"], Strategy]
#: An upper reference's factory (:data:`~geotrack.closedloop.config.REFERENCES`): it also
#: gets the target's true track, which only references may look at.
ReferenceFactory = Callable[["World", "PlanConfig", "SimConfig", "TargetTrack"], Strategy]

#: The flyable strategies by name, in the order of :data:`~geotrack.closedloop.config.STRATEGIES`.
FLYABLE: dict[str, Factory] = {
    "centred": lambda world, config, sim: Centred(world, config),
    "paper": lambda world, config, sim: Planned(world, "paper", config, sim),
    "global": lambda world, config, sim: Planned(world, "global", config, sim),
    "visibility-volume": lambda world, config, sim: VisibilityVolume(world, config, sim),
    "horizon": lambda world, config, sim: Horizon(world, config, sim),
    "pursuit": lambda world, config, sim: Pursuit(world, config, sim),
}
#: The upper references by name, in the same order.
UPPER_REFERENCES: dict[str, ReferenceFactory] = {
    "oracle": lambda world, config, sim, track: Horizon(world, config, sim, truth=track),
    "oracle-path": lambda world, config, sim, track: OraclePath(world, config, sim, track),
}
#: Every strategy by name, in the order of :data:`~geotrack.closedloop.config.STRATEGIES`.
REGISTRY: tuple[str, ...] = (*FLYABLE, *UPPER_REFERENCES)


def make(
    name: str,
    world: World,
    plan_config: PlanConfig,
    sim: SimConfig,
    track: TargetTrack | None,
) -> Strategy:
    """A fresh strategy object for one mission.

    Parameters
    ----------
    name : str
        One of :data:`REGISTRY`.
    world : World
        The scene.
    plan_config : PlanConfig
        Planner parameters (``t_opt_s`` is the replanning period, s).
    sim : SimConfig
        Loop parameters (aircraft, guidance, wind, dt).
    track : TargetTrack or None
        The target's true motion — given to the references only; None where it is
        not known (live).

    Returns
    -------
    Strategy

    Raises
    ------
    InputError
        Unknown name, or a reference without the true track.
    """
    if name in UPPER_REFERENCES:
        if track is None:
            raise InputError(f"strategy {name!r} is an upper reference: it needs the true track")
        return UPPER_REFERENCES[name](world, plan_config, sim, track)
    if name not in FLYABLE:
        raise InputError(f"unknown strategy {name!r}; choose from {', '.join(REGISTRY)}")
    return FLYABLE[name](world, plan_config, sim)
