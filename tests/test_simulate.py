"""Closed loop: LOS bookkeeping, metrics, strategies on constructed maps, outputs and the CLI."""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pytest
import shapely
from click.testing import CliRunner
from conftest import (
    DEFAULT_CRS,
    DEFAULT_ORIGIN,
    box_polygons,
    known_by_shapely,
    shared_file,
    whole_map,
    write_box_city,
    write_dem,
)
from geotrack_cli.main import cli
from pyproj import Transformer

from geotrack.closedloop import (
    STRATEGIES,
    SimConfig,
    TargetTrack,
    free_walk,
    simulate,
    write_outputs,
)
from geotrack.closedloop.loop import initial_state
from geotrack.closedloop.metrics import loss_durations, reacquire_times
from geotrack.closedloop.observation import TargetEstimate, motion_samples
from geotrack.closedloop.outputs import tracks_geojson
from geotrack.closedloop.plots import save_animation
from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.io.roads import RoadNetwork
from geotrack.live.rehearsal import vehicles_on_orbit
from geotrack.sensor import Sensor
from geotrack.world import World
from geotrack.world.open_ground import open_ground_near

ORIGIN = np.array(DEFAULT_ORIGIN)
FAST = dict(n_ground=120, n_theta=24)  # small planner problems keep the loop tests quick
#: Box buildings (xmin, ymin, xmax, ymax, height) in local metres: a loose block grid.
BOXES = np.array(
    [[x, y, x + 40.0, y + 40.0, 25.0 + (i % 3) * 10] for i, (x, y) in
     enumerate((x, y) for x in range(-150, 150, 70) for y in range(-150, 150, 70))]
)  # fmt: skip


def _box_world(boxes: np.ndarray = BOXES) -> World:
    gdf = gpd.GeoDataFrame(
        {"height_m": boxes[:, 4]}, geometry=box_polygons(boxes[:, :4]), crs=DEFAULT_CRS
    )
    return World.from_geodataframe(gdf, coverage=whole_map())


@pytest.fixture(scope="module")
def box_world() -> World:
    return _box_world()


