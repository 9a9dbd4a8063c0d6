"""Vector loading (geotrack.io.vector): formats, bad input, geometry hygiene, CRS and bbox."""

from __future__ import annotations

from pathlib import Path

import geopandas as gpd
import numpy as np
import osmium
import pandas as pd
import pyogrio
import pytest
import shapely
from conftest import DEFAULT_ORIGIN, shared_file, write_box_city, write_dem
from pyproj import Transformer
from test_osm import write_osm_buildings

import geotrack.io.vector
from geotrack.crs import bbox_in_crs
from geotrack.errors import InputError
from geotrack.io.report import LoadReport
from geotrack.io.vector import read_buildings, read_roads

OX, OY = DEFAULT_ORIGIN
FT = 0.3048

# ----------------------------------------------------------------------------- round trip

LON0, LAT0, DEG = 13.41, 52.53, 1e-4


def _ll(coords) -> list[tuple[float, float]]:
    """Local grid units (1e-4 deg) to lon/lat rounded to OSM's 1e-7 deg resolution."""
    return [(round(LON0 + DEG * x, 7), round(LAT0 + DEG * y, 7)) for x, y in coords]


ROUND_TRIP = gpd.GeoDataFrame(
    {
        "name": ["box", "court", "ell", "plain", "tower"],
        "height": ["12 m", None, "40 ft", None, "30;45"],
        "building:levels": [None, "4", None, None, "10"],
        "min_height": [None, None, "3", None, None],
    },
    geometry=[
        shapely.Polygon(_ll([(0, 0), (2, 0), (2, 1), (0, 1)])),
        shapely.Polygon(
            _ll([(3, 0), (6, 0), (6, 3), (3, 3)]), [_ll([(4, 1), (5, 1), (5, 2), (4, 2)])]
        ),
        shapely.Polygon(_ll([(0, 2), (2, 2), (2, 3), (1, 3), (1, 5), (0, 5)])),
        shapely.Polygon(_ll([(7.5, 0), (9, 1.5), (7.5, 3), (6.5, 1.5)])),
        shapely.Polygon(_ll([(3, 4), (4, 4), (4, 5), (3, 5)])),
    ],
    crs="EPSG:4326",
)
# by hand: 12 m; 4 levels x 3 m; 40 ft (base 3 m); default; largest of 30;45
EXPECTED_HEIGHT = {"box": 12.0, "court": 12.0, "ell": 40 * FT, "plain": 10.0, "tower": 45.0}
EXPECTED_BASE = {"box": 0.0, "court": 0.0, "ell": 3.0, "plain": 0.0, "tower": 0.0}
EXPECTED_SOURCE = {
    "box": "height", "court": "levels", "ell": "height", "plain": "default", "tower": "height",
}  # fmt: skip


def _write(gdf: gpd.GeoDataFrame, path: Path) -> Path:
    if path.suffix == ".parquet":
        gdf.to_parquet(path)
    elif path.name.endswith((".osm", ".osm.pbf")):
        xml = write_osm_buildings(
            path.with_name("xml.osm"), gdf, ["name", "height", "building:levels", "min_height"]
        )
        if path.suffix == ".pbf":
            with osmium.SimpleWriter(str(path)) as writer:
                for obj in osmium.FileProcessor(str(xml)):
                    writer.add(obj)
        else:
            xml.rename(path)
    else:
        gdf.to_file(path)
    return path


SHAPEFILE_NAMES = (  # GDAL truncates long field names in Shapefiles, as tested below
    "ignore:Column names longer than 10 characters:UserWarning",
    "ignore:Normalized/laundered field name:RuntimeWarning",
)


