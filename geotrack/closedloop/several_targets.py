"""The closed loop with several targets: one estimate per target, UAVs reassigned at each replan.

:func:`run_targets` flies ``N = plan_config.n_uavs`` UAVs after ``K`` target
tracks for ``sim.duration_s`` seconds. Every strategy starts from the same
fleet: every UAV on the centred orbit
(:func:`~geotrack.closedloop.strategies.planner_orbits.centred_orbit`) of the
targets' mean start (or at ``sim.start_xy``). Each target has its own
:class:`~geotrack.closedloop.observation.TargetEstimate`, updated at every
``dt`` sample where at least one UAV of the fleet sees it (any UAV, not only
its group's). Every ``t_opt`` seconds the strategy chooses the groups — which
UAVs watch which targets, on which orbit — and each group flies its orbit
(:func:`~geotrack.closedloop.flight.fly_reference`, the group's UAVs at its
phases) or its flight path until the next replan. Strategies
(:data:`TARGET_STRATEGIES`):

- ``"split"``, the baseline: the UAVs divided as evenly as possible among the
  targets (:func:`~geotrack.planner.fleet.split_layout`), each group on the
  orbit centred on its target's last observed position (with more targets
  than UAVs, on the centre of its targets' enclosing circle), the UAVs taking
  the places nearest them;
- ``"assign"``: :func:`~geotrack.planner.fleet.plan_fleet` at every replan
  (``plan_config.method``, ``objective``), each target's region the one the
  single-target strategies plan on (the reachable region grown by the time
  since it was last seen, motion-aware with ``sim.motion_aware``), the UAVs'
  positions given (they take the nearest places) and the previous groups'
  centres as warm starts. Targets that split stop sharing an orbit, targets
  that come together share one, a lost target's widening region draws UAVs:
  the assignment is chosen again each time. A replan refused
  (:class:`~geotrack.errors.InputError`, :class:`~geotrack.errors.InfeasibleError`)
  keeps the previous groups and is counted;
- every single-target strategy of :data:`~geotrack.closedloop.strategies.REGISTRY`
  (``centred``, ``paper``, ``global``, ``visibility-volume``, ``horizon``,
  ``pursuit``, the references ``oracle`` and ``oracle-path``) flown by groups:
  the assignment layer (:mod:`geotrack.closedloop.target_layout`: clusters
  of targets merged and split with hysteresis, UAV counts, lost targets)
  chooses the groups, and each group flies that strategy on its cluster
  (:class:`~geotrack.closedloop.group_strategies.GroupedStrategy`).

Metrics (:class:`TargetsRun`): per target, the fraction of time seen by at
least one UAV and its longest loss; for the fleet, the mean and the minimum
over the targets of that fraction and the fraction of time every target is
seen.

Separation: with several groups each flies its own layer,
:data:`~geotrack.closedloop.layers.LAYER_SPACING_M` apart below the mission
altitude (:func:`layered_groups` for ``split`` and ``assign``, whose orbits
are planned at the mission altitude and lowered; ``assign``'s lowered orbits
must pass the planner's feasibility check, or the replan is refused).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop.config import SimConfig, check_targets_shape
from geotrack.closedloop.flight import FlightState, fly_reference
from geotrack.closedloop.group_strategies import Group, GroupedStrategy
from geotrack.closedloop.layers import assign_layers, lowered
from geotrack.closedloop.loop import (
    FOLIAGE_STREAM,
    check_mission_memory,
    initial_state,
    mission_steps,
    replan_steps,
)
from geotrack.closedloop.loop import target_xyz as track_xyz
from geotrack.closedloop.metrics import loss_durations
from geotrack.closedloop.observation import TargetEstimate, motion_samples
from geotrack.closedloop.spacing import closest_approach, pair_distances, time_below
from geotrack.closedloop.strategies import REGISTRY
from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.closedloop.target_layout import LayoutRule
from geotrack.config import PlanConfig
from geotrack.errors import InfeasibleError, InputError
from geotrack.io.tracks import TargetTrack
from geotrack.los.samples import sample_target
from geotrack.los.sensing import seen
from geotrack.orbit import Orbit, altitude_amsl
from geotrack.planner.fleet import match_uavs, plan_fleet, split_layout
from geotrack.planner.fleet_result import Objective
from geotrack.planner.problem import OrbitCache, OrbitProblem
from geotrack.planner.targets import Target, enclosing_circle
from geotrack.world.open_ground import check_on_map

if TYPE_CHECKING:
    from geotrack.world import World

#: The closed loop's strategies for several targets: the baseline first, the fleet planner,
#: then every single-target strategy flown by groups
#: (:class:`~geotrack.closedloop.group_strategies.GroupedStrategy`).
TARGET_STRATEGIES: tuple[str, ...] = ("split", "assign", *REGISTRY)


@dataclass(frozen=True)
class TargetsRun:
    """One strategy's mission after several targets.

    Attributes
    ----------
    strategy : str
        One of :data:`TARGET_STRATEGIES`.
    times_s : ndarray (m,)
        Sample times (s), every ``dt`` from 0.
    target_xyz : ndarray (m, K, 3)
        True target positions (m).
    uav_xyz : ndarray (m, N, 3)
        UAV positions (m).
    seen : ndarray (m, N, K) of bool
        Whether UAV ``u`` sees target ``t`` at each sample.
    groups : tuple
        At each replan, the groups flown: ``(targets, uavs)`` pairs (UAV numbers sorted).
    plan_time_s : ndarray (n_replans,)
        Wall time of each replan (s).
    replan_failures : int
        Replans refused (the previous groups kept).
    dt_s : float
        Sample step (s).
    """

    strategy: str
    times_s: np.ndarray
    target_xyz: np.ndarray
    uav_xyz: np.ndarray
    seen: np.ndarray
    groups: tuple[tuple[tuple[tuple[int, ...], tuple[int, ...]], ...], ...]
    plan_time_s: np.ndarray
    replan_failures: int
    dt_s: float

    @property
    def seen_any(self) -> np.ndarray:
        """(m, K) bool: each target seen by at least one UAV."""
        return np.asarray(self.seen.any(axis=1))

    @property
    def fractions(self) -> np.ndarray:
        """(K,) fraction of the samples at which each target is seen."""
        return np.asarray(self.seen_any.mean(axis=0))

    @property
    def mean_fraction(self) -> float:
        """Mean over the targets of the fraction seen."""
        return float(self.fractions.mean())

    @property
    def min_fraction(self) -> float:
        """Smallest fraction seen over the targets."""
        return float(self.fractions.min())

    @property
    def all_seen_fraction(self) -> float:
        """Fraction of the samples at which every target is seen."""
        return float(self.seen_any.all(axis=1).mean())

    @property
    def longest_loss_s(self) -> np.ndarray:
        """(K,) longest time (s) each target went unseen (0: never lost)."""
        return np.array(
            [float(loss_durations(col, self.dt_s).max(initial=0.0)) for col in self.seen_any.T]
        )

    @property
    def closest_approach_m(self) -> float:
        """Smallest distance (m) between two UAVs over the mission (inf with one UAV), the
        tracks linear between samples (:func:`~geotrack.closedloop.spacing.closest_approach`).

        Groups are kept apart vertically (:mod:`~geotrack.closedloop.layers`), the UAVs of
        a group by their strategy (:mod:`~geotrack.closedloop.spacing`), so this says how
        close the fleet came in 3-D; :attr:`closest_horizontal_m` how close their tracks came.
        """
        return closest_approach(self.times_s, self.uav_xyz).distance_m

    @property
    def time_below_separation_s(self) -> float:
        """Time (s) two UAVs were closer than
        :data:`~geotrack.closedloop.spacing.MIN_SEPARATION_M` (:func:`.spacing.time_below`)."""
        return time_below(self.times_s, self.uav_xyz)

    @property
    def closest_horizontal_m(self) -> float:
        """Smallest horizontal distance (m) between two UAVs over the mission (inf with one
        UAV): below :attr:`closest_approach_m` only by the height between them."""
        if self.uav_xyz.shape[1] < 2:
            return float("inf")
        return float(pair_distances(self.uav_xyz[..., :2])[0].min())

    @property
    def observed_xy(self) -> np.ndarray:
        """(m, K, 2) each target's last observed position at each sample (m): where it was
        when last seen by any UAV (its start before the first sighting)."""
        m = len(self.times_s)
        last = np.where(self.seen_any, np.arange(m)[:, None], 0)
        last = np.maximum.accumulate(last, axis=0)
        return np.take_along_axis(self.target_xyz[:, :, :2], last[:, :, None], axis=0)

    @property
    def reassignments(self) -> int:
        """Replans whose groups (targets and UAVs) differ from the previous replan's."""
        return sum(a != b for a, b in zip(self.groups[:-1], self.groups[1:], strict=True))

    def summary(self) -> dict:
        """The run's figures as plain numbers (per target and for the fleet)."""
        return {
            "strategy": self.strategy,
            "fractions": self.fractions.tolist(),
            "mean": self.mean_fraction,
            "min": self.min_fraction,
            "all_seen": self.all_seen_fraction,
            "longest_loss_s": self.longest_loss_s.tolist(),
            "reassignments": self.reassignments,
            "closest_approach_m": self.closest_approach_m,
            "closest_horizontal_m": self.closest_horizontal_m,
            "time_below_separation_s": self.time_below_separation_s,
            "replan_failures": self.replan_failures,
            "plan_time_s": float(self.plan_time_s.mean()),
        }


