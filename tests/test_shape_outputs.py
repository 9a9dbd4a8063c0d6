"""A loiter shape's outputs: orbits.geojson, KML, plan.png, missions, visibility maps, the CLI.

The files are read back by other clients — geopandas for the GeoJSON, the
standard library's XML parser for the KML, pymavlink's ``MAVWPLoader`` for
the ``.waypoints`` missions, the QGroundControl plan schema of
``test_autopilot`` for the ``.plan`` files, pyproj's geodesic for PX4's
figure-eight orientation — and every point is checked against the shape by
distances to a dense polyline of it (shapely), not by the code that wrote it.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import rasterio
import shapely
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, box_world, waypoints_map
from pymavlink import mavwp
from pyproj import Geod, Transformer
from test_autopilot import check_qgc_plan
from test_cli_plan import _one_line_error, city, plan_args, run

import geotrack
from geotrack.config import PlanConfig
from geotrack.export import plan_outputs
from geotrack.export.missions import MissionConfig, plan_missions
from geotrack.export.waypoint_loops import CHORD_TOLERANCE_M

__all__ = ["city"]  # the CLI fixture, imported for these tests

E0, N0 = DEFAULT_ORIGIN
TO_UTM = Transformer.from_crs("EPSG:4326", DEFAULT_CRS, always_xy=True)
CONFIG = PlanConfig(n_ground=150, n_theta=36, n_uavs=2, altitude_m=160.0)
JUMP, WAYPOINT, TAKEOFF, SPEED = 177, 16, 22, 178


@pytest.fixture(scope="module")
def world():
    blocks = [(-60, -40, -30, 40, 50.0), (35, -30, 70, 30, 50.0), (-20, -90, 20, -60, 45.0)]
    return box_world(blocks)


@pytest.fixture(scope="module", params=["racetrack", "figure-eight"])
def shaped(request, world):
    return geotrack.plan(world, (E0, N0), CONFIG.replace(shape=request.param))


def dense(loop) -> shapely.LineString:
    xy = loop.along(np.linspace(0.0, loop.length_m, 20001))[0]
    return shapely.LineString(xy)


def off_shape(loop, xy: np.ndarray) -> float:
    """Farthest distance (m) of points (N, 2) from the shape."""
    return float(shapely.distance(dense(loop), shapely.points(xy)).max())


def test_orbits_geojson_draws_each_uavs_loop(shaped, world, tmp_path: Path) -> None:
    path = plan_outputs.write_orbits_geojson(shaped, world, tmp_path / "orbits.geojson")
    features = gpd.read_file(path)
    assert features.crs.to_epsg() == 4326
    loops = features[features["kind"] == "orbit"].to_crs(DEFAULT_CRS)
    assert len(loops) == 2 and set(loops["shape"]) == {shaped.shape.kind}
    assert loops["length_m"].iloc[0] == pytest.approx(shaped.shape.length_m)
    for k, line in enumerate(loops.geometry):
        xy = shapely.get_coordinates(line)
        assert off_shape(shaped.shape, xy) < 0.01
        np.testing.assert_allclose(xy[0], shaped.loop.uav_positions(0.0)[k, :2], atol=1e-3)
        assert shapely.get_coordinates(line, include_z=True)[:, 2] == pytest.approx(160.0)
    starts = features[features["kind"] == "start"].to_crs(DEFAULT_CRS)
    assert off_shape(shaped.shape, shapely.get_coordinates(starts.geometry)) < 0.01
    initial = features[features["kind"] == "initial_orbit"]
    assert initial["shape"].isna().all()  # the initial orbit is the centred circle


def test_kml_draws_the_loop_at_altitude(shaped, tmp_path: Path) -> None:
    from geotrack.export.kml import write_plan_kml

    root = ET.parse(write_plan_kml(shaped, tmp_path / "plan.kml")).getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    mark = next(
        p for p in root.iter(f"{{{ns['k']}}}Placemark") if p.find("k:name", ns).text == "orbit"
    )
    assert shaped.shape.kind in mark.find("k:description", ns).text
    text = mark.find("k:LineString/k:coordinates", ns).text.split()
    lon, lat, alt = np.array([[float(v) for v in c.split(",")] for c in text]).T
    x, y = TO_UTM.transform(lon, lat)
    assert off_shape(shaped.shape, np.column_stack([x, y])) < 0.05  # 1e-7 degree coordinates
    assert alt == pytest.approx(160.0)
    summary = root.find("k:Document/k:description", ns).text
    assert f"on a loop: {shaped.shape.kind}" in summary


def read_waypoints(path: Path) -> list:
    loader = mavwp.MAVWPLoader()
    return [loader.wp(i) for i in range(loader.load(str(path)))]


@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_missions_fly_a_closed_waypoint_loop_on_the_shape(shaped, world, tmp_path, firmware):
    missions = plan_missions(shaped, world, MissionConfig(firmware=firmware))
    paths = plan_outputs.write_outputs(shaped, world, tmp_path / "out", missions=missions)
    loop = shaped.shape
    for k in range(shaped.n_uavs):
        items = read_waypoints(paths[f"waypoints-uav{k}"])
        home, takeoff, speed, *legs, jump = items
        assert [w.seq for w in items] == list(range(len(items)))
        assert (takeoff.command, speed.command, jump.command) == (TAKEOFF, SPEED, JUMP)
        assert {w.command for w in legs} == {WAYPOINT} and len(legs) >= 8
        assert (jump.param1, jump.param2) == (3, -1 if firmware == "ardupilot" else 65535)
        assert legs[0].seq == 3  # the jump's target: the first waypoint of the loop
        x, y = TO_UTM.transform([w.y for w in legs], [w.x for w in legs])
        xy = np.column_stack([x, y])
        assert off_shape(loop, xy) < 1e-3  # every waypoint on the shape
        np.testing.assert_allclose(xy[0], shaped.loop.uav_positions(0.0)[k, :2], atol=1e-3)
        assert all(w.z == pytest.approx(shaped.altitude_m) for w in legs)
        # the closed polygon of legs and the shape stay within the stated distance both ways
        polygon = shapely.LineString(np.vstack([xy, xy[:1]]))
        shape_pts = shapely.get_coordinates(dense(loop))
        far = shapely.distance(polygon, shapely.points(shape_pts)).max()
        assert far <= CHORD_TOLERANCE_M + 1e-3
        chord = np.hypot(*np.diff(np.vstack([xy, xy[:1]]), axis=0).T)
        assert chord.max() <= loop.length_m / len(legs) + 1e-6  # a chord is at most its arc
        plan_file = json.loads(paths["mission" if k == 0 else f"mission-uav{k}"].read_text())
        check_qgc_plan(plan_file, firmware)
        qgc = plan_file["mission"]["items"]
        assert qgc[-1]["command"] == JUMP and qgc[-1]["params"][0] == qgc[2]["doJumpId"] == 3
    doc = json.loads(paths["plan_json"].read_text())
    assert doc["format_version"] == 2 and doc["shape"]["kind"] == loop.kind
    assert doc["mission"]["loop"]["chord_deviation_m"] <= CHORD_TOLERANCE_M
    assert (tmp_path / "out" / "plan.png").read_bytes()[:4] == b"\x89PNG"


def test_px4_figure_eight_command_describes_the_same_figure(world) -> None:
    p = geotrack.plan(world, (E0, N0), CONFIG.replace(shape="figure-eight"))
    missions = plan_missions(p, world, MissionConfig(firmware="px4"))
    doc = missions.vehicle_fields(1)["figure_eight_command"]
    major, minor, _, orientation, lat, lon, alt = doc["params"]
    assert (
        doc["command"] == 35 and major == -p.shape.half_length_m and minor == p.shape.lobe_radius_m
    )
    centre_lon, centre_lat = Transformer.from_crs(
        DEFAULT_CRS, "EPSG:4326", always_xy=True
    ).transform(*p.shape.centre_xy)
    assert (lon, lat) == (pytest.approx(centre_lon, abs=1e-9), pytest.approx(centre_lat, abs=1e-9))
    assert alt == pytest.approx(missions.uavs[1].altitude_m)
    # the lobe PX4 calls "north" (major axis' bearing) is the one flown counter-clockwise
    # (major < 0): the plan's positive lobe, whose centre lies along the orientation
    d = p.shape.half_length_m - p.shape.lobe_radius_m
    axis = np.array([math.cos(p.shape.orientation_rad), math.sin(p.shape.orientation_rad)])
    lobe = Transformer.from_crs(DEFAULT_CRS, "EPSG:4326", always_xy=True).transform(
        *(p.shape.centre_xy + d * axis)
    )
    azimuth, _, _ = Geod(ellps="WGS84").inv(centre_lon, centre_lat, *lobe)
    assert math.cos(orientation - math.radians(azimuth)) == pytest.approx(1.0, abs=1e-6)
    assert -math.pi <= orientation < math.pi
    curv = p.shape.along(p.shape.length_m * np.array([0.1]))[2]  # on the positive lobe
    assert curv[0] > 0  # counter-clockwise
    assert plan_missions(p, world).figure_eight is not None
    assert "figure_eight_command" not in plan_missions(
        p, world, MissionConfig(firmware="ardupilot")
    ).vehicle_fields(0)


# -- the command line ----------------------------------------------------------------------


def test_plan_shape_on_the_command_line_and_replan_it(city: dict[str, Path]) -> None:
    out = city["dir"] / "shaped"
    result = run(*plan_args(city, out, "--shape", "racetrack", "--turn-radius", "100"))
    assert result.exit_code == 0, result.output
    assert "racetrack" in result.stdout and "tightest turn" in result.stdout
    doc = json.loads((out / "plan.json").read_text())
    assert doc["shape"]["kind"] == "racetrack" and doc["config"]["shape"] == "racetrack"
    assert doc["shape"]["arc_radius_m"] >= 100.0
    again = city["dir"] / "again"
    result = run("replan", out / "plan.json", "--out", again)
    assert result.exit_code == 0, result.output
    redo = json.loads((again / "plan.json").read_text())
    assert redo["shape"] == doc["shape"] and redo["visibility"] == doc["visibility"]


def test_visibility_maps_a_shaped_plan(city: dict[str, Path]) -> None:
    out = city["dir"] / "eight"
    result = run(*plan_args(city, out, "--shape", "figure-eight", "--max-half-length", "240"))
    assert result.exit_code == 0, result.output
    tif = city["dir"] / "eight.tif"
    result = run("visibility", "--plan", out / "plan.json", "--around", "80", "--resolution", "20",
                 "--n-theta", "12", "--out", tif, "--json")  # fmt: skip
    assert result.exit_code == 0, result.output
    with rasterio.open(tif) as src:
        values, tags = src.read(1), src.tags()
        transform = src.transform
    assert tags["shape"] == "figure-eight"
    from geotrack.export.plan_json import loop_in_world, read_plan_json
    from geotrack.world import World

    world = World.from_files(city["buildings"], city["dem"])
    loop, _ = loop_in_world(read_plan_json(out / "plan.json"), world)
    x0, y0 = transform.c, transform.f
    area = (x0, y0 + transform.e * values.shape[0], x0 + transform.a * values.shape[1], y0)
    rays, _ = waypoints_map(world, loop.waypoints(12), area=area, resolution_m=20.0,
                               method="rays", target_height_m=1.5,
                               sensor=geotrack.Sensor())  # fmt: skip
    np.testing.assert_array_equal(np.isnan(values), np.isnan(rays))
    np.testing.assert_allclose(values[~np.isnan(values)], rays[~np.isnan(rays)])


def test_bad_shape_options_are_one_line_errors(city: dict[str, Path]) -> None:
    line = _one_line_error(run(*plan_args(city, city["dir"] / "x", "--shape", "square")))
    assert "--shape" in line and "square" in line
    line = _one_line_error(run(*plan_args(city, city["dir"] / "x", "--shape", "ellipse",
                                          "--turn-radius", "150")))  # fmt: skip
    assert "--turn-radius" in line and "120" in line  # the radius it cannot fly
    line = _one_line_error(run(*plan_args(city, city["dir"] / "x", "--turn-radius", "-1")))
    assert "--turn-radius" in line
