"""Autopilot missions of a plan: home, entry points, altitudes, the MAVLink items.

:func:`plan_missions` turns a :class:`~geotrack.planner.result.Plan` into one mission
per UAV (:class:`Missions`); :mod:`geotrack.export.mission_files` writes a mission
as a QGroundControl plan file (``qgc_plan``) and as the plain-text waypoint
format of ArduPilot, Mission Planner and MAVProxy (``waypoints_text``).

The mission of UAV ``k`` (fixed wing), in MAVLink commands (common.xml):

1. ``MAV_CMD_NAV_TAKEOFF`` (22): climb to the UAV's altitude (param 1 = the
   minimum climb pitch, 15 degrees). PX4 climbs out towards the item's
   position, so the item is placed at the UAV's entry point; ArduPlane
   ignores the position (it climbs out on its launch heading) and the item
   carries none (0, 0), as Mission Planner writes it.
2. ``MAV_CMD_DO_CHANGE_SPEED`` (178): airspeed (param 1 = 0) = the plan's
   ``airspeed_mps``, throttle unchanged (param 3 = -1).
3. ``MAV_CMD_NAV_WAYPOINT`` (16) at the UAV's entry point: the point of the
   orbit at its phase (UAV 0's east point plus ``phases_deg[k]``).
4. ``MAV_CMD_NAV_LOITER_UNLIM`` (17) at the orbit centre, at the UAV's
   altitude. Param 3 is the loiter radius, positive for clockwise and
   negative for counter-clockwise travel: PX4 and ArduPilot both read the
   direction from its sign; PX4 keeps the radius as a float, ArduPilot stores
   it in whole metres (``AP_Mission``: ``cmd.p1 = fabsf(param3)`` into a
   16-bit integer), so ArduPilot missions carry the radius rounded up to the
   next metre (never tighter than the planned turn). Param 4 (yaw) is NaN
   for PX4 ("unchanged"), 0 for ArduPilot (unused).

A loiter shape other than the circle (:mod:`geotrack.planner.shapes`) has no
loiter item in either family: item 3 is then the first of the UAV's waypoint
loop (:func:`geotrack.export.waypoint_loops.waypoint_loop`: its entry point,
then every few metres of the shape in the order flown, the legs within
:data:`~geotrack.export.waypoint_loops.CHORD_TOLERANCE_M` of it) and a
``MAV_CMD_DO_JUMP`` (177) back to item 3 follows the last: param 1 = the item
number (QGroundControl's ``doJumpId``, and the ``.waypoints`` index, home being
0), param 2 = the repeats: -1 (for ever) for ArduPilot
(``AP_MISSION_JUMP_REPEAT_FOREVER``); PX4 stores the count in 16 bits and has
no "for ever", so :data:`PX4_JUMP_REPEATS`. For a figure eight on PX4 the plan
also records (``plan.json`` ``vehicles[k].figure_eight_command``) the
``MAV_CMD_DO_FIGURE_EIGHT`` (35) command that flies the same figure: PX4 v1.15
and later execute it as a command (``COMMAND_INT``, in Hold mode) on builds
with ``CONFIG_FIGURE_OF_EIGHT`` (experimental: SITL and a few boards), not as a
mission item (PX4's mission manager refuses it), so the files carry the
waypoint loop.

Altitudes: with a DEM the plan's altitudes are above mean sea level and the
items use ``MAV_FRAME_GLOBAL`` (0); without one the World's ground is the
plane z = 0, the altitude is a height above that ground and the items use
``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (3, above home), so that a vehicle homed
on the ground flies the planned height whatever the local elevation.
UAV ``k`` flies ``k * altitude_step_m`` above the plan's altitude.

Home: the given point, or the open ground nearest the orbit centre outside
every building and no-fly zone (:data:`HOME_STANDOFF_M` from each) and on the
map. Every UAV of the plan shares it: launch them one after another.
No-fly polygons become exclusion polygons of the QGroundControl geofence
(clockwise, as the format asks); the ``.waypoints`` format has no fence.

What the files cannot say: the separation angle between UAVs on the orbit.
Each mission only brings its UAV to the orbit at its phase; holding the
phases afterwards needs the UAVs to arrive at their entry points at the same
time and to fly the same airspeed in the same wind, or an operator (or a
companion computer) trimming each UAV's speed — see the README.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, NamedTuple, get_args

import numpy as np
import shapely
from numpy.typing import ArrayLike

from geotrack.errors import InputError, fmt_number
from geotrack.export.waypoint_loops import WaypointLoop, waypoint_loop
from geotrack.limits import MAX_ALTITUDE_M, check_choice, check_number
from geotrack.orbit import MIN_SEPARATION_M  # UAVs at one altitude closer are warned about
from geotrack.planner.result import Plan
from geotrack.planner.shapes import FigureEight
from geotrack.world.open_ground import open_ground_near

if TYPE_CHECKING:
    from geotrack.world import World

Firmware = Literal["px4", "ardupilot"]
#: The autopilot families the missions are written for.
FIRMWARES: tuple[Firmware, ...] = get_args(Firmware)

# MAVLink constants (common.xml).
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_JUMP = 177
MAV_CMD_DO_FIGURE_EIGHT = 35
MAV_FRAME_GLOBAL = 0  # altitude above mean sea level
MAV_FRAME_MISSION = 2  # not a position (DO_ commands)
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3  # altitude above the home position
TAKEOFF_PITCH_DEG = 15.0  # minimum climb pitch of a fixed-wing takeoff (param 1)
SPEED_TYPE_AIRSPEED = 0  # DO_CHANGE_SPEED param 1
#: Closest a default home comes to a building footprint or a no-fly zone (m).
HOME_STANDOFF_M = 5.0
#: Spacing (m) of the points where the transit from home to an entry point is checked.
TRANSIT_STEP_M = 10.0
#: Item number of a waypoint loop's first waypoint (takeoff 1, speed 2), the jump's target.
LOOP_FIRST_ITEM = 3
#: DO_JUMP repeats of a waypoint loop: ArduPilot's "for ever", PX4's largest (16-bit) count.
ARDUPILOT_JUMP_FOREVER = -1
PX4_JUMP_REPEATS = 65535


@dataclass(frozen=True)
class MissionConfig:
    """How a plan becomes missions (the plan itself gives the orbit and the airspeed).

    Parameters
    ----------
    firmware : {"px4", "ardupilot"}
        Autopilot family: ``firmwareType`` of the QGroundControl files and the
        conventions of their items (see the module docstring).
    altitude_step_m : float
        Vertical separation (m): UAV ``k`` flies ``k * altitude_step_m`` above
        the plan's altitude.
    home_lonlat : (float, float), optional
        Home / launch position (degrees); default: the open ground nearest
        the orbit centre (:func:`default_home`).
    """

    firmware: Firmware = "px4"
    altitude_step_m: float = 0.0
    home_lonlat: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        check_choice("firmware", self.firmware, FIRMWARES)
        check_number("altitude_step_m", self.altitude_step_m, low=0.0, high=MAX_ALTITUDE_M)
        if self.home_lonlat is not None:
            try:
                lon, lat = self.home_lonlat
            except (TypeError, ValueError):
                raise InputError(
                    f"home_lonlat must be (lon, lat) in degrees, got {self.home_lonlat!r}",
                    params=("home_lonlat",),
                ) from None
            check_number("home_lonlat", lon, low=-180.0, high=180.0, where="longitude of ")
            check_number("home_lonlat", lat, low=-90.0, high=90.0, where="latitude of ")

    def to_dict(self) -> dict:
        """JSON-ready options."""
        return {
            "firmware": self.firmware,
            "altitude_step_m": float(self.altitude_step_m),
            "home_lonlat": None if self.home_lonlat is None else list(self.home_lonlat),
        }


class MissionItem(NamedTuple):
    """One MAVLink mission item: command, frame and the seven parameters.

    ``params`` are param 1-4, then latitude (deg), longitude (deg) and
    altitude (m, in ``frame``); NaN where a parameter is left to the autopilot.
    """

    command: int
    frame: int
    params: tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True)
class UavMission:
    """Where one UAV goes: its entry point, its altitude, the loiter it holds.

    Attributes
    ----------
    uav : int
        Index of the UAV.
    phase_deg : float
        Its phase on the orbit (degrees counter-clockwise from UAV 0).
    entry_xy, entry_lonlat : ndarray (2,)
        Where it joins the orbit (m, World CRS; degrees).
    altitude_m : float
        Its altitude in the missions' frame (m): AMSL with a DEM, above home without.
    loop_lonlat : ndarray (M, 2) or None
        A loiter shape's waypoint loop (degrees, lon/lat, in the order flown from
        the entry point); None on a circle (the loiter item flies it).
    """

    uav: int
    phase_deg: float
    entry_xy: np.ndarray
    entry_lonlat: np.ndarray
    altitude_m: float
    loop_lonlat: np.ndarray | None = None


@dataclass(frozen=True)
class Missions:
    """The missions of a plan's UAVs: the shared home and loiter, one entry and altitude each.

    Attributes
    ----------
    config : MissionConfig
        The options they were made with.
    airspeed_mps : float
        Commanded airspeed (m/s), the plan's.
    home_xy, home_lonlat : ndarray (2,)
        Home (m, World CRS; degrees).
    home_ground_m : float
        Ground height at home (m AMSL; 0 without a DEM).
    frame : int
        MAVLink frame of every altitude (:data:`MAV_FRAME_GLOBAL` with a DEM,
        :data:`MAV_FRAME_GLOBAL_RELATIVE_ALT` without).
    centre_lonlat : ndarray (2,)
        Orbit centre (degrees).
    radius_m : float
        Planned orbit radius (m).
    sense : float
        +1 for counter-clockwise travel, -1 for clockwise.
    uavs : tuple of UavMission
        One per UAV.
    fence : tuple of ndarray (V, 2)
        Exclusion polygons (no-fly zones): clockwise ``[lat, lon]`` vertices, not closed.
    warnings : tuple of str
        What an operator must know (shared altitudes, low transits).
    shape : dict or None
        A loiter shape's loop facts (``plan.json`` ``mission.loop``: ``kind``,
        ``spacing_m``, ``chord_deviation_m``, ``waypoints``, ``jump_repeats``);
        None on a circle.
    figure_eight : dict or None
        For a figure eight: PX4's ``MAV_CMD_DO_FIGURE_EIGHT`` parameters 1, 2 and 4
        (``major_radius_m`` signed, ``minor_radius_m``, ``orientation_rad`` from
        true north) and the centre; None otherwise.
    """

    config: MissionConfig
    airspeed_mps: float
    home_xy: np.ndarray
    home_lonlat: np.ndarray
    home_ground_m: float
    frame: int
    centre_lonlat: np.ndarray
    radius_m: float
    sense: float
    uavs: tuple[UavMission, ...]
    fence: tuple[np.ndarray, ...] = ()
    warnings: tuple[str, ...] = field(default=())
    shape: dict | None = None
    figure_eight: dict | None = None

    @property
    def loiter_radius_m(self) -> float:
        """Param 3 of the loiter item: signed radius (m; negative = counter-clockwise).

        Whole metres, rounded up, for ArduPilot; the planned radius for PX4.
        """
        radius = self.radius_m
        if self.config.firmware == "ardupilot":
            radius = float(math.ceil(radius - 1e-9))
        return -self.sense * radius

    def items(self, vehicle: int) -> list[MissionItem]:
        """The mission items of UAV ``vehicle``, in the order flown (home not included).

        Raises
        ------
        ValueError
            ``vehicle`` is not a UAV of the plan.
        """
        if not 0 <= vehicle < len(self.uavs):
            raise ValueError(f"vehicle {vehicle} out of range: the plan has {len(self.uavs)} UAVs")
        uav = self.uavs[vehicle]
        lat, lon = float(uav.entry_lonlat[1]), float(uav.entry_lonlat[0])
        clat, clon = float(self.centre_lonlat[1]), float(self.centre_lonlat[0])
        px4 = self.config.firmware == "px4"
        yaw = math.nan if px4 else 0.0
        takeoff_at = (lat, lon) if px4 else (0.0, 0.0)
        alt, frame = float(uav.altitude_m), self.frame
        start = [
            MissionItem(
                MAV_CMD_NAV_TAKEOFF, frame, (TAKEOFF_PITCH_DEG, 0.0, 0.0, yaw, *takeoff_at, alt)
            ),
            MissionItem(
                MAV_CMD_DO_CHANGE_SPEED,
                MAV_FRAME_MISSION,
                (SPEED_TYPE_AIRSPEED, self.airspeed_mps, -1.0, 0.0, 0.0, 0.0, 0.0),
            ),
        ]
        if uav.loop_lonlat is None:
            return [
                *start,
                MissionItem(MAV_CMD_NAV_WAYPOINT, frame, (0.0, 0.0, 0.0, yaw, lat, lon, alt)),
                MissionItem(
                    MAV_CMD_NAV_LOITER_UNLIM,
                    frame,
                    (0.0, 0.0, self.loiter_radius_m, yaw, clat, clon, alt),
                ),
            ]
        loop = [
            MissionItem(MAV_CMD_NAV_WAYPOINT, frame, (0.0, 0.0, 0.0, yaw, float(y), float(x), alt))
            for x, y in uav.loop_lonlat
        ]
        repeats = PX4_JUMP_REPEATS if px4 else ARDUPILOT_JUMP_FOREVER
        jump = MissionItem(
            MAV_CMD_DO_JUMP, MAV_FRAME_MISSION, (LOOP_FIRST_ITEM, repeats, 0.0, 0.0, 0.0, 0.0, 0.0)
        )
        return [*start, *loop, jump]

    def to_dict(self) -> dict:
        """The ``mission`` part of ``plan.json``: options, home, frame, airspeed, warnings."""
        home = _place(self.home_lonlat, self.home_xy) | {"ground_m": float(self.home_ground_m)}
        return {
            **self.config.to_dict(),
            "airspeed_mps": float(self.airspeed_mps),
            "home": home,
            "altitude_frame": "amsl" if self.frame == MAV_FRAME_GLOBAL else "above_home",
            "loiter_radius_m": float(self.loiter_radius_m),
            "warnings": list(self.warnings),
            **({} if self.shape is None else {"loop": dict(self.shape)}),
        }

    def vehicle_fields(self, vehicle: int) -> dict:
        """UAV ``vehicle``'s mission facts for ``plan.json`` ``vehicles``: entry and altitude."""
        uav = self.uavs[vehicle]
        fields = {
            "entry": _place(uav.entry_lonlat, uav.entry_xy),
            "altitude_m": float(uav.altitude_m),
        }
        command = self.figure_eight_command(vehicle)
        if command is not None:
            fields["figure_eight_command"] = {
                "command": command.command,
                "frame": command.frame,
                "params": [None if math.isnan(p) else float(p) for p in command.params],
                "use": "COMMAND_INT (not a mission item): PX4 >= 1.15 built with "
                "CONFIG_FIGURE_OF_EIGHT flies it in Hold mode",
            }
        return fields

    def figure_eight_command(self, vehicle: int) -> MissionItem | None:
        """PX4's ``MAV_CMD_DO_FIGURE_EIGHT`` for UAV ``vehicle`` on a figure eight, else None.

        Param 1: major radius (m), negative: the lobe on the orientation's side
        flown counter-clockwise (the plan's); 2: minor radius (the lobes', m); 3:
        NaN (unused); 4: orientation of the major axis (rad from true north,
        clockwise, in [-pi, pi)); 5-7: the centre and the UAV's altitude. A
        command, not a mission item (module docstring); for PX4 only.
        """
        if self.figure_eight is None or self.config.firmware != "px4":
            return None
        f = self.figure_eight
        lon, lat = (float(v) for v in self.centre_lonlat)
        return MissionItem(
            MAV_CMD_DO_FIGURE_EIGHT,
            self.frame,
            (
                f["major_radius_m"], f["minor_radius_m"], math.nan, f["orientation_rad"],
                lat, lon, float(self.uavs[vehicle].altitude_m),
            ),
        )  # fmt: skip


