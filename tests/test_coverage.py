"""Coverage: where the map is known, and the unknown lines of sight that leave it.

Hand-built fixtures in local metres around :data:`DEFAULT_ORIGIN`; references
by hand (waypoints outside a square) and by shapely (``covers`` of the 2-D
segment, :func:`conftest.known_by_shapely`).
"""

from __future__ import annotations

import json
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import shapely
from click.testing import CliRunner
from conftest import (
    DEFAULT_CRS,
    DEFAULT_ORIGIN,
    box_world,
    known_by_shapely,
    orbit_map,
    write_box_city,
    write_coverage,
    write_dem,
)
from geotrack_cli.main import cli
from pyproj import Transformer

from geotrack import InputError, PlanConfig, World
from geotrack.closedloop.walks import free_walk
from geotrack.los.samples import sample_target
from geotrack.planner import plan
from geotrack.world.coverage import Coverage, known_area, polygonal
from geotrack.world.open_ground import open_ground_near

OX, OY = DEFAULT_ORIGIN
ORIGIN = np.array(DEFAULT_ORIGIN)
TO_LONLAT = Transformer.from_crs(DEFAULT_CRS, "EPSG:4326", always_xy=True)


def local_box(xmin: float, ymin: float, xmax: float, ymax: float) -> shapely.Polygon:
    return shapely.box(OX + xmin, OY + ymin, OX + xmax, OY + ymax)


def lonlat(x: float, y: float) -> str:
    lon, lat = TO_LONLAT.transform(OX + x, OY + y)
    return f"{lon!r},{lat!r}"


# --------------------------------------------------------------- one-sided map
def one_sided_world() -> World:
    """A 200 m wall 20-25 m east of the target hides the orbit's eastern arc; the map's
    data starts 10 m west of the target (nothing is known beyond)."""
    return box_world(
        [(20, -100, 25, 100, 200.0), (-10, -400, -5, -395, 2.0)],
        coverage=local_box(-10, -1000, 1000, 1000),
    )


ONE_SIDED = PlanConfig(
    n_ground=300, altitude_m=100.0, clearance_m=20.0, t_opt_s=1.0, target_speed_mps=10.0,
    step_m=10.0,
)  # fmt: skip


@pytest.mark.parametrize("method", ["paper", "global"])
def test_blocked_never_moves_the_centre_into_the_empty_side(method: str) -> None:
    world = one_sided_world()
    blocked = plan(world, ORIGIN, ONE_SIDED.replace(method=method, unknown="blocked"))
    open_ = plan(world, ORIGIN, ONE_SIDED.replace(method=method, unknown="open"))
    # unknown = "open": the empty west looks like open sky, so the orbit goes there
    assert open_.centre_xy[0] < OX - 20.0
    assert open_.unknown_optimised > open_.unknown_initial
    # unknown = "blocked": the west is unknown, not seen; the orbit moves into the data
    assert blocked.centre_xy[0] >= OX
    assert blocked.unknown_optimised <= blocked.unknown_initial
    assert blocked.visibility_optimised < open_.visibility_optimised
    doc = blocked.to_dict()
    assert doc["coverage"] == {
        "policy": "blocked",
        "area_m2": pytest.approx(1010 * 2000),
        "given": True,
    }
    assert doc["visibility"]["unknown"]["optimised"] == blocked.unknown_optimised


