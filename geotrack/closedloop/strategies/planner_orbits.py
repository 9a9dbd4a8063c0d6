"""The strategies that fly the planner's orbits: ``centred`` (the paper's initial orbit, no
optimisation), ``paper`` (Kim & Kim's step 1 and step 2) and ``global`` (the global optimiser).

Each replan plans around the strategy's latest observation of the target, with a target
region that grows while the target is lost
(:meth:`~geotrack.closedloop.observation.TargetEstimate.region_horizon_s`).

With a loiter shape (``PlanConfig.shape``, :mod:`geotrack.planner.shapes`) every replan
plans that shape (``paper`` / ``global``: :func:`geotrack.planner.plan`, flyable at
``turn_radius_m``, clear over its whole length; ``centred``: :func:`centred_loop`) and
returns it as a :class:`~geotrack.closedloop.references.LoopPath` (:func:`loop_path`): the
fleet on the loop at the nominal airspeed, phased by arc length, flown by path following
for one replanning period and one more lap (so a refused replan keeps flying it). A plan
whose loop is the circle (``auto`` keeps it when no shape sees more) returns the
:class:`~geotrack.orbit.Orbit`, flown by the standoff guidance as before.

A loop is flown at one ground speed, so that the UAVs keep their arc-length separation
(:func:`loop_flight`): the nominal airspeed, or the nearest ground speed the airspeed range
can hold in the wind. In a wind of ``w`` m/s, a UAV at ground speed ``V_g`` with the wind
behind it flies at airspeed ``V_g - w``, and a ground track of curvature ``k`` asks it for
a turn rate ``k V_g^2 / (V_g - w)``, at most ``(V_g - w) / r_min``: loops are then planned
with turns no tighter than ``r_min (V_g / (V_g - w))^2`` over the ground (136 m for
``r_min`` = 100 m, 25 m/s and a 3.6 m/s wind), so that they are flyable as planned.

Where the fleet joins a new loop (:func:`entry_angle`) is the analogue of the circle's
consensus phase: the loop angle of UAV 0 at which the fleet's slots (each UAV at its phase)
lie nearest to the UAVs, counting each UAV's distance to its slot plus ``turn_radius_m``
times the turn from its course to the loop's direction there (the arc a turn at the limit
flies), summed over the fleet. Every UAV then keeps its arc-length offset from the others,
since all slots move along the loop at the same ground speed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop.observation import motion_samples
from geotrack.closedloop.references import LoopPath
from geotrack.errors import InputError
from geotrack.orbit import Orbit, altitude_amsl
from geotrack.planner import plan
from geotrack.planner.shape_search import ShapeBounds
from geotrack.planner.shapes import LOOP_CLASSES, Loop, join_cost

if TYPE_CHECKING:
    from geotrack.closedloop.config import SimConfig
    from geotrack.closedloop.flight import FlightState
    from geotrack.closedloop.strategies.base import Situation
    from geotrack.config import PlanConfig
    from geotrack.world import World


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
        The planner's initial orbit (:meth:`Orbit.initial`): centre
        ``target_xy``, radius ``config.radius_m`` (m), altitude
        ``config.altitude_m`` AMSL or above the ground at the target (m),
        UAVs evenly spaced on the ``n_theta`` waypoints.
    """
    t = np.asarray(target_xy, float)
    altitude = altitude_amsl(world, t, config.altitude_m, config.altitude_ref)
    return Orbit.initial(t, float(config.radius_m), altitude, config.n_uavs, config.n_theta)


#: Candidate loop angles of UAV 0 :func:`entry_angle` compares.
ENTRY_CANDIDATES = 720


def centred_loop(
    world: World, target_xy: np.ndarray, velocity_mps: np.ndarray, config: PlanConfig
) -> Loop:
    """The unoptimised loop of ``config.shape``: centred on the target, along its motion.

    Parameters
    ----------
    world, target_xy
        As :func:`centred_orbit`: the scene, the observed target position (m).
    velocity_mps : array (2,)
        Observed target velocity (m/s): the major axis lies along it (east when zero).
    config : PlanConfig
        ``shape`` (not ``circle`` or ``auto``), ``radius_m``, ``turn_radius_m``,
        ``shape_half_length_m``, ``n_uavs``, ``altitude_m``, ``altitude_ref``.

    Returns
    -------
    Loop
        The first size of the planner's coarse grid for a circle of ``radius_m``
        (:meth:`~geotrack.planner.shape_search.ShapeBounds.coarse_sizes`), UAVs evenly
        spaced by arc length.

    Raises
    ------
    InputError
        The shape does not fit within ``shape_half_length_m`` at ``turn_radius_m``.

    """
    t = np.asarray(target_xy, float)
    kind = config.shape
    bounds = ShapeBounds(t, 0.0, float(config.turn_radius_m), float(config.shape_half_length_m))
    p, q = bounds.coarse_sizes(kind, float(config.radius_m))[0]
    v = np.asarray(velocity_mps, float)
    heading = float(np.arctan2(v[1], v[0])) if np.any(v) else 0.0
    x = bounds.project(kind, np.array([*t, heading, p, q]))
    cls = LOOP_CLASSES[kind]
    altitude = altitude_amsl(world, t, config.altitude_m, config.altitude_ref)
    phases = 2.0 * np.pi * np.arange(config.n_uavs) / config.n_uavs
    sizes = dict(zip(cls.sizes, (float(x[3]), float(x[4])), strict=True))
    loop = cls(x[:2], altitude, float(x[2]), phases, **sizes)  # type: ignore[call-arg]
    loop.check_flyable(config.turn_radius_m)
    return loop