def _place(lonlat: ArrayLike, xy: ArrayLike) -> dict[str, float]:
    """A point as ``plan.json`` records it: ``lon``, ``lat`` (degrees), ``x``, ``y`` (m, World CRS).

    Examples
    --------
    >>> _place((13.4, 52.5), np.array([1.0, 2.0]))
    {'lon': 13.4, 'lat': 52.5, 'x': 1.0, 'y': 2.0}
    """
    (lon, lat), (x, y) = (np.asarray(v, float).reshape(2) for v in (lonlat, xy))
    return {"lon": float(lon), "lat": float(lat), "x": float(x), "y": float(y)}


def _lonlat(world: World, xy: np.ndarray) -> np.ndarray:
    """Degrees ``(N, 2)`` of World points ``(N, 2)`` (m)."""
    lon, lat = world.to_lonlat(xy[:, 0], xy[:, 1])
    return np.column_stack([np.asarray(lon, float), np.asarray(lat, float)])


def _no_fly(plan: Plan) -> shapely.Geometry | None:
    """The union of the plan's no-fly polygons (m, World CRS), or None."""
    zones = plan.config.no_fly
    return shapely.union_all(np.asarray(zones, dtype=object)) if zones else None


def default_home(plan: Plan, world: World) -> np.ndarray:
    """The open ground nearest the orbit centre, away from buildings and no-fly zones.

    Parameters
    ----------
    plan : Plan
        Gives the orbit centre and the no-fly zones.
    world : World
        Gives the footprints and the map.

    Returns
    -------
    ndarray (2,)
        Home (m, World CRS): on the map (and its DEM), at least
        :data:`HOME_STANDOFF_M` from every footprint and no-fly zone, and
        where the map is known (its coverage) unless the plan takes the space
        beyond it to be empty (``unknown="open"``).

    Raises
    ------
    InputError
        No such point within 1 km of the centre.
    """
    return open_ground_near(
        world, plan.centre_xy, avoid=_no_fly(plan), standoff_m=HOME_STANDOFF_M,
        in_coverage=plan.config.unknown == "blocked",
    )  # fmt: skip