def split_groups(
    world: World, estimates_xy: np.ndarray, config: PlanConfig, uav_xy: np.ndarray
) -> list[Group]:
    """The ``split`` baseline's groups around the estimates: centred orbits, nearest UAVs.

    Parameters
    ----------
    world : World
        The map (ground heights for ``altitude_ref == "agl"``).
    estimates_xy : ndarray (K, 2)
        Each target's last observed position (m).
    config : PlanConfig
        ``n_uavs``, radius, altitude, ``n_theta``.
    uav_xy : ndarray (N, 2)
        The UAVs' positions (m): they take the orbits' places nearest them.

    Returns
    -------
    list of (targets, uavs, orbit)
        One group per block of :func:`~geotrack.planner.fleet.split_layout`.
    """
    groups: list[tuple[int, ...]] = []
    orbits: list[Orbit] = []
    for cluster, n in split_layout(len(estimates_xy), int(config.n_uavs)).groups:
        members = tuple(sorted(cluster))
        centre = enclosing_circle([estimates_xy[t] for t in members])[0]
        altitude = altitude_amsl(world, centre, config.altitude_m, config.altitude_ref)
        orbits.append(Orbit.initial(centre, config.radius_m, altitude, n, config.n_theta))
        groups.append(members)
    numbers = match_uavs(orbits, uav_xy)
    return list(zip(groups, numbers, orbits, strict=True))


