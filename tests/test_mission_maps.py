"""Maps beyond one orbit: a fleet on several orbits, and a flown mission (tracks.geojson).

References are brute-force replays: for every step and grid cell, one
``World.blocked`` segment per UAV, a cell counting as seen at a step when any
UAV's segment is clear.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
from click.testing import CliRunner
from conftest import DEFAULT_ORIGIN, known_by_shapely, waypoints_map, write_box_city, write_coverage
from geotrack_cli.main import cli

from geotrack.errors import InputError
from geotrack.maps.orbits import MapOrbit
from geotrack.maps.raster import raster_grid
from geotrack.maps.steps import fleet_waypoints, read_uav_tracks
from geotrack.orbit import Orbit
from geotrack.world import World

E0, N0 = DEFAULT_ORIGIN
BOXES = [[-40, 10, -15, 60, 28.0], [15, -50, 45, -12, 45.0], [20, 15, 35, 50, 30.0]]


def brute_force(world: World, waypoints: np.ndarray, area, res: float, h: float = 1.5):
    """Fraction of the steps at which some UAV sees each cell (clear, and inside the
    coverage by shapely); NaN in footprints."""
    x, y, _ = raster_grid(area, res)
    gx, gy = np.meshgrid(x, y)
    inside = world.inside_building(gx, gy)
    seen = np.zeros(gx.shape)
    for step in waypoints:  # (n_uavs, 3)
        any_uav = np.zeros(gx.shape, bool)
        for uav in step:
            targets = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, h)])
            ends = np.broadcast_to(uav, targets.shape)
            clear = ~world.blocked(targets, ends) & known_by_shapely(world.coverage, targets, ends)
            any_uav |= clear.reshape(gx.shape)
        seen += any_uav
    return np.where(inside, np.nan, seen / len(waypoints)).astype(np.float32)


@pytest.fixture(scope="module")
def city(tmp_path_factory) -> Path:
    return write_box_city(tmp_path_factory.mktemp("fleet"), BOXES)


@pytest.fixture(scope="module")
def known(city: Path) -> Path:
    """The city's surroundings are empty: a coverage far beyond it."""
    return write_coverage(city.parent)


def test_fleet_of_two_orbits_is_seen_by_any_uav(city: Path, known: Path) -> None:
    world = World.from_files(city, coverage=known)
    second = Orbit((E0 + 30, N0 + 10), 50.0, 80.0, (0.0, np.pi))
    orbits = [
        MapOrbit(Orbit((E0 - 20, N0), 70.0, 60.0, (0.0,)), np.array([E0, N0]), n_theta=8),
        MapOrbit(second, np.array([E0, N0]), n_theta=8),
    ]
    wp = fleet_waypoints(orbits)
    assert wp.shape == (8, 3, 3)
    np.testing.assert_array_equal(wp[:, 1:], second.waypoints(8))
    area = (E0 - 60.5, N0 - 60.5, E0 + 60.5, N0 + 60.5)
    values, _ = waypoints_map(world, wp, area=area, resolution_m=3.0)
    expected = brute_force(world, wp, area, 3.0)
    np.testing.assert_array_equal(values, expected)
    single, _ = waypoints_map(world, wp[:, :1], area=area, resolution_m=3.0)
    assert (values[np.isfinite(values)] >= single[np.isfinite(single)]).all()
    assert (values > single).any()  # the second orbit sees what the first misses
    with pytest.raises(InputError, match="different numbers of waypoints"):
        fleet_waypoints([orbits[0], MapOrbit(second, np.array([E0, N0]), n_theta=12)])


def _tracks_file(tmp_path: Path, world: World, positions: np.ndarray, times) -> Path:
    """A tracks.geojson as 'geotrack simulate' writes it (lon/lat, z AMSL, times_s)."""
    feats = []
    for i in range(positions.shape[1]):
        lon, lat = world.to_lonlat(positions[:, i, 0], positions[:, i, 1])
        coords = np.column_stack([lon, lat, positions[:, i, 2]]).tolist()
        feats.append({"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
                      "properties": {"strategy": "global", "vehicle": f"uav{i}",
                                     "times_s": list(times)}})  # fmt: skip
    target = {"type": "LineString", "coordinates": [[0, 0, 0]] * len(times)}
    feats.append({"type": "Feature", "geometry": target, "properties": {
        "strategy": "global", "vehicle": "target", "times_s": list(times)}})  # fmt: skip
    path = tmp_path / "tracks.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


