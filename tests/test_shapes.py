"""Loiter shapes (geotrack.planner.shapes) and their optimisation (geotrack.planner.shape_search).

Expected values are computed independently of the code under test: curvature
and heading by finite differences of the positions, lengths by closed forms
(the ellipse's by scipy's complete elliptic integral), phases and speeds by
measuring distances along a dense polyline of the shape, clearance by a dense
``world.clearance`` sweep, and a plan's visibility by ray casting every UAV's
waypoint (not the planner's shifted joint cost).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import shapely
from conftest import DEFAULT_ORIGIN, box_world
from golden import GOLDEN
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import ellipe

import geotrack
from geotrack.closedloop.references import FlightPath
from geotrack.config import PlanConfig
from geotrack.errors import InfeasibleError, InputError
from geotrack.export.plan_json import FORMAT_VERSION, check_plan_document
from geotrack.los.costs import ExactLos
from geotrack.los.samples import TargetSamples
from geotrack.orbit import Orbit
from geotrack.planner.problem import OrbitProblem
from geotrack.planner.shape_search import ShapeBounds, ShapeProblem, loop_parameters
from geotrack.planner.shapes import (
    Circle,
    Ellipse,
    FigureEight,
    Racetrack,
    loop_from_plan_document,
)

E0, N0 = DEFAULT_ORIGIN
CENTRE = np.array([E0 + 30.0, N0 - 20.0])
SHAPES = {
    "circle": Circle(Orbit(CENTRE, 120.0, 150.0)),
    "ellipse": Ellipse(CENTRE, 150.0, 0.7, semi_major_m=260.0, semi_minor_m=170.0),
    "racetrack": Racetrack(CENTRE, 150.0, -0.4, arc_radius_m=110.0, straight_m=230.0),
    "figure-eight": FigureEight(CENTRE, 150.0, 2.0, lobe_radius_m=100.0, major_radius_m=290.0),
}


def numerical(loop, s: np.ndarray, h: float = 0.5):
    """Heading and signed curvature at arc lengths ``s`` by central differences of positions."""
    p0, p1, p2 = (loop.along(s + d)[0] for d in (-h, 0.0, h))
    d1 = (p2 - p0) / (2 * h)
    d2 = (p2 - 2 * p1 + p0) / (h * h)
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    return np.arctan2(d1[:, 1], d1[:, 0]), cross / np.hypot(*d1.T) ** 3, np.hypot(*d1.T)


@pytest.mark.parametrize("kind", sorted(SHAPES))
def test_curvature_and_heading_match_finite_differences_and_respect_the_turn_radius(kind):
    loop = SHAPES[kind]
    s = np.linspace(0.0, loop.length_m, 4001)[:-1]
    _, heading, curvature = loop.along(s)
    num_heading, num_curvature, speed = numerical(loop, s)
    np.testing.assert_allclose(speed, 1.0, atol=1e-5)  # parametrised by arc length
    # away from the joints of lines and arcs (the analytic curvature jumps there)
    smooth = np.ones(len(s), dtype=bool)
    if kind in ("racetrack", "figure-eight"):  # lines and arcs: constant on each piece
        smooth = (loop.along(s - 1.0)[2] == curvature) & (loop.along(s + 1.0)[2] == curvature)
        assert 0.9 < smooth.mean() < 1.0
    np.testing.assert_allclose(np.cos(heading - num_heading)[smooth], 1.0, atol=1e-8)
    np.testing.assert_allclose(num_curvature[smooth], curvature[smooth], atol=2e-6)
    # flyable: nowhere more curved than the tightest turn, measured numerically too
    tightest = loop.min_radius_of_curvature_m
    assert np.abs(curvature).max() <= 1.0 / tightest * (1 + 1e-12)
    assert np.abs(num_curvature).max() <= 1.0 / tightest * (1 + 1e-4)
    assert np.abs(num_curvature).max() >= 1.0 / tightest * (1 - 1e-3)  # and it is reached
    loop.check_flyable(tightest)
    with pytest.raises(InputError, match="cannot fly it"):
        loop.check_flyable(tightest * 1.01)


def test_lengths_and_extents_by_closed_forms():
    a, b = 260.0, 170.0
    assert SHAPES["ellipse"].length_m == pytest.approx(4 * a * ellipe(1 - (b / a) ** 2), rel=1e-12)
    assert SHAPES["ellipse"].min_radius_of_curvature_m == pytest.approx(b * b / a)
    assert SHAPES["racetrack"].length_m == pytest.approx(2 * np.pi * 110 + 2 * 230)
    rho, d = 100.0, 190.0
    alpha = math.acos(rho / d)
    eight = 2 * rho * (2 * np.pi - 2 * alpha) + 4 * math.sqrt(d * d - rho * rho)
    assert SHAPES["figure-eight"].length_m == pytest.approx(eight)
    for loop in SHAPES.values():
        xy = loop.along(np.linspace(0, loop.length_m, 20001))[0]
        reach = np.hypot(*(xy - loop.centre_xy).T)
        assert reach.max() == pytest.approx(loop.half_length_m, rel=1e-6)
        np.testing.assert_allclose(xy[0], xy[-1], atol=1e-6)  # closed


def test_the_figure_eight_crosses_itself_at_its_centre():
    loop = SHAPES["figure-eight"]
    for theta in (np.pi / 2, 3 * np.pi / 2):
        np.testing.assert_allclose(loop.uav_positions(theta)[0, :2], CENTRE, atol=1e-9)
    # the positive lobe counter-clockwise, the other clockwise
    curv = loop.along(np.linspace(0, loop.length_m, 1000, endpoint=False))[2]
    assert curv.max() == pytest.approx(0.01) and curv.min() == pytest.approx(-0.01)


def arc_offsets(loop, points: np.ndarray) -> np.ndarray:
    """Arc length (m) from the loop's start of each point, on a dense polyline (±0.05 m)."""
    s = np.linspace(0.0, loop.length_m, 40001)
    dense = loop.along(s)[0]
    return s[[int(np.argmin(np.hypot(*(dense - p).T))) for p in points]]


