"""One circular orbit shared by ``n`` UAVs (:class:`Orbit`), and the circle formula itself.

Every circle of geotrack — the planner's candidate orbits, clearance check
points, waypoints of a visibility map, the lines of ``orbits.geojson`` and
``plan.kml``, where the fleet starts flying — comes from :func:`circle_xyz`.

Angles are in radians, counter-clockwise from east (docs/architecture.md § Frames). UAV
``i`` sits at orbit angle ``theta + phases_rad[i]`` when UAV 0 is at
``theta``. ``direction`` says which way the UAVs travel: ``"ccw"`` (the
planner's orbits, and the only direction the closed loop's guidance flies)
or ``"cw"``; waypoints are listed in the order they are flown.

Heights: ``altitude_m`` is above mean sea level (the DEM's vertical datum;
above the flat ground z = 0 without a DEM). :func:`altitude_amsl` is the one
conversion from a height above the ground.

>>> import numpy as np
>>> orbit = Orbit(np.array([100.0, 200.0]), 50.0, 120.0, phases_rad=np.radians([0.0, 90.0]))
>>> orbit.uav_positions(0.0).round(6).tolist()
[[150.0, 200.0, 120.0], [100.0, 250.0, 120.0]]
>>> orbit.waypoints(4).shape  # (waypoints of UAV 0, UAVs, xyz)
(4, 2, 3)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from geotrack.config import ALTITUDE_REFS, AltitudeRef
from geotrack.errors import InputError

if TYPE_CHECKING:
    from geotrack.world import World

Direction = Literal["ccw", "cw"]
DIRECTIONS: tuple[Direction, ...] = get_args(Direction)
#: Fewest points of a :meth:`Orbit.ring`.
MIN_RING_POINTS = 8
#: Closest (m) two UAVs may come at one altitude: the missions' warning between the UAVs
#: of one orbit, and the separation between the orbits of a several-target plan's groups.
MIN_SEPARATION_M = 50.0


def circle_xyz(
    centres: ArrayLike, radii: ArrayLike, angles: ArrayLike, altitude_m: ArrayLike
) -> np.ndarray:
    """Points at given angles on ``M`` horizontal circles, in one vectorised pass.

    Parameters
    ----------
    centres : array_like (M, 2) or (2,)
        Circle centres (m).
    radii : array_like (M,) or scalar
        Radii (m).
    angles : array_like (A,) or (M, A)
        Angles (rad, counter-clockwise from east): the same for every circle,
        or one row per circle.
    altitude_m : array_like, scalar or (M, 1) / (M, A)
        Height of the points (m), broadcast against ``(M, A)``.

    Returns
    -------
    ndarray (M, A, 3)
        ``(cx + r cos a, cy + r sin a, altitude)`` (m).
    """
    c = np.asarray(centres, dtype=float).reshape(-1, 2)
    r = np.broadcast_to(np.asarray(radii, dtype=float).reshape(-1), (len(c),))[:, None]
    a = np.asarray(angles, dtype=float)
    x = c[:, :1] + r * np.cos(a)
    y = c[:, 1:] + r * np.sin(a)
    z = np.broadcast_to(np.asarray(altitude_m, dtype=float), x.shape)
    return np.stack([x, y, z], axis=-1)


def ring_points(radius_m: float, step_m: float) -> int:
    """How many evenly spaced points put every point of a circle within ``step_m`` of the next.

    Parameters
    ----------
    radius_m : float
        Circle radius (m).
    step_m : float
        Largest spacing (m) along the circle.

    Returns
    -------
    int
        ``max(8, ceil(2 pi r / step))``.
    """
    return max(MIN_RING_POINTS, math.ceil(2.0 * np.pi * float(radius_m) / step_m))


def altitude_amsl(
    world: World, xy: ArrayLike, altitude_m: float, altitude_ref: AltitudeRef
) -> float:
    """An altitude above mean sea level (m) from one above the ground at ``xy`` or above MSL.

    Parameters
    ----------
    world : World
        Gives the ground height (``world.ground_z``, m AMSL; 0 without a DEM).
    xy : array_like (2,)
        Where the ground is measured (m, World CRS): the target or the centre.
    altitude_m : float
        The altitude (m).
    altitude_ref : {"agl", "amsl"}
        ``"agl"``: ``altitude_m`` is above the ground at ``xy``; ``"amsl"``:
        above mean sea level already.

    Returns
    -------
    float
        Altitude AMSL (m).

    Raises
    ------
    InputError
        ``altitude_ref`` unknown, or ``"agl"`` at a point without ground
        height (outside the DEM).
    """
    if altitude_ref not in ALTITUDE_REFS:
        choices = ", ".join(ALTITUDE_REFS)
        raise InputError(f"altitude_ref must be one of {choices}, got {altitude_ref!r}")
    if altitude_ref == "amsl":
        return float(altitude_m)
    x, y = (float(v) for v in np.asarray(xy, dtype=float).reshape(2))
    ground = float(np.asarray(world.ground_z(np.array([x]), np.array([y])))[0])
    if not math.isfinite(ground):
        raise InputError(
            f"({x:.1f}, {y:.1f}) is outside the DEM: no ground to measure an altitude above"
        )
    return ground + float(altitude_m)


def even_shifts(n_uavs: int, n_theta: int) -> np.ndarray:
    """Waypoint shifts of ``n_uavs`` UAVs evenly spaced on an ``n_theta``-waypoint orbit.

    Parameters
    ----------
    n_uavs : int
        Number of UAVs (>= 1).
    n_theta : int
        Waypoints of the orbit.

    Returns
    -------
    ndarray (n_uavs,) of int
        ``floor(i * n_theta / n_uavs)``: phases of exactly ``360° / n_uavs``
        when ``n_uavs`` divides ``n_theta``, else the waypoints just before.
    """
    return (np.arange(int(n_uavs)) * int(n_theta)) // int(n_uavs)


@dataclass(frozen=True)
class Orbit:
    """A circle flown by ``n`` UAVs at fixed separation angles.

    Parameters
    ----------
    centre_xy : array_like (2,)
        Centre (m, World CRS).
    radius_m : float
        Radius (m), >= 0.
    altitude_m : float
        Altitude above mean sea level (m).
    phases_rad : array_like (n_uavs,)
        Separation angles (rad): UAV ``i`` is at ``theta + phases_rad[i]``
        when UAV 0 is at ``theta``; normally ``phases_rad[0] == 0``.
    direction : {"ccw", "cw"}
        Direction of travel seen from above.

    Raises
    ------
    InputError
        A non-finite value, a negative radius, no UAV, or an unknown direction.

    Examples
    --------
    Three UAVs 120 degrees apart; their positions at UAV 0's first waypoint:

    >>> orbit = Orbit(np.zeros(2), 100.0, 150.0, np.radians([0.0, 120.0, 240.0]))
    >>> orbit.waypoints(36)[0].round(1).tolist()
    [[100.0, 0.0, 150.0], [-50.0, 86.6, 150.0], [-50.0, -86.6, 150.0]]
    >>> closed = orbit.outline(5)  # a closed polyline: its first vertex is its last
    >>> len(orbit.ring(step_m=2.0)), bool(np.allclose(closed[0], closed[-1]))
    (315, True)
    """

    centre_xy: np.ndarray
    radius_m: float
    altitude_m: float
    phases_rad: np.ndarray = field(default_factory=lambda: np.zeros(1))
    direction: Direction = "ccw"

    def __post_init__(self) -> None:
        centre = np.asarray(self.centre_xy, dtype=float).reshape(-1)
        phases = np.asarray(self.phases_rad, dtype=float).reshape(-1)
        if centre.shape != (2,) or not np.isfinite(centre).all():
            raise InputError(f"orbit centre must be finite (x, y) metres, got {self.centre_xy!r}")
        if not (math.isfinite(self.radius_m) and self.radius_m >= 0):
            raise InputError(f"orbit radius must be a non-negative number, got {self.radius_m} m")
        if not math.isfinite(self.altitude_m):
            raise InputError(f"orbit altitude must be finite, got {self.altitude_m} m")
        if len(phases) == 0:
            raise InputError("an orbit needs at least one UAV (phases_rad is empty)")
        if not np.isfinite(phases).all():
            raise InputError(f"orbit phases must be finite, got {phases.tolist()} rad")
        if self.direction not in DIRECTIONS:
            raise InputError(f"orbit direction must be 'ccw' or 'cw', got {self.direction!r}")
        object.__setattr__(self, "centre_xy", centre)
        object.__setattr__(self, "radius_m", float(self.radius_m))
        object.__setattr__(self, "altitude_m", float(self.altitude_m))
        object.__setattr__(self, "phases_rad", phases)

    @classmethod
    def from_agl(
        cls,
        world: World,
        centre_xy: ArrayLike,
        radius_m: float,
        height_m: float,
        phases_rad: ArrayLike = (0.0,),
        *,
        ground_xy: ArrayLike | None = None,
        direction: Direction = "ccw",
    ) -> Orbit:
        """The orbit ``height_m`` above the ground at ``ground_xy`` (default: the centre).

        Parameters
        ----------
        world : World
            Gives the ground height (:func:`altitude_amsl`).
        centre_xy : array_like (2,)
            Centre (m, World CRS).
        radius_m : float
            Radius (m).
        height_m : float
            Height above the ground (m).
        phases_rad : array_like (n_uavs,)
            Separation angles (rad).
        ground_xy : array_like (2,), optional
            Where the ground is measured (m), e.g. the target; default the centre.
        direction : {"ccw", "cw"}
            Direction of travel.

        Returns
        -------
        Orbit
            With ``altitude_m`` above mean sea level.
        """
        at = centre_xy if ground_xy is None else ground_xy
        altitude = altitude_amsl(world, at, height_m, "agl")
        phases = np.asarray(phases_rad, dtype=float)
        return cls(np.asarray(centre_xy, dtype=float), radius_m, altitude, phases, direction)

    @classmethod
    def initial(
        cls, target_xy: ArrayLike, radius_m: float, altitude_m: float, n_uavs: int, n_theta: int
    ) -> Orbit:
        """The initial orbit of every method: centred on the target, UAVs evenly spaced.

        Parameters
        ----------
        target_xy : array_like (2,)
            The target (m, World CRS): the centre.
        radius_m : float
            The configured radius (m).
        altitude_m : float
            The configured altitude (m AMSL).
        n_uavs : int
            Number of UAVs.
        n_theta : int
            Waypoints of the orbit: the phases are :func:`even_shifts` on them.

        Returns
        -------
        Orbit
            Counter-clockwise, phases ``2 pi even_shifts(n_uavs, n_theta) / n_theta``.
        """
        phases = 2.0 * np.pi * even_shifts(n_uavs, n_theta) / int(n_theta)
        return cls(np.asarray(target_xy, dtype=float), radius_m, altitude_m, phases)

    @property
    def n_uavs(self) -> int:
        """Number of UAVs on the orbit."""
        return len(self.phases_rad)

    @property
    def sense(self) -> float:
        """+1 for counter-clockwise travel, -1 for clockwise."""
        return 1.0 if self.direction == "ccw" else -1.0

    def replace(self, **changes: object) -> Orbit:
        """A copy with some fields changed."""
        return replace(self, **changes)  # type: ignore[arg-type]

    def angles(self, n_theta: int) -> np.ndarray:
        """Orbit angles (rad) of UAV 0's ``n_theta`` waypoints, evenly spaced from east.

        Parameters
        ----------
        n_theta : int
            Number of waypoints (>= 1).

        Returns
        -------
        ndarray (n_theta,)
            ``2 pi k / n_theta`` in the order flown (negated for ``"cw"``).
        """
        if n_theta < 1:
            raise InputError(f"n_theta must be at least 1, got {n_theta}")
        theta = 2.0 * np.pi * np.arange(n_theta) / n_theta
        return theta if self.direction == "ccw" else -theta

    def uav_positions(self, theta: ArrayLike) -> np.ndarray:
        """Every UAV's position when UAV 0 is at orbit angle(s) ``theta``.

        Parameters
        ----------
        theta : float or array_like (T,)
            Orbit angle(s) of UAV 0 (rad).

        Returns
        -------
        ndarray (n_uavs, 3) for a scalar, (T, n_uavs, 3) for an array
            Positions (m; z = ``altitude_m``).
        """
        t = np.asarray(theta, dtype=float)
        ang = t.reshape(-1, 1) + self.phases_rad
        xyz = circle_xyz(self.centre_xy, self.radius_m, ang.ravel(), self.altitude_m)[0]
        xyz = xyz.reshape(*ang.shape, 3)
        return xyz[0] if t.ndim == 0 else xyz.reshape(*t.shape, self.n_uavs, 3)

    def waypoints(self, n_theta: int) -> np.ndarray:
        """Every UAV's position at each of UAV 0's ``n_theta`` waypoints.

        Parameters
        ----------
        n_theta : int
            Waypoints of UAV 0 (:meth:`angles`).

        Returns
        -------
        ndarray (n_theta, n_uavs, 3)
            ``[k, i]`` is UAV ``i`` when UAV 0 is at waypoint ``k`` (m).
        """
        return self.uav_positions(self.angles(n_theta))

    def ring(self, step_m: float) -> np.ndarray:
        """Points around the circle, each within ``step_m`` of the next (not closed).

        Parameters
        ----------
        step_m : float
            Largest spacing (m) along the circle (:func:`ring_points`).

        Returns
        -------
        ndarray (P, 3)
            Points from angle 0 counter-clockwise, at the orbit altitude (m).
        """
        p = ring_points(self.radius_m, step_m)
        ang = 2.0 * np.pi * np.arange(p) / p
        return circle_xyz(self.centre_xy, self.radius_m, ang, self.altitude_m)[0]

    def outline(self, n_vertices: int = 181, start_rad: float = 0.0) -> np.ndarray:
        """The circle as a closed polyline (first vertex == last), for maps and exports.

        Parameters
        ----------
        n_vertices : int
            Vertices, the closing one included (181 = every 2 degrees).
        start_rad : float
            Angle of the first vertex (rad), e.g. a UAV's phase.

        Returns
        -------
        ndarray (n_vertices, 3)
            Vertices counter-clockwise from ``start_rad`` at the orbit altitude (m).
        """
        ang = start_rad + np.linspace(0.0, 2.0 * np.pi, n_vertices)
        return circle_xyz(self.centre_xy, self.radius_m, ang, self.altitude_m)[0]

    def plan_fields(self) -> dict:
        """This orbit's part of ``plan.json`` (the centre's lon/lat are the Plan's).

        Returns
        -------
        dict
            ``radius_m``, ``altitude_m`` (AMSL), ``phases_deg``, ``direction``.
        """
        return {
            "radius_m": float(self.radius_m),
            "altitude_m": float(self.altitude_m),
            "phases_deg": [float(np.degrees(p)) for p in self.phases_rad],
            "direction": self.direction,
        }

    @classmethod
    def from_plan_document(cls, doc: dict, name: str = "plan") -> Orbit:
        """The orbit of a ``plan.json`` document, in the plan's CRS.

        Parameters
        ----------
        doc : dict
            A plan document (keys ``centre`` {x, y}, ``radius_m``,
            ``altitude_m``, ``phases_deg``; ``direction`` optional, default
            ``"ccw"``).
        name : str
            The document's source, for messages.

        Returns
        -------
        Orbit

        Raises
        ------
        InputError
            When the values are missing or not numbers.
        """
        try:
            return cls(
                np.array([doc["centre"]["x"], doc["centre"]["y"]], dtype=float),
                float(doc["radius_m"]),
                float(doc["altitude_m"]),
                np.radians(np.asarray(doc["phases_deg"], dtype=float).reshape(-1)),
                doc.get("direction", "ccw"),
            )
        except InputError as exc:
            raise InputError(f"{name}: {exc}") from None
        except (AttributeError, KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{name}: orbit values are not numbers ({exc})") from None