# --------------------------------------------------------------- by hand
@pytest.mark.parametrize("n_uavs", [1, 2])
def test_unknown_fractions_by_hand_on_a_square_map(n_uavs: int) -> None:
    """Coverage: the square |x|, |y| <= 120 m; an orbit of radius 150 m around its centre.
    A waypoint outside the square sees nothing known; inside, every line of sight to the
    (inside) samples is known, as the square is convex. Nothing blocks."""
    world = box_world([(90, 90, 95, 95, 1.0)], coverage=local_box(-120, -120, 120, 120))
    cfg = PlanConfig(n_uavs=n_uavs, n_theta=72, n_ground=200, radius_m=150.0, altitude_m=80.0,
                     t_opt_s=2.0, target_speed_mps=10.0, clearance_m=10.0)  # fmt: skip
    theta = 2 * np.pi * np.arange(72) / 72
    outside = (np.abs(150 * np.cos(theta)) > 120) | (np.abs(150 * np.sin(theta)) > 120)
    hand = outside.mean()
    assert 0.3 < hand < 0.9
    for policy, seen in (("blocked", 1.0 - hand), ("open", 1.0)):
        p = plan(world, ORIGIN, cfg.replace(unknown=policy, method="paper"))
        np.testing.assert_array_equal(p.centre_xy, ORIGIN)  # nothing to gain anywhere
        assert p.unknown_initial == pytest.approx(hand, abs=1e-12)
        assert p.to_dict()["visibility"]["unknown"]["initial"] == pytest.approx(hand, abs=1e-12)
        if n_uavs == 1:
            assert p.visibility_initial == pytest.approx(seen, abs=1e-12)
            np.testing.assert_allclose(p.profile_initial, outside if policy == "blocked" else 0)


def test_world_unknown_on_hand_segments() -> None:
    world = box_world([(0, 0, 5, 5, 10.0)], coverage=local_box(-100, -100, 100, 100))
    a = ORIGIN + np.array([[0, 0], [0, 0], [99, 0], [-150, 0], [100, 100]])
    b = ORIGIN + np.array([[50, 50], [150, 0], [101, 0], [150, 0], [0, 0]])
    z = np.column_stack([np.full(5, 1.5), np.full(5, 80.0)])
    got = world.unknown(np.column_stack([a, z[:, 0]]), np.column_stack([b, z[:, 1]]))
    # inside; leaves; ends 1 m outside; both ends outside; starts on the corner (inside)
    assert got.tolist() == [False, True, True, True, False]
    with pytest.raises(InputError, match="non-finite"):
        world.unknown([[np.nan, 0.0, 0.0]], [[0.0, 0.0, 0.0]])
    with pytest.raises(InputError, match="same number"):
        world.unknown(np.zeros((2, 3)), np.zeros((3, 3)))


def test_a_non_convex_coverage_finds_segments_crossing_its_boundary() -> None:
    """An L-shaped coverage: a segment between two of its points may cut the missing
    corner. The boundary walls (a second Embree scene) find it; shapely agrees."""
    ell = shapely.union_all([local_box(-200, -200, 200, 0), local_box(-200, 0, 0, 200)])
    world = box_world([(-50, -50, -40, -40, 10.0)], coverage=ell)
    eps = np.float32(1e-3)
    assert not Coverage(world.coverage, world.origin, world.z_range, eps).convex
    assert Coverage(local_box(0, 0, 1, 1), world.origin, (0.0, 1.0), eps).convex
    rng = np.random.default_rng(3)
    a = np.column_stack([ORIGIN + rng.uniform(-250, 250, (4000, 2)), rng.uniform(0, 50, 4000)])
    b = np.column_stack([ORIGIN + rng.uniform(-250, 250, (4000, 2)), rng.uniform(50, 200, 4000)])
    got = world.unknown(a, b)
    ref = ~known_by_shapely(world.coverage, a, b)
    inside = world.covered(a[:, 0], a[:, 1]) & world.covered(b[:, 0], b[:, 1])
    assert (got & inside).sum() > 50  # both ends inside, crossing the notch
    np.testing.assert_array_equal(got, ref)
    # the pair form agrees with the segment form
    pairs = world.unknown_pairs(a[:50], b[:40])
    each = world.unknown(np.repeat(a[:50], 40, axis=0), np.tile(b[:40], (50, 1)))
    np.testing.assert_array_equal(pairs, each.reshape(50, 40))


