"""The planner's file outputs: ``orbits.geojson``, the missions, the figure, KML, and the set.

Every file is written atomically (:mod:`geotrack.outputs.atomic`); :func:`write_outputs`
writes the whole set through :class:`geotrack.outputs.OutputFolder`, so a
failed run leaves the folder as it was. The missions (QGroundControl
``.plan`` and ``.waypoints`` per UAV) are made by :mod:`geotrack.export.missions`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import shapely

from geotrack.config import PlanConfig
from geotrack.export.kml import AltitudeMode, plan_kml
from geotrack.export.mission_files import qgc_plan, waypoints_text
from geotrack.export.missions import Missions, plan_missions
from geotrack.export.plan_inputs import PlanInputs
from geotrack.export.plan_json import (
    ORBITS_GEOJSON,
    PLAN_JSON,
    PLAN_KML,
    PLAN_PNG,
    mission_file_name,
    plan_document,
    waypoints_file_name,
)
from geotrack.io.roads import as_network
from geotrack.outputs import Inputs, OutputFolder, Writer, with_world_sources, write_output_set
from geotrack.outputs.atomic import write_json, write_text
from geotrack.planner.result import Plan

if TYPE_CHECKING:
    from geotrack.world import World


def target_region(plan: Plan, world: World) -> shapely.Geometry:
    """The target region ``S_tgt`` of eq. 1, in the World CRS (m): where the samples were drawn.

    On roads (``target_model == "roads"``) the parts of the road network
    within network distance ``r_tgt`` of the target, as a MultiLineString
    (:meth:`geotrack.io.roads.RoadNetwork.segments_within`); otherwise the disc
    of radius ``r_tgt = t_opt * v_tgt`` around the target (a 256-gon) minus
    the building footprints it overlaps.

    Parameters
    ----------
    plan : Plan
        Gives the target position, ``r_tgt`` and the roads.
    world : World
        Gives the building footprints.

    Returns
    -------
    shapely.Geometry
        A MultiLineString on roads; a Polygon or MultiPolygon (possibly empty
        when buildings cover the disc) otherwise.
    """
    return region_around(world, plan.target_xy, plan.config)


def region_around(world: World, target_xy: np.ndarray, config: PlanConfig) -> shapely.Geometry:
    """The target region ``S_tgt`` around ``target_xy`` (m), by ``config``'s
    ``r_tgt_m``, ``target_model`` and ``roads`` (see :func:`target_region`)."""
    if config.target_model == "roads" and config.roads is not None:
        tx, ty = (float(v) for v in target_xy)
        segments = as_network(config.roads).segments_within(tx, ty, config.r_tgt_m)
        return shapely.multilinestrings(shapely.linestrings(segments))
    disc = shapely.Point(*target_xy).buffer(config.r_tgt_m, quad_segs=64)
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
      phase, ``radius_m`` from the centre, at ``altitude_m``; for a loiter
      shape its loop (``radius_m`` its half-length), with the properties
      ``shape`` (its kind) and ``length_m`` on every feature of the plan's loop;
    - ``start``: the point where UAV ``uav`` sits when UAV 0 is at the east
      point of the orbit (3-D);
    - ``centre``: the optimised orbit centre;
    - ``target``: the last known target position;
    - ``target_region``: ``S_tgt`` of eq. 1 where the samples were drawn
      (:func:`target_region`): the disc of radius ``r_tgt`` (``radius_m``)
      minus the building footprints (``footprints_subtracted`` is ``True``),
      or on roads the road segments within network distance ``r_tgt``
      (a MultiLineString, ``on_roads`` is ``True``);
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
    size: dict[str, object] = {
        "radius_m": float(plan.radius_m),
        "altitude_m": float(plan.altitude_m),
    }
    if plan.shape is not None:  # a loiter shape: what it is (a circle's features are as before)
        size |= {"shape": plan.shape.kind, "length_m": float(plan.shape.length_m)}
    phases = np.degrees(plan.phases_rad)
    orbit = plan.loop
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
            {**none, **region, **_region_kind(plan)},
        ),
        (
            initial,
            "initial_orbit",
            {
                "uav": 0,
                "phase_deg": 0.0,
                "radius_m": float(plan.config.radius_m),
                "altitude_m": float(plan.altitude_m),
            },
        ),
    ]
    return {
        "type": "FeatureCollection",
        "features": [_feature(_to_lonlat(world, g), kind, **props) for g, kind, props in shapes],
    }


def _region_kind(plan: Plan) -> dict[str, bool]:
    """Properties saying what the target region of :func:`target_region` is."""
    on_roads = plan.config.target_model == "roads" and plan.config.roads is not None
    return {"on_roads": True} if on_roads else {"footprints_subtracted": True}


def write_orbits_geojson(plan: Plan, world: World, path: str | os.PathLike) -> Path:
    """Write :func:`orbits_geojson` to ``path`` atomically.

    Parameters
    ----------
    plan, world
        As :func:`orbits_geojson`.
    path : path-like
        Destination file (normally ``orbits.geojson``).

    Returns
    -------
    Path
        ``path``.
    """
    return write_json(path, orbits_geojson(plan, world))


def mission_writer(
    make: Callable[[Missions, int], dict | str], missions: Missions, vehicle: int
) -> Callable[[Path], Path]:
    """A writer of UAV ``vehicle``'s mission file: JSON of a dict, or the text returned."""

    def write(path: Path) -> Path:
        content = make(missions, vehicle)
        return write_text(path, content) if isinstance(content, str) else write_json(path, content)

    return write


