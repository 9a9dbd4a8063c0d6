"""The closed-loop strategies beyond the planner's: visibility-volume, horizon, oracle."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
import shapely
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, box_polygons, write_dem

from geotrack.closedloop import REFERENCES, STRATEGIES, SimConfig, TargetTrack, free_walk, simulate
from geotrack.closedloop.flight import FixedWing, FlightState, rollout
from geotrack.closedloop.loop import centred_orbit
from geotrack.closedloop.observation import TargetEstimate
from geotrack.closedloop.strategies import Situation
from geotrack.closedloop.strategies.horizon import (
    Candidates,
    Horizon,
    predict_free,
    predict_roads,
)
from geotrack.closedloop.strategies.visibility_volume import (
    VisibilityVolume,
    inscribed_radius,
    radius_bounds,
)
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.io.roads import RoadNetwork
from geotrack.orbit import Orbit
from geotrack.sensor import Sensor
from geotrack.world import World
from geotrack.world.open_ground import open_ground_near

ORIGIN = np.array(DEFAULT_ORIGIN)
FAST = dict(n_ground=100, n_theta=24)  # the planner's strategies: small problems


def _world(boxes: np.ndarray) -> World:
    gdf = gpd.GeoDataFrame(
        {"height_m": boxes[:, 4]}, geometry=box_polygons(boxes[:, :4]), crs=DEFAULT_CRS
    )
    return World.from_geodataframe(gdf)


def _canyon(width: float, height: float) -> World:
    """A straight east-west street of ``width`` m between two 2.2 km walls ``height`` m tall."""
    h = width / 2
    return _world(
        np.array([[-1100, h, 1100, h + 200, height], [-1100, -h - 200, 1100, -h, height]])
    )


def test_visibility_volume_radius_in_a_street_canyon_by_hand():
    """Walls of height h at +-w/2, target at z_t, UAV at z_u: the VP at z_u is the strip
    |y| <= (z_u - z_t) w / (2 (h - z_t)), so the inscribed orbit has that radius."""
    z_t, z_u = 1.5, 120.0
    wide = _canyon(60.0, 30.0)
    tgt = np.array([*ORIGIN, z_t])
    want = (z_u - z_t) * 60.0 / (2 * (30.0 - z_t))  # 124.74 m
    r, inside = inscribed_radius(wide, tgt, z_u, 100.0, 200.0, Sensor(), 150.0)
    assert inside and want - 0.25 <= r <= want
    # a 400 m sensor range does not bind (slant range 177 m); a 150 m one does:
    # sqrt(r^2 + 118.5^2) <= 150 -> r <= 91.96 m < r_min: no circle fits
    assert inscribed_radius(wide, tgt, z_u, 100.0, 200.0, Sensor(400.0), 150.0)[0] == pytest.approx(
        r
    )
    r_far, inside_far = inscribed_radius(wide, tgt, z_u, 100.0, 200.0, Sensor(150.0), 150.0)
    assert not inside_far
    # a narrow canyon (20 m, 60 m walls): strip half-width k = 20.26 m < r_min; a circle
    # sees the target where |sin(azimuth)| < k / r. On the 5-degree azimuth grid the
    # +-10 degree points see it up to r = k / sin(10 deg) = 116.7 m: 10 of 72 points for
    # every grid radius up to 115 m, fewer beyond; ties go to the radius nearest the current
    narrow = _canyon(20.0, 60.0)
    r_n, inside_n = inscribed_radius(narrow, tgt, z_u, 100.0, 200.0, Sensor(), 150.0)
    assert not inside_n and r_n == 115.0
    assert inscribed_radius(narrow, tgt, z_u, 100.0, 200.0, Sensor(), 100.0) == (100.0, False)
    assert r_far == 150.0  # out of range everywhere: nothing to gain, keep the current radius


def test_visibility_volume_replans_at_a_bounded_rate():
    world = _canyon(60.0, 30.0)
    cfg = PlanConfig(n_uavs=2, radius_m=200.0)
    vv = VisibilityVolume(world, cfg, SimConfig())
    assert radius_bounds(cfg, 100.0) == (100.0, 200.0)
    orbit = centred_orbit(world, ORIGIN, cfg)  # r = 200 m, outside the VP
    est = TargetEstimate.start(ORIGIN)
    state = FlightState.on_orbit(orbit, FixedWing())
    radii = []
    for k in range(5):
        orbit = vv.replan(Situation(5.0 * k, est, state, orbit))
        radii.append(orbit.radius_m)
    # 5 m/s x 5 s per replan: 175, 150, 125 m, then the inscribed 124.7 m
    np.testing.assert_allclose(radii[:3], [175.0, 150.0, 125.0])
    assert 124.4 < radii[3] == radii[4] < 124.75
    np.testing.assert_allclose(orbit.centre_xy, ORIGIN)
    np.testing.assert_allclose(np.degrees(orbit.phases_rad), [0.0, 180.0])


def test_horizon_keeps_the_current_orbit_when_nothing_is_gained(tmp_path):
    """Open flat ground, no range limit: every candidate sees the target all the time."""
    world = World.from_files(dem=write_dem(tmp_path, lambda x, y: 0 * x, (-900, -900, 900, 900)))
    track = TargetTrack.at_speed(ORIGIN + np.array([[0.0, 0.0], [400.0, 300.0]]), 12.0)
    cfg = PlanConfig(n_uavs=2, sensor=Sensor(), **FAST)
    run = simulate(world, track, cfg, SimConfig(duration_s=40.0), ("horizon",)).runs["horizon"]
    assert run.seen.all()
    np.testing.assert_allclose(run.centres_xy, ORIGIN[None].repeat(len(run.centres_xy), 0))
    assert run.target_xyz[-1, 0] - ORIGIN[0] > 300.0  # the target did move away


def test_horizon_moves_when_the_move_pays(tmp_path):
    """Same open map with a 250 m sensor: the target drives 480 m away, horizon follows."""
    world = World.from_files(dem=write_dem(tmp_path, lambda x, y: 0 * x, (-900, -900, 900, 900)))
    track = TargetTrack.at_speed(ORIGIN + np.array([[0.0, 0.0], [480.0, 0.0]]), 12.0)
    cfg = PlanConfig(n_uavs=2, sensor=Sensor(max_range_m=250.0), **FAST)
    sim = simulate(world, track, cfg, SimConfig(duration_s=40.0), ("centred", "horizon"))
    m = sim.metrics()["strategies"]
    assert m["horizon"]["fraction_seen"] >= m["centred"]["fraction_seen"]
    assert sim.runs["horizon"].centres_xy[-1, 0] - ORIGIN[0] > 300.0


def test_horizon_scores_every_rollout_sample_too_close_to_an_obstacle():
    """One UAV flying east at 120 m towards a 300 m wall (x 200..240, y -300..300), a 1 m
    sensor (nothing is seen: a candidate's score is its penalty alone). Flying onto an orbit
    beyond the wall crosses it; turning onto one far west keeps the 30 m clearance. Each
    candidate loses the horizon plus 1 s per rollout sample closer than 30 m, counted here
    with the distance to the box by hand."""
    wall = (200.0, -300.0, 240.0, 300.0, 300.0)
    world = _world(np.array([wall, (-900.0, -900.0, -899.0, -899.0, 1.0)]))
    cfg = PlanConfig(n_uavs=1, altitude_m=120.0, sensor=Sensor(max_range_m=1.0), **FAST)
    strategy = Horizon(world, cfg, SimConfig())
    start = FlightState(np.array([[*ORIGIN, 120.0]]), np.zeros(1), np.full(1, 25.0), np.zeros(1))
    k = strategy.n_seg
    centres = ORIGIN + np.array([[600.0, 0.0], [-600.0, 0.0]])  # beyond the wall; far west
    cand = Candidates(
        [("east",), ("west",)], centres[:, None].repeat(k, axis=1), np.full(2, 150.0),
        np.full(2, 120.0), np.zeros((2, 1)),
    )  # fmt: skip
    times = strategy.times(0.0)
    far = np.tile([*(ORIGIN + 5000.0), 0.0], (1, len(times), 1))  # one particle, never in range
    orbit = Orbit(ORIGIN, 150.0, 120.0, np.zeros(1))
    now = Situation(0.0, TargetEstimate.start(ORIGIN), start, orbit)
    seen, _ = strategy.score(now, cand, far, np.ones((len(times), 1)))
    uav = rollout(start, cand.centres_xy, cand.radii_m, cand.altitudes_m, cand.phases_rad,
                  strategy.period_s, strategy.sim.aircraft, guidance=strategy.sim.guidance,
                  dt_s=strategy.dt_s, substeps=strategy.substeps)[:, :, 0]  # fmt: skip
    rel = uav - [*ORIGIN, 0.0]
    lo, hi = np.array([wall[0], wall[1], 0.0]), np.array([wall[2], wall[3], wall[4]])
    to_box = np.linalg.norm(rel - np.clip(rel, lo, hi), axis=-1)
    close = (np.minimum(to_box, rel[..., 2]) < 30.0).sum(axis=1)  # the box or the ground
    assert close[0] > 0 and close[1] == 0
    np.testing.assert_allclose(seen, -(len(times) * strategy.dt_s + 1.0) * close)


def test_oracle_never_below_centred_in_a_street_canyon():
    world = _canyon(20.0, 60.0)
    cfg = PlanConfig(n_uavs=2, target_speed_mps=15.0, **FAST)
    for speed in (5.0, 10.0, 15.0):
        track = TargetTrack.at_speed(ORIGIN + np.array([[-500.0, 0.0], [700.0, 0.0]]), speed)
        sim = simulate(world, track, cfg, SimConfig(duration_s=60.0), ("centred", "oracle"))
        m = {k: v["fraction_seen"] for k, v in sim.metrics()["strategies"].items()}
        assert m["oracle"] >= m["centred"] + 0.05, speed


def test_free_particles_follow_the_observed_motion_and_stay_out_of_buildings():
    # a wall east of the start, a hut far west (the map is the buildings' extent)
    world = _world(np.array([[100.0, -500.0, 200.0, 500.0, 30.0], [-300, 0, -290, 10, 5.0]]))
    t = np.array([9.0, 10.0])
    est = TargetEstimate.start(ORIGIN).observe(t, ORIGIN + np.array([[-10.0, 0.0], [0.0, 0.0]]))
    times = 10.0 + np.arange(1, 31, dtype=float)
    rng = np.random.default_rng(0)
    # no noise: 10 m/s east, straight, then stopped and turned by the wall at x = 100 m
    p = predict_free(world, est, times, 4, 20.0, rng, turn_sd=0.0, speed_sd=0.0)
    np.testing.assert_allclose(p[:, :9, 0] - ORIGIN[0], np.tile(10.0 * np.arange(1, 10), (4, 1)))
    np.testing.assert_allclose(p[:, :9, 1], ORIGIN[1])
    noisy = predict_free(world, est, times, 200, 20.0, rng, turn_sd=0.35, speed_sd=0.25)
    assert not world.inside_building(noisy[..., 0], noisy[..., 1]).any()
    step = np.linalg.norm(np.diff(noisy, axis=1), axis=2)
    assert step.max() <= 20.0 + 1e-9  # never faster than v_tgt


def test_road_particles_drive_away_along_the_observed_direction():
    c = np.array([-600.0, 0.0, 600.0])
    lines = [shapely.LineString(ORIGIN + np.column_stack([c, np.zeros(3)]))]
    lines += [shapely.LineString(ORIGIN + np.column_stack([np.full(3, 300.0), c]))]
    net = RoadNetwork.from_lines(lines)
    est = TargetEstimate.start(ORIGIN).observe(
        np.array([1.0, 2.0]), ORIGIN + np.array([[-10.0, 0.0], [0.0, 0.0]])
    )  # 10 m/s east
    times = 2.0 + np.arange(1, 21, dtype=float)
    p = predict_roads(net, est, times, 50, 20.0, np.random.default_rng(1), speed_sd=0.25)
    gap = shapely.distance(shapely.points(p.reshape(-1, 2)), shapely.union_all(lines))
    assert gap.max() < 1e-6
    assert (p[:, 0, 0] >= ORIGIN[0]).all()  # every particle set off eastwards
    # network distance from the start never exceeds v_tgt x elapsed time
    reach = np.abs(p[..., 0] - ORIGIN[0]) + np.abs(p[..., 1] - ORIGIN[1])
    assert (reach <= 20.0 * (times - 2.0) + 1e-6).all()


def _kinematics(run, aircraft: FixedWing, dt: float) -> tuple[float, float, float, float]:
    """Max chord speed, max climb rate, min turn radius from logged positions only."""
    d = np.diff(run.uav_xyz, axis=0)
    horiz = np.linalg.norm(d[..., :2], axis=2)
    heading = np.arctan2(d[..., 1], d[..., 0])
    turn = np.abs(np.pi - np.mod(np.pi - np.diff(heading, axis=0), 2 * np.pi))
    radius = 0.5 * (horiz[1:] + horiz[:-1]) / np.maximum(turn, 1e-12)
    return (horiz / dt).max(), (np.abs(d[..., 2]) / dt).max(), radius.min(), (horiz / dt).min()


def test_kinematic_limits_hold_on_every_strategys_logged_track():
    """One exact arc per logged step (substeps=1): limits recomputed from positions alone."""
    boxes = np.array(
        [[x, y, x + 40.0, y + 40.0, 25.0 + (i % 3) * 10] for i, (x, y) in
         enumerate((x, y) for x in range(-150, 150, 70) for y in range(-150, 150, 70))]
    )  # fmt: skip
    world = _world(boxes)
    start = open_ground_near(world, ORIGIN)
    track = free_walk(world, start, 60.0, 12.0, np.random.default_rng(3))
    ac = FixedWing(airspeed_mps=25.0, min_turn_radius_m=100.0, climb_rate_mps=4.0)
    cfg = PlanConfig(n_uavs=2, altitude_m=80.0, target_speed_mps=12.0, **FAST)
    sim_cfg = SimConfig(duration_s=60.0, dt_s=0.25, substeps=1, aircraft=ac)
    sim = simulate(world, track, cfg, sim_cfg, STRATEGIES)
    x = ac.v_max * 0.25 / (2 * ac.min_turn_radius_m)
    for name, run in sim.runs.items():
        v_max, climb, r_min, v_min = _kinematics(run, ac, 0.25)
        assert v_max <= ac.v_max + 1e-9, name
        assert v_min >= ac.v_min * np.sin(x) / x - 1e-9, name
        assert climb <= ac.climb_rate_mps + 1e-9, name
        assert r_min >= ac.min_turn_radius_m * (1 - 1e-3), name


def test_launch_point_start(tmp_path):
    world = World.from_files(dem=write_dem(tmp_path, lambda x, y: 0 * x, (-900, -900, 900, 900)))
    track = TargetTrack.at_speed(ORIGIN + np.array([[0.0, 0.0], [100.0, 0.0]]), 5.0)
    launch = tuple(ORIGIN + [-600.0, 0.0])
    cfg = PlanConfig(n_uavs=2, **FAST)
    run = simulate(world, track, cfg, SimConfig(duration_s=10.0, start_xy=launch), ("centred",))
    r = run.runs["centred"]
    np.testing.assert_allclose(r.uav_xyz[0, :, :2], np.tile(launch, (2, 1)))
    np.testing.assert_allclose(r.uav_xyz[0, :, 2], 120.0)
    assert (np.diff(r.uav_xyz[:3, :, 0], axis=0) > 0).all()  # heading east, for the target


def test_oracle_is_horizon_with_the_true_future(tmp_path):
    world = _canyon(40.0, 40.0)
    track = TargetTrack.at_speed(ORIGIN + np.array([[-300.0, 0.0], [300.0, 0.0]]), 10.0)
    cfg = PlanConfig(n_uavs=2, **FAST)
    oracle = Horizon(world, cfg, SimConfig(), truth=track)
    est = TargetEstimate.start(ORIGIN)
    orbit = centred_orbit(world, track.position(0.0), cfg)
    now = Situation(0.0, est, FlightState.on_orbit(orbit, FixedWing()), orbit)
    times = oracle.times(0.0)
    xyz, w = oracle.predicted(now, times)
    assert xyz.shape == (1, len(times), 3) and np.all(w == 1.0)
    np.testing.assert_allclose(xyz[0, :, :2], track.position(times))
    assert isinstance(oracle.replan(now), Orbit)


def test_the_registry_makes_every_strategy_the_loop_accepts():
    from geotrack.closedloop import strategies

    assert tuple(strategies.REGISTRY) == STRATEGIES
    for name in REFERENCES:  # only the upper references see the true track, and need it
        with pytest.raises(InputError, match=f"'{name}' is an upper reference"):
            strategies.make(name, None, PlanConfig(), SimConfig(), None)