def _checked_home(plan: Plan, world: World, lonlat: tuple[float, float]) -> np.ndarray:
    """A given home (degrees) in the World CRS (m); refused in a building, a zone, off the map."""
    xy = np.array(world.to_local(*lonlat), dtype=float)
    where = f"home {lonlat[0]:.6f},{lonlat[1]:.6f}"
    x, y = xy[:1], xy[1:]
    b = world.bounds
    on_map = b[0] <= xy[0] <= b[2] and b[1] <= xy[1] <= b[3]
    if not on_map or not np.isfinite(world.ground_z(x, y)).all():
        raise InputError(f"{where} is outside the map", params=("home_lonlat",))
    zones = _no_fly(plan)
    in_zone = zones is not None and bool(shapely.intersects_xy(zones, xy[0], xy[1]))
    in_building = bool(world.inside_building(x, y).any())
    if in_zone:
        also = " (and inside a building)" if in_building else ""
        raise InputError(f"{where} is inside a no-fly zone{also}", params=("home_lonlat",))
    if in_building:
        raise InputError(f"{where} is inside a building", params=("home_lonlat",))
    return xy


def _fence(plan: Plan, world: World) -> tuple[np.ndarray, ...]:
    """The plan's no-fly polygons as clockwise ``[lat, lon]`` rings (not closed)."""
    if not plan.config.no_fly:
        return ()
    parts = shapely.get_parts(np.asarray(plan.config.no_fly, dtype=object))
    polygons = parts[shapely.get_type_id(parts) == shapely.GeometryType.POLYGON]
    # clockwise in (x = east, y = north), hence on a map of lon / lat too
    rings = shapely.get_exterior_ring(shapely.orient_polygons(polygons, exterior_cw=True))
    fences = []
    for ring in rings:
        lonlat = _lonlat(world, shapely.get_coordinates(ring)[:-1])
        fences.append(lonlat[:, ::-1])
    return tuple(fences)