def write_outputs(
    plan: Plan,
    world: World,
    out_dir: str | os.PathLike | OutputFolder,
    *,
    inputs: Inputs | None = None,
    missions: Missions | None = None,
    plan_inputs: PlanInputs | None = None,
    basemap: str | os.PathLike | None = None,
) -> dict[str, Path]:
    """Write ``plan.json``, ``orbits.geojson``, the missions, ``plan.png`` and ``plan.kml``.

    The missions of each UAV ``K`` (:mod:`geotrack.export.missions`):
    ``mission-uavK.plan`` (QGroundControl) and
    ``mission-uavK.waypoints`` (``QGC WPL 110``). ``plan.kml``
    (:func:`geotrack.export.kml.write_plan_kml`) shows the target region of
    :func:`target_region`; its altitudes are ``absolute`` (AMSL) with a DEM,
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
    missions : Missions, optional
        The plan's missions (default :func:`geotrack.export.missions.plan_missions`
        with its default options).
    plan_inputs : PlanInputs, optional
        What the plan was made from, recorded in ``plan.json`` ``inputs``.
    basemap : path-like, optional
        A local GeoTIFF drawn under the map of ``plan.png``.

    Returns
    -------
    dict of str to Path
        ``{"plan_json", "orbits_geojson", "mission-uavK"...,
        "waypoints-uavK"..., "plot", "kml"}`` to the files written into ``out_dir``.
    """
    from geotrack.export.figures import save_plan_png  # matplotlib only when writing outputs

    uav_missions = plan_missions(plan, world) if missions is None else missions
    return write_plan_set(
        out_dir,
        world,
        inputs,
        document=lambda: plan_document(plan, missions=uav_missions, inputs=plan_inputs),
        geojson=lambda: orbits_geojson(plan, world),
        missions=[(k, uav_missions, k) for k in range(plan.n_uavs)],
        figure=lambda p: save_plan_png(plan, world, p, basemap=basemap),
        kml=lambda mode: plan_kml(plan, region=target_region(plan, world), altitude_mode=mode),
    )


def write_plan_set(
    out_dir: str | os.PathLike | OutputFolder,
    world: World,
    inputs: Inputs | None,
    *,
    document: Callable[[], dict],
    geojson: Callable[[], dict],
    missions: Sequence[tuple[int, Missions, int]],
    figure: Writer,
    kml: Callable[[AltitudeMode], str],
) -> dict[str, Path]:
    """The output set of a plan, for one target (:func:`write_outputs`) or several
    (:func:`geotrack.export.fleet_outputs.write_fleet_outputs`).

    Parameters
    ----------
    out_dir, world, inputs
        As :func:`write_outputs`.
    document, geojson : callable
        ``plan.json``'s and ``orbits.geojson``'s documents.
    missions : sequence of (int, Missions, int)
        Per UAV of the set, in order: its number (its files' names), the missions
        it is in and its index there.
    figure : callable
        Writes ``plan.png`` to the path it is given.
    kml : callable
        ``plan.kml``'s text for an altitude mode: ``absolute`` (AMSL) with a
        DEM, ``relativeToGround`` without one (the World's ground is then z = 0).

    Returns
    -------
    dict of str to Path
        As :func:`write_outputs`.
    """
    writers: dict[str, tuple[str, Writer]] = {
        "plan_json": (PLAN_JSON, lambda p: write_json(p, document())),
        "orbits_geojson": (ORBITS_GEOJSON, lambda p: write_json(p, geojson())),
    }
    for uav, uav_missions, k in missions:
        name = mission_file_name(uav)
        writers[name.removesuffix(".plan")] = (name, mission_writer(qgc_plan, uav_missions, k))
    for uav, uav_missions, k in missions:
        writers[f"waypoints-uav{uav}"] = (
            waypoints_file_name(uav),
            mission_writer(waypoints_text, uav_missions, k),
        )
    writers["plot"] = (PLAN_PNG, figure)
    mode: AltitudeMode = "absolute" if world.terrain is not None else "relativeToGround"
    writers["kml"] = (PLAN_KML, lambda p: write_text(p, kml(mode)))
    return write_output_set(out_dir, writers, inputs=with_world_sources(inputs, world))