def _slab_blocked(a: np.ndarray, b: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Brute force: does segment a->b cross any axis-aligned prism [x0,x1]x[y0,y1]x[0,h]?"""
    lo = np.column_stack([boxes[:, 0], boxes[:, 1], np.zeros(len(boxes))]) + [*ORIGIN, 0.0]
    hi = np.column_stack([boxes[:, 2], boxes[:, 3], boxes[:, 4]]) + [*ORIGIN, 0.0]
    d = (b - a)[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo[None] - a[:, None]) / d
        t1 = (hi[None] - a[:, None]) / d
    near = np.nanmax(np.minimum(t0, t1), axis=2)
    far = np.nanmin(np.maximum(t0, t1), axis=2)
    return ((near <= far) & (far > 1e-6) & (near < 1 - 1e-6)).any(axis=1)


def test_loss_durations_by_hand():
    seen = np.array([1, 0, 0, 1, 1, 0, 1, 0, 0, 0], bool)
    np.testing.assert_allclose(loss_durations(seen, 0.5), [1.0, 0.5, 1.5])
    assert len(loss_durations(np.ones(5, bool), 0.5)) == 0
    np.testing.assert_allclose(loss_durations(np.zeros(4, bool), 2.0), [8.0])


def test_reacquire_times_by_hand():
    # dt 0.5 s: seen 2.5 s, unseen 1 s, a 0.5 s glimpse, unseen 1 s, seen 2 s, unseen 1.5 s
    seen = np.array([1, 1, 1, 1, 1, 0, 0, 1, 0, 0, 1, 1, 1, 1, 0, 0, 0], bool)
    np.testing.assert_allclose(loss_durations(seen, 0.5), [1.0, 1.0, 1.5])
    # the glimpse does not re-acquire (< 2 s): the first loss lasts to t = 3 s (2.5 s)
    np.testing.assert_allclose(reacquire_times(seen, 0.5), [2.5, 1.5])
    np.testing.assert_allclose(reacquire_times(seen, 0.5, hold_s=0.5), [1.0, 1.0, 1.5])
    # a short sighting at the very end still counts (the mission ended, not the sighting)
    np.testing.assert_allclose(reacquire_times(np.array([1, 1, 1, 1, 0, 0, 1], bool), 0.5), [1.0])


def test_estimate_and_centred_orbit(box_world):
    tr = TargetTrack(np.array([0.0, 10.0]), ORIGIN + np.array([[0.0, 0.0], [100.0, 50.0]]))
    est = TargetEstimate.start(tr.position(0.0))
    np.testing.assert_allclose(est.velocity_mps, [0.0, 0.0])
    t = np.array([2.0, 6.0])
    est = est.observe(t, tr.position(t))
    np.testing.assert_allclose(est.last_xy - ORIGIN, [60.0, 30.0])
    np.testing.assert_allclose(est.velocity_mps, [10.0, 5.0])
    assert est.observe(np.array([5.0]), ORIGIN[None]) is est  # older sightings change nothing
    # unseen since t = 6 s: at t = 20 s the region covers t_opt + 14 s of motion (uncapped)
    assert est.age_s(20.0) == 14.0 and est.region_horizon_s(20.0, 5.0, None) == 19.0
    assert est.region_horizon_s(20.0, 5.0, 10.0) == 15.0
    orbit = centred_orbit(box_world, ORIGIN, PlanConfig(n_uavs=3, altitude_m=90.0))
    np.testing.assert_allclose(np.degrees(orbit.phases_rad), [0.0, 120.0, 240.0])
    assert orbit.altitude_m == 90.0 and np.all(orbit.centre_xy == ORIGIN)


def test_the_fleet_starts_on_the_orbit_clear_of_obstacles() -> None:
    """A tower under the centred orbit at UAV 0's usual start (angle 0): the fleet starts at
    the angle nearest 0 where every UAV clears it for the first t_opt seconds along the
    orbit, the phases kept; simulate and the live rehearsal start there; with no obstacle
    near, at angle 0 as before."""
    tower = np.array([[130.0, -15.0, 170.0, 15.0, 100.0], [-400.0, -400.0, -399.0, -399.0, 1.0]])
    world = _box_world(tower)
    config = PlanConfig(n_uavs=2, radius_m=150.0, altitude_m=80.0, clearance_m=30.0, **FAST)
    sim = SimConfig(duration_s=5.0)
    orbit = centred_orbit(world, ORIGIN, config)
    state = initial_state(world, orbit, sim, ORIGIN, config)
    rel = state.xyz[:, :2] - ORIGIN
    angle = np.arctan2(rel[:, 1], rel[:, 0])  # of each UAV, rad in (-pi, pi]
    np.testing.assert_allclose(abs(angle[1] - angle[0]), np.pi, atol=1e-9)  # phases kept

    def closest(theta0: np.ndarray) -> np.ndarray:
        """Each start angle's closest approach (m): both UAVs, 5 s counter-clockwise at
        25 m/s on the 150 m circle, every 0.5 s, by hand."""
        t = np.arange(0.0, 5.01, 0.5)
        ang = theta0[:, None, None] + np.array([0.0, np.pi])[None, :, None] + 25.0 / 150.0 * t
        xyz = np.stack([ORIGIN[0] + 150.0 * np.cos(ang), ORIGIN[1] + 150.0 * np.sin(ang),
                        np.full(ang.shape, 80.0)], axis=-1)  # fmt: skip
        return world.clearance(xyz.reshape(-1, 3)).reshape(len(theta0), -1).min(axis=1)

    assert closest(angle[:1])[0] >= 30.0
    # brute force: every angle nearer 0 (either way, 1 degree steps) comes closer
    steps = np.radians(np.arange(-180, 180))
    nearer = steps[np.abs(steps) < abs(angle[0]) - 1e-9]
    assert len(nearer) > 10  # the tower really moved the start
    assert np.all(closest(nearer) < 30.0)
    # simulate's first logged positions and the rehearsal's vehicles are that start
    track = TargetTrack(np.array([0.0, 5.0]), np.stack([ORIGIN, ORIGIN]))
    run = simulate(world, track, config, sim, ("centred",)).runs["centred"]
    np.testing.assert_allclose(run.uav_xyz[0], state.xyz, atol=1e-6)
    assert run.below_clearance_s.max() == 0.0
    setups = vehicles_on_orbit(world, track, config, sim)
    to_world = Transformer.from_crs("EPSG:4326", world.crs, always_xy=True)
    starts = np.array([to_world.transform(*s.start_lonlat) for s in setups])
    np.testing.assert_allclose(starts, state.xyz[:, :2], atol=0.01)
    # nothing near the orbit: UAV 0 at angle 0, as before
    free = initial_state(_box_world(tower[1:]), orbit, sim, ORIGIN, config)
    np.testing.assert_allclose(free.xyz, orbit.uav_positions(0.0))


def test_motion_samples_lean_along_the_observed_velocity(tmp_path):
    world = World.from_files(dem=write_dem(tmp_path, lambda x, y: 0 * x, (-400, -400, 400, 400)))
    cfg = PlanConfig(n_ground=4000, target_speed_mps=20.0, t_opt_s=5.0)
    s = motion_samples(world, ORIGIN, np.array([10.0, 0.0]), 0.0, cfg, np.random.default_rng(0))
    off = s.xyz[:, :2] - ORIGIN
    assert len(off) == 4000 and s.weights.sum() == pytest.approx(1.0)
    assert np.hypot(*off.T).max() <= cfg.r_tgt_m + 1e-9
    # half the paper disc (mean 0) and half around obs + v t_opt / 2 = (25, 0): mean x = 12.5 m
    assert off[:, 0].mean() == pytest.approx(12.5, abs=2.0)
    assert abs(off[:, 1].mean()) < 2.0
    np.testing.assert_allclose(s.xyz[:, 2], 1.5)  # target height over flat ground
    assert abs(off[:2000, 0].mean() - off[2000:, 0].mean()) < 3.0  # shuffled: any prefix is i.i.d.


def test_motion_samples_on_roads_stay_on_the_roads(tmp_path):
    world = World.from_files(dem=write_dem(tmp_path, lambda x, y: 0 * x, (-400, -400, 400, 400)))
    c = np.array([-300.0, 0.0, 300.0])
    lines = [shapely.LineString(ORIGIN + np.column_stack([c, np.full(3, y)])) for y in c]
    lines += [shapely.LineString(ORIGIN + np.column_stack([np.full(3, x), c])) for x in c]
    roads = RoadNetwork.from_lines(lines)
    cfg = PlanConfig(n_ground=2000, target_model="roads", roads=roads, target_speed_mps=20.0)
    s = motion_samples(world, ORIGIN, np.array([0.0, 10.0]), 0.0, cfg, np.random.default_rng(4))
    gap = shapely.distance(shapely.points(s.xyz[:, :2]), shapely.union_all(lines))
    assert gap.max() < 1e-6
    off = s.xyz[:, :2] - ORIGIN
    # disc half: network distance <= 100 m from the junction, mean y = 0; ahead half: within
    # 50 m of (0, 25): 100 m of the north road (mean y 25) and 2 x 25 m of the east-west road
    # (y 0), mean y = 25 * 100 / 150; both halves: 8.3 m
    assert np.abs(off).sum(axis=1).max() <= 100.0 + 1e-6
    assert off[:, 1].mean() == pytest.approx(0.5 * 25.0 * 100.0 / 150.0, abs=2.0)


def test_no_obstacles_every_strategy_sees_all_the_time(tmp_path):
    world = World.from_files(dem=write_dem(tmp_path, lambda x, y: 0 * x, (-600, -600, 600, 600)))
    track = free_walk(world, ORIGIN, 40.0, 15.0, np.random.default_rng(0))
    cfg = PlanConfig(n_uavs=2, sensor=Sensor(), **FAST)  # no range limit: nothing to lose
    sim = simulate(world, track, cfg, SimConfig(duration_s=40.0))
    for name, m in sim.metrics()["strategies"].items():
        assert m["fraction_seen"] == 1.0, name
        assert m["n_losses"] == 0 and m["longest_loss_s"] == 0.0
        if name != "oracle-path":  # its later UAV plans only for what the first misses:
            assert m["per_uav_fraction_seen"] == [1.0, 1.0], name  # nothing here, ties
        assert m["per_uav_fraction_seen"][0] == 1.0
        assert m["n_replans"] == 8
        np.testing.assert_allclose(m["min_clearance_m"], 120.0, atol=0.01)  # AGL over flat ground
    assert tuple(sim.runs) == STRATEGIES


@pytest.fixture(scope="module")
def box_sim(box_world):
    start = open_ground_near(box_world, ORIGIN)
    track = free_walk(box_world, start, 60.0, 12.0, np.random.default_rng(5))
    cfg = PlanConfig(n_uavs=2, altitude_m=80.0, **FAST)
    return simulate(box_world, track, cfg, SimConfig(duration_s=60.0), ("centred", "paper"))


def test_loop_los_equals_world_blocked_and_brute_force(box_world, box_sim):
    for run in box_sim.runs.values():
        m, n = run.seen.shape
        assert m == 121 and n == 2
        np.testing.assert_allclose(run.times_s, 0.5 * np.arange(121))
        # the logged target is the track at 1.5 m over the (flat) ground
        np.testing.assert_allclose(run.target_xyz[:, :2], box_sim.track.position(run.times_s))
        np.testing.assert_allclose(run.target_xyz[:, 2], 1.5)
        a = run.uav_xyz.reshape(-1, 3)
        b = np.repeat(run.target_xyz, n, axis=0)
        blocked = box_world.blocked(a, b).reshape(m, n)
        np.testing.assert_array_equal(run.seen, ~blocked)
        np.testing.assert_array_equal(run.seen, ~_slab_blocked(a, b, BOXES).reshape(m, n))
        assert run.seen.any() and not run.seen.all()  # the check is not vacuous
        # clearance: brute-force distance to the box prisms and the ground plane z = 0
        lo = np.column_stack([BOXES[:, :2] + ORIGIN, np.zeros(len(BOXES))])
        hi = np.column_stack([BOXES[:, 2:4] + ORIGIN, BOXES[:, 4]])
        gap = np.maximum(np.maximum(lo[None] - a[:, None], a[:, None] - hi[None]), 0.0)
        dist = np.minimum(np.linalg.norm(gap, axis=2).min(axis=1), a[:, 2]).reshape(m, n)
        np.testing.assert_allclose(run.clearance_m, dist.min(axis=0), atol=0.01)
        # the metrics follow from the logged booleans
        got = run.metrics(0.5)
        assert got["fraction_seen"] == pytest.approx(run.seen.any(axis=1).mean())
        assert got["per_uav_fraction_seen"] == pytest.approx(run.seen.mean(axis=0).tolist())


@pytest.mark.parametrize("source", ["fixture", "nyc_union_square.geojson"])
def test_loop_los_on_building_files(tmp_path, source):
    if source == "fixture":
        path = write_box_city(tmp_path, BOXES, out_crs="EPSG:4326")
    else:
        path = shared_file(source)
    world = World.from_files(path)
    start = open_ground_near(world, np.mean(np.reshape(world.bounds, (2, 2)), axis=0))
    track = free_walk(world, start, 30.0, 10.0, np.random.default_rng(1))
    cfg = PlanConfig(n_uavs=2, altitude_m=150.0, clearance_m=20.0, **FAST)
    run = simulate(world, track, cfg, SimConfig(duration_s=30.0), ("paper",)).runs["paper"]
    a = run.uav_xyz.reshape(-1, 3)
    b = np.repeat(run.target_xyz, 2, axis=0)
    known = known_by_shapely(world.coverage, a, b)
    assert (~known).any() or source != "fixture"  # the UAVs fly beyond the fixture's buildings
    seen = ~world.blocked(a, b) & known
    np.testing.assert_array_equal(run.seen, seen.reshape(run.seen.shape))
    assert run.seen.size == 61 * 2


@pytest.mark.slow
def test_street_canyon_optimisers_beat_centred():
    """A 20 m street between 60 m walls: seen from the orbit only near the street's axis.

    Every strategy starts on the centred orbit, so the optimisers pay for their
    first transition. ``global`` plans with the region capped at 10 s of
    motion while the target is lost (uncapped, its region outgrows the street
    in this mission of 86 % losses).
    """
    rows = np.array([[-1100, 10, 1100, 120, 60.0], [-1100, -120, 1100, -10, 60.0]])
    world = _box_world(rows)
    track = TargetTrack.at_speed(ORIGIN + np.array([[-700.0, 0.0], [700.0, 0.0]]), 10.0)
    cfg = PlanConfig(n_uavs=2, target_speed_mps=10.0, n_ground=200, n_theta=36)
    names = ("centred", "global", "horizon", "oracle")
    sim = simulate(world, track, cfg, SimConfig(duration_s=120.0, max_lost_s=10.0), names)
    m = {k: v["fraction_seen"] for k, v in sim.metrics()["strategies"].items()}
    # centred: |azimuth - street axis| < ~8 degrees (hand estimate), about 9 % for one UAV
    assert m["centred"] < 0.2
    assert m["global"] > 1.25 * m["centred"] and m["global"] > m["centred"] + 0.04
    # global moves the orbit off the street so that it passes over the street near the target
    run = sim.runs["global"]
    assert np.median(np.abs(run.centres_xy[:, 1] - ORIGIN[1])) > 80.0
    assert m["horizon"] > 1.5 * m["centred"] and m["horizon"] > m["global"]
    assert m["oracle"] >= m["horizon"] - 0.02


def test_same_seed_same_mission(box_world):
    def run(seed: int):
        start = open_ground_near(box_world, ORIGIN)
        track = free_walk(box_world, start, 20.0, 12.0, np.random.default_rng(seed))
        cfg = PlanConfig(n_uavs=2, altitude_m=80.0, seed=seed, **FAST)
        sim = simulate(box_world, track, cfg, SimConfig(duration_s=20.0), ("paper",))
        return sim.runs["paper"]

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a.uav_xyz, b.uav_xyz)
    np.testing.assert_array_equal(a.seen, b.seen)
    np.testing.assert_array_equal(a.centres_xy, b.centres_xy)
    assert not np.array_equal(a.target_xyz, c.target_xyz)


def test_outputs_open_as_gis(tmp_path, box_world, box_sim):
    files = write_outputs(box_sim, box_world, tmp_path / "out")
    assert sorted(p.name for p in files.values()) == [
        "comparison.png",
        "metrics.json",
        "tracks.geojson",
    ]
    metrics = json.loads(files["metrics"].read_text())
    for m in metrics["strategies"].values():
        assert {"fraction_seen", "longest_loss_s", "n_losses", "replan_time_s"} <= set(m)
    gdf = gpd.read_file(files["tracks"])
    assert gdf.crs.to_epsg() in (4326, 4979)  # GDAL reads RFC 7946 with z as WGS 84 3-D
    flown = gdf[~gdf["vehicle"].str.startswith("planned")]
    assert len(flown) == 2 * 3  # strategies x (target, uav0, uav1)
    assert sorted(flown["vehicle"].unique()) == ["target", "uav0", "uav1"]
    n_replans = sum(len(r.references) for r in box_sim.runs.values())
    assert (gdf["vehicle"] == "planned").sum() == n_replans  # orbit strategies: one per replan
    doc = tracks_geojson(box_sim, box_world)
    for feat in doc["features"]:
        if feat["properties"]["vehicle"] == "planned":
            continue
        run = box_sim.runs[feat["properties"]["strategy"]]
        xyz = np.asarray(feat["geometry"]["coordinates"])
        assert len(feat["properties"]["times_s"]) == len(xyz) == len(run.times_s)
        vehicle = feat["properties"]["vehicle"]
        want = run.target_xyz if vehicle == "target" else run.uav_xyz[:, int(vehicle[3:])]
        x, y = box_world.to_local(xyz[:, 0], xyz[:, 1])
        np.testing.assert_allclose(np.column_stack([x, y]), want[:, :2], atol=1e-3)
        np.testing.assert_allclose(xyz[:, 2], want[:, 2], atol=0.01)
    assert not list((tmp_path / "out").glob(".*"))  # no temporary file left


def test_animation_gif(tmp_path, box_world, box_sim):
    from PIL import Image

    path = save_animation(box_sim, box_world, tmp_path / "a.gif", max_frames=5)
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.n_frames == 5


def _run_cli(*args: str):
    return CliRunner().invoke(cli, ["simulate", *args], catch_exceptions=False)


def test_cli_runs_a_mission_and_reports_bad_input(tmp_path):
    city = write_box_city(tmp_path, BOXES, out_crs="EPSG:4326")
    out = str(tmp_path / "out")
    common = ["--buildings", str(city), "--n-ground", "100", "--n-theta", "24", "--seed", "2"]
    res = _run_cli(*common, "--duration", "15", "--uavs", "2", "--altitude", "80", "--json",
                   "--strategies", "centred,paper", "--wind", "3,-2", "--out", out)  # fmt: skip
    assert res.exit_code == 0, res.output
    metrics = json.loads(res.output)
    assert set(metrics["strategies"]) == {"centred", "paper"}
    assert metrics["simulation"]["wind_mps"] == [3.0, -2.0]
    out = tmp_path / "out"
    assert (out / "tracks.geojson").is_file() and (out / "comparison.png").is_file()
    # the written target track replays as a given track (times_s per vertex)
    replay = tmp_path / "replay"
    res = _run_cli(*common, "--target-track", str(out / "tracks.geojson"),
                   "--strategies", "centred", "--altitude", "80", "--out", str(replay))  # fmt: skip
    assert res.exit_code == 0, res.output
    first = json.loads((out / "metrics.json").read_text())["target"]
    again = json.loads((replay / "metrics.json").read_text())["target"]
    assert again["duration_s"] == pytest.approx(first["duration_s"])
    assert again["length_m"] == pytest.approx(first["length_m"], abs=0.05)  # 1e-8 deg rounding

    inside = Transformer.from_crs(DEFAULT_CRS, "EPSG:4326", always_xy=True).transform(
        *(ORIGIN + BOXES[0, :2] + 20.0)
    )
    far = tmp_path / "far.geojson"
    far.write_text(json.dumps({"type": "LineString", "coordinates": [[16.0, 41.0], [16.1, 41.0]]}))
    bad = [
        (["--roads", str(city), "--target-track", str(city)], "not both"),
        (["--target", "15.0,40.0", "--target-track", str(far)], "has its own start"),
        (["--track-speed", "5"], "--track-speed needs --target-track"),
        (["--wind", "30,0"], "wind 30.0 m/s is not slower"),
        (["--strategies", "paper,best"], "'best' is not a strategy"),
        (["--target", "15.0,40.0"], "--target 15.0,40.0 (lon,lat) is outside the map (lon "),
        (["--turn-radius", "160"], "minimum turn radius 160 m exceeds the orbit radius 150 m"),
        (["--target-track", str(far), "--track-speed", "5"], "far.geojson: 2 of 2 track points"),
        (["--target", "{:.8f},{:.8f}".format(*inside)], "inside a building"),
    ]
    for extra, message in bad:
        res = _run_cli(*common, "--duration", "5", "--out", str(tmp_path / "bad"), *extra)
        assert res.exit_code == 2, (extra, res.output)
        assert message in res.output and "Traceback" not in res.output


def test_time_stamps_are_whole_dt_steps_whatever_the_duration(box_world):
    """dt 0.25 s, replans every 1.5 s, 4.1 s asked: 17 steps (4.25 s), stamps k dt, no overlap."""
    track = TargetTrack.at_speed(ORIGIN + np.array([[-140.0, -95.0], [160.0, -95.0]]), 5.0)
    cfg = PlanConfig(t_opt_s=1.5, n_ground=50, n_theta=12)
    run = simulate(box_world, track, cfg, SimConfig(duration_s=4.1, dt_s=0.25), ("centred",))
    r = run.runs["centred"]
    np.testing.assert_allclose(r.times_s, 0.25 * np.arange(18))
    np.testing.assert_allclose(r.replan_times_s, [0.0, 1.5, 3.0])
    # the UAV flew 4.25 s at 25 m/s along its orbit (sub-step chords: a hair shorter)
    assert r.distance_m[0] == pytest.approx(25.0 * 4.25, rel=1e-4)


def test_replanning_period_must_be_whole_dt_steps(box_world):
    track = TargetTrack.at_speed(ORIGIN + np.array([[-140.0, -95.0], [160.0, -95.0]]), 5.0)
    with pytest.raises(InputError, match=r"t_opt = 5 s must be a whole multiple of dt = 0.3 s"):
        simulate(box_world, track, PlanConfig(), SimConfig(duration_s=10.0, dt_s=0.3))


def test_a_track_leaving_the_dem_is_refused(tmp_path):
    """Off the DEM the target has no ground: its lines of sight must not count as seen.

    The 600 m DEM of 10 m cells has its nodes (the World's ground) at |x| <= 295 m.
    A straight drive east at 10 m/s from its centre is at x = 295 m at t = 29.5 s,
    off the map from the next 0.5 s sample on: t = 30.0 .. 40.0 s, 21 of 81 samples.
    """
    world = World.from_files(
        dem=write_dem(tmp_path, lambda x, y: 0 * x + 5.0, (-300, -300, 300, 300))
    )
    track = TargetTrack.at_speed(ORIGIN + np.array([[0.0, 0.0], [1000.0, 0.0]]), 10.0)
    with pytest.raises(InputError, match=r"target track: 21 of 81 .* first at t = 30.0 s"):
        simulate(world, track, PlanConfig(**FAST), SimConfig(duration_s=40.0), ("centred",))
    sim = simulate(world, track, PlanConfig(**FAST), SimConfig(duration_s=25.0), ("centred",))
    assert np.isfinite(sim.runs["centred"].target_xyz).all()


def test_cli_roads_beyond_the_map_are_clipped(tmp_path):
    """A 6 km road through a 600 m DEM: the random drive stays on it (U-turns at its edges)."""
    dem = write_dem(tmp_path, lambda x, y: 0 * x + 5.0, (-300, -300, 300, 300))
    road = gpd.GeoDataFrame(
        geometry=[shapely.LineString(ORIGIN + np.array([[-3000.0, 0.0], [3000.0, 0.0]]))],
        crs=DEFAULT_CRS,
    )
    roads = tmp_path / "road.geojson"
    road.to_file(roads)
    out = tmp_path / "out"
    res = _run_cli("--dem", str(dem), "--roads", str(roads), "--duration", "120", "--seed", "0",
                   "--strategies", "centred", "--n-ground", "100", "--n-theta", "12",
                   "--out", str(out))  # fmt: skip
    assert res.exit_code == 0, res.output
    target = next(
        f for f in json.loads((out / "tracks.geojson").read_text())["features"]
        if f["properties"]["vehicle"] == "target"
    )  # fmt: skip
    x, _ = World.from_files(dem=dem).to_local(
        *np.asarray(target["geometry"]["coordinates"])[:, :2].T
    )
    assert np.abs(x - ORIGIN[0]).max() <= 295.0 + 1e-6  # the DEM's outer nodes
    assert np.ptp(x) > 250.0  # it did drive (up to 20 m/s for 120 s)


def test_cli_airspeed_flies_the_loop_and_the_horizon_rollouts(tmp_path, monkeypatch):
    import geotrack.closedloop.strategies.horizon as horizon_module

    flown = []  # the airspeed of every aircraft horizon's rollouts integrate

    def spy(*args, **kwargs):
        flown.append(args[6].airspeed_mps)
        return rollout(*args, **kwargs)

    rollout = horizon_module.rollout
    monkeypatch.setattr(horizon_module, "rollout", spy)
    city = write_box_city(tmp_path, BOXES, out_crs="EPSG:4326")
    out = tmp_path / "out"
    res = _run_cli("--buildings", str(city), "--n-ground", "100", "--n-theta", "24",
                   "--duration", "20", "--uavs", "1", "--altitude", "80", "--airspeed", "18",
                   "--strategies", "horizon", "--out", str(out))  # fmt: skip
    assert res.exit_code == 0, res.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["simulation"]["airspeed_mps"] == 18.0
    assert flown and set(flown) == {18.0}
    # one UAV, no wind: no speed modulation, so it flies 18 m/s x 20 s (up to the climb)
    flown_m = metrics["strategies"]["horizon"]["distance_flown_m"]
    assert np.sum(flown_m) == pytest.approx(18.0 * 20.0, rel=0.02)


def test_comparison_draws_one_map_per_strategy_and_an_unbroken_timeline(box_world, box_sim):
    """Issue 25: the strategies' orbits on their own maps; sensor and seed in the title; the
    seen/lost row tiles its time axis (cells from midway to midway: no white slivers)."""
    from matplotlib.collections import QuadMesh

    from geotrack.closedloop.plots import plot_comparison

    fig = plot_comparison(box_sim, box_world)
    names = list(box_sim.runs)
    maps = [ax for ax in fig.axes if ax.get_title() in names]
    assert [ax.get_title() for ax in maps] == names
    for ax, name in zip(maps, names, strict=True):
        drawn = {ln.get_label() for ln in ax.get_lines() if not ln.get_label().startswith("_")}
        assert drawn == {name, "target"}
    title = fig.get_suptitle()
    sensor = box_sim.plan_config.sensor.describe()
    assert f"sensor: {sensor}, seed {box_sim.plan_config.seed}" in title
    (timeline,) = [ax for ax in fig.axes if ax.get_title().startswith("target in sight")]
    meshes = [c for c in timeline.collections if isinstance(c, QuadMesh)]
    assert len(meshes) == len(names)
    for mesh, run in zip(meshes, box_sim.runs.values(), strict=True):
        t = np.asarray(run.times_s)
        x = mesh.get_coordinates()[0, :, 0]  # the cell edges along time
        np.testing.assert_allclose(x[1:-1], (t[1:] + t[:-1]) / 2)  # each edge shared by two
        np.testing.assert_array_equal(mesh.get_array().ravel(), run.seen_any.astype(float))
