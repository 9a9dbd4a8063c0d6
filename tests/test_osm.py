"""OpenStreetMap reading (geotrack.io.osm, and through geotrack.io.vector)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

import geopandas as gpd
import numpy as np
import osmium
import pytest
import shapely
from conftest import shared_file

from geotrack.errors import InputError
from geotrack.io.osm import (
    MISSING_NODES,
    NOT_ASSEMBLED,
    NOT_CLOSED,
    is_osm_path,
    read_osm_buildings,
    read_osm_highways,
)
from geotrack.io.report import LoadReport
from geotrack.io.vector import read_buildings, read_roads


class OsmXml:
    """A tiny OSM XML writer for tests: nodes, ways and multipolygon relations."""

    def __init__(self) -> None:
        self.nodes: list[str] = []
        self.ways: list[str] = []
        self.relations: list[str] = []
        self._next = 1

    def _id(self) -> int:
        self._next += 1
        return self._next - 1

    @staticmethod
    def _tags(tags: Mapping[str, str]) -> str:
        return "".join(f"<tag k={quoteattr(k)} v={quoteattr(str(v))}/>" for k, v in tags.items())

    def node(self, lon: float, lat: float, tags: Mapping[str, str] | None = None) -> int:
        i = self._id()
        self.nodes.append(
            f'<node id="{i}" version="1" lat="{lat:.7f}" lon="{lon:.7f}">'
            f"{self._tags(tags or {})}</node>"
        )
        return i

    def way(self, refs: Sequence[int], tags: Mapping[str, str] | None = None) -> int:
        i = self._id()
        nds = "".join(f'<nd ref="{r}"/>' for r in refs)
        self.ways.append(f'<way id="{i}" version="1">{nds}{self._tags(tags or {})}</way>')
        return i

    def ring(self, coords, tags: Mapping[str, str] | None = None) -> int:
        """A closed way through ``coords`` (lon, lat; the closing point is implied)."""
        coords = np.asarray(coords)[:-1] if np.allclose(coords[0], coords[-1]) else coords
        refs = [self.node(x, y) for x, y in coords]
        return self.way([*refs, refs[0]], tags)

    def polygon(self, poly: shapely.Polygon, tags: Mapping[str, str]) -> None:
        """A closed way, or a multipolygon relation when ``poly`` has holes."""
        if not poly.interiors:
            self.ring(poly.exterior.coords, tags)
            return
        members = [("outer", self.ring(poly.exterior.coords))]
        members += [("inner", self.ring(r.coords)) for r in poly.interiors]
        i = self._id()
        mem = "".join(f'<member type="way" ref="{w}" role="{role}"/>' for role, w in members)
        rel_tags = self._tags({"type": "multipolygon", **tags})
        self.relations.append(f'<relation id="{i}" version="1">{mem}{rel_tags}</relation>')

    def write(self, path: str | os.PathLike) -> Path:
        body = "\n".join(self.nodes + self.ways + self.relations)
        Path(path).write_text(
            f'<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="test">\n'
            f"{body}\n</osm>\n",
            encoding="utf-8",
        )
        return Path(path)


def write_osm_buildings(path, gdf: gpd.GeoDataFrame, tag_columns: Sequence[str]) -> Path:
    """``gdf`` (Polygons in lon/lat, 7 decimals) as OSM XML with ``building=yes``."""
    osm = OsmXml()
    for geom, row in zip(gdf.geometry, gdf[list(tag_columns)].itertuples(index=False), strict=True):
        tags = {"building": "yes"}
        tags.update({k: v for k, v in zip(tag_columns, row, strict=True) if isinstance(v, str)})
        osm.polygon(geom, tags)
    return osm.write(path)


LON0, LAT0 = 13.4100000, 52.5300000
DEG = 1e-4  # about 6.8 m east-west and 11.1 m north-south at this latitude


def _lonlat(coords) -> np.ndarray:
    return np.round(LON0 + DEG * np.asarray(coords, float)[:, 0], 7), np.round(
        LAT0 + DEG * np.asarray(coords, float)[:, 1], 7
    )


def _poly(outer, *holes) -> shapely.Polygon:
    return shapely.Polygon(
        np.column_stack(_lonlat(outer)), [np.column_stack(_lonlat(h)) for h in holes]
    )


@pytest.fixture
def small_osm(tmp_path: Path) -> tuple[Path, dict]:
    """A box building, a courtyard relation, an unclosed way, a building node, a way
    with a missing node, and a highway."""
    osm = OsmXml()
    box = _poly([(0, 0), (2, 0), (2, 1), (0, 1)])
    court = _poly([(3, 0), (6, 0), (6, 3), (3, 3)], [(4, 1), (5, 1), (5, 2), (4, 2)])
    osm.polygon(box, {"building": "yes", "height": "12 m", "name": "box"})
    osm.polygon(court, {"building": "apartments", "building:levels": "4", "name": "court"})
    a, b, c = (osm.node(LON0 + DEG * x, LAT0 + DEG * 5) for x in (0, 1, 2))
    osm.way([a, b, c], {"building": "yes", "name": "open"})
    osm.node(LON0, LAT0 + DEG * 8, {"building": "yes"})
    d, e = osm.node(LON0, LAT0 + DEG * 9), osm.node(LON0 + DEG, LAT0 + DEG * 9)
    osm.way([d, e, 999_999, d], {"building": "yes", "name": "clipped"})  # node not in file
    osm.way([a, c], {"highway": "residential", "name": "Teststrasse"})
    osm.way([d, 999_998], {"highway": "footway"})  # only one located node
    return osm.write(tmp_path / "small.osm"), {"box": box, "court": court}


def test_is_osm_path():
    assert is_osm_path("x.osm.pbf") and is_osm_path("X.OSM") and is_osm_path("a/b.pbf")
    assert not is_osm_path("x.geojson") and not is_osm_path("osm.gpkg")


def test_osm_xml_buildings_courtyard_stays_open(small_osm):
    path, shapes = small_osm
    report = LoadReport()
    gdf = read_osm_buildings(path, report=report)
    assert gdf.crs.to_epsg() == 4326
    assert sorted(gdf["name"]) == ["box", "court"]
    by_name = dict(zip(gdf["name"], gdf.geometry, strict=True))
    for name, expected in shapes.items():
        got = by_name[name]
        assert got.geom_type == "MultiPolygon" and len(got.geoms) == 1
        assert shapely.equals_exact(
            shapely.normalize(got.geoms[0]), shapely.normalize(expected), 1e-9
        )
    assert len(by_name["court"].geoms[0].interiors) == 1
    row = gdf.set_index("name").loc["court"]
    assert row["building:levels"] == "4" and row["osm_id"].startswith("relation/")
    assert gdf.set_index("name").loc["box", "height"] == "12 m"
    # unclosed way + node + way with a missing node (read_buildings counts the areas)
    assert report.read == 3
    assert report.skipped == {NOT_CLOSED: 1, NOT_ASSEMBLED: 1, "non-polygon geometry (Point)": 1}


def test_osm_xml_through_read_buildings_heights_and_hole(small_osm):
    path, shapes = small_osm
    report = LoadReport()
    gdf = read_buildings(path, crs="EPSG:32633", report=report).set_index("name")
    assert report.kept == 2 and report.read == 5
    assert gdf.loc["box", "height_m"] == 12.0 and gdf.loc["box", "height_source"] == "height"
    assert gdf.loc["court", "height_m"] == 12.0 and gdf.loc["court", "height_source"] == "levels"
    expected = gpd.GeoSeries(list(shapes.values()), index=list(shapes), crs=4326).to_crs(32633)
    np.testing.assert_allclose(gdf.area[expected.index], expected.area, rtol=1e-9)
    # the courtyard (1e-4 deg square) is 1/9 of the outer 3e-4 deg square, roughly
    court = gdf.loc["court", "geometry"]
    assert court.geom_type == "Polygon" and len(court.interiors) == 1
    assert shapely.Polygon(court.exterior).area * (8 / 9) == pytest.approx(court.area, rel=1e-3)


def test_osm_xml_highways(small_osm):
    path, _ = small_osm
    report = LoadReport()
    roads = read_osm_highways(path, report=report)
    assert list(roads["name"]) == ["Teststrasse"]
    assert roads.geometry.iloc[0].equals_exact(
        shapely.LineString([(LON0, LAT0 + 5 * DEG), (LON0 + 2 * DEG, LAT0 + 5 * DEG)]), 1e-9
    )
    assert report.skipped == {f"road: {MISSING_NODES}": 1}
    lines = read_roads(path, crs="EPSG:32633")
    # 2e-4 deg along a parallel: N cos(lat) dlon on the WGS 84 ellipsoid (N = prime
    # vertical radius), times the UTM scale k = 0.9996 (1 + (dlambda cos lat)^2 / 2)
    lat = np.radians(LAT0 + 5 * DEG)
    n = 6_378_137.0 / np.sqrt(1 - 0.00669438 * np.sin(lat) ** 2)
    k = 0.9996 * (1 + (np.radians(LON0 - 15.0) * np.cos(lat)) ** 2 / 2)
    expected = n * np.cos(lat) * np.radians(2 * DEG) * k
    assert lines.length.iloc[0] == pytest.approx(expected, rel=1e-4)


def test_unreadable_osm_file(tmp_path):
    bad = tmp_path / "broken.osm.pbf"
    bad.write_bytes(b"this is not a protobuf file at all" * 10)
    with pytest.raises(InputError, match=r"broken\.osm\.pbf.*not a readable OSM file"):
        read_osm_buildings(bad)
    with pytest.raises(InputError, match=r"broken\.osm\.pbf.*not a readable OSM file"):
        read_buildings(bad)


def _count_building_ways(path: Path) -> tuple[int, int]:
    """(building ways, those with every node located in the file): brute force."""
    total = located = 0
    for way in (
        osmium.FileProcessor(str(path))
        .with_locations()
        .with_filter(osmium.filter.KeyFilter("building"))
    ):
        if way.is_way():
            total += 1
            located += all(n.location.valid() for n in way.nodes)
    return total, located


def test_finland_pbf_buildings_and_roads():
    path = shared_file("finland_small_town.osm.pbf")
    total, located = _count_building_ways(path)
    report = LoadReport()
    gdf = read_buildings(path, report=report)
    # The README's 2,171 building ways are the assemblable ones: the extract also
    # holds 48 building ways cut by its boundary (nodes missing), skipped and counted.
    assert (total, located) == (2219, 2171)
    assert report.read == total and report.kept == located == len(gdf)
    assert report.skipped == {NOT_ASSEMBLED: total - located}
    assert gdf.crs.to_epsg() == 32635  # UTM 35N for 26.95 E
    assert gdf.geom_type.eq("Polygon").all() and gdf.is_valid.all()
    assert report.height_sources == {"levels": 10, "default": 2161}
    lon, lat = gpd.GeoSeries(gdf.geometry.centroid, crs=gdf.crs).to_crs(4326).total_bounds[[0, 1]]
    assert 26.9 < lon < 27.0 and 60.5 < lat < 60.6

    road_report = LoadReport()
    roads = read_roads(path, crs=gdf.crs, report=road_report)
    skipped = road_report.skipped[f"road: {MISSING_NODES}"]
    assert len(roads) + skipped == 343  # the README's highway count
    assert roads.geom_type.eq("LineString").all() and (roads.length > 0).all()
    assert {"residential", "tertiary", "footway"} <= set(roads["highway"])


def test_osm_bbox_is_filtered_after_reading(small_osm):
    path, shapes = small_osm
    box = shapes["box"].buffer(DEG / 4).bounds  # the box building only, not the courtyard
    report = LoadReport()
    got = read_buildings(path, bbox=box, report=report)
    assert list(got["name"]) == ["box"]
    assert report.kept == 1


def test_building_parts_replace_their_outline(tmp_path):
    """A podium (10 m) and a tower (40 m) as building:part inside a 40 m outline."""
    osm = OsmXml()
    outline = _poly([(0, 0), (4, 0), (4, 2), (0, 2)])
    osm.polygon(outline, {"building": "yes", "height": "40", "name": "outline"})
    osm.polygon(_poly([(0, 0), (3, 0), (3, 2), (0, 2)]), {"building:part": "yes", "height": "10"})
    osm.polygon(_poly([(3, 0), (4, 0), (4, 2), (3, 2)]), {"building:part": "yes", "height": "40"})
    osm.polygon(_poly([(6, 0), (7, 0), (7, 1), (6, 1)]), {"building": "yes", "name": "alone"})
    path = osm.write(tmp_path / "parts.osm")
    report = LoadReport()
    got = read_buildings(path, crs="EPSG:32633", report=report)
    assert sorted(got["height_m"]) == [10.0, 10.0, 40.0]  # podium, "alone" (default), tower
    assert "outline" not in set(got["name"].dropna())
    assert report.skipped == {"OSM building outline drawn by its building:part areas": 1}
    assert report.read == 4 and report.kept == 3
    # the podium and the tower tile the outline: 3/4 and 1/4 of its area
    whole = gpd.GeoSeries([outline], crs=4326).to_crs(32633).area.iloc[0]
    parts = got[got["building:part"].notna()].sort_values("height_m").area.to_numpy()
    np.testing.assert_allclose(parts / whole, [0.75, 0.25], rtol=1e-4)
