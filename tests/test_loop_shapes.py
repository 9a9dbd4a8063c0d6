"""The closed loop flies loiter shapes: centred / paper / global with ``PlanConfig.shape``.

Checked by hand geometry: a racetrack (stadium) is the set of points at ``rho`` from the
segment joining its two turn centres, and half a lap along it is the point mirrored through
its centre; the kinematic limits are recomputed from the logged positions alone.
"""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, box_polygons, whole_map, write_box_city
from geotrack_cli.main import cli

from geotrack.closedloop import SimConfig, TargetTrack, simulate, write_outputs
from geotrack.closedloop.flight import FixedWing, FlightState, follow
from geotrack.closedloop.observation import TargetEstimate
from geotrack.closedloop.references import LoopPath
from geotrack.closedloop.strategies.base import Situation
from geotrack.closedloop.strategies.planner_orbits import (
    centred_loop,
    entry_angle,
    loop_flight,
    loop_path,
)
from geotrack.closedloop.tracks_file import read_tracks_file
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.orbit import Orbit
from geotrack.planner.shapes import Racetrack
from geotrack.sensor import Sensor
from geotrack.world import World

ORIGIN = np.array(DEFAULT_ORIGIN)
AIRCRAFT = FixedWing(airspeed_mps=25.0, min_turn_radius_m=100.0)
ORIENTATION = 0.3  # rad, the racetracks' major axis


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _stadium_distance(xy: np.ndarray, centre: np.ndarray, rho: float, straight: float):
    """Distance (m) of points to a stadium of turns ``rho`` and straights ``straight`` along
    ``ORIENTATION``: | distance to the segment between the turn centres - rho |."""
    c, s = np.cos(ORIENTATION), np.sin(ORIENTATION)
    rel = xy - centre
    along, across = rel @ np.array([c, s]), rel @ np.array([-s, c])
    beyond = np.maximum(np.abs(along) - straight / 2.0, 0.0)
    return np.abs(np.hypot(beyond, across) - rho)


def _situation(state: FlightState, t_s: float = 0.0) -> Situation:
    orbit = Orbit(np.zeros(2), 150.0, 120.0, np.zeros(state.xyz.shape[0]))
    return Situation(t_s, TargetEstimate.start(np.zeros(2)), state, orbit)


@pytest.mark.parametrize(("rho", "within_m"), [(100.0, 4.5), (125.0, 1.0)])
def test_a_racetrack_flown_in_calm_air_stays_on_it_two_uavs_half_a_lap_apart(rho, within_m):
    """Two UAVs start on a racetrack at phases 0 and pi and fly its LoopPath three laps in
    calm air: every logged position within ``within_m`` of the stadium (turns at the limit,
    r = 100 m: the joints where the curvature jumps; 25 % wider turns: 1 m), and the two
    UAVs mirror each other through the centre (half the perimeter apart), within 0.5 m."""
    centre = np.array([40.0, -30.0])
    loop = Racetrack(centre, 120.0, ORIENTATION, np.array([0.0, np.pi]), arc_radius_m=rho,
                     straight_m=300.0)  # fmt: skip
    xy, heading, _ = loop.along(np.array([0.0, loop.length_m / 2]))
    state = FlightState(np.column_stack([xy, [120.0, 120.0]]), heading, np.full(2, 25.0),
                        np.zeros(2))  # fmt: skip
    laps = 3 * loop.length_m / 25.0
    sim = SimConfig(duration_s=laps, aircraft=AIRCRAFT)
    cfg = PlanConfig(n_uavs=2, t_opt_s=laps)  # one path covering all three laps
    path = loop_path(loop, _situation(state), cfg, sim)
    assert isinstance(path, LoopPath) and path.loop is loop
    np.testing.assert_allclose(path.xyz[0], state.xyz, atol=1e-9)  # it joins where they are
    _, log = follow(state, path, laps, AIRCRAFT, dt_s=sim.dt_s, substeps=sim.substeps)
    off = _stadium_distance(log.xyz[..., :2], centre, rho, 300.0)
    assert off.max() <= within_m
    mirror = np.linalg.norm(log.xyz[:, 0, :2] + log.xyz[:, 1, :2] - 2 * centre, axis=1)
    assert mirror.max() <= 0.5
    np.testing.assert_allclose(log.xyz[..., 2], 120.0, atol=1e-6)


