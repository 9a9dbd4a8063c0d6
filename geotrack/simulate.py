"""Closed-loop tracking of a moving target: replanning, flight, line of sight, metrics.

The fleet starts on the initial orbit (centred on the target's start, the
configured radius and altitude, UAVs equally spaced) at its phases, or at a
launch point (:attr:`SimConfig.start_xy`). Every ``t_opt`` seconds each
strategy replans from its :class:`~geotrack.estimate.TargetEstimate`: the
target's latest *observed* positions (the ``dt`` samples at which at least one
UAV saw it, :func:`geotrack.sight.seen`; the start is known). While the target
is lost the target region grows with the time since it was last seen (``r_tgt
= (t_opt + age) * v_tgt``; :attr:`SimConfig.max_lost_s` can cap the age).
Between replans the fleet flies onto and along the planned orbit
(:func:`geotrack.flight.fly`); the true line of sight from each UAV to the
target (at ``target_height_m`` above the ground) is evaluated on the World for
every ``dt`` sample of the segment in one batched call.

Strategies, all on the same target track:

- ``"centred"``: the orbit centred on the observed target, UAVs equally spaced
  (no optimisation — the paper's initial orbit);
- ``"paper"``: Kim & Kim's step 1 line search and step 2 phases;
- ``"global"``: the planner's global optimiser;
- ``"visibility-volume"``, ``"horizon"`` and the ``"oracle"`` reference:
  :mod:`geotrack.strategies`.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import shapely

from geotrack import strategies
from geotrack.atomic import atomic_path, write_json
from geotrack.config import PlanConfig
from geotrack.crs import crs_label
from geotrack.errors import InputError
from geotrack.estimate import TargetEstimate
from geotrack.flight import FixedWing, FlightState, Guidance, Orbit, fly
from geotrack.sampling import TargetSamples, sample_target
from geotrack.sight import seen
from geotrack.target import TargetTrack, check_on_map

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from geotrack.world import World

STRATEGIES = ("centred", "paper", "global", *strategies.NAMES)
METRICS_JSON = "metrics.json"
TRACKS_GEOJSON = "tracks.geojson"
COMPARISON_PNG = "comparison.png"
ANIMATION_GIF = "animation.gif"
COLOURS = {
    "centred": "0.45",
    "paper": "#2166ac",
    "global": "#d6604d",
    "visibility-volume": "#762a83",
    "horizon": "#1b7837",
    "oracle": "#e08214",
}
#: A sighting must last this long (s) to end a loss in the re-acquisition metrics.
REACQUIRE_HOLD_S = 2.0
#: Losses longer than this (s) are counted apart in the metrics.
LONG_LOSS_S = 30.0


@dataclass(frozen=True)
class SimConfig:
    """Parameters of the closed loop (the planner's are in :class:`PlanConfig`).

    Parameters
    ----------
    duration_s : float
        Simulated mission time (s), rounded up to a whole number of ``dt_s``.
    dt_s : float
        Line-of-sight and logging step (s); the replanning period
        ``PlanConfig.t_opt_s`` must be a whole multiple of it.
    substeps : int
        Flight-dynamics sub-steps per ``dt_s``.
    wind_xy : (float, float)
        Steady wind (m/s, east and north: where the air moves to).
    motion_aware : bool
        Plan on samples spread along the observed heading and speed instead of
        the paper's static disc (``paper`` and ``global`` only).
    max_lost_s : float or None
        Cap (s) on the growth of the target region while the target is lost;
        ``None``: it grows for as long as the target stays unseen.
    start_xy : (float, float) or None
        Launch point (m, World CRS): the UAVs start there at the orbit
        altitude, heading for the target; ``None``: on the initial orbit.
    aircraft : FixedWing
        UAV performance.
    guidance : Guidance
        Guidance gains.
    """

    duration_s: float = 300.0
    dt_s: float = 0.5
    substeps: int = 5
    wind_xy: tuple[float, float] = (0.0, 0.0)
    motion_aware: bool = False
    max_lost_s: float | None = None
    start_xy: tuple[float, float] | None = None
    aircraft: FixedWing = field(default_factory=FixedWing)
    guidance: Guidance = field(default_factory=Guidance)

    def to_dict(self) -> dict:
        """JSON-ready parameters."""
        return {
            "duration_s": float(self.duration_s),
            "dt_s": float(self.dt_s),
            "substeps": int(self.substeps),
            "wind_mps": [float(w) for w in self.wind_xy],
            "motion_aware": bool(self.motion_aware),
            "max_lost_s": None if self.max_lost_s is None else float(self.max_lost_s),
            "start_xy": None if self.start_xy is None else [float(v) for v in self.start_xy],
            "airspeed_mps": self.aircraft.airspeed_mps,
            "airspeed_range_mps": [self.aircraft.v_min, self.aircraft.v_max],
            "min_turn_radius_m": self.aircraft.min_turn_radius_m,
            "climb_rate_mps": self.aircraft.climb_rate_mps,
        }


@dataclass
class StrategyRun:
    """The logged mission of one strategy.

    Attributes
    ----------
    strategy : str
        One of :data:`STRATEGIES`.
    times_s : ndarray (m,)
        Sample times (s), from 0 every ``dt``.
    target_xyz : ndarray (m, 3)
        True target positions (m; z = ground + target height, AMSL).
    uav_xyz : ndarray (m, n, 3)
        UAV positions (m; z AMSL).
    seen : ndarray (m, n) of bool
        True where UAV ``i`` had a line of sight to the target.
    replan_times_s : ndarray (k,)
        Times of the replans (s).
    plan_time_s : ndarray (k,)
        Wall time of each replan (s).
    centres_xy : ndarray (k, 2)
        Orbit centre of each replan (m).
    observed_xy : ndarray (k, 2)
        Observed target position each replan started from (m).
    distance_m : ndarray (n,)
        Distance flown by each UAV (m).
    clearance_m : ndarray (n,)
        Smallest clearance of each UAV's logged positions over buildings and
        terrain (m, :meth:`World.clearance`; transitions between orbits included).
    replan_failures : int
        Replans the planner refused (the previous orbit was kept).
    """

    strategy: str
    times_s: np.ndarray
    target_xyz: np.ndarray
    uav_xyz: np.ndarray
    seen: np.ndarray
    replan_times_s: np.ndarray
    plan_time_s: np.ndarray
    centres_xy: np.ndarray
    observed_xy: np.ndarray
    distance_m: np.ndarray
    clearance_m: np.ndarray
    replan_failures: int = 0

    @property
    def seen_any(self) -> np.ndarray:
        """bool (m,): the target was seen by at least one UAV."""
        return self.seen.any(axis=1)

    def metrics(self, dt_s: float) -> dict:
        """Fractions seen, losses, distances and planning times (JSON-ready).

        Parameters
        ----------
        dt_s : float
            Time each sample stands for (s): a loss of ``j`` consecutive
            unseen samples lasts ``j * dt_s`` seconds.

        Returns
        -------
        dict
            ``fraction_seen`` (by at least one UAV, 0..1), ``longest_loss_s``,
            ``n_losses``, ``mean_loss_s`` (s), ``per_uav_fraction_seen``,
            ``n_losses_over_30s`` (losses longer than :data:`LONG_LOSS_S`),
            ``reacquire_mean_s`` and ``reacquire_worst_s`` (:func:`reacquire_times`;
            0 without a loss), ``distance_flown_m`` and ``min_clearance_m`` (m, per
            UAV), ``replan_time_s`` (mean wall time per replan, s),
            ``replan_time_p50_s``, ``replan_time_p95_s``, ``replan_time_max_s``,
            ``n_replans``, ``replan_failures``, ``mean_range_m`` (mean UAV-target
            distance, m).
        """
        losses = loss_durations(self.seen_any, dt_s)
        again = reacquire_times(self.seen_any, dt_s)
        return {
            "fraction_seen": float(self.seen_any.mean()),
            "longest_loss_s": float(losses.max()) if len(losses) else 0.0,
            "n_losses": len(losses),
            "mean_loss_s": float(losses.mean()) if len(losses) else 0.0,
            "n_losses_over_30s": int((losses > LONG_LOSS_S).sum()),
            "reacquire_mean_s": float(again.mean()) if len(again) else 0.0,
            "reacquire_worst_s": float(again.max()) if len(again) else 0.0,
            "per_uav_fraction_seen": [float(f) for f in self.seen.mean(axis=0)],
            "distance_flown_m": [float(d) for d in self.distance_m],
            "min_clearance_m": [float(c) for c in self.clearance_m],
            "replan_time_s": float(self.plan_time_s.mean()),
            "replan_time_p50_s": float(np.percentile(self.plan_time_s, 50)),
            "replan_time_p95_s": float(np.percentile(self.plan_time_s, 95)),
            "replan_time_max_s": float(self.plan_time_s.max()),
            "n_replans": len(self.plan_time_s),
            "replan_failures": int(self.replan_failures),
            "mean_range_m": float(
                np.linalg.norm(self.uav_xyz - self.target_xyz[:, None, :], axis=2).mean()
            ),
        }


@dataclass
class Simulation:
    """Every strategy's run on one target track.

    Attributes
    ----------
    track : TargetTrack
        The target's motion.
    runs : dict of str to StrategyRun
        One run per strategy, in the order simulated.
    plan_config : PlanConfig
        Planner parameters (``t_opt_s`` is the replanning period).
    sim_config : SimConfig
        Loop parameters.
    crs : str
        World CRS label.
    """

    track: TargetTrack
    runs: dict[str, StrategyRun]
    plan_config: PlanConfig
    sim_config: SimConfig
    crs: str

    def metrics(self) -> dict:
        """The ``metrics.json`` document: per-strategy metrics and the parameters."""
        return {
            "strategies": {
                name: run.metrics(self.sim_config.dt_s) for name, run in self.runs.items()
            },
            "target": {
                "duration_s": self.track.duration_s,
                "length_m": self.track.length_m,
                "max_speed_mps": self.track.max_speed_mps,
            },
            "crs": self.crs,
            "n_uavs": int(self.plan_config.n_uavs),
            "simulation": self.sim_config.to_dict(),
            "plan_config": self.plan_config.to_dict(),
        }


def loss_durations(seen_any: np.ndarray, dt_s: float) -> np.ndarray:
    """Durations (s) of the runs of consecutive unseen samples, in time order.

    Parameters
    ----------
    seen_any : ndarray (m,) of bool
        Target seen by at least one UAV, per sample.
    dt_s : float
        Time each sample stands for (s).

    Returns
    -------
    ndarray (n_losses,)
        Loss durations (s).
    """
    edges = np.diff(np.concatenate([[0], (~np.asarray(seen_any, bool)).astype(np.int8), [0]]))
    return (np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)) * float(dt_s)


def reacquire_times(
    seen_any: np.ndarray, dt_s: float, hold_s: float = REACQUIRE_HOLD_S
) -> np.ndarray:
    """Time (s) to re-acquire the target after each loss, in time order.

    A loss ends when the target is seen again for at least ``hold_s`` seconds
    in a row: a glimpse through a gap between buildings does not re-acquire
    it (the glimpse counts in the loss). A sighting still going on at the end
    of the mission counts whatever its length; a loss that lasts to the end
    counts to the end. With ``hold_s <= dt_s`` these are the loss durations.

    Parameters
    ----------
    seen_any : ndarray (m,) of bool
        Target seen by at least one UAV, per sample.
    dt_s : float
        Time each sample stands for (s).
    hold_s : float
        Shortest sighting (s) that re-acquires the target.

    Returns
    -------
    ndarray (n,)
        From the first unseen sample of each loss to the first sample of the
        sighting that ends it (s).
    """
    seen = np.asarray(seen_any, bool).copy()
    edges = np.diff(np.concatenate([[0], seen.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    glimpse = ((ends - starts) * float(dt_s) < hold_s - 1e-9) & (ends < len(seen))
    for a, b in zip(starts[glimpse], ends[glimpse], strict=True):
        seen[a:b] = False
    return loss_durations(seen, dt_s)


def target_xyz(
    world: World, track: TargetTrack, times_s: np.ndarray, height_m: float
) -> np.ndarray:
    """Target positions ``height_m`` above the ground at the given times.

    Parameters
    ----------
    world : World
        Gives the ground height (m AMSL; 0 without a DEM).
    track : TargetTrack
        Target motion (m, s).
    times_s : ndarray (m,)
        Times (s).
    height_m : float
        Height of the target above the ground (m).

    Returns
    -------
    ndarray (m, 3)
        Positions (m, World CRS; z AMSL).
    """
    xy = track.position(times_s)
    return np.column_stack([xy, world.ground_z(xy[:, 0], xy[:, 1]) + height_m])


def line_of_sight(
    world: World, uav_xyz: np.ndarray, tgt_xyz: np.ndarray, max_range_m: float | None = None
) -> np.ndarray:
    """Which UAVs see the target at each sample (:func:`geotrack.sight.seen`, one Embree call).

    Parameters
    ----------
    world : World
        The scene.
    uav_xyz : ndarray (m, n, 3)
        UAV positions (m).
    tgt_xyz : ndarray (m, 3)
        Target positions (m).
    max_range_m : float or None
        Sensor range (m): a longer line of sight counts as blocked.

    Returns
    -------
    ndarray (m, n) of bool
        True where the segment UAV -> target is clear (and within range).
    """
    return seen(world, uav_xyz, tgt_xyz[:, None, :], max_range_m)


def centred_orbit(world: World, target_xy: np.ndarray, config: PlanConfig) -> Orbit:
    """The unoptimised orbit: centred on the target, ``n_uavs`` equally spaced.

    Parameters
    ----------
    world : World
        Gives the ground height at the target (for ``altitude_ref == "agl"``).
    target_xy : array (2,)
        Observed target position (m, World CRS).
    config : PlanConfig
        ``radius_m`` (m), ``n_uavs``, ``altitude_m`` (m) and ``altitude_ref``.

    Returns
    -------
    Orbit
        Centre ``target_xy``, radius ``config.radius_m`` (m), altitude
        ``config.altitude_m`` AMSL or above the ground at the target (m),
        phases ``2 pi i / n_uavs`` (rad).
    """
    t = np.asarray(target_xy, float)
    base = float(world.ground_z(t[0], t[1])) if config.altitude_ref == "agl" else 0.0
    n = int(config.n_uavs)
    return Orbit(t, float(config.radius_m), config.altitude_m + base, 2 * np.pi * np.arange(n) / n)


def run_strategy(
    world: World,
    track: TargetTrack,
    strategy: str,
    plan_config: PlanConfig,
    sim: SimConfig,
    *,
    progress: Callable[[float], object] | None = None,
) -> StrategyRun:
    """Fly one strategy's closed loop over ``sim.duration_s`` seconds of ``track``.

    Parameters
    ----------
    world : World
        The scene.
    track : TargetTrack
        True target motion (m, s).
    strategy : str
        How each replan chooses the orbit, one of :data:`STRATEGIES`.
    plan_config : PlanConfig
        Planner parameters; ``t_opt_s`` (s) is the replanning period.
    sim : SimConfig
        Loop parameters.
    progress : callable, optional
        Called with the simulated seconds of each finished segment.

    Returns
    -------
    StrategyRun

    Raises
    ------
    InputError
        Unknown strategy, ``t_opt_s`` not a whole multiple of ``sim.dt_s``, or
        the first plan is impossible (later refusals keep the previous orbit
        and are counted).
    """
    if strategy not in STRATEGIES:
        raise InputError(f"unknown strategy {strategy!r}; choose from {', '.join(STRATEGIES)}")
    period = float(plan_config.t_opt_s)
    per_seg = round(period / sim.dt_s)  # dt steps between replans
    if per_seg < 1 or abs(per_seg * sim.dt_s - period) > 1e-9 * period:
        raise InputError(
            f"the replanning period t_opt = {period:g} s must be a whole multiple of "
            f"dt = {sim.dt_s:g} s"
        )
    n_steps = _n_steps(sim)
    n_seg = -(-n_steps // per_seg)
    estimate = TargetEstimate.start(track.position(0.0))
    orbit = centred_orbit(world, estimate.last_xy, plan_config)
    state = initial_state(orbit, sim, estimate.last_xy)
    custom = (
        strategies.make(strategy, world, plan_config, sim, track)
        if strategy in strategies.NAMES
        else None
    )
    failures = 0
    times, uavs, tgts, seen, rt, pt, cs, obs = [], [], [], [], [], [], [], []
    for k in range(n_seg):
        t_k = k * period
        t0 = time.perf_counter()
        try:
            if custom is not None:
                orbit = custom.replan(strategies.Situation(t_k, estimate, state, orbit))
            else:
                orbit = _replan(world, strategy, estimate, t_k, orbit, plan_config, sim)
        except InputError:
            if k == 0:
                raise
            failures += 1
        pt.append(time.perf_counter() - t0)
        rt.append(t_k)
        cs.append(orbit.centre_xy)
        obs.append(estimate.last_xy)
        start_xyz = state.xyz[None].copy() if k == 0 else None
        seg_s = min(per_seg, n_steps - k * per_seg) * sim.dt_s
        state, log = fly(
            state,
            orbit,
            seg_s,
            sim.aircraft,
            guidance=sim.guidance,
            wind_xy=sim.wind_xy,
            dt_s=sim.dt_s,
            substeps=sim.substeps,
            t0_s=t_k,
        )
        seg_t, seg_uav = log.times_s, log.xyz
        if start_xyz is not None:  # the first segment also logs t = 0
            seg_t, seg_uav = np.concatenate([[0.0], seg_t]), np.concatenate([start_xyz, seg_uav])
        seg_tgt = target_xyz(world, track, seg_t, plan_config.target_height_m)
        seg_seen = line_of_sight(world, seg_uav, seg_tgt, plan_config.max_range_m)
        hit = seg_seen.any(axis=1)
        estimate = estimate.observe(seg_t[hit], seg_tgt[hit, :2])
        times.append(seg_t)
        uavs.append(seg_uav)
        tgts.append(seg_tgt)
        seen.append(seg_seen)
        if progress is not None:
            progress(seg_s)
    uav_xyz = np.concatenate(uavs)
    m, n, _ = uav_xyz.shape
    return StrategyRun(
        strategy=strategy,
        times_s=np.concatenate(times),
        target_xyz=np.concatenate(tgts),
        uav_xyz=uav_xyz,
        seen=np.concatenate(seen),
        replan_times_s=np.asarray(rt),
        plan_time_s=np.asarray(pt),
        centres_xy=np.asarray(cs),
        observed_xy=np.asarray(obs),
        distance_m=state.distance_m,
        clearance_m=world.clearance(uav_xyz.reshape(-1, 3)).reshape(m, n).min(axis=0),
        replan_failures=failures,
    )


def initial_state(orbit: Orbit, sim: SimConfig, target_xy: np.ndarray) -> FlightState:
    """Where the fleet starts: on ``orbit`` at its phases, or at the launch point.

    Parameters
    ----------
    orbit : Orbit
        The initial orbit (centred on the target's start).
    sim : SimConfig
        ``start_xy`` (m): launch point, or ``None`` to start on the orbit;
        ``aircraft`` gives the airspeed.
    target_xy : array (2,)
        The target's start (m): UAVs launched elsewhere head for it.

    Returns
    -------
    FlightState
        On the orbit (UAV 0 at angle 0, tangent, counter-clockwise), or every
        UAV at the launch point at the orbit altitude, heading for the target.
    """
    if sim.start_xy is None:
        return FlightState.on_orbit(orbit, sim.aircraft)
    n = len(orbit.phases_rad)
    start = np.asarray(sim.start_xy, float)
    to = np.asarray(target_xy, float) - start
    heading = float(np.arctan2(to[1], to[0])) if np.any(to) else 0.0
    xyz = np.tile([start[0], start[1], orbit.altitude_m], (n, 1))
    return FlightState(xyz, np.full(n, heading), np.full(n, sim.aircraft.airspeed_mps), np.zeros(n))


def _n_steps(sim: SimConfig) -> int:
    """Length of the mission in ``dt`` steps (the duration rounded up)."""
    return int(np.ceil(sim.duration_s / sim.dt_s - 1e-9))


def motion_samples(
    world: World,
    obs_xy: np.ndarray,
    velocity: np.ndarray,
    age_s: float,
    config: PlanConfig,
    rng: np.random.Generator,
) -> TargetSamples:
    """Motion-aware target samples: half ahead along the observed motion, half the usual region.

    ``config`` is the replan's (its ``t_opt_s`` already includes the time since
    the target was last seen). Half of ``config.n_ground`` samples are the
    region of ``config.target_model`` around the observation (everything
    reachable); the other half lie around the position predicted at
    mid-horizon, ``obs + v (age + t_opt / 2)`` (m), within ``r_tgt / 2`` — what
    a target keeping its observed velocity (at most ``v_tgt``) covers in
    ``t_opt``: the ``"gaussian"`` law, or with ``target_model == "roads"`` the
    road network within that network distance of the prediction (snapped onto
    the nearest road). Both halves come from
    :func:`geotrack.sampling.sample_target` (footprints and off-DEM points
    rejected); they are shuffled together, with equal weights.

    Parameters
    ----------
    world : World
        The scene (footprints, DEM).
    obs_xy : array (2,)
        Last observed target position (m, World CRS).
    velocity : array (2,)
        Observed target velocity (m/s).
    age_s : float
        Time since the observation (s).
    config : PlanConfig
        The replan's parameters (``n_ground``, ``t_opt_s`` in s,
        ``target_speed_mps`` in m/s, ``target_model``, ``roads``).
    rng : numpy.random.Generator
        Random source.

    Returns
    -------
    TargetSamples
        ``config.n_ground`` points (m, z AMSL) with weights ``1 / n_ground``.
    """
    n_ahead = config.n_ground // 2
    horizon = config.t_opt_s - age_s
    ahead_xy = np.asarray(obs_xy, float) + velocity * (age_s + horizon / 2)
    ahead_model = "roads" if config.target_model == "roads" else "gaussian"
    disc = sample_target(world, obs_xy, config.replace(n_ground=config.n_ground - n_ahead), rng)
    try:
        ahead = sample_target(
            world,
            ahead_xy,
            config.replace(n_ground=n_ahead, target_model=ahead_model, t_opt_s=horizon / 2),
            rng,
        ).xyz
    except InputError:  # the prediction ran into buildings or off the roads: the disc alone
        ahead = sample_target(world, obs_xy, config.replace(n_ground=n_ahead), rng).xyz
    xyz = rng.permutation(np.concatenate([disc.xyz, ahead]))
    return TargetSamples(xyz, np.full(len(xyz), 1.0 / len(xyz)), "motion")


def _replan(
    world: World,
    strategy: str,
    estimate: TargetEstimate,
    t_now: float,
    previous: Orbit,
    config: PlanConfig,
    sim: SimConfig,
) -> Orbit:
    """The orbit the planner's strategy ``strategy`` flies from ``t_now`` (s) on."""
    obs_xy, velocity = estimate.last_xy, estimate.velocity_mps
    if strategy == "centred":
        return centred_orbit(world, obs_xy, config)
    from geotrack.planner import plan

    horizon = estimate.region_horizon_s(t_now, config.t_opt_s, sim.max_lost_s)
    age = horizon - config.t_opt_s
    cfg = config.replace(method=strategy, t_opt_s=horizon)
    samples = None
    if sim.motion_aware:
        rng = np.random.default_rng((config.seed, round(t_now / sim.dt_s)))
        samples = motion_samples(world, obs_xy, velocity, age, cfg, rng)
    return Orbit.from_plan(plan(world, obs_xy, cfg, samples=samples, warm_start=previous.centre_xy))


