"""Maps of any UAV positions: several orbits, a flown mission; computed in memory or tiled.

A visibility map is a function of the UAV positions at a sequence of steps:
``(n_steps, n_uavs, 3)``. One orbit gives its ``n_theta`` waypoints
(:meth:`geotrack.orbit.Orbit.waypoints`); this module gives

* :func:`fleet_waypoints`: several orbits flown at once (a fleet), step ``k``
  being waypoint ``k`` of every orbit, so that a cell counts as seen at step
  ``k`` when any UAV of any orbit sees it;
* :func:`read_uav_tracks`: the UAV positions of one strategy of a
  ``geotrack simulate`` mission (``tracks.geojson``), one step per logged time,
  so that the map is the fraction of the mission's time steps at which the
  flown UAVs saw each cell.

:class:`MapSteps` holds a map's UAV positions step by step with its lines of
sight (:meth:`MapSteps.of_orbits`: one orbit or a fleet, from
:class:`geotrack.maps.orbits.MapOrbit`; :meth:`MapSteps.of_tracks`: a
mission); :meth:`MapSteps.write_map` computes and writes the map, in memory
(:func:`geotrack.maps.raster.waypoints_raster`) or, city-wide, in tiles on Dask
(:func:`geotrack.maps.tiled.tiled_visibility`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from affine import Affine
from numpy.typing import NDArray
from rasterio.transform import array_bounds

from geotrack.config import PlanConfig, UnknownPolicy
from geotrack.errors import InputError
from geotrack.io.basemap import check_basemap, read_basemap
from geotrack.limits import check_memory, memory_budget
from geotrack.maps import tiled as tiled_maps
from geotrack.maps.files import preview_path, write_visibility_geotiff
from geotrack.maps.orbits import MapOrbit, map_extent, map_summary, sensor_tags
from geotrack.maps.preview import PreviewMarks
from geotrack.maps.raster import (
    BYTES_PER_POSITION,
    Method,
    Mode,
    check_map_size,
    raster_grid,
    waypoints_raster,
)
from geotrack.maps.tiled import WorldSource, tiled_visibility
from geotrack.orbit import Orbit
from geotrack.outputs import Inputs
from geotrack.sensor import Sensor

if TYPE_CHECKING:
    from geotrack.world import World

_DEFAULTS = PlanConfig()


def fleet_waypoints(orbits: Sequence[MapOrbit]) -> NDArray[np.float64]:
    """The UAV positions of several orbits flown together.

    Parameters
    ----------
    orbits : sequence of MapOrbit
        The orbits (m, World CRS; altitude AMSL), all with the same ``n_theta``.

    Returns
    -------
    ndarray (n_theta, n_uavs, 3)
        Waypoint ``k`` of every UAV of every orbit, orbit after orbit.

    Raises
    ------
    InputError
        No orbit, or orbits with different ``n_theta``.
    """
    if not orbits:
        raise InputError("no orbit given")
    counts = sorted({int(o.n_theta) for o in orbits})
    if len(counts) > 1:
        raise InputError(
            f"orbits have different numbers of waypoints ({', '.join(map(str, counts))}): "
            "a fleet's map needs the same n_theta for every orbit",
            params=("n_theta",),
        )
    n_positions = counts[0] * sum(o.orbit.n_uavs for o in orbits)
    check_memory(
        n_positions * BYTES_PER_POSITION,
        f"a map from {n_positions:,} UAV positions (waypoints x UAVs)",
        f"at most {memory_budget() // BYTES_PER_POSITION:,} positions fit",
    )
    return np.concatenate([o.orbit.waypoints(o.n_theta) for o in orbits], axis=1)


def read_uav_tracks(
    path: str | os.PathLike, world: World, strategy: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The UAV positions of one strategy of a simulated mission.

    Parameters
    ----------
    path : path-like
        ``tracks.geojson`` written by ``geotrack simulate`` (EPSG:4326
        LineStrings with properties ``strategy``, ``vehicle``, ``times_s``).
    world : World
        Gives the World CRS the positions are converted into.
    strategy : str
        The strategy whose UAVs are read (``centred``, ``paper``, ``global``).

    Returns
    -------
    times_s : ndarray (n_steps,)
        The logged times (s).
    positions : ndarray (n_steps, n_uavs, 3)
        UAV ``i`` at step ``k`` (m, World CRS; z AMSL), UAVs in vehicle order.

    Raises
    ------
    InputError
        Missing or malformed file, no UAV of ``strategy``, tracks whose times
        differ, or non-finite coordinates.
    """
    p = Path(path)
    name = str(p)
    if not p.is_file():
        raise InputError(f"{name}: tracks file not found")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
        feats = [
            f
            for f in doc["features"]
            if f["properties"]["strategy"] == strategy
            and str(f["properties"]["vehicle"]).startswith("uav")
        ]
        feats.sort(key=lambda f: int(str(f["properties"]["vehicle"])[3:]))
        tracks = [np.asarray(f["geometry"]["coordinates"], dtype=float) for f in feats]
        times = [np.asarray(f["properties"]["times_s"], dtype=float) for f in feats]
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{name}: not a tracks.geojson of 'geotrack simulate' ({exc})") from None
    if not feats:
        have = ", ".join(sorted({str(f["properties"].get("strategy")) for f in doc["features"]}))
        raise InputError(f"{name}: no UAV track of strategy {strategy!r} (has: {have})")
    if any(t.ndim != 2 or t.shape[1] != 3 for t in tracks):
        raise InputError(f"{name}: UAV tracks must be 3-D LineStrings (lon, lat, altitude)")
    if any(len(t) != len(times[0]) or not np.array_equal(t, times[0]) for t in times) or any(
        len(c) != len(times[0]) for c in tracks
    ):
        raise InputError(f"{name}: the UAV tracks of {strategy!r} do not share their times")
    coords = np.stack(tracks, axis=1)  # (n_steps, n_uavs, 3)
    if not np.isfinite(coords).all():
        raise InputError(f"{name}: non-finite coordinates in the tracks of {strategy!r}")
    x, y = world.to_local(coords[..., 0], coords[..., 1])
    return times[0], np.stack([np.asarray(x), np.asarray(y), coords[..., 2]], axis=-1)