@pytest.mark.parametrize("kind", ["ellipse", "racetrack", "figure-eight"])
def test_uavs_are_phased_by_arc_length_and_fly_at_the_airspeed(kind):
    phases = np.radians([0.0, 100.0, 250.0])
    loop = SHAPES[kind].replace(phases_rad=phases)
    L = loop.length_m
    theta0 = 0.3
    offsets = arc_offsets(loop, loop.uav_positions(theta0)[:, :2])
    gaps = np.mod(offsets - offsets[0], L)
    np.testing.assert_allclose(gaps, np.degrees(phases) / 360.0 * L, atol=0.2)
    times, xyz = loop.to_path(10.0, 30.0, 25.0, 0.5, theta0)
    path = FlightPath(times, xyz)  # the shared free-form reference accepts it
    assert path.n_uavs == 3 and times[0] == 10.0 and len(times) == 61
    np.testing.assert_allclose(xyz[0], loop.uav_positions(theta0))
    assert np.all(xyz[..., 2] == 150.0)
    flown = arc_offsets(loop, xyz[::10, 0, :2])
    np.testing.assert_allclose(np.mod(np.diff(flown), L), 25.0 * 5.0, atol=0.2)  # 25 m/s
    later = arc_offsets(loop, xyz[-1, :, :2])
    np.testing.assert_allclose(np.mod(later - later[0], L), gaps, atol=0.3)  # phases kept


