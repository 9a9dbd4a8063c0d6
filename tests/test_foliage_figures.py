"""Beer–Lambert foliage in the figures: expected costs, maps, and drawn closed-loop outcomes."""

from __future__ import annotations

import itertools
import math

import geopandas as gpd
import numpy as np
import pytest
import shapely
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, whole_map, write_dem

from geotrack.config import PlanConfig
from geotrack.los.costs import ExactLos, JointCost
from geotrack.los.samples import TargetSamples
from geotrack.los.seen_rule import SeenRule
from geotrack.los.sensing import seen
from geotrack.maps.raster import visibility_at_points
from geotrack.orbit import Orbit
from geotrack.planner import plan
from geotrack.sensor import Sensor
from geotrack.world import World

OX, OY = DEFAULT_ORIGIN
K = 0.3


@pytest.fixture(scope="module")
def grove(tmp_path_factory):
    """A flat square with a ring of 16 trees (12 m tall, 8 m crowns) 30 m around the target."""
    d = tmp_path_factory.mktemp("grove")
    dem = write_dem(d, lambda x, y: 0.0 * x + 0.0 * y, (-400, -400, 400, 400), res=10.0)
    angle = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    pts = shapely.points(OX + 30 * np.cos(angle), OY + 30 * np.sin(angle))
    trees = d / "trees.geojson"
    gpd.GeoDataFrame({"height": [12.0] * 16, "diameter_crown": [8.0] * 16}, geometry=pts,
                     crs=DEFAULT_CRS).to_file(trees)  # fmt: skip
    known = whole_map()  # nothing but the trees on the square: known to be empty around
    return {
        "none": World.from_files(dem=dem, coverage=known),
        "opaque": World.from_files(dem=dem, vegetation=trees, coverage=known),
        "k": World.from_files(dem=dem, vegetation=trees, foliage=K, coverage=known),
    }


def test_exact_los_gives_blocking_probabilities(grove):
    world = grove["k"]
    assert world.beer_lambert and not grove["opaque"].beer_lambert
    rng = np.random.default_rng(0)
    r = rng.uniform(0, 25, 200)
    th = rng.uniform(0, 2 * np.pi, 200)
    samples = np.column_stack([OX + r * np.cos(th), OY + r * np.sin(th), np.full(200, 1.5)])
    uav = np.array([[OX + 150.0, OY, 40.0], [OX, OY - 120.0, 30.0]])
    ts = TargetSamples(samples, np.full(200, 1 / 200), "test")
    ev = ExactLos(world, ts).evaluate(uav)
    assert ev.blocked.dtype == float
    a = np.repeat(uav, 200, axis=0)
    b = np.tile(samples, (2, 1))
    expected = 1.0 - np.exp(-K * world.canopy_length(a, b)).reshape(2, 200)
    np.testing.assert_allclose(ev.blocked, expected, atol=1e-12)
    assert 0.0 < ev.blocked.mean() < 1.0 and (ev.blocked > 0).any()
    # Range limit: too far counts as blocked for sure.
    far = ExactLos(world, ts, Sensor(max_range_m=130.0)).evaluate(uav)
    too_far = np.linalg.norm(uav[:, None] - samples[None], axis=2) > 130.0
    assert too_far.any() and (~too_far).any()
    np.testing.assert_array_equal(far.blocked[too_far], 1.0)
    np.testing.assert_allclose(far.blocked[~too_far], ev.blocked[~too_far])


