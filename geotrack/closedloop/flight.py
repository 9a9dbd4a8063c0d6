"""Fixed-wing UAV flight: kinematic model, standoff guidance and phase keeping.

Model (per UAV, vectorised over the fleet): constant nominal airspeed ``V``,
air-relative heading ``psi`` turning at ``|omega| <= v / r_min`` (so the turn
radius in the air mass is never below ``r_min``), climb rate
``|dz/dt| <= climb_max``, optional steady wind ``w`` (ground velocity = air
velocity + wind). Each integration sub-step flies an exact circular arc at
constant turn rate, airspeed and climb rate.

Guidance: the Lyapunov guidance vector field for standoff tracking of Frew,
Lawrence & Morris (2008, "Coordinated standoff tracking of moving targets using
Lyapunov guidance vector fields", J. Guidance Control Dyn. 31(2)). Relative to
the orbit centre ``(x, y)``, ``r = |(x, y)|``, the desired ground velocity is

    g = -V / (r (r^2 + r_d^2)) * [x (r^2 - r_d^2) + y 2 r r_d,
                                   y (r^2 - r_d^2) - x 2 r r_d]

— a unit-speed field pointing inward far away and counter-clockwise along the
circle ``r = r_d``, which is its globally attracting limit cycle (Lyapunov
function ``V = (r^2 - r_d^2)^2``). The air heading is chosen so that air
velocity plus wind is parallel to ``g`` (wind-triangle correction), and the
turn rate follows that heading (feed-forward of the command's rate plus a
proportional term), saturated at the turn-rate limit. Phase keeping follows
the same paper's speed modulation: each UAV aims at the ground speed
``V max(1 - k_phase e_i, 0)`` along the field, where ``e_i`` is its phase
error against the fleet's consensus phase, and flies the airspeed that gives it in
the wind (clipped to the allowed range), so the planned separation angles are
flown even where the wind speeds one UAV up and slows the other. A single UAV
keeps the nominal airspeed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, TypedDict

import numpy as np
from numba import njit

from geotrack.closedloop.references import FlightPath
from geotrack.config import DEFAULT_AIRSPEED_MPS, DEFAULT_TURN_RADIUS_M
from geotrack.errors import InputError
from geotrack.limits import MAX_AIRSPEED_MPS, MAX_RADIUS_M, check_number
from geotrack.orbit import Orbit

if TYPE_CHECKING:
    from typing_extensions import Unpack


@dataclass(frozen=True)
class FixedWing:
    """Performance limits of one fixed-wing UAV type.

    Parameters
    ----------
    airspeed_mps : float
        Nominal (cruise) airspeed ``V`` (m/s).
    min_turn_radius_m : float
        Minimum turn radius ``r_min`` in the air mass (m): ``|omega| <= v / r_min``.
    climb_rate_mps : float
        Largest climb or descent rate (m/s).
    min_airspeed_mps, max_airspeed_mps : float or None
        Airspeed range available to phase keeping (m/s); ``None`` means
        ``0.8 V`` and ``1.2 V``.
    """

    airspeed_mps: float = DEFAULT_AIRSPEED_MPS
    min_turn_radius_m: float = DEFAULT_TURN_RADIUS_M
    climb_rate_mps: float = 5.0
    min_airspeed_mps: float | None = None
    max_airspeed_mps: float | None = None

    def __post_init__(self) -> None:
        for name, high, optional in (
            ("airspeed_mps", MAX_AIRSPEED_MPS, False),
            ("min_turn_radius_m", MAX_RADIUS_M, False),
            ("climb_rate_mps", MAX_AIRSPEED_MPS, False),
            ("min_airspeed_mps", MAX_AIRSPEED_MPS, True),
            ("max_airspeed_mps", MAX_AIRSPEED_MPS, True),
        ):
            check_number(
                name, getattr(self, name), low=0.0, low_open=True, high=high,
                optional=optional, where="aircraft: ",
            )  # fmt: skip
        if not 0 < self.v_min <= self.airspeed_mps <= self.v_max:
            raise InputError("aircraft: need 0 < min airspeed <= airspeed <= max airspeed")

    @property
    def v_min(self) -> float:
        """Lowest airspeed (m/s)."""
        return 0.8 * self.airspeed_mps if self.min_airspeed_mps is None else self.min_airspeed_mps

    @property
    def v_max(self) -> float:
        """Highest airspeed (m/s)."""
        return 1.2 * self.airspeed_mps if self.max_airspeed_mps is None else self.max_airspeed_mps


@dataclass
class FlightState:
    """State of a fleet of ``n`` UAVs.

    Attributes
    ----------
    xyz : ndarray (n, 3)
        Positions (m, World CRS; z AMSL).
    heading_rad : ndarray (n,)
        Air-relative heading (rad, counter-clockwise from east).
    airspeed_mps : ndarray (n,)
        Current airspeed (m/s).
    distance_m : ndarray (n,)
        Ground-referenced 3-D distance flown so far (m).
    """

    xyz: np.ndarray
    heading_rad: np.ndarray
    airspeed_mps: np.ndarray
    distance_m: np.ndarray

    @classmethod
    def on_orbit(cls, orbit: Orbit, aircraft: FixedWing, theta0: float = 0.0) -> FlightState:
        """UAVs on ``orbit`` at their phases, flying along it in its direction.

        Parameters
        ----------
        orbit : Orbit
            Where to put the fleet (one UAV per phase).
        aircraft : FixedWing
            Gives the (nominal) airspeed (m/s).
        theta0 : float
            Orbit angle of UAV 0 (rad, counter-clockwise from east).

        Returns
        -------
        FlightState
            Positions on the circle at the orbit altitude (m), headings tangent
            (rad), nominal airspeeds, no distance flown.
        """
        ang = theta0 + orbit.phases_rad
        n = len(ang)
        xyz = orbit.uav_positions(theta0)
        heading = ang + orbit.sense * np.pi / 2
        return cls(xyz, heading, np.full(n, aircraft.airspeed_mps), np.zeros(n))


@dataclass(frozen=True)
class Guidance:
    """Gains of the standoff guidance and phase keeping.

    Parameters
    ----------
    k_heading : float
        Proportional heading gain (1/s).
    k_phase : float
        Relative airspeed change per radian of phase error (1/rad).
    k_altitude : float
        Climb rate per metre of altitude error (1/s).
    k_path : float
        Path following: ground speed towards the planned point per metre of
        position error (1/s).
    """

    k_heading: float = 2.0
    k_phase: float = 1.0
    k_altitude: float = 0.5
    k_path: float = 0.5

    def __post_init__(self) -> None:
        for name in ("k_heading", "k_phase", "k_altitude", "k_path"):
            check_number(name, getattr(self, name), low=0.0, where="guidance: ")


@dataclass
class FlightLog:
    """What the fleet did, sampled every ``dt``.

    Attributes
    ----------
    times_s : ndarray (m,)
        Sample times (s), the start of the flight excluded.
    xyz : ndarray (m, n, 3)
        Positions (m).
    heading_rad, airspeed_mps : ndarray (m, n)
        Air heading (rad) and airspeed (m/s) at the samples.
    """

    times_s: np.ndarray
    xyz: np.ndarray
    heading_rad: np.ndarray
    airspeed_mps: np.ndarray


def field_direction(rel_xy: np.ndarray, radius_m: float | np.ndarray) -> np.ndarray:
    """Unit desired ground-velocity directions of the Lyapunov guidance field.

    Parameters
    ----------
    rel_xy : ndarray (..., 2)
        Positions relative to the orbit centre (m).
    radius_m : float or ndarray broadcasting with ``rel_xy[..., 0]``
        Standoff radius ``r_d`` (m).

    Returns
    -------
    ndarray (..., 2)
        ``g / |g|`` of Frew et al. (2008): inward far away, counter-clockwise
        tangent on the circle; ``(1, 0)`` at the centre itself.
    """
    x, y = rel_xy[..., 0], rel_xy[..., 1]
    r2 = x * x + y * y
    r = np.sqrt(r2)
    rd = np.asarray(radius_m, dtype=float)
    on_centre = r == 0
    den = r * (r2 + rd * rd)
    if on_centre.any():
        den = np.where(on_centre, 1.0, den)
    g = np.empty(r.shape + (2,))
    g[..., 0] = -(x * (r2 - rd * rd) + y * 2.0 * r * rd) / den
    g[..., 1] = -(y * (r2 - rd * rd) - x * 2.0 * r * rd) / den
    if on_centre.any():
        g[on_centre] = (1.0, 0.0)
    return g


def wind_corrected_heading(
    direction: np.ndarray, airspeed_mps: np.ndarray, wind_xy: np.ndarray
) -> np.ndarray:
    """Air headings (rad) whose air velocity plus the wind points along ``direction``.

    Parameters
    ----------
    direction : ndarray (..., 2)
        Unit desired ground-track directions.
    airspeed_mps : ndarray (...)
        Airspeeds (m/s); must exceed the wind's cross-track component.
    wind_xy : ndarray (2,)
        Steady wind (m/s, east and north components: where the air moves to).
    """
    w_along = direction @ wind_xy
    w_cross = wind_xy - w_along[..., None] * direction
    along = np.sqrt(np.maximum(airspeed_mps**2 - np.sum(w_cross * w_cross, axis=-1), 0.0))
    air = along[..., None] * direction - w_cross
    return np.arctan2(air[..., 1], air[..., 0])


def phase_errors(rel_xy: np.ndarray, phases_rad: np.ndarray) -> np.ndarray:
    """Phase errors of each UAV against the fleet's consensus.

    Parameters
    ----------
    rel_xy : ndarray (..., n, 2)
        UAV positions relative to the orbit centre (m).
    phases_rad : ndarray (..., n)
        Planned separation angles (rad).

    Returns
    -------
    ndarray (..., n)
        ``angle_i - phases_rad[i]`` minus their circular mean (the consensus
        phase), wrapped into (-pi, pi] (rad); positive = ahead.
    """
    ang = np.arctan2(rel_xy[..., 1], rel_xy[..., 0]) - phases_rad
    ref = np.arctan2(
        np.sin(ang).sum(axis=-1, keepdims=True), np.cos(ang).sum(axis=-1, keepdims=True)
    )
    return _wrap(ang - ref)


class FlightOptions(TypedDict, total=False):
    """The keywords of :func:`fly`, :func:`follow` and :func:`fly_reference`, each optional.

    Attributes
    ----------
    guidance : Guidance
        Gains (default ``Guidance()``; path following uses ``k_path``,
        ``k_heading`` and ``k_altitude``).
    wind_xy : array (2,)
        Steady wind (m/s, east, north; default calm).
    dt_s : float
        Logging step (s; default 0.5).
    substeps : int
        Integration sub-steps per ``dt_s`` (default 5).
    t0_s : float
        Time of the fleet's state (s; default 0), from which the log is stamped
        (and a flight path followed).
    """

    guidance: Guidance
    wind_xy: np.ndarray | tuple[float, float]
    dt_s: float
    substeps: int
    t0_s: float


@dataclass(frozen=True)
class _Steps:
    """A flight's :class:`FlightOptions` with their defaults, the wind checked, and its
    ``m`` logged steps (``duration_s`` rounded to whole ``dt_s``)."""

    guidance: Guidance
    wind: np.ndarray
    dt_s: float
    substeps: int
    t0_s: float
    m: int

    @classmethod
    def of(cls, options: FlightOptions, duration_s: float, aircraft: FixedWing) -> _Steps:
        dt_s = options.get("dt_s", 0.5)
        wind = _check_wind(options.get("wind_xy", (0.0, 0.0)), aircraft)
        return cls(options.get("guidance", Guidance()), wind, dt_s, options.get("substeps", 5),
                   options.get("t0_s", 0.0), int(round(duration_s / dt_s)))  # fmt: skip

    @property
    def h(self) -> float:
        """The integration sub-step (s)."""
        return self.dt_s / self.substeps

    def log_times(self) -> np.ndarray:
        """The logged times (s): every ``dt_s`` after ``t0_s``."""
        return self.t0_s + self.dt_s * np.arange(1, self.m + 1)


def fly(
    state: FlightState,
    orbit: Orbit,
    duration_s: float,
    aircraft: FixedWing,
    **options: Unpack[FlightOptions],
) -> tuple[FlightState, FlightLog]:
    """Fly the fleet onto ``orbit`` (and hold it) for ``duration_s`` seconds.

    Guidance is recomputed and the dynamics integrated every ``dt_s / substeps``
    seconds; each sub-step is an exact constant-rate arc. The state is logged
    every ``dt_s``.

    Parameters
    ----------
    state : FlightState
        Fleet at ``t0_s`` (not modified).
    orbit : Orbit
        Orbit to fly (its ``phases_rad`` has one entry per UAV).
    duration_s : float
        Flight time (s), rounded to a whole number of ``dt_s``.
    aircraft : FixedWing
        Limits.
    **options : FlightOptions
        ``guidance``, ``wind_xy``, ``dt_s``, ``substeps``, ``t0_s``.

    Returns
    -------
    FlightState, FlightLog
        The fleet after the flight and its log (``m = round(duration_s / dt_s)``).

    Raises
    ------
    InputError
        When the wind is as fast as the slowest airspeed (the UAVs could not
        hold an orbit), or the orbit is clockwise (the guidance field of Frew
        et al. circles counter-clockwise).
    """
    if orbit.direction != "ccw":
        raise InputError("orbit: the guidance field flies counter-clockwise orbits only")
    steps = _Steps.of(options, duration_s, aircraft)
    xyz, psi = state.xyz[None].copy(), state.heading_rad[None].copy()
    v, dist = state.airspeed_mps[None].copy(), state.distance_m[None].copy()
    centre = np.asarray(orbit.centre_xy, float).reshape(1, 1, 2)
    radius, altitude = np.array([orbit.radius_m], float), np.array([orbit.altitude_m], float)
    phases = np.asarray(orbit.phases_rad, float)[None]
    log_xyz, log_psi, log_v = _integrate(
        xyz, psi, v, dist, centre, radius, altitude, phases, steps.m, aircraft, steps.guidance,
        steps.wind, steps.h, steps.substeps,
    )  # fmt: skip
    xyz, psi, v, dist = xyz[0], psi[0], v[0], dist[0]
    log_xyz, log_psi, log_v = log_xyz[0], log_psi[0], log_v[0]
    log = FlightLog(steps.log_times(), log_xyz, log_psi, log_v)
    return FlightState(xyz, psi, v, dist), log


def follow(
    state: FlightState,
    path: FlightPath,
    duration_s: float,
    aircraft: FixedWing,
    **options: Unpack[FlightOptions],
) -> tuple[FlightState, FlightLog]:
    """Fly the fleet along ``path`` for ``duration_s`` seconds: path following.

    The path-following guidance of the module docstring, recomputed every
    ``dt_s / substeps`` seconds against the path at the start of the sub-step;
    each sub-step is an exact constant-rate arc within the same limits as
    :func:`fly`. The state is logged every ``dt_s``.

    Parameters
    ----------
    path : FlightPath
        Each UAV's planned positions over time (one column per UAV), followed from ``t0_s``.
    state, duration_s, aircraft, **options
        As :func:`fly`.

    Returns
    -------
    FlightState, FlightLog
        As :func:`fly`.

    Raises
    ------
    InputError
        A path for another number of UAVs, or a wind as fast as the slowest airspeed.

    Examples
    --------
    A UAV on a straight path east at 25 m/s, starting 20 m north of it, converges onto it:

    >>> path = FlightPath([0.0, 60.0], [[[0.0, 0.0, 100.0]], [[1500.0, 0.0, 100.0]]])
    >>> start = FlightState(np.array([[0.0, 20.0, 100.0]]), np.zeros(1), np.full(1, 25.0),
    ...                     np.zeros(1))
    >>> _, log = follow(start, path, 40.0, FixedWing(25.0))
    >>> bool(np.abs(log.xyz[-1, 0] - path.position(40.0)[0]).max() < 0.1)
    True
    """
    steps = _Steps.of(options, duration_s, aircraft)
    n, m = len(state.heading_rad), steps.m
    if path.n_uavs != n:
        raise InputError(f"a flight path for {path.n_uavs} UAV(s) cannot fly a fleet of {n}")
    at = steps.t0_s + steps.h * np.arange(m * steps.substeps)
    ref_xyz, ref_vel = path.position(at), planned_velocity(path, at)
    xyz, psi = state.xyz.copy(), state.heading_rad.copy()
    v, dist = state.airspeed_mps.copy(), state.distance_m.copy()
    log_xyz, log_psi, log_v = np.empty((m, n, 3)), np.empty((m, n)), np.empty((m, n))
    prev_cmd = None
    for k in range(m):
        for j in range(k * steps.substeps, (k + 1) * steps.substeps):
            xyz, psi, v, prev_cmd, step = _follow_step(
                xyz, psi, v, prev_cmd, ref_xyz[j], ref_vel[j], aircraft, steps.guidance,
                steps.wind, steps.h,
            )  # fmt: skip
            dist += step
        log_xyz[k], log_psi[k], log_v[k] = xyz, psi, v
    return FlightState(xyz, psi, v, dist), FlightLog(steps.log_times(), log_xyz, log_psi, log_v)


def planned_velocity(path: FlightPath, t_s: np.ndarray) -> np.ndarray:
    """The path's velocity at ``t_s`` (m/s), smoothed over one sample spacing.

    The central difference ``(p(t + tau) - p(t - tau)) / (2 tau)`` with ``tau`` half the
    median spacing of the path's samples (one-sided at its ends, zero beyond them): the
    slope of the piecewise-linear path averaged over one sample, so it turns continuously
    where the path's chords meet instead of jumping there (a jump would ask for an infinite
    turn rate and saturate the heading loop).

    Parameters
    ----------
    path : FlightPath
        The path.
    t_s : ndarray (m,)
        Times (s).

    Returns
    -------
    ndarray (m, n_uavs, 3)
        Velocities (m/s).
    """
    tau = 0.5 * float(np.median(np.diff(path.times_s)))
    t = np.asarray(t_s, dtype=float)
    hi = np.minimum(t + tau, path.times_s[-1])
    lo = np.maximum(t - tau, path.times_s[0])
    span = hi - lo
    safe = np.where(span > 0, span, 1.0)[:, None, None]
    return np.where(span[:, None, None] > 0, (path.position(hi) - path.position(lo)) / safe, 0.0)


def fly_reference(
    state: FlightState,
    reference: Orbit | FlightPath,
    duration_s: float,
    aircraft: FixedWing,
    **options: Unpack[FlightOptions],
) -> tuple[FlightState, FlightLog]:
    """Fly a strategy's reference: an orbit by :func:`fly`, a flight path by :func:`follow`.

    Parameters
    ----------
    reference : Orbit or FlightPath
        What to fly (:data:`geotrack.closedloop.references.Reference`).
    state, duration_s, aircraft, **options
        As :func:`fly` and :func:`follow`.

    Returns
    -------
    FlightState, FlightLog
    """
    if isinstance(reference, Orbit):
        return fly(state, reference, duration_s, aircraft, **options)
    return follow(state, reference, duration_s, aircraft, **options)


def rollout(
    state: FlightState,
    centres_xy: np.ndarray,
    radii_m: np.ndarray,
    altitudes_m: np.ndarray,
    phases_rad: np.ndarray,
    segment_s: float,
    aircraft: FixedWing,
    *,
    guidance: Guidance = Guidance(),
    wind_xy: np.ndarray | tuple[float, float] = (0.0, 0.0),
    dt_s: float = 0.5,
    substeps: int = 5,
) -> np.ndarray:
    """Fly ``M`` alternative futures of the same fleet at once: candidate orbits, one batch.

    Future ``j`` starts from ``state`` and flies, like :func:`fly` called once
    per segment, onto the orbit of centre ``centres_xy[j, k]`` during segment
    ``k`` (``[k, k + 1) * segment_s`` seconds from now; the guidance's
    feed-forward restarts at each segment, as in a replanning loop), radius
    ``radii_m[j]``, altitude ``altitudes_m[j]`` and phases ``phases_rad[j]``.
    The same model and the same integration step as :func:`fly`, vectorised
    over the futures.

    Parameters
    ----------
    state : FlightState
        The fleet now (``n`` UAVs; not modified).
    centres_xy : ndarray (M, K, 2)
        Orbit centre of each future in each of ``K`` segments (m).
    radii_m, altitudes_m : ndarray (M,)
        Orbit radius (m) and altitude AMSL (m) of each future.
    phases_rad : ndarray (M, n)
        Separation angles of each future (rad).
    segment_s : float
        Length of a segment (s), a whole number of ``dt_s``.
    aircraft, guidance, wind_xy, dt_s, substeps :
        As :func:`fly`.

    Returns
    -------
    ndarray (M, K * round(segment_s / dt_s), n, 3)
        UAV positions (m) every ``dt_s`` from ``dt_s`` on.

    Raises
    ------
    InputError
        When the wind is as fast as the slowest airspeed.
    """
    wind = _check_wind(wind_xy, aircraft)
    centres = np.asarray(centres_xy, float)
    n_fut, n_seg = centres.shape[:2]
    per_seg = int(round(segment_s / dt_s))
    h = dt_s / substeps
    xyz = np.broadcast_to(state.xyz, (n_fut, *state.xyz.shape)).copy()
    psi = np.broadcast_to(state.heading_rad, (n_fut, len(state.heading_rad))).copy()
    v = np.broadcast_to(state.airspeed_mps, psi.shape).copy()
    radius = np.ascontiguousarray(radii_m, float)
    altitude = np.ascontiguousarray(altitudes_m, float)
    phases = np.ascontiguousarray(phases_rad, float)
    dist = np.zeros(psi.shape)
    orbits = (centres, radius, altitude, phases)
    return _integrate(xyz, psi, v, dist, *orbits, per_seg, aircraft, guidance, wind, h, substeps)[0]


def _check_wind(wind_xy: np.ndarray | tuple[float, float], aircraft: FixedWing) -> np.ndarray:
    """The wind (m/s) as an array; :class:`InputError` when no orbit could be held in it."""
    wind = np.asarray(wind_xy, dtype=float)
    if np.hypot(*wind) >= aircraft.v_min:
        raise InputError(
            f"wind {np.hypot(*wind):.1f} m/s is not slower than the minimum airspeed "
            f"{aircraft.v_min:.1f} m/s"
        )
    return wind


def _advance(
    xyz: np.ndarray,
    psi: np.ndarray,
    v: np.ndarray,
    prev_cmd: np.ndarray | None,
    centre: np.ndarray,
    radius: np.ndarray,
    altitude: np.ndarray,
    phases: np.ndarray,
    aircraft: FixedWing,
    guidance: Guidance,
    wind: np.ndarray,
    h: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One integration sub-step of ``h`` seconds for fleets of shape ``(..., n)``.

    ``xyz`` (..., n, 3), ``psi`` and ``v`` (..., n): positions (m), air
    headings (rad), airspeeds (m/s); ``centre`` (..., 2), ``radius`` and
    ``altitude`` (...) and ``phases`` (..., n): the orbit of each fleet (m,
    rad). Returns the new positions, headings, airspeeds, the heading command
    (the next sub-step's ``prev_cmd``) and the 3-D length of the step (m).
    """
    n = psi.shape[-1]
    calm = not wind.any()
    rel = xyz[..., :2] - centre[..., None, :]
    g = field_direction(rel, radius[..., None])
    if n > 1:  # a UAV far ahead aims at zero ground speed, never at a negative one
        v_ground = aircraft.airspeed_mps * np.maximum(
            1 - guidance.k_phase * phase_errors(rel, phases), 0.0
        )
        gx, gy = v_ground * g[..., 0] - wind[0], v_ground * g[..., 1] - wind[1]
        v = np.minimum(np.maximum(np.sqrt(gx * gx + gy * gy), aircraft.v_min), aircraft.v_max)
    # without wind the air heading is the field's direction itself
    cmd = np.arctan2(g[..., 1], g[..., 0]) if calm else wind_corrected_heading(g, v, wind)
    climb = guidance.k_altitude * (altitude[..., None] - xyz[..., 2])
    return _arc(xyz, psi, v, cmd, prev_cmd, climb, aircraft, guidance, wind, h)