def test_orbit_to_region_pairs_under_a_non_convex_coverage_against_shapely() -> None:
    """The planner's shape of query (a circle of UAVs, a disc of targets) under a coverage
    with a notch cut across the orbit: the UAVs far from the notch are settled without
    rays, the others by the walls; all agree with shapely."""
    notch = local_box(130, -15, 1000, 15)
    world = box_world(
        [(-50, -50, -40, -40, 10.0)], coverage=local_box(-500, -500, 500, 500) - notch
    )
    rng = np.random.default_rng(5)
    r, th = 60 * np.sqrt(rng.uniform(0, 1, 300)), rng.uniform(0, 2 * np.pi, 300)
    ground = np.column_stack([OX + r * np.cos(th), OY + r * np.sin(th), np.full(300, 1.5)])
    theta = 2 * np.pi * np.arange(72) / 72
    uav = np.column_stack([OX + 150 * np.cos(theta), OY + 150 * np.sin(theta), np.full(72, 90.0)])
    got = world.unknown_pairs(uav, ground)
    ref = ~known_by_shapely(world.coverage, uav[:, None, :], ground[None, :, :])
    assert got.any() and not got.all()
    np.testing.assert_array_equal(got, ref)


def test_shadow_and_ray_maps_agree_under_a_non_convex_coverage() -> None:
    ell = shapely.union_all([local_box(-80, -80, 80, 0), local_box(-80, 0, 0, 80)])
    world = box_world([(10, 10, 30, 40, 35.0), (-40, -30, -20, -10, 25.0)], coverage=ell)
    maps = {}
    for unknown in ("blocked", "open"):
        for method in ("shadows", "rays"):
            maps[unknown, method], _ = orbit_map(
                world, (OX + 5.0, OY - 5.0), 70.0, 60.0, phases_rad=(0.0, 2.0), n_theta=12,
                area=(OX - 60, OY - 60, OX + 60, OY + 60), resolution_m=3.0,
                unknown=unknown, method=method,
            )  # fmt: skip
        np.testing.assert_array_equal(maps[unknown, "shadows"], maps[unknown, "rays"])
    finite = np.isfinite(maps["open", "rays"])
    assert (maps["blocked", "rays"][finite] < maps["open", "rays"][finite]).any()
    assert (maps["blocked", "rays"][finite] <= maps["open", "rays"][finite]).all()


# --------------------------------------------------------------- the sources' extents
def test_buildings_extent_is_the_hull_of_every_feature_read(tmp_path: Path) -> None:
    far = shapely.Point(OX + 500.0, OY + 500.0)  # a point feature: skipped, but read
    city = write_box_city(tmp_path, np.array([[0, 0, 20, 20, 10.0], [100, 0, 120, 30, 12.0]]),
                          geometries=[far])  # fmt: skip
    world = World.from_files(city)
    assert world.report.skipped  # the point was not kept as a building
    assert world.extents["buildings"].covers(far)
    assert world.covered(OX + 300.0, OY + 300.0)  # inside the hull through the point
    expected = shapely.convex_hull(
        shapely.union_all([local_box(0, 0, 20, 20), local_box(100, 0, 120, 30), far])
    )
    assert world.coverage.symmetric_difference(expected).area < 1e-3
    lon0, lat0 = TO_LONLAT.transform(OX - 10, OY - 10)
    lon1, lat1 = TO_LONLAT.transform(OX + 60, OY + 40)
    boxed = World.from_files(city, bbox=(lon0, lat0, lon1, lat1))
    assert boxed.extents["buildings"].area == pytest.approx(boxed.coverage_area_m2)
    assert boxed.covered(OX + 50, OY + 35) and not boxed.covered(OX + 110, OY + 10)


