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

from geotrack.config import DEFAULT_AIRSPEED_MPS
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
    min_turn_radius_m: float = 100.0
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


def field_direction(rel_xy: np.ndarray, radius_m: float) -> np.ndarray:
    """Unit desired ground-velocity directions (N, 2) of the Lyapunov guidance field.

    Parameters
    ----------
    rel_xy : ndarray (N, 2)
        Positions relative to the orbit centre (m).
    radius_m : float
        Standoff radius ``r_d`` (m).

    Returns
    -------
    ndarray (N, 2)
        ``g / |g|`` of Frew et al. (2008): inward far away, counter-clockwise
        tangent on the circle; ``(1, 0)`` at the centre itself.
    """
    x, y = rel_xy[:, 0], rel_xy[:, 1]
    r2 = x * x + y * y
    r = np.sqrt(r2)
    rd = float(radius_m)
    den = np.where(r > 0, r * (r2 + rd * rd), 1.0)
    gx = -(x * (r2 - rd * rd) + y * 2.0 * r * rd) / den
    gy = -(y * (r2 - rd * rd) - x * 2.0 * r * rd) / den
    return np.column_stack([np.where(r > 0, gx, 1.0), np.where(r > 0, gy, 0.0)])


def wind_corrected_heading(
    direction: np.ndarray, airspeed_mps: np.ndarray, wind_xy: np.ndarray
) -> np.ndarray:
    """Air headings (rad) whose air velocity plus the wind points along ``direction``.

    Parameters
    ----------
    direction : ndarray (N, 2)
        Unit desired ground-track directions.
    airspeed_mps : ndarray (N,)
        Airspeeds (m/s); must exceed the wind's cross-track component.
    wind_xy : ndarray (2,)
        Steady wind (m/s, east and north components: where the air moves to).
    """
    w_along = direction @ wind_xy
    w_cross = wind_xy[None, :] - w_along[:, None] * direction
    along = np.sqrt(np.maximum(airspeed_mps**2 - np.einsum("ij,ij->i", w_cross, w_cross), 0.0))
    air = along[:, None] * direction - w_cross
    return np.arctan2(air[:, 1], air[:, 0])


def phase_errors(rel_xy: np.ndarray, phases_rad: np.ndarray) -> np.ndarray:
    """Phase errors of each UAV against the fleet's consensus.

    Parameters
    ----------
    rel_xy : ndarray (n, 2)
        UAV positions relative to the orbit centre (m).
    phases_rad : ndarray (n,)
        Planned separation angles (rad).

    Returns
    -------
    ndarray (n,)
        ``angle_i - phases_rad[i]`` minus their circular mean (the consensus
        phase), wrapped into (-pi, pi] (rad); positive = ahead.
    """
    ang = np.arctan2(rel_xy[:, 1], rel_xy[:, 0]) - phases_rad
    ref = np.angle(np.exp(1j * ang).mean())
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
    wind = np.asarray(wind_xy, dtype=float)
    if np.hypot(*wind) >= aircraft.v_min:
        raise InputError(
            f"wind {np.hypot(*wind):.1f} m/s is not slower than the minimum airspeed "
            f"{aircraft.v_min:.1f} m/s"
        )
    m = int(round(duration_s / dt_s))
    h = dt_s / substeps
    n = len(state.heading_rad)
    xyz, psi = state.xyz.copy(), state.heading_rad.copy()
    v, dist = state.airspeed_mps.copy(), state.distance_m.copy()
    log_xyz, log_psi, log_v = np.empty((m, n, 3)), np.empty((m, n)), np.empty((m, n))
    prev_cmd = None
    for k in range(m):
        for _ in range(substeps):
            rel = xyz[:, :2] - orbit.centre_xy
            g = field_direction(rel, orbit.radius_m)
            if n > 1:  # a UAV far ahead aims at zero ground speed, never at a negative one
                v_ground = aircraft.airspeed_mps * np.maximum(
                    1 - guidance.k_phase * phase_errors(rel, orbit.phases_rad), 0.0
                )
                v = np.clip(
                    np.hypot(*(v_ground[:, None] * g - wind).T), aircraft.v_min, aircraft.v_max
                )
            cmd = wind_corrected_heading(g, v, wind)
            ff = 0.0 if prev_cmd is None else _wrap(cmd - prev_cmd) / h
            prev_cmd = cmd
            w_max = v / aircraft.min_turn_radius_m
            omega = np.clip(ff + guidance.k_heading * _wrap(cmd - psi), -w_max, w_max)
            climb = np.clip(
                guidance.k_altitude * (orbit.altitude_m - xyz[:, 2]),
                -aircraft.climb_rate_mps,
                aircraft.climb_rate_mps,
            )
            chord = v * h * np.sinc(omega * h / (2 * np.pi))
            mid = psi + 0.5 * omega * h
            step = np.column_stack(
                [chord * np.cos(mid) + wind[0] * h, chord * np.sin(mid) + wind[1] * h, climb * h]
            )
            xyz += step
            dist += np.sqrt(np.einsum("ij,ij->i", step, step))
            psi = _wrap(psi + omega * h)
        log_xyz[k], log_psi[k], log_v[k] = xyz, psi, v
    times = t0_s + dt_s * np.arange(1, m + 1)
    return FlightState(xyz, psi, v, dist), FlightLog(times, log_xyz, log_psi, log_v)


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped into (-pi, pi] (rad)."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)
