"""A World from GeoDataFrames: the World CRS, clean building footprints, the parts checked.

:func:`from_geodataframe` is the classmethod :meth:`World.from_geodataframe`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import geopandas as gpd
import numpy as np
import pandas as pd
import shapely
from pyproj import CRS

from geotrack.crs import (
    LONLAT,
    crs_label,
    estimate_utm_crs,
    parse_crs,
    require_projected,
)
from geotrack.errors import InputError
from geotrack.io.report import LoadReport
from geotrack.io.terrain import (
    Terrain,
)

if TYPE_CHECKING:
    from geotrack.world.core import World


def _world_crs(buildings: gpd.GeoDataFrame | None, terrain: Terrain | None, crs: object) -> CRS:
    """The World CRS: ``crs``, else the terrain's, else projected buildings', else UTM."""
    if crs is not None:
        return require_projected(parse_crs(crs))
    if terrain is not None:
        return terrain.crs
    if buildings is None or buildings.crs is None:
        raise InputError("buildings: GeoDataFrame has no CRS; pass crs=...")
    if buildings.crs.is_projected:
        return require_projected(CRS.from_user_input(buildings.crs), "buildings")
    return estimate_utm_crs(*buildings.to_crs(LONLAT).total_bounds)


def _clean_buildings(buildings: gpd.GeoDataFrame, crs: CRS, report: LoadReport) -> gpd.GeoDataFrame:
    """Buildings in ``crs`` as single 2-D Polygons with valid height columns."""
    if "height_m" not in buildings.columns:
        raise InputError("buildings: no height_m column (metres above ground)")
    gdf = buildings if buildings.crs is not None else buildings.set_crs(crs)
    gdf = gdf.to_crs(crs)
    gdf = gdf.set_geometry(shapely.force_2d(gdf.geometry.values))
    n_multi = int((gdf.geom_type == "MultiPolygon").sum())
    if n_multi:
        gdf = gdf.explode(index_parts=False)
        report.repair("multipolygon split", n_multi)
    gdf = gdf.reset_index(drop=True)
    bad = ~(gdf.geom_type == "Polygon") | ~gdf.is_valid | gdf.is_empty
    if bad.any():
        raise InputError(
            f"buildings: {int(bad.sum())} geometries are not valid non-empty Polygons "
            f"(first: {gdf.geometry[bad].iloc[0].geom_type}); read files with World.from_files"
        )
    height = gdf["height_m"].to_numpy(dtype=np.float64)
    if "min_height_m" in gdf.columns:
        min_height = gdf["min_height_m"].fillna(0.0).to_numpy(dtype=np.float64)
    else:
        min_height = np.zeros(len(gdf))
    if not (np.isfinite(height).all() and (height > 0).all()):
        raise InputError("buildings: height_m must be finite and > 0 m for every building")
    if not (np.isfinite(min_height).all() and (min_height >= 0).all()):
        raise InputError("buildings: min_height_m must be finite and >= 0 m")
    if (min_height >= height).any():
        raise InputError(
            f"buildings: {int((min_height >= height).sum())} buildings have "
            "min_height_m >= height_m"
        )
    gdf["height_m"] = height
    gdf["min_height_m"] = min_height
    if "height_source" not in gdf.columns:
        gdf["height_source"] = "height"
    return gdf


def from_geodataframe(
    cls: type[World],
    buildings: gpd.GeoDataFrame | None,
    terrain: Terrain | None = None,
    *,
    crs: object | None = None,
    report: LoadReport | None = None,
    **parts: Any,
) -> World:
    """Build a World from building polygons (any CRS), optional terrain and layers.

    Parameters
    ----------
    buildings : GeoDataFrame or None
        Polygon or MultiPolygon footprints with ``height_m`` (m above ground)
        and optional ``min_height_m`` (m above ground, bottom of the solid,
        default 0) and ``height_source`` (default ``"height"``).
        A GeoDataFrame without a CRS is taken to be in ``crs``.
    terrain : Terrain, optional
        Ground heights; must be in the World CRS and cover every building.
    crs : CRS-like, optional
        World CRS (projected, metres). Default: the terrain's CRS, else the
        buildings' CRS when projected, else their UTM zone.
    report : LoadReport, optional
        Report to extend (a new one by default).
    **parts
        The other parts of the :class:`World`, by keyword: ``layers``,
        ``no_target``, ``extents``, ``ground_kind``, ``ground_in_scene``,
        ``canopy``, ``foliage``, ``coverage`` (layers, canopy and coverage in
        the World CRS).

    Returns
    -------
    World

    Raises
    ------
    InputError
        Nothing to build, no CRS, bad heights or geometries, terrain in
        another CRS, or terrain not covering the buildings.
    """
    report = report if report is not None else LoadReport()
    if buildings is not None and len(buildings) == 0:
        buildings = None
    if buildings is None and terrain is None and not parts.get("layers"):
        raise InputError("no buildings and no DEM: nothing to build a World from")
    world_crs = _world_crs(buildings, terrain, crs)
    if terrain is not None and terrain.crs != world_crs:
        theirs, ours = crs_label(terrain.crs, short=True), crs_label(world_crs, short=True)
        raise InputError(
            f"{terrain.source}: terrain is in {theirs}, the World in {ours}; "
            "read it with read_dem(path, crs=...)"
        )
    if buildings is None:
        gdf = gpd.GeoDataFrame(
            {
                "height_m": pd.Series(dtype=float),
                "min_height_m": pd.Series(dtype=float),
                "height_source": pd.Series(dtype=str),
            },
            geometry=gpd.GeoSeries([], crs=world_crs),
        )
    else:
        gdf = _clean_buildings(buildings, world_crs, report)
    return cls(gdf, terrain, world_crs, report, **parts)