def test_a_dems_valid_extent_is_its_coverage(tmp_path: Path) -> None:
    """A DEM with nodata east of x = 100 m: the coverage ends at its last valid node."""
    dem = write_dem(tmp_path, lambda x, y: np.where(x + 0 * y < 100.0, 20.0, np.nan),
                    (-200, -200, 200, 200), res=10.0)  # fmt: skip
    world = World.from_files(dem=dem)
    xmin, ymin, xmax, ymax = world.coverage.bounds
    assert (xmin - OX, ymin - OY, xmax - OX, ymax - OY) == pytest.approx((-195, -195, 95, 195))
    assert world.coverage_area_m2 == pytest.approx(290 * 390)
    assert world.covered(OX + 90, OY) and not world.covered(OX + 96, OY)
    assert list(world.extents) == ["terrain"]


def test_known_area_is_the_intersection_of_the_extents() -> None:
    a, b = local_box(0, 0, 100, 100), local_box(50, -50, 150, 60)
    assert known_area([a, b, None]).equals(local_box(50, 0, 100, 60))
    assert known_area([]).is_empty
    assert known_area([a, local_box(200, 200, 300, 300)]).is_empty
    touching = polygonal(shapely.intersection(a, local_box(100, 0, 200, 100)))  # a line
    assert touching.is_empty


# --------------------------------------------------------------- planning
def test_samples_are_drawn_inside_the_coverage_under_blocked() -> None:
    world = box_world([(60, 60, 70, 70, 5.0)], coverage=local_box(-100, -100, 20, 100))
    cfg = PlanConfig(n_ground=400, t_opt_s=4.0, target_speed_mps=10.0)  # r_tgt 40 m
    rng = np.random.default_rng(0)
    inside = sample_target(world, ORIGIN, cfg, rng).xyz
    assert world.covered(inside[:, 0], inside[:, 1]).all()
    anywhere = sample_target(world, ORIGIN, cfg.replace(unknown="open"), rng).xyz
    assert (~world.covered(anywhere[:, 0], anywhere[:, 1])).sum() > 20


def test_a_target_outside_the_coverage_is_an_input_error() -> None:
    world = box_world([(60, 60, 70, 70, 5.0), (-40, -40, -35, -35, 2.0)],
                      coverage=local_box(10, -100, 100, 100))  # fmt: skip
    cfg = PlanConfig(n_ground=100, n_theta=24, radius_m=100.0, altitude_m=60.0)
    with pytest.raises(InputError, match="is where the map is not known") as err:
        plan(world, ORIGIN, cfg)
    assert set(err.value.params) == {"coverage", "unknown"}
    p = plan(world, ORIGIN, cfg.replace(unknown="open"))  # the user says: empty around
    assert p.extra["warnings"] and "leaves the map's coverage" in p.extra["warnings"][0]