def test_the_rules_pair_and_segment_forms_agree_through_foliage(grove):
    """Through Beer–Lambert crowns the pairs form (rays from the targets) and the segment
    form (rays from the UAVs) give the same probabilities, exp(-K L) of the chords, and
    the draws of :meth:`SeenRule.seen` follow them."""
    world = grove["k"]
    rng = np.random.default_rng(2)
    th = rng.uniform(0, 2 * np.pi, 60)
    targets = np.column_stack([OX + 20 * np.cos(th), OY + 20 * np.sin(th), np.full(60, 1.5)])
    uav = np.array([[OX + 45.0, OY, 6.0], [OX, OY - 50.0, 9.0], [OX, OY, 80.0]])
    rule = SeenRule(world, Sensor(max_range_m=60.0))
    pairs = rule.pairs(uav, targets).seen
    assert pairs.dtype == float and 0 < pairs.mean() < 1 and (pairs == 0).any()
    segments = rule.probability(uav[:, None, :], targets[None])
    np.testing.assert_allclose(segments, pairs, rtol=1e-12, atol=0)
    a, b = np.repeat(uav, 60, axis=0), np.tile(targets, (3, 1))
    chords = np.exp(-K * world.canopy_length(a, b)).reshape(3, 60)
    in_range = np.linalg.norm(uav[:, None] - targets[None], axis=2) <= 60.0
    np.testing.assert_allclose(pairs, np.where(in_range, chords, 0.0), rtol=1e-12)
    draws = np.stack([rule.seen(uav[:, None], targets[None], np.random.default_rng(s))
                      for s in range(400)])  # fmt: skip
    assert np.abs(draws.mean(axis=0) - pairs).max() < 5 * 0.5 / math.sqrt(400)
    assert not draws[:, pairs == 0].any()


def test_joint_cost_of_probabilities_against_brute_force():
    rng = np.random.default_rng(1)
    k, n = 12, 7
    blocked = rng.uniform(0, 1, (k, n))
    w = rng.dirichlet(np.ones(n))
    cost = JointCost(blocked, w)
    shifts = np.array(list(itertools.product(range(k), repeat=2)))
    brute = [
        sum(w[j] * blocked[(q + s0) % k, j] * blocked[(q + s1) % k, j]
            for q in range(k) for j in range(n))
        for s0, s1 in shifts
    ]  # fmt: skip
    np.testing.assert_allclose(cost.cost(shifts), brute, rtol=1e-12)
    np.testing.assert_allclose(cost.response(np.array([0, 3]), 1), brute[:k], rtol=1e-9)


def test_plan_visibility_is_an_expected_value_between_opaque_and_no_trees(grove):
    config = PlanConfig(
        n_uavs=1, radius_m=120.0, altitude_m=25.0, n_ground=300, clearance_m=5.0, seed=3
    )
    seen = {name: plan(w, (OX, OY), config).visibility_initial for name, w in grove.items()}
    assert seen["opaque"] < seen["k"] < seen["none"]
    # The map at the target agrees with the plan's model.
    wp = Orbit((OX, OY), 120.0, 25.0, (0.0,)).waypoints(36)
    point = np.array([[OX + 5.0, OY, 1.5]])
    maps = {name: visibility_at_points(w, point, wp)[0] for name, w in grove.items()}
    assert maps["opaque"] <= maps["k"] <= maps["none"] == 1.0
    assert 0.0 < maps["k"] < 1.0


def test_closed_loop_draws_the_outcome_with_the_right_frequency(grove):
    world = grove["k"]
    steps = 4000
    uav = np.tile([[[OX + 100.0, OY, 6.0]]], (steps, 1, 1))  # level with the crowns
    tgt = np.tile([[OX, OY, 6.0]], (steps, 1))
    p = world.seen_probability(uav[:1, 0], tgt[:1])[0]
    # Crown centred 7 m up (2 m trunk, 12 m tall), semi-axes 4 m and 5 m: at 6 m the
    # chord is 8 sqrt(1 - (1/5)^2).
    assert p == pytest.approx(math.exp(-K * 8.0 * math.sqrt(0.96)), rel=1e-9)
    drawn = seen(world, uav, tgt[:, None, :], rng=np.random.default_rng(5))[:, 0]
    sd = math.sqrt(p * (1 - p) / steps)
    assert abs(drawn.mean() - p) < 4 * sd
    again = seen(world, uav, tgt[:, None, :], rng=np.random.default_rng(5))[:, 0]
    np.testing.assert_array_equal(drawn, again)  # the run's seed decides
    with pytest.raises(ValueError, match="needs an rng"):
        seen(world, uav, tgt[:, None, :])
    assert seen(grove["opaque"], uav[:3], tgt[:3, None]).tolist() == [[False]] * 3