def _follow_step(
    xyz: np.ndarray,
    psi: np.ndarray,
    v: np.ndarray,
    prev_cmd: np.ndarray | None,
    ref_xyz: np.ndarray,
    ref_vel: np.ndarray,
    aircraft: FixedWing,
    guidance: Guidance,
    wind: np.ndarray,
    h: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One path-following sub-step of ``h`` seconds (module docstring) for a fleet ``(n,)``.

    ``ref_xyz`` and ``ref_vel`` (n, 3): each UAV's planned position (m) and velocity (m/s)
    at the start of the sub-step. Returns what :func:`_arc` returns.
    """
    err = ref_xyz - xyz
    gx = ref_vel[:, 0] + guidance.k_path * err[:, 0] - wind[0]
    gy = ref_vel[:, 1] + guidance.k_path * err[:, 1] - wind[1]
    speed = np.sqrt(gx * gx + gy * gy)
    v = np.minimum(np.maximum(speed, aircraft.v_min), aircraft.v_max)
    cmd = np.where(speed > 1e-9, np.arctan2(gy, gx), psi)
    climb = ref_vel[:, 2] + guidance.k_altitude * err[:, 2]
    return _arc(xyz, psi, v, cmd, prev_cmd, climb, aircraft, guidance, wind, h)


def _arc(
    xyz: np.ndarray,
    psi: np.ndarray,
    v: np.ndarray,
    cmd: np.ndarray,
    prev_cmd: np.ndarray | None,
    climb: np.ndarray,
    aircraft: FixedWing,
    guidance: Guidance,
    wind: np.ndarray,
    h: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Turn towards the heading command ``cmd`` within the limits and fly one exact arc.

    The turn rate is the command's rate (from ``prev_cmd``) plus ``k_heading`` times the
    heading error, saturated at ``v / r_min``; the climb rate ``climb`` (m/s) is clipped to
    the climb limit. Returns the new positions, headings, the airspeeds ``v``, the command
    (the next sub-step's ``prev_cmd``) and the 3-D length of the step (m).
    """
    ff = 0.0 if prev_cmd is None else _wrap(cmd - prev_cmd) / h
    w_max = v / aircraft.min_turn_radius_m
    omega = np.minimum(np.maximum(ff + guidance.k_heading * _wrap(cmd - psi), -w_max), w_max)
    c = aircraft.climb_rate_mps
    climb = np.minimum(np.maximum(climb, -c), c)
    chord = v * h * np.sinc(omega * h / (2 * np.pi))
    mid = psi + 0.5 * omega * h
    dx = chord * np.cos(mid) + wind[0] * h
    dy = chord * np.sin(mid) + wind[1] * h
    dz = climb * h
    out = np.empty_like(xyz)
    out[..., 0] = xyz[..., 0] + dx
    out[..., 1] = xyz[..., 1] + dy
    out[..., 2] = xyz[..., 2] + dz
    return out, _wrap(psi + omega * h), v, cmd, np.sqrt(dx * dx + dy * dy + dz * dz)


#: Fleets up to this size integrate in the compiled kernel (:func:`_integrate`), whose
#: sums over the fleet add in the order numpy's do below eight terms; larger ones in numpy.
_KERNEL_MAX_UAVS = 7


def _integrate(
    xyz: np.ndarray,
    psi: np.ndarray,
    v: np.ndarray,
    dist: np.ndarray,
    centres: np.ndarray,
    radius: np.ndarray,
    altitude: np.ndarray,
    phases: np.ndarray,
    per_seg: int,
    aircraft: FixedWing,
    guidance: Guidance,
    wind: np.ndarray,
    h: float,
    substeps: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fly ``F`` fleets through ``K`` segments of ``per_seg`` logged steps of ``substeps``
    sub-steps of ``h`` seconds (the guidance's feed-forward restarting at each segment).

    ``xyz`` (F, n, 3), ``psi``, ``v``, ``dist`` (F, n) are updated in place;
    ``centres`` (F, K, 2), ``radius``, ``altitude`` (F,), ``phases`` (F, n):
    the orbit of each fleet in each segment. Returns the logs (F, K * per_seg,
    n, 3) of positions and (F, K * per_seg, n) of headings and airspeeds. The
    compiled kernel makes the float64 operations of :func:`_advance` in the
    same order (the same bits; ``tests/test_closedloop.py``); fleets of more
    than :data:`_KERNEL_MAX_UAVS` use :func:`_advance` itself.
    """
    f, n = psi.shape
    k = centres.shape[1]
    log_xyz = np.empty((f, k * per_seg, n, 3))
    log_psi, log_v = np.empty((f, k * per_seg, n)), np.empty((f, k * per_seg, n))
    if n <= _KERNEL_MAX_UAVS:
        limits = np.array(
            [
                aircraft.airspeed_mps, aircraft.v_min, aircraft.v_max, aircraft.min_turn_radius_m,
                aircraft.climb_rate_mps, guidance.k_phase, guidance.k_heading,
                guidance.k_altitude,
            ]
        )  # fmt: skip
        _fly_kernel(
            xyz, psi, v, dist, np.ascontiguousarray(centres, dtype=float), radius, altitude,
            phases, per_seg, substeps, h, limits, wind, bool(wind.any()), log_xyz, log_psi, log_v,
        )  # fmt: skip
        return log_xyz, log_psi, log_v
    for seg in range(k):
        prev_cmd = None
        for j in range(per_seg):
            for _ in range(substeps):
                new, psi[:], v[:], prev_cmd, step = _advance(
                    xyz, psi, v, prev_cmd, centres[:, seg], radius, altitude, phases, aircraft,
                    guidance, wind, h,
                )  # fmt: skip
                xyz[:] = new
                dist += step
            i = seg * per_seg + j
            log_xyz[:, i], log_psi[:, i], log_v[:, i] = xyz, psi, v
    return log_xyz, log_psi, log_v


@njit(cache=True, nogil=True, error_model="numpy")
def _wrap1(a):  # pragma: no cover - compiled
    """:func:`_wrap` of one angle: ``pi - mod(pi - a, 2 pi)`` with numpy's float modulo."""
    b = 2 * np.pi
    x = np.pi - a
    m = np.fmod(x, b)
    if m != 0.0:
        if (m < 0.0) != (b < 0.0):
            m += b
    else:
        m = np.copysign(0.0, b)
    return np.pi - m


@njit(cache=True, nogil=True, error_model="numpy")
def _max(a, b):  # pragma: no cover - compiled
    """``np.maximum`` of two floats (NaN propagates)."""
    return a if (a >= b or a != a) else b


@njit(cache=True, nogil=True, error_model="numpy")
def _min(a, b):  # pragma: no cover - compiled
    """``np.minimum`` of two floats (NaN propagates)."""
    return a if (a <= b or a != a) else b


@njit(cache=True, nogil=True, error_model="numpy")
def _fly_kernel(  # pragma: no cover - compiled
    xyz, psi, v, dist, centres, radius, altitude, phases, per_seg, substeps, h, limits, wind,
    windy, log_xyz, log_psi, log_v,
):  # fmt: skip
    """The loops of :func:`_integrate`, one UAV at a time, as :func:`_advance` computes."""
    speed, v_min, v_max, r_turn, climb_max, k_phase, k_heading, k_alt = limits
    wx, wy = wind[0], wind[1]
    nf, n = psi.shape
    g0, g1 = np.empty(n), np.empty(n)
    ang, cmd, prev = np.empty(n), np.empty(n), np.empty(n)
    for f in range(nf):
        rd, alt = radius[f], altitude[f]
        for seg in range(centres.shape[1]):
            cx, cy = centres[f, seg, 0], centres[f, seg, 1]
            have_prev = False
            for j in range(per_seg):
                for _ in range(substeps):
                    for i in range(n):  # the guidance field (field_direction)
                        x = xyz[f, i, 0] - cx
                        y = xyz[f, i, 1] - cy
                        r2 = x * x + y * y
                        r = np.sqrt(r2)
                        if r == 0:
                            g0[i], g1[i] = 1.0, 0.0
                        else:
                            den = r * (r2 + rd * rd)
                            g0[i] = -(x * (r2 - rd * rd) + y * 2.0 * r * rd) / den
                            g1[i] = -(y * (r2 - rd * rd) - x * 2.0 * r * rd) / den
                        ang[i] = np.arctan2(y, x) - phases[f, i]
                    if n > 1:  # phase keeping (phase_errors)
                        s, c = np.sin(ang[0]), np.cos(ang[0])
                        for i in range(1, n):
                            s += np.sin(ang[i])
                            c += np.cos(ang[i])
                        ref = np.arctan2(s, c)
                        for i in range(n):
                            vg = speed * _max(1 - k_phase * _wrap1(ang[i] - ref), 0.0)
                            gx, gy = vg * g0[i] - wx, vg * g1[i] - wy
                            v[f, i] = _min(_max(np.sqrt(gx * gx + gy * gy), v_min), v_max)
                    for i in range(n):
                        if windy:  # wind_corrected_heading
                            w_along = g0[i] * wx + g1[i] * wy
                            cx0, cx1 = wx - w_along * g0[i], wy - w_along * g1[i]
                            vi = v[f, i]
                            along = np.sqrt(_max(vi * vi - (cx0 * cx0 + cx1 * cx1), 0.0))
                            cmd_i = np.arctan2(along * g1[i] - cx1, along * g0[i] - cx0)
                        else:
                            cmd_i = np.arctan2(g1[i], g0[i])
                        ff = _wrap1(cmd_i - prev[i]) / h if have_prev else 0.0
                        prev[i] = cmd_i
                        cmd[i] = cmd_i
                        w_max = v[f, i] / r_turn
                        omega = _min(
                            _max(ff + k_heading * _wrap1(cmd_i - psi[f, i]), -w_max), w_max
                        )
                        climb = _min(_max(k_alt * (alt - xyz[f, i, 2]), -climb_max), climb_max)
                        u = omega * h / (2 * np.pi)
                        u = np.pi * (u if u != 0 else 1.0e-20)
                        chord = v[f, i] * h * (np.sin(u) / u)
                        mid = psi[f, i] + 0.5 * omega * h
                        dx = chord * np.cos(mid) + wx * h
                        dy = chord * np.sin(mid) + wy * h
                        dz = climb * h
                        xyz[f, i, 0] += dx
                        xyz[f, i, 1] += dy
                        xyz[f, i, 2] += dz
                        psi[f, i] = _wrap1(psi[f, i] + omega * h)
                        dist[f, i] += np.sqrt(dx * dx + dy * dy + dz * dz)
                    have_prev = True
                at = seg * per_seg + j
                for i in range(n):
                    log_xyz[f, at, i, 0] = xyz[f, i, 0]
                    log_xyz[f, at, i, 1] = xyz[f, i, 1]
                    log_xyz[f, at, i, 2] = xyz[f, i, 2]
                    log_psi[f, at, i] = psi[f, i]
                    log_v[f, at, i] = v[f, i]


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped into (-pi, pi] (rad)."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)
