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

import numpy as np

from geotrack.config import DEFAULT_AIRSPEED_MPS, DEFAULT_TURN_RADIUS_M
from geotrack.errors import InputError
from geotrack.limits import MAX_AIRSPEED_MPS, MAX_RADIUS_M, check_number
from geotrack.orbit import Orbit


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
    """

    k_heading: float = 2.0
    k_phase: float = 1.0
    k_altitude: float = 0.5

    def __post_init__(self) -> None:
        for name in ("k_heading", "k_phase", "k_altitude"):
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


def fly(
    state: FlightState,
    orbit: Orbit,
    duration_s: float,
    aircraft: FixedWing,
    *,
    guidance: Guidance = Guidance(),
    wind_xy: np.ndarray | tuple[float, float] = (0.0, 0.0),
    dt_s: float = 0.5,
    substeps: int = 5,
    t0_s: float = 0.0,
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
    guidance : Guidance
        Gains.
    wind_xy : array (2,)
        Steady wind (m/s, east, north).
    dt_s : float
        Logging step (s).
    substeps : int
        Integration sub-steps per ``dt_s``.
    t0_s : float
        Time of ``state`` (s), used to stamp the log.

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
    wind = _check_wind(wind_xy, aircraft)
    m = int(round(duration_s / dt_s))
    h = dt_s / substeps
    n = len(state.heading_rad)
    xyz, psi = state.xyz.copy(), state.heading_rad.copy()
    v, dist = state.airspeed_mps.copy(), state.distance_m.copy()
    centre, radius = np.asarray(orbit.centre_xy, float), np.asarray(orbit.radius_m, float)
    altitude, phases = np.asarray(orbit.altitude_m, float), np.asarray(orbit.phases_rad, float)
    log_xyz, log_psi, log_v = np.empty((m, n, 3)), np.empty((m, n)), np.empty((m, n))
    prev_cmd = None
    for k in range(m):
        for _ in range(substeps):
            xyz, psi, v, prev_cmd, step = _advance(
                xyz, psi, v, prev_cmd, centre, radius, altitude, phases, aircraft, guidance, wind, h
            )
            dist += step
        log_xyz[k], log_psi[k], log_v[k] = xyz, psi, v
    times = t0_s + dt_s * np.arange(1, m + 1)
    return FlightState(xyz, psi, v, dist), FlightLog(times, log_xyz, log_psi, log_v)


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
    radius, altitude = np.asarray(radii_m, float), np.asarray(altitudes_m, float)
    phases = np.asarray(phases_rad, float)
    out = np.empty((n_fut, n_seg * per_seg, *state.xyz.shape))
    for k in range(n_seg):
        prev_cmd = None
        for j in range(per_seg):
            for _ in range(substeps):
                xyz, psi, v, prev_cmd, _ = _advance(
                    xyz, psi, v, prev_cmd, centres[:, k], radius, altitude, phases, aircraft,
                    guidance, wind, h,
                )  # fmt: skip
            out[:, k * per_seg + j] = xyz
    return out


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
    ff = 0.0 if prev_cmd is None else _wrap(cmd - prev_cmd) / h
    w_max = v / aircraft.min_turn_radius_m
    omega = np.minimum(np.maximum(ff + guidance.k_heading * _wrap(cmd - psi), -w_max), w_max)
    c = aircraft.climb_rate_mps
    climb = np.minimum(np.maximum(guidance.k_altitude * (altitude[..., None] - xyz[..., 2]), -c), c)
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


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped into (-pi, pi] (rad)."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)