def test_a_circle_is_its_orbit_bit_for_bit():
    orbit = Orbit(CENTRE, 120.0, 150.0, np.radians([0.0, 137.0]))
    circle = Circle(orbit)
    assert np.array_equal(circle.waypoints(36), orbit.waypoints(36))
    assert np.array_equal(circle.outline(91, 0.3), orbit.outline(91, 0.3))
    quarter = circle.along(np.array([0.0, 120.0 * np.pi / 2]))[0]
    np.testing.assert_allclose(quarter, [CENTRE + [120.0, 0.0], CENTRE + [0.0, 120.0]], atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    kind=st.sampled_from(["ellipse", "racetrack", "figure-eight"]),
    x=st.lists(st.floats(-1e4, 1e4), min_size=5, max_size=5),
    half=st.floats(200.0, 900.0),
)
def test_projected_parameters_make_flyable_loops_within_the_bounds(kind, x, half):
    bounds = ShapeBounds(np.array([E0, N0]), 150.0, 100.0, half)
    y = bounds.project(kind, np.array(x) + [E0, N0, 0, 0, 0])
    assert np.hypot(y[0] - E0, y[1] - N0) <= 150.0 + 1e-6
    cls = {"ellipse": Ellipse, "racetrack": Racetrack, "figure-eight": FigureEight}[kind]
    names = cls.sizes
    loop = cls(y[:2], 100.0, y[2], **dict(zip(names, y[3:], strict=True)))
    assert loop.min_radius_of_curvature_m >= 100.0 * (1 - 1e-9)
    assert loop.half_length_m <= half * (1 + 1e-9)
    np.testing.assert_allclose(bounds.project(kind, y), y, rtol=0, atol=1e-6)  # a fixed point


# -- the planner ---------------------------------------------------------------------------

TOWER = (-2.5, 117.5, 2.5, 122.5, 140.0)  # 5 m x 5 m, 140 m tall, 120 m north of the target
PLANNED = dict(n_ground=200, n_theta=36, radius_m=150.0, altitude_m=160.0, clearance_m=30.0)


@pytest.fixture(scope="module")
def tower_city():
    """A tower that pierces a straight 120 m north of the target, and low blocks around."""
    blocks = [(-60, -40, -30, 40, 50.0), (35, -30, 70, 30, 50.0), (-20, -90, 20, -60, 45.0)]
    return box_world([TOWER, *blocks])


def problem(world, **config):
    cfg = PlanConfig(**{**PLANNED, **config})
    txy = np.array([E0, N0])
    return OrbitProblem(world, cfg, txy, cfg.altitude_m, cfg.seed), cfg


def dense_clearance(world, loop) -> float:
    xy = loop.along(np.arange(0.0, loop.length_m, 0.25))[0]
    return float(world.clearance(np.column_stack([xy, np.full(len(xy), loop.altitude_m)])).min())


def test_clearance_is_checked_over_the_whole_length(tower_city):
    prob, _ = problem(tower_city)
    shapes = ShapeProblem(prob, 160.0)
    # a racetrack whose north straight (y = 120 m) runs over the tower: only that straight
    # comes near it, so the check must cover the straights, not just the half circles
    over = np.array([E0, N0, 0.0, 100.0, 200.0])
    clear_of = over + [0.0, -60.0, 0.0, 0.0, 0.0]  # the straight 60 m south of the tower
    ok = shapes.feasible("racetrack", np.stack([over, clear_of]))
    truth = [dense_clearance(tower_city, shapes.loop("racetrack", x)) for x in (over, clear_of)]
    assert truth[0] < 30.0 <= truth[1]
    assert ok.tolist() == [False, True]