def assigned_groups(
    world: World,
    estimates: Sequence[TargetEstimate],
    config: PlanConfig,
    sim: SimConfig,
    t_s: float,
    uav_xy: np.ndarray,
    previous: Sequence[Group],
    cache: OrbitCache,
    objective: Objective,
) -> list[Group]:
    """The ``assign`` strategy's groups: :func:`~geotrack.planner.fleet.plan_fleet` on the
    targets' current regions.

    Each target's region is a single-target strategy's
    (:class:`~geotrack.closedloop.strategies.planner_orbits.Planned`): the
    reachable region over ``t_opt`` plus the time since it was last seen
    (``sim.max_lost_s`` caps it), drawn by ``config.target_model`` around the
    last observation, or motion-aware (:func:`~geotrack.closedloop.observation.motion_samples`)
    with ``sim.motion_aware``; each replan draws from ``(seed, step, target)``.
    """
    step = round(t_s / sim.dt_s)
    targets = []
    for t, est in enumerate(estimates):
        horizon = est.region_horizon_s(t_s, config.t_opt_s, sim.max_lost_s)
        cfg = config.replace(t_opt_s=horizon)
        rng = np.random.default_rng((config.seed, step, t))
        if sim.motion_aware:
            age = horizon - config.t_opt_s
            samples = motion_samples(world, est.last_xy, est.velocity_mps, age, cfg, rng)
        else:
            samples = sample_target(world, est.last_xy, cfg, rng)
        targets.append(Target(str(t), est.last_xy, samples=samples))
    warm = {frozenset(g[0]): g[2].centre_xy for g in previous if isinstance(g[2], Orbit)}
    fleet = plan_fleet(
        world, targets, config, objective=objective, uav_xy=uav_xy, warm_starts=warm, cache=cache
    )
    return [(g.targets, g.uavs, g.orbit) for g in fleet.groups]