def test_in_wind_loops_turn_wider_and_are_flown_within_a_metre_and_a_half():
    """In a 3.6 m/s wind a loop is planned with turns of r_min (V / (V - w))^2 = 136.5 m over
    the ground (the tailwind's airspeed V - w turns at most (V - w) / r_min); a racetrack of
    those turns, flown in that wind, stays within 1.5 m of the stadium (at 100 m turns it
    drifts 38 m off in the same wind); a wind over (v_max - v_min) / 2 is refused."""
    sim = SimConfig(wind_xy=(3.0, -2.0), aircraft=AIRCRAFT)
    speed, rho = loop_flight(sim, 100.0)
    w = np.hypot(3.0, -2.0)
    assert speed == 25.0 and rho == pytest.approx(100.0 * (25.0 / (25.0 - w)) ** 2)
    loop = Racetrack(np.zeros(2), 120.0, ORIENTATION, np.array([0.0, np.pi]), arc_radius_m=rho,
                     straight_m=300.0)  # fmt: skip
    xy, heading, _ = loop.along(np.array([0.0, loop.length_m / 2]))
    state = FlightState(np.column_stack([xy, [120.0, 120.0]]), heading, np.full(2, 25.0),
                        np.zeros(2))  # fmt: skip
    laps = 3 * loop.length_m / speed
    path = loop_path(loop, _situation(state), PlanConfig(n_uavs=2, t_opt_s=laps), sim)
    _, log = follow(state, path, laps, AIRCRAFT, wind_xy=sim.wind_xy)
    assert _stadium_distance(log.xyz[..., :2], np.zeros(2), rho, 300.0).max() <= 1.5
    assert log.airspeed_mps.min() >= AIRCRAFT.v_min and log.airspeed_mps.max() <= AIRCRAFT.v_max
    with pytest.raises(InputError, match="winds up to 5 m/s"):
        loop_flight(SimConfig(wind_xy=(5.5, 0.0), aircraft=AIRCRAFT), 100.0)


def test_the_fleet_joins_a_loop_at_the_slots_nearest_it():
    """A UAV on a racetrack flying along it joins where it is (to the 720 candidates'
    resolution). One 100 m north of the north straight (y = 100, flown westwards) flying
    east: the nearest slot there costs 100 m + r_turn * pi = 414 m, the slot on the south
    straight (y = -100, flown eastwards) 300 m and no turn: it joins there."""
    loop = Racetrack(np.zeros(2), 100.0, 0.0, np.zeros(1), arc_radius_m=100.0, straight_m=400.0)
    s0 = 0.37 * loop.length_m
    xy, heading, _ = loop.along(np.array([s0]))
    on = FlightState(np.array([[*xy[0], 100.0]]), heading, np.full(1, 25.0), np.zeros(1))
    theta = entry_angle(loop, on, 100.0, (0.0, 0.0))
    assert abs(theta / (2 * np.pi) * loop.length_m - s0) <= loop.length_m / 720
    east = FlightState(np.array([[0.0, 200.0, 100.0]]), np.zeros(1), np.full(1, 25.0),
                       np.zeros(1))  # fmt: skip
    theta = entry_angle(loop, east, 100.0, (0.0, 0.0))
    joined, direction, _ = loop.along(np.array([theta / (2 * np.pi) * loop.length_m]))
    np.testing.assert_allclose(joined[0], [0.0, -100.0], atol=loop.length_m / 720)
    assert abs(_wrap(direction[0])) < 1e-9


def test_centred_loop_lies_along_the_motion_at_the_coarse_grids_first_size():
    """``centred`` with a racetrack: centred on the target, major axis along the observed
    velocity (mod pi), turns at the limit and straights of H - r_turn = 300 - 100 m (the
    half-length limit H: twice the 150 m radius), UAVs half a lap apart."""
    world = World.from_geodataframe(
        gpd.GeoDataFrame(
            {"height_m": [10.0]},
            geometry=box_polygons(np.array([[900.0, 900.0, 920.0, 920.0]])),
            crs=DEFAULT_CRS,
        )  # fmt: skip
    )
    cfg = PlanConfig(n_uavs=2, shape="racetrack", altitude_m=120.0)
    loop = centred_loop(world, ORIGIN, np.array([-3.0, -3.0]), cfg)
    assert isinstance(loop, Racetrack)
    np.testing.assert_allclose(loop.centre_xy, ORIGIN)
    assert loop.orientation_rad == pytest.approx(np.pi / 4)  # -135 deg mod 180
    assert (loop.arc_radius_m, loop.straight_m) == (100.0, 200.0)
    assert loop.half_length_m == 200.0
    np.testing.assert_allclose(loop.phases_rad, [0.0, np.pi])