def _separation_warnings(plan: Plan, altitudes: np.ndarray, entries: np.ndarray) -> list[str]:
    """Warnings for pairs of UAVs at one altitude whose entry points (m) are closer than
    :data:`MIN_SEPARATION_M`."""
    chord = np.hypot(*(entries[:, None, :] - entries[None, :, :]).transpose(2, 0, 1))
    same_level = np.abs(altitudes[:, None] - altitudes[None, :]) < 1.0
    i, j = np.nonzero(np.triu(same_level & (chord < MIN_SEPARATION_M), k=1))
    return [
        f"UAVs {a} and {b} share one altitude ({altitudes[a]:.1f} m) and enter the orbit "
        f"{chord[a, b]:.0f} m apart: separate them in height (altitude step) or time"
        for a, b in zip(i, j, strict=True)
    ]


def _transit_warnings(
    plan: Plan, world: World, home_xy: np.ndarray, entries: np.ndarray, altitudes_amsl: np.ndarray
) -> list[str]:
    """Warnings for UAVs whose straight transit home -> entry passes below the plan's clearance.

    The transit is checked at the UAV's altitude (the climb-out is the
    operator's), every :data:`TRANSIT_STEP_M` metres, in one batched query.
    """
    length = np.hypot(*(entries - home_xy).T)
    n = int(max(2, np.ceil(length.max() / TRANSIT_STEP_M) + 1))
    t = np.linspace(0.0, 1.0, n)
    xy = home_xy + t[None, :, None] * (entries - home_xy)[:, None, :]  # (K, n, 2)
    z = np.broadcast_to(altitudes_amsl[:, None], xy.shape[:2])
    clearance = world.clearance(np.column_stack([xy.reshape(-1, 2), z.ravel()]))
    low = clearance.reshape(xy.shape[:2]).min(axis=1)
    limit = plan.config.clearance_m
    return [
        f"UAV {k}: the straight transit from home to its entry point passes {low[k]:.0f} m "
        f"from obstacles (less than the clearance {limit:g} m)"
        for k in np.flatnonzero(low < limit)
    ]