@pytest.mark.filterwarnings(*SHAPEFILE_NAMES)
@pytest.mark.parametrize(
    "suffix", [".geojson", ".gpkg", ".shp", ".fgb", ".parquet", ".osm", ".osm.pbf"]
)
def test_formats_round_trip(tmp_path, suffix):
    path = _write(ROUND_TRIP, tmp_path / f"city{suffix}")
    report = LoadReport()
    got = read_buildings(path, report=report).set_index("name").sort_index()
    assert got.crs.to_epsg() == 32633  # UTM 33N holds 13.41 E
    expected = ROUND_TRIP.set_index("name").sort_index().geometry.to_crs(32633)
    assert list(got.index) == list(expected.index)
    np.testing.assert_allclose(got.area, expected.area, rtol=1e-6)
    np.testing.assert_allclose(got.bounds, expected.bounds, rtol=1e-6)
    assert got.geom_type.eq("Polygon").all()
    assert [len(p.interiors) for p in got.geometry] == [len(p.interiors) for p in expected]
    np.testing.assert_allclose(got["height_m"], [EXPECTED_HEIGHT[n] for n in got.index])
    np.testing.assert_allclose(got["min_height_m"], [EXPECTED_BASE[n] for n in got.index])
    assert dict(got["height_source"]) == EXPECTED_SOURCE
    assert report.read == report.kept == 5 and not report.skipped and not report.repaired
    assert report.sources == [str(path)]


# ----------------------------------------------------------------------------- bad input


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"nowhere\.gpkg: file not found"):
        read_buildings(tmp_path / "nowhere.gpkg")


def test_directory_is_not_a_vector_file(tmp_path):
    with pytest.raises(InputError, match=r"is a directory"):
        read_buildings(tmp_path)