def layered_groups(
    groups: Sequence[Group], uav_layers: list[int], clear: OrbitProblem | None = None
) -> list[Group]:
    """``split``'s and ``assign``'s groups, each on its layer (:mod:`~geotrack.closedloop.layers`).

    Parameters
    ----------
    groups : sequence of (targets, uavs, orbit)
        The groups planned at the mission altitude.
    uav_layers : list of int (N,)
        The layer each UAV flies now; updated in place to the new layers.
    clear : OrbitProblem, optional
        When given, every lowered orbit must pass its feasibility check (clearance,
        known ground, no-fly zones) at its layer's altitude.

    Raises
    ------
    InfeasibleError
        A lowered orbit fails ``clear`` (``uav_layers`` unchanged).
    """
    layers = assign_layers(uav_layers, [g[1] for g in groups])
    out: list[Group] = []
    for (targets, uavs, orbit), layer in zip(groups, layers, strict=True):
        assert isinstance(orbit, Orbit)  # split and assign fly orbits
        low = lowered(orbit, layer)
        if (
            clear is not None
            and layer
            and not clear.feasible(low.centre_xy, low.radius_m, low.altitude_m)[0]
        ):
            raise InfeasibleError(f"the orbit of targets {targets} is not clear at layer {layer}")
        out.append((targets, uavs, low))
    for (_, uavs, _), layer in zip(groups, layers, strict=True):
        for u in uavs:
            uav_layers[u] = layer
    return out


def fly_groups(
    state: FlightState, groups: Sequence[Group], duration_s: float, sim: SimConfig, t0_s: float
) -> tuple[FlightState, np.ndarray, np.ndarray]:
    """Fly each group's UAVs onto its orbit (or along its flight path) for ``duration_s`` s.

    Returns
    -------
    FlightState, ndarray (m,), ndarray (m, N, 3)
        The fleet after the flight, the log's times (s) and every UAV's positions (m).
    """
    xyz, psi = state.xyz.copy(), state.heading_rad.copy()
    v, dist = state.airspeed_mps.copy(), state.distance_m.copy()
    log_xyz, times = None, None
    for _, uavs, reference in groups:
        idx = np.array(uavs)
        sub = FlightState(xyz[idx], psi[idx], v[idx], dist[idx])
        after, log = fly_reference(
            sub, reference, duration_s, sim.aircraft, guidance=sim.guidance, wind_xy=sim.wind_xy,
            dt_s=sim.dt_s, substeps=sim.substeps, t0_s=t0_s,
        )  # fmt: skip
        if log_xyz is None:
            times = log.times_s
            log_xyz = np.empty((len(times), len(psi), 3))
        log_xyz[:, idx] = log.xyz
        xyz[idx], psi[idx] = after.xyz, after.heading_rad
        v[idx], dist[idx] = after.airspeed_mps, after.distance_m
    assert log_xyz is not None and times is not None  # every UAV is in a group
    return FlightState(xyz, psi, v, dist), times, log_xyz


