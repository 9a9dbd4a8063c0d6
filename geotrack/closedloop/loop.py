"""Closed-loop tracking of a moving target: replanning, flight, line of sight, metrics.

The fleet starts on the initial orbit (centred on the target's start, the
configured radius and altitude, UAVs equally spaced) at its phases, turned where
needed so that no UAV comes closer than the clearance to an obstacle on it in the
first ``t_opt`` seconds (:func:`start_on_orbit`), or at a
launch point (:attr:`SimConfig.start_xy`). Every ``t_opt`` seconds each
strategy replans from its
:class:`~geotrack.closedloop.observation.TargetEstimate`: the target's latest
*observed* positions (the ``dt`` samples at which at least one UAV saw it,
:func:`geotrack.los.sensing.seen`; the start is known). While the
target is lost the target region grows with the time since it was last seen
(``r_tgt = (t_opt + age) * v_tgt``; :attr:`SimConfig.max_lost_s` can cap the
age). A strategy returns a :data:`~geotrack.closedloop.references.Reference`:
between replans the fleet flies onto and along the planned orbit
(:func:`geotrack.closedloop.flight.fly`, standoff guidance) or along the
planned flight path (:func:`geotrack.closedloop.flight.follow`, path
following); the true line of sight from each UAV
to the target (at ``target_height_m`` above the ground) is evaluated on the
World for every ``dt`` sample of the segment in one batched call.

Strategies, all on the same target track:

- ``"centred"``: the orbit centred on the observed target, UAVs equally spaced
  (no optimisation — the paper's initial orbit);
- ``"paper"``: Kim & Kim's step 1 line search and step 2 phases;
- ``"global"``: the planner's global optimiser;
- with a loiter shape (``PlanConfig.shape``) these three plan that shape at every replan and
  fly it by path following
  (:mod:`~geotrack.closedloop.strategies.planner_orbits`, docs/shapes.md);
- ``"visibility-volume"``, ``"horizon"``, ``"pursuit"`` and the ``"oracle"``
  and ``"oracle-path"`` references: :mod:`geotrack.closedloop.strategies`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop import strategies
from geotrack.closedloop.config import STRATEGIES, SimConfig
from geotrack.closedloop.flight import FlightState, fly_reference
from geotrack.closedloop.metrics import Simulation, StrategyRun, clearance_figures
from geotrack.closedloop.observation import TargetEstimate
from geotrack.closedloop.references import Reference
from geotrack.closedloop.strategies.base import Situation
from geotrack.closedloop.strategies.planner_orbits import centred_orbit, shape_config
from geotrack.config import PlanConfig
from geotrack.crs import crs_label
from geotrack.errors import InputError
from geotrack.io.tracks import TargetTrack
from geotrack.limits import check_memory, memory_budget
from geotrack.los.sensing import seen
from geotrack.orbit import Orbit
from geotrack.world.open_ground import check_on_map

if TYPE_CHECKING:
    from geotrack.closedloop.flight import FixedWing
    from geotrack.world import World

#: Key of the random stream of the foliage draws, ``default_rng((seed, FOLIAGE_STREAM, segment))``.
FOLIAGE_STREAM = 1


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
    per_seg = replan_steps(plan_config, sim)
    n_steps = mission_steps(sim)
    n_seg = -(-n_steps // per_seg)
    estimate = TargetEstimate.start(track.position(0.0))
    orbit = centred_orbit(world, estimate.last_xy, plan_config)
    state = initial_state(world, orbit, sim, estimate.last_xy, plan_config)
    chooser = strategies.make(strategy, world, plan_config, sim, track)
    reference: Reference = orbit
    failures = 0
    times, uavs, tgts, logged, rt, pt, refs, obs = [], [], [], [], [], [], [], []
    for k in range(n_seg):
        t_k = k * period
        t0 = time.perf_counter()
        try:
            reference = chooser.replan(Situation(t_k, estimate, state, orbit, reference))
        except InputError:
            if k == 0:
                raise
            failures += 1
        pt.append(time.perf_counter() - t0)
        rt.append(t_k)
        refs.append(reference)
        obs.append(estimate.last_xy)
        start_xyz = state.xyz[None].copy() if k == 0 else None
        seg_s = min(per_seg, n_steps - k * per_seg) * sim.dt_s
        if isinstance(reference, Orbit):
            orbit = reference
        state, log = fly_reference(
            state,
            reference,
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
        # Foliage draws per time step from the run's seed: every strategy meets the same luck.
        draws = np.random.default_rng((plan_config.seed, FOLIAGE_STREAM, k))
        seg_seen = seen(
            world, seg_uav, seg_tgt[:, None, :], plan_config.sensor, draws, plan_config.unknown
        )
        hit = seg_seen.any(axis=1)
        estimate = estimate.observe(seg_t[hit], seg_tgt[hit, :2])
        times.append(seg_t)
        uavs.append(seg_uav)
        tgts.append(seg_tgt)
        logged.append(seg_seen)
        if progress is not None:
            progress(seg_s)
    uav_xyz = np.concatenate(uavs)
    lowest, below = clearance_figures(world, uav_xyz, plan_config.clearance_m, sim.dt_s)
    return StrategyRun(
        strategy=strategy,
        times_s=np.concatenate(times),
        target_xyz=np.concatenate(tgts),
        uav_xyz=uav_xyz,
        seen=np.concatenate(logged),
        replan_times_s=np.asarray(rt),
        plan_time_s=np.asarray(pt),
        references=refs,
        observed_xy=np.asarray(obs),
        distance_m=state.distance_m,
        clearance_m=lowest,
        below_clearance_s=below,
        replan_failures=failures,
    )


#: Candidate orbit angles of UAV 0 (one per degree) :func:`start_on_orbit` compares ...
START_CANDIDATES = 360
#: ... and the step (s) of its check of the orbit ahead of each UAV.
START_STEP_S = 0.5


def start_on_orbit(
    world: World, orbit: Orbit, aircraft: FixedWing, clearance_m: float, ahead_s: float = 0.0
) -> FlightState:
    """The fleet on ``orbit`` at its phases, turned so that every UAV starts clear of obstacles.

    Each candidate start (UAV 0's orbit angle, in steps of 1 degree) is flown
    along the orbit for ``ahead_s`` seconds, sampled every
    :data:`START_STEP_S`: how long does every UAV stay at least ``clearance_m``
    from the nearest obstacle (a UAV that starts heading into a wall cannot
    turn away in time)? UAV 0 starts at the angle nearest 0 (either way) among
    those that stay clear longest, so at angle 0 when it stays clear for the
    whole ``ahead_s``. The phases between the UAVs are kept.

    Parameters
    ----------
    world : World
        Gives the clearance (:meth:`World.clearance`, m).
    orbit : Orbit
        The initial orbit.
    aircraft : FixedWing
        Gives the (nominal) airspeed (m/s).
    clearance_m : float
        The planned clearance (m).
    ahead_s : float
        Seconds of the orbit ahead of each UAV that must clear too (s; 0: only
        the start points).

    Returns
    -------
    FlightState
        :meth:`FlightState.on_orbit` at the chosen angle of UAV 0.

    Examples
    --------
    A 60 m tower under the orbit's east side, flown at 80 m: at angle 0 the UAV is 20 m
    above its roof. At 17 degrees it is sqrt((150 sin 17 - 20)^2 + 20^2) = 31.1 m from
    the roof's edge (at 16 degrees 29.2 m).

    >>> import geopandas as gpd, shapely
    >>> from geotrack.closedloop.config import SimConfig
    >>> from geotrack.world import World
    >>> tower = gpd.GeoDataFrame({"height_m": [60.0]}, geometry=[shapely.box(140, -20, 180, 20)],
    ...                          crs="EPSG:32633")
    >>> world = World.from_geodataframe(tower)
    >>> orbit = Orbit.initial(np.zeros(2), 150.0, 80.0, 1, 36)
    >>> state = start_on_orbit(world, orbit, SimConfig().aircraft, 30.0)
    >>> x, y, _ = state.xyz[0]
    >>> round(abs(np.degrees(np.arctan2(y, x)))), round(float(world.clearance(state.xyz)[0]), 1)
    (17, 31.1)
    """
    theta = 2 * np.pi * np.arange(START_CANDIDATES) / START_CANDIDATES
    rate = orbit.sense * aircraft.airspeed_mps / orbit.radius_m  # rad/s along the orbit
    ahead = rate * START_STEP_S * np.arange(int(ahead_s // START_STEP_S) + 1)
    xyz = orbit.uav_positions((theta[:, None] + ahead[None, :]).ravel())
    distance = world.clearance(xyz.reshape(-1, 3)).reshape(START_CANDIDATES, len(ahead), -1)
    ok = distance.min(axis=2) >= clearance_m  # (candidate, sample): every UAV clear
    clear_for = np.where(ok.all(axis=1), len(ahead), np.argmin(ok, axis=1))  # leading samples
    longest = np.flatnonzero(clear_for == clear_for.max())
    away = np.minimum(theta[longest], 2 * np.pi - theta[longest])  # from angle 0, either way
    best = int(longest[np.argmin(away)])
    return FlightState.on_orbit(orbit, aircraft, float(theta[best]))


def initial_state(
    world: World, orbit: Orbit, sim: SimConfig, target_xy: np.ndarray, plan_config: PlanConfig
) -> FlightState:
    """Where the fleet starts: on ``orbit`` clear of obstacles, or at the launch point.

    Parameters
    ----------
    world : World
        Gives the clearance of the start on the orbit.
    orbit : Orbit
        The initial orbit (centred on the target's start).
    sim : SimConfig
        ``start_xy`` (m): launch point, or ``None`` to start on the orbit;
        ``aircraft`` gives the airspeed.
    target_xy : array (2,)
        The target's start (m): UAVs launched elsewhere head for it.
    plan_config : PlanConfig
        ``clearance_m`` (m) and ``t_opt_s`` (s): a start on the orbit keeps that
        clearance along it for the first replanning period.

    Returns
    -------
    FlightState
        On the orbit at its phases (:func:`start_on_orbit`: UAV 0 at angle 0
        unless a UAV would come closer than ``clearance_m`` to an obstacle in
        its first ``t_opt_s`` seconds along the orbit; tangent,
        counter-clockwise), or every UAV at the launch point at the
        orbit altitude, heading for the target.
    """
    if sim.start_xy is None:
        return start_on_orbit(
            world, orbit, sim.aircraft, plan_config.clearance_m, plan_config.t_opt_s
        )
    n = len(orbit.phases_rad)
    start = np.asarray(sim.start_xy, float)
    to = np.asarray(target_xy, float) - start
    heading = float(np.arctan2(to[1], to[0])) if np.any(to) else 0.0
    xyz = np.tile([start[0], start[1], orbit.altitude_m], (n, 1))
    return FlightState(xyz, np.full(n, heading), np.full(n, sim.aircraft.airspeed_mps), np.zeros(n))


#: Bytes a mission logs per time step: the time, the target, the on-map check ...
_BYTES_PER_STEP = 96
#: ... and per UAV and strategy: position, line of sight, flight log, clearance query.
_BYTES_PER_UAV_STEP = 160


def check_mission_memory(sim: SimConfig, n_uavs: int, n_strategies: int) -> None:
    """Refuse a mission whose logs would exceed the memory budget, before it starts.

    Parameters
    ----------
    sim : SimConfig
        ``duration_s`` and ``dt_s`` give the number of time steps.
    n_uavs, n_strategies : int
        UAVs of the fleet and strategies flown.

    Raises
    ------
    InputError
        The estimate (:data:`_BYTES_PER_STEP` per time step, plus
        :data:`_BYTES_PER_UAV_STEP` per UAV, strategy and time step) exceeds
        :func:`geotrack.limits.memory_budget`; the message says how many time
        steps fit.
    """
    steps = mission_steps(sim) + 1
    per_step = _BYTES_PER_STEP * (1 + n_strategies) + _BYTES_PER_UAV_STEP * n_uavs * n_strategies
    fits = int(memory_budget() // per_step)
    check_memory(
        steps * per_step,
        f"a mission of {steps:,} time steps (duration_s / dt_s) x {n_strategies} strategies "
        f"x {n_uavs} UAVs",
        f"at most {fits:,} time steps fit: raise dt_s or shorten duration_s",
        params=("duration_s", "dt_s"),
    )


def replan_steps(plan_config: PlanConfig, sim: SimConfig) -> int:
    """The ``dt`` steps between replans: ``t_opt / dt``, refused unless a whole number.

    Raises
    ------
    InputError
        ``plan_config.t_opt_s`` not a whole multiple of ``sim.dt_s``.
    """
    period = float(plan_config.t_opt_s)
    per_seg = round(period / sim.dt_s)
    if per_seg < 1 or abs(per_seg * sim.dt_s - period) > 1e-9 * period:
        raise InputError(
            f"the replanning period t_opt = {period:g} s must be a whole multiple of "
            f"dt = {sim.dt_s:g} s"
        )
    return int(per_seg)


def mission_steps(sim: SimConfig) -> int:
    """Length of the mission in ``dt`` steps (the duration rounded up)."""
    return int(np.ceil(sim.duration_s / sim.dt_s - 1e-9))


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
    world, plan_config, sim, progress
        As :func:`run_strategy` (``plan_config``: ``n_uavs``, ``t_opt_s``...).
    track : TargetTrack
        Target motion (m, s); it should last at least ``sim.duration_s``
        (the target stops at its end).
    strategies : tuple of str
        Strategies to run, from :data:`STRATEGIES`.

    Returns
    -------
    Simulation

    Raises
    ------
    InputError
        No or unknown strategies, logs over the memory budget
        (:func:`check_mission_memory`), a turn radius larger than the orbit, a
        loiter shape (``plan_config.shape``, flown by ``centred``, ``paper`` and
        ``global``; the other strategies ignore it) planned for a tighter turn
        (``plan_config.turn_radius_m``) than the aircraft's or in a wind it cannot
        be flown in (:func:`~geotrack.closedloop.strategies.planner_orbits.shape_config`),
        or a track that leaves the map (bounds, DEM) during the mission.
    """
    if not strategies:
        raise InputError("no strategy to simulate")
    bad = [s for s in strategies if s not in STRATEGIES]
    if bad:
        raise InputError(f"unknown strategy {bad[0]!r}; choose from {', '.join(STRATEGIES)}")
    check_mission_memory(sim, plan_config.n_uavs, len(strategies))
    r_turn = sim.aircraft.min_turn_radius_m
    if plan_config.shape != "circle" and plan_config.turn_radius_m < r_turn:
        raise InputError(  # the shapes are planned for turn_radius_m (docs/shapes.md)
            f"shape {plan_config.shape!r}: planned for a turn radius of "
            f"{plan_config.turn_radius_m:g} m, below the UAVs' {r_turn:g} m",
            params=("turn_radius_m",),
        )
    shape_config(plan_config, sim)  # loops flyable in the wind, before any flight
    r_min = min(plan_config.radius_range_m or (plan_config.radius_m,))
    if sim.aircraft.min_turn_radius_m > r_min:
        raise InputError(
            f"the UAVs' minimum turn radius {sim.aircraft.min_turn_radius_m:g} m exceeds the "
            f"orbit radius {r_min:g} m: they could not fly the orbit"
        )
    # a target off the map has no ground height (NaN): its lines of sight would count as clear
    check_on_map(world, track, "target track", sim.dt_s * np.arange(mission_steps(sim) + 1))
    runs = {
        s: run_strategy(world, track, s, plan_config, sim, progress=progress) for s in strategies
    }
    return Simulation(track, runs, plan_config, sim, crs_label(world.crs))