# ------------------------------------------------------------------ shaped closed-loop missions
def _blocks() -> World:
    boxes = np.array(
        [[x, y, x + 60.0, y + 60.0, 30.0 + (i % 4) * 12] for i, (x, y) in
         enumerate((x, y) for x in range(-400, 400, 80) for y in range(-400, 400, 80))]
    )  # fmt: skip
    gdf = gpd.GeoDataFrame(
        {"height_m": boxes[:, 4]}, geometry=box_polygons(boxes[:, :4]), crs=DEFAULT_CRS
    )
    return World.from_geodataframe(gdf, coverage=whole_map())


WIND = np.array([3.0, -2.0])


@pytest.fixture(scope="module")
def shaped_mission():
    """60 s over a grid of blocks in a 3.6 m/s wind: centred with a racetrack (its loop moves
    and turns with the target at every replan) and global with the best shape."""
    world = _blocks()
    track = TargetTrack.at_speed(
        ORIGIN + np.array([[-370.0, -10.0], [10.0, -10.0], [10.0, 300.0]]), 12.0
    )
    cfg = PlanConfig(n_uavs=2, target_speed_mps=12.0, sensor=Sensor(max_range_m=300.0),
                     n_ground=100, n_theta=24, altitude_m=120.0)  # fmt: skip
    sim = SimConfig(duration_s=60.0, dt_s=0.25, substeps=1, wind_xy=tuple(WIND))
    centred = simulate(world, track, cfg.replace(shape="racetrack"), sim, ("centred",))
    shaped = simulate(world, track, cfg.replace(shape="auto", t_opt_s=10.0),
                      SimConfig(duration_s=30.0, dt_s=0.25, substeps=1, wind_xy=tuple(WIND)),
                      ("global",))  # fmt: skip
    return world, centred, shaped


def _check_limits(run, aircraft: FixedWing, dt: float) -> None:
    """Speed and turn radius from the logged positions alone, in the air mass (one exact arc
    per logged step: substeps=1)."""
    air = np.diff(run.uav_xyz, axis=0) - np.array([*WIND, 0.0]) * dt
    horiz = np.linalg.norm(air[..., :2], axis=2)
    assert (horiz / dt).max() <= aircraft.v_max + 1e-9
    x = aircraft.v_max * dt / (2 * aircraft.min_turn_radius_m)
    assert (horiz / dt).min() >= aircraft.v_min * np.sin(x) / x - 1e-9
    heading = np.arctan2(air[..., 1], air[..., 0])
    turn = np.abs(_wrap(np.diff(heading, axis=0)))
    radius = 0.5 * (horiz[1:] + horiz[:-1]) / np.maximum(turn, 1e-12)
    assert radius.min() >= aircraft.min_turn_radius_m * (1 - 1e-3)


def test_shaped_missions_in_wind_keep_the_turn_rate_and_airspeed_limits(shaped_mission):
    """Every replan of centred racetrack is a LoopPath (a new loop each time: the target
    moves); global auto flies loops or circles. From one loop to the next the logged tracks
    keep the limits."""
    _, centred, shaped = shaped_mission
    run = centred.runs["centred"]
    assert all(isinstance(r, LoopPath) and r.loop.kind == "racetrack" for r in run.references)
    assert len({tuple(r.loop.centre_xy.round(3)) for r in run.references}) > 5
    wide = loop_flight(centred.sim_config, 100.0)[1]  # 136.5 m in this wind
    assert all(r.loop.min_radius_of_curvature_m >= wide * (1 - 1e-9) for r in run.references)
    _check_limits(run, centred.sim_config.aircraft, 0.25)
    g = shaped.runs["global"]
    assert g.replan_failures == 0
    assert all(isinstance(r, (LoopPath, Orbit)) for r in g.references)
    loops = [r.loop for r in g.references if isinstance(r, LoopPath)]
    assert loops and all(lp.min_radius_of_curvature_m >= wide * (1 - 1e-9) for lp in loops)
    _check_limits(g, shaped.sim_config.aircraft, 0.25)


