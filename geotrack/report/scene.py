"""The map under every report: buildings in 3-D and the ground, from a World, over an extent.

The page's map plane is the lowest ground of the extent (``datum_m``, m
AMSL): every height the page extrudes (building bases and tops, orbits,
UAVs, lines of sight) is measured from it, so that a UAV drawn at 120 m over
the plane is 120 m above the lowest ground, and a roof on a hill stands as
high as the DEM puts it. Buildings are their footprints (simplified to
:data:`SIMPLIFY_M`) extruded from ``base_m`` to ``top_m``; the solids of
CityJSON or mesh inputs are drawn as such prisms of their footprints (MapLibre
extrudes polygons only). The ground is a hillshade of the terrain, or the
local basemap when one is given.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely
from affine import Affine

from geotrack.io.basemap import hillshade, read_basemap
from geotrack.report.images import overlay

if TYPE_CHECKING:
    from geotrack.world import World

#: Tolerance (m) of the footprints' simplification.
SIMPLIFY_M = 0.25
#: Largest side (pixels) of the ground image.
GROUND_PX = 1024
#: Decimals of the page's lon/lat (1e-6 degree is about 0.1 m), in every layer of it
#: (the scene, the plan's layers, the tracks).
DECIMALS = 6


@dataclass(frozen=True)
class Scene:
    """What the map shows of a World over an extent.

    Attributes
    ----------
    extent : (xmin, ymin, xmax, ymax)
        Area shown (m, World CRS).
    datum_m : float
        Height (m AMSL) of the page's map plane: the lowest ground of the extent.
    buildings : dict
        GeoJSON FeatureCollection (lon/lat) of the footprints, properties
        ``base`` and ``top`` (m above ``datum_m``) and ``height`` (m, the
        building's own height).
    ground : dict or None
        The ground image (:func:`geotrack.report.images.overlay`) and its
        ``kind`` (``"hillshade"`` or ``"basemap"``); None without a DEM or basemap.
    """

    extent: tuple[float, float, float, float]
    datum_m: float
    buildings: dict
    ground: dict | None

    def to_dict(self, world: World) -> dict:
        """The page's ``map`` part: bounds and centre (lon/lat), datum, buildings, ground."""
        xmin, ymin, xmax, ymax = self.extent
        lon, lat = world.to_lonlat(
            np.array([xmin, xmax, xmin, xmax]), np.array([ymin, ymin, ymax, ymax])
        )
        heights = [f["properties"]["height"] for f in self.buildings["features"]]
        return {
            "bounds": [
                [round(float(np.min(lon)), DECIMALS), round(float(np.min(lat)), DECIMALS)],
                [round(float(np.max(lon)), DECIMALS), round(float(np.max(lat)), DECIMALS)],
            ],
            "datum_m": self.datum_m,
            "buildings": self.buildings,
            "height_range": [min(heights, default=0.0), max(heights, default=0.0)],
            "ground": self.ground,
        }


def ground_grid(
    extent: tuple[float, float, float, float], max_px: int = GROUND_PX
) -> tuple[Affine, tuple[int, int], np.ndarray, np.ndarray]:
    """A north-up grid of square cells over ``extent``: transform, shape and cell centres (m)."""
    xmin, ymin, xmax, ymax = (float(v) for v in extent)
    cell = max(xmax - xmin, ymax - ymin) / max_px
    cols, rows = max(1, round((xmax - xmin) / cell)), max(1, round((ymax - ymin) / cell))
    transform = Affine(cell, 0.0, xmin, 0.0, -cell, ymax)
    cx = xmin + cell * (np.arange(cols) + 0.5)
    cy = ymax - cell * (np.arange(rows) + 0.5)
    return transform, (rows, cols), cx, cy


def make_scene(
    world: World,
    extent: tuple[float, float, float, float],
    *,
    basemap: str | os.PathLike | None = None,
) -> Scene:
    """The buildings and ground of ``world`` over ``extent``.

    Parameters
    ----------
    world : World
        The map.
    extent : (xmin, ymin, xmax, ymax)
        Area shown (m, World CRS).
    basemap : path-like, optional
        A local GeoTIFF drawn as the ground instead of the hillshade
        (:func:`geotrack.io.basemap.read_basemap`).

    Returns
    -------
    Scene
    """
    transform, shape, cx, cy = ground_grid(extent)
    ground_z = None
    if world.terrain is not None:
        gx, gy = np.meshgrid(cx, cy)
        ground_z = np.asarray(world.ground_z(gx, gy), float).reshape(shape)
    known = ground_z[np.isfinite(ground_z)] if ground_z is not None else np.zeros(1)
    datum = round(float(known.min()), 2) if known.size else 0.0
    ground = None
    if basemap is not None:
        xmin, ymin, xmax, ymax = extent
        image = read_basemap(basemap, world.crs, extent, max_px=GROUND_PX)
        left, right, bottom, top = image.extent
        cell = (right - left) / image.rgba.shape[1]
        ground = {
            "kind": "basemap",
            **overlay(world, image.rgba, Affine(cell, 0.0, left, 0.0, -cell, top)),
        }
    elif ground_z is not None and np.isfinite(ground_z).any():
        shade = hillshade(ground_z, float(transform.a))
        rgba = np.zeros((*shape, 4))
        rgba[..., :3] = (0.35 + 0.6 * np.nan_to_num(shade, nan=0.0))[..., None]
        rgba[..., 3] = np.isfinite(shade)
        ground = {"kind": "hillshade", **overlay(world, rgba, transform)}
    box = (float(extent[0]), float(extent[1]), float(extent[2]), float(extent[3]))
    return Scene(box, datum, buildings_geojson(world, box, datum), ground)


def buildings_geojson(
    world: World, extent: tuple[float, float, float, float], datum_m: float
) -> dict:
    """The footprints meeting ``extent``, simplified, in lon/lat, with base and top over the datum.

    Parameters
    ----------
    world : World
        Gives ``buildings`` (``base_m``, ``top_m``, ``height_m``) and ``to_lonlat``.
    extent : (xmin, ymin, xmax, ymax)
        Area shown (m, World CRS).
    datum_m : float
        Height (m AMSL) of the page's map plane.

    Returns
    -------
    dict
        GeoJSON FeatureCollection; properties ``base``, ``top`` (m over the
        datum, 0.1 m) and ``height`` (m).
    """
    frame = world.buildings
    if frame is None or len(frame) == 0:
        return {"type": "FeatureCollection", "features": []}
    hits = frame.sindex.query(shapely.box(*extent), predicate="intersects")
    rows = frame.iloc[np.sort(hits)]
    geoms = shapely.simplify(np.asarray(rows.geometry.values), SIMPLIFY_M, preserve_topology=True)

    def to_lonlat(coords: np.ndarray) -> np.ndarray:
        lon, lat = world.to_lonlat(coords[:, 0], coords[:, 1])
        return np.round(np.column_stack([lon, lat]), DECIMALS)

    features = []
    base = rows["base_m"].to_numpy(float) - datum_m
    top = rows["top_m"].to_numpy(float) - datum_m
    height = rows["height_m"].to_numpy(float)
    for geom, b, t, h in zip(geoms, base, top, height, strict=True):
        if geom is None or geom.is_empty or not np.isfinite(t):
            continue
        shape = shapely.transform(shapely.force_2d(geom), to_lonlat)
        features.append(
            {
                "type": "Feature",
                "geometry": shapely.geometry.mapping(shape),
                "properties": {
                    "base": round(float(b), 1),
                    "top": round(float(t), 1),
                    "height": round(float(h), 1),
                },
            }
        )
    return {"type": "FeatureCollection", "features": features}
