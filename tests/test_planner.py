"""The planner: step 1 (eq. 20), step 2 (eq. 23 / joint, n UAVs), the global
method, constraints (clearance, no-fly, range), validation and determinism —
against hand-derived optima, brute force and independent geometry."""

from __future__ import annotations

import functools
import math
import re

import geopandas as gpd
import numpy as np
import pytest
import shapely
from conftest import SHARED_DATA, known_by_shapely, whole_map, write_box_city
from shapely import Point, box

from geotrack import InfeasibleError, InputError, PlanConfig, World, plan
from geotrack.io.terrain import Terrain
from geotrack.los.costs import Eq23Cost, ExactLos, JointCost, orbit_cost
from geotrack.los.samples import TargetSamples
from geotrack.planner.phases import best_phases, descent_phases, exhaustive_phases, min_gap
from geotrack.planner.problem import CIRCLE_SPACING_M, OrbitProblem
from geotrack.sensor import Sensor

CRS = "EPSG:32633"
ORIGIN = np.array([500_000.0, 4_500_000.0])
#: The paper's method and an unlimited sensor (the defaults before issue 25): the tests
#: below check the line search and the constraints by hand, without a range limit.
FAST = PlanConfig(n_ground=400, method="paper", sensor=Sensor())


def make_world(boxes, heights, terrain=None, polys=()) -> World:
    geoms = [shapely.affinity.translate(box(*b), *ORIGIN) for b in boxes]
    geoms += [shapely.affinity.translate(p, *ORIGIN) for p in polys]
    gdf = gpd.GeoDataFrame({"height_m": heights}, geometry=geoms, crs=CRS)
    return World.from_geodataframe(gdf, terrain, coverage=whole_map())


@functools.cache
def wall_world() -> World:
    # an 80 m wall 60-70 m east of the target; a small hut far west bounds the map
    return make_world([(60, -400, 70, 400), (-400, -400, -390, -390)], [80.0, 5.0])


@functools.cache
def canyon_world() -> World:
    # a 20 m wide north-south street between two 60 m blocks
    return make_world([(10, -400, 300, 400), (-300, -400, -10, 400)], [60.0, 60.0])


def circle(p) -> shapely.LineString:
    return Point(*p.centre_xy).buffer(p.radius_m, 256).exterior


def seen_fraction(world, p) -> float:
    """Visibility of a plan recomputed from world.visibility at every UAV position, lines of
    sight leaving the coverage (by shapely) unseen."""
    seen = np.zeros((len(p.theta), len(p.samples_xyz)), dtype=bool)
    for i in range(p.n_uavs):
        uav = p.orbit.uav_positions(p.theta)[:, i]
        known = known_by_shapely(world.coverage, uav[:, None, :], p.samples_xyz[None, :, :])
        seen |= world.visibility(uav, p.samples_xyz) & known
    return float((seen @ p.sample_weights).mean())


# ---------------------------------------------------------------------- step 2
def test_eq23_two_opposite_blocked_arcs_give_90_degrees():
    # blocked on [0, 90) and [180, 270): the second UAV must cover both arcs, which
    # only a separation of 90 (or 270) degrees does, at zero cost
    k = 72
    deg = np.arange(k) * 5
    f = (((deg >= 0) & (deg < 90)) | ((deg >= 180) & (deg < 270))).astype(float)
    s, c = exhaustive_phases(Eq23Cost(f), 2)
    assert c == 0.0 and s[1] * 5 in (90, 270)
    costs = Eq23Cost(f).response(np.zeros(2, int), 1)
    assert np.flatnonzero(costs == 0).tolist() == [18, 54]


def test_eq23_cos2theta_profile_gives_90_degrees():
    # f = (1 + cos 2θ)/2: sum_k min(f(θ), f(θ+φ)) = K/2 - |sin φ| sum|sin(2θ+φ)|/2,
    # minimal near |sin φ| = 1; on the 5-degree grid the sum is flat over 85-95 degrees
    k = 72
    th = 2 * np.pi * np.arange(k) / k
    closed = [k / 2 - abs(np.sin(p)) * np.abs(np.sin(2 * th + p)).sum() / 2 for p in th]
    best = {5 * i for i in range(k) if closed[i] <= min(closed) + 1e-9}
    assert best == {85, 90, 95, 265, 270, 275}
    s, _ = exhaustive_phases(Eq23Cost((1 + np.cos(2 * th)) / 2), 2)
    assert s[1] * 5 == 95  # the optimum with the UAVs furthest apart