def test_each_replan_warm_starts_the_shapes_at_the_last_replans_loops(monkeypatch):
    """global auto hands every replan the previous plan's best loop of each shape."""
    from geotrack.closedloop.strategies import planner_orbits

    calls = []
    inner = planner_orbits.plan

    def recorded(*args, **kwargs):
        p = inner(*args, **kwargs)
        calls.append((kwargs.get("warm_loops"), p.shape_candidates))
        return p

    monkeypatch.setattr(planner_orbits, "plan", recorded)
    track = TargetTrack.at_speed(ORIGIN + np.array([[-100.0, -10.0], [100.0, -10.0]]), 12.0)
    cfg = PlanConfig(n_uavs=2, target_speed_mps=12.0, sensor=Sensor(max_range_m=300.0),
                     n_ground=100, n_theta=24, altitude_m=120.0, shape="auto")  # fmt: skip
    simulate(_blocks(), track, cfg, SimConfig(duration_s=15.0, dt_s=0.25), ("global",))
    assert len(calls) == 3
    assert calls[0][0] == {}  # the first replan searches from scratch
    for (_, before), (warm, _) in zip(calls[:-1], calls[1:], strict=True):
        assert sorted(before) == ["ellipse", "figure-eight", "racetrack"]
        assert warm is before


def test_loop_paths_round_trip_through_tracks_geojson(shaped_mission, tmp_path):
    """tracks.geojson writes each LoopPath as the per-UAV path features (kind "path") with
    the loop's shape fields: read back, they are the reference's positions and loop; the
    report's reader still finds the flown tracks."""
    world, centred, _ = shaped_mission
    files = write_outputs(centred, world, tmp_path / "out")
    doc = json.loads(files["tracks"].read_text())
    run = centred.runs["centred"]
    for t0, ref in zip(run.replan_times_s, run.references, strict=True):
        feats = [f for f in doc["features"] if f["properties"].get("replan_t_s") == t0]
        assert sorted(f["properties"]["vehicle"] for f in feats) == ["planned-uav0",
                                                                     "planned-uav1"]  # fmt: skip
        for f in feats:
            props = f["properties"]
            assert props["kind"] == "path" and props["shape"] == ref.loop.shape_fields()
            i = int(props["vehicle"][len("planned-uav") :])
            xyz = np.asarray(f["geometry"]["coordinates"])
            x, y = world.to_local(xyz[:, 0], xyz[:, 1])
            np.testing.assert_allclose(np.column_stack([x, y]), ref.xyz[:, i, :2], atol=1e-3)
    (flight,) = read_tracks_file(files["tracks"]).flights  # the flown tracks, past the loops
    assert flight.strategy == "centred" and flight.uavs.shape == run.uav_xyz.shape


def test_cli_flies_a_shape_and_warns_once_for_the_strategies_that_ignore_it(tmp_path):
    boxes = np.array([[-150.0, -150.0, -110.0, -110.0, 25.0], [100.0, 60.0, 140.0, 100.0, 35.0]])
    city = write_box_city(tmp_path, boxes, out_crs="EPSG:4326")
    common = ["simulate", "--buildings", str(city), "--n-ground", "100", "--n-theta", "24",
              "--duration", "10", "--uavs", "2", "--altitude", "80", "--json"]  # fmt: skip
    runner = CliRunner()
    res = runner.invoke(cli, [*common, "--shape", "racetrack", "--strategies", "centred,horizon",
                              "--out", str(tmp_path / "a")], catch_exceptions=False)  # fmt: skip
    assert res.exit_code == 0, res.output
    warned = [line for line in res.stderr.splitlines() if "shape" in line]
    assert warned == [
        "geotrack: warning: shape 'racetrack' applies to centred, paper and global only, "
        "not to horizon (they choose their own references)"
    ]
    assert json.loads(res.stdout)["plan_config"]["shape"] == "racetrack"
    res = runner.invoke(cli, [*common, "--shape", "racetrack", "--strategies", "centred",
                              "--out", str(tmp_path / "b")], catch_exceptions=False)  # fmt: skip
    assert res.exit_code == 0 and "warning" not in res.stderr
