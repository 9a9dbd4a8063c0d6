"""Target-region and roof sampling (eq. 1, 14-17) against their laws, by hand
and by brute force."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
import shapely
from conftest import whole_map
from scipy import stats
from shapely import LineString, box

from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.io.terrain import Terrain
from geotrack.los.samples import blg_radius, sample_roofs, sample_target
from geotrack.world import World

CRS = "EPSG:32633"
ORIGIN = np.array([500_000.0, 4_500_000.0])  # local origin (m)
R_TGT = 100.0


def make_world(boxes, heights, terrain=None) -> World:
    polys = [shapely.affinity.translate(box(*b), *ORIGIN) for b in boxes]
    gdf = gpd.GeoDataFrame({"height_m": heights}, geometry=polys, crs=CRS)
    return World.from_geodataframe(gdf, terrain, coverage=whole_map())


def radii(samples) -> np.ndarray:
    d = samples.xyz[:, :2] - ORIGIN
    return np.hypot(d[:, 0], d[:, 1])


def test_paper_law_radius_uniform_and_equal_weights():
    # eq. 14 with no footprint in the disc: r ~ U(0, r_tgt), theta ~ U(0, 2 pi)
    w = make_world([(300, 300, 320, 320)], [10.0])
    cfg = PlanConfig(n_ground=3000)
    s = sample_target(w, ORIGIN, cfg, np.random.default_rng(0))
    assert s.xyz.shape == (3000, 3) and s.model == "paper"
    assert stats.kstest(radii(s), stats.uniform(0, R_TGT).cdf).pvalue > 1e-3
    theta = np.arctan2(*(s.xyz[:, 1::-1] - ORIGIN[::-1]).T) % (2 * np.pi)
    assert stats.kstest(theta, stats.uniform(0, 2 * np.pi).cdf).pvalue > 1e-3
    np.testing.assert_allclose(s.weights, 1 / 3000)
    np.testing.assert_allclose(s.xyz[:, 2], cfg.target_height_m)


def test_paper_law_with_footprints_matches_brute_force_cdf():
    # Footprint rejection makes the radius law r ~ U(0, R) conditioned on free
    # ground: density proportional to the free angular fraction phi(r), found
    # here by brute force on a fine polar grid.
    boxes = [(20, -30, 60, 10), (-80, 40, -40, 90)]
    w = make_world(boxes, [30.0, 20.0])
    s = sample_target(w, ORIGIN, PlanConfig(n_ground=4000), np.random.default_rng(1))
    fp = shapely.union_all([box(*b) for b in boxes])
    assert not shapely.contains_xy(fp, *(s.xyz[:, :2] - ORIGIN).T).any()
    r = np.linspace(0, R_TGT, 401)
    a = np.linspace(0, 2 * np.pi, 1441)[:-1]
    free = ~shapely.contains_xy(fp, r[:, None] * np.cos(a), r[:, None] * np.sin(a))
    cdf = np.concatenate([[0], np.cumsum((free.mean(1)[1:] + free.mean(1)[:-1]) / 2)])
    cdf /= cdf[-1]
    assert stats.kstest(radii(s), lambda x: np.interp(x, r, cdf)).pvalue > 1e-3


def test_uniform_and_gaussian_laws():
    w = make_world([(300, 300, 320, 320)], [10.0])
    u = sample_target(
        w, ORIGIN, PlanConfig(n_ground=3000, target_model="uniform"), np.random.default_rng(2)
    )
    assert stats.kstest((radii(u) / R_TGT) ** 2, "uniform").pvalue > 1e-3
    g = sample_target(
        w, ORIGIN, PlanConfig(n_ground=3000, target_model="gaussian"), np.random.default_rng(3)
    )
    sd = R_TGT / 2
    rg = radii(g)
    assert rg.max() <= R_TGT

    def trunc_rayleigh(x):
        return (1 - np.exp(-(x**2) / (2 * sd**2))) / (1 - np.exp(-(R_TGT**2) / (2 * sd**2)))

    assert stats.kstest(rg, trunc_rayleigh).pvalue > 1e-3


def test_samples_lifted_to_terrain():
    # plane z = 100 + 0.1 x (local), exact under linear interpolation
    x = ORIGIN[0] + np.arange(-300, 301, 10.0)
    y = ORIGIN[1] + np.arange(-300, 301, 10.0)
    z = 100 + 0.1 * (x[None, :] - ORIGIN[0]) + 0 * y[:, None]
    w = make_world([(40, 40, 60, 60)], [10.0], Terrain(x, y, z, CRS))
    s = sample_target(
        w, ORIGIN, PlanConfig(n_ground=500, target_height_m=2.0), np.random.default_rng(4)
    )
    np.testing.assert_allclose(s.xyz[:, 2], 102 + 0.1 * (s.xyz[:, 0] - ORIGIN[0]), atol=1e-6)


def test_samples_never_fall_outside_the_dem():
    # the DEM ends 40 m east of the target: the paper law keeps drawing until n_ground
    # samples lie over it, none with a NaN height, the law conditioned on x <= 40 m
    x = ORIGIN[0] + np.arange(-300, 41, 10.0)
    y = ORIGIN[1] + np.arange(-300, 301, 10.0)
    terrain = Terrain(x, y, np.full((len(y), len(x)), 7.0), CRS)
    w = make_world([(-200, -200, -190, -190)], [10.0], terrain)
    s = sample_target(w, ORIGIN, PlanConfig(n_ground=2000), np.random.default_rng(8))
    assert len(s.xyz) == 2000 and np.isfinite(s.xyz).all()
    assert s.xyz[:, 0].max() <= ORIGIN[0] + 40.0
    np.testing.assert_allclose(s.xyz[:, 2], 7.0 + 1.5)
    np.testing.assert_allclose(s.weights.sum(), 1.0)
    # P(x > 40 m | eq. 14) = (1/R) int_40^R acos(40 / r) / pi dr, by quadrature
    r = np.linspace(40.0, R_TGT, 20001)
    lost = np.trapezoid(np.arccos(40.0 / r) / np.pi, r) / R_TGT
    kept_inside = np.mean(radii(s) <= 40.0)  # the full inner disc is kept: its share grows
    assert kept_inside == pytest.approx(0.4 / (1.0 - lost), abs=0.035)


def test_road_model_samples_on_roads_within_network_distance():
    w = make_world([(30, 30, 80, 80)], [10.0])
    roads = gpd.GeoDataFrame(
        geometry=[
            LineString([ORIGIN + (-200, 0), ORIGIN, ORIGIN + (200, 0)]),
            LineString([ORIGIN + (0, -200), ORIGIN, ORIGIN + (0, 200)]),
        ],
        crs=CRS,
    )
    cfg = PlanConfig(n_ground=1000, target_model="roads", roads=roads)
    s = sample_target(w, ORIGIN + (-20, 0), cfg, np.random.default_rng(5))
    d = s.xyz[:, :2] - ORIGIN
    on_x = np.abs(d[:, 1]) < 1e-6
    assert np.all(on_x | (np.abs(d[:, 0]) < 1e-6))
    net_d = np.where(on_x, np.abs(d[:, 0] + 20), 20 + np.abs(d[:, 1]))
    assert net_d.max() <= R_TGT + 1e-6 and net_d.max() > 0.95 * R_TGT


def test_road_model_errors():
    w = make_world([(30, 30, 80, 80)], [10.0])
    with pytest.raises(InputError, match="roads"):
        sample_target(w, ORIGIN, PlanConfig(target_model="roads"), np.random.default_rng(0))
    far = gpd.GeoDataFrame(geometry=[LineString([ORIGIN + (500, 0), ORIGIN + (600, 0)])], crs=CRS)
    with pytest.raises(InputError, match="nearest road"):
        sample_target(
            w, ORIGIN, PlanConfig(target_model="roads", roads=far), np.random.default_rng(0)
        )


def test_blg_radius_eq16_by_hand():
    # r_blg = h_blg_max (r_uav - r_tgt) / h_uav = 60 * 50 / 120 = 25 m
    assert blg_radius(60.0, 150.0, 100.0, 120.0) == pytest.approx(25.0)
    assert blg_radius(120.0, 150.0, 100.0, 120.0) == pytest.approx(50.0)
    # guards: orbit over the region, or not above the ground
    assert blg_radius(60.0, 80.0, 100.0, 120.0) == 80.0
    assert blg_radius(60.0, 150.0, 100.0, 0.0) == 150.0


def test_roof_samples_eq15_17():
    # A 20 x 20 (60 m) and a 20 x 60 (30 m) roof inside the disc; one far away.
    boxes = [(-10, 40, 10, 60), (-70, -30, -50, 30), (400, 400, 420, 420)]
    w = make_world(boxes, [60.0, 30.0, 90.0])
    cfg = PlanConfig(n_roof=4000, radius_m=150.0, altitude_m=120.0)
    roofs = sample_roofs(w, ORIGIN, cfg, 120.0, np.random.default_rng(6))
    # h_blg_max = 60 (the 90 m tower is beyond r_tgt + r_uav) -> r_blg = 25 m
    assert roofs.r_blg_m == pytest.approx(25.0)
    assert roofs.area_m2 == pytest.approx(400 + 1200)
    counts = np.bincount(roofs.building, minlength=3)
    assert counts[2] == 0
    assert abs(counts[0] / 4000 - 0.25) < 4 * np.sqrt(0.25 * 0.75 / 4000)
    np.testing.assert_allclose(roofs.xyz[:, 2], np.array([60.0, 30.0, 90.0])[roofs.building])
    local = roofs.xyz[:, :2] - ORIGIN
    inside = shapely.contains_xy(
        shapely.union_all([box(*b) for b in boxes[:2]]).buffer(1e-6), *local.T
    )
    assert inside.all()
    on0 = local[roofs.building == 0]
    assert stats.kstest(on0[:, 0], stats.uniform(-10, 20).cdf).pvalue > 1e-3


def test_roof_samples_clipped_to_the_disc():
    # A long roof crossing the disc edge: only the part within r_tgt + r_blg is sampled.
    w = make_world([(-5, -300, 5, 300)], [60.0])
    cfg = PlanConfig(n_roof=2000, radius_m=150.0)
    roofs = sample_roofs(w, ORIGIN + (50, 0), cfg, 120.0, np.random.default_rng(7))
    d = np.hypot(*(roofs.xyz[:, :2] - ORIGIN - (50, 0)).T)
    assert d.max() <= 125.0 + 1e-6 and d.max() > 120.0


def test_region_without_free_ground_is_input_error():
    # a block with a 5 cm courtyard around the target: eq. 14 keeps about 1 draw in 2000
    yard = shapely.Polygon(
        [(-300, -300), (300, -300), (300, 300), (-300, 300)],
        [shapely.Point(0, 0).buffer(0.05, 16).exterior.coords],
    )
    gdf = gpd.GeoDataFrame(
        {"height_m": [20.0]}, geometry=[shapely.affinity.translate(yard, *ORIGIN)], crs=CRS
    )
    w = World.from_geodataframe(gdf)
    with pytest.raises(InputError, match="no free ground") as err:
        sample_target(w, ORIGIN, PlanConfig(n_ground=1000), np.random.default_rng(0))
    assert "\n" not in str(err.value)