def simulate(
    world: World,
    track: TargetTrack,
    plan_config: PlanConfig,
    sim: SimConfig,
    strategies: tuple[str, ...] = STRATEGIES,
    *,
    progress: Callable[[float], object] | None = None,
) -> Simulation:
    """Run every strategy's closed loop on the same target track.

    Parameters
    ----------
    world : World
        The scene.
    track : TargetTrack
        Target motion (m, s); it should last at least ``sim.duration_s``
        (the target stops at its end).
    plan_config : PlanConfig
        Planner parameters (``n_uavs``, ``t_opt_s`` = replanning period in s, ...).
    sim : SimConfig
        Loop parameters.
    strategies : tuple of str
        Strategies to run, from :data:`STRATEGIES`.
    progress : callable, optional
        Called with the simulated seconds of each finished segment.

    Returns
    -------
    Simulation

    Raises
    ------
    InputError
        No or unknown strategies, a turn radius larger than the orbit, or a
        track that leaves the map (bounds, DEM) during the mission.
    """
    if not strategies:
        raise InputError("no strategy to simulate")
    bad = [s for s in strategies if s not in STRATEGIES]
    if bad:
        raise InputError(f"unknown strategy {bad[0]!r}; choose from {', '.join(STRATEGIES)}")
    r_min = min(plan_config.radius_range_m or (plan_config.radius_m,))
    if sim.aircraft.min_turn_radius_m > r_min:
        raise InputError(
            f"the UAVs' minimum turn radius {sim.aircraft.min_turn_radius_m:g} m exceeds the "
            f"orbit radius {r_min:g} m: they could not fly the orbit"
        )
    # a target off the map has no ground height (NaN): its lines of sight would count as clear
    check_on_map(world, track, "target track", sim.dt_s * np.arange(_n_steps(sim) + 1))
    runs = {
        s: run_strategy(world, track, s, plan_config, sim, progress=progress) for s in strategies
    }
    return Simulation(track, runs, plan_config, sim, crs_label(world.crs))


