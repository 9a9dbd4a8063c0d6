"""What a World holds, as a JSON-ready summary (``geotrack info``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from pyproj import CRS

from geotrack.crs import LONLAT, bbox_in_crs, crs_label
from geotrack.world.coverage import coverage_geojson

if TYPE_CHECKING:
    from geotrack.world import World


def _lonlat_box(crs: CRS, bounds: Sequence[float]) -> dict[str, float]:
    """``{west, south, east, north}`` (degrees) enclosing a box of ``crs`` (m)."""
    xmin, ymin, xmax, ymax = (float(v) for v in bounds)
    west, south, east, north = bbox_in_crs((xmin, ymin, xmax, ymax), crs, LONLAT)
    return {"west": west, "south": south, "east": east, "north": north}


def world_summary(world: World) -> dict[str, Any]:
    """JSON-ready summary of a World: load report, CRS, extent, heights, mesh size.

    Parameters
    ----------
    world : World
        A loaded World.

    Returns
    -------
    dict
        ``report`` (:meth:`LoadReport.to_dict`), ``crs`` (``"EPSG:…"`` or WKT),
        ``crs_name``, ``bounds_m`` (xmin, ymin, xmax, ymax in the World CRS, m),
        ``extent_lonlat`` (west, south, east, north in degrees, of the whole
        World), ``buildings_extent_lonlat`` (the same for the buildings; null
        without buildings),
        ``n_buildings``, ``heights_m`` (min, median, max above ground, m; null
        without buildings), ``top_m_max`` (highest roof AMSL, m),
        ``n_triangles`` and ``build_time_s`` (s), ``ground`` (what the ground
        is: ``"DEM"``, ``"DSM"``, ``"model ground"``, ``"mesh ground"`` or
        ``"plane z = 0"``), ``parts`` (triangles by scene part), ``foliage``
        (``"opaque"`` or K in 1/m), ``n_crowns``, ``extents_m2`` (area of
        each source's known extent, m²) and ``coverage``, where the map is
        known (:attr:`World.coverage`): ``area_m2``, ``extent_lonlat`` (null
        when empty), ``given`` (from ``coverage=`` rather than the sources'
        extents), ``sources`` (the extents intersected) and ``geojson`` (the
        (multi)polygon in lon/lat, RFC 7946). ``geotrack info`` adds
        ``load_time_s`` (s, reading files included).
    """
    xmin, ymin, xmax, ymax = (float(v) for v in world.bounds)
    heights = world.buildings["height_m"].to_numpy(dtype=float)
    has_buildings = heights.size > 0
    return {
        "report": world.report.to_dict(),
        "crs": crs_label(world.crs),
        "crs_name": world.crs.name,
        "bounds_m": {"xmin": xmin, "ymin": ymin, "xmax": xmax, "ymax": ymax},
        "extent_lonlat": _lonlat_box(world.crs, world.bounds),
        "buildings_extent_lonlat": (
            _lonlat_box(world.crs, world.buildings.total_bounds) if has_buildings else None
        ),
        "n_buildings": int(heights.size),
        "heights_m": (
            {
                "min": float(heights.min()),
                "median": float(np.median(heights)),
                "max": float(heights.max()),
            }
            if has_buildings
            else None
        ),
        "top_m_max": float(world.buildings["top_m"].max()) if has_buildings else None,
        "n_triangles": int(world.n_triangles),
        "build_time_s": float(world.build_time_s),
        "ground": world.ground_kind,
        "parts": {name: len(t) for name, (_, t) in world.mesh_parts().items()},
        "foliage": world.foliage,
        "n_crowns": 0 if world.canopy is None else len(world.canopy.centre),
        "extents_m2": {name: float(g.area) for name, g in world.extents.items()},
        "coverage": {
            "area_m2": world.coverage_area_m2,
            "extent_lonlat": (
                None if world.coverage.is_empty else _lonlat_box(world.crs, world.coverage.bounds)
            ),
            "given": world.coverage_given,
            "sources": [] if world.coverage_given else sorted(world.extents),
            "geojson": coverage_geojson(world.coverage, world.to_lonlat),
        },
    }
