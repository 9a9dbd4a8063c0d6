"""Outputs of a plan: plan.json, orbits.geojson, QGroundControl missions, atomic writes.

The plans here are built by hand (known centre, radius, phases) on small box
cities written to ``tmp_path``, so every expected coordinate is computed
independently: in the World's UTM zone 33N, easting 500 000 m is the central
meridian (lon 15 E exactly), and lon/lat are obtained with pyproj directly.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import shapely
from conftest import DEFAULT_ORIGIN, write_box_city, write_dem
from pyproj import Transformer

from geotrack.config import PlanConfig
from geotrack.export import plan_outputs as export
from geotrack.planner.result import Plan
from geotrack.world import World

E0, N0 = DEFAULT_ORIGIN  # target position (m, EPSG:32633)
CENTRE_OFFSET = (30.0, -20.0)  # optimised centre relative to the target (m)
RADIUS = 150.0
ALTITUDE = 120.0
PHASES_DEG = (0.0, 100.0)
TO_LONLAT = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True)
# A 20 m x 10 m building inside the 100 m target region, and one far away.
BOXES = np.array([[40, -5, 60, 5, 20.0], [-300, -300, -280, -280, 10.0]])
DESIGN_KEYS = {
    "target": {"lon", "lat", "x", "y"},
    "crs": None,
    "method": None,
    "los": None,
    "n_uavs": None,
    "radius_m": None,
    "altitude_m": None,
    "n_theta": None,
    "seed": None,
    "r_tgt_m": None,
    "target_height_m": None,
    "centre": {"lon", "lat", "x", "y"},
    "phases_deg": None,
    "cost": {"initial", "optimised"},
    "visibility": {"initial", "optimised"},
    "profile": None,
    "clearance_m": None,
    "timing_s": {"load", "plan"},
}


def hand_plan(
    target_xy=(E0, N0),
    centre_xy=(E0 + CENTRE_OFFSET[0], N0 + CENTRE_OFFSET[1]),
    phases_deg=PHASES_DEG,
    samples_xyz=None,
    **config,
) -> Plan:
    """A plausible Plan with chosen geometry (m, EPSG:32633); profiles are made-up inputs."""
    cfg = PlanConfig(n_uavs=len(phases_deg), radius_m=RADIUS, altitude_m=ALTITUDE, **config)
    theta = 2.0 * np.pi * np.arange(cfg.n_theta) / cfg.n_theta
    if samples_xyz is None:
        x = np.linspace(-90.0, -10.0, 40)
        samples_xyz = np.column_stack(
            [target_xy[0] + x, np.full(40, target_xy[1]), np.full(40, 1.5)]
        )
    n = len(samples_xyz)
    return Plan(
        config=cfg,
        crs="EPSG:32633",
        target_xy=np.asarray(target_xy, float),
        target_lonlat=np.array(TO_LONLAT.transform(*target_xy)),
        centre_xy=np.asarray(centre_xy, float),
        centre_lonlat=np.array(TO_LONLAT.transform(*centre_xy)),
        radius_m=RADIUS,
        altitude_m=ALTITUDE,
        phases_rad=np.radians(phases_deg),
        theta=theta,
        samples_xyz=np.asarray(samples_xyz, float),
        sample_weights=np.full(n, 1.0 / n),
        profile_initial=0.4 + 0.1 * np.sin(theta),
        profile_optimised=0.2 + 0.1 * np.cos(theta),
        cost_eq11_initial=0.4 * 2 * np.pi * RADIUS,
        cost_eq11_optimised=0.2 * 2 * np.pi * RADIUS,
        cost_eq23_initial=0.3 * 2 * np.pi * RADIUS,
        cost_eq23_optimised=0.1 * 2 * np.pi * RADIUS,
        visibility_initial=0.6,
        visibility_optimised=0.8,
        clearance_m=95.0,
        timing_s={"load": 0.25, "plan": 0.05},
    )


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> World:
    return World.from_files(write_box_city(tmp_path_factory.mktemp("city"), BOXES))


@pytest.fixture(scope="module")
def outputs(tmp_path_factory: pytest.TempPathFactory, world: World) -> dict[str, Path]:
    """The outputs of :func:`hand_plan`, written once; tests only read them."""
    return export.write_outputs(hand_plan(), world, tmp_path_factory.mktemp("plan") / "out")


def _utm(gdf: gpd.GeoDataFrame, kind: str) -> gpd.GeoDataFrame:
    return gdf[gdf["kind"] == kind].to_crs("EPSG:32633")


def test_write_outputs_writes_the_four_outputs_and_kml(outputs: dict[str, Path]) -> None:
    out = outputs["plan_json"].parent
    names = ["plan.json", "orbits.geojson", "mission-uav0.plan", "mission-uav1.plan", "plan.png"]
    names += ["plan.kml", "mission-uav0.waypoints", "mission-uav1.waypoints"]
    assert sorted(p.name for p in out.iterdir()) == sorted([*names, "manifest.json"])
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(f["name"] for f in manifest["files"]) == sorted(names)
    for f in manifest["files"]:  # sizes and digests of the files as written
        data = (out / f["name"]).read_bytes()
        assert f["size"] == len(data) and f["sha256"] == hashlib.sha256(data).hexdigest()
    assert manifest["geotrack_version"] and manifest["argv"] and manifest["created_utc"]
    assert {k: p.name for k, p in outputs.items()} == {
        "plan_json": "plan.json",
        "orbits_geojson": "orbits.geojson",
        "mission-uav0": "mission-uav0.plan",
        "mission-uav1": "mission-uav1.plan",
        "waypoints-uav0": "mission-uav0.waypoints",
        "waypoints-uav1": "mission-uav1.waypoints",
        "plot": "plan.png",
        "kml": "plan.kml",
    }
    doc = json.loads(outputs["plan_json"].read_text())
    assert doc["files"]["kml"] == "plan.kml"


KML = "{http://www.opengis.net/kml/2.2}"


def _kml_orbit(path: Path) -> tuple[str, np.ndarray]:
    """altitudeMode and (lon, lat, z) vertices of the orbit LineString of a plan.kml."""
    line = ET.parse(path).getroot().find(f".//{KML}LineString")
    xyz = [c.split(",") for c in line.findtext(f"{KML}coordinates").split()]
    return line.findtext(f"{KML}altitudeMode"), np.array(xyz, float)


def test_plan_kml_orbit_region_and_altitude_mode_without_dem(outputs: dict[str, Path]) -> None:
    mode, lonlatz = _kml_orbit(outputs["kml"])
    assert mode == "relativeToGround"  # no DEM: the altitude is above the flat ground
    e, n = TO_LONLAT.transform(*lonlatz[:, :2].T, direction="INVERSE")
    r = np.hypot(e - (E0 + CENTRE_OFFSET[0]), n - (N0 + CENTRE_OFFSET[1]))
    np.testing.assert_allclose(r, RADIUS, atol=1e-2)
    np.testing.assert_allclose(lonlatz[:, 2], ALTITUDE)
    # the target region keeps the 20 m x 10 m building inside the disc as a hole
    inner = ET.parse(outputs["kml"]).getroot().findall(f".//{KML}innerBoundaryIs")
    assert len(inner) == 1
    ring = np.array(
        [c.split(",")[:2] for c in inner[0].findtext(f".//{KML}coordinates").split()], float
    )
    hole = shapely.Polygon(np.column_stack(TO_LONLAT.transform(*ring.T, direction="INVERSE")))
    assert hole.area == pytest.approx(200.0, rel=1e-3)


def test_plan_kml_is_absolute_with_a_dem(tmp_path: Path) -> None:
    city = write_box_city(tmp_path, BOXES)
    dem = write_dem(tmp_path, lambda x, y: 300.0 + 0.1 * x, (-500, -500, 500, 500))
    paths = export.write_outputs(hand_plan(), World.from_files(city, dem), tmp_path / "out")
    mode, lonlatz = _kml_orbit(paths["kml"])
    assert mode == "absolute"  # the plan's altitude is AMSL
    np.testing.assert_allclose(lonlatz[:, 2], ALTITUDE)


def test_orbits_geojson_kinds_crs_and_lonlat_order(outputs: dict[str, Path]) -> None:
    gdf = gpd.read_file(outputs["orbits_geojson"])
    assert gdf.crs.to_epsg() == 4326
    assert Counter(gdf["kind"]) == {
        "orbit": 2,
        "start": 2,
        "centre": 1,
        "target": 1,
        "target_region": 1,
        "initial_orbit": 1,
    }
    raw = json.loads(outputs["orbits_geojson"].read_text())
    assert "crs" not in raw  # RFC 7946: WGS 84 implied
    (target,) = [f for f in raw["features"] if f["properties"]["kind"] == "target"]
    lon, lat = target["geometry"]["coordinates"]
    assert lon == pytest.approx(15.0, abs=1e-9)  # easting 500 km = zone 33's central meridian
    assert 40.0 < lat < 41.0  # northing 4 500 km, lon first


def test_orbit_vertices_are_radius_from_the_centre(outputs: dict[str, Path]) -> None:
    gdf = gpd.read_file(outputs["orbits_geojson"])
    cx, cy = E0 + CENTRE_OFFSET[0], N0 + CENTRE_OFFSET[1]
    orbits = _utm(gdf, "orbit").sort_values("uav")
    starts = _utm(gdf, "start").sort_values("uav")
    for (_, orbit), (_, start), phase in zip(
        orbits.iterrows(), starts.iterrows(), PHASES_DEG, strict=True
    ):
        xyz = shapely.get_coordinates(orbit.geometry, include_z=True)
        assert np.abs(np.hypot(xyz[:, 0] - cx, xyz[:, 1] - cy) - RADIUS).max() < 0.01
        np.testing.assert_allclose(xyz[:, 2], ALTITUDE)
        np.testing.assert_allclose(xyz[0], xyz[-1])
        assert shapely.LinearRing(xyz[:, :2]).is_ccw  # counter-clockwise from east
        expected = [
            cx + RADIUS * np.cos(np.radians(phase)),
            cy + RADIUS * np.sin(np.radians(phase)),
        ]
        np.testing.assert_allclose([start.geometry.x, start.geometry.y], expected, atol=0.01)
        np.testing.assert_allclose(xyz[0, :2], expected, atol=0.01)
        assert (orbit["phase_deg"], orbit["radius_m"], orbit["altitude_m"]) == (
            pytest.approx(phase),
            RADIUS,
            ALTITUDE,
        )
    initial = shapely.get_coordinates(_utm(gdf, "initial_orbit").geometry.iloc[0])
    assert np.abs(np.hypot(initial[:, 0] - E0, initial[:, 1] - N0) - RADIUS).max() < 0.01
    centre = _utm(gdf, "centre").geometry.iloc[0]
    np.testing.assert_allclose([centre.x, centre.y], [cx, cy], atol=0.01)


def test_initial_orbit_keeps_the_configured_radius(tmp_path: Path, world: World) -> None:
    # the global method may change the radius (radius_range_m): the centred orbit
    # it is compared with is still the configured one, 150 m around the target
    plan = dataclasses.replace(hand_plan(radius_range_m=(100.0, 200.0)), radius_m=180.0)
    gdf = gpd.GeoDataFrame.from_features(export.orbits_geojson(plan, world), crs="EPSG:4326")
    initial = _utm(gdf, "initial_orbit")
    xy = shapely.get_coordinates(initial.geometry.iloc[0])
    np.testing.assert_allclose(np.hypot(xy[:, 0] - E0, xy[:, 1] - N0), RADIUS, atol=0.01)
    assert initial["radius_m"].iloc[0] == RADIUS
    xy = shapely.get_coordinates(_utm(gdf, "orbit").geometry.iloc[0])
    cx, cy = E0 + CENTRE_OFFSET[0], N0 + CENTRE_OFFSET[1]
    np.testing.assert_allclose(np.hypot(xy[:, 0] - cx, xy[:, 1] - cy), 180.0, atol=0.01)


def test_target_region_is_the_disc_minus_footprints(outputs: dict[str, Path]) -> None:
    gdf = gpd.read_file(outputs["orbits_geojson"])
    region = _utm(gdf, "target_region")
    assert bool(region["footprints_subtracted"].iloc[0])
    assert region["radius_m"].iloc[0] == 100.0  # 5 s x 20 m/s
    geom = region.geometry.iloc[0]
    n, r = 256, 100.0  # the disc is a 256-gon
    disc_area = 0.5 * n * r**2 * np.sin(2 * np.pi / n)
    assert geom.area == pytest.approx(disc_area - 20.0 * 10.0, abs=0.5)
    assert geom.contains(shapely.Point(E0, N0))
    assert not geom.contains(shapely.Point(E0 + 50.0, N0))  # inside the building


def test_plan_json_has_the_design_keys(outputs: dict[str, Path]) -> None:
    doc = json.loads(outputs["plan_json"].read_text())
    for key, sub in DESIGN_KEYS.items():
        assert key in doc, key
        if sub is not None:
            assert sub <= set(doc[key]), key
    assert doc["centre"]["x"] == E0 + CENTRE_OFFSET[0]
    assert doc["target"]["lon"] == pytest.approx(15.0, abs=1e-9)
    assert doc["phases_deg"] == pytest.approx(list(PHASES_DEG))
    assert len(doc["profile"]) == doc["n_theta"] == 72
    assert doc["r_tgt_m"] == 100.0
    assert [(v["uav"], v["phase_deg"], v["mission"]) for v in doc["vehicles"]] == [
        (0, 0.0, "mission-uav0.plan"),
        (1, pytest.approx(100.0), "mission-uav1.plan"),
    ]
    out = outputs["plan_json"].parent
    assert all((out / name).is_file() for name in doc["files"]["missions"])


def test_single_uav_writes_only_mission_plan(tmp_path: Path, world: World) -> None:
    paths = export.write_outputs(hand_plan(phases_deg=(0.0,)), world, tmp_path / "one")
    assert sorted(p.name for p in paths.values()) == [
        "mission-uav0.plan",
        "mission-uav0.waypoints",
        "orbits.geojson",
        "plan.json",
        "plan.kml",
        "plan.png",
    ]


def _boom_after_partial_write(*args, **kwargs) -> None:
    Path(args[-1]).write_text("partial")
    raise RuntimeError("disk full")


def _contents(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def test_failed_write_leaves_no_partial_or_temp_files(
    tmp_path: Path, world: World, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "out"
    export.write_outputs(hand_plan(phases_deg=(0.0,)), world, out)  # the previous run
    before = _contents(tmp_path)
    monkeypatch.setattr("geotrack.export.figures.save_plan_png", _boom_after_partial_write)
    with pytest.raises(RuntimeError, match="disk full"):
        export.write_outputs(hand_plan(), world, out)
    assert _contents(tmp_path) == before  # old set intact, no staging folder, no lock
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_failure_in_a_middle_writer_writes_nothing(
    tmp_path: Path, world: World, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = export.qgc_plan

    def fail_second(missions, vehicle=0):
        if vehicle == 1:
            raise RuntimeError("interrupted")
        return real(missions, vehicle)

    monkeypatch.setattr(export, "qgc_plan", fail_second)
    with pytest.raises(RuntimeError, match="interrupted"):
        export.write_outputs(hand_plan(), world, tmp_path / "out" / "nested")
    assert list(tmp_path.iterdir()) == []  # no new (empty) folder, no staging debris


def test_rewrite_replaces_outputs_without_leftovers(tmp_path: Path, world: World) -> None:
    out = tmp_path / "out"
    export.write_outputs(hand_plan(phases_deg=(0.0, 120.0)), world, out)
    assert (out / "mission-uav1.plan").is_file()
    export.write_outputs(hand_plan(phases_deg=(0.0,)), world, out)
    names = sorted(p.name for p in out.iterdir())
    assert "mission-uav1.plan" not in names  # the first run's second mission is gone
    assert "mission-uav1.waypoints" not in names
    assert names == [
        "manifest.json",
        "mission-uav0.plan",
        "mission-uav0.waypoints",
        "orbits.geojson",
        "plan.json",
        "plan.kml",
        "plan.png",
    ]
    doc = json.loads((out / "plan.json").read_text())
    assert doc["phases_deg"] == pytest.approx([0.0])
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(f["name"] for f in manifest["files"]) == names[1:]
    assert list(tmp_path.iterdir()) == [out]  # no staging folder or lock beside it
