"""Loiter shapes: closed paths beyond the circle, flown by ``n`` UAVs phased by arc length.

The paper's UAVs fly a circle; its future work names "flight path shapes
other than circular". A :class:`Loop` is a closed horizontal path at one
altitude, placed by its centre and the orientation of its major axis
(``orientation_rad``, counter-clockwise from east), flown at constant speed:

- :class:`Circle`: the plan's :class:`~geotrack.orbit.Orbit` itself (every
  position is the orbit's, bit for bit);
- :class:`Ellipse`: semi-axes ``a >= b``; its curvature
  ``a b / (a^2 sin^2 t + b^2 cos^2 t)^(3/2)`` is largest, ``a / b^2``, at the
  ends of the major axis;
- :class:`Racetrack` (a stadium): two half circles of radius ``rho`` joined
  by two straights of length ``l``;
- :class:`FigureEight`: two circles ("lobes") of radius ``rho`` whose centres
  lie ``half_length - rho`` either side of the centre on the major axis,
  joined by the two straight lines through the centre tangent to both — the
  pattern PX4 flies for ``MAV_CMD_DO_FIGURE_EIGHT`` (major radius = the
  half-length, minor radius = ``rho``, major radius ``>= 2 rho``).

A shape is flyable by a fixed wing of minimum turn radius ``r`` when its
curvature never exceeds ``1 / r`` (:attr:`Loop.min_radius_of_curvature_m` ``>= r``).

Positions along a loop are given by the *loop angle* ``theta`` (rad): the
point at arc length ``s = theta L / (2 pi)`` from the loop's start, so that
equal angles are equal distances flown, as on the circle (where the loop
angle is the angle from east). UAV ``i`` sits at ``theta + phases_rad[i]``
when UAV 0 is at ``theta``: the UAVs are phased by arc length. The start
(``theta = 0``) is the end of the major axis on its positive side; the UAVs
travel counter-clockwise (the figure eight: its positive lobe
counter-clockwise, the other clockwise).

>>> loop = Racetrack(np.zeros(2), 120.0, np.pi / 2, arc_radius_m=100.0, straight_m=200.0)
>>> round(loop.length_m, 3), loop.half_length_m, loop.min_radius_of_curvature_m
(1028.319, 200.0, 100.0)
>>> loop.uav_positions(0.0).round(6).tolist()  # the north end of a north-south racetrack
[[0.0, 200.0, 120.0]]
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from geotrack.config import SHAPES, ShapeKind
from geotrack.errors import InputError
from geotrack.orbit import MIN_RING_POINTS, Orbit

#: Intervals of the table that maps an ellipse's arc length to its parameter.
ELLIPSE_TABLE = 8192
#: Arc-length tables kept (by semi-axes; 131 kB each).
ELLIPSE_TABLES_KEPT = 64
#: Relative tolerance of the flyability check (rounding of the optimiser's bounds).
CURVATURE_TOL = 1e-9


class Loop(ABC):
    """A closed loiter path at one altitude, flown by ``n_uavs`` UAVs phased by arc length.

    Subclasses are frozen dataclasses with the fields ``centre_xy`` (m, World
    CRS), ``altitude_m`` (m AMSL), ``orientation_rad`` (the major axis,
    counter-clockwise from east), ``phases_rad`` (loop-angle offsets of the
    UAVs, UAV 0 first) and their own dimensions (m).
    """

    kind: ClassVar[ShapeKind]
    #: The names of the shape's dimensions (m), its fields after the placement.
    sizes: ClassVar[tuple[str, ...]]
    centre_xy: np.ndarray
    altitude_m: float
    orientation_rad: float
    phases_rad: np.ndarray

    def _check_placement(self) -> None:
        """Normalise and check the fields every loop has, as an orbit's (InputError)."""
        try:  # the centre, altitude and phases of a loop are checked as an orbit's
            placed = Orbit(self.centre_xy, 0.0, self.altitude_m, self.phases_rad)
        except InputError as exc:
            raise InputError(f"{self.kind}: {exc}") from None
        if not math.isfinite(self.orientation_rad):
            raise InputError(f"{self.kind}: orientation must be finite, got {self.orientation_rad}")
        object.__setattr__(self, "centre_xy", placed.centre_xy)
        object.__setattr__(self, "altitude_m", placed.altitude_m)
        object.__setattr__(self, "orientation_rad", float(self.orientation_rad))
        object.__setattr__(self, "phases_rad", placed.phases_rad)

    @staticmethod
    def _check_sizes(kind: str, **sizes: float) -> None:
        """InputError unless every size (m) is finite and positive."""
        for name, value in sizes.items():
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{kind} {name} must be a positive number of metres, got {value}")

    # -- the shape, in its own frame (x along the major axis) --------------------------------

    @property
    @abstractmethod
    def length_m(self) -> float:
        """Length of the loop (m)."""

    @property
    @abstractmethod
    def half_length_m(self) -> float:
        """Farthest distance (m) of the loop's points from its centre."""

    @property
    @abstractmethod
    def min_radius_of_curvature_m(self) -> float:
        """Smallest radius of curvature (m) along the loop: its tightest turn."""

    @abstractmethod
    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (..., 2), heading (...) and signed curvature (...) at arc lengths ``s``
        in ``[0, length_m)``, in the shape's frame (m, rad, 1/m; curvature > 0 turning left)."""

    def dimensions(self) -> dict[str, float]:
        """The shape's own sizes (m, :attr:`sizes`), as ``plan.json`` ``shape`` records them."""
        return {name: float(getattr(self, name)) for name in self.sizes}

    # -- placed in the World ------------------------------------------------------------------

    @property
    def n_uavs(self) -> int:
        """Number of UAVs on the loop."""
        return len(self.phases_rad)

    def replace(self, **changes: object) -> Loop:
        """A copy with some fields changed."""
        return replace(self, **changes)  # type: ignore[type-var]

    def along(self, s: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, heading and curvature at arc lengths ``s`` (m, any, wrapped onto the loop).

        Returns
        -------
        xy : ndarray (..., 2)
            Positions (m, World CRS).
        heading : ndarray (...)
            Direction of travel (rad, counter-clockwise from east).
        curvature : ndarray (...)
            Signed curvature (1/m, positive turning left).
        """
        u = np.mod(np.asarray(s, dtype=float), self.length_m)
        xy, heading, curvature = self.local(u)
        c, si = math.cos(self.orientation_rad), math.sin(self.orientation_rad)
        world = np.empty_like(xy)
        world[..., 0] = self.centre_xy[0] + c * xy[..., 0] - si * xy[..., 1]
        world[..., 1] = self.centre_xy[1] + si * xy[..., 0] + c * xy[..., 1]
        return world, heading + self.orientation_rad, curvature

    def uav_positions(self, theta: ArrayLike) -> np.ndarray:
        """Every UAV's position when UAV 0 is at loop angle(s) ``theta`` (rad).

        Returns
        -------
        ndarray (n_uavs, 3) for a scalar, (T, n_uavs, 3) for an array
            Positions (m; z = ``altitude_m``).
        """
        ang = np.asarray(theta, dtype=float)[..., None] + self.phases_rad  # (..., n_uavs)
        xy = self.along(ang / (2.0 * np.pi) * self.length_m)[0]
        return np.concatenate([xy, np.full((*xy.shape[:-1], 1), self.altitude_m)], axis=-1)

    def waypoints(self, n_theta: int) -> np.ndarray:
        """Every UAV's position at each of UAV 0's ``n_theta`` waypoints, evenly spaced by arc
        length from the start, ``(n_theta, n_uavs, 3)`` (m)."""
        if n_theta < 1:
            raise InputError(f"n_theta must be at least 1, got {n_theta}")
        return self.uav_positions(2.0 * np.pi * np.arange(n_theta) / n_theta)

    def outline(self, n_vertices: int = 181, start_rad: float = 0.0) -> np.ndarray:
        """The loop as a closed polyline (first vertex == last), ``(n_vertices, 3)`` (m),
        in the order flown from loop angle ``start_rad``."""
        ang = start_rad + np.linspace(0.0, 2.0 * np.pi, n_vertices)
        xy = self.along(ang / (2.0 * np.pi) * self.length_m)[0]
        return np.column_stack([xy, np.full(len(xy), self.altitude_m)])

    def check_points(self, step_m: float) -> tuple[np.ndarray, float]:
        """Points along the whole loop at most ``step_m`` apart along it (not closed).

        Returns
        -------
        points : ndarray (P, 3)
            ``P = max(8, ceil(L / step_m))`` points evenly spaced by arc length (m).
        half_spacing_m : float
            Half their spacing along the loop, ``L / (2 P)``: every point of the
            loop is at most this far (along it, hence in space) from one of them.
        """
        p = max(MIN_RING_POINTS, math.ceil(self.length_m / step_m))
        xy = self.along(self.length_m * np.arange(p) / p)[0]
        return np.column_stack([xy, np.full(p, self.altitude_m)]), self.length_m / (2 * p)

    def to_path(
        self, t0_s: float, duration_s: float, airspeed_mps: float, dt_s: float, theta0: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """The fleet flying the loop at ``airspeed_mps``: times and positions of a flight path.

        The arguments of :class:`geotrack.closedloop.references.FlightPath`: UAV 0
        at loop angle ``theta0`` at ``t0_s``, every UAV moving along the loop at
        the airspeed (no wind), the others at their phases (by arc length).

        Parameters
        ----------
        t0_s : float
            Mission time of the first position (s).
        duration_s : float
            How long (s); the path has ``floor(duration / dt) + 1`` times (at least 2).
        airspeed_mps : float
            Speed along the loop (m/s, > 0).
        dt_s : float
            Time step (s, > 0).
        theta0 : float
            Loop angle of UAV 0 at ``t0_s`` (rad).

        Returns
        -------
        times_s : ndarray (T,)
            Strictly increasing times (s).
        xyz : ndarray (T, n_uavs, 3)
            Positions (m, World CRS; z AMSL).
        """
        if not (dt_s > 0 and airspeed_mps > 0 and duration_s >= 0):
            raise InputError("to_path needs dt_s > 0, airspeed_mps > 0 and duration_s >= 0")
        n = max(2, int(math.floor(duration_s / dt_s + 1e-9)) + 1)
        times = t0_s + dt_s * np.arange(n)
        theta = theta0 + 2.0 * np.pi * airspeed_mps * (times - t0_s) / self.length_m
        return times, self.uav_positions(theta)

    def plan_fields(self) -> dict:
        """This loop's part of ``plan.json`` (the centre's lon/lat are the Plan's).

        Returns
        -------
        dict
            ``radius_m`` (:attr:`half_length_m`: the circle around the centre that
            holds the loop), ``altitude_m``, ``phases_deg`` (loop angles),
            ``direction`` and ``shape``: ``kind``, ``orientation_deg``, the
            dimensions, ``length_m``, ``min_radius_of_curvature_m`` and
            ``phases_m`` (each UAV's offset along the loop from UAV 0).
        """
        return {
            "radius_m": float(self.half_length_m),
            "altitude_m": float(self.altitude_m),
            "phases_deg": [float(np.degrees(p)) for p in self.phases_rad],
            "direction": "ccw",
            "shape": self.shape_fields(),
        }

    def shape_fields(self) -> dict:
        """``plan.json`` ``shape``: what the loop is (see :meth:`plan_fields`)."""
        phases_m = np.mod(self.phases_rad, 2.0 * np.pi) / (2.0 * np.pi) * self.length_m
        return {
            "kind": self.kind,
            "orientation_deg": float(np.degrees(self.orientation_rad)),
            **{k: float(v) for k, v in self.dimensions().items()},
            "length_m": float(self.length_m),
            "min_radius_of_curvature_m": float(self.min_radius_of_curvature_m),
            "phases_m": [float(v) for v in phases_m],
        }

    def tags(self) -> dict[str, object]:
        """GeoTIFF tags describing the loop (m, degrees)."""
        return {
            "shape": self.kind,
            "centre_x": self.centre_xy[0],
            "centre_y": self.centre_xy[1],
            "orientation_deg": float(np.degrees(self.orientation_rad)),
            **self.dimensions(),
            "length_m": self.length_m,
            "altitude_m": self.altitude_m,
            "phases_deg": ",".join(f"{p:.3f}" for p in np.degrees(self.phases_rad)),
        }

    def describe(self, length: bool = True) -> str:
        """One phrase for summaries, e.g. ``"ellipse 440 x 320 m, length 1203 m"``."""
        text = f"{self.kind} {self.size_text()}"
        return f"{text}, length {self.length_m:.0f} m" if length else text

    @abstractmethod
    def size_text(self) -> str:
        """The dimensions in words (m), e.g. ``"440 x 320 m"``."""

    def check_flyable(self, turn_radius_m: float) -> None:
        """InputError when the loop turns more tightly than ``turn_radius_m`` (m) anywhere."""
        if self.min_radius_of_curvature_m < turn_radius_m * (1.0 - CURVATURE_TOL):
            raise InputError(
                f"the {self.kind} turns with a radius of {self.min_radius_of_curvature_m:.1f} m, "
                f"below the UAVs' turn radius {turn_radius_m:g} m: a fixed wing cannot fly it",
                params=("turn_radius_m",),
            )


@dataclass(frozen=True)
class Circle(Loop):
    """The circle: an :class:`~geotrack.orbit.Orbit` seen as a loop.

    Every position is the orbit's own (:meth:`Orbit.uav_positions`), so plans,
    maps and files of a circle are those of its orbit, bit for bit.
    """

    kind: ClassVar[ShapeKind] = "circle"
    sizes: ClassVar[tuple[str, ...]] = ("radius_m",)
    orbit: Orbit

    @property
    def centre_xy(self) -> np.ndarray:  # type: ignore[override]
        """Centre (m)."""
        return self.orbit.centre_xy

    @property
    def altitude_m(self) -> float:  # type: ignore[override]
        """Altitude (m AMSL)."""
        return self.orbit.altitude_m

    @property
    def orientation_rad(self) -> float:  # type: ignore[override]
        """0: the loop angle of a circle is the angle from east."""
        return 0.0

    @property
    def phases_rad(self) -> np.ndarray:  # type: ignore[override]
        """Phases of the UAVs (rad)."""
        return self.orbit.phases_rad

    @property
    def radius_m(self) -> float:
        """Radius (m)."""
        return self.orbit.radius_m

    def replace(self, **changes: object) -> Loop:
        """A copy with some of the orbit's fields changed."""
        return Circle(self.orbit.replace(**changes))

    @property
    def length_m(self) -> float:
        """``2 pi r`` (m)."""
        return 2.0 * np.pi * self.orbit.radius_m

    @property
    def half_length_m(self) -> float:
        """The radius (m)."""
        return self.orbit.radius_m

    @property
    def min_radius_of_curvature_m(self) -> float:
        """The radius (m)."""
        return self.orbit.radius_m

    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Counter-clockwise from east: angle ``s / r``."""
        r = self.orbit.radius_m
        ang = s / r
        xy = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=-1)
        return xy, ang + np.pi / 2, np.full(np.shape(s), 1.0 / r)

    def size_text(self) -> str:
        """The dimensions in words (m)."""
        return f"of radius {self.orbit.radius_m:.0f} m"

    def uav_positions(self, theta: ArrayLike) -> np.ndarray:
        """The orbit's :meth:`~geotrack.orbit.Orbit.uav_positions`."""
        return self.orbit.uav_positions(theta)

    def waypoints(self, n_theta: int) -> np.ndarray:
        """The orbit's :meth:`~geotrack.orbit.Orbit.waypoints`."""
        return self.orbit.waypoints(n_theta)

    def outline(self, n_vertices: int = 181, start_rad: float = 0.0) -> np.ndarray:
        """The orbit's :meth:`~geotrack.orbit.Orbit.outline`."""
        return self.orbit.outline(n_vertices, start_rad)

    def plan_fields(self) -> dict:
        """The orbit's fields (:meth:`~geotrack.orbit.Orbit.plan_fields`) and ``shape``:
        ``kind`` ``"circle"``, ``length_m``, ``min_radius_of_curvature_m``, ``phases_m``."""
        phases_m = np.mod(self.phases_rad, 2.0 * np.pi) * self.orbit.radius_m
        shape = {
            "kind": "circle",
            "length_m": float(self.length_m),
            "min_radius_of_curvature_m": float(self.orbit.radius_m),
            "phases_m": [float(v) for v in phases_m],
        }
        return {**self.orbit.plan_fields(), "shape": shape}

    def tags(self) -> dict[str, object]:
        """The tags of a circle's map: centre, radius, altitude, phases (as before shapes)."""
        o = self.orbit
        return {
            "centre_x": o.centre_xy[0],
            "centre_y": o.centre_xy[1],
            "radius_m": o.radius_m,
            "altitude_m": o.altitude_m,
            "phases_deg": ",".join(f"{p:.3f}" for p in np.degrees(o.phases_rad)),
        }


@dataclass(frozen=True)
class _Placed(Loop):
    """A loop's placement: centre (m), altitude (m AMSL), orientation (rad), phases (rad); the
    shapes add their sizes (keyword fields, m)."""

    centre_xy: np.ndarray
    altitude_m: float
    orientation_rad: float = 0.0
    phases_rad: np.ndarray = field(default_factory=lambda: np.zeros(1))


def _ellipse_speed(a: float, b: float, t: np.ndarray) -> np.ndarray:
    """``ds / dt`` (m/rad) of the ellipse of semi-axes ``a``, ``b`` (m) at parameters ``t``."""
    return np.hypot(a * np.sin(t), b * np.cos(t))


def _ellipse_simpson(a: float, b: float, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """Arc length (m) of that ellipse from ``t0`` to ``t1`` by Simpson's rule (short spans)."""
    mid = 0.5 * (t0 + t1)
    return (
        (t1 - t0)
        / 6.0
        * (_ellipse_speed(a, b, t0) + 4.0 * _ellipse_speed(a, b, mid) + _ellipse_speed(a, b, t1))
    )


@lru_cache(maxsize=ELLIPSE_TABLES_KEPT)
def _ellipse_table(a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Parameter ``t`` (rad) and arc length ``s(t)`` (m) of the ellipse of semi-axes ``a``,
    ``b`` (m) on :data:`ELLIPSE_TABLE` intervals (Simpson's rule on each: the speed is smooth
    and periodic); read-only, kept for the last :data:`ELLIPSE_TABLES_KEPT` semi-axes (a
    search moves a loop's centre and orientation more often than its sizes)."""
    t = np.linspace(0.0, 2.0 * np.pi, ELLIPSE_TABLE + 1)
    s = np.concatenate([[0.0], np.cumsum(_ellipse_simpson(a, b, t[:-1], t[1:]))])
    for v in (t, s):
        v.setflags(write=False)
    return t, s


@dataclass(frozen=True, kw_only=True)
class Ellipse(_Placed):
    """An ellipse of semi-axes ``semi_major_m >= semi_minor_m`` (m).

    Its smallest radius of curvature is ``b^2 / a``, at the ends of the major axis.

    Examples
    --------
    >>> e = Ellipse(np.zeros(2), 100.0, semi_major_m=200.0, semi_minor_m=150.0)
    >>> round(e.length_m, 3), e.min_radius_of_curvature_m  # 4 a E(1 - b^2 / a^2)
    (1105.175, 112.5)
    """

    kind: ClassVar[ShapeKind] = "ellipse"
    sizes: ClassVar[tuple[str, ...]] = ("semi_major_m", "semi_minor_m")
    semi_major_m: float
    semi_minor_m: float

    def __post_init__(self) -> None:
        self._check_placement()
        self._check_sizes(self.kind, semi_major_m=self.semi_major_m, semi_minor_m=self.semi_minor_m)
        if self.semi_minor_m > self.semi_major_m:
            raise InputError(
                f"ellipse: semi_minor_m ({self.semi_minor_m:g}) exceeds semi_major_m "
                f"({self.semi_major_m:g})"
            )

    def _speed(self, t: np.ndarray) -> np.ndarray:
        """``ds / dt`` (m/rad) at parameters ``t``."""
        return _ellipse_speed(self.semi_major_m, self.semi_minor_m, t)

    def _simpson(self, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
        """Arc length (m) from ``t0`` to ``t1`` by Simpson's rule (short, smooth spans)."""
        return _ellipse_simpson(self.semi_major_m, self.semi_minor_m, t0, t1)

    @cached_property
    def _table(self) -> tuple[np.ndarray, np.ndarray]:
        """Parameter ``t`` (rad) and arc length ``s(t)`` (m) on :data:`ELLIPSE_TABLE` intervals
        (:func:`_ellipse_table`, shared by the ellipses of the same semi-axes)."""
        return _ellipse_table(self.semi_major_m, self.semi_minor_m)

    def _parameter(self, s: np.ndarray) -> np.ndarray:
        """The parameter ``t`` of arc length ``s``: the table's interpolation refined by two
        Newton steps on ``s(t)`` (the table's sum plus Simpson's rule from its node), so
        that the positions are smooth in ``s`` to rounding."""
        t_table, s_table = self._table
        t = np.interp(s, s_table, t_table)
        for _ in range(2):
            i = np.clip(np.searchsorted(t_table, t, side="right") - 1, 0, ELLIPSE_TABLE - 1)
            at = s_table[i] + self._simpson(t_table[i], t)
            t = t - (at - s) / self._speed(t)
        return t

    @property
    def length_m(self) -> float:
        """Perimeter (m)."""
        return float(self._table[1][-1])

    @property
    def half_length_m(self) -> float:
        """The semi-major axis (m)."""
        return self.semi_major_m

    @property
    def min_radius_of_curvature_m(self) -> float:
        """``b^2 / a`` (m)."""
        return self.semi_minor_m**2 / self.semi_major_m

    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(a cos t, b sin t)`` at the parameter ``t`` of arc length ``s``."""
        a, b = self.semi_major_m, self.semi_minor_m
        t = self._parameter(s)
        sin, cos = np.sin(t), np.cos(t)
        xy = np.stack([a * cos, b * sin], axis=-1)
        curvature = a * b / (a * a * sin * sin + b * b * cos * cos) ** 1.5
        return xy, np.arctan2(b * cos, -a * sin), curvature

    def size_text(self) -> str:
        """The dimensions in words (m)."""
        return f"{2 * self.semi_major_m:.0f} x {2 * self.semi_minor_m:.0f} m"


@dataclass(frozen=True)
class _Pieces:
    """A path of straight lines and circular arcs, one row per piece (the shape's frame, m).

    ``start`` (P,) arc length where each piece begins; ``arc`` (P,) whether it is
    an arc; lines: ``origin`` (P, 2) and unit ``direction`` (P, 2); arcs: ``origin``
    = the arc's centre, ``radius`` (P,), ``angle0`` (P,) the polar angle of its
    first point and ``sign`` (P,) +1 counter-clockwise, -1 clockwise.
    """

    start: np.ndarray
    arc: np.ndarray
    origin: np.ndarray
    direction: np.ndarray
    radius: np.ndarray
    angle0: np.ndarray
    sign: np.ndarray

    @classmethod
    def of(cls, pieces: list[tuple]) -> _Pieces:
        """From ``("line", p, q)`` and ``("arc", centre, radius, angle0, sweep)`` tuples
        (sweep signed: > 0 counter-clockwise)."""
        start, arc, origin, direction, radius, angle0, sign = [], [], [], [], [], [], []
        s = 0.0
        for piece in pieces:
            start.append(s)
            if piece[0] == "line":
                p, q = np.asarray(piece[1], float), np.asarray(piece[2], float)
                length = float(np.hypot(*(q - p)))
                arc.append(False)
                origin.append(p)
                direction.append((q - p) / length if length > 0 else np.array([1.0, 0.0]))
                radius.append(np.inf)
                angle0.append(0.0)
                sign.append(0.0)
            else:
                _, c, r, a0, sweep = piece
                length = abs(sweep) * r
                arc.append(True)
                origin.append(np.asarray(c, float))
                direction.append(np.zeros(2))
                radius.append(float(r))
                angle0.append(float(a0))
                sign.append(math.copysign(1.0, sweep))
            s += length
        start.append(s)
        return cls(*(np.asarray(v) for v in (start, arc, origin, direction, radius, angle0, sign)))

    @property
    def length_m(self) -> float:
        return float(self.start[-1])

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, heading, signed curvature at arc lengths ``s`` in ``[0, length)``."""
        i = np.clip(np.searchsorted(self.start, s, side="right") - 1, 0, len(self.arc) - 1)
        u = s - self.start[i]
        arc, sign, r = self.arc[i], self.sign[i], self.radius[i]
        with np.errstate(invalid="ignore", divide="ignore"):
            ang = self.angle0[i] + np.where(arc, sign * u / np.where(arc, r, 1.0), 0.0)
        d = self.direction[i]
        o = self.origin[i]
        rr = np.where(arc, r, 0.0)[..., None]
        on_arc = o + rr * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        on_line = o + u[..., None] * d
        xy = np.where(arc[..., None], on_arc, on_line)
        heading = np.where(arc, ang + sign * np.pi / 2, np.arctan2(d[..., 1], d[..., 0]))
        curvature = np.where(arc, sign / np.where(arc, r, 1.0), 0.0)
        return xy, heading, curvature


class _PiecewiseLoop(_Placed):
    """A loop of straight lines and circular arcs (:class:`_Pieces`)."""

    @property
    @abstractmethod
    def _pieces(self) -> _Pieces:
        """The loop's pieces, in its frame."""

    @property
    def length_m(self) -> float:
        """The pieces' total length (m)."""
        return self._pieces.length_m

    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """From the end of the major axis, piece after piece."""
        return self._pieces.at(s)


@dataclass(frozen=True, kw_only=True)
class Racetrack(_PiecewiseLoop):
    """A stadium: half circles of radius ``arc_radius_m`` joined by straights of ``straight_m``.

    The straights are parallel to the major axis, ``arc_radius_m`` either side
    of it; the half circles' centres lie ``straight_m / 2`` from the centre.
    ``straight_m = 0`` is the circle of radius ``arc_radius_m``.
    """

    kind: ClassVar[ShapeKind] = "racetrack"
    sizes: ClassVar[tuple[str, ...]] = ("arc_radius_m", "straight_m")
    arc_radius_m: float
    straight_m: float

    def __post_init__(self) -> None:
        self._check_placement()
        self._check_sizes(self.kind, arc_radius_m=self.arc_radius_m)
        if not (math.isfinite(self.straight_m) and self.straight_m >= 0):
            raise InputError(f"racetrack straight_m must be >= 0 m, got {self.straight_m}")

    @cached_property
    def _pieces(self) -> _Pieces:
        r, h = self.arc_radius_m, self.straight_m / 2.0
        return _Pieces.of(
            [
                ("arc", (h, 0.0), r, 0.0, np.pi / 2),
                ("line", (h, r), (-h, r)),
                ("arc", (-h, 0.0), r, np.pi / 2, np.pi),
                ("line", (-h, -r), (h, -r)),
                ("arc", (h, 0.0), r, -np.pi / 2, np.pi / 2),
            ]
        )

    @property
    def half_length_m(self) -> float:
        """``l / 2 + rho`` (m)."""
        return self.straight_m / 2.0 + self.arc_radius_m

    @property
    def min_radius_of_curvature_m(self) -> float:
        """The half circles' radius (m)."""
        return self.arc_radius_m

    def size_text(self) -> str:
        """The dimensions in words (m)."""
        return f"{2 * self.half_length_m:.0f} m long, turns of {self.arc_radius_m:.0f} m"


@dataclass(frozen=True, kw_only=True)
class FigureEight(_PiecewiseLoop):
    """Two lobes of radius ``lobe_radius_m`` joined by the straights crossing at the centre.

    ``major_radius_m`` is the half-length, PX4's "major radius": the lobes' centres
    lie ``major_radius_m - lobe_radius_m`` either side of the centre on the major
    axis (``major_radius_m >= 2 lobe_radius_m``: at equality the lobes touch and
    the straights vanish); the lobe on the positive side is flown
    counter-clockwise, the other clockwise. This is the path of PX4's
    ``MAV_CMD_DO_FIGURE_EIGHT`` (major radius ``major_radius_m``, minor radius
    ``lobe_radius_m``).

    Examples
    --------
    >>> f = FigureEight(np.zeros(2), 100.0, lobe_radius_m=100.0, major_radius_m=300.0)
    >>> round(f.length_m, 3), f.min_radius_of_curvature_m
    (1530.578, 100.0)
    >>> bool(np.hypot(*f.uav_positions(np.pi / 2)[0, :2]) < 1e-9)  # a quarter on: the crossing
    True
    """

    kind: ClassVar[ShapeKind] = "figure-eight"
    sizes: ClassVar[tuple[str, ...]] = ("lobe_radius_m", "major_radius_m")
    lobe_radius_m: float
    major_radius_m: float

    def __post_init__(self) -> None:
        self._check_placement()
        self._check_sizes(
            self.kind, lobe_radius_m=self.lobe_radius_m, major_radius_m=self.major_radius_m
        )
        if self.major_radius_m < 2.0 * self.lobe_radius_m * (1.0 - CURVATURE_TOL):
            raise InputError(
                f"figure-eight: major_radius_m ({self.major_radius_m:g}) must be at least twice "
                f"lobe_radius_m ({self.lobe_radius_m:g})"
            )

    @cached_property
    def _pieces(self) -> _Pieces:
        r = self.lobe_radius_m
        d = max(self.major_radius_m - r, r)  # the lobes' centres (>= r: rounding at equality)
        alpha = math.acos(min(r / d, 1.0))
        x, y = d - r * math.cos(alpha), r * math.sin(alpha)  # the lobe's upper tangent point
        return _Pieces.of(
            [
                ("arc", (d, 0.0), r, 0.0, np.pi - alpha),
                ("line", (x, y), (-x, -y)),
                ("arc", (-d, 0.0), r, -alpha, -(2.0 * np.pi - 2.0 * alpha)),
                ("line", (-x, y), (x, -y)),
                ("arc", (d, 0.0), r, np.pi + alpha, np.pi - alpha),
            ]
        )

    @property
    def half_length_m(self) -> float:
        """The major radius (m)."""
        return self.major_radius_m

    @property
    def min_radius_of_curvature_m(self) -> float:
        """The lobes' radius (m)."""
        return self.lobe_radius_m

    def size_text(self) -> str:
        """The dimensions in words (m)."""
        return f"{2 * self.half_length_m:.0f} m long, lobes of {self.lobe_radius_m:.0f} m"


#: The class of each kind of loop.
LOOP_CLASSES: dict[str, type[Loop]] = {
    "ellipse": Ellipse,
    "racetrack": Racetrack,
    "figure-eight": FigureEight,
}


def join_cost(
    points_xy: np.ndarray, heading_rad: np.ndarray, xy: ArrayLike, course_rad: ArrayLike,
    turn_radius_m: float,
) -> np.ndarray:  # fmt: skip
    """What joining a loop at its points costs a vehicle: distance (m) plus a turn's length.

    The distance from the vehicle at ``xy`` to each point, plus ``turn_radius_m`` times the
    turn (rad, at most pi) from the vehicle's course to the loop's heading there, so that
    the two branches where a figure eight crosses itself are told apart. Arrays broadcast
    (the points' last axis is x, y).

    Parameters
    ----------
    points_xy : ndarray (..., 2)
        Points on the loop (m).
    heading_rad : ndarray (...)
        The loop's direction of travel at those points (rad, counter-clockwise from east).
    xy : array_like (..., 2)
        The vehicle's position (m).
    course_rad : array_like (...)
        Its course over the ground (rad, counter-clockwise from east).
    turn_radius_m : float
        Its turn radius (m): a turn of ``a`` rad costs ``turn_radius_m * a`` m.

    Returns
    -------
    ndarray (...)
        The cost (m) at each point.

    Examples
    --------
    A point 30 m away reached by a quarter turn at 100 m costs 30 + 50 pi m:

    >>> round(float(join_cost(np.array([30.0, 0.0]), np.pi / 2, [0.0, 0.0], 0.0, 100.0)), 3)
    187.08
    """
    turn = np.abs(np.angle(np.exp(1j * (np.asarray(heading_rad) - np.asarray(course_rad)))))
    gap = np.asarray(points_xy) - np.asarray(xy, dtype=float)
    return np.hypot(gap[..., 0], gap[..., 1]) + turn_radius_m * turn


def as_loop(path: Orbit | Loop) -> Loop:
    """``path`` as a :class:`Loop`: an :class:`~geotrack.orbit.Orbit` becomes its
    :class:`Circle`."""
    return Circle(path) if isinstance(path, Orbit) else path


def plan_shape_kind(doc: dict, name: str = "plan") -> str:
    """The kind of loop of a ``plan.json`` document: its ``shape.kind``, ``"circle"`` for a
    plan made before the shapes (``format_version`` 1).

    Raises
    ------
    InputError
        A ``shape`` that is not an object naming a known kind.
    """
    shape = doc.get("shape")
    if shape is None:
        return "circle"
    kind = shape.get("kind") if isinstance(shape, dict) else None
    if kind not in SHAPES:
        raise InputError(f"{name}: unknown loiter shape {kind!r}; choose from {', '.join(SHAPES)}")
    return str(kind)


def loop_from_plan_document(doc: dict, name: str = "plan") -> Loop:
    """The loop of a ``plan.json`` document, in the plan's CRS.

    Parameters
    ----------
    doc : dict
        A plan document: ``centre`` {x, y}, ``altitude_m``, ``phases_deg``, and
        ``shape`` (a circle: ``radius_m``; older plans have no ``shape``: a circle).
    name : str
        The document's source, for messages.

    Returns
    -------
    Loop
        A :class:`Circle` (of :meth:`Orbit.from_plan_document`) or the plan's shape.

    Raises
    ------
    InputError
        Missing or malformed values.
    """
    kind = plan_shape_kind(doc, name)
    orbit = Orbit.from_plan_document(doc, name)
    if kind == "circle":
        return Circle(orbit)
    shape = doc["shape"]
    cls = LOOP_CLASSES[kind]
    try:
        sizes = {k: float(shape[k]) for k in cls.sizes}
        return cls(  # type: ignore[call-arg]
            orbit.centre_xy,
            orbit.altitude_m,
            math.radians(float(shape["orientation_deg"])),
            orbit.phases_rad,
            **sizes,
        )
    except InputError as exc:
        raise InputError(f"{name}: {exc}") from None
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{name}: the {kind}'s values are not numbers ({exc})") from None