def entry_angle(
    loop: Loop, state: FlightState, turn_radius_m: float, wind_xy: tuple[float, float]
) -> float:
    """Loop angle of UAV 0 (rad) at which the fleet joins ``loop`` (module docstring).

    Parameters
    ----------
    loop : Loop
        The loop, one phase per UAV of ``state``.
    state : FlightState
        The fleet now.
    turn_radius_m : float
        The UAVs' minimum turn radius (m): a turn of ``a`` rad costs ``turn_radius_m * a``.
    wind_xy : (float, float)
        Steady wind (m/s): the UAVs' courses over the ground are their air velocities
        plus the wind.

    Returns
    -------
    float
        Of :data:`ENTRY_CANDIDATES` evenly spaced angles in ``[0, 2 pi)``, the one of the
        least summed distance plus turn.

    Examples
    --------
    A UAV 10 m outside the east end of a circle of 100 m, flying north (its direction
    there), joins it at that end:

    >>> from geotrack.closedloop.flight import FlightState
    >>> from geotrack.planner.shapes import Circle
    >>> loop = Circle(Orbit(np.zeros(2), 100.0, 50.0, np.zeros(1)))
    >>> uav = FlightState(np.array([[110.0, 0.0, 50.0]]), np.array([np.pi / 2]), np.full(1, 25.0),
    ...                   np.zeros(1))
    >>> entry_angle(loop, uav, 100.0, (0.0, 0.0))
    0.0
    """
    theta = 2.0 * np.pi * np.arange(ENTRY_CANDIDATES) / ENTRY_CANDIDATES
    s = (theta[:, None] + loop.phases_rad) / (2.0 * np.pi) * loop.length_m
    xy, heading, _ = loop.along(s)  # (M, n, 2), (M, n)
    ground = state.airspeed_mps[:, None] * np.column_stack(
        [np.cos(state.heading_rad), np.sin(state.heading_rad)]
    ) + np.asarray(wind_xy, float)
    course = np.arctan2(ground[:, 1], ground[:, 0])
    cost = join_cost(xy, heading, state.xyz[:, :2], course, turn_radius_m)
    return float(theta[int(np.argmin(cost.sum(axis=1)))])


def loop_flight(sim: SimConfig, turn_radius_m: float) -> tuple[float, float]:
    """The ground speed loops are flown at and their tightest turn over the ground, in the wind.

    Parameters
    ----------
    sim : SimConfig
        ``aircraft`` (nominal airspeed ``V``, range ``[v_min, v_max]``, ``r_min``) and
        ``wind_xy`` (m/s).
    turn_radius_m : float
        The planner's turn radius (m): the loops' turns are never tighter than it.

    Returns
    -------
    speed_mps : float
        ``V`` clipped to ``[v_min + w, v_max - w]`` (m/s): airspeeds within the range hold it
        into and with the wind ``w``.
    turn_radius_m : float
        ``max(turn_radius_m, r_min (V_g / (V_g - w))^2)`` (m, module docstring).

    Raises
    ------
    InputError
        A wind faster than ``(v_max - v_min) / 2``: no ground speed can be held all round
        a loop.

    Examples
    --------
    >>> from geotrack.closedloop.config import SimConfig
    >>> loop_flight(SimConfig(), 100.0)  # no wind: 25 m/s, the aircraft's 100 m
    (25.0, 100.0)
    >>> speed, r = loop_flight(SimConfig(wind_xy=(4.0, 0.0)), 100.0)
    >>> speed, round(r, 1)  # 100 m x (25 / 21)^2
    (25.0, 141.7)
    """
    ac = sim.aircraft
    w = float(np.hypot(*sim.wind_xy))
    if w > 0.5 * (ac.v_max - ac.v_min):
        raise InputError(
            f"wind {w:.1f} m/s: a loiter shape is flown at one ground speed (the UAVs keep their "
            f"distances along it), which airspeeds of {ac.v_min:g}-{ac.v_max:g} m/s hold in "
            f"winds up to {0.5 * (ac.v_max - ac.v_min):g} m/s",
            params=("wind_xy",),
        )
    speed = min(max(float(ac.airspeed_mps), ac.v_min + w), ac.v_max - w)
    ground = ac.min_turn_radius_m * (speed / (speed - w)) ** 2
    return speed, max(float(turn_radius_m), ground)


