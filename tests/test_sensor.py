"""The sensor model against hand geometry, and one sensor through plan, simulate and visibility.

Hand geometry: a target at the origin, 0 m high; a UAV at horizontal
distance ``h`` and height ``z`` is at slant range ``hypot(h, z)`` and
elevation ``atan2(z, h)``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import shapely
from click.testing import CliRunner
from conftest import DEFAULT_ORIGIN, box_world, in_range_by_numpy, write_box_city, write_coverage
from geotrack_cli.main import cli
from pyproj import Transformer

from geotrack import InputError, PlanConfig
from geotrack.experiments.montecarlo import RunSpec
from geotrack.experiments.scenarios import random_scenario
from geotrack.los.costs import ExactLos
from geotrack.los.samples import TargetSamples
from geotrack.los.sensing import seen, seen_probability
from geotrack.maps.raster import visibility_at_points
from geotrack.orbit import Orbit
from geotrack.planner import plan
from geotrack.sensor import Sensor, TargetBounds

TARGET = np.zeros(3)


def test_a_uav_300_m_away_is_unseen_with_a_250_m_range() -> None:
    uavs = np.array([[180.0, 0.0, 240.0], [150.0, 0.0, 200.0], [0.0, 0.0, 250.0]])  # 300, 250, 250
    np.testing.assert_allclose(np.linalg.norm(uavs, axis=1), [300.0, 250.0, 250.0])
    assert Sensor(max_range_m=250.0).in_view(uavs, TARGET).tolist() == [False, True, True]
    assert Sensor().in_view(uavs, TARGET).all()  # no range limit by default


@pytest.mark.parametrize("angle", [10.0, 30.0, 45.0, 60.0, 80.0])
def test_elevation_exactly_at_either_limit_is_in_view(angle: float) -> None:
    h = 200.0
    at = np.array([h, 0.0, h * math.tan(math.radians(angle))])
    above = np.array([h, 0.0, h * math.tan(math.radians(angle + 0.01))])
    below = np.array([h, 0.0, h * math.tan(math.radians(angle - 0.01))])
    low = Sensor(min_elevation_deg=angle)
    high = Sensor(max_elevation_deg=angle)
    assert low.in_view(np.stack([at, above, below]), TARGET).tolist() == [True, True, False]
    assert high.in_view(np.stack([at, above, below]), TARGET).tolist() == [True, False, True]


def test_a_nadir_view_is_out_of_a_gimbal_limited_to_80_degrees() -> None:
    s = Sensor(max_elevation_deg=80.0)
    nadir = np.array([[0.0, 0.0, 120.0]])  # straight above: 90 deg
    slant = np.array([[120.0 / math.tan(math.radians(79.0)), 0.0, 120.0]])  # 79 deg
    assert not s.in_view(nadir, TARGET)[0]
    assert s.in_view(slant, TARGET)[0]
    assert Sensor().in_view(nadir, TARGET)[0]  # the default looks straight down


def test_a_uav_below_the_targets_horizon_is_unseen_unless_the_limit_allows_it() -> None:
    uav = np.array([[100.0, 0.0, -10.0]])  # elevation -5.7 deg
    assert not Sensor().in_view(uav, TARGET)[0]
    assert Sensor(min_elevation_deg=-10.0).in_view(uav, TARGET)[0]


@pytest.mark.parametrize("max_range", [None, 250.0, 250])
def test_one_uav_against_many_targets_answers_as_the_broadcast_test(max_range) -> None:
    # the one-pass path (one UAV, no elevation limits) against the numpy formula, on targets
    # at the range limit (to the last bit: exactly 250 m, and one ulp either side) and NaNs
    rng = np.random.default_rng(7)
    uav = np.array([12.5, -3.25, 140.0])
    d = rng.normal(size=(4000, 3))
    d[:, 2] = -np.abs(d[:, 2])
    d /= np.linalg.norm(d, axis=1)[:, None]
    dist = 250.0 * np.array([1.0, 1.0 + 2e-16, 1.0 - 2e-16, 0.5, 1.5])[rng.integers(0, 5, 4000)]
    targets = uav + d * dist[:, None]
    targets[::97, 2] = uav[2] + 1.0  # above the UAV: below its horizon
    targets[::89, 0] = np.nan
    want = in_range_by_numpy(uav, targets, -1.0 if max_range is None else max_range**2)
    s = Sensor(max_range_m=max_range)
    for u in (uav, uav[None]):
        got = s.in_view(u, targets)
        assert got.shape == (len(targets),)
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(s.in_view(np.broadcast_to(uav, targets.shape), targets), want)
    if max_range is not None:
        assert 0.2 < want.mean() < 0.8  # the limit cuts through the targets


def test_in_view_broadcasts_uavs_against_targets() -> None:
    uavs = np.array([[0.0, 0.0, 100.0], [0.0, 0.0, 300.0]])[:, None, :]  # (2, 1, 3)
    targets = np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0], [400.0, 0.0, 0.0]])[None]  # (1, 3, 3)
    got = Sensor(max_range_m=250.0, max_elevation_deg=80.0).in_view(uavs, targets)
    brute = [
        [
            np.linalg.norm(u - t) <= 250.0
            and math.degrees(math.atan2(u[2] - t[2], math.hypot(*(u - t)[:2]))) <= 80.0
            for t in targets[0]
        ]
        for u in uavs[:, 0]
    ]
    assert got.shape == (2, 3) and got.tolist() == brute


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_range_m": 0.0},
        {"max_range_m": -5.0},
        {"max_range_m": math.inf},
        {"max_range_m": 1.3407807929942597e154},  # its square overflows
        {"min_elevation_deg": 50.0, "max_elevation_deg": 40.0},
        {"max_elevation_deg": 91.0},
        {"min_elevation_deg": math.nan},
    ],
)
def test_impossible_limits_are_input_errors(kwargs: dict) -> None:
    with pytest.raises(InputError):
        Sensor(**kwargs)


def test_exact_los_counts_out_of_view_segments_as_blocked() -> None:
    world = box_world([(300, 300, 310, 310, 10.0)])
    ox, oy = DEFAULT_ORIGIN
    samples = TargetSamples(np.array([[ox, oy, 1.5]]), np.ones(1), "hand")
    uavs = np.array([[ox + 100.0, oy, 101.5], [ox + 10.0, oy, 201.5], [ox + 400.0, oy, 101.5]])
    ev = ExactLos(world, samples, Sensor(max_range_m=300.0, max_elevation_deg=80.0))
    # 45 deg at 141 m: seen; 87 deg: beyond the gimbal; 412 m: beyond the range
    assert ev.evaluate(uavs).blocked[:, 0].tolist() == [False, True, True]


def test_plan_simulate_and_visibility_agree_on_every_line_of_sight() -> None:
    """One sensor, one geometry: the planner's profile, the closed loop's log and the
    visibility map say seen / unseen for the same UAV positions, and so does the hand."""
    ox, oy = DEFAULT_ORIGIN
    # a 60 m slab 40 m north of the target hides the northern waypoints
    world = box_world([(-30, 40, 30, 44, 60.0), (-200, -200, 200, -199, 1.0)])
    sensor = Sensor(max_range_m=210.0, min_elevation_deg=25.0, max_elevation_deg=70.0)
    cfg = PlanConfig(
        radius_m=150.0, altitude_m=100.0, n_theta=24, sensor=sensor, unknown="open", clearance_m=5.0
    )
    target = np.array([ox, oy, 1.5])
    samples = TargetSamples(target[None], np.ones(1), "hand")
    centre = np.array([ox + 60.0, oy])  # off the target: ranges 91-211 m
    orbit = Orbit(centre, 150.0, 100.0)
    wp = orbit.waypoints(24)  # (24, 1, 3)
    # the planner scores the orbit centred at ``centre`` with the target as its one sample
    p = plan(world, centre, cfg, samples=samples)
    np.testing.assert_allclose(p.initial_orbit.waypoints(24), wp)
    planned_seen = p.profile_initial == 0.0
    looped_seen = seen(world, wp, np.repeat(target[None, None], 24, axis=0), sensor)[:, 0]
    mapped_seen = np.array(
        [
            visibility_at_points(world, target[None], wp[k : k + 1], sensor=sensor)[0] == 1.0
            for k in range(24)
        ]
    )
    d = wp[:, 0, :] - target
    elevation = np.degrees(np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])))
    in_view = (np.linalg.norm(d, axis=1) <= 210.0) & (elevation >= 25.0) & (elevation <= 70.0)
    clear = ~world.blocked(wp[:, 0, :], np.repeat(target[None], 24, axis=0))
    hand = in_view & clear
    assert hand.any() and (~hand).any() and (in_view & ~clear).any() and (clear & ~in_view).any()
    assert planned_seen.tolist() == hand.tolist()
    assert looped_seen.tolist() == hand.tolist()
    assert mapped_seen.tolist() == hand.tolist()


def test_all_in_view_is_sure_only_when_every_pair_is_in_view() -> None:
    """The bound against the pairs themselves, on random clouds near and across the limits."""
    rng = np.random.default_rng(7)
    sensors = [
        Sensor(),
        Sensor(max_range_m=300.0),
        Sensor(max_range_m=260.0, min_elevation_deg=20.0, max_elevation_deg=80.0),
        Sensor(min_elevation_deg=-5.0, max_elevation_deg=60.0),
    ]
    sure = 0
    for _ in range(300):
        targets = np.column_stack([rng.normal(0, 40, (50, 2)), rng.uniform(0, 20, 50)])
        r, z = rng.uniform(50, 300), rng.uniform(-30, 250)
        th = rng.uniform(0, 2 * np.pi, 20)
        uavs = np.column_stack([r * np.cos(th), r * np.sin(th), np.full(20, z)])
        for s in sensors:
            every = s.in_view(uavs[:, None, :], targets[None]).all()
            if s.all_in_view(uavs, targets):
                assert every
                sure += 1
    assert sure > 100  # the bound does decide often


def test_target_bounds_contain_every_pairs_distance_and_height_difference() -> None:
    """TargetBounds.offsets bounds the horizontal distance and the height difference of
    every UAV-target pair (brute force), and is tight for one target."""
    rng = np.random.default_rng(21)
    for _ in range(50):
        targets = np.column_stack([rng.normal(0, 40, (30, 2)), rng.uniform(0, 20, 30)])
        uavs = np.column_stack([rng.uniform(-300, 300, (7, 2)), rng.uniform(-30, 200, 7)])
        h_min, h_max, dz_min, dz_max = TargetBounds.of(targets).offsets(uavs)
        d = uavs[:, None, :] - targets[None]
        h = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
        assert h_min <= h.min() + 1e-9 and h.max() <= h_max + 1e-9
        assert dz_min == pytest.approx(d[..., 2].min()) and dz_max == pytest.approx(d[..., 2].max())
    one = TargetBounds.of([[3.0, 4.0, 1.0]]).offsets([[0.0, 0.0, 11.0]])
    assert one == pytest.approx((5.0, 5.0, 10.0, 10.0))


def test_the_global_method_trades_altitude_and_radius_against_the_range() -> None:
    """An open map, a 190 m range: from 150 m up on a 150 m circle every target is
    211 m away (unseen); the global method may fly lower (altitude_range_m) or tighter
    (radius_range_m) within the user's bounds, and does; the initial orbit stays."""
    world = box_world([(400, 400, 405, 405, 3.0)])
    cfg = PlanConfig(
        method="global", altitude_m=150.0, radius_m=150.0, n_ground=200, n_theta=36,
        t_opt_s=1.0, target_speed_mps=5.0, clearance_m=10.0, sensor=Sensor(max_range_m=190.0),
    )  # fmt: skip
    target = np.array(DEFAULT_ORIGIN)
    low = plan(world, target, cfg.replace(altitude_range_m=(60.0, 150.0)))
    assert (
        low.visibility_initial == pytest.approx(0.0, abs=1e-12) and low.visibility_optimised > 0.9
    )
    assert 60.0 <= low.altitude_m <= math.sqrt(190.0**2 - 150.0**2) + 1.5 + 5.0
    assert low.radius_m == 150.0 and low.to_dict()["initial_orbit"]["altitude_m"] == 150.0
    tight = plan(world, target, cfg.replace(radius_range_m=(80.0, 150.0), turn_radius_m=80.0))
    assert tight.visibility_optimised > 0.9 and 80.0 <= tight.radius_m <= 150.0
    assert tight.radius_m <= math.sqrt(190.0**2 - 148.5**2) + 5.0 and tight.altitude_m == 150.0
    # no range limit: nothing to gain, nothing moves
    free = plan(world, target, cfg.replace(sensor=Sensor(), altitude_range_m=(60.0, 150.0)))
    assert free.visibility_optimised == pytest.approx(1.0) == free.visibility_initial
    assert free.altitude_m == 150.0 and free.extra["centre_shift_m"] == 0.0