def tracks_geojson(sim: Simulation, world: World) -> dict:
    """GeoJSON FeatureCollection (EPSG:4326) of every vehicle's track per strategy.

    Parameters
    ----------
    sim : Simulation
        The simulated missions.
    world : World
        Gives the lon/lat conversion.

    Returns
    -------
    dict
        One LineString per strategy and vehicle (``target``, ``uav0``, ...):
        lon/lat in degrees (8 decimals), z = altitude AMSL (m, 2 decimals),
        with properties ``strategy``, ``vehicle`` and ``times_s`` (one time in
        seconds per vertex).
    """
    feats = []
    for name, run in sim.runs.items():
        paths = {"target": run.target_xyz}
        paths.update({f"uav{i}": run.uav_xyz[:, i] for i in range(run.uav_xyz.shape[1])})
        times = [round(float(t), 3) for t in run.times_s]
        for vehicle, xyz in paths.items():
            lon, lat = world.to_lonlat(xyz[:, 0], xyz[:, 1])
            coords = np.column_stack([np.round(lon, 8), np.round(lat, 8), np.round(xyz[:, 2], 2)])
            feats.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "LineString", "coordinates": coords.tolist()},
                    "properties": {"strategy": name, "vehicle": vehicle, "times_s": times},
                }
            )
    return {"type": "FeatureCollection", "features": feats}


