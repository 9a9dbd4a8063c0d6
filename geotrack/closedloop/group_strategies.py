"""Every single-target strategy after several targets: groups of UAVs, one strategy per group.

:class:`GroupedStrategy` is the closed loop's assignment layer over a strategy
of :data:`~geotrack.closedloop.strategies.REGISTRY`: at each replan it updates
the layout (:func:`~geotrack.closedloop.target_layout.next_layout`: which
targets share an orbit, how many UAVs each cluster gets, with hysteresis),
gives the UAVs their groups
(:func:`~geotrack.closedloop.target_layout.match_groups`) and asks each
group's own strategy object (made by
:func:`~geotrack.closedloop.strategies.make` for that group's UAV count) what
the group flies, from the :class:`~geotrack.closedloop.strategies.Situation`
of its cluster. Each target enters the layout with two points: its last
observed position and where its observed velocity takes it by the end of the
next segment (``age + t_opt`` seconds on). The group's situation:

- the cluster's estimate (:func:`cluster_estimate`): a target's own
  :class:`~geotrack.closedloop.observation.TargetEstimate`, or for targets
  sharing an orbit one estimate at the centre of the smallest circle
  enclosing their last observed positions (or the open ground nearest it:
  :func:`~geotrack.planner.targets.cluster_anchor`, as the fleet planner
  anchors a shared orbit), moving at their mean observed
  velocity, last seen when the stalest of them was (its region grows with
  that age);
- the group's UAVs' flight state (its UAVs in the group's order);
- what the group flew since the last replan (a new group: the centred orbit
  of its cluster, which is also what the strategy warm-starts from).

Each group flies its own layer (:mod:`~geotrack.closedloop.layers`: with
several groups, :data:`~geotrack.closedloop.layers.LAYER_SPACING_M` apart
below the mission altitude, assigned to move the fewest UAVs), and its
strategy is made for that layer's altitude, so it plans and checks clearance
where it flies. A group keeps its strategy object (and so the strategy's own
memory: an incumbent, a path being followed) while its cluster, UAV count and
layer are unchanged; a changed group gets a fresh one. The references (``oracle``,
``oracle-path``) get the true track of their cluster (:func:`cluster_track`:
a target's own, or the mean of its targets' positions).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop import strategies
from geotrack.closedloop.config import REFERENCES, SimConfig
from geotrack.closedloop.flight import FlightState
from geotrack.closedloop.layers import assign_layers, layer_config
from geotrack.closedloop.observation import TargetEstimate
from geotrack.closedloop.references import Reference
from geotrack.closedloop.strategies.base import Situation, Strategy
from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.closedloop.target_layout import LayoutRule, LayoutState, match_groups, next_layout
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.io.tracks import TargetTrack
from geotrack.orbit import Orbit
from geotrack.planner.layouts import Cluster
from geotrack.planner.targets import cluster_anchor

if TYPE_CHECKING:
    from geotrack.world import World

#: A group while flying: its targets, its UAVs (fleet numbers, in its reference's order),
#: what it flies.
Group = tuple[tuple[int, ...], tuple[int, ...], Reference]


def cluster_estimate(
    estimates: Sequence[TargetEstimate], members: Cluster, centre_xy: np.ndarray
) -> TargetEstimate:
    """One estimate for the targets of a cluster, at ``centre_xy`` (module docstring).

    >>> a = TargetEstimate(np.array([0.0, 2.0]), np.array([[0.0, 0.0], [20.0, 0.0]]))
    >>> b = TargetEstimate(np.array([1.0]), np.array([[20.0, 40.0]]))
    >>> e = cluster_estimate([a, b], frozenset({0, 1}), np.array([20.0, 20.0]))
    >>> e.last_xy.tolist(), e.last_t_s, e.velocity_mps.tolist()
    ([20.0, 20.0], 1.0, [5.0, 0.0])
    >>> cluster_estimate([a, b], frozenset({0}), np.zeros(2)) is a
    True
    """
    ordered = sorted(members)
    if len(ordered) == 1:
        return estimates[ordered[0]]
    own = [estimates[t] for t in ordered]
    centre = np.asarray(centre_xy, float)
    t = min(e.last_t_s for e in own)
    velocity = np.mean([e.velocity_mps for e in own], axis=0)
    return TargetEstimate(np.array([t - 1.0, t]), np.stack([centre - velocity, centre]))


def cluster_track(tracks: Sequence[TargetTrack], members: Cluster) -> TargetTrack:
    """The true track of a cluster: a target's own, or the mean of its targets' positions.

    >>> a = TargetTrack(np.array([0.0, 10.0]), np.array([[0.0, 0.0], [100.0, 0.0]]))
    >>> b = TargetTrack(np.array([0.0, 5.0]), np.array([[0.0, 20.0], [0.0, 70.0]]))
    >>> m = cluster_track([a, b], frozenset({0, 1}))
    >>> m.times_s.tolist(), m.position(5.0).tolist()
    ([0.0, 5.0, 10.0], [25.0, 35.0])
    """
    ordered = sorted(members)
    if len(ordered) == 1:
        return tracks[ordered[0]]
    times = np.unique(np.concatenate([tracks[t].times_s for t in ordered]))
    return TargetTrack(times, np.mean([tracks[t].position(times) for t in ordered], axis=0))


def sub_state(state: FlightState, uavs: Sequence[int]) -> FlightState:
    """The flight state of some UAVs of the fleet, in the order given."""
    idx = np.asarray(uavs, dtype=int)
    return FlightState(
        state.xyz[idx], state.heading_rad[idx], state.airspeed_mps[idx], state.distance_m[idx]
    )


class GroupedStrategy:
    """A single-target strategy flown by groups after several targets (module docstring).

    Parameters
    ----------
    name : str
        A strategy of :data:`~geotrack.closedloop.strategies.REGISTRY`.
    world : World
        The scene.
    plan_config : PlanConfig
        The fleet's parameters (``n_uavs`` the whole fleet; each group's strategy
        gets its own count).
    sim : SimConfig
        Loop parameters.
    tracks : sequence of TargetTrack or None
        The targets' true motions: only the references use them (required for them).
    rule : LayoutRule
        The assignment layer's thresholds.
    """

    def __init__(
        self,
        name: str,
        world: World,
        plan_config: PlanConfig,
        sim: SimConfig,
        tracks: Sequence[TargetTrack] | None,
        rule: LayoutRule | None = None,
    ) -> None:
        if name not in strategies.REGISTRY:
            raise InputError(
                f"unknown strategy {name!r}; choose from {', '.join(strategies.REGISTRY)}"
            )
        if name in REFERENCES and tracks is None:
            raise InputError(f"strategy {name!r} is an upper reference: it needs the true tracks")
        self.name, self.world, self.config, self.sim = name, world, plan_config, sim
        self.tracks = tracks
        self.rule = rule or LayoutRule()
        self.layout: LayoutState | None = None
        #: (cluster, count) -> (UAVs, layer, strategy object, what it flies, the last orbit flown)
        self.groups: dict[
            tuple[Cluster, int], tuple[tuple[int, ...], int, Strategy, Reference, Orbit]
        ] = {}
        #: The layer (:mod:`~geotrack.closedloop.layers`) each UAV of the fleet flies.
        self.uav_layers = [0] * int(plan_config.n_uavs)
        #: Replans of a group that its strategy refused (the group kept what it flew).
        self.failures = 0

    def _strategy(self, members: Cluster, cfg: PlanConfig) -> Strategy:
        truth = None if self.tracks is None else cluster_track(self.tracks, members)
        return strategies.make(self.name, self.world, cfg, self.sim, truth)

    def replan(
        self, t_s: float, estimates: Sequence[TargetEstimate], state: FlightState
    ) -> list[Group]:
        """The groups to fly from ``t_s`` (s) until the next replan.

        Parameters
        ----------
        t_s : float
            Now (s).
        estimates : sequence of TargetEstimate
            One per target.
        state : FlightState
            The whole fleet now.

        Returns
        -------
        list of (targets, uavs, reference)
            Every UAV in exactly one group.

        Raises
        ------
        InputError
            A new group's first replan refused at the start of the mission (later
            refusals keep what the group flew, or its centred orbit, and are counted).
        """
        ages = [e.age_s(t_s) for e in estimates]
        ahead = float(self.config.t_opt_s)
        xy = np.array(
            [
                [e.last_xy, e.last_xy + e.velocity_mps * (a + ahead)]
                for e, a in zip(estimates, ages, strict=True)
            ]
        )
        n = int(self.config.n_uavs)
        self.layout = next_layout(
            xy, ages, self.layout, n, float(self.config.radius_m), self.rule, t_s
        )
        keys = list(self.layout.layout.groups)
        situations = {}
        for members, count in keys:
            centre = (
                estimates[min(members)].last_xy
                if len(members) == 1
                else cluster_anchor(
                    self.world, [estimates[t].last_xy for t in sorted(members)], self.config
                )
            )
            situations[(members, count)] = cluster_estimate(estimates, members, centre)
        places = [
            centred_orbit(self.world, situations[key].last_xy, self.config.replace(n_uavs=key[1]))
            for key in keys
        ]
        kept = {key: g[0] for key, g in self.groups.items()}
        numbers = match_groups(self.layout.layout, kept, places, state.xyz[:, :2])
        layers = assign_layers(self.uav_layers, numbers)
        configs = {
            key: layer_config(self.config.replace(n_uavs=key[1]), layer)
            for key, layer in zip(keys, layers, strict=True)
        }
        seeds = {
            key: centred_orbit(self.world, situations[key].last_xy, configs[key]) for key in keys
        }
        groups, out = {}, []
        for key, uavs, layer in zip(keys, numbers, layers, strict=True):
            members = key[0]
            if key in self.groups and self.groups[key][1] == layer:
                _, _, chooser, reference, orbit = self.groups[key]
            else:
                chooser = self._strategy(members, configs[key])
                reference = orbit = seeds[key]
            now = Situation(t_s, situations[key], sub_state(state, uavs), orbit, reference)
            try:
                reference = chooser.replan(now)
            except InputError:
                if t_s == 0.0:
                    raise
                self.failures += 1
            if isinstance(reference, Orbit):
                orbit = reference
            groups[key] = (uavs, layer, chooser, reference, orbit)
            out.append((tuple(sorted(members)), uavs, reference))
            for u in uavs:
                self.uav_layers[u] = layer
        self.groups = groups
        return out
