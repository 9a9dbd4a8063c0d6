"""Reading building footprints and road lines from GIS files.

Any vector format GDAL reads (GeoJSON, GeoPackage, Shapefile, FlatGeobuf, ...)
goes through pyogrio, GeoParquet through :func:`geopandas.read_parquet`, and
OpenStreetMap ``.osm.pbf`` / ``.osm`` through :mod:`geotrack.io.osm`. The readers
check the CRS, reproject into one projected metric CRS, clean the geometries
(every repair and every skipped feature is counted in a
:class:`~geotrack.io.report.LoadReport`) and, for buildings, resolve heights with
:func:`geotrack.io.heights.resolve_heights`.

``bbox=`` is a spatially filtered read: the box is transformed into the file's
own CRS (:func:`geotrack.crs.bbox_in_crs`) and handed to GDAL, which uses the file's
spatial index where it has one; the features GDAL returns are then filtered
exactly against the box (its edges densified and transformed).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import geopandas as gpd
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pyogrio
import shapely
from pyproj import CRS, Transformer

from geotrack.crs import (
    LONLAT,
    BBox,
    bbox_in_crs,
    bbox_polygon,
    check_units,
    crs_label,
    estimate_utm_crs,
    parse_crs,
    require_projected,
)
from geotrack.errors import InputError
from geotrack.io.heights import DEFAULT_HEIGHT_M, STOREY_HEIGHT_M, resolve_heights
from geotrack.io.osm import is_osm_path, read_osm_buildings, read_osm_highways
from geotrack.io.report import LoadReport

PARQUET_SUFFIXES = (".parquet", ".geoparquet")
POLYGONAL = (shapely.GeometryType.POLYGON, shapely.GeometryType.MULTIPOLYGON)
LINEAR = (shapely.GeometryType.LINESTRING, shapely.GeometryType.MULTILINESTRING)


def _target_crs(crs, gdf: gpd.GeoDataFrame) -> CRS:
    """``crs`` checked to be projected, else the UTM zone of the centre of ``gdf``."""
    if crs is not None:
        return require_projected(parse_crs(crs, "crs"), "crs")
    lon, lat = _lonlat_centre(gdf)
    return estimate_utm_crs(lon, lat, lon, lat)


# ----------------------------------------------------------------------------- reading


def _require_file(path: str | os.PathLike) -> Path:
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: file not found")
    if p.is_dir() and p.suffix.lower() not in (".gdb",):
        raise InputError(f"{p}: is a directory, not a vector file")
    return p


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _parquet_crs(path: Path) -> tuple[CRS | None, bool]:
    """(CRS, has a bbox covering column) from the GeoParquet metadata of ``path``."""
    try:
        meta = pq.read_schema(path).metadata or {}
        geo = json.loads(meta[b"geo"])
        column = geo["columns"][geo["primary_column"]]
    except Exception as exc:
        raise InputError(f"{path}: not a GeoParquet file ({_one_line(exc)})") from None
    crs = column.get("crs", "OGC:CRS84")
    if isinstance(crs, dict):
        crs = CRS.from_json_dict(crs)
    return (parse_crs(crs, str(path)) if crs is not None else None), "covering" in column


def _read_gdal(path: Path, crs, bbox, bbox_crs, report: LoadReport) -> gpd.GeoDataFrame:
    """A GDAL/GeoParquet layer in its own CRS (or ``crs`` when it has none)."""
    parquet = path.name.lower().endswith(PARQUET_SUFFIXES)
    layer = None
    if parquet:
        file_crs, spatial = _parquet_crs(path)
    else:
        try:
            layers = pyogrio.list_layers(path)
            layer = layers[0][0]
            info = pyogrio.read_info(path, layer=layer)
        except Exception as exc:  # pyogrio.errors.DataSourceError and GDAL's own
            reason = _one_line(exc).split(";")[0]
            raise InputError(f"{path}: not a vector file GDAL can read ({reason})") from None
        if info["geometry_type"] is None:
            raise InputError(f"{path}: layer {info['layer_name']!r} has no geometry column")
        if len(layers) > 1:
            report.note(f"{path.name}: {len(layers)} layers, read the first, {layer!r}")
        file_crs = parse_crs(info["crs"], str(path)) if info["crs"] else None
        spatial = True
    if file_crs is None:
        if crs is None:
            raise InputError(
                f"{path}: file has no CRS; say which it is in with crs", params=("crs",)
            )
        file_crs = parse_crs(crs, "crs")
    if not parquet and info.get("total_bounds") is not None:
        check_units(info["total_bounds"], file_crs, str(path))  # before a bbox read
    window = bbox_in_crs(bbox, bbox_crs, file_crs) if bbox is not None and spatial else None
    try:
        if parquet:
            gdf = gpd.read_parquet(path, bbox=window)
        else:
            gdf = pyogrio.read_dataframe(
                path, layer=layer, bbox=window, use_arrow=True, on_invalid="ignore"
            )
    except Exception as exc:
        raise InputError(f"{path}: cannot read features ({_one_line(exc)})") from None
    return gdf.set_crs(file_crs, allow_override=True)


def _read_source(
    path: str | os.PathLike,
    *,
    crs: object,
    bbox: BBox | None,
    bbox_crs: object,
    report: LoadReport,
    osm_reader: Callable[..., gpd.GeoDataFrame],
    count_read: bool,
) -> tuple[Path, gpd.GeoDataFrame]:
    """Read ``path`` (any supported format), check units and bbox-filter it exactly.

    Returns ``(path, features in the file's CRS)``. ``report.sources`` grows by
    ``path``; with ``count_read``, ``report.read`` by the features in ``bbox``.
    """
    path = _require_file(path)
    report.sources.append(str(path))
    if is_osm_path(path):
        gdf = osm_reader(path, report=report)
    else:
        gdf = _read_gdal(path, crs, bbox, bbox_crs, report)
    if len(gdf) and not is_osm_path(path):
        check_units(gdf.total_bounds, gdf.crs, str(path))
    if bbox is not None:
        inside = shapely.intersects(gdf.geometry.to_numpy(), bbox_polygon(bbox, bbox_crs, gdf.crs))
        gdf = gdf[inside]
    if count_read:
        report.read += len(gdf)
    if len(gdf) == 0:
        where = "" if bbox is None else f" inside bbox {tuple(bbox)} ({bbox_crs})"
        raise InputError(f"{path}: no features{where} (empty layer)")
    return path, gdf


def _lonlat_centre(gdf: gpd.GeoDataFrame) -> tuple[float, float]:
    """Lon/lat (degrees) of the centre of the extent of ``gdf``."""
    xmin, ymin, xmax, ymax = gdf.total_bounds
    to_lonlat = Transformer.from_crs(gdf.crs, LONLAT, always_xy=True)
    lon, lat = to_lonlat.transform((xmin + xmax) / 2.0, (ymin + ymax) / 2.0)
    return float(lon), float(lat)


# ----------------------------------------------------------------------------- hygiene


_TYPE_NAMES = {
    shapely.GeometryType.POINT: "Point",
    shapely.GeometryType.LINESTRING: "LineString",
    shapely.GeometryType.LINEARRING: "LinearRing",
    shapely.GeometryType.POLYGON: "Polygon",
    shapely.GeometryType.MULTIPOINT: "MultiPoint",
    shapely.GeometryType.MULTILINESTRING: "MultiLineString",
    shapely.GeometryType.MULTIPOLYGON: "MultiPolygon",
    shapely.GeometryType.GEOMETRYCOLLECTION: "GeometryCollection",
}
_COLLECTIONS = (
    shapely.GeometryType.MULTIPOINT,
    shapely.GeometryType.MULTILINESTRING,
    shapely.GeometryType.MULTIPOLYGON,
    shapely.GeometryType.GEOMETRYCOLLECTION,
)


def _clean(
    gdf: gpd.GeoDataFrame, keep: tuple, kind: str, report: LoadReport, prefix: str = ""
) -> gpd.GeoDataFrame:
    """Single, valid, 2-D geometries of the types ``keep`` (polygonal or linear).

    Null/empty and other-typed features are skipped, Z dropped, invalid
    geometries repaired with :func:`shapely.make_valid` (keeping only the
    parts of the wanted dimension), multi-part geometries split; all counted
    in ``report`` under reasons starting with ``prefix``.
    """
    geoms = gdf.geometry.to_numpy()
    empty = shapely.is_missing(geoms) | shapely.is_empty(geoms)
    report.skip(f"{prefix}empty or null geometry", int(empty.sum()))
    type_id = shapely.get_type_id(geoms)
    wrong = ~empty & ~np.isin(type_id, keep)
    for type_id_, n in pd.Series(type_id[wrong]).value_counts().items():
        report.skip(f"{prefix}non-{kind} geometry ({_TYPE_NAMES[type_id_]})", int(n))
    ok = ~empty & ~wrong
    gdf, geoms = gdf[ok], geoms[ok]

    has_z = shapely.has_z(geoms)
    report.repair(f"{prefix}z coordinate dropped", int(has_z.sum()))
    geoms = shapely.force_2d(geoms)
    invalid = ~shapely.is_valid(geoms)
    geoms[invalid] = shapely.make_valid(geoms[invalid], method="structure", keep_collapsed=False)

    index = np.arange(len(geoms))
    while np.isin(shapely.get_type_id(geoms), _COLLECTIONS).any():  # one nesting level a pass
        geoms, owner = shapely.get_parts(geoms, return_index=True)
        index = index[owner]
    good = (shapely.get_type_id(geoms) == keep[0]) & ~shapely.is_empty(geoms)
    geoms, index = geoms[good], index[good]
    lost = np.setdiff1d(np.arange(len(gdf)), index)  # only invalid ones can vanish
    report.repair(f"{prefix}invalid {kind} repaired", int(invalid.sum()) - len(lost))
    report.skip(f"{prefix}invalid {kind} with nothing left after repair", len(lost))
    n_parts = np.bincount(index, minlength=len(gdf))
    report.repair(f"{prefix}multi{kind} split", int(np.sum(n_parts > 1)))
    attributes = pd.DataFrame(gdf.drop(columns=gdf.geometry.name)).iloc[index]
    return gpd.GeoDataFrame(attributes.reset_index(drop=True), geometry=geoms, crs=gdf.crs)


# ----------------------------------------------------------------------------- public


def read_in_crs(
    path: str | os.PathLike,
    crs: object,
    osm_reader: Callable[..., gpd.GeoDataFrame],
    report: LoadReport,
    *,
    bbox: BBox | None = None,
    bbox_crs: object = LONLAT,
) -> tuple[Path, gpd.GeoDataFrame]:
    """The features of a vector file (OSM through ``osm_reader``) in the projected CRS ``crs``.

    A file without a CRS is taken to be in ``crs``; ``bbox`` (in ``bbox_crs``)
    limits the read; ``report`` receives the source. Returns the file's path
    and the features, as read (not cleaned).
    """
    target = require_projected(parse_crs(crs, "crs"), "crs")
    source, raw = _read_source(
        path,
        crs=target,
        bbox=bbox,
        bbox_crs=bbox_crs,
        report=report,
        osm_reader=osm_reader,
        count_read=False,
    )
    return source, _near(raw, target).to_crs(target)


#: How far (degrees) beyond the area of use of the World CRS a zone or road is kept.
AREA_OF_USE_MARGIN_DEG = 5.0


def _near(gdf: gpd.GeoDataFrame, target: CRS) -> gpd.GeoDataFrame:
    """``gdf`` cut to the area of use of ``target`` (plus :data:`AREA_OF_USE_MARGIN_DEG`):
    a polygon over the whole Earth (a coverage known everywhere) has no image in a local
    projection, its part over the map has."""
    area = target.area_of_use
    if area is None or gdf.crs is None or CRS.from_user_input(gdf.crs) == target or not len(gdf):
        return gdf
    m = AREA_OF_USE_MARGIN_DEG
    box = (max(area.west - m, -180.0), max(area.south - m, -90.0),
           min(area.east + m, 180.0), min(area.north + m, 90.0))  # fmt: skip
    try:
        window = bbox_polygon(box, LONLAT, gdf.crs)
    except InputError:
        return gdf
    geoms = gdf.geometry.values
    outside = ~shapely.within(geoms, window)
    if not outside.any():
        return gdf
    cut = gdf.copy()
    cut.loc[outside, cut.geometry.name] = shapely.intersection(geoms[outside], window)
    return cut


def read_buildings(
    path: str | os.PathLike,
    *,
    crs: object | None = None,
    bbox: BBox | None = None,
    bbox_crs: object = "EPSG:4326",
    default_height: float = DEFAULT_HEIGHT_M,
    storey_height: float = STOREY_HEIGHT_M,
    report: LoadReport | None = None,
) -> gpd.GeoDataFrame:
    """Building footprints with heights from a GIS or OpenStreetMap file.

    Parameters
    ----------
    path : str or path-like
        GeoJSON, GeoPackage, Shapefile, FlatGeobuf or any vector format GDAL
        reads; GeoParquet (``.parquet``); OpenStreetMap ``.osm.pbf`` / ``.osm``.
    crs : CRS-like, optional
        Projected metric CRS of the result. Default: the UTM zone of the
        data's centre. When the file has no CRS its coordinates are taken to
        be in ``crs`` (without ``crs`` such a file is an error).
    bbox : (west, south, east, north), optional
        Read only the features intersecting this box (in ``bbox_crs``).
    bbox_crs : CRS-like
        CRS of ``bbox`` (default lon/lat degrees; pass the World CRS for metres).
    default_height : float
        Height (m above ground) of buildings without a usable height or levels.
    storey_height : float
        Height of one storey (m) for ``building:levels`` / ``building:min_level``.
    report : LoadReport, optional
        Updated in place: ``sources``, ``read``, ``kept``, ``skipped`` /
        ``repaired`` by reason, ``height_sources``, ``height_fallbacks``.

    Returns
    -------
    GeoDataFrame
        One valid 2-D Polygon per row (holes kept) in the projected CRS;
        columns ``geometry``, ``height_m`` (m above ground, roof top),
        ``min_height_m`` (m above ground, bottom of the solid),
        ``height_source`` (``"height"`` | ``"levels"`` | ``"default"``) and the
        source attributes (e.g. ``name``, ``osm_id``). ``attrs["read_extent"]``
        is the convex hull (m) of every feature read, skipped ones included:
        where the file knows its buildings.

    Raises
    ------
    InputError
        Missing or unreadable file, not a vector file, empty layer (or nothing
        in ``bbox``), no CRS, coordinates contradicting the CRS, no polygons.
    """
    report = report if report is not None else LoadReport()
    source, raw = _read_source(
        path,
        crs=crs,
        bbox=bbox,
        bbox_crs=bbox_crs,
        report=report,
        osm_reader=read_osm_buildings,
        count_read=True,
    )
    target = _target_crs(crs, raw)
    file_crs = raw.crs
    raw = raw.to_crs(target)
    hull = shapely.convex_hull(shapely.multipoints(shapely.get_coordinates(raw.geometry.values)))
    buildings = _clean(raw, POLYGONAL, "polygon", report)
    if len(buildings) == 0:
        skipped = ", ".join(f"{n} {reason}" for reason, n in report.skipped.most_common())
        raise InputError(f"{source}: no polygon features ({skipped})")
    heights = resolve_heights(
        buildings, default_height=default_height, storey_height=storey_height, report=report
    )
    for column in heights.columns:
        buildings[column] = heights[column]
    report.kept += len(buildings)
    report.note(crs_note(source.name, file_crs, target))
    buildings.attrs["read_extent"] = hull
    return buildings


def crs_note(name: str, file_crs: object, world_crs: object) -> str:
    """The note of a file's CRS and the World CRS its features were reprojected to.

    >>> crs_note("city.geojson", "EPSG:4326", "EPSG:32611")
    'city.geojson: CRS EPSG:4326, reprojected to the World CRS EPSG:32611'
    >>> crs_note("city.gpkg", "EPSG:32611", "EPSG:32611")
    'city.gpkg: CRS EPSG:32611 (the World CRS)'
    """
    mine, world = CRS.from_user_input(file_crs), CRS.from_user_input(world_crs)
    if mine == world:
        return f"{name}: CRS {crs_label(mine, short=True)} (the World CRS)"
    return (
        f"{name}: CRS {crs_label(mine, short=True)}, reprojected to the World CRS "
        f"{crs_label(world, short=True)}"
    )


def read_roads(
    path: str | os.PathLike,
    *,
    crs: object,
    bbox: BBox | None = None,
    bbox_crs: object = "EPSG:4326",
    report: LoadReport | None = None,
) -> gpd.GeoDataFrame:
    """Road centre lines from a GIS file (any line layer) or OSM highways.

    Parameters
    ----------
    path : str or path-like
        Any vector format GDAL reads, GeoParquet, or OpenStreetMap
        ``.osm.pbf`` / ``.osm`` (ways tagged ``highway``).
    crs : CRS-like
        Projected metric CRS of the result (the World CRS). A file without a
        CRS is taken to be in it.
    bbox : (west, south, east, north), optional
        Read only the lines intersecting this box (in ``bbox_crs``).
    bbox_crs : CRS-like
        CRS of ``bbox`` (default lon/lat degrees).
    report : LoadReport, optional
        ``sources`` grows by ``path``; skipped and repaired lines are counted
        under reasons starting with ``"road: "``; a note gives the count kept.

    Returns
    -------
    GeoDataFrame
        One valid 2-D LineString per row in ``crs`` (metres), with the source
        attributes (``highway``, ``name``, ``osm_id`` for OSM).

    Raises
    ------
    InputError
        Missing or unreadable file, not a vector file, empty layer, no CRS,
        coordinates contradicting the CRS, no line features.
    """
    report = report if report is not None else LoadReport()
    source, raw = read_in_crs(path, crs, read_osm_highways, report, bbox=bbox, bbox_crs=bbox_crs)
    roads = _clean(raw, LINEAR, "line", report, prefix="road: ")
    if len(roads) == 0:
        raise InputError(f"{source}: no line features (roads must be LineStrings)")
    report.note(f"{source.name}: {len(roads)} road lines")
    return roads


def read_polygons(
    path: str | os.PathLike,
    *,
    crs: object,
    report: LoadReport | None = None,
) -> gpd.GeoDataFrame:
    """Polygons of a GIS file (no-fly zones, areas), without any height logic.

    Parameters
    ----------
    path : str or path-like
        Any vector format GDAL reads, or GeoParquet (OpenStreetMap files are
        refused: they hold buildings and roads, not zones).
    crs : CRS-like
        Projected metric CRS of the result (the World CRS). A file without a
        CRS is taken to be in it.
    report : LoadReport, optional
        ``sources`` grows by ``path``; skipped and repaired features are
        counted under reasons starting with ``"zone: "``.

    Returns
    -------
    GeoDataFrame
        One valid 2-D Polygon per row (holes kept) in ``crs`` (metres), with
        the source attributes.

    Raises
    ------
    InputError
        Missing or unreadable file, not a vector file, an OSM file, empty
        layer, no CRS, coordinates contradicting the CRS, no polygons.
    """

    def refuse_osm(osm_path: Path, report: LoadReport) -> gpd.GeoDataFrame:
        raise InputError(f"{osm_path}: an OpenStreetMap file holds no zones; give a polygon layer")

    report = report if report is not None else LoadReport()
    source, raw = read_in_crs(path, crs, refuse_osm, report)
    zones = _clean(raw, POLYGONAL, "polygon", report, prefix="zone: ")
    if len(zones) == 0:
        raise InputError(f"{source}: no polygon features")
    return zones
