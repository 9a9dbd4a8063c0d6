"""The planner's file outputs: ``orbits.geojson``, QGroundControl ``.plan``, KML, and the set.

Every file is written atomically (:mod:`geotrack.atomic`); :func:`write_outputs`
writes the whole set through :class:`geotrack.outputs.OutputFolder`, so a
failed run leaves the folder as it was.

Orbit direction
---------------
The planned orbit is flown counter-clockwise seen from above (orbit angles
grow counter-clockwise from east, docs/architecture.md § Frames). MAVLink's
``MAV_CMD_NAV_LOITER_UNLIM`` takes the loiter radius in param 3, positive for
clockwise, negative for counter-clockwise, so the missions carry
``param3 = -radius_m``.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
import shapely

from geotrack.atomic import write_json
from geotrack.kml import AltitudeMode, write_plan_kml
from geotrack.outputs import Inputs, OutputFolder, with_world_sources, write_output_set
from geotrack.planfile import (
    ORBITS_GEOJSON,
    PLAN_JSON,
    PLAN_KML,
    PLAN_PNG,
    mission_file_name,
    write_plan_json,
)
from geotrack.result import Plan

if TYPE_CHECKING:
    from geotrack.world import World

# MAVLink constants (common.xml).
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_TAKEOFF = 22
MAV_FRAME_GLOBAL = 0  # altitude above mean sea level
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3  # altitude above the home position
MAV_TYPE_FIXED_WING = 1
FIRMWARE_TYPES = {"px4": 12, "ardupilot": 3}  # MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_ARDUPILOTMEGA
# QGroundControl's AltMode values for each MAVLink frame used here.
QGC_ALTITUDE_MODES = {MAV_FRAME_GLOBAL: 2, MAV_FRAME_GLOBAL_RELATIVE_ALT: 1}
TAKEOFF_PITCH_DEG = 15.0  # minimum climb pitch of a fixed-wing takeoff (param 1)


def target_region(plan: Plan, world: World) -> shapely.Geometry:
    """The target region ``S_tgt`` of eq. 1, in the World CRS (m).

    The disc of radius ``r_tgt = t_opt * v_tgt`` around the target (a
    256-gon) minus the building footprints it overlaps.

    Parameters
    ----------
    plan : Plan
        Gives the target position and ``r_tgt``.
    world : World
        Gives the building footprints.

    Returns
    -------
    shapely.Geometry
        A Polygon or MultiPolygon (possibly empty when buildings cover the disc).
    """
    disc = shapely.Point(*plan.target_xy).buffer(plan.config.r_tgt_m, quad_segs=64)
    footprints = np.asarray(world.buildings.geometry.values)
    hits = world.buildings.sindex.query(disc, predicate="intersects")
    if len(hits) == 0:
        return disc
    return disc.difference(shapely.union_all(footprints[hits]))


def _to_lonlat(world: World, geom: shapely.Geometry) -> shapely.Geometry:
    """``geom`` with its x, y (m, World CRS) replaced by lon, lat (degrees); z kept."""

    def xy_to_lonlat(coords: np.ndarray) -> np.ndarray:
        lon, lat = world.to_lonlat(coords[:, 0], coords[:, 1])
        return np.column_stack([lon, lat, coords[:, 2:]])

    return shapely.transform(geom, xy_to_lonlat, include_z=shapely.has_z(geom))


def _feature(geom: shapely.Geometry, kind: str, **props: object) -> dict:
    return {
        "type": "Feature",
        "geometry": shapely.geometry.mapping(geom),
        "properties": {"kind": kind, **props},
    }


def orbits_geojson(plan: Plan, world: World, n_vertices: int = 181) -> dict:
    """The plan's geometry as an RFC 7946 GeoJSON FeatureCollection (EPSG:4326).

    Coordinates are ``[lon, lat]`` or ``[lon, lat, z]`` with ``z`` the altitude
    (m) above mean sea level (above the flat ground when the World has no
    DEM). Every feature has the properties ``kind``, ``uav``, ``phase_deg``,
    ``radius_m`` and ``altitude_m`` (``None`` where they do not apply):

    - ``orbit``: UAV ``uav``'s circle, a closed 3-D LineString starting at its
      phase, ``radius_m`` from the centre, at ``altitude_m``;
    - ``start``: the point where UAV ``uav`` sits when UAV 0 is at the east
      point of the orbit (3-D);
    - ``centre``: the optimised orbit centre;
    - ``target``: the last known target position;
    - ``target_region``: ``S_tgt`` of eq. 1, the disc of radius ``r_tgt``
      (``radius_m``) minus the building footprints (``footprints_subtracted``
      is ``True``);
    - ``initial_orbit``: the orbit centred on the target, of the configured radius
      ``config.radius_m`` (the optimised one may differ), for comparison.

    Parameters
    ----------
    plan : Plan
        The plan.
    world : World
        Supplies ``to_lonlat`` and the footprints.
    n_vertices : int
        Vertices of each orbit LineString, first == last (181 = every 2 degrees).

    Returns
    -------
    dict
        The FeatureCollection.
    """
    size: dict[str, float | None] = {
        "radius_m": float(plan.radius_m),
        "altitude_m": float(plan.altitude_m),
    }
    phases = np.degrees(plan.phases_rad)
    orbit = plan.orbit
    start = orbit.uav_positions(0.0)
    shapes = []
    for k in range(plan.n_uavs):
        props = {"uav": k, "phase_deg": float(phases[k]), **size}
        line = orbit.outline(n_vertices, start_rad=orbit.phases_rad[k])
        shapes.append((shapely.LineString(line), "orbit", props))
        shapes.append((shapely.Point(start[k]), "start", props))
    initial = shapely.LineString(plan.initial_orbit.outline(n_vertices))
    none: dict[str, float | None] = {"uav": None, "phase_deg": None}
    region: dict[str, float | None] = {"radius_m": float(plan.config.r_tgt_m), "altitude_m": None}
    shapes += [
        (shapely.Point(*plan.centre_xy), "centre", {**none, **size}),
        (shapely.Point(*plan.target_xy), "target", {**none, "radius_m": None, "altitude_m": None}),
        (
            target_region(plan, world),
            "target_region",
            {**none, **region, "footprints_subtracted": True},
        ),
        (
            initial,
            "initial_orbit",
            {"uav": 0, "phase_deg": 0.0, **size, "radius_m": float(plan.config.radius_m)},
        ),
    ]
    return {
        "type": "FeatureCollection",
        "features": [_feature(_to_lonlat(world, g), kind, **props) for g, kind, props in shapes],
    }


def write_orbits_geojson(plan: Plan, world: World, path: str | os.PathLike) -> Path:
    """Write :func:`orbits_geojson` to ``path`` atomically.

    Parameters
    ----------
    plan : Plan
        The plan.
    world : World
        Supplies ``to_lonlat`` and the footprints.
    path : path-like
        Destination file (normally ``orbits.geojson``).

    Returns
    -------
    Path
        ``path``.
    """
    return write_json(path, orbits_geojson(plan, world))


def _simple_item(jump_id: int, command: int, params: list, altitude: float, frame: int) -> dict:
    """A QGroundControl SimpleItem: ``params`` 1-6, then ``altitude`` (m) in ``frame``."""
    return {
        "AMSLAltAboveTerrain": None,
        "Altitude": altitude,
        "AltitudeMode": QGC_ALTITUDE_MODES[frame],
        "autoContinue": True,
        "command": command,
        "doJumpId": jump_id,
        "frame": frame,
        "params": [*params, altitude],
        "type": "SimpleItem",
    }


def qgc_plan(
    plan: Plan,
    world: World,
    vehicle: int = 0,
    *,
    firmware: Literal["px4", "ardupilot"] = "px4",
    cruise_speed_mps: float = 15.0,
) -> dict:
    """A QGroundControl plan file (``"fileType": "Plan"``) for UAV ``vehicle``.

    The mission (fixed wing):

    1. ``MAV_CMD_NAV_TAKEOFF`` (22) at the planned home position, climbing to
       the orbit altitude (param 1 = minimum pitch, 15 degrees);
    2. ``MAV_CMD_NAV_WAYPOINT`` (16) at the UAV's start point on the orbit, so
       that it joins the circle at its phase;
    3. ``MAV_CMD_NAV_LOITER_UNLIM`` (17) at the orbit centre, param 3 =
       ``-radius_m`` (negative = counter-clockwise, the planned direction), at
       the orbit altitude.

    Altitudes: with a DEM the plan's altitude is above mean sea level and the
    items use MAV_FRAME_GLOBAL (0, QGroundControl's absolute mode); without
    one the World's ground is the plane z = 0, the altitude is a height above
    that ground, and the items use MAV_FRAME_GLOBAL_RELATIVE_ALT (3, above
    home; QGroundControl's relative mode), so a vehicle homed on the ground
    flies at the planned height whatever the local elevation.

    The planned home position is under the orbit centre, at the ground height
    of the target (m AMSL; 0 without a DEM); QGroundControl replaces it with
    the vehicle's real home once connected. No-fly polygons of the plan become exclusion
    polygons of the geofence. Holding the phase relative to the other UAVs is
    up to the operator (``plan.json`` ``vehicles``): a loiter item cannot say it.

    Parameters
    ----------
    plan : Plan
        The plan.
    world : World
        Supplies ``to_lonlat`` and ``ground_z``.
    vehicle : int
        Which UAV (0 .. n_uavs - 1).
    firmware : {"px4", "ardupilot"}
        Autopilot firmware recorded in the file (``firmwareType``).
    cruise_speed_mps : float
        Cruise speed (m/s) recorded in the file.

    Returns
    -------
    dict
        The plan file as JSON-ready data.
    """
    if not 0 <= vehicle < plan.n_uavs:
        raise ValueError(f"vehicle {vehicle} out of range: the plan has {plan.n_uavs} UAVs")
    altitude = float(plan.altitude_m)
    clon, clat = (float(v) for v in plan.centre_lonlat)
    start_xy = plan.orbit.uav_positions(0.0)[vehicle, :2]
    slon, slat = (float(np.asarray(v).item()) for v in world.to_lonlat(start_xy[0], start_xy[1]))
    ground = float(np.asarray(world.ground_z(plan.target_xy[0], plan.target_xy[1])).item())
    frame = MAV_FRAME_GLOBAL if world.terrain is not None else MAV_FRAME_GLOBAL_RELATIVE_ALT
    loiter_radius = -plan.orbit.sense * float(plan.radius_m)  # negative: counter-clockwise
    items = [
        _simple_item(n, command, params, altitude, frame)
        for n, (command, params) in enumerate(
            [
                (MAV_CMD_NAV_TAKEOFF, [TAKEOFF_PITCH_DEG, 0, 0, None, clat, clon]),
                (MAV_CMD_NAV_WAYPOINT, [0, 0, 0, None, slat, slon]),
                (MAV_CMD_NAV_LOITER_UNLIM, [0, 0, loiter_radius, None, clat, clon]),
            ],
            start=1,
        )
    ]
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE_TYPES[firmware],
            "vehicleType": MAV_TYPE_FIXED_WING,
            "globalPlanAltitudeMode": QGC_ALTITUDE_MODES[frame],
            "cruiseSpeed": float(cruise_speed_mps),
            "hoverSpeed": 5.0,
            "plannedHomePosition": [clat, clon, ground],
            "items": items,
        },
        "geoFence": {"version": 2, "circles": [], "polygons": _fence_polygons(plan, world)},
        "rallyPoints": {"version": 2, "points": []},
    }


def _fence_polygons(plan: Plan, world: World) -> list[dict]:
    """The plan's no-fly polygons as QGroundControl exclusion polygons ([lat, lon] vertices)."""
    if not plan.config.no_fly:
        return []
    parts = shapely.get_parts(np.asarray(plan.config.no_fly, dtype=object))
    rings = shapely.get_exterior_ring(parts[shapely.get_type_id(parts) == 3])  # 3 = Polygon
    fences = []
    for ring in rings:
        lon, lat = world.to_lonlat(*shapely.get_coordinates(ring)[:-1].T)
        fences.append(
            {
                "inclusion": False,
                "polygon": np.column_stack([lat, lon]).tolist(),
                "version": 1,
            }
        )
    return fences


def write_qgc_plan(
    plan: Plan,
    world: World,
    path: str | os.PathLike,
    vehicle: int = 0,
    *,
    firmware: Literal["px4", "ardupilot"] = "px4",
    cruise_speed_mps: float = 15.0,
) -> Path:
    """Write :func:`qgc_plan` for UAV ``vehicle`` to ``path`` atomically.

    Parameters
    ----------
    plan : Plan
        The plan.
    world : World
        Supplies ``to_lonlat`` and ``ground_z``.
    path : path-like
        Destination file (``mission.plan``, ``mission-uavK.plan``).
    vehicle : int
        Which UAV.
    firmware, cruise_speed_mps
        As :func:`qgc_plan`.

    Returns
    -------
    Path
        ``path``.
    """
    doc = qgc_plan(plan, world, vehicle, firmware=firmware, cruise_speed_mps=cruise_speed_mps)
    return write_json(path, doc)


def write_outputs(
    plan: Plan,
    world: World,
    out_dir: str | os.PathLike | OutputFolder,
    *,
    inputs: Inputs | None = None,
) -> dict[str, Path]:
    """Write ``plan.json``, ``orbits.geojson``, the missions, ``plan.png`` and ``plan.kml``.

    ``plan.kml`` (:func:`geotrack.kml.write_plan_kml`) shows the target region
    of :func:`target_region`; its altitudes are ``absolute`` (AMSL) with a DEM,
    ``relativeToGround`` without one (the World's ground is then z = 0).

    The set replaces the folder's content as a whole, with a
    ``manifest.json`` (:class:`geotrack.outputs.OutputFolder`): on an error
    the folder is left as it was.

    Parameters
    ----------
    plan : Plan
        The plan.
    world : World
        The World it was planned in.
    out_dir : path-like or OutputFolder
        Output folder (created when missing), or one already entered.
    inputs : mapping of parameter name to path, optional
        Input files that no output may replace (for a new ``OutputFolder``);
        the files the World was read from are protected in any case.

    Returns
    -------
    dict of str to Path
        ``{"plan_json", "orbits_geojson", "mission", "mission-uavK"..., "plot",
        "kml"}`` to the files written into ``out_dir``.
    """
    from geotrack.plot import save_plan_png  # matplotlib only when writing outputs

    writers = {
        "plan_json": (PLAN_JSON, lambda p: write_plan_json(plan, p)),
        "orbits_geojson": (ORBITS_GEOJSON, lambda p: write_orbits_geojson(plan, world, p)),
    }
    for k in range(plan.n_uavs):
        name = mission_file_name(k)
        writers[name.removesuffix(".plan")] = (
            name,
            functools.partial(write_qgc_plan, plan, world, vehicle=k),
        )
    writers["plot"] = (PLAN_PNG, lambda p: save_plan_png(plan, world, p))
    mode: AltitudeMode = "absolute" if world.terrain is not None else "relativeToGround"
    writers["kml"] = (
        PLAN_KML,
        lambda p: write_plan_kml(plan, p, region=target_region(plan, world), altitude_mode=mode),
    )
    return write_output_set(out_dir, writers, inputs=with_world_sources(inputs, world))