def draw_tracks(ax: Axes, sim: Simulation, world: World) -> np.ndarray:
    """Draw footprints, the target track and every strategy's UAV tracks on ``ax``.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Where to draw.
    sim : Simulation
        The simulated missions.
    world : World
        Gives the footprints.

    Returns
    -------
    ndarray (2,)
        The origin of the axes (m, World CRS): the target's start; the axes
        are metres east and north of it.
    """
    from matplotlib.collections import PathCollection

    from geotrack.plot import footprint_paths

    origin = sim.track.xy[0]
    runs = list(sim.runs.values())
    every = np.concatenate([r.uav_xyz[:, :, :2].reshape(-1, 2) for r in runs] + [sim.track.xy])
    lo, hi = every.min(axis=0) - 30.0, every.max(axis=0) + 30.0
    hits = world.buildings.sindex.query(shapely.box(*lo, *hi), predicate="intersects")
    if len(hits):
        polys = np.asarray(world.buildings.geometry.values[np.sort(hits)])
        ax.add_collection(
            PathCollection(
                footprint_paths(polys, origin), facecolor="0.75", edgecolor="0.4", linewidth=0.3
            )
        )
    for r in runs:
        for i in range(r.uav_xyz.shape[1]):
            ax.plot(
                *(r.uav_xyz[:, i, :2] - origin).T,
                lw=0.5,
                alpha=0.7,
                color=COLOURS[r.strategy],
                label=r.strategy if i == 0 else None,
            )
    ax.plot(*(runs[0].target_xyz[:, :2] - origin).T, color="k", lw=1.2, label="target")
    ax.set_xlim(lo[0] - origin[0], hi[0] - origin[0])
    ax.set_ylim(lo[1] - origin[1], hi[1] - origin[1])
    ax.set_aspect("equal")
    ax.set_xlabel("east of the target's start (m)")
    ax.set_ylabel("north (m)")
    ax.legend(loc="upper right", fontsize=8)
    return origin


