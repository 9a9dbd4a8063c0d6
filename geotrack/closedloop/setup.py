"""Setting up a mission: the target's motion, where it starts, the roads it drives, how long.

The target moves along a given track (a GeoJSON / GPX file), drives at random
on a road network, or walks freely over open ground (:func:`target_motion`).
Generated motion starts at a given point or on the open ground nearest the
map centre (:func:`default_start`); road networks are clipped to the map so
that random drives stay on it (:func:`map_road_network`).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np
import shapely
from numpy.typing import ArrayLike

from geotrack.closedloop.walks import free_walk, road_walk
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.io.roads import RoadNetwork
from geotrack.io.tracks import TargetTrack, read_track
from geotrack.world.open_ground import (
    check_off_buildings,
    check_on_map,
    open_ground_near,
    orbit_margin_m,
)

if TYPE_CHECKING:
    from geotrack.world import World

#: Mission length (s) when neither a duration nor a timed track gives one.
DEFAULT_DURATION_S = 300.0


def map_road_network(path: str | os.PathLike, world: World) -> RoadNetwork:
    """The road network of a file, clipped to the map (random drives stay on it).

    Parameters
    ----------
    path : path-like
        Road lines (any GIS line layer, or OSM highways; :func:`geotrack.io.vector.read_roads`).
    world : World
        Gives the CRS and the map's bounds.

    Returns
    -------
    RoadNetwork

    Raises
    ------
    InputError
        Unreadable file, or no road on the map.
    """
    from geotrack.io.vector import read_roads

    lines = read_roads(path, crs=world.crs).clip(shapely.box(*world.bounds))
    if lines.empty:
        raise InputError(f"{path}: no road on the map")
    return RoadNetwork.from_lines(lines)


def default_start(world: World) -> np.ndarray:
    """The open ground nearest the centre of the map's bounds (m, World CRS)."""
    b = world.bounds
    return open_ground_near(world, np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2]))


def target_motion(
    world: World,
    start_xy: ArrayLike,
    duration_s: float,
    config: PlanConfig,
    rng: np.random.Generator | None = None,
    *,
    roads: RoadNetwork | None = None,
    track_file: str | os.PathLike | None = None,
    track_speed_mps: float | None = None,
) -> TargetTrack:
    """The target's motion: the given track, a random drive on ``roads``, or a free walk.

    Parameters
    ----------
    world : World
        The map.
    start_xy : ndarray (2,)
        Start of generated motion (m, World CRS; snapped onto the roads).
    duration_s : float
        Length of generated motion (s).
    config : PlanConfig
        ``target_speed_mps`` bounds generated motion (m/s); ``radius_m`` and
        ``r_tgt_m`` keep a free walk far enough from the DEM's edge.
    rng : numpy.random.Generator, optional
        Random source of generated motion (default: seeded by ``config.seed``).
    roads : RoadNetwork, optional
        Drive on this network.
    track_file : path-like, optional
        Read the track from this GeoJSON / GPX file (checked to stay on the map
        and off the buildings).
    track_speed_mps : float, optional
        Constant speed (m/s) along ``track_file`` (needed without timestamps).

    Returns
    -------
    TargetTrack
    """
    rng = np.random.default_rng(config.seed) if rng is None else rng
    start = np.asarray(start_xy, dtype=float)
    if track_file is not None:
        track = read_track(track_file, world.crs, speed_mps=track_speed_mps)
        return check_off_buildings(
            world, check_on_map(world, track, str(track_file)), str(track_file)
        )
    if roads is not None:
        return road_walk(roads, start, duration_s, config.target_speed_mps, rng)
    return free_walk(
        world,
        start,
        duration_s,
        config.target_speed_mps,
        rng,
        margin_m=orbit_margin_m(world, config),
    )


def mission_length(duration_s: float | None, track: TargetTrack, from_file: bool) -> float:
    """Mission length (s): the one given, else a track file's, else :data:`DEFAULT_DURATION_S`."""
    if duration_s:
        return float(duration_s)
    return track.duration_s if from_file else DEFAULT_DURATION_S
