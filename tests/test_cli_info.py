"""``geotrack`` CLI: error boundary, coordinate parsing, and ``geotrack info``.

Expected values come from the input files themselves (feature counts and tags
read with ``json``/``pyogrio``, UTM zones from the zone formula, extents from
the raw coordinates, 12 triangles per closed box), not from geotrack.
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import subprocess
import sys
from pathlib import Path

import click
import numpy as np
import pyogrio
import pytest
import rasterio
import shapely
from click.testing import CliRunner, Result
from conftest import DEMO_CITY, DEMO_DEM, shared_file, write_box_city, write_dem
from geotrack_cli import main as main_module
from geotrack_cli.console import progress, to_json
from geotrack_cli.main import cli
from geotrack_cli.params import BBOX, LONLAT, parse_coordinates
from pyproj import Transformer

from geotrack.errors import InputError

# A western-hemisphere fixture: UTM 18N near Manhattan (lon ~ -74.0).
NYC_CRS = "EPSG:32618"
NYC_ORIGIN = (583_000.0, 4_507_000.0)


def run(*args: str, env: dict | None = None) -> Result:
    """Invoke ``geotrack ARGS`` in-process."""
    return CliRunner().invoke(cli, [str(a) for a in args], env=env)


def assert_one_line_error(result: Result, code: int = 2, *needles: str) -> str:
    """The run failed with ``code`` and exactly one ``geotrack: error:`` line on stderr."""
    assert result.exit_code == code, (result.exit_code, result.output, result.stderr)
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("geotrack: error: "), lines[0]
    assert "Traceback" not in result.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def utm_epsg(lon: float, lat: float) -> str:
    """WGS 84 / UTM zone EPSG code from the zone formula (no Norway/Svalbard exceptions)."""
    zone = int(math.floor((lon + 180.0) / 6.0)) + 1
    return f"EPSG:{(32600 if lat >= 0 else 32700) + zone}"


def info_json(*args: str) -> dict:
    result = run("info", *args, "--json")
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout)


# --- probe commands for the error boundary and the coordinate types ---------------------


@click.command("probe")
@click.option("--target", type=LONLAT)
@click.option("--bbox", type=BBOX)
@click.option("--fail", type=click.Choice(["input", "internal"]))
def probe(target, bbox, fail):
    """Echo parsed coordinates, or raise on request."""
    if fail == "input":
        raise InputError("city.geojson: something is wrong with it")
    if fail == "internal":
        raise RuntimeError("unexpected\nsecond line")
    click.echo(json.dumps({"target": target, "bbox": bbox}))


@pytest.fixture
def with_probe():
    cli.add_command(probe)
    yield
    cli.commands.pop("probe")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("-73.95,40.77", (-73.95, 40.77)),
        (" -73.95 , -40.77 ", (-73.95, -40.77)),
        ("73.95W,40.77N", (-73.95, 40.77)),
        ("18.42E,33.93s", (18.42, -33.93)),
        ("+1e-3,.5", (0.001, 0.5)),
    ],
)
def test_target_parses_negative_and_hemisphere_values(with_probe, text, expected):
    result = run("probe", "--target", text)
    assert result.exit_code == 0, result.stderr
    assert tuple(json.loads(result.stdout)["target"]) == pytest.approx(expected)


def test_bbox_with_western_longitudes(with_probe):
    result = run("probe", "--bbox", "-74.01,40.70,-73.98,40.72")
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["bbox"] == [-74.01, 40.70, -73.98, 40.72]


@pytest.mark.parametrize(
    ("option", "text"),
    [
        ("--target", "-73.95"),
        ("--target", "abc,40"),
        ("--target", "200,10"),
        ("--target", "10,-91"),
        ("--target", "73.95N,40.77E"),
        ("--target", "-73.95W,40.77"),
        ("--target", "nan,1"),
        ("--bbox", "1,2,3"),
        ("--bbox", "-73.9,40.7,-74.0,40.8"),
        ("--bbox", "0,5,1,5"),
    ],
)
def test_bad_coordinates_exit_2_one_line(with_probe, option, text):
    assert_one_line_error(run("probe", option, text), 2, option)


def test_parse_coordinates_counts_values():
    assert parse_coordinates("1,-2,3,-4", 4, "xyxy") == (1.0, -2.0, 3.0, -4.0)
    with pytest.raises(ValueError, match="expected 2"):
        parse_coordinates("1,2,3", 2, "xy")


def test_input_error_exits_2_with_its_message(with_probe):
    result = run("probe", "--fail", "input")
    line = assert_one_line_error(result, 2)
    assert line == "geotrack: error: city.geojson: something is wrong with it"


def test_internal_error_exits_1_one_line_without_traceback(with_probe):
    result = run("probe", "--fail", "internal")
    assert result.exit_code == 1
    lines = result.stderr.splitlines()
    assert len(lines) == 1
    assert "RuntimeError" in lines[0] and "unexpected second line" in lines[0]
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("how", ["flag", "env"])
def test_debug_shows_traceback(with_probe, how):
    if how == "flag":
        result = run("--debug", "probe", "--fail", "internal")
    else:
        result = run("probe", "--fail", "internal", env={"GEOTRACK_DEBUG": "1"})
    assert result.exit_code == 1
    assert "Traceback" in result.stderr and "RuntimeError" in result.stderr


def test_closed_stdout_is_not_an_internal_error():
    code = (
        "import click\n"
        "from geotrack_cli.main import cli\n"
        "@cli.command()\n"
        "def spam():\n"
        "    for _ in range(200_000):\n"
        "        click.echo('x' * 100)\n"
        "cli(['spam'], prog_name='geotrack')\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    proc.stdout.read(100)
    proc.stdout.close()  # like `geotrack ... | head`
    err = proc.stderr.read().decode()
    proc.wait(timeout=60)
    assert proc.returncode == 1
    assert "Traceback" not in err and "internal error" not in err


def test_usage_errors_exit_2_one_line():
    assert_one_line_error(run("--no-such-option"), 2, "--no-such-option")
    assert_one_line_error(run("info", "--no-such-option"), 2, "--no-such-option", "info")
    assert_one_line_error(run("no-such-command"), 2, "no-such-command")


def test_version_and_help():
    result = run("--version")
    assert result.exit_code == 0
    assert importlib.metadata.version("geotrack") in result.stdout
    result = run("--help")
    assert result.exit_code == 0 and "info" in result.stdout
    result = run("info", "--help")
    assert result.exit_code == 0
    for option in ("--buildings", "--dem", "--bbox", "--crs", "--json"):
        assert option in result.stdout


def test_broken_subcommand_module_does_not_break_help(monkeypatch):
    monkeypatch.setitem(main_module.SUBCOMMANDS, "broken", "geotrack_cli.no_such_module:broken")
    result = run("--help")
    assert result.exit_code == 0
    assert "broken" in result.stdout and "unavailable: ModuleNotFoundError" in result.stdout
    assert "info" in result.stdout
    result = run("broken")
    assert result.exit_code == 1
    assert len(result.stderr.splitlines()) == 1 and "ModuleNotFoundError" in result.stderr


# --- geotrack info on the demo city ------------------------------------------------------


def tag_counts(features: list[dict]) -> dict[str, int]:
    """Expected height sources from the raw tags (every demo height is usable)."""
    has_height = sum("height" in f["properties"] for f in features)
    levels = sum(
        "height" not in f["properties"] and "building:levels" in f["properties"] for f in features
    )
    return {"height": has_height, "levels": levels, "default": len(features) - has_height - levels}


def lonlat_extent(features: list[dict]) -> tuple[float, float, float, float]:
    coords = np.concatenate(
        [np.asarray(ring) for f in features for ring in f["geometry"]["coordinates"]]
    )
    return coords[:, 0].min(), coords[:, 1].min(), coords[:, 0].max(), coords[:, 1].max()


def encloses(extent: dict, box: tuple[float, float, float, float], tol: float = 1e-7) -> bool:
    w, s, e, n = box
    return (
        extent["west"] <= w + tol
        and extent["south"] <= s + tol
        and extent["east"] >= e - tol
        and extent["north"] >= n - tol
    )


@pytest.fixture(scope="module")
def demo_summary() -> dict:
    return info_json("--buildings", DEMO_CITY, "--dem", DEMO_DEM)


def test_info_demo_counts_and_height_sources(demo_summary):
    features = json.loads(DEMO_CITY.read_text())["features"]
    report = demo_summary["report"]
    assert report["read"] == len(features)
    assert report["kept"] == len(features)  # all valid single polygons
    assert demo_summary["n_buildings"] == len(features)
    assert report["skipped"] == {}
    assert report["height_sources"] == tag_counts(features)


def test_info_demo_crs_and_extent(demo_summary):
    features = json.loads(DEMO_CITY.read_text())["features"]
    w, s, e, n = lonlat_extent(features)
    assert demo_summary["crs"] == utm_epsg((w + e) / 2, (s + n) / 2) == "EPSG:32611"
    assert encloses(demo_summary["buildings_extent_lonlat"], (w, s, e, n))
    assert encloses(demo_summary["extent_lonlat"], (w, s, e, n))
    # The World extent also covers the DEM (same CRS as the World here).
    with rasterio.open(DEMO_DEM) as src:
        assert src.crs.to_string() == demo_summary["crs"]
        dem_w, dem_s, dem_e, dem_n = src.bounds
    b = demo_summary["bounds_m"]
    # The DEM grid is sampled at cell centres: the World spans at least those.
    half = 2.5
    assert b["xmin"] <= dem_w + half and b["xmax"] >= dem_e - half
    assert b["ymin"] <= dem_s + half and b["ymax"] >= dem_n - half
    # Euler: a footprint of V ring vertices and H holes triangulates into V + 2H - 2
    # triangles per cap, and has 2 V wall triangles; the DEM grid two per cell.
    rings = [f["geometry"]["coordinates"] for f in features]
    caps = sum(sum(len(r) - 1 for r in rr) + 2 * (len(rr) - 1) - 2 for rr in rings)
    walls = sum(2 * (len(r) - 1) for rr in rings for r in rr)
    with rasterio.open(DEMO_DEM) as src:
        cells = (src.width - 1) * (src.height - 1)
    assert demo_summary["n_triangles"] == 2 * caps + walls + 2 * cells
    # the load (reading files, then building the scene) includes the scene build
    assert 0 < demo_summary["build_time_s"] <= demo_summary["load_time_s"]


def test_info_demo_human_output_mentions_counts():
    n = len(json.loads(DEMO_CITY.read_text())["features"])
    result = run("info", "--buildings", DEMO_CITY, "--dem", DEMO_DEM)
    assert result.exit_code == 0, result.stderr
    out = result.stdout
    assert f"read {n} features, kept {n} building polygons" in out
    assert "EPSG:32611" in out and "triangles:" in out and "lon -119.0" in out


# --- geotrack info on generated fixtures -------------------------------------------------

# Boxes (local metres, UTM 18N) with tags chosen so every height source occurs.
BOXES = np.array(
    [
        [0.0, 0.0, 10.0, 10.0],
        [20.0, 0.0, 30.0, 10.0],
        [40.0, 0.0, 50.0, 10.0],
        [0.0, 40.0, 10.0, 50.0],
        [20.0, 40.0, 30.0, 50.0],
        [200.0, 200.0, 220.0, 230.0],
    ]
)
HEIGHTS = ["12", "40 ft", "12;15", "9 m", None, None, None, None]
LEVELS = [None, None, None, None, "4", None, None, None]
# A point (skipped) and a self-intersecting bow tie (repaired into two triangles).
EXTRA = [
    shapely.Point(NYC_ORIGIN[0] + 100.0, NYC_ORIGIN[1] + 100.0),
    shapely.Polygon(
        np.array([(0, 0), (10, 10), (10, 0), (0, 10)], dtype=float)
        + np.array([NYC_ORIGIN[0] + 100.0, NYC_ORIGIN[1]])
    ),
]


def write_fixture(tmp_path: Path, name: str = "city.geojson", out_crs: str = "EPSG:4326") -> Path:
    return write_box_city(
        tmp_path,
        BOXES,
        name=name,
        crs=NYC_CRS,
        origin=NYC_ORIGIN,
        out_crs=out_crs,
        properties={"height": HEIGHTS, "building:levels": LEVELS},
        geometries=EXTRA,
    )


def test_info_fixture_counts_skips_and_repairs(tmp_path):
    summary = info_json("--buildings", write_fixture(tmp_path))
    report = summary["report"]
    n_boxes = len(BOXES)
    assert report["read"] == n_boxes + len(EXTRA)
    assert report["kept"] == n_boxes + 2  # the bow tie becomes two triangles
    assert sum(report["skipped"].values()) == 1
    assert any("Point" in reason for reason in report["skipped"])
    assert any("invalid" in reason for reason in report["repaired"])
    # The two bow-tie halves have no height tags: default height.
    assert report["height_sources"] == {"height": 4, "levels": 1, "default": 1 + 2}
    assert summary["crs"] == NYC_CRS
    # Closed prisms: a box is 6 faces x 2 triangles; a triangle prism is 2 + 3 x 2 = 8.
    assert summary["n_triangles"] == 12 * n_boxes + 2 * 8


def test_info_fixture_extent_matches_the_boxes(tmp_path):
    summary = info_json("--buildings", write_fixture(tmp_path))
    b = summary["bounds_m"]
    xs = np.r_[BOXES[:, [0, 2]].ravel(), 100.0, 110.0] + NYC_ORIGIN[0]
    ys = np.r_[BOXES[:, [1, 3]].ravel(), 0.0, 10.0] + NYC_ORIGIN[1]
    for got, want in zip(
        (b["xmin"], b["ymin"], b["xmax"], b["ymax"]),
        (xs.min(), ys.min(), xs.max(), ys.max()),
        strict=True,
    ):
        assert got == pytest.approx(want, abs=0.05)  # the file was written in lon/lat
    lon, lat = Transformer.from_crs(NYC_CRS, "EPSG:4326", always_xy=True).transform(xs, ys)
    assert encloses(summary["extent_lonlat"], (lon.min(), lat.min(), lon.max(), lat.max()), 1e-6)
    assert summary["extent_lonlat"]["west"] < -73.0  # western hemisphere


def test_info_bbox_with_western_longitudes_selects_boxes(tmp_path):
    path = write_fixture(tmp_path)
    to_lonlat = Transformer.from_crs(NYC_CRS, "EPSG:4326", always_xy=True)
    # Local window x in [-5, 35], y in [-5, 15] holds exactly the first two boxes.
    lon, lat = to_lonlat.transform(
        np.array([-5.0, 35.0]) + NYC_ORIGIN[0], np.array([-5.0, 15.0]) + NYC_ORIGIN[1]
    )
    bbox = f"{lon[0]:.7f},{lat[0]:.7f},{lon[1]:.7f},{lat[1]:.7f}"
    assert bbox.startswith("-7")
    summary = info_json("--buildings", path, "--bbox", bbox)
    assert summary["report"]["kept"] == 2
    assert summary["report"]["height_sources"] == {"height": 2}


def test_info_bbox_in_projected_crs(tmp_path):
    # Local x in [15, 60], y in [-5, 55] holds boxes 2, 3 and 5 (1-based), and no bow tie.
    x0, y0 = NYC_ORIGIN[0] + 15.0, NYC_ORIGIN[1] - 5.0
    bbox = f"{x0},{y0},{x0 + 45.0},{y0 + 60.0}"
    path = write_fixture(tmp_path)
    summary = info_json("--buildings", path, "--bbox", bbox, "--bbox-crs", NYC_CRS)
    assert summary["report"]["kept"] == 3
    assert summary["report"]["height_sources"] == {"height": 2, "levels": 1}


def test_info_explicit_crs(tmp_path):
    summary = info_json("--buildings", write_fixture(tmp_path), "--crs", "EPSG:32117")
    assert summary["crs"] == "EPSG:32117"  # NAD83 / New York Long Island (metres)
    assert summary["report"]["kept"] == len(BOXES) + 2


def test_info_dem_only(tmp_path):
    dem = write_dem(
        tmp_path,
        lambda x, y: 50.0 + 0.01 * x + 0.0 * y,
        (0.0, 0.0, 400.0, 300.0),
        res=20.0,
        crs=NYC_CRS,
        origin=NYC_ORIGIN,
    )
    summary = info_json("--dem", dem)
    assert summary["n_buildings"] == 0 and summary["heights_m"] is None
    assert summary["crs"] == NYC_CRS
    assert summary["n_triangles"] > 0
    result = run("info", "--dem", dem)
    assert result.exit_code == 0 and "kept 0 building polygons" in result.stdout


# --- bad input: exit 2, one line naming the file -----------------------------------------


def test_missing_file(tmp_path):
    missing = tmp_path / "nowhere.geojson"
    assert_one_line_error(run("info", "--buildings", missing), 2, "nowhere.geojson")
    assert_one_line_error(run("info", "--dem", tmp_path / "nowhere.tif"), 2, "nowhere.tif")


def test_not_a_vector_file(tmp_path):
    bad = tmp_path / "garbage.geojson"
    bad.write_text("this is not GeoJSON\n")
    assert_one_line_error(run("info", "--buildings", bad), 2, "garbage.geojson")


def test_not_a_raster(tmp_path):
    bad = tmp_path / "garbage.tif"
    bad.write_bytes(b"not a tiff at all")
    assert_one_line_error(run("info", "--dem", bad), 2, "garbage.tif")


def test_empty_layer(tmp_path):
    empty = tmp_path / "empty.geojson"
    empty.write_text('{"type": "FeatureCollection", "features": []}\n')
    assert_one_line_error(run("info", "--buildings", empty), 2, "empty.geojson")


def test_no_crs_unless_given(tmp_path):
    boxes = np.column_stack([BOXES, np.full(len(BOXES), 10.0)])
    shp = write_box_city(tmp_path, boxes, name="nocrs.shp", crs=NYC_CRS, origin=NYC_ORIGIN)
    shp.with_suffix(".prj").unlink()
    assert_one_line_error(run("info", "--buildings", shp), 2, "nocrs.shp", "CRS")
    summary = info_json("--buildings", shp, "--crs", NYC_CRS)
    assert summary["report"]["kept"] == len(BOXES)
    assert summary["bounds_m"]["xmin"] == pytest.approx(NYC_ORIGIN[0])


def test_no_input_and_bad_crs(tmp_path):
    assert_one_line_error(run("info"), 2, "--buildings")
    path = write_fixture(tmp_path)
    assert_one_line_error(run("info", "--buildings", path, "--crs", "EPSG:4326"), 2, "4326")
    assert_one_line_error(run("info", "--buildings", path, "--crs", "nonsense"), 2, "nonsense")


def test_dem_not_covering_buildings(tmp_path):
    dem = write_dem(
        tmp_path,
        lambda x, y: np.zeros(np.broadcast(x, y).shape),
        (5000.0, 5000.0, 5200.0, 5200.0),
        crs=NYC_CRS,
        origin=NYC_ORIGIN,
    )
    result = run("info", "--buildings", write_fixture(tmp_path), "--dem", dem)
    assert_one_line_error(result, 2, "dem.tif")


# --- the same checks on the real shared data (skipped when ../shared/data is absent) -----


def check_vector_info(path: Path) -> dict:
    """``geotrack info`` on a vector file agrees with the file's own counts and position."""
    summary = info_json("--buildings", path)
    report = summary["report"]
    n_features = pyogrio.read_info(path)["features"]
    assert report["read"] == n_features
    assert report["kept"] >= n_features - sum(report["skipped"].values())
    assert summary["n_buildings"] == report["kept"] > 0
    assert sum(report["height_sources"].values()) == report["kept"]
    bounds = pyogrio.read_bounds(path)[1]  # (4, N): xmin, ymin, xmax, ymax per feature (lon/lat)
    box = (bounds[0].min(), bounds[1].min(), bounds[2].max(), bounds[3].max())
    assert summary["crs"] == utm_epsg((box[0] + box[2]) / 2, (box[1] + box[3]) / 2)
    assert encloses(summary["buildings_extent_lonlat"], box, 1e-6)
    return summary


