"""``geotrack plan`` and ``geotrack demo`` end to end, on GIS fixtures written to tmp_path.

The fixture city is in New York's UTM zone (EPSG:32618), written as lon/lat
GeoJSON, so the target is typed with a western (negative) longitude; the DEM
is a plane, so the ground under the target is known exactly.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import shapely
from click.testing import CliRunner
from conftest import DEMO_CITY, DEMO_DEM, shared_file, write_box_city, write_dem
from geotrack_cli import demo as demo_module
from geotrack_cli.demo import DEMO_SENSOR
from geotrack_cli.main import cli
from pyproj import Transformer

import geotrack
from geotrack.closedloop import FixedWing, SimConfig, simulate
from geotrack.closedloop.setup import target_motion
from geotrack.config import PlanConfig
from geotrack.experiments.demo import DemoStory, track_paired
from geotrack.world import World

CRS = "EPSG:32618"
ORIGIN = (583_000.0, 4_507_000.0)  # (easting, northing) m: lon -74.02, lat 40.71
TO_LONLAT = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
# A street canyon of 40 m buildings west, north and south of the target, a tower far east.
BOXES = np.array(
    [
        [-60, -80, -20, 80, 40.0],
        [20, 40, 80, 70, 40.0],
        [20, -70, 80, -40, 40.0],
        [200, -10, 220, 10, 60.0],
    ]
)
GROUND = lambda x, y: 20.0 + 0.02 * x - 0.01 * y  # noqa: E731  DEM plane (m), local x, y
FAST = ["--n-ground", "300", "--n-theta", "36"]


def lonlat(x: float, y: float) -> str:
    """``LON,LAT`` text (full precision) of local metres (x, y)."""
    lon, lat = TO_LONLAT.transform(ORIGIN[0] + x, ORIGIN[1] + y)
    return f"{lon!r},{lat!r}"


@pytest.fixture
def city(tmp_path: Path) -> dict[str, Path]:
    buildings = write_box_city(tmp_path, BOXES, crs=CRS, origin=ORIGIN, out_crs="EPSG:4326")
    dem = write_dem(tmp_path, GROUND, (-500, -500, 500, 500), res=10.0, crs=CRS, origin=ORIGIN)
    return {"buildings": buildings, "dem": dem, "dir": tmp_path}


def run(*args: str) -> object:
    return CliRunner().invoke(cli, [str(a) for a in args])


def plan_args(city: dict[str, Path], out: Path, *extra: str, target: str | None = None) -> list:
    return [
        "plan",
        "--buildings",
        city["buildings"],
        "--dem",
        city["dem"],
        "--target",
        target or lonlat(0.0, 0.0),
        "--uavs",
        "2",
        "--radius",
        "120",
        "--altitude",
        "100",
        "--seed",
        "3",
        *FAST,
        "--out",
        out,
        *extra,
    ]


def test_plan_end_to_end_writes_readable_outputs(city: dict[str, Path]) -> None:
    out = city["dir"] / "out"
    result = run(*plan_args(city, out))
    assert result.exit_code == 0, result.output
    assert "wrote" in result.stdout and "phases 0°" in result.stdout
    assert str(out / "plan.kml") in result.stdout
    doc = json.loads((out / "plan.json").read_text())
    assert doc["target"]["x"] == pytest.approx(ORIGIN[0], abs=1e-3)  # "-74.0...,40.7..." as typed
    assert doc["target"]["lon"] < 0
    assert doc["crs"] == CRS  # local UTM zone of the data
    assert doc["n_uavs"] == 2 and len(doc["phases_deg"]) == 2
    assert doc["altitude_m"] == pytest.approx(GROUND(0.0, 0.0) + 100.0, abs=1e-3)  # AGL -> AMSL
    assert doc["timing_s"]["load"] > 0 and doc["timing_s"]["plan"] > 0
    assert doc["clearance_m"] >= 30.0

    orbits = gpd.read_file(out / "orbits.geojson")
    assert orbits.crs.to_epsg() == 4326
    assert set(orbits["kind"]) == {
        "orbit",
        "start",
        "centre",
        "target",
        "target_region",
        "initial_orbit",
    }
    ring = orbits[orbits["kind"] == "orbit"].to_crs(CRS).geometry
    xy = shapely.get_coordinates(ring.values)
    dist = np.hypot(xy[:, 0] - doc["centre"]["x"], xy[:, 1] - doc["centre"]["y"])
    assert np.abs(dist - 120.0).max() < 0.01

    for name in ("mission.plan", "mission-uav1.plan"):
        mission = json.loads((out / name).read_text())
        (loiter,) = [i for i in mission["mission"]["items"] if i["command"] == 17]
        lat, lon, alt = loiter["params"][4:7]
        assert (lon, lat) == (
            pytest.approx(doc["centre"]["lon"], abs=1e-9),
            pytest.approx(doc["centre"]["lat"], abs=1e-9),
        )
        assert loiter["params"][2] == -120.0 and alt == doc["altitude_m"]
        assert loiter["frame"] == 0  # with a DEM: AMSL
    assert (out / "plan.png").read_bytes()[:4] == b"\x89PNG"


def test_json_flag_prints_plan_json(city: dict[str, Path]) -> None:
    out = city["dir"] / "out"
    result = run(*plan_args(city, out, "--json"))
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout) == json.loads((out / "plan.json").read_text())


def _without_timing(path: Path) -> dict:
    doc = json.loads(path.read_text())
    doc.pop("timing_s")
    return doc


def test_same_seed_same_plan(city: dict[str, Path]) -> None:
    a, b = city["dir"] / "a", city["dir"] / "b"
    assert run(*plan_args(city, a, "--method", "global")).exit_code == 0
    assert run(*plan_args(city, b, "--method", "global")).exit_code == 0
    assert _without_timing(a / "plan.json") == _without_timing(b / "plan.json")
    assert (a / "orbits.geojson").read_text() == (b / "orbits.geojson").read_text()


def test_target_in_a_projected_crs_gives_the_same_plan(city: dict[str, Path]) -> None:
    a, b = city["dir"] / "a", city["dir"] / "b"
    assert run(*plan_args(city, a)).exit_code == 0
    xy = f"{ORIGIN[0]},{ORIGIN[1]}"
    result = run(*plan_args(city, b, "--target-crs", CRS, target=xy))
    assert result.exit_code == 0, result.output
    da, db = _without_timing(a / "plan.json"), _without_timing(b / "plan.json")
    assert db["target"]["x"] == pytest.approx(da["target"]["x"], abs=1e-6)
    assert db["centre"] == pytest.approx(da["centre"], abs=1e-5)
    assert db["phases_deg"] == da["phases_deg"]


def _one_line_error(result) -> str:
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("geotrack: error:")
    assert "Traceback" not in result.output
    return lines[0]


def test_target_outside_the_map(city: dict[str, Path]) -> None:
    line = _one_line_error(run(*plan_args(city, city["dir"] / "o", target=lonlat(5000, 0))))
    assert "outside the map" in line and "city.geojson" in line


def test_target_inside_a_building(city: dict[str, Path]) -> None:
    line = _one_line_error(run(*plan_args(city, city["dir"] / "o", target=lonlat(-40, 0))))
    assert "inside a building" in line and "city.geojson" in line


def test_unknown_crs(city: dict[str, Path]) -> None:
    line = _one_line_error(run(*plan_args(city, city["dir"] / "o", "--crs", "EPSG:999999")))
    assert "EPSG:999999" in line
    xy = f"{ORIGIN[0]},{ORIGIN[1]}"
    line = _one_line_error(
        run(*plan_args(city, city["dir"] / "o", "--target-crs", "NOT-A-CRS", target=xy))
    )
    assert "--target-crs" in line and "NOT-A-CRS" in line


def test_unreadable_buildings_file(city: dict[str, Path]) -> None:
    broken = city["dir"] / "broken.geojson"
    broken.write_text("this is not GeoJSON\n")
    args = plan_args(city, city["dir"] / "o")
    args[args.index(city["buildings"])] = broken
    assert "broken.geojson" in _one_line_error(run(*args))


def test_unparsable_target(city: dict[str, Path]) -> None:
    line = _one_line_error(run(*plan_args(city, city["dir"] / "o", target="north,south")))
    assert "--target" in line


def test_infeasible_altitude_says_what_would_clear(city: dict[str, Path]) -> None:
    # at 10 m above the ground no orbit clears the 40 m buildings; the message gives
    # the altitude needed, AMSL and above the target's ground (the DEM: 20 m there)
    out = city["dir"] / "o"
    line = _one_line_error(run(*plan_args(city, out, "--altitude", "10")))
    m = re.search(
        r"needs at least ([0-9.]+) m AMSL \(([0-9.]+) m above the target's ground\)", line
    )
    assert m is not None, line
    amsl, agl = float(m.group(1)), float(m.group(2))
    assert amsl - agl == pytest.approx(GROUND(0.0, 0.0), abs=0.11)
    assert amsl > 40.0 + 30.0 + GROUND(-60.0, 80.0) - 0.5  # roof + clearance, at least
    assert not out.exists()
    ok = run(*plan_args(city, out, "--altitude", f"{amsl + 0.1}", "--altitude-ref", "amsl"))
    assert ok.exit_code == 0, ok.output
    assert json.loads((out / "plan.json").read_text())["clearance_m"] >= 30.0


def test_bad_input_writes_nothing(city: dict[str, Path]) -> None:
    before = sorted(p.name for p in city["dir"].iterdir())
    out = city["dir"] / "o" / "nested"
    line = _one_line_error(run(*plan_args(city, out, target=lonlat(-40, 0))))
    assert "inside a building footprint" in line
    # no output folder (nor its parent), no staging folder, no lock file
    assert sorted(p.name for p in city["dir"].iterdir()) == before


@pytest.mark.skipif(not DEMO_CITY.is_file() or not DEMO_DEM.is_file(), reason="no demo data")
def test_demo_writes_the_outputs(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    result = run("demo", "--out", out, "--loop", "0", *FAST)
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "plan.json").read_text())
    assert doc["n_uavs"] == 2
    assert (doc["target"]["lon"], doc["target"]["lat"]) == pytest.approx((-119.05, 40.85))
    assert {p.name for p in out.iterdir()} == {
        "plan.json",
        "orbits.geojson",
        "mission.plan",
        "mission-uav1.plan",
        "mission-uav0.waypoints",
        "mission-uav1.waypoints",
        "plan.png",
        "plan.kml",
        "demo.json",
        "report.html",
        "manifest.json",
    }
    assert result.output.strip().splitlines()[-1].startswith(f"report   {out / 'report.html'}")


@pytest.mark.skipif(not DEMO_CITY.is_file() or not DEMO_DEM.is_file(), reason="no demo data")
def test_demo_tells_the_story(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    result = run("demo", "--out", out, "--loop", "20", "--loop-runs", "2", *FAST)
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "plan.json").read_text())
    seen = doc["visibility"]
    centred, planned, loop, page = result.stdout.strip().splitlines()[-4:]
    assert page.startswith(f"report   {out / 'report.html'} (") and (out / "report.html").is_file()
    assert centred.startswith("circling the target, 2 UAV(s) see ")
    assert f"see {seen['initial']:.0%} of where it can be 5 s later" in centred
    assert f"sees {seen['optimised']:.0%} (" in planned
    assert seen["optimised"] - seen["initial"] >= 0.15  # the downtown makes the point
    assert doc["config"]["max_range_m"] == 400.0  # the demo's sensor range
    assert loop.startswith("tracking the target on 20 s walks (each walk flown by both): horizon")
    # the same story from the library: the plan and the closed loop are seeded
    world = World.from_files(DEMO_CITY, DEMO_DEM)
    config = PlanConfig(n_uavs=2, sensor=DEMO_SENSOR, n_ground=300, n_theta=36)
    plan = geotrack.plan(world, world.to_local(-119.05, 40.85), config)
    tracking, tracks = track_paired(world, plan, 20.0, 2)
    assert sorted(tracks["run"].unique()) == [0, 1]
    assert DemoStory(plan, tracking).lines() == [centred, planned, loop]
    # the loop line's figures by hand: walk i (seed i) flown by each strategy alone,
    # then the mean and the Student t interval of the two paired differences
    fractions = {}
    for name in ("centred", "horizon"):
        fractions[name] = []
        for seed in (0, 1):
            cfg = config.replace(seed=seed)
            track = target_motion(world, plan.target_xy, 20.0, cfg, np.random.default_rng(seed))
            sim = SimConfig(duration_s=20.0, aircraft=FixedWing(cfg.airspeed_mps))
            run_ = simulate(world, track, cfg, sim, (name,)).runs[name]
            fractions[name].append(run_.metrics(sim.dt_s)["fraction_seen"])
    d = np.subtract(fractions["horizon"], fractions["centred"])
    half = 12.706205 * np.std(d, ddof=1) / np.sqrt(2)  # t(0.975, 1 degree of freedom)
    assert f"keeps it in view {np.mean(fractions['horizon']):.0%} of the time" in loop
    assert f"vs circling {np.mean(fractions['centred']):.0%} " in loop
    assert f"(paired difference {100 * d.mean():+.1f} points " in loop
    low, high = 100 * (d.mean() - half), 100 * (d.mean() + half)
    assert f"[{low:+.1f}, {high:+.1f}], 95 % CI, 2 runs)" in loop


def test_demo_without_data_says_where_it_should_be(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(demo_module, "DEMO_FILES", ("data/missing_city.geojson", "data/x.tif"))
    line = _one_line_error(run("demo", "--out", tmp_path / "d"))
    assert "missing_city.geojson" in line and "demo data not found" in line


def test_plan_on_real_new_york_buildings(tmp_path: Path) -> None:
    nyc = shared_file("nyc_union_square.geojson")
    out = tmp_path / "nyc"
    result = run(
        "plan",
        "--buildings",
        nyc,
        "--target",
        "-73.98997,40.73815",
        "--uavs",
        "2",
        "--altitude",
        "150",
        *FAST,
        "--out",
        out,
    )
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "plan.json").read_text())
    assert doc["crs"] == "EPSG:32618"
    assert doc["cost"]["optimised"] <= doc["cost"]["initial"]
    orbits = gpd.read_file(out / "orbits.geojson").to_crs(doc["crs"])
    xy = shapely.get_coordinates(orbits[orbits["kind"] == "orbit"].geometry.values)
    dist = np.hypot(xy[:, 0] - doc["centre"]["x"], xy[:, 1] - doc["centre"]["y"])
    assert np.abs(dist - doc["radius_m"]).max() < 0.01


def _write_lonlat(path: Path, geoms: list) -> Path:
    gdf = gpd.GeoDataFrame(geometry=geoms, crs=CRS).to_crs("EPSG:4326")
    gdf.to_file(path)
    return path


def test_no_fly_zone_is_avoided_and_becomes_a_geofence(city: dict[str, Path]) -> None:
    # A zone across the east side of the centred orbit (radius 120 m).
    zone = shapely.box(ORIGIN[0] + 100, ORIGIN[1] - 30, ORIGIN[0] + 140, ORIGIN[1] + 30)
    path = _write_lonlat(city["dir"] / "zones.geojson", [zone])
    out = city["dir"] / "nf"
    result = run(*plan_args(city, out, "--no-fly", path))
    assert result.exit_code == 0, result.output
    orbits = gpd.read_file(out / "orbits.geojson").to_crs(CRS)
    initial = orbits[orbits["kind"] == "initial_orbit"].geometry.iloc[0]
    assert initial.intersects(zone)  # the centred orbit would cross it
    assert not orbits[orbits["kind"] == "orbit"].geometry.iloc[0].intersects(zone)
    fence = json.loads((out / "mission.plan").read_text())["geoFence"]["polygons"]
    assert len(fence) == 1 and fence[0]["inclusion"] is False


def test_roads_select_the_road_target_model(city: dict[str, Path]) -> None:
    road = shapely.LineString([(ORIGIN[0] - 10, ORIGIN[1]), (ORIGIN[0] + 190, ORIGIN[1])])
    path = _write_lonlat(city["dir"] / "roads.geojson", [road])
    out = city["dir"] / "rd"
    result = run(*plan_args(city, out, "--roads", path, "--altitude-ref", "amsl"))
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "plan.json").read_text())
    assert doc["config"]["target_model"] == "roads"
    assert doc["altitude_m"] == 100.0  # --altitude-ref amsl: as given


def test_road_model_without_roads_is_an_input_error(city: dict[str, Path]) -> None:
    line = _one_line_error(run(*plan_args(city, city["dir"] / "o", "--target-model", "roads")))
    assert "roads" in line