@settings(max_examples=25, deadline=None)
@given(
    kind=st.sampled_from(["ellipse", "racetrack", "figure-eight"]),
    x=st.tuples(st.floats(-150, 150), st.floats(-150, 150), st.floats(0, np.pi),
                st.floats(0, 400), st.floats(0, 400)),
)  # fmt: skip
def test_the_feasibility_check_agrees_with_a_dense_sweep(tower_city, kind, x):
    prob, cfg = problem(tower_city)
    shapes = ShapeProblem(prob, 160.0)
    y = shapes.bounds.project(kind, np.array(x) + [E0, N0, 0, 0, 0])
    truth = dense_clearance(tower_city, shapes.loop(kind, y))
    ok = bool(shapes.feasible(kind, y[None])[0])
    if ok:  # never a loop that comes closer than the clearance anywhere
        assert truth >= cfg.clearance_m - 1e-6
    if truth >= cfg.clearance_m + 1.0:  # nor refused beyond the check points' margin
        assert ok


@pytest.mark.parametrize("shape", ["ellipse", "racetrack", "figure-eight"])
def test_a_planned_shape_is_flyable_and_clear_everywhere(tower_city, shape):
    cfg = PlanConfig(**PLANNED, shape=shape, n_uavs=2)
    p = geotrack.plan(tower_city, (E0, N0), cfg)
    loop = p.loop
    assert loop.kind == shape and p.shape is loop
    assert loop.min_radius_of_curvature_m >= cfg.turn_radius_m * (1 - 1e-9)
    assert loop.half_length_m <= cfg.shape_half_length_m * (1 + 1e-9)
    assert dense_clearance(tower_city, loop) >= cfg.clearance_m
    assert p.clearance_m >= cfg.clearance_m
    assert np.hypot(*(p.centre_xy - (E0, N0))) <= cfg.radius_m + 1e-6  # the search disc
    assert p.to_dict()["shape"]["kind"] == shape


def brute_visibility(p, world) -> float:
    """Share of the plan's samples seen by >= 1 UAV, averaged over UAV 0's waypoints."""
    samples = TargetSamples(p.samples_xyz, p.sample_weights, "plan")
    wp = p.loop.waypoints(len(p.theta))  # (K, n, 3): every UAV at every waypoint
    ev = ExactLos(world, samples, p.config.sensor, p.config.unknown).evaluate(wp.reshape(-1, 3))
    hidden = ev.blocked.reshape(*wp.shape[:2], -1).all(axis=1)
    return float(1.0 - (hidden @ p.sample_weights).mean())


@pytest.mark.parametrize("n_uavs,method", [(1, "paper"), (2, "global")])
def test_auto_is_never_worse_than_the_circle_on_the_same_samples(tower_city, n_uavs, method):
    cfg = PlanConfig(**PLANNED, n_uavs=n_uavs, method=method, sensor=geotrack.Sensor(350.0))
    circle = geotrack.plan(tower_city, (E0, N0), cfg)
    auto = geotrack.plan(tower_city, (E0, N0), cfg.replace(shape="auto"))
    np.testing.assert_array_equal(auto.samples_xyz, circle.samples_xyz)  # the same samples
    seen = auto.extra["shape_search"]["visibility"]
    assert seen["circle"] == pytest.approx(circle.visibility_optimised, abs=1e-12)
    assert auto.visibility_optimised >= circle.visibility_optimised - 1e-12
    assert auto.visibility_optimised == pytest.approx(
        max(v for v in seen.values() if v is not None)
    )
    for p in (circle, auto):
        assert p.visibility_optimised == pytest.approx(brute_visibility(p, tower_city), abs=1e-9)


def one_uav_visibility(loop, samples: TargetSamples, world, n_theta: int, sensor) -> float:
    """Share of the samples UAV 0 alone sees, averaged over its ``n_theta`` waypoints."""
    wp = loop.replace(phases_rad=np.zeros(1)).waypoints(n_theta)[:, 0]
    ev = ExactLos(world, samples, sensor).evaluate(wp)
    return float(1.0 - (ev.blocked @ samples.weights).mean())


MOVED = (E0 + 25.0, N0 - 15.0)  # where the target is at the next replan


