"""OpenStreetMap ``.osm.pbf`` / ``.osm`` files: buildings and highways (pyosmium).

Buildings are the closed ways and ``type=multipolygon`` relations tagged
``building`` or ``building:part``, assembled into (multi)polygons by osmium's
area manager, so inner ways stay holes (a courtyard is open to the sky).
Highways are the ways tagged ``highway``, as line strings. Geometries come out
of osmium as WKB and are decoded in one vectorised :func:`shapely.from_wkb`
call. Both readers return GeoDataFrames in EPSG:4326 with an ``osm_id``
column in the usual ``"way/123"`` / ``"relation/456"`` form.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

import geopandas as gpd
import numpy as np
import osmium
import shapely

from geotrack.errors import InputError
from geotrack.io.heights import OSM_TAGS
from geotrack.io.report import LoadReport

OSM_SUFFIXES = (".osm.pbf", ".pbf", ".osm", ".osm.bz2", ".osm.gz")
"""File names ending like this are read with pyosmium."""

BUILDING_KEYS = ("building", "building:part")
BUILDING_TAGS = ("building", "building:part", "name", *OSM_TAGS)
HIGHWAY_TAGS = ("highway", "name", "ref", "oneway")

NOT_ASSEMBLED = "OSM area not assembled (nodes missing from the extract or broken rings)"
NOT_CLOSED = "OSM building way not closed"
POINT = "non-polygon geometry (Point)"
OUTLINE = "OSM building outline drawn by its building:part areas"
MISSING_NODES = "OSM way with no line geometry (nodes missing from the extract)"


def is_osm_path(path: str | os.PathLike) -> bool:
    """True when the file name says OpenStreetMap (``.osm.pbf``, ``.osm``, ...)."""
    return str(path).lower().endswith(OSM_SUFFIXES)


def _objects(path: Path, processor: osmium.FileProcessor) -> Iterable:
    """Iterate ``processor``; osmium's read errors become :class:`InputError`."""
    try:
        yield from processor
    except (RuntimeError, ValueError, OSError) as exc:
        message = " ".join(str(exc).split())
        raise InputError(f"{path}: not a readable OSM file ({message})") from None


def _frame(wkb: list[str], rows: list[dict], columns: tuple[str, ...]) -> gpd.GeoDataFrame:
    geometry = shapely.from_wkb(wkb)
    data = {col: [row.get(col) for row in rows] for col in ("osm_id", *columns)}
    return gpd.GeoDataFrame(data, geometry=geometry, crs="EPSG:4326")


def _tags(obj, keys: tuple[str, ...]) -> dict:
    return {key: obj.tags.get(key) for key in keys}


def read_osm_buildings(
    path: str | os.PathLike, *, report: LoadReport | None = None
) -> gpd.GeoDataFrame:
    """Building footprints of an OpenStreetMap file.

    Parameters
    ----------
    path : str or path-like
        ``.osm.pbf`` or ``.osm`` (XML) file.
    report : LoadReport, optional
        ``read`` and ``skipped`` grow by the building objects left out
        (unclosed or unassemblable ways, nodes, outlines drawn by their
        ``building:part`` areas), by reason.

    Returns
    -------
    GeoDataFrame
        EPSG:4326 (degrees); one row per assembled area (a ``building``
        outline that holds ``building:part`` areas gives way to them), geometry
        a MultiPolygon (holes kept); columns ``osm_id``, ``building``,
        ``building:part``, ``name`` and the height tags of
        :data:`geotrack.io.heights.OSM_TAGS` (strings or None).

    Raises
    ------
    InputError
        When osmium cannot read the file.
    """
    path = Path(path)
    report = report if report is not None else LoadReport()
    keys = osmium.filter.KeyFilter(*BUILDING_KEYS)
    processor = osmium.FileProcessor(str(path)).with_areas(keys).with_filter(keys)
    factory = osmium.geom.WKBFactory()
    wkb: list[str] = []
    rows: list[dict] = []
    seen: Counter = Counter()
    for obj in _objects(path, processor):
        if obj.is_area():
            wkb.append(factory.create_multipolygon(obj))
            kind = "way" if obj.from_way() else "relation"
            rows.append({"osm_id": f"{kind}/{obj.orig_id()}", **_tags(obj, BUILDING_TAGS)})
        elif obj.is_way():
            seen["closed way" if obj.is_closed() else NOT_CLOSED] += 1
        elif obj.is_relation():
            seen["multipolygon" if obj.tags.get("type") == "multipolygon" else "other"] += 1
        else:
            seen[POINT] += 1
    frame = _frame(wkb, rows, BUILDING_TAGS)
    outline = _outlines_with_parts(frame)
    skipped = {
        NOT_ASSEMBLED: max(seen["closed way"] + seen["multipolygon"] - len(rows), 0),
        NOT_CLOSED: seen[NOT_CLOSED],
        POINT: seen[POINT],
        OUTLINE: int(outline.sum()),
    }
    report.read += sum(skipped.values())  # the areas returned are counted by geotrack.io.vector
    for reason, n in skipped.items():
        report.skip(reason, n)
    return frame[~outline].reset_index(drop=True)


def _outlines_with_parts(frame: gpd.GeoDataFrame) -> np.ndarray:
    """True for the ``building`` outlines that hold ``building:part`` areas.

    Simple 3D Buildings: where parts exist they describe the volume and the
    outline (whose height is usually the tallest part's) is only the 2-D
    footprint; extruding it too would fill the space between the parts.
    """
    part = (frame["building:part"].notna() & (frame["building:part"] != "no")).to_numpy()
    outline = np.zeros(len(frame), bool)
    if part.any() and not part.all():
        geoms = frame.geometry.to_numpy()
        tree = shapely.STRtree(geoms[~part])
        _, hit = tree.query(shapely.point_on_surface(geoms[part]), predicate="intersects")
        outline[np.flatnonzero(~part)[hit]] = True
    return outline


def read_osm_highways(
    path: str | os.PathLike, *, report: LoadReport | None = None
) -> gpd.GeoDataFrame:
    """Highway centre lines of an OpenStreetMap file.

    Parameters
    ----------
    path : str or path-like
        As :func:`read_osm_buildings`.
    report : LoadReport, optional
        ``skipped`` counts highway ways osmium cannot make a line of (nodes
        missing from the extract) under ``"road: OSM way ..."``. A way cut by
        the extract boundary is kept as its located part when osmium can
        build one from it (missing nodes at its start), else skipped.

    Returns
    -------
    GeoDataFrame
        EPSG:4326 (degrees); one LineString per ``highway`` way; columns
        ``osm_id``, ``highway``, ``name``, ``ref``, ``oneway``.

    Raises
    ------
    InputError
        As :func:`read_osm_buildings`.
    """
    path = Path(path)
    report = report if report is not None else LoadReport()
    processor = (
        osmium.FileProcessor(str(path))
        .with_locations()
        .with_filter(osmium.filter.EntityFilter(osmium.osm.WAY))
        .with_filter(osmium.filter.KeyFilter("highway"))
    )
    factory = osmium.geom.WKBFactory()
    wkb: list[str] = []
    rows: list[dict] = []
    broken = 0
    for way in _objects(path, processor):
        try:
            wkb.append(factory.create_linestring(way))
        except (osmium.InvalidLocationError, RuntimeError):  # no usable line
            broken += 1
            continue
        rows.append({"osm_id": f"way/{way.id}", **_tags(way, HIGHWAY_TAGS)})
    report.skip(f"road: {MISSING_NODES}", broken)
    return _frame(wkb, rows, HIGHWAY_TAGS)