def run_targets(
    world: World,
    tracks: Sequence[TargetTrack],
    strategy: str,
    plan_config: PlanConfig,
    sim: SimConfig,
    *,
    objective: Objective = "mean",
    rule: LayoutRule | None = None,
) -> TargetsRun:
    """Fly one strategy's closed loop after several targets.

    Parameters
    ----------
    world : World
        The scene.
    tracks : sequence of TargetTrack
        The ``K`` targets' true motions (m, s).
    strategy : str
        How each replan chooses the groups, one of :data:`TARGET_STRATEGIES`: ``split``,
        ``assign``, or a single-target strategy flown by groups (its references get the
        true tracks).
    plan_config : PlanConfig
        Planner parameters; ``n_uavs`` is the fleet, ``t_opt_s`` (s) the
        replanning period, ``method`` the assignment's group planner.
    sim : SimConfig
        Loop parameters.
    objective : {"mean", "min"}
        The assignment's objective (``assign``).
    rule : LayoutRule, optional
        The assignment layer's thresholds (the single-target strategies; default
        :class:`~geotrack.closedloop.target_layout.LayoutRule`).

    Returns
    -------
    TargetsRun

    Raises
    ------
    InputError
        No track, an unknown strategy, ``t_opt_s`` not a whole multiple of
        ``dt_s``, logs over the memory budget, a loiter shape, a track off the
        map, or the first replan refused.
    """
    if strategy not in TARGET_STRATEGIES:
        raise InputError(
            f"unknown strategy {strategy!r} for several targets; choose from "
            f"{', '.join(TARGET_STRATEGIES)}"
        )
    if not tracks:
        raise InputError("no target track to simulate")
    check_targets_shape(plan_config.shape)
    period, n = float(plan_config.t_opt_s), int(plan_config.n_uavs)
    per_seg, n_steps = replan_steps(plan_config, sim), mission_steps(sim)
    check_mission_memory(sim, n * len(tracks), 1)
    for k, track in enumerate(tracks):
        check_on_map(world, track, f"target track {k}", sim.dt_s * np.arange(n_steps + 1))
    estimates = [TargetEstimate.start(track.position(0.0)) for track in tracks]
    middle = np.mean([e.last_xy for e in estimates], axis=0)
    start = centred_orbit(world, middle, plan_config)
    state = initial_state(world, start, sim, middle, plan_config)
    cache = OrbitCache(world)
    grouped = (
        GroupedStrategy(strategy, world, plan_config, sim, tracks, rule)
        if strategy in REGISTRY
        else None
    )
    groups: list[Group] = []
    uav_layers = [0] * n
    clear = None  # assign's lowered orbits are checked as the planner checks its own
    if strategy == "assign":
        top = float(world.z_range[1])
        clear = OrbitProblem(world, plan_config, np.zeros(2), top, plan_config.seed, cache)
    failures, history, plan_times = 0, [], []
    times, uavs, tgts, logged = [], [], [], []
    for k in range(-(-n_steps // per_seg)):
        t_k = k * period
        t0 = time.perf_counter()
        try:
            if grouped is not None:
                groups = grouped.replan(t_k, estimates, state)
            elif strategy == "split":
                xy = np.array([e.last_xy for e in estimates])
                planned = split_groups(world, xy, plan_config, state.xyz[:, :2])
                groups = layered_groups(planned, uav_layers)
            else:
                planned = assigned_groups(
                    world, estimates, plan_config, sim, t_k, state.xyz[:, :2], groups, cache,
                    objective,
                )  # fmt: skip
                groups = layered_groups(planned, uav_layers, clear)
        except (InputError, InfeasibleError):
            if k == 0:
                raise
            failures += 1
        plan_times.append(time.perf_counter() - t0)
        history.append(tuple((g[0], tuple(sorted(g[1]))) for g in groups))
        start_xyz = state.xyz[None].copy() if k == 0 else None
        seg_s = min(per_seg, n_steps - k * per_seg) * sim.dt_s
        state, seg_t, seg_uav = fly_groups(state, groups, seg_s, sim, t_k)
        if start_xyz is not None:  # the first segment also logs t = 0
            seg_t, seg_uav = np.concatenate([[0.0], seg_t]), np.concatenate([start_xyz, seg_uav])
        seg_tgt = np.stack(
            [track_xyz(world, tr, seg_t, plan_config.target_height_m) for tr in tracks], axis=1
        )
        draws = np.random.default_rng((plan_config.seed, FOLIAGE_STREAM, k))
        seg_seen = seen(
            world, seg_uav[:, :, None, :], seg_tgt[:, None, :, :], plan_config.sensor, draws,
            plan_config.unknown,
        )  # fmt: skip
        hit = np.asarray(seg_seen.any(axis=1), dtype=bool)  # (m, K): seen by any UAV
        estimates = [
            e.observe(seg_t[hit[:, t]], seg_tgt[hit[:, t], t, :2]) for t, e in enumerate(estimates)
        ]
        times.append(seg_t)
        uavs.append(seg_uav)
        tgts.append(seg_tgt)
        logged.append(seg_seen)
    return TargetsRun(
        strategy=strategy,
        times_s=np.concatenate(times),
        target_xyz=np.concatenate(tgts),
        uav_xyz=np.concatenate(uavs),
        seen=np.concatenate(logged),
        groups=tuple(history),
        plan_time_s=np.asarray(plan_times),
        replan_failures=failures + (0 if grouped is None else grouped.failures),
        dt_s=float(sim.dt_s),
    )