@pytest.mark.parametrize("n_uavs,method", [(1, "paper"), (2, "global")])
def test_a_warm_started_auto_replan_is_never_worse_than_the_circle_or_its_warm_loops(
    tower_city, n_uavs, method
):
    cfg = PlanConfig(**PLANNED, n_uavs=n_uavs, method=method, sensor=geotrack.Sensor(350.0))
    first = geotrack.plan(tower_city, (E0, N0), cfg.replace(shape="auto"))
    warm = first.shape_candidates
    assert sorted(warm) == ["ellipse", "figure-eight", "racetrack"]
    circle = geotrack.plan(tower_city, MOVED, cfg)
    cold = geotrack.plan(tower_city, MOVED, cfg.replace(shape="auto"))
    auto = geotrack.plan(tower_city, MOVED, cfg.replace(shape="auto"), warm_loops=warm)
    np.testing.assert_array_equal(auto.samples_xyz, circle.samples_xyz)
    assert auto.extra["n_evaluations"] < cold.extra["n_evaluations"]  # the warm searches ran
    seen = auto.extra["shape_search"]["visibility"]
    assert seen["circle"] == pytest.approx(circle.visibility_optimised, abs=1e-12)
    assert auto.visibility_optimised >= circle.visibility_optimised - 1e-12
    assert auto.visibility_optimised == pytest.approx(brute_visibility(auto, tower_city), abs=1e-9)
    if n_uavs == 1:  # no phases: each shape's loop sees at least what its warm loop sees
        samples = TargetSamples(auto.samples_xyz, auto.sample_weights, "plan")
        for kind, loop in warm.items():
            assert np.hypot(*(loop.centre_xy - MOVED)) <= cfg.radius_m  # within the bounds
            was = one_uav_visibility(loop, samples, tower_city, cfg.n_theta, cfg.sensor)
            assert seen[kind] >= was - 1e-9


@pytest.mark.parametrize("shape", ["ellipse", "racetrack", "figure-eight"])
def test_a_warm_started_shape_is_flyable_and_clear_everywhere(tower_city, shape):
    cfg = PlanConfig(**PLANNED, shape=shape, n_uavs=2)
    warm = geotrack.plan(tower_city, (E0, N0), cfg).shape_candidates
    loop = geotrack.plan(tower_city, MOVED, cfg, warm_loops=warm).loop
    assert loop.kind == shape
    assert loop.min_radius_of_curvature_m >= cfg.turn_radius_m * (1 - 1e-9)
    assert loop.half_length_m <= cfg.shape_half_length_m * (1 + 1e-9)
    assert np.hypot(*(loop.centre_xy - MOVED)) <= cfg.radius_m + 1e-6
    assert dense_clearance(tower_city, loop) >= cfg.clearance_m


def test_an_infeasible_warm_loop_is_searched_for_from_scratch(tower_city):
    cfg = PlanConfig(**PLANNED, shape="racetrack")
    over = Racetrack(np.array([E0, N0]), 160.0, 0.0, arc_radius_m=100.0, straight_m=200.0)
    assert dense_clearance(tower_city, over) < cfg.clearance_m  # its north straight: the tower
    cold = geotrack.plan(tower_city, (E0, N0), cfg)
    warm = geotrack.plan(tower_city, (E0, N0), cfg, warm_loops={"racetrack": over})
    assert loop_parameters(warm.loop).tolist() == loop_parameters(cold.loop).tolist()
    assert warm.extra["n_evaluations"] == cold.extra["n_evaluations"]


def test_a_shape_asked_for_is_kept_even_when_worse_and_the_plan_says_so(tower_city):
    cfg = PlanConfig(**PLANNED, shape="figure-eight", max_half_length_m=200.0)
    p = geotrack.plan(tower_city, (E0, N0), cfg)
    seen = p.extra["shape_search"]["visibility"]
    worse = p.visibility_optimised < seen["circle"]
    assert (
        any("sees less of the target region than the plan's circle" in n for n in p.notes) == worse
    )