def plan_missions(plan: Plan, world: World, config: MissionConfig | None = None) -> Missions:
    """The missions of a plan's UAVs (see the module docstring for the items).

    Parameters
    ----------
    plan : Plan
        The plan: orbit, phases, altitude, airspeed (``config.airspeed_mps``), no-fly zones.
    world : World
        Gives lon/lat, the ground, the footprints and the obstacles.
    config : MissionConfig, optional
        Firmware, altitude step, home (default :class:`MissionConfig`).

    Returns
    -------
    Missions

    Raises
    ------
    InputError
        A given home inside a building or a no-fly zone, or off the map; no
        open ground for a default home.
    """
    config = MissionConfig() if config is None else config
    if config.home_lonlat is None:
        home = default_home(plan, world)
    else:
        home = _checked_home(plan, world, config.home_lonlat)
    ground = float(np.asarray(world.ground_z(home[:1], home[1:]), float)[0])
    with_dem = world.terrain is not None
    home_ground = ground if with_dem else 0.0
    steps = config.altitude_step_m * np.arange(plan.n_uavs)
    altitudes_amsl = plan.altitude_m + steps  # z of the World (0 = ground without a DEM)
    centre_ground = float(np.asarray(world.ground_z(*np.asarray(plan.centre_xy, float)), float))
    top = float(altitudes_amsl[-1]) - (centre_ground if np.isfinite(centre_ground) else 0.0)
    if top > MAX_ALTITUDE_M:
        raise InputError(
            f"altitude_step_m {fmt_number(config.altitude_step_m)} puts UAV {plan.n_uavs - 1} "
            f"{fmt_number(top, 0)} m above the ground at the orbit centre, more than "
            f"{fmt_number(MAX_ALTITUDE_M)} m; give a smaller step",
            params=("altitude_step_m",),
        )
    entries = plan.loop.uav_positions(0.0)[:, :2]
    entry_lonlat = _lonlat(world, entries)
    centre_lonlat = _lonlat(world, np.asarray(plan.centre_xy, float)[None])[0]
    shape = plan.shape
    loops = [] if shape is None else [waypoint_loop(shape, float(p)) for p in plan.phases_rad]
    loop_lonlat: list[np.ndarray | None] = [_lonlat(world, w.xy) for w in loops]
    loop_lonlat = loop_lonlat or [None] * plan.n_uavs
    uavs = tuple(
        UavMission(
            uav=k,
            phase_deg=float(np.degrees(plan.phases_rad[k])),
            entry_xy=entries[k],
            entry_lonlat=entry_lonlat[k],
            altitude_m=float(altitudes_amsl[k]),
            loop_lonlat=loop_lonlat[k],
        )
        for k in range(plan.n_uavs)
    )
    warnings = _separation_warnings(plan, altitudes_amsl, entries)
    warnings += _transit_warnings(plan, world, home, entries, altitudes_amsl)
    if shape is not None:
        w = loops[0]
        warnings.append(
            f"the {shape.kind} is flown as a loop of waypoints {w.spacing_m:.0f} m apart (legs "
            f"within {w.chord_deviation_m:.1f} m of it); an autopilot's guidance rounds the "
            "joints of its straights and turns, so the flown track strays farther from it than "
            "from a circle (measured in docs/shapes.md); the plan's clearance is of the shape"
        )
    return Missions(
        config=config,
        airspeed_mps=float(plan.config.airspeed_mps),
        home_xy=home,
        home_lonlat=_lonlat(world, home[None])[0],
        home_ground_m=home_ground,
        frame=MAV_FRAME_GLOBAL if with_dem else MAV_FRAME_GLOBAL_RELATIVE_ALT,
        centre_lonlat=centre_lonlat,
        radius_m=float(plan.radius_m),
        sense=plan.orbit.sense if plan.shape is None else 1.0,
        uavs=uavs,
        fence=_fence(plan, world),
        warnings=tuple(warnings),
        shape=_loop_facts(plan, loops, config),
        figure_eight=_figure_eight(plan, world),
    )