def test_joint_cost_separates_complementary_samples():
    # half the samples blocked on the first half-orbit, the other half on the second:
    # every per-waypoint fraction is 1/2 (eq. 23 cannot tell phases apart), the joint
    # cost is zero at 180 degrees only
    k, n = 72, 20
    b = np.zeros((k, n), dtype=bool)
    b[:36, :10] = True
    b[36:, 10:] = True
    w = np.full(n, 1 / n)
    eq = Eq23Cost(b @ w).response(np.zeros(2, int), 1)
    np.testing.assert_allclose(eq, k / 2)
    s, c = exhaustive_phases(JointCost(b, w), 2)
    assert s[1] == 36 and c == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("case", range(16))
def test_descent_equals_exhaustive_on_small_grids(case):
    rng = np.random.default_rng(case)
    k = [12, 16, 20, 24][case % 4]
    n = 3 + (case // 4) % 2
    if case < 8:
        f = np.convolve(rng.random(3 * k), np.ones(3) / 3, "same")[k : 2 * k]
        obj = Eq23Cost(f)
    else:
        obj = JointCost(rng.random((k, 30)) < rng.uniform(0.3, 0.8), np.full(30, 1 / 30))
    _, c_ex = exhaustive_phases(obj, n)
    s, c = descent_phases(obj, n, np.random.default_rng(100 + case))
    assert c == pytest.approx(c_ex, abs=1e-9)
    assert c == pytest.approx(obj.cost(s[None])[0], abs=1e-9)


def test_min_gap_is_the_smallest_circular_spacing():
    assert min_gap([[0, 36], [0, 0], [70, 2]], 72).tolist() == [36, 0, 4]
    assert min_gap([[0, 10, 50], [5, 70, 40]], 72).tolist() == [10, 7]


@pytest.mark.parametrize("n", [2, 3, 4])
def test_ties_spread_the_uavs_evenly(n):
    # nothing blocked anywhere: every phase vector costs 0, and two UAVs at the same
    # waypoint would collide; the tie must go to evenly spaced UAVs (K / n apart)
    k = 72
    for obj in (Eq23Cost(np.zeros(k)), JointCost(np.zeros((k, 5), bool), np.full(5, 0.2))):
        s, c = exhaustive_phases(obj, n)
        assert c == 0.0 and s.tolist() == [i * k // n for i in range(n)]
        s, c = descent_phases(obj, n, np.random.default_rng(0))
        assert c == 0.0 and min_gap(s[None], k)[0] == k // n


@pytest.mark.parametrize(("method", "n"), [("paper", 2), ("paper", 3), ("global", 2)])
def test_open_ground_plan_spreads_the_uavs(method, n):
    # one low hut far away: every line of sight is clear, so only the spread decides
    w = make_world([(-400, -400, -390, -390), (390, 390, 400, 400)], [5.0, 5.0])
    p = plan(w, ORIGIN, FAST.replace(n_uavs=n, method=method))
    assert p.visibility_optimised == 1.0
    np.testing.assert_allclose(p.to_dict()["phases_deg"], 360.0 * np.arange(n) / n)


def test_best_phases_picks_exhaustive_when_cheap():
    rng = np.random.default_rng(0)
    assert best_phases(Eq23Cost(rng.random(24)), 3, rng)[2] == "exhaustive"
    big = JointCost(rng.random((72, 1000)) < 0.5, np.full(1000, 1e-3))
    assert best_phases(big, 4, rng, restarts=1)[2] == "descent"


# ---------------------------------------------------------------------- step 1
def test_eq20_moves_the_centre_away_from_a_wall():
    w = wall_world()
    p = plan(w, ORIGIN, FAST)
    step, m = p.extra["step_m"], p.extra["line_search_steps"]
    e = np.radians(p.extra["e_worst_deg"])
    e = np.array([np.cos(e), np.sin(e)])
    # the worst waypoint faces the wall; the first step towards it worsens, so eq. 20 reverses
    assert e[0] > 0.9 and m < 0
    np.testing.assert_allclose(p.centre_xy, ORIGIN + m * step * e, atol=1e-9)
    assert p.centre_xy[0] < ORIGIN[0] and p.cost_eq23_optimised < p.cost_eq23_initial
    # eq. 11 cost of UAV 0 at centres c0 + j step e, recomputed on the plan's samples
    los = ExactLos(w, TargetSamples(p.samples_xyz, p.sample_weights, "paper"))
    th = p.theta

    def cost_at(j: int) -> float:
        c = ORIGIN + j * step * e
        uav = np.column_stack(
            [
                c[0] + p.radius_m * np.cos(th),
                c[1] + p.radius_m * np.sin(th),
                np.full(72, p.altitude_m),
            ]
        )
        return orbit_cost(los.evaluate(uav).fractions, p.radius_m)

    assert cost_at(0) == pytest.approx(p.cost_eq23_initial)
    # e_worst: towards the worst waypoint of the centred orbit
    assert p.extra["e_worst_deg"] == pytest.approx(np.degrees(th[np.argmax(p.profile_initial)]))
    assert cost_at(1) >= cost_at(0)  # the first step along +e_worst worsens: reverse
    path = [cost_at(j) for j in range(0, m - 2, -1)]  # c0, c0 - step e, ..., one past the end
    assert all(a > b for a, b in zip(path[:-2], path[1:-1], strict=True))  # each step improved
    assert path[-1] >= path[-2] == pytest.approx(p.cost_eq23_optimised)  # stopping rule
    # the reported cost is eq. 11 of the returned profile
    assert p.cost_eq23_optimised == pytest.approx(orbit_cost(p.profile_optimised, p.radius_m))


def test_paper_step2_is_the_brute_force_eq23_optimum():
    p = plan(wall_world(), ORIGIN, FAST.replace(n_uavs=2))
    f, k = p.profile_optimised, len(p.theta)
    brute = [sum(min(f[i], f[(i + s) % k]) for i in range(k)) for s in range(k)]
    arc = 2 * np.pi * p.radius_m / k
    assert p.cost_eq23_optimised == pytest.approx(min(brute) * arc)
    s = round(p.phases_rad[1] / (2 * np.pi / k))
    assert brute[s] == pytest.approx(min(brute))
    assert p.extra["cost_eq23"]["optimised"] == pytest.approx(p.cost_eq23_optimised)


# ---------------------------------------------------------------------- global
@pytest.mark.parametrize("n", [1, 2])
def test_global_never_worse_than_paper(n):
    from geotrack.experiments.scenarios import random_scenario

    for i in range(2):
        sc = random_scenario(7, i)
        w = sc.world()
        cfg = sc.config.replace(n_ground=300, n_uavs=n)
        paper = plan(w, sc.target_xy, cfg)
        glob = plan(w, sc.target_xy, cfg.replace(method="global"))
        np.testing.assert_array_equal(paper.samples_xyz, glob.samples_xyz)
        assert (
            glob.extra["cost_joint"]["optimised"] <= paper.extra["cost_joint"]["optimised"] + 1e-9
        )
        assert glob.visibility_optimised >= paper.visibility_optimised - 1e-12
        assert glob.extra["cost_joint"]["optimised"] <= glob.extra["cost_joint"]["initial"] + 1e-9


def test_global_beats_paper_in_a_street_canyon():
    # The centred orbit sees into the street only where it crosses it; eq. 20's
    # line search stalls, the global search finds an orbit that runs along the street.
    w = canyon_world()
    paper = plan(w, ORIGIN, FAST)
    glob = plan(w, ORIGIN, FAST.replace(method="global"))
    assert glob.cost_eq23_optimised < 0.9 * paper.cost_eq23_optimised
    assert glob.visibility_optimised > paper.visibility_optimised + 0.08
    assert glob.visibility_optimised == pytest.approx(seen_fraction(w, glob))


# ---------------------------------------------------------------------- constraints
@pytest.mark.parametrize("method", ["paper", "global"])
def test_orbit_never_passes_near_a_tall_tower(method):
    # a 200 m tower (above the 120 m orbit): 3-D clearance = horizontal distance
    tower = (90, -10, 110, 10)
    w = make_world([tower, (-400, -400, -390, -390)], [200.0, 5.0])
    p = plan(w, ORIGIN, FAST.replace(method=method))
    d = circle(p).distance(shapely.affinity.translate(box(*tower), *ORIGIN))
    assert d >= 30.0 - 1e-6 and p.clearance_m >= 30.0


def test_orbit_never_runs_into_a_hill():
    x = ORIGIN[0] + np.arange(-500, 501, 10.0)
    y = ORIGIN[1] + np.arange(-500, 501, 10.0)

    def hill(px, py):
        return 150.0 * np.exp(
            -((px - ORIGIN[0] - 130) ** 2 + (py - ORIGIN[1]) ** 2) / (2 * 40.0**2)
        )

    terrain = Terrain(x, y, hill(x[None, :], y[:, None]), CRS)
    w = make_world([(-60, -60, -40, -40)], [20.0], terrain)
    for method in ("paper", "global"):
        p = plan(w, ORIGIN, FAST.replace(method=method))
        ring = p.orbit.outline(720, start_rad=p.phases_rad[0])
        assert np.all(ring[:, 2] - hill(ring[:, 0], ring[:, 1]) >= 30.0 - 0.5)


@pytest.mark.parametrize("margin", [-5.0, -0.005, 0.005, 5.0])
def test_clearance_check_at_its_threshold(margin):
    # a 20 m roof 1 km wide under a 150 m orbit: each check point's clearance is its
    # height above the roof, and the circle is feasible iff that height minus half
    # the spacing of the check points reaches clearance_m. Within a few mm of the
    # threshold the exact distances decide, far above it the height above the
    # scene's highest point (World.z_range) does, far below the distances again.
    w = make_world([(-500, -500, 500, 500)], [20.0])
    p = math.ceil(2 * math.pi * 150.0 / CIRCLE_SPACING_M)
    altitude = 20.0 + 30.0 + math.pi * 150.0 / p + margin
    prob = OrbitProblem(w, PlanConfig(clearance_m=30.0), ORIGIN, altitude, 0)
    assert prob.feasible(ORIGIN + [[0.0, 0.0], [50.0, 0.0]], 150.0).tolist() == [margin > 0] * 2
    assert prob.min_clearance(prob.circle(ORIGIN, 150.0))[0] == pytest.approx(altitude - 20.0)


@functools.cache
def dem_edge_world() -> World:
    # flat ground at 50 m whose DEM ends at x = +305 m; no buildings
    x = ORIGIN[0] + np.arange(-400, 306, 5.0)
    y = ORIGIN[1] + np.arange(-400, 401, 5.0)
    return World.from_geodataframe(None, Terrain(x, y, np.full((len(y), len(x)), 50.0), CRS))


@pytest.mark.parametrize("method", ["paper", "global"])
def test_orbit_stays_over_the_dem(method):
    # the centred orbit (x up to 200 + 120 = 320 m) leaves the DEM; terrain is unknown there
    w = dem_edge_world()
    p = plan(w, ORIGIN + (200.0, 0.0), FAST.replace(method=method, radius_m=120.0))
    assert p.centre_xy[0] + p.radius_m <= ORIGIN[0] + 305.0
    assert not p.extra["initial_feasible"]
    if method == "paper":
        # nothing blocks: e_worst is waypoint 0 (east), every eastward step leaves the DEM;
        # reversed, the first centre whose circle fits (x <= 185 m) is two 10 m steps west
        assert p.extra["line_search_steps"] == -2
        np.testing.assert_allclose(p.centre_xy, ORIGIN + (180.0, 0.0), atol=1e-9)


def test_orbit_larger_than_the_dem_is_infeasible():
    with pytest.raises(InfeasibleError, match="leaves the DEM") as err:
        plan(dem_edge_world(), ORIGIN, FAST.replace(radius_m=400.0))
    assert "\n" not in str(err.value)


def courtyard_world() -> World:
    yard = shapely.Polygon(
        [(-300, -300), (300, -300), (300, 300), (-300, 300)],
        [Point(0, 0).buffer(30, 64).exterior.coords],
    )
    return make_world([], [50.0], polys=[yard])


@pytest.mark.parametrize("method", ["paper", "global"])
def test_infeasible_altitude_is_reported(method):
    # a 50 m roof everywhere under the orbit: clearing it by 30 m needs
    # 50 + 30 + half a check spacing = 81 m
    w = courtyard_world()
    cfg = FAST.replace(method=method, altitude_m=40.0, t_opt_s=1.0)
    with pytest.raises(InfeasibleError) as err:
        plan(w, ORIGIN, cfg)
    msg = str(err.value)
    assert "\n" not in msg
    need = float(re.search(r"at least ([0-9.]+) m AMSL", msg).group(1))
    assert need == pytest.approx(50 + 30 + CIRCLE_SPACING_M / 2, abs=0.05)
    p = plan(w, ORIGIN, cfg.replace(altitude_m=need + 0.1))
    assert p.clearance_m >= 30.0


def test_no_fly_zone_is_not_crossed():
    # the centred orbit reaches y = +150 m, into a zone north of y = +100 m
    w = wall_world()
    zone = shapely.affinity.translate(box(-400, 100, 400, 400), *ORIGIN)
    cfg = FAST.replace(no_fly=(zone,), search_radius_m=60.0)
    p = plan(w, ORIGIN, cfg.replace(method="global"))
    assert not circle(p).intersects(zone)
    assert p.centre_xy[1] < ORIGIN[1] - 49.0  # the orbit had to move south by > 50 m
    # eq. 20 searches east-west only (e_worst faces the wall): no way out
    with pytest.raises(InfeasibleError, match="no-fly"):
        plan(w, ORIGIN, cfg)


def test_max_range_counts_long_lines_as_blocked():
    p = plan(wall_world(), ORIGIN, FAST.replace(sensor=Sensor(max_range_m=10.0)))
    np.testing.assert_allclose(p.profile_optimised, 1.0)
    assert p.visibility_optimised == pytest.approx(0.0, abs=1e-12)


def test_altitude_agl_and_amsl_are_stored_amsl():
    x = ORIGIN[0] + np.arange(-500, 501, 50.0)
    y = ORIGIN[1] + np.arange(-500, 501, 50.0)
    terrain = Terrain(x, y, np.full((len(y), len(x)), 100.0), CRS)
    w = make_world([(40, 40, 60, 60)], [20.0], terrain)
    agl = plan(w, ORIGIN, FAST.replace(altitude_m=120.0))
    amsl = plan(w, ORIGIN, FAST.replace(altitude_m=220.0, altitude_ref="amsl"))
    assert agl.altitude_m == pytest.approx(220.0) and amsl.altitude_m == pytest.approx(220.0)
    np.testing.assert_allclose(agl.samples_xyz[:, 2], 101.5)


# ---------------------------------------------------------------------- results
def test_plan_fields_and_visibility_recomputed_independently():
    w = wall_world()
    p = plan(w, ORIGIN, FAST.replace(n_uavs=2))
    d = p.to_dict()
    for key in (
        "target",
        "crs",
        "centre",
        "phases_deg",
        "cost",
        "visibility",
        "profile",
        "clearance_m",
    ):
        assert key in d
    assert len(d["profile"]) == 72 and d["phases_deg"][0] == 0.0
    assert d["timing_s"]["load"] == 0.0 and d["timing_s"]["plan"] > 0.0
    assert p.visibility_optimised == pytest.approx(seen_fraction(w, p))
    j = p.extra["cost_joint"]["optimised"]
    assert p.visibility_optimised == pytest.approx(1 - j / (2 * np.pi * p.radius_m))
    assert p.extra["cost_joint"]["optimised"] <= p.extra["cost_eq23"]["optimised"] + 1e-9
    assert p.extra["centre_shift_m"] == pytest.approx(np.hypot(*(p.centre_xy - ORIGIN)))
    assert not w.inside_building(p.samples_xyz[:, 0], p.samples_xyz[:, 1]).any()


def test_three_uavs_do_no_worse_than_two():
    two = plan(wall_world(), ORIGIN, FAST.replace(n_uavs=2))
    three = plan(wall_world(), ORIGIN, FAST.replace(n_uavs=3))
    assert three.n_uavs == 3 and np.all(np.diff(three.phases_rad) >= 0)
    assert three.cost_eq23_optimised <= two.cost_eq23_optimised + 1e-9


def test_approx_mode_reports_exact_figures_and_its_estimates():
    w = wall_world()
    p = plan(w, ORIGIN, FAST.replace(los="approx", n_roof=2000))
    a = p.extra["approx"]
    assert a["r_blg_m"] > 0 and a["d_near_m"] > 0
    assert p.visibility_optimised == pytest.approx(seen_fraction(w, p))
    assert abs(a["cost_initial"] - p.cost_eq23_initial) / p.cost_eq23_initial < 0.2


def test_deterministic_for_a_seed():
    w = wall_world()
    cfg = FAST.replace(n_uavs=2, method="global")
    a, b = plan(w, ORIGIN, cfg).to_dict(), plan(w, ORIGIN, cfg).to_dict()
    a.pop("timing_s"), b.pop("timing_s")
    assert a == b
    c = plan(w, ORIGIN, cfg.replace(seed=1))
    assert not np.array_equal(c.samples_xyz, plan(w, ORIGIN, cfg).samples_xyz)


# ---------------------------------------------------------------------- bad input
def test_target_outside_the_map():
    # beyond both the data's box and the known-empty surroundings (whole_map: 50 km)
    with pytest.raises(InputError, match=r"outside the map") as err:
        plan(wall_world(), ORIGIN + 60_000.0, FAST)
    assert "\n" not in str(err.value)
    inside_given = plan(wall_world(), ORIGIN + 5000.0, FAST)  # known empty: the map says so
    assert inside_given.visibility_initial == 1.0


def test_target_inside_a_building():
    with pytest.raises(InputError, match="inside a building"):
        plan(wall_world(), ORIGIN + (65.0, 0.0), FAST)


@pytest.mark.parametrize(
    "change",
    [
        {"n_uavs": 0},
        {"radius_m": -1.0},
        {"n_theta": 2},
        {"method": "best"},
        {"radius_range_m": (200, 100)},
        {"altitude_m": float("nan")},
        {"target_height_m": -1.0},
        {"max_steps": 0},
        {"los": "approx", "n_ground_sub": 0},
    ],
)
def test_bad_config(change):
    # refused when the config is made (PlanConfig.__post_init__), naming the field
    name = list(change)[-1]
    with pytest.raises(InputError, match=name) as info:
        FAST.replace(**change)
    assert name in info.value.params


# ---------------------------------------------------------------------- real GIS files
def free_target(world) -> np.ndarray:
    """A point outside every footprint near the middle of the map."""
    xmin, ymin, xmax, ymax = world.bounds
    c = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
    g = np.stack(np.meshgrid(np.arange(-60, 61, 4.0), np.arange(-60, 61, 4.0)), -1).reshape(-1, 2)
    g = g[np.argsort(np.hypot(g[:, 0], g[:, 1]), kind="stable")] + c
    return g[np.flatnonzero(~world.inside_building(g[:, 0], g[:, 1]))[0]]


def generated_city(tmp_path):
    rng = np.random.default_rng(5)
    cells = np.stack(
        np.meshgrid(np.arange(-200, 200, 50.0), np.arange(-200, 200, 50.0)), -1
    ).reshape(-1, 2)
    cells = cells[rng.random(len(cells)) < 0.6]
    boxes = np.column_stack([cells + 8, cells + 38, rng.uniform(10, 60, len(cells))])
    return write_box_city(tmp_path, boxes)


@pytest.mark.parametrize("source", ["generated", "nyc_union_square.geojson"])
def test_plan_on_gis_files(source, tmp_path):
    if source == "generated":
        path = generated_city(tmp_path)
    else:
        path = SHARED_DATA / source
        if not path.is_file():
            pytest.skip(f"{path} not available")
    w = World.from_files(path)
    t = free_target(w)
    top = float(w.buildings["top_m"].max())
    cfg = FAST.replace(n_uavs=2, altitude_m=top + 40.0, altitude_ref="amsl", method="global")
    p = plan(w, t, cfg)
    assert p.clearance_m >= 30.0
    assert p.visibility_optimised >= p.visibility_initial - 1e-12
    assert p.visibility_optimised == pytest.approx(seen_fraction(w, p))
    assert not w.inside_building(p.samples_xyz[:, 0], p.samples_xyz[:, 1]).any()
    lon, lat = w.to_lonlat(*p.centre_xy)
    np.testing.assert_allclose(p.centre_lonlat, [lon, lat])


def test_global_radius_search_stays_in_range_and_beats_paper():
    w = canyon_world()
    cfg = FAST.replace(radius_range_m=(100.0, 200.0))
    paper = plan(w, ORIGIN, cfg)
    glob = plan(w, ORIGIN, cfg.replace(method="global"))
    assert 100.0 <= glob.radius_m <= 200.0
    mean_blocked = glob.cost_eq23_optimised / (2 * np.pi * glob.radius_m)
    assert mean_blocked <= paper.cost_eq23_optimised / (2 * np.pi * paper.radius_m) + 1e-12
    assert glob.clearance_m >= 30.0


def test_road_target_model_samples_on_the_road():
    w = wall_world()
    road = gpd.GeoDataFrame(
        geometry=[shapely.LineString([ORIGIN + (-300, 5), ORIGIN + (50, 5)])], crs=CRS
    )
    p = plan(w, ORIGIN, FAST.replace(target_model="roads", roads=road))
    np.testing.assert_allclose(p.samples_xyz[:, 1], ORIGIN[1] + 5.0)
    assert np.all(np.abs(p.samples_xyz[:, 0] - ORIGIN[0]) <= 100.0 + 1e-6)


@pytest.mark.parametrize("method", ["paper", "global"])
def test_costs_are_named_for_what_they_are(method):
    """plan.json cost is the paper's (eq. 23; eq. 11 for one UAV) for every method;
    visibility is the joint fraction; objective says what the optimiser minimised."""
    w = wall_world()
    p = plan(w, ORIGIN, FAST.replace(n_uavs=2, method=method))
    d = p.to_dict()
    arc = 2 * np.pi * p.radius_m / p.config.n_theta
    # eq. 11: UAV 0 alone, from its own profile
    assert p.cost_eq11_optimised == pytest.approx(p.profile_optimised.sum() * arc)
    # eq. 23: the fleet, sum over waypoints of the smallest blocked fraction (by hand)
    shifts = np.round(p.phases_rad / (2 * np.pi / p.config.n_theta)).astype(int)
    k = np.arange(p.config.n_theta)
    fleet = np.min([p.profile_optimised[(k + s) % len(k)] for s in shifts], axis=0)
    assert p.cost_eq23_optimised == pytest.approx(fleet.sum() * arc)
    assert d["cost"] == {
        "initial": p.cost_eq23_initial,
        "optimised": p.cost_eq23_optimised,
        "definition": "eq23",
    }
    assert d["cost_eq11"]["optimised"] == p.cost_eq11_optimised
    assert p.visibility_optimised == pytest.approx(seen_fraction(w, p))
    assert d["objective"] == {
        "centre": "eq11" if method == "paper" else "joint",
        "phases": "eq23" if method == "paper" else "joint",
        "los": "exact",
    }
    one = plan(w, ORIGIN, FAST.replace(method=method))
    assert one.to_dict()["cost"]["definition"] == "eq11"
    assert one.cost_eq23_optimised == pytest.approx(one.cost_eq11_optimised, rel=1e-12)