def test_the_sensor_options_reach_plan_json_metrics_json_and_the_monte_carlo(tmp_path) -> None:
    city = write_box_city(tmp_path, np.array([[30, 30, 50, 60, 20.0], [-60, -40, -40, -20, 15.0]]))
    known = write_coverage(tmp_path)
    lon, lat = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True).transform(
        *DEFAULT_ORIGIN
    )
    common = ["--buildings", city, "--coverage", known, "--target", f"{lon!r},{lat!r}",
              "--n-ground", "100", "--n-theta", "12", "--max-range", "300",
              "--min-elevation", "10", "--max-elevation", "85"]  # fmt: skip
    runner = CliRunner()
    res = runner.invoke(cli, [str(a) for a in ["plan", *common, "--method", "global",
                                               "--radius-range", "100,150", "--altitude-range",
                                               "80,120", "--out", tmp_path / "p"]])  # fmt: skip
    assert res.exit_code == 0, res.output
    limits = {"max_range_m": 300.0, "min_elevation_deg": 10.0, "max_elevation_deg": 85.0}
    doc = json.loads((tmp_path / "p" / "plan.json").read_text())
    assert doc["sensor"] == limits and doc["config"]["sensor"] == limits
    assert doc["config"]["max_range_m"] == 300.0  # the key plan.json had before the sensor
    assert doc["config"]["radius_range_m"] == [100.0, 150.0]
    assert doc["config"]["altitude_range_m"] == [80.0, 120.0]
    assert "sensor   range 300 m, elevation 10-85°" in res.output
    sim = runner.invoke(cli, [str(a) for a in ["simulate", *common, "--duration", "5",
                                               "--strategies", "centred",
                                               "--out", tmp_path / "s"]])  # fmt: skip
    assert sim.exit_code == 0, sim.output
    assert json.loads((tmp_path / "s" / "metrics.json").read_text())["sensor"] == limits
    bad = runner.invoke(cli, [str(a) for a in ["plan", *common, "--min-elevation", "86",
                                               "--out", tmp_path / "b"]])  # fmt: skip
    assert bad.exit_code == 2
    assert "--min-elevation <= --max-elevation" in bad.output.strip().splitlines()[-1]
    spec = RunSpec(n_scenarios=1, config={"max_range_m": 400.0, "n_ground": 100})
    cfg = spec.plan_config(random_scenario(0, 0).config, method="global")
    assert cfg.sensor == Sensor(max_range_m=400.0) and cfg.n_ground == 100
    assert cfg.method == "global"