def test_mission_tracks_read_back_in_the_world_crs(tmp_path: Path, city: Path) -> None:
    world = World.from_files(city)
    rng = np.random.default_rng(4)
    pos = np.column_stack([E0 + rng.uniform(-80, 80, 10), N0 + rng.uniform(-80, 80, 10),
                           rng.uniform(60, 90, 10)]).reshape(5, 2, 3)  # fmt: skip
    path = _tracks_file(tmp_path, world, pos, [0.0, 1.0, 2.0, 3.0, 4.0])
    times, got = read_uav_tracks(path, world, "global")
    np.testing.assert_array_equal(times, [0, 1, 2, 3, 4])
    np.testing.assert_allclose(got, pos, atol=1e-6)
    with pytest.raises(InputError, match="no UAV track of strategy 'paper' \\(has: global\\)"):
        read_uav_tracks(path, world, "paper")
    with pytest.raises(InputError, match="tracks file not found"):
        read_uav_tracks(tmp_path / "none.geojson", world, "global")
    (tmp_path / "bad.geojson").write_text("{}")
    with pytest.raises(InputError, match="not a tracks.geojson"):
        read_uav_tracks(tmp_path / "bad.geojson", world, "global")


def test_cli_cumulative_map_of_a_simulated_mission(tmp_path: Path, city: Path, known: Path) -> None:
    """'geotrack simulate' then 'geotrack visibility --tracks': the map is the brute-force
    replay of the flown UAV positions, step by step."""
    lon, lat = World.from_files(city).to_lonlat(E0, N0)
    sim = CliRunner().invoke(cli, [
        "simulate", "--buildings", str(city), "--coverage", str(known), "--n-ground", "100",
        "--n-theta", "12",
        "--seed", "1", "--duration", "8", "--uavs", "2", "--altitude", "70",
        "--strategies", "centred", "--target", f"{lon},{lat}", "--out", str(tmp_path / "sim"),
    ])  # fmt: skip
    assert sim.exit_code == 0, sim.output
    out = tmp_path / "mission.tif"
    tracks = str(tmp_path / "sim/tracks.geojson")
    args = ["visibility", "--buildings", str(city), "--tracks", tracks, "--strategy", "centred",
            "--around", "40", "--resolution", "4", "--out", str(out), "--json",
            "--coverage", str(known)]  # fmt: skip
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    world = World.from_files(city, coverage=known)
    _, pos = read_uav_tracks(tmp_path / "sim/tracks.geojson", world, "centred")
    with rasterio.open(out) as ds:
        values = ds.read(1)
        left, bottom, right, top = ds.bounds
        assert ds.tags()["strategy"] == "centred" and int(ds.tags()["steps"]) == len(pos)
    expected = brute_force(world, pos, (left, bottom, right, top), 4.0)
    np.testing.assert_array_equal(values, expected)
    finite = values[np.isfinite(values)]
    assert 0 < finite.mean() < 1 and json.loads(res.output)["method"] == "shadows"
    bad = CliRunner().invoke(cli, args[:5] + ["--out", str(out)])
    assert bad.exit_code == 2 and "--tracks needs --strategy" in bad.output


def test_cli_two_plans_make_a_fleet_map(tmp_path: Path, city: Path, known: Path) -> None:
    world = World.from_files(city, coverage=known)
    plans = []
    for k, (dx, radius) in enumerate(((-20.0, 70.0), (30.0, 50.0))):
        lon, lat = world.to_lonlat(E0 + dx, N0)
        res = CliRunner().invoke(cli, [
            "plan", "--buildings", str(city), "--coverage", str(known), "--target",
            f"{lon},{lat}", "--radius",
            str(radius), "--altitude", "70", "--n-theta", "8", "--n-ground", "200",
            "--out", str(tmp_path / f"p{k}"),
        ])  # fmt: skip
        assert res.exit_code == 0, res.output
        plans.append(tmp_path / f"p{k}" / "plan.json")
    out = tmp_path / "fleet.tif"
    res = CliRunner().invoke(cli, ["visibility", "--buildings", str(city), "--coverage", str(known),
                                   "--plan", str(plans[0]),
                                   "--plan", str(plans[1]), "--around", "50", "--resolution", "5",
                                   "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    steps = []
    for p in plans:
        doc = json.loads(p.read_text())
        orbit = Orbit((doc["centre"]["x"], doc["centre"]["y"]), doc["radius_m"],
                      doc["altitude_m"], np.radians(doc["phases_deg"]))  # fmt: skip
        steps.append(orbit.waypoints(doc["n_theta"]))
    with rasterio.open(out) as ds:
        values = ds.read(1)
        assert int(ds.tags()["orbits"]) == 2
        area = tuple(ds.bounds)
    fleet = np.concatenate(steps, axis=1)  # waypoint k of every UAV of both orbits
    np.testing.assert_array_equal(values, brute_force(world, fleet, area, 5.0))


def test_an_orbit_map_refuses_an_altitude_beyond_the_planners_limit(city: Path) -> None:
    world = World.from_files(city)
    lonlat = tuple(float(v) for v in world.to_lonlat(*DEFAULT_ORIGIN))
    MapOrbit.from_centre(world, lonlat, 100.0, 20_000.0)  # the limit itself is an orbit
    with pytest.raises(InputError, match="altitude_m must be finite and >= -20000 and <= 20000"):
        MapOrbit.from_centre(world, lonlat, 100.0, 1e308)