def test_text_file_is_not_a_vector_file(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("buildings are tall\nsome are not\n")
    with pytest.raises(InputError, match=r"notes\.txt: not a vector file"):
        read_buildings(path)


def test_geotiff_is_not_a_vector_file(tmp_path):
    path = write_dem(tmp_path, lambda x, y: x * 0.0 + 5.0, (0, 0, 100, 100), name="ground.tif")
    with pytest.raises(InputError, match=r"ground\.tif: not a vector file"):
        read_buildings(path)


def test_truncated_geojson(tmp_path):
    path = tmp_path / "cut.geojson"
    path.write_text('{"type": "FeatureCollection", "features": [{"type": "Feature", "geom')
    with pytest.raises(InputError, match=r"cut\.geojson: not a vector file"):
        read_buildings(path)


def test_table_without_geometry(tmp_path):
    path = tmp_path / "table.csv"
    path.write_text("name,height\na,12\n")
    with pytest.raises(InputError, match=r"table\.csv: .*no geometry column"):
        read_buildings(path)


def test_not_a_geoparquet_file(tmp_path):
    path = tmp_path / "plain.parquet"
    pd.DataFrame({"a": [1, 2]}).to_parquet(path)
    with pytest.raises(InputError, match=r"plain\.parquet: not a GeoParquet file"):
        read_buildings(path)


@pytest.mark.parametrize("name", ["empty.gpkg", "empty.geojson", "empty.parquet"])
def test_empty_layer(tmp_path, name):
    path = write_box_city(tmp_path, np.empty((0, 5)), name=name)
    with pytest.raises(InputError, match=rf"{name.replace('.', '[.]')}: no features .*empty"):
        read_buildings(path)


def _write_no_crs(tmp_path: Path, coords_box) -> Path:
    gdf = gpd.GeoDataFrame({"height": [5.0]}, geometry=[shapely.box(*coords_box)])
    path = tmp_path / "nocrs.shp"
    with pytest.warns(UserWarning, match="crs"):
        gdf.to_file(path)
    return path


def test_no_crs_is_an_error_unless_crs_is_given(tmp_path):
    path = _write_no_crs(tmp_path, (OX, OY, OX + 10, OY + 20))
    with pytest.raises(InputError, match=r"nocrs\.shp: file has no CRS; say which .* crs"):
        read_buildings(path)
    got = read_buildings(path, crs="EPSG:32633")
    assert got.crs.to_epsg() == 32633
    np.testing.assert_allclose(got.total_bounds, [OX, OY, OX + 10, OY + 20])


def test_no_crs_with_degree_coordinates_and_projected_crs(tmp_path):
    path = _write_no_crs(tmp_path, (13.4, 52.5, 13.401, 52.501))
    with pytest.raises(InputError, match=r"nocrs\.shp: .*look like lon/lat degrees"):
        read_buildings(path, crs="EPSG:32633")


def test_geographic_crs_holding_metres(tmp_path):
    path = write_box_city(tmp_path, [[0, 0, 10, 10, 5]], name="wrong.geojson", crs="EPSG:4326")
    with pytest.raises(InputError, match=r"wrong\.geojson: .*too large for degrees.*EPSG:4326"):
        read_buildings(path)


@pytest.mark.parametrize("epsg", [32633, 32618, 3857])  # Berlin's zone, New York's, web
def test_projected_crs_holding_degrees(tmp_path, epsg):
    gdf = gpd.GeoDataFrame(geometry=[shapely.box(13.4, 52.5, 13.401, 52.501)], crs=epsg)
    path = tmp_path / "wrong.gpkg"
    gdf.to_file(path)
    with pytest.raises(InputError, match=rf"wrong\.gpkg: .*look like lon/lat degrees.*{epsg}"):
        read_buildings(path)


def test_projected_coordinates_near_the_false_origin_are_fine(tmp_path):
    # a local metric grid: 60 m x 40 m of buildings around (0, 0) of a custom TM
    local_tm = "+proj=tmerc +lat_0=52.5 +lon_0=13.4 +k=1 +x_0=0 +y_0=0 +ellps=WGS84 +units=m"
    path = write_box_city(
        tmp_path, [[-30, -20, 30, 20, 9]], name="site.gpkg", crs=local_tm, origin=(0.0, 0.0)
    )
    got = read_buildings(path, crs=local_tm)
    np.testing.assert_allclose(got.total_bounds, [-30, -20, 30, 20], atol=1e-9)


def test_requested_crs_must_be_projected(tmp_path):
    path = write_box_city(tmp_path, [[0, 0, 10, 10, 5]])
    with pytest.raises(InputError, match=r"crs: CRS EPSG:4326 is not projected"):
        read_buildings(path, crs="EPSG:4326")
    with pytest.raises(InputError, match=r"crs: unknown CRS"):
        read_buildings(path, crs="EPSG:999999")


def test_only_points_and_lines(tmp_path):
    path = write_box_city(
        tmp_path,
        np.empty((0, 4)),
        name="pois.gpkg",
        geometries=[shapely.Point(OX, OY), shapely.LineString([(OX, OY), (OX + 5, OY)])],
    )
    with pytest.raises(InputError, match=r"pois\.gpkg: no polygon features .*Point"):
        read_buildings(path)


def test_geometry_hygiene_is_counted(tmp_path):
    o = np.array([OX, OY])
    bowtie = shapely.Polygon(o + [(0, 0), (20, 20), (20, 0), (0, 20)])
    collapsed = shapely.Polygon(o + [(0, 0), (10, 0), (20, 0), (0, 0)])
    with_z = shapely.Polygon([(*p, 7.0) for p in o + [(50, 0), (60, 0), (60, 10), (50, 10)]])
    multi = shapely.MultiPolygon(
        [
            shapely.box(*(o + [100, 0]), *(o + [110, 5])),
            shapely.box(*(o + [120, 0]), *(o + [125, 6])),
        ]
    )
    extras = [
        shapely.Point(*o),
        shapely.Point(*(o + 1)),
        shapely.LineString([o, o + 5]),
        bowtie,
        with_z,
        multi,
        shapely.Polygon(),
        None,
        collapsed,
    ]
    names = ["a", "b", "p1", "p2", "line", "bowtie", "z", "multi", "empty", "null", "collapsed"]
    path = write_box_city(
        tmp_path,
        [[200, 0, 210, 10], [220, 0, 230, 10]],
        name="messy.gpkg",
        geometries=extras,
        properties={"name": names},
    )
    report = LoadReport()
    got = read_buildings(path, crs="EPSG:32633", report=report)
    assert report.read == 11 and report.kept == 7 == len(got)
    assert report.skipped == {
        "non-polygon geometry (Point)": 2,
        "non-polygon geometry (LineString)": 1,
        "empty or null geometry": 2,
        "invalid polygon with nothing left after repair": 1,
    }
    assert report.repaired == {
        "invalid polygon repaired": 1,  # the bowtie (the collapsed ring is skipped)
        "multipolygon split": 2,  # the multipolygon and the repaired bowtie
        "z coordinate dropped": 1,
    }
    assert got.geom_type.eq("Polygon").all() and got.is_valid.all()
    assert not shapely.has_z(got.geometry.to_numpy()).any()
    areas = got.groupby("name").geometry.apply(lambda s: sorted(s.area.round(9)))
    # bowtie: two triangles of base 20 m and height 10 m; the multipolygon: 10x5 and 5x6
    assert areas.to_dict() == {
        "a": [100.0], "b": [100.0], "bowtie": [100.0, 100.0], "multi": [30.0, 50.0],
        "z": [100.0],
    }  # fmt: skip


def test_heights_through_the_loader(tmp_path):
    heights = ["12", "12 m", "40 ft", "12;15", None, "0", "-3", "5000"]
    levels = [None, None, None, None, "2", "3", None, None]
    boxes = [[30 * i, 0, 30 * i + 10, 10] for i in range(len(heights))]
    path = write_box_city(
        tmp_path,
        boxes,
        name="heights.gpkg",
        properties={"height": heights, "building:levels": levels},
    )
    report = LoadReport()
    got = read_buildings(path, crs="EPSG:32633", default_height=8.0, report=report)
    expected = [12.0, 12.0, 40 * FT, 15.0, 6.0, 9.0, 8.0, 8.0]
    np.testing.assert_allclose(got["height_m"], expected)
    assert report.height_sources == {"height": 4, "levels": 2, "default": 2}
    assert report.height_fallbacks == {"height <= 0": 2, "height > 1000 m": 1}


@pytest.mark.filterwarnings(*SHAPEFILE_NAMES)
def test_shapefile_truncated_height_columns(tmp_path):
    gdf = gpd.GeoDataFrame(
        {"building:levels": ["5"], "roof:levels": ["1"]},
        geometry=[shapely.box(OX, OY, OX + 10, OY + 10)],
        crs=32633,
    )
    path = tmp_path / "short.shp"
    gdf.to_file(path)
    assert set(pyogrio.read_info(path)["fields"]) == {"building_l", "roof_level"}
    got = read_buildings(path)
    assert got["height_m"].iloc[0] == (5 + 1) * 3.0 and got["height_source"].iloc[0] == "levels"


def test_utm_zone_is_chosen_from_the_data(tmp_path):
    path = write_box_city(tmp_path, [[0, 0, 10, 10, 5]], out_crs="EPSG:4326")
    got = read_buildings(path)
    assert got.crs.to_epsg() == 32633  # the data were written from UTM 33N
    np.testing.assert_allclose(got.total_bounds, [OX, OY, OX + 10, OY + 10], atol=1e-6)


# ----------------------------------------------------------------------------- roads


def test_roads_from_a_line_layer(tmp_path):
    lines = [
        shapely.LineString([(OX, OY), (OX + 30, OY + 40)]),
        shapely.MultiLineString([[(OX, OY), (OX, OY + 10)], [(OX + 5, OY), (OX + 5, OY + 7)]]),
        shapely.Point(OX, OY),
    ]
    path = write_box_city(
        tmp_path, np.empty((0, 4)), name="roads.gpkg", geometries=lines, out_crs="EPSG:4326"
    )
    report = LoadReport()
    roads = read_roads(path, crs="EPSG:32633", report=report)
    np.testing.assert_allclose(sorted(roads.length), [7.0, 10.0, 50.0], rtol=1e-7)
    assert report.skipped == {"road: non-line geometry (Point)": 1}
    assert report.repaired == {"road: multiline split": 1}
    assert report.read == 0 and report.sources == [str(path)]


def test_roads_need_lines_and_a_projected_crs(tmp_path):
    path = write_box_city(tmp_path, [[0, 0, 10, 10, 5]], name="blocks.gpkg")
    with pytest.raises(InputError, match=r"blocks\.gpkg: no line features"):
        read_roads(path, crs="EPSG:32633")
    with pytest.raises(InputError, match=r"crs: CRS EPSG:4326 is not projected"):
        read_roads(path, crs="EPSG:4326")


# ----------------------------------------------------------------------------- bbox


def test_bbox_in_crs_identity_and_bad_boxes():
    box = (OX, OY, OX + 100.0, OY + 50.0)
    assert bbox_in_crs(box, "EPSG:32633", "EPSG:32633") == box
    with pytest.raises(InputError, match=r"bbox: .*look like lon/lat degrees"):
        bbox_in_crs((13.40, 52.50, 13.41, 52.51), "EPSG:32633", "EPSG:4326")  # forgot bbox_crs
    for bad in [(1, 2, 3), (3, 2, 1, 4), (1, 4, 3, 2), ("a", 2, 3, 4), (0, 0, np.nan, 1)]:
        with pytest.raises(InputError, match=r"bbox: "):
            bbox_in_crs(bad, "EPSG:4326", "EPSG:32633")
    with pytest.raises(InputError, match=r"bbox: .*too large for degrees"):
        bbox_in_crs((OX, OY, OX + 100, OY + 100), "EPSG:4326", "EPSG:32633")


def test_bbox_in_crs_encloses_the_curved_box():
    box = (14.0, 52.0, 16.0, 53.0)  # 2 x 1 degrees around UTM 33N's central meridian (15 E)
    t = Transformer.from_crs(4326, 32633, always_xy=True)
    s = np.linspace(0.0, 1.0, 2001)
    w, so, e, n = box
    lon = np.concatenate([w + (e - w) * s, np.full_like(s, e), w + (e - w) * s, np.full_like(s, w)])
    lat = np.concatenate(
        [np.full_like(s, so), so + (n - so) * s, np.full_like(s, n), so + (n - so) * s]
    )
    x, y = t.transform(lon, lat)
    dense = (x.min(), y.min(), x.max(), y.max())
    corners = t.transform([w, e, e, w], [so, so, n, n])
    got = bbox_in_crs(box, "EPSG:4326", "EPSG:32633")
    np.testing.assert_allclose(got, dense, atol=0.05)
    # the south edge (a parallel) sags to its lowest northing on the central
    # meridian, ~ (dlon^2 / 2) N sin(lat) cos(lat) = 470 m below the corners
    assert got[1] < min(corners[1]) - 400.0


def _grid_city(tmp_path: Path, name: str, **kw) -> Path:
    """400 buildings 10 m x 10 m on a 25 m grid (local 0..485 m), names 'b<i>'."""
    i, j = np.meshgrid(np.arange(20), np.arange(20), indexing="ij")
    x0, y0 = 25.0 * i.ravel(), 25.0 * j.ravel()
    boxes = np.column_stack([x0, y0, x0 + 10, y0 + 10, np.full(x0.size, 9.0)])
    names = [f"b{k}" for k in range(len(boxes))]
    return write_box_city(tmp_path, boxes, name=name, properties={"name": names}, **kw)


def _intersecting(path: Path, box, box_crs) -> set[str]:
    """Brute force: names of the features of ``path`` intersecting ``box`` (in ``box_crs``)."""
    gdf = gpd.read_parquet(path) if path.suffix == ".parquet" else gpd.read_file(path)
    gdf = gdf.to_crs(box_crs)
    return set(gdf.loc[gdf.intersects(shapely.box(*box)), "name"])


@pytest.mark.parametrize("name", ["grid.gpkg", "grid.geojson", "grid.fgb", "grid.parquet"])
def test_bbox_read_in_the_file_crs_is_exact(tmp_path, name):
    path = _grid_city(tmp_path, name)
    # cuts through buildings, and its east edge touches the west side of a column
    box = (OX + 33.0, OY + 47.0, OX + 125.0, OY + 161.0)
    expected = _intersecting(path, box, "EPSG:32633")
    # columns x0 = 25 (cut), 50, 75, 100, 125 (touched); rows y0 = 50 ... 150
    assert len(expected) == 5 * 5
    report = LoadReport()
    got = read_buildings(path, bbox=box, bbox_crs="EPSG:32633", report=report)
    assert set(got["name"]) == expected
    assert report.read == report.kept == len(expected)


def _lonlat_box(x0: float, y0: float, x1: float, y1: float) -> tuple:
    """Lon/lat extent of two local UTM 33N corners (m)."""
    t = Transformer.from_crs(32633, 4326, always_xy=True)
    (w, e), (s, n) = t.transform([OX + x0, OX + x1], [OY + y0, OY + y1])
    return (min(w, e), min(s, n), max(w, e), max(s, n))


def test_bbox_read_in_lonlat_matches_brute_force(tmp_path):
    path = _grid_city(tmp_path, "grid.gpkg")
    box = _lonlat_box(61.0, 13.0, 402.0, 298.0)
    expected = _intersecting(path, box, "EPSG:4326")
    got = read_buildings(path, bbox=box)
    assert 100 < len(expected) < 400
    assert set(got["name"]) == expected


def test_bbox_read_is_a_spatially_filtered_read(tmp_path, monkeypatch):
    path = _grid_city(tmp_path, "grid.gpkg", out_crs="EPSG:3857")
    calls = []
    real = pyogrio.read_dataframe

    def spy(*args, **kw):
        calls.append(kw.get("bbox"))
        return real(*args, **kw)

    monkeypatch.setattr(geotrack.io.vector.pyogrio, "read_dataframe", spy)
    box = _lonlat_box(-20.0, 30.0, 140.0, 90.0)
    got = read_buildings(path, bbox=box)
    assert len(got) > 0
    assert calls == [bbox_in_crs(box, "EPSG:4326", "EPSG:3857")]
    assert set(got["name"]) == _intersecting(path, box, "EPSG:4326")


def test_geoparquet_with_bbox_covering(tmp_path):
    path = tmp_path / "covered.parquet"
    plain = _grid_city(tmp_path, "plain.gpkg")
    gpd.read_file(plain).to_parquet(path, write_covering_bbox=True)
    box = (OX + 33.0, OY + 47.0, OX + 125.0, OY + 161.0)
    got = read_buildings(path, bbox=box, bbox_crs="EPSG:32633")
    assert set(got["name"]) == _intersecting(path, box, "EPSG:32633")


def test_bbox_with_nothing_inside(tmp_path):
    path = _grid_city(tmp_path, "grid.gpkg")
    box = (OX + 1000.0, OY, OX + 1100.0, OY + 100.0)
    with pytest.raises(InputError, match=r"grid\.gpkg: no features inside bbox"):
        read_buildings(path, bbox=box, bbox_crs="EPSG:32633")


# ----------------------------------------------------------------------------- real data


def _expected_sources(raw: pd.DataFrame, height_col: str, levels_col: str) -> dict:
    """Height rule per feature by brute force: a positive number <= 1000, else levels."""
    h = pd.to_numeric(raw[height_col], errors="coerce")
    lv = pd.to_numeric(raw[levels_col], errors="coerce")
    use_h = (h > 0) & (h <= 1000)
    use_lv = ~use_h & (lv > 0)
    counts = {"height": int(use_h.sum()), "levels": int(use_lv.sum())}
    counts["default"] = len(raw) - counts["height"] - counts["levels"]
    return {k: v for k, v in counts.items() if v}


def test_berlin_heights_and_bbox():
    path = shared_file("berlin_prenzlauer_berg.geojson")
    raw = gpd.read_file(path)
    report = LoadReport()
    got = read_buildings(path, report=report)
    assert report.read == len(raw) == 635 and report.kept == len(got)
    assert got.crs.to_epsg() == 32633
    assert dict(report.height_sources) == _expected_sources(raw, "height", "levels")
    assert report.height_sources["height"] == 305  # the README's count
    assert got["height_m"].between(2.0, 100.0).all() and got.is_valid.all()
    box = (13.417, 52.537, 13.421, 52.540)
    inside = read_buildings(path, bbox=box)
    assert set(inside["id"]) == set(raw.loc[raw.intersects(shapely.box(*box)), "id"])
    assert 0 < len(inside) < len(raw)


def test_nyc_heights():
    path = shared_file("nyc_union_square.geojson")
    raw = gpd.read_file(path)
    report = LoadReport()
    got = read_buildings(path, report=report)
    assert got.crs.to_epsg() == 32618 and report.kept == len(raw) == 67
    assert dict(report.height_sources) == _expected_sources(raw, "height", "building:levels")
    assert got["height_m"].between(5.0, 84.0).all()  # the README's range
    np.testing.assert_allclose(got["height_m"], pd.to_numeric(raw["height"]).to_numpy(), rtol=1e-12)


def test_first_of_several_layers_is_read_and_noted(tmp_path):
    path = tmp_path / "two.gpkg"
    gpd.GeoDataFrame(geometry=[shapely.box(OX, OY, OX + 10, OY + 10)], crs=32633).to_file(
        path, layer="blocks"
    )
    gpd.GeoDataFrame(geometry=[shapely.Point(OX, OY)], crs=32633).to_file(path, layer="trees")
    report = LoadReport()
    got = read_buildings(path, report=report)
    assert len(got) == 1 and got.area.iloc[0] == pytest.approx(100.0)
    assert "two.gpkg: 2 layers, read the first, 'blocks'" in report.notes


def test_geoparquet_without_crs(tmp_path):
    path = tmp_path / "nocrs.parquet"
    gpd.GeoDataFrame(geometry=[shapely.box(OX, OY, OX + 10, OY + 10)]).to_parquet(path)
    with pytest.raises(InputError, match=r"nocrs\.parquet: file has no CRS"):
        read_buildings(path)
    assert read_buildings(path, crs="EPSG:32633").area.iloc[0] == pytest.approx(100.0)


def test_read_polygons_keeps_zones_without_height_logic(tmp_path):
    """No-fly zones are polygons: no height columns, no building hygiene beyond geometry."""
    from geotrack.io.vector import read_polygons

    zones = write_box_city(
        tmp_path, [[0, 0, 50, 40, 0.0], [100, 0, 120, 30, -5.0]], name="zones.gpkg"
    )
    gdf = read_polygons(zones, crs="EPSG:32633")
    assert len(gdf) == 2 and "height_m" not in gdf.columns  # read_buildings would add heights
    np.testing.assert_allclose(gdf.area, [2000.0, 600.0])
    assert gdf.crs.to_epsg() == 32633
    lines = write_box_city(
        tmp_path,
        [],
        name="lines.geojson",
        geometries=[shapely.LineString([(OX, OY), (OX + 1, OY)])],
    )
    with pytest.raises(InputError, match="lines.geojson: no polygon features"):
        read_polygons(lines, crs="EPSG:32633")
    osm = tmp_path / "city.osm"
    osm.write_text("<osm version='0.6'></osm>\n")
    with pytest.raises(InputError, match="holds no zones"):
        read_polygons(osm, crs="EPSG:32633")