def test_plan_config_read_back_from_its_dict() -> None:
    config = PlanConfig(
        n_uavs=2, unknown="open", radius_range_m=(100.0, 150.0),
        sensor=Sensor(max_range_m=300.0, min_elevation_deg=10.0, max_elevation_deg=85.0),
    )  # fmt: skip
    as_json = json.loads(json.dumps(config.to_dict()))  # lists for tuples, a dict for the sensor
    assert PlanConfig.from_dict(as_json) == config
    assert config.options()["sensor"] is config.sensor and "roads" not in config.options()
    before_the_sensor = {k: v for k, v in as_json.items() if k != "sensor"}
    assert PlanConfig.from_dict(before_the_sensor).sensor == Sensor(max_range_m=300.0)
    with pytest.raises(ValueError, match="planner option.s. zoom unknown"):
        PlanConfig.from_dict({**as_json, "zoom": 2})
    with pytest.raises(InputError, match="max_range_m must be finite and > 0 and <= 100000"):
        PlanConfig.from_dict({**as_json, "sensor": {"max_range_m": -1.0}})


def test_the_closed_loops_sensing_applies_the_sensor_and_the_coverage() -> None:
    world = box_world([(-300, -300, -299, -299, 1.0)])  # open ground, known where given
    target = np.array([*DEFAULT_ORIGIN, 0.0])
    uavs = target + np.array([[0.0, 0.0, 200.0], [150.0, 0.0, 200.0], [300.0, 0.0, 100.0]])
    # nadir (90 deg), 53.1 deg at 250 m, 18.4 deg at 316 m
    sensor = Sensor(max_range_m=300.0, max_elevation_deg=80.0)
    assert seen(world, uavs, target, sensor).tolist() == [False, True, False]
    assert seen_probability(world, uavs, target, sensor).tolist() == [0.0, 1.0, 0.0]
    assert seen(world, uavs, target).all()  # Sensor(): any range, straight down allowed
    # a coverage that ends 100 m east of the target: the 150 m UAV's line is unknown
    known = shapely.box(DEFAULT_ORIGIN[0] - 500, DEFAULT_ORIGIN[1] - 500, DEFAULT_ORIGIN[0] + 100,
                        DEFAULT_ORIGIN[1] + 500)  # fmt: skip
    part = box_world([(-300, -300, -299, -299, 1.0)], coverage=known)
    assert seen(part, uavs, target).tolist() == [True, False, False]
    assert seen(part, uavs, target, unknown="open").all()


def test_in_view_pairs_equals_in_view() -> None:
    """The compiled pairs form of the sensor's limits equals the broadcast numpy one (a NaN
    coordinate included: not in view), with a range limit, without, with elevation limits."""
    rng = np.random.default_rng(5)
    uav = rng.uniform(-100, 400, (97, 3))
    uav[::9, 2] = np.nan
    targets = rng.uniform(0, 50, (61, 3))
    for sensor in (Sensor(max_range_m=300.0), Sensor(), Sensor(200.0, min_elevation_deg=20)):
        want = sensor.in_view(uav[:, None, :], targets[None])
        assert np.array_equal(sensor.in_view_pairs(uav, targets), want)
        assert 0 < want.mean() < 1