def plot_comparison(sim: Simulation, world: World) -> Figure:
    """Figure comparing the strategies: map of the tracks, visibility timeline, fractions.

    Left: :func:`draw_tracks`. Right, top: when the target was seen (by at
    least one UAV) over time, one row per strategy. Right, bottom: percentage
    of the time seen and the longest loss (s) per strategy.

    Parameters
    ----------
    sim : Simulation
        The simulated missions.
    world : World
        Gives the footprints.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 6), layout="constrained")
    left, right = fig.add_gridspec(1, 2, width_ratios=[1.1, 1])
    draw_tracks(fig.add_subplot(left), sim, world)
    ax_time, ax_bar = right.subgridspec(2, 1).subplots()
    runs = list(sim.runs.values())
    for j, r in enumerate(runs):
        for where, colour in ((r.seen_any, "#1a9850"), (~r.seen_any, "#d73027")):
            ax_time.fill_between(
                r.times_s, j - 0.4, j + 0.4, where=where, step="mid", color=colour, linewidth=0
            )
    ax_time.set_yticks(range(len(runs)), [r.strategy for r in runs])
    ax_time.set_xlabel("time (s)")
    ax_time.set_title("target in sight (green) / lost (red)", fontsize=9)
    m = sim.metrics()["strategies"]
    pct = [100 * m[s]["fraction_seen"] for s in m]
    ax_bar.bar(list(m), pct, color=[COLOURS[s] for s in m])
    for x, (s, p) in enumerate(zip(m, pct, strict=True)):
        label = f"{p:.1f} %\nlongest loss {m[s]['longest_loss_s']:.1f} s"
        ax_bar.text(x, p, label, ha="center", va="bottom", fontsize=8)
    ax_bar.set_ylim(0, 115)
    ax_bar.set_ylabel("time seen by >= 1 UAV (%)")
    return fig


def save_animation(
    sim: Simulation, world: World, path: str | os.PathLike, *, fps: int = 10, max_frames: int = 200
) -> Path:
    """Write an animated GIF (matplotlib PillowWriter) of the UAVs and the target.

    Parameters
    ----------
    sim : Simulation
        The simulated missions.
    world : World
        The map (footprints in the background).
    path : path-like
        GIF file, written atomically.
    fps : int
        Frames per second of the GIF.
    max_frames : int
        At most this many frames, evenly spaced over the mission.

    Returns
    -------
    Path
        ``path``.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 6), dpi=80, layout="constrained")
    ax = fig.subplots()
    origin = draw_tracks(ax, sim, world)
    runs = list(sim.runs.values())
    m = len(runs[0].times_s)
    frames = np.unique(np.linspace(0, m - 1, min(max_frames, m)).astype(int))
    dots = [ax.plot([], [], "o", ms=5, color=COLOURS[r.strategy])[0] for r in runs]
    (star,) = ax.plot([], [], "k*", ms=10)

    def draw(f: int) -> list:
        for dot, r in zip(dots, runs, strict=True):
            dot.set_data(*(r.uav_xyz[f, :, :2] - origin).T)
        star.set_data(*(runs[0].target_xyz[f : f + 1, :2] - origin).T)
        ax.set_title(f"t = {runs[0].times_s[f]:.0f} s", fontsize=9)
        return [*dots, star]

    with atomic_path(path) as tmp:
        FuncAnimation(fig, draw, frames=frames).save(tmp, writer=PillowWriter(fps=fps))
    return Path(path)


