"""Blocked fractions and costs (eq. 11, 23, joint) against geometry worked out by
hand and brute-force sums; the approximate LOS against the exact one."""

from __future__ import annotations

import itertools

import geopandas as gpd
import numpy as np
import pytest
import shapely
from conftest import whole_map
from shapely import box

from geotrack.config import PlanConfig
from geotrack.los.costs import (
    ApproxLos,
    Eq23Cost,
    ExactLos,
    JointCost,
    LosEval,
    arc_length,
    orbit_cost,
)
from geotrack.los.samples import TargetSamples, sample_roofs, sample_target
from geotrack.sensor import Sensor
from geotrack.world import World

CRS = "EPSG:32633"
ORIGIN = np.array([500_000.0, 4_500_000.0, 0.0])


def make_world(boxes, heights) -> World:
    polys = [shapely.affinity.translate(box(*b), *ORIGIN[:2]) for b in boxes]
    gdf = gpd.GeoDataFrame({"height_m": heights}, geometry=polys, crs=CRS)
    return World.from_geodataframe(gdf, coverage=whole_map())


def orbit(k: int, r: float, z: float) -> np.ndarray:
    th = 2 * np.pi * np.arange(k) / k
    return ORIGIN + np.column_stack([r * np.cos(th), r * np.sin(th), np.full(k, z)])