@dataclass(frozen=True)
class MapSteps:
    """The UAV positions a visibility map is made of, step by step, and its lines of sight.

    Attributes
    ----------
    waypoints : ndarray (n_steps, n_uavs, 3)
        UAV ``i`` at step ``k`` (m, World CRS; z AMSL).
    target_xy : ndarray (2,)
        Where the map is centred by default (m).
    half_side_m : float
        Default half-side (m) of the mapped square.
    target_height_m : float
        Height of the target above the ground (m).
    sensor : Sensor
        Range and elevation limits (:class:`~geotrack.sensor.Sensor`): a line
        of sight outside them is not seen.
    unknown : {"blocked", "open"}
        A line of sight leaving the World's coverage: not seen, or as ray
        cast (:class:`~geotrack.los.costs.ExactLos`).
    tags : mapping
        GeoTIFF tags describing the steps.
    orbit : Orbit or None
        The (first) orbit, drawn on the preview; None for a flown mission.
    step : str
        What a step is, for messages: ``"waypoint"`` or ``"time step"``.
    """

    waypoints: np.ndarray
    target_xy: np.ndarray
    half_side_m: float
    target_height_m: float = _DEFAULTS.target_height_m
    sensor: Sensor = _DEFAULTS.sensor
    unknown: UnknownPolicy = _DEFAULTS.unknown
    tags: Mapping[str, object] = field(default_factory=dict)
    orbit: Orbit | None = None
    step: str = "waypoint"

    @classmethod
    def of_orbits(cls, orbits: Sequence[MapOrbit]) -> MapSteps:
        """One orbit, or a fleet on several flown together (:func:`fleet_waypoints`).

        A cell counts as seen at step ``k`` when any UAV of any orbit sees it
        from its waypoint ``k``. The map is centred on the first orbit's target.

        Raises
        ------
        InputError
            No orbit, different ``n_theta``, or orbits whose target height,
            sensor or unknown policy differ.
        """
        waypoints = fleet_waypoints(orbits)
        first = orbits[0]
        for key in ("target_height_m", "sensor", "unknown"):
            if any(getattr(o, key) != getattr(first, key) for o in orbits):
                raise InputError(
                    f"the plans differ in {key}; give one {key} for all of them", params=(key,)
                )
        tags = first.tags() | ({"orbits": len(orbits)} if len(orbits) > 1 else {})
        return cls(
            waypoints,
            first.target_xy,
            first.orbit.radius_m,
            first.target_height_m,
            first.sensor,
            first.unknown,
            tags,
            first.orbit,
        )

    @classmethod
    def of_tracks(
        cls,
        path: str | os.PathLike,
        world: World,
        strategy: str,
        *,
        target_height_m: float | None = None,
        sensor: Sensor | None = None,
        unknown: UnknownPolicy | None = None,
    ) -> MapSteps:
        """The UAVs of one strategy of a simulated mission (:func:`read_uav_tracks`).

        The map is centred on the mean UAV position; its default half-side
        reaches the furthest one. Target height default: :class:`PlanConfig`'s.

        Raises
        ------
        InputError
            As :func:`read_uav_tracks`.
        """
        _, waypoints = read_uav_tracks(path, world, strategy)
        flown = waypoints.reshape(-1, 3)[:, :2]
        centre = flown.mean(axis=0)
        height = _DEFAULTS.target_height_m if target_height_m is None else target_height_m
        tags: dict[str, object] = {
            "tracks": str(path),
            "strategy": strategy,
            "steps": len(waypoints),
            "target_height_m": height,
        }
        sensor = _DEFAULTS.sensor if sensor is None else sensor
        unknown = _DEFAULTS.unknown if unknown is None else unknown
        tags.update(sensor_tags(sensor) | {"unknown": unknown})
        half = float(np.abs(flown - centre).max())
        return cls(waypoints, centre, half, height, sensor, unknown, tags, None, "time step")

    def extent(
        self,
        world: World,
        *,
        area_lonlat: tuple[float, float, float, float] | None = None,
        around_m: float | None = None,
    ) -> tuple[float, float, float, float]:
        """The mapped extent (m): ``area_lonlat``, else a square of half-side
        ``around_m`` (default :attr:`half_side_m`) around :attr:`target_xy`."""
        half = self.half_side_m if around_m is None else around_m
        return map_extent(world, tuple(self.target_xy), half, area_lonlat)

    def preview_marks(
        self,
        world: World,
        values_shape: tuple[int, int],
        transform: Affine,
        *,
        basemap: str | os.PathLike | None = None,
    ) -> PreviewMarks | None:
        """What the PNG preview of an orbit's map marks and draws under it.

        Parameters
        ----------
        world : World
            Gives the ground at the map's cells (for the hillshade; none without a DEM).
        values_shape : (rows, cols)
            Shape of the map.
        transform : Affine
            Its pixel -> World CRS transform.
        basemap : path-like, optional
            A local GeoTIFF drawn under the map (:func:`geotrack.io.basemap.read_basemap`).

        Returns
        -------
        PreviewMarks or None
            For orbits: the (first) plan's target, the UAVs at step 0 (UAV 0
            of each orbit at its east point), the ground and the basemap;
            None for a flown mission (it has no one target).
        """
        if self.orbit is None:
            return None
        rows, cols = values_shape
        cx = transform.c + transform.a * (np.arange(cols) + 0.5)
        cy = transform.f + transform.e * (np.arange(rows) + 0.5)
        ground = None
        if world.terrain is not None:
            gx, gy = np.meshgrid(cx, cy)
            ground = np.asarray(world.ground_z(gx, gy), dtype=float).reshape(rows, cols)
        edges = array_bounds(rows, cols, transform)
        return PreviewMarks(
            target_xy=np.asarray(self.target_xy, float),
            uav_xy=np.asarray(self.waypoints[0, :, :2], float),
            ground=ground,
            basemap=None if basemap is None else read_basemap(basemap, world.crs, edges),
        )

    def write_map(
        self,
        world: World,
        out: str | os.PathLike,
        extent: Sequence[float],
        resolution_m: float,
        *,
        mode: Mode = "fraction",
        method: Method = "shadows",
        source: WorldSource | None = None,
        scheduler: str | None = None,
        n_workers: int | None = None,
        inputs: Inputs | None = None,
        progress: bool = False,
        basemap: str | os.PathLike | None = None,
    ) -> dict[str, Any]:
        """Compute the map and write it as a GeoTIFF with a PNG preview beside it.

        Maps of more than :data:`geotrack.maps.tiled.TILED_MIN_CELLS` cells
        are computed in tiles on Dask (workers rebuild the World from
        ``source``) and written as one COG; smaller ones in memory
        (:func:`geotrack.maps.raster.waypoints_raster`,
        :func:`~geotrack.maps.raster.write_visibility_geotiff`).

        Parameters
        ----------
        world : World
            The obstacles and the ground.
        out : path-like
            Output ``.tif``.
        extent : (xmin, ymin, xmax, ymax)
            Mapped extent (m, World CRS), e.g. :meth:`extent`.
        resolution_m : float
            Cell size (m).
        mode, method : str
            Cell value and how it is computed (:func:`~geotrack.maps.raster.visibility_raster`).
        source : WorldSource, optional
            The files ``world`` was built from; needed for a tiled map.
        scheduler, n_workers : optional
            Dask scheduler address or local workers, for a tiled map only.
        inputs : mapping of parameter name to path(s), optional
            Input files that no output may replace.
        progress : bool
            Show a progress bar.
        basemap : path-like, optional
            A local GeoTIFF under the preview of a map made in memory
            (:meth:`preview_marks`; a tiled map's preview is the plain map).

        Returns
        -------
        dict
            ``tif``, ``png``, ``shape``, ``mean``, ``nodata_fraction``,
            ``method`` (the one used), ``pairs`` (cell x UAV position pairs),
            ``rays`` (Embree rays cast), ``tiles`` (0 when not tiled).

        Raises
        ------
        InputError
            ``scheduler`` / ``n_workers`` for a map that is not tiled, a tiled
            map without ``source``, or anything the map's computation rejects.
        """
        x, y, _ = raster_grid(extent, resolution_m)
        n_cells, tile = len(x) * len(y), tiled_maps.TILE_CELLS**2
        held = tile if n_cells > tiled_maps.TILED_MIN_CELLS else None
        check_map_size(n_cells, int(np.prod(self.waypoints.shape[:2])), held)
        if basemap is not None:
            check_basemap(basemap, world.crs, tuple(extent))  # before the (long) map
        if len(x) * len(y) > tiled_maps.TILED_MIN_CELLS:
            if source is None:
                raise InputError("a city-wide (tiled) map needs the World's files (source)")
            result = tiled_visibility(
                source, world.crs, self.waypoints, area=extent, out=out,
                resolution_m=resolution_m, mode=mode, method=method, tags=dict(self.tags),
                scheduler=scheduler, n_workers=n_workers, progress=progress, inputs=inputs,
                target_height_m=self.target_height_m, sensor=self.sensor, unknown=self.unknown,
            )  # fmt: skip
            keys = ("tif", "png", "shape", "mean", "nodata_fraction", "method", "pairs", "rays")
            return {key: result[key] for key in keys} | {"tiles": result["tiles"]}
        if scheduler is not None or n_workers is not None:
            raise InputError(
                f"scheduler and n_workers are for city-wide maps (tiled: more than "
                f"{tiled_maps.TILED_MIN_CELLS:,} cells)",
                params=("scheduler", "n_workers"),
            )
        info: dict[str, Any] = {}
        values, transform = waypoints_raster(
            world, self.waypoints, area=extent, resolution_m=resolution_m, mode=mode,
            method=method, progress=progress, info=info, target_height_m=self.target_height_m,
            sensor=self.sensor, unknown=self.unknown,
        )  # fmt: skip
        drawn = None if self.orbit is None else (self.orbit.centre_xy, self.orbit.radius_m)
        path = write_visibility_geotiff(
            out, values, transform, world.crs, mode=mode, tags=dict(self.tags), orbit=drawn,
            inputs=inputs,
            marks=self.preview_marks(world, values.shape, transform, basemap=basemap),
        )  # fmt: skip
        return {
            "tif": str(path),
            "png": str(preview_path(path)),
            **map_summary(values),
            "method": info["method"],
            "pairs": info["pairs"],
            "rays": info["rays"],
            "tiles": 0,
        }