def test_an_impossible_shape_is_refused(tower_city):
    with pytest.raises(InputError, match="turn radius"):
        PlanConfig(**PLANNED, shape="ellipse", turn_radius_m=160.0)
    with pytest.raises(InputError, match="max_half_length_m"):
        PlanConfig(**PLANNED, shape="auto", max_half_length_m=90.0)
    # no-fly beyond 170 m of the target: the circle (150 m) fits, no figure eight does (its
    # ends lie at least 2 x 100 m from its centre, which stays within 150 m of the target)
    zone = shapely.Point(E0, N0).buffer(3000.0).difference(shapely.Point(E0, N0).buffer(170.0))
    cfg = PlanConfig(**PLANNED, shape="figure-eight", no_fly=(zone,))
    assert geotrack.plan(tower_city, (E0, N0), cfg.replace(shape="circle")).shape is None
    with pytest.raises(InfeasibleError, match="no figure-eight"):
        geotrack.plan(tower_city, (E0, N0), cfg)
    auto = geotrack.plan(tower_city, (E0, N0), cfg.replace(shape="auto"))
    assert auto.extra["shape_search"]["visibility"]["figure-eight"] is None


def test_the_search_keys_its_loops_by_their_parameters(tower_city):
    prob, _ = problem(tower_city)
    shapes = ShapeProblem(prob, 160.0)
    x = np.array([E0 + 1.0, N0 - 2.0, 0.25, 250.0, 180.0])
    assert np.array_equal(loop_parameters(shapes.loop("ellipse", x)), x)


# -- plan.json -----------------------------------------------------------------------------


def test_a_version_1_plan_still_loads_as_a_circle():
    old = json.loads(GOLDEN.read_text())["plans"]["paper-2"]["plan_json"]
    assert "shape" not in old and "format_version" not in old  # written before the shapes
    doc = check_plan_document(old, "old plan")
    loop = loop_from_plan_document(doc)
    assert isinstance(loop, Circle)
    assert loop.radius_m == old["radius_m"] and loop.n_uavs == 2
    np.testing.assert_allclose(np.degrees(loop.phases_rad), old["phases_deg"])
    assert FORMAT_VERSION == 2
    with pytest.raises(InputError, match="newer than this geotrack"):
        check_plan_document({**old, "format_version": FORMAT_VERSION + 1})
    with pytest.raises(InputError, match="unknown loiter shape"):
        loop_from_plan_document({**old, "shape": {"kind": "square"}})


@pytest.mark.parametrize("kind", ["ellipse", "racetrack", "figure-eight"])
def test_a_shape_reads_back_from_its_plan_fields(kind):
    loop = SHAPES[kind].replace(phases_rad=np.radians([0.0, 200.0]))
    doc = {"centre": {"x": CENTRE[0], "y": CENTRE[1]}, **loop.plan_fields()}
    back = loop_from_plan_document(doc)
    assert type(back) is type(loop)
    np.testing.assert_allclose(back.waypoints(24), loop.waypoints(24), atol=1e-9)
    assert doc["radius_m"] == loop.half_length_m  # readers of circles see its extent
    np.testing.assert_allclose(doc["shape"]["phases_m"], [0.0, 200.0 / 360.0 * loop.length_m])


def test_the_closed_loop_refuses_a_shape_planned_tighter_than_its_aircraft(tower_city):
    from geotrack.closedloop import FixedWing, SimConfig, simulate
    from geotrack.io.tracks import TargetTrack

    track = TargetTrack(np.array([0.0, 10.0]), np.array([[E0, N0], [E0 + 1.0, N0]]))
    sim = SimConfig(duration_s=10.0, aircraft=FixedWing(min_turn_radius_m=120.0))
    with pytest.raises(InputError, match="turn radius of 100 m, below the UAVs' 120 m"):
        simulate(tower_city, track, PlanConfig(**PLANNED, shape="auto"), sim, ("centred",))