def test_vector_info_on_generated_fixture(tmp_path):
    check_vector_info(write_fixture(tmp_path))


@pytest.mark.shared_data
@pytest.mark.parametrize("name", ["nyc_union_square.geojson", "berlin_prenzlauer_berg.geojson"])
def test_vector_info_on_shared_data(name):
    check_vector_info(shared_file(name))


@pytest.mark.shared_data
def test_info_on_shared_osm_pbf():
    summary = info_json("--buildings", shared_file("finland_small_town.osm.pbf"))
    assert summary["crs"] == utm_epsg(26.95, 60.53) == "EPSG:32635"
    assert summary["report"]["kept"] >= 2000
    e = summary["buildings_extent_lonlat"]
    assert e["west"] < 26.95 < e["east"] and e["south"] < 60.53 < e["north"]


@pytest.mark.shared_data
def test_info_on_shared_dem():
    dem = shared_file("capetown_woodstock_dem_utm34s.tif")
    summary = info_json("--dem", dem)
    assert summary["crs"] == utm_epsg(18.45, -33.93) == "EPSG:32734"
    with rasterio.open(dem) as src:
        lon, lat = Transformer.from_crs(src.crs, "EPSG:4326", always_xy=True).transform(
            (src.bounds.left + src.bounds.right) / 2, (src.bounds.bottom + src.bounds.top) / 2
        )
    e = summary["extent_lonlat"]
    assert e["west"] < lon < e["east"] and e["south"] < lat < e["north"]


# --- the other shared option helpers -----------------------------------------------------


def test_progress_is_off_when_stderr_is_not_a_terminal(capsys):
    bar = progress(range(3), desc="steps")
    assert bar.disable
    assert list(bar) == [0, 1, 2]
    assert capsys.readouterr().err == ""


def test_to_json_converts_numpy_and_rejects_nan():
    obj = {"a": np.float32(1.5), "b": np.arange(3), "c": Path("x/y"), "d": np.int64(7)}
    assert json.loads(to_json(obj)) == {"a": 1.5, "b": [0, 1, 2], "c": "x/y", "d": 7}
    with pytest.raises(ValueError):
        to_json({"bad": float("nan")})
