"""What a visibility map is made for: an orbit, its line-of-sight parameters, the mapped extent.

The orbit comes from a ``plan.json`` (:meth:`MapOrbit.from_plan`: reprojected
into the World, checked against its ground; a loiter shape's loop too,
:mod:`geotrack.planner.shapes`) or is given by its centre in
lon/lat, radius and altitude (:meth:`MapOrbit.from_centre`: UAVs evenly
spaced unless their phases are given), or is a :class:`~geotrack.planner.result.Plan`'s
(:meth:`MapOrbit.of_plan`). Its map: :meth:`geotrack.maps.steps.MapSteps.of_orbits`
and :func:`geotrack.maps.visibility.visibility_map`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from geotrack.config import PlanConfig, UnknownPolicy
from geotrack.crs import LONLAT, bbox_in_crs
from geotrack.errors import InputError, fmt_number
from geotrack.export.plan_json import loop_in_world, plan_sensor
from geotrack.limits import MAX_ALTITUDE_M, check_number
from geotrack.maps.raster import HasSeenOptions
from geotrack.orbit import AltitudeRef, Orbit, altitude_amsl
from geotrack.planner.shapes import Loop, as_loop
from geotrack.sensor import Sensor

if TYPE_CHECKING:
    from typing_extensions import Unpack

    from geotrack.planner.result import Plan
    from geotrack.world import World

_DEFAULTS = PlanConfig()


class MapExtent:
    """Mixin of what a map is centred on (``target_xy``, ``half_side_m``): :meth:`extent`."""

    target_xy: np.ndarray
    if TYPE_CHECKING:  # a field (MapSteps) or a property (MapOrbit)

        @property
        def half_side_m(self) -> float:
            """Default half-side (m) of the mapped square."""

    def extent(
        self,
        world: World,
        *,
        area_lonlat: tuple[float, float, float, float] | None = None,
        around_m: float | None = None,
    ) -> tuple[float, float, float, float]:
        """The mapped extent (m, World CRS): a lon/lat box, or a square around the target.

        Parameters
        ----------
        world : World
            Gives the CRS.
        area_lonlat : (west, south, east, north), optional
            Box in degrees; its reprojection is enclosed (edges densified).
        around_m : float, optional
            Half-side (m) of the square around :attr:`target_xy` used without
            ``area_lonlat``; default :attr:`half_side_m` (an orbit's radius).

        Returns
        -------
        (xmin, ymin, xmax, ymax)
            Extent (m).
        """
        half = self.half_side_m if around_m is None else around_m
        return map_extent(world, tuple(self.target_xy), half, area_lonlat)


class OrbitChanges(TypedDict, total=False):
    """Line-of-sight values of a :class:`MapOrbit` that replace those of its source (a
    ``plan.json``, or :class:`PlanConfig`'s defaults); ``None`` keeps the source's.

    Attributes
    ----------
    n_theta, target_height_m, sensor, unknown
        As :class:`MapOrbit`.
    """

    n_theta: int | None
    target_height_m: float | None
    sensor: Sensor | None
    unknown: UnknownPolicy | None


def _given(changes: OrbitChanges) -> dict[str, Any]:
    """The values of ``changes`` that are given (not ``None``): they are applied together
    with the orbit, so that its checks (UAVs against waypoints) see the values it will have."""
    return {k: v for k, v in changes.items() if v is not None}


@dataclass(frozen=True)
class MapOrbit(HasSeenOptions, MapExtent):
    """An orbit to map, with the parameters of its lines of sight.

    Attributes
    ----------
    orbit : Orbit or Loop
        The orbit, or a plan's loiter shape (m, World CRS; altitude AMSL).
    target_xy : ndarray (2,)
        Where the map is centred by default (m): the plan's target, or the
        orbit centre.
    n_theta : int
        Waypoints of UAV 0 (:meth:`Orbit.waypoints`).
    target_height_m : float
        Height of the target above the ground (m).
    sensor : Sensor
        Range and elevation limits (:class:`~geotrack.sensor.Sensor`): a line
        of sight outside them is not seen.
    unknown : {"blocked", "open"}
        A line of sight leaving the World's coverage: not seen, or as ray cast.
    """

    orbit: Orbit | Loop
    target_xy: np.ndarray
    n_theta: int = _DEFAULTS.n_theta
    target_height_m: float = _DEFAULTS.target_height_m
    sensor: Sensor = _DEFAULTS.sensor
    unknown: UnknownPolicy = _DEFAULTS.unknown

    def __post_init__(self) -> None:
        if self.orbit.n_uavs > self.n_theta:
            raise InputError(
                f"n_uavs {self.orbit.n_uavs} is more than the n_theta {self.n_theta} waypoints "
                "of the orbit (UAVs would share waypoints); give fewer UAVs or more waypoints",
                params=("n_uavs", "n_theta"),
            )

    @classmethod
    def from_plan(
        cls,
        doc: dict,
        world: World,
        name: str = "plan",
        **changes: Unpack[OrbitChanges],
    ) -> MapOrbit:
        """The orbit and line-of-sight parameters of a ``plan.json``, in ``world``'s CRS.

        Parameters
        ----------
        doc : dict
            The plan document (:func:`geotrack.export.plan_json.read_plan_json`).
        world : World
            The World mapped over: gives the CRS and the ground, which must be
            the plan's (:func:`geotrack.export.plan_json.orbit_in_world`).
        name : str
            The plan's source, for messages.
        **changes : OrbitChanges
            ``n_theta``, ``target_height_m``, ``sensor``, ``unknown`` that
            replace the plan's values (the plan's sensor: ``plan.json``
            ``sensor``, or ``config.max_range_m`` in a plan made before it; its
            ``config.unknown``, ``"open"`` in a plan made before the coverage).

        Returns
        -------
        MapOrbit

        Raises
        ------
        InputError
            Malformed values, or a plan made over other ground.
        """
        orbit, target = loop_in_world(doc, world, name)
        try:
            planned_n = int(doc["n_theta"])
            planned_height = float(doc["target_height_m"])
            planned_sensor = plan_sensor(doc)
            planned_unknown = (doc.get("config") or {}).get("unknown", "open")
        except (AttributeError, KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{name}: orbit values are not numbers ({exc})") from None
        planned = {"n_theta": planned_n, "target_height_m": planned_height,
                   "sensor": planned_sensor, "unknown": planned_unknown}  # fmt: skip
        return cls(orbit, target, **(planned | _given(changes)))

    @classmethod
    def of_plan(cls, plan: Plan, *, n_theta: int | None = None) -> MapOrbit:
        """The orbit of a :class:`~geotrack.planner.result.Plan` with its lines of sight.

        The same orbit and parameters as :meth:`from_plan` of the plan's
        ``plan.json`` (the plan's World CRS, its ``n_theta``, target height,
        sensor and coverage policy).

        Parameters
        ----------
        plan : Plan
            The plan (m, its World's CRS).
        n_theta : int, optional
            Waypoints of UAV 0 (default the plan's).
        """
        cfg = plan.config
        return cls(
            plan.orbit,
            np.asarray(plan.target_xy, float),
            n_theta=cfg.n_theta if n_theta is None else n_theta,
            target_height_m=cfg.target_height_m,
            sensor=cfg.sensor,
            unknown=cfg.unknown,
        )

    @classmethod
    def from_centre(
        cls,
        world: World,
        centre_lonlat: tuple[float, float],
        radius_m: float,
        altitude_m: float,
        *,
        altitude_ref: AltitudeRef = "agl",
        n_uavs: int | None = None,
        phases_deg: Sequence[float] | None = None,
        **changes: Unpack[OrbitChanges],
    ) -> MapOrbit:
        """An orbit given by its centre (lon/lat), radius and altitude.

        Parameters
        ----------
        world : World
            Gives the CRS and the ground at the centre.
        centre_lonlat : (float, float)
            Orbit centre (degrees).
        radius_m : float
            Orbit radius (m).
        altitude_m : float
            Orbit altitude (m), above the ground at the centre (``"agl"``) or
            above mean sea level (``"amsl"``).
        altitude_ref : {"agl", "amsl"}
            Reference of ``altitude_m``.
        n_uavs : int, optional
            Number of UAVs, evenly spaced when ``phases_deg`` is not given
            (default 1, or as many as ``phases_deg``).
        phases_deg : sequence of float, optional
            Phase of each UAV (degrees counter-clockwise; UAV 0's first).
        **changes : OrbitChanges
            ``n_theta``, ``target_height_m``, ``sensor``, ``unknown``
            (default: :class:`PlanConfig`'s).

        Returns
        -------
        MapOrbit
            Centred on the orbit centre.

        Raises
        ------
        InputError
            ``n_uavs`` and ``phases_deg`` disagree, an altitude beyond
            :data:`~geotrack.limits.MAX_ALTITUDE_M` (the planner's limit), or
            the centre is outside the DEM.
        """
        check_number("altitude_m", altitude_m, low=-MAX_ALTITUDE_M, high=MAX_ALTITUDE_M)
        if phases_deg is not None:
            deg = np.asarray(phases_deg, dtype=float)
            if n_uavs is not None and n_uavs != len(deg):
                raise InputError(
                    f"n_uavs {n_uavs} but {len(deg)} phases given in phases_deg",
                    params=("n_uavs", "phases_deg"),
                )
        else:
            n = n_uavs or 1
            deg = 360.0 * np.arange(n) / n
        centre = np.array(world.to_local(*centre_lonlat), dtype=float)
        if not np.isfinite(world.ground_z(centre[:1], centre[1:])).all():
            lon, lat = centre_lonlat
            raise InputError(f"centre {lon},{lat} is outside the DEM", params=("centre",))
        altitude = altitude_amsl(world, centre, altitude_m, altitude_ref)
        orbit = Orbit(centre, radius_m, altitude, np.radians(deg))
        return cls(orbit, centre, **_given(changes))

    def changed(self, **changes: Unpack[OrbitChanges]) -> MapOrbit:
        """This orbit with the line-of-sight values of ``changes`` that are not ``None``.

        Examples
        --------
        >>> o = MapOrbit(Orbit(np.zeros(2), 100.0, 50.0, np.zeros(1)), np.zeros(2))
        >>> o.changed(n_theta=36, sensor=None).n_theta, o.changed(sensor=None).sensor == o.sensor
        (36, True)
        """
        return replace(self, **_given(changes))

    @property
    def half_side_m(self) -> float:
        """Default half-side (m) of the mapped square: the loop's half-length (a circle's
        radius)."""
        return as_loop(self.orbit).half_length_m

    def tags(self) -> dict[str, object]:
        """GeoTIFF tags describing the orbit and its lines of sight (m, degrees)."""
        tags: dict[str, object] = {
            **as_loop(self.orbit).tags(),
            "n_theta": self.n_theta,
            "target_height_m": self.target_height_m,
        }
        return tags | sensor_tags(self.sensor) | {"unknown": self.unknown}

    def summarise(self, values: np.ndarray) -> dict[str, object]:
        """Figures of a map of this orbit: mean, nodata fraction, rays cast.

        Parameters
        ----------
        values : ndarray (rows, cols)
            The map (:meth:`raster`).

        Returns
        -------
        dict
            ``shape``, ``mean`` (of the cells with data; None when none has),
            ``nodata_fraction`` (0..1), ``rays`` (cells x waypoints x UAVs).
        """
        rays = int(np.isfinite(values).sum()) * self.n_theta * self.orbit.n_uavs
        return map_summary(values) | {"rays": rays}


def sensor_tags(sensor: Sensor) -> dict[str, object]:
    """GeoTIFF tags of a map's sensor: ``max_range_m`` (when limited), ``min_elevation_deg``,
    ``max_elevation_deg``."""
    return {k: v for k, v in sensor.to_dict().items() if v is not None}


def map_extent(
    world: World,
    centre_xy: Sequence[float],
    half_side_m: float,
    area_lonlat: tuple[float, float, float, float] | None = None,
) -> tuple[float, float, float, float]:
    """The mapped extent (m, World CRS): a lon/lat box, else a square around a point.

    Parameters
    ----------
    world : World
        Gives the CRS.
    centre_xy : (x, y)
        Centre of the square (m, World CRS).
    half_side_m : float
        Half-side of the square (m).
    area_lonlat : (west, south, east, north), optional
        Box in degrees, used instead of the square; its reprojection is
        enclosed (edges densified).

    Returns
    -------
    (xmin, ymin, xmax, ymax)
        Extent (m).
    """
    if area_lonlat is not None:
        box = bbox_in_crs(area_lonlat, LONLAT, world.crs)
        xmin, ymin, xmax, ymax = world.bounds
        if box[2] < xmin or box[0] > xmax or box[3] < ymin or box[1] > ymax:
            w, s, e, n = bbox_in_crs(world.bounds, world.crs, LONLAT)
            raise InputError(
                f"area {','.join(fmt_number(v) for v in area_lonlat)} does not overlap the map "
                f"(lon {w:.6f} .. {e:.6f}, lat {s:.6f} .. {n:.6f})",
                params=("area",),
            )
        return box
    half = float(half_side_m)
    x, y = (float(v) for v in centre_xy)
    return (x - half, y - half, x + half, y + half)


def map_summary(values: np.ndarray) -> dict[str, Any]:
    """``shape``, ``mean`` (of the cells with data; None when none has) and
    ``nodata_fraction`` (0..1) of a map."""
    finite = values[np.isfinite(values)]
    return {
        "shape": list(values.shape),
        "mean": float(finite.mean()) if finite.size else None,
        "nodata_fraction": float(1.0 - finite.size / values.size),
    }


def map_summary_lines(summary: Mapping[str, Any], steps: Mapping[str, Any]) -> list[str]:
    """The map's lines for people (``geotrack visibility`` and its report).

    Parameters
    ----------
    summary : mapping
        ``crs``, ``resolution_m``, ``mode`` and :func:`map_summary`'s keys.
    steps : mapping
        ``n_uavs``, ``n_steps`` and ``step`` (``"waypoint"`` | ``"time step"``),
        as :meth:`geotrack.maps.steps.MapSteps.step_tags`, and the sensor's
        :func:`sensor_tags` (the GeoTIFF's tags: text is read too); without
        them the second line names no steps and no sensor line is given.

    Returns
    -------
    list of str
        ``map ...`` (cells, resolution, CRS, nodata), ``seen ...`` (the mean)
        and ``sensor ...`` (its limits).
    """
    rows, cols = summary["shape"]
    count = summary["mode"] == "count"
    step = str(steps.get("step", "step"))
    unit = "UAVs" if count else f"of the {step}s"
    mean = "n/a" if summary["mean"] is None else f"{summary['mean']:.3f}"
    fleet = (
        f"; {int(steps['n_uavs'])} UAV(s), {int(steps['n_steps'])} {step}s"
        if "n_uavs" in steps and "n_steps" in steps
        else ""
    )
    return [
        f"map      {cols} x {rows} cells at {summary['resolution_m']:g} m "
        f"({summary['crs']}), {summary['nodata_fraction']:.1%} nodata "
        "(inside buildings or outside the DEM)",
        f"seen     mean {mean} {unit} per ground cell{fleet}",
        *([] if "min_elevation_deg" not in steps else [f"sensor   {_tagged_sensor(steps)}"]),
    ]


def _tagged_sensor(tags: Mapping[str, Any]) -> str:
    """The sensor of a map's tags (:func:`sensor_tags`; GeoTIFF tags are text) for people."""
    limit = tags.get("max_range_m")
    return Sensor(
        None if limit in (None, "None") else float(limit),
        float(tags["min_elevation_deg"]),
        float(tags.get("max_elevation_deg", 90.0)),
    ).describe()