def wall_blocked_by_hand(uav: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Wall x in [20, 22] (local), 50 m tall, infinite in y: the segment g -> u
    (u east of the wall, g west of it) is blocked when it is below 50 m at x = 20."""
    u = uav[:, None, :] - ORIGIN
    p = g[None, :, :] - ORIGIN
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (20.0 - p[..., 0]) / (u[..., 0] - p[..., 0])
        z = p[..., 2] + t * (u[..., 2] - p[..., 2])
    return (u[..., 0] > 20.0) & (z < 50.0)


def test_exact_cost_of_one_wall_by_hand():
    w = make_world([(20, -500, 22, 500)], [50.0])
    gx, gy = np.meshgrid([-50.0, 0.0, 10.0], np.linspace(-40, 40, 9))
    g = ORIGIN + np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 1.5)])
    samples = TargetSamples(g, np.full(len(g), 1 / len(g)), "paper")
    uav = orbit(36, 150.0, 100.0)
    ev = ExactLos(w, samples).evaluate(uav)
    hand = wall_blocked_by_hand(uav, g)
    assert hand.any() and not hand.all()
    np.testing.assert_array_equal(ev.blocked, hand)
    np.testing.assert_allclose(ev.fractions, hand.mean(axis=1))
    cost = orbit_cost(ev.fractions, 150.0)
    assert cost == pytest.approx(hand.mean(axis=1).sum() * 2 * np.pi * 150 / 36)
    # the waypoint due east (x = 150) sees x = -50 over the wall? z(20) = 1.5 + 70/200*98.5
    assert ev.blocked[0, 0] == (1.5 + 70 / 200 * 98.5 < 50)


def test_max_range_blocks_long_segments():
    w = make_world([(300, 300, 310, 310)], [10.0])
    g = ORIGIN + np.array([[0.0, 0.0, 1.5], [100.0, 0.0, 1.5]])
    samples = TargetSamples(g, np.array([0.5, 0.5]), "paper")
    uav = ORIGIN + np.array([[150.0, 0.0, 100.0]])
    d = np.linalg.norm(uav - g, axis=1)  # 180.3 and 111.8 m
    ev = ExactLos(w, samples, Sensor(max_range_m=150.0)).evaluate(uav)
    np.testing.assert_array_equal(ev.blocked[0], d > 150.0)


def test_orbit_cost_limits():
    assert orbit_cost(np.ones(72), 150.0) == pytest.approx(2 * np.pi * 150)
    assert orbit_cost(np.zeros(72), 150.0) == 0.0
    assert arc_length(150.0, 72) == pytest.approx(2 * np.pi * 150 / 72)


def brute_eq23(f: np.ndarray, s) -> float:
    k = len(f)
    return sum(min(f[(i + si) % k] for si in s) for i in range(k))


def brute_joint(b: np.ndarray, w: np.ndarray, s) -> float:
    k, n = b.shape
    return sum(w[j] * all(b[(i + si) % k, j] for si in s) for i in range(k) for j in range(n))


def test_eq23_and_joint_costs_against_brute_force_sums():
    rng = np.random.default_rng(0)
    k, n = 10, 7
    b = rng.random((k, n)) < 0.5
    w = rng.random(n)
    w /= w.sum()
    f = LosEval(b, w).fractions
    eq, jo = Eq23Cost(f), JointCost(b, w)
    shifts = np.array(list(itertools.product(range(k), repeat=3)))
    np.testing.assert_allclose(eq.cost(shifts), [brute_eq23(f, s) for s in shifts])
    np.testing.assert_allclose(jo.cost(shifts), [brute_joint(b, w, s) for s in shifts])
    for i in range(3):
        base = np.array([2, 5, 7])
        trial = np.repeat(base[None], k, 0)
        trial[:, i] = np.arange(k)
        np.testing.assert_allclose(eq.response(base, i), eq.cost(trial))
        np.testing.assert_allclose(jo.response(base, i), jo.cost(trial))
    # eq. 23 is never below the joint cost; equal for one UAV
    assert np.all(jo.cost(shifts) <= eq.cost(shifts) + 1e-12)
    np.testing.assert_allclose(eq.cost(np.zeros((1, 1), int)), jo.cost(np.zeros((1, 1), int)))


def test_approx_los_rule_by_hand():
    # One roof point at (50, 0, 40); ground points at the origin, UAV at (100, 0, 100).
    # The segment is at z = 1.5 + 0.5 * 98.5 = 50.75 above x = 50: clear; a 60 m roof
    # point blocks; one 3 m off the segment's track blocks only with d_near > 3.
    from geotrack.los.samples import RoofSamples

    g = TargetSamples(ORIGIN + np.array([[0.0, 0.0, 1.5]]), np.array([1.0]), "paper")
    uav = ORIGIN + np.array([[100.0, 0.0, 100.0]])

    def blocked(roof_xyz, d_near):
        roofs = RoofSamples(ORIGIN + np.array([roof_xyz]), np.zeros(1, int), 0.0, 1.0)
        los = ApproxLos(g, roofs, 1, 1, np.random.default_rng(0), d_near_m=d_near)
        return bool(los.evaluate(uav).blocked[0, 0])

    assert not blocked([50.0, 0.0, 40.0], 1.0)
    assert blocked([50.0, 0.0, 60.0], 1.0)
    assert not blocked([50.0, 3.0, 60.0], 2.0)
    assert blocked([50.0, 3.0, 60.0], 4.0)
    assert not blocked([120.0, 0.0, 200.0], 1.0)  # beyond the UAV (t > 1)
    assert not blocked([-10.0, 0.0, 200.0], 1.0)  # behind the target (t < 0)


def test_approx_agrees_with_exact_on_a_block():
    # A 40 m thick, 50 m tall block east of the target. Documented tolerance:
    # per-waypoint blocked fractions within 0.12 on average (ñ_g = 200, ñ_b = 400).
    w = make_world([(20, -300, 60, 300)], [50.0])
    cfg = PlanConfig(n_ground=1000, n_roof=4000, radius_m=150.0)
    rng = np.random.default_rng(3)
    samples = sample_target(w, ORIGIN[:2], cfg, rng)
    roofs = sample_roofs(w, ORIGIN[:2], cfg, 100.0, rng)
    uav = orbit(72, 150.0, 100.0)
    exact = ExactLos(w, samples).evaluate(uav).fractions
    approx = ApproxLos(samples, roofs, 200, 400, rng).evaluate(uav).fractions
    assert exact.max() > 0.3
    assert np.abs(exact - approx).mean() < 0.12
    assert abs(exact.sum() - approx.sum()) / exact.sum() < 0.2