def _loop_facts(plan: Plan, loops: list[WaypointLoop], config: MissionConfig) -> dict | None:
    """``plan.json`` ``mission.loop`` of a loiter shape's waypoint loops (None on a circle)."""
    if plan.shape is None:
        return None
    return {
        "kind": plan.shape.kind,
        "waypoints": [len(w.xy) for w in loops],
        "spacing_m": float(max(w.spacing_m for w in loops)),
        "chord_deviation_m": float(max(w.chord_deviation_m for w in loops)),
        "jump_to_item": LOOP_FIRST_ITEM,
        "jump_repeats": PX4_JUMP_REPEATS if config.firmware == "px4" else ARDUPILOT_JUMP_FOREVER,
    }


def _figure_eight(plan: Plan, world: World) -> dict | None:
    """PX4's figure-eight parameters of a figure-eight plan (None for other shapes).

    The orientation is the major axis' bearing (clockwise from the grid's north, rad,
    in [-pi, pi)); the grid's north of a projected World CRS differs from true north
    by its convergence, which is measured here through lon/lat.
    """
    shape = plan.shape
    if not isinstance(shape, FigureEight):
        return None
    axis = np.array([math.cos(shape.orientation_rad), math.sin(shape.orientation_rad)])
    ends = _lonlat(world, np.stack([shape.centre_xy, shape.centre_xy + 100.0 * axis]))
    lat0 = math.radians(ends[0, 1])
    east = math.radians(ends[1, 0] - ends[0, 0]) * math.cos(lat0)
    north = math.radians(ends[1, 1] - ends[0, 1])
    bearing = math.atan2(east, north)
    return {
        "major_radius_m": -float(shape.half_length_m),
        "minor_radius_m": float(shape.lobe_radius_m),
        "orientation_rad": float((bearing + math.pi) % (2.0 * math.pi) - math.pi),
    }
