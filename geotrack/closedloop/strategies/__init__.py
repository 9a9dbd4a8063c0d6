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

__all__ = ["REGISTRY", "Situation", "Strategy", "make"]

#: A strategy's factory: ``(world, plan_config, sim, track) -> Strategy``; only references
#: (:data:`~geotrack.closedloop.config.REFERENCES`) may look at the true ``track``, which is
#: None where no future is known (the live loop).
Factory = Callable[["World", "PlanConfig", "SimConfig", "TargetTrack | None"], Strategy]

#: Every strategy by name, in the order of :data:`~geotrack.closedloop.config.STRATEGIES`.
REGISTRY: dict[str, Factory] = {
    "centred": lambda world, config, sim, track: Centred(world, config, sim),
    "paper": lambda world, config, sim, track: Planned(world, "paper", config, sim),
    "global": lambda world, config, sim, track: Planned(world, "global", config, sim),
    "visibility-volume": lambda world, config, sim, track: VisibilityVolume(world, config, sim),
    "horizon": lambda world, config, sim, track: Horizon(world, config, sim),
    "pursuit": lambda world, config, sim, track: Pursuit(world, config, sim),
    "oracle": lambda world, config, sim, track: Horizon(
        world, config, sim, truth=_truth("oracle", track)
    ),
    "oracle-path": lambda world, config, sim, track: OraclePath(
        world, config, sim, _truth("oracle-path", track)
    ),
}


def _truth(name: str, track: TargetTrack | None) -> TargetTrack:
    """The true track the upper reference ``name`` needs: the one refusal of a reference
    (:data:`~geotrack.closedloop.config.REFERENCES`) without it."""
    if track is None:
        raise InputError(f"strategy {name!r} is an upper reference: it needs the true track")
    return track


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
    if name not in REGISTRY:
        raise InputError(f"unknown strategy {name!r}; choose from {', '.join(REGISTRY)}")
    return REGISTRY[name](world, plan_config, sim, track)