def write_outputs(
    sim: Simulation, world: World, out_dir: str | os.PathLike, *, animation: bool = False
) -> dict[str, Path]:
    """Write ``metrics.json``, ``tracks.geojson``, ``comparison.png`` (and the GIF).

    All or nothing: every file is written to a temporary name beside its
    target and the set is renamed into place only when all were written.

    Parameters
    ----------
    sim : Simulation
        The simulated missions.
    world : World
        Their map.
    out_dir : path-like
        Output folder (created when missing).
    animation : bool
        Also write ``animation.gif`` (:func:`save_animation`).

    Returns
    -------
    dict of str to Path
        ``{"metrics", "tracks", "plot"[, "animation"]}`` to the files written.
    """
    out = Path(out_dir)
    writers = {
        "metrics": (METRICS_JSON, lambda p: write_json(p, sim.metrics())),
        "tracks": (TRACKS_GEOJSON, lambda p: write_json(p, tracks_geojson(sim, world))),
        "plot": (COMPARISON_PNG, lambda p: plot_comparison(sim, world).savefig(p, dpi=120)),
    }
    if animation:
        writers["animation"] = (ANIMATION_GIF, lambda p: save_animation(sim, world, p))
    with contextlib.ExitStack() as stack:
        for name, write in writers.values():
            write(stack.enter_context(atomic_path(out / name)))
    return {key: out / name for key, (name, _) in writers.items()}