def loop_path(loop: Loop, now: Situation, config: PlanConfig, sim: SimConfig) -> LoopPath:
    """The fleet flying ``loop`` from ``now.t_s`` for ``t_opt`` and one more lap.

    Parameters
    ----------
    loop : Loop
        The loiter shape, one phase per UAV.
    now : Situation
        The replan's time and the fleet's state (where it joins: :func:`entry_angle`).
    config : PlanConfig
        ``t_opt_s`` (s) and ``turn_radius_m`` (m).
    sim : SimConfig
        The aircraft and ``wind_xy`` (the speed along the loop: :func:`loop_flight`),
        ``dt_s`` (the path's time step, s).

    Returns
    -------
    LoopPath
        Every UAV at its phase, UAV 0 from :func:`entry_angle`, moving along the loop at
        the ground speed of :func:`loop_flight` (:meth:`Loop.to_path`).
    """
    speed = loop_flight(sim, float(config.turn_radius_m))[0]
    theta0 = entry_angle(loop, now.state, float(config.turn_radius_m), sim.wind_xy)
    duration = float(config.t_opt_s) + loop.length_m / speed
    times, xyz = loop.to_path(now.t_s, duration, speed, sim.dt_s, theta0)
    return LoopPath(times, xyz, loop)


def shape_config(config: PlanConfig, sim: SimConfig) -> PlanConfig:
    """``config`` with loops planned flyable in the wind: ``turn_radius_m`` of
    :func:`loop_flight` (unchanged for the circle, flown by the standoff guidance).

    Raises
    ------
    InputError
        The wind of :func:`loop_flight`, or a circle's radius below that turn radius.
    """
    if config.shape == "circle":
        return config
    r_turn = loop_flight(sim, float(config.turn_radius_m))[1]
    if r_turn == config.turn_radius_m:
        return config
    try:
        return config.replace(turn_radius_m=r_turn)
    except InputError as exc:
        w = float(np.hypot(*sim.wind_xy))
        raise InputError(
            f"in a wind of {w:.1f} m/s the loops' turns over the ground must be at least "
            f"{r_turn:.0f} m: {exc}",
            params=("wind_xy", *exc.params),
        ) from None


class Centred:
    """``centred``: the orbit centred on the observed target, UAVs equally spaced.

    With a loiter shape (``config.shape`` other than ``circle`` and ``auto``) the
    shape centred on the target along its observed motion (:func:`centred_loop`), flown as
    a :class:`~geotrack.closedloop.references.LoopPath`; ``auto`` chooses on a plan's
    samples, which ``centred`` does not draw: it flies the centred circle.

    Parameters
    ----------
    world : World
        The scene.
    config : PlanConfig
        Radius, altitude, UAVs, shape.
    sim : SimConfig
        The aircraft, wind and time step a loiter shape's path is flown with.
    """

    def __init__(self, world: World, config: PlanConfig, sim: SimConfig) -> None:
        self.world = world
        self.config = config
        self.sim = sim

    def replan(self, now: Situation) -> Orbit | LoopPath:
        """The centred orbit (or loop) around ``now.estimate.last_xy``."""
        estimate = now.estimate
        if self.config.shape in ("circle", "auto"):
            return centred_orbit(self.world, estimate.last_xy, self.config)
        config = shape_config(self.config, self.sim)
        loop = centred_loop(self.world, estimate.last_xy, estimate.velocity_mps, config)
        return loop_path(loop, now, config, self.sim)


class Planned:
    """``paper`` / ``global``: the planner's orbit around the observed target.

    Parameters
    ----------
    world : World
        The scene.
    method : {"paper", "global"}
        The planner's method.
    config : PlanConfig
        Planner parameters; ``t_opt_s`` (s) is the replanning period.
    sim : SimConfig
        ``motion_aware`` (samples along the observed motion), ``max_lost_s``, ``dt_s``.
    """

    def __init__(self, world: World, method: str, config: PlanConfig, sim: SimConfig) -> None:
        self.world = world
        self.method = method
        self.config = config
        self.sim = sim
        #: The last plan's best loop of each shape (its ``shape_candidates``).
        self.warm_loops: dict[str, Loop] = {}

    def replan(self, now: Situation) -> Orbit | LoopPath:
        """The planned orbit (or loop, module docstring) from ``now.t_s`` (s) on,
        warm-started at the centre of the orbit or loop flown, and each loiter shape's
        search at the last plan's best loop of that shape."""
        config, sim, estimate = self.config, self.sim, now.estimate
        obs_xy, velocity = estimate.last_xy, estimate.velocity_mps
        horizon = estimate.region_horizon_s(now.t_s, config.t_opt_s, sim.max_lost_s)
        age = horizon - config.t_opt_s
        cfg = shape_config(config, sim).replace(method=self.method, t_opt_s=horizon)
        samples = None
        if sim.motion_aware:
            rng = np.random.default_rng((config.seed, round(now.t_s / sim.dt_s)))
            samples = motion_samples(self.world, obs_xy, velocity, age, cfg, rng)
        flown = now.reference
        warm = flown.loop.centre_xy if isinstance(flown, LoopPath) else now.orbit.centre_xy
        result = plan(
            self.world, obs_xy, cfg, samples=samples, warm_start=warm, warm_loops=self.warm_loops
        )
        self.warm_loops = result.shape_candidates
        if result.shape is None:  # the circle
            return result.orbit
        return loop_path(result.shape, now, config, sim)
