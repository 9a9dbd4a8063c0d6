"""The 3-D map options on the command line: --dsm, CityJSON, --mesh, --vegetation, --foliage."""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pytest
import shapely
from cityjson_fixtures import box, gable, write_cityjson
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, write_box_city, write_dem
from pyproj import Transformer
from test_cli_info import assert_one_line_error, run
from test_dsm import random_city, rasterise

OX, OY = DEFAULT_ORIGIN
TO_LONLAT = Transformer.from_crs(DEFAULT_CRS, "EPSG:4326", always_xy=True)


def lonlat(x: float, y: float) -> str:
    """``LON,LAT`` text of local metres."""
    lon, lat = TO_LONLAT.transform(OX + x, OY + y)
    return f"{lon:.7f},{lat:.7f}"


def info(*args) -> dict:
    result = run("info", *args, "--json")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


@pytest.fixture
def city_json(tmp_path):
    objects = [
        ("house", "Building", [("2.2", gable(0, 0, 10, 20, 6, 10))], {}),
        ("block", "Building", [("2.2", box(40, 0, 60, 30, 0, 25))], {}),
        ("tree", "SolitaryVegetationObject", [("2", box(20, 40, 26, 46, 2, 12))], {}),
    ]
    return write_cityjson(tmp_path, objects, name="city.city.json")


def test_info_reads_cityjson_through_buildings(city_json):
    summary = info("--buildings", city_json)
    assert summary["n_buildings"] == 2 and summary["ground"] == "model ground"
    assert set(summary["parts"]) == {"terrain", "cityjson", "vegetation"}
    assert summary["report"]["vegetation"] == {"city.city.json: 3-D plant covers": 1}
    k = info("--buildings", city_json, "--foliage", "beer-lambert")
    assert "vegetation" not in k["parts"] and k["foliage"] == 0.5
    lod = info("--buildings", city_json, "--lod", "2")  # only the tree has LoD 2
    assert lod["report"]["skipped"] == {"CityJSON Building: no LoD 2 geometry": 2}
    none = run("info", "--buildings", city_json, "--lod", "1.2")
    assert_one_line_error(none, 2, "no obstacle or vegetation objects")


def test_info_reads_the_glb_that_geotrack_mesh_wrote(tmp_path):
    city = write_box_city(tmp_path, [(0, 0, 20, 20, 15.0), (40, 0, 60, 25, 30.0)])
    dem = write_dem(tmp_path, lambda x, y: 100 + 0.02 * x + 0 * y, (-100, -100, 200, 200))
    out = tmp_path / "nyc.glb"
    assert run("mesh", "--buildings", city, "--dem", dem, "--out", out).exit_code == 0
    reference = info("--buildings", city, "--dem", dem)
    for flag in ("--buildings", "--mesh"):
        summary = info(flag, out)
        assert summary["n_triangles"] == reference["n_triangles"]
        assert summary["ground"] == "mesh ground" and summary["crs"] == reference["crs"]


def test_dsm_mesh_and_vegetation_options(tmp_path):
    city = random_city(np.random.default_rng(7), n=10)
    dsm = rasterise(city, tmp_path / "dsm.tif")
    assert info("--dsm", dsm)["ground"] == "DSM"
    trees = tmp_path / "trees.geojson"
    gpd.GeoDataFrame(
        {"height": [12.0, 8.0]},
        geometry=[shapely.Point(OX - 30, OY - 30), shapely.Point(OX - 20, OY - 40)],
        crs=DEFAULT_CRS,
    ).to_file(trees)
    summary = info("--dsm", dsm, "--vegetation", trees, "--foliage", "0.7")
    assert summary["n_crowns"] == 2 and summary["foliage"] == 0.7
    assert summary["report"]["vegetation"] == {"trees.geojson: tree": 2}
    kiosk = tmp_path / "kiosk.obj"
    kiosk.write_text(
        "v 0 0 0\nv 4 0 0\nv 4 4 0\nv 0 4 0\nv 0 0 3\nv 4 0 3\nv 4 4 3\nv 0 4 3\n"
        "f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\n"
        "f 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n"
    )
    with_mesh = info("--dsm", dsm, "--mesh", kiosk, "--mesh-origin", lonlat(-40, -40) + ",0")
    assert with_mesh["parts"]["mesh"] == 12
    crs_origin = info(
        "--dsm", dsm, "--mesh", kiosk, "--mesh-crs", DEFAULT_CRS, "--mesh-origin", f"{OX},{OY}"
    )
    assert crs_origin["parts"]["mesh"] == 12


def test_plan_simulate_and_visibility_accept_the_new_layers(city_json, tmp_path):
    target = lonlat(25, 25)
    common = ["--buildings", city_json, "--foliage", "0.5", "--target", target]
    out = tmp_path / "plan"
    result = run("plan", *common, "--radius", "80", "--altitude", "60", "--out", out)
    assert result.exit_code == 0, result.output
    plan = json.loads((out / "plan.json").read_text())
    assert plan["altitude_m"] == pytest.approx(60.0, abs=0.5)  # AGL over the model ground at 0
    vis = tmp_path / "v.tif"
    result = run(
        "visibility", "--buildings", city_json, "--plan", out / "plan.json", "--around", "60",
        "--resolution", "5", "--out", vis,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    sim = tmp_path / "sim"
    result = run(
        "simulate", *common, "--duration", "20", "--radius", "120", "--altitude", "60",
        "--strategies", "centred", "--out", sim,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert (sim / "metrics.json").is_file()


def test_bad_3d_inputs_exit_2_with_one_line(tmp_path):
    bad = tmp_path / "city.city.json"
    bad.write_text('{"type": "CityJSON", "version": "2.0", "CityObjects": {}, "vertices": [')
    assert_one_line_error(run("info", "--buildings", bad), 2, str(bad), "not a CityJSON file")
    glb = tmp_path / "lost.glb"
    glb.write_bytes(b"glTF")
    assert_one_line_error(run("info", "--buildings", glb), 2, str(glb), "no georeference")
    result = run("info", "--mesh", glb, "--mesh-origin", "nope")
    assert result.exit_code == 2 and "X,Y or X,Y,Z" in result.output
    dem = write_dem(tmp_path, lambda x, y: 0 * x + 0 * y, (0, 0, 100, 100))
    result = run("info", "--dem", dem, "--foliage", "dense")
    assert result.exit_code == 2 and "neither 'opaque' nor a number" in result.output
    notdsm = tmp_path / "dsm.tif"
    notdsm.write_text("not a raster")
    assert_one_line_error(run("info", "--dsm", notdsm), 2, str(notdsm), "not a raster")