# --------------------------------------------------------------- command line
def test_the_cli_honours_a_coverage_file_and_warns_when_the_orbit_leaves_it(
    tmp_path: Path,
) -> None:
    boxes = [[30, 30, 50, 60, 20.0], [-60, -40, -40, -20, 15.0], [220, 120, 240, 140, 10.0]]
    city = write_box_city(tmp_path, np.array(boxes))
    two = shapely.MultiPolygon([local_box(-300, -300, 300, 0), local_box(-150, 0, 150, 300)])
    known = write_coverage(tmp_path, two, name="known.gpkg")
    base = ["--buildings", city, "--coverage", known]
    fast = ["--n-ground", "150", "--n-theta", "24", "--radius", "120", "--altitude", "80"]
    runner = CliRunner()
    ok = runner.invoke(cli, [str(a) for a in ["plan", *base, "--target", lonlat(0, 0), *fast,
                                              "--out", tmp_path / "p"]])  # fmt: skip
    assert ok.exit_code == 0, ok.output
    doc = json.loads((tmp_path / "p" / "plan.json").read_text())
    assert doc["coverage"]["given"] is True
    assert doc["coverage"]["area_m2"] == pytest.approx(two.area, rel=1e-9)
    assert doc["warnings"] == [] and "geotrack: warning" not in ok.output
    assert "unknown  0.0% -> 0.0% of the sight lines leave the map's coverage" in ok.output
    # a target outside the given polygons (but inside the buildings' hull)
    out = runner.invoke(cli, [str(a) for a in ["plan", *base, "--target", lonlat(210, 100),
                                               *fast, "--out", tmp_path / "q"]])  # fmt: skip
    assert out.exit_code == 2
    (line,) = out.output.strip().splitlines()
    assert line.startswith("geotrack: error: ") and "is where the map is not known" in line
    assert "polygons with --coverage, or --unknown 'open'" in line
    # the default coverage (the buildings' hull) is left by the orbit: one warning line
    warned = runner.invoke(
        cli,
        [
            str(a)
            for a in [
                "plan",
                "--buildings",
                city,
                "--target",
                lonlat(0, 0),
                *fast,
                "--out",
                tmp_path / "r",
            ]
        ],
    )
    assert warned.exit_code == 0, warned.output
    warnings = [ln for ln in warned.output.splitlines() if ln.startswith("geotrack: warning:")]
    assert len(warnings) == 1 and "leaves the map's coverage" in warnings[0]
    assert json.loads((tmp_path / "r" / "plan.json").read_text())["warnings"] == [
        warnings[0].removeprefix("geotrack: warning: ")
    ]
    info = runner.invoke(cli, [str(a) for a in ["info", *base, "--json"]])
    assert info.exit_code == 0, info.output
    cov = json.loads(info.output)["coverage"]
    assert cov["given"] and cov["area_m2"] == pytest.approx(two.area, rel=1e-9)
    back = gpd.GeoSeries([shapely.geometry.shape(cov["geojson"])], crs="EPSG:4326")
    assert back.to_crs(DEFAULT_CRS).iloc[0].symmetric_difference(two).area < 1.0  # m²
    text = runner.invoke(cli, [str(a) for a in ["info", *base]]).output
    assert f"coverage: {two.area / 1e6:.3f} km²" in text and "given (--coverage)" in text


def test_generated_target_motion_stays_where_the_map_is_known() -> None:
    world = box_world(
        [(-300, -300, -290, -290, 5.0), (290, 290, 300, 300, 5.0), (20, 20, 40, 40, 15.0)],
        coverage=local_box(-150, -150, 150, 150),
    )
    start = open_ground_near(world, ORIGIN + [200.0, 0.0])  # outside the coverage: moved in
    assert world.covered(*start)
    track = free_walk(world, start, 600.0, 15.0, np.random.default_rng(2))
    xy = track.position(np.arange(0.0, 600.0, 0.5))
    assert world.covered(xy[:, 0], xy[:, 1]).all()
    assert np.ptp(xy[:, 0]) > 100.0  # it did wander


@pytest.mark.parametrize("n", [10, 50_000])
def test_contains_by_boxes_equals_the_point_test(n: int) -> None:
    """Many points (binned into boxes first) and few get the point-by-point answer,
    points on the boundary and just either side of it included."""
    ell = shapely.union_all([local_box(-80, -80, 80, 0), local_box(-80, 0, 0, 80)])
    cov = Coverage(ell, np.array([OX, OY, 0.0]), (0.0, 10.0), np.float32(1e-3))
    rng = np.random.default_rng(2)
    x = OX + rng.uniform(-100, 100, n)
    y = OY + rng.uniform(-100, 100, n)
    edge = rng.choice([-80.0, 0.0, 80.0], n // 5) + rng.choice([-1e-9, 0.0, 1e-9], n // 5)
    x[: n // 5] = OX + edge
    ref = shapely.intersects_xy(ell, x, y)
    got = cov.contains(x, y)
    assert got.any() and not got.all()
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(
        cov.contains(x.reshape(2, -1), y.reshape(2, -1)), ref.reshape(2, -1)
    )
