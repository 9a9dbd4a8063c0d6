"""World: exact line of sight on hand-computable scenes, terrain, frames, and a
brute-force 2.5-D cross-check on real and generated cities."""

from __future__ import annotations

import math

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
import shapely
from conftest import SHARED_DATA, write_box_city, write_dem
from pyproj import CRS, Transformer
from shapely import Polygon, box

from geotrack.crs import estimate_utm_crs
from geotrack.errors import InputError
from geotrack.io.rasters import read_dem
from geotrack.world import SEGMENT_EPS_M, World

UTM33 = "EPSG:32633"
COURTYARD = Polygon(
    [(0, 0), (30, 0), (30, 30), (0, 30)], [[(10, 10), (10, 20), (20, 20), (20, 10)]]
)


def world_of(polys, heights, min_heights=None, *, crs=UTM33, terrain=None, shift=(0.0, 0.0)):
    """A World of ``polys`` (local m) translated by ``shift``."""
    cols = {"height_m": heights}
    if min_heights is not None:
        cols["min_height_m"] = min_heights
    geoms = shapely.transform(np.asarray(polys, dtype=object), lambda c: c + np.asarray(shift))
    return World.from_geodataframe(gpd.GeoDataFrame(cols, geometry=geoms, crs=crs), terrain)


def seg(*pairs):
    """Arrays a, b from ``((ax, ay, az), (bx, by, bz))`` pairs."""
    a = np.array([p[0] for p in pairs], dtype=float)
    b = np.array([p[1] for p in pairs], dtype=float)
    return a, b


# ----------------------------------------------------------------------- one box
@pytest.mark.parametrize("shift", [(0.0, 0.0), (500_000.0, 4_500_000.0)])
def test_box_over_through_beside_and_grazing(shift):
    w = world_of([box(0, 0, 10, 10)], [10.0], shift=shift)
    s = np.array([*shift, 0.0])
    m = 10 * SEGMENT_EPS_M
    a, b = seg(
        ((-5, 5, 10.5), (15, 5, 10.5)),  # over the roof
        ((-5, 5, 5), (15, 5, 5)),  # through the walls
        ((-5, 12, 5), (15, 12, 5)),  # beside
        ((-5, 5, 5), (-1, 5, 5)),  # stops short of the wall
        # Touches the roof edge x = 0 at z = 10 and rises over the roof: grazing.
        ((-10, 5, 0 + m), (10, 5, 20 + m)),  # just above the edge: clear
        ((-10, 5, 0 - m), (10, 5, 20 - m)),  # just below: enters the wall
        # Diagonal over the corner (0, 0, 10).
        ((-5, -5, 10 + m), (5, 5, 10 + m)),
        ((-5, -5, 10 - m), (5, 5, 10 - m)),
    )
    assert w.blocked(a + s, b + s).tolist() == [
        False,
        True,
        False,
        False,
        False,
        True,
        False,
        True,
    ]


def test_endpoints_on_surfaces_do_not_block_themselves():
    w = world_of([box(0, 0, 10, 10)], [10.0])
    a, b = seg(
        ((5, 5, 10), (5, 5, 50)),  # from the roof straight up
        ((5, 5, 10), (40, 5, 30)),  # from the roof, leaving over the edge
        ((20, 5, 0), (20, 5, 100)),  # from the ground
        ((9.9, 5, 10), (10, 5, 10.5)),  # ends right at the roof edge
        ((5, 5, 50), (5, 5, 10)),  # down onto the roof
        ((5, 5, 50), (5, 5, 9.9)),  # down into the building
    )
    assert w.blocked(a, b).tolist() == [False, False, False, False, False, True]
    assert not w.blocked([[3, 3, 10.0]], [[3, 3, 10.0]])[0]  # zero length


# ----------------------------------------------------------------------- courtyard
def test_courtyard_visible_from_above_blocked_from_low_angles():
    w = world_of([COURTYARD], [20.0])
    p = np.array([15.0, 15.0, 0.0])  # courtyard centre, on the ground

    def uav(elev_deg, az_deg, dist=200.0):
        e, z = math.radians(elev_deg), math.radians(az_deg)
        return p + dist * np.array(
            [math.cos(e) * math.cos(z), math.cos(e) * math.sin(z), math.sin(e)]
        )

    # Along +x the line leaves the courtyard after 5 m, where the 20 m wall must be
    # cleared: blocked iff tan(elev) < 20 / 5 (75.96 deg). Towards a courtyard
    # corner the run is 5*sqrt(2) m: threshold atan(20 / 7.07) = 70.53 deg.
    ups = np.array([uav(90, 0), uav(77, 0), uav(75, 0), uav(72, 45), uav(69, 45), uav(30, 90)])
    vis = w.visibility(ups, p[None, :])[:, 0]
    assert vis.tolist() == [True, True, False, True, False, False]
    # and the thresholds themselves, a tenth of a degree either side
    for az, run in ((0, 5.0), (45, 5.0 * math.sqrt(2.0))):
        edge = math.degrees(math.atan2(20.0, run))
        near = np.array([uav(edge + 0.1, az), uav(edge - 0.1, az)])
        assert w.visibility(near, p[None, :])[:, 0].tolist() == [True, False]

    assert w.inside_building([5, 15, 25, 35], [5, 15, 25, 15]).tolist() == [
        True,
        False,
        True,
        False,
    ]
    np.testing.assert_allclose(w.surface_z([5, 15, 35], [5, 15, 15]), [20, 0, 0])


def numpy_rays(a, b, origin):
    """The ray formula in numpy float32 array operations (the reference of geotrack.world.rays)."""
    start = (a - origin).astype(np.float32)
    d = (b - a).astype(np.float32)
    norm2 = d[..., 0] * d[..., 0]
    norm2 += d[..., 1] * d[..., 1]
    norm2 += d[..., 2] * d[..., 2]
    with np.errstate(divide="ignore"):
        s = np.float32(SEGMENT_EPS_M) / np.sqrt(norm2)
    s = np.minimum(s, np.float32(0.5))[..., None]
    step = d * s
    return np.concatenate([start + step, d - step * np.float32(2.0)], axis=-1)


def test_rays_match_the_formula_for_pairs_and_all_pairs():
    from geotrack.world.rays import grid_rays, pair_rays

    rng = np.random.default_rng(6)
    origin = np.array([500_000.0, 4_500_000.0, 20.0])
    a = origin + rng.uniform(-1500, 1500, (300, 3))
    b = origin + rng.uniform(-300, 300, (40, 3))
    b[0] = a[0]  # zero length: no direction
    pa, pb = np.repeat(a, 40, axis=0), np.tile(b, (300, 1))
    eps = np.float32(SEGMENT_EPS_M)
    pairs = np.empty((len(pa), 6), dtype=np.float32)
    assert pair_rays(pa, pb, origin, eps, pairs) == -1
    d = pb - pa
    length = np.linalg.norm(d, axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = np.nan_to_num(d / length)
    # float32 steps of coordinates below 2048 m: 1.2e-4 m
    np.testing.assert_allclose(pairs[:, :3], pa - origin + SEGMENT_EPS_M * unit, atol=3e-4)
    np.testing.assert_allclose(pairs[:, 3:], d - 2 * SEGMENT_EPS_M * unit, atol=3e-4)
    assert (pairs[0, 3:] == 0).all()
    # the same bits as the numpy formula, for pairs and for all pairs of two sets
    np.testing.assert_array_equal(pairs.view(np.int32), numpy_rays(pa, pb, origin).view(np.int32))
    grid = np.empty((300, 40, 6), dtype=np.float32)
    assert grid_rays(a, b, origin, eps, grid) == -1
    np.testing.assert_array_equal(grid.reshape(-1, 6).view(np.int32), pairs.view(np.int32))
    # non-finite input: the index of the first bad segment
    pb[77, 1] = np.nan
    assert pair_rays(pa, pb, origin, eps, pairs) == 77
    b[5, 2] = np.inf
    assert grid_rays(a, b, origin, eps, grid) == 5


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_points_are_input_errors(bad):
    w = world_of([box(0, 0, 10, 10)], [10.0])
    p = np.array([[20.0, 0.0, 1.5], [30.0, 1.0, 2.0]])
    q = p + [0.0, 0.0, 100.0]
    broken = p.copy()
    broken[1, 0] = bad
    with pytest.raises(InputError, match=r"b: point 1 has a non-finite coordinate"):
        w.blocked(p, broken)
    with pytest.raises(InputError, match=r"a: point 1 has a non-finite coordinate"):
        w.blocked(broken, q)
    with pytest.raises(InputError, match=r"ground: point 1 has a non-finite coordinate"):
        w.visibility(q, broken)
    with pytest.raises(InputError, match=r"uav: point 1 has a non-finite coordinate"):
        w.visibility(broken, p)
    with pytest.raises(InputError, match=r"ground: point 1 has a non-finite coordinate"):
        w.visibility(np.empty((0, 3)), broken)
    with pytest.raises(InputError, match=r"points: point 1 has a non-finite coordinate"):
        w.clearance(broken)
    assert w.blocked(p, q).tolist() == [False, False]  # the finite ones still work


def test_blocked_needs_as_many_starts_as_ends():
    w = world_of([box(0, 0, 10, 10)], [10.0])
    with pytest.raises(InputError, match="same number of points, got 2 and 3"):
        w.blocked(np.zeros((2, 3)), np.ones((3, 3)))


def test_large_batches_work_in_a_forked_child():
    import multiprocessing

    w = world_of([box(0, 0, 10, 10)], [10.0])
    n = 70_000
    a = np.tile([-5.0, 5.0, 5.0], (n, 1))
    b = np.tile([15.0, 5.0, 5.0], (n, 1))
    assert w.blocked(a, b).all()  # Embree's threads now exist in the parent
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    # With fork the child inherits w, a and b (a World cannot be pickled).
    child = ctx.Process(target=lambda: send.send(int(w.blocked(a, b).sum())))
    child.start()
    assert recv.poll(60), "forked child hung in World.blocked"
    assert recv.recv() == n
    child.join(10)


def test_visibility_in_chunks_matches_blocked(monkeypatch):
    import geotrack.world.sight as world_module

    w = world_of([COURTYARD, box(40, 0, 50, 10)], [20.0, 8.0])
    rng = np.random.default_rng(5)
    uav = np.column_stack([rng.uniform(-50, 100, 7), rng.uniform(-50, 100, 7), np.full(7, 60.0)])
    ground = np.column_stack([rng.uniform(-10, 60, 40), rng.uniform(-10, 40, 40), np.zeros(40)])
    monkeypatch.setattr(world_module, "_CHUNK_RAYS", 90)  # 2 UAV rows per Embree call
    vis = w.visibility(uav, ground)
    for k in range(7):
        np.testing.assert_array_equal(vis[k], ~w.blocked(np.repeat(uav[k : k + 1], 40, 0), ground))
    assert 0 < vis.mean() < 1


# ----------------------------------------------------------------------- overhang
def test_overhang_with_min_height():
    w = world_of([box(0, 0, 10, 10)], [10.0], [5.0])
    a, b = seg(
        ((-5, 5, 2), (15, 5, 2)),  # under the overhang
        ((-5, 5, 7), (15, 5, 7)),  # through it
        ((-5, 5, 0), (15, 5, 4)),  # climbs to 4 m: still under the 5 m base
        ((-5, 5, 0), (15, 5, 12)),  # climbs through the slab
    )
    assert w.blocked(a, b).tolist() == [False, True, False, True]
    row = w.buildings.iloc[0]
    assert (row.ground_m, row.base_m, row.top_m) == (0.0, 5.0, 10.0)
    # Under the overhang: 3.5 m to the slab, 1.5 m to the ground plane; inside the
    # solid: negative, 2 m to the nearest face (the slab bottom at 5 m).
    c = w.clearance(np.array([[5, 5, 3.5], [5, 5, 7.0], [5, 5, 13.0], [25, 5, 4.0]]))
    np.testing.assert_allclose(c, [1.5, -2.0, 3.0, 4.0], atol=1e-5)


@pytest.mark.parametrize("dem", [False, True])
def test_paths_clear_is_the_decision_of_every_clearance(tmp_path, dem):
    # Circles of every kind over towers, a 120 m wide slab (a point deep inside it is more
    # than 30 m from every face) and an overhang, on flat ground or a slope, at altitudes
    # 5 cm either side of the thresholds: World.paths_clear, which skips the distances its
    # Lipschitz bounds settle, decides as every point's World.clearance does.
    ox, oy = 500_000.0, 4_500_000.0
    terrain = None
    if dem:
        slope = write_dem(tmp_path, lambda x, y: 0.05 * x + 0 * y, (-600, -600, 600, 600), res=10)
        terrain = read_dem(slope, crs=UTM33)
    rng = np.random.default_rng(7)
    polys = [box(x, y, x + 15, y + 15) for x, y in rng.uniform(-300, 300, (40, 2))]
    polys += [box(330, -60, 450, 60), box(200, -100, 230, -70)]
    heights = list(rng.uniform(10, 140, 40)) + [100.0, 60.0]
    mins = [0.0] * 41 + [40.0]
    w = world_of(polys, heights, mins, terrain=terrain, shift=(ox, oy))
    m, n = 300, 160
    centres = np.array([ox, oy]) + rng.uniform(-300, 300, (m, 2))
    radii = rng.uniform(20, 150, m)
    centres[:5], radii[:5] = [ox + 390.0, oy], [5.0, 10.0, 15.0, 20.0, 25.0]  # in the slab
    theta = 2 * np.pi * np.arange(n) / n
    alt = rng.choice([20.0, 50.0, 70.0, 90.0, 130.0, 170.0], m)[:, None]
    alt = alt + rng.choice([-0.05, 0.0, 0.05], (m, 1))
    alt[:5] = 50.0
    pts = np.stack(
        [
            centres[:, :1] + radii[:, None] * np.cos(theta),
            centres[:, 1:] + radii[:, None] * np.sin(theta),
            np.broadcast_to(alt, (m, n)),
        ],
        axis=-1,
    )
    margin = np.pi * radii / n
    every = w.clearance(pts.reshape(-1, 3)).reshape(m, n)
    expect = (every - margin[:, None] >= 30.0).all(axis=1)
    assert 20 < expect.sum() < m - 20  # both answers occur
    assert (every < 0).any(axis=1).sum() > 5  # paths through solids
    assert (every < -35.0).any()  # ... and points deep inside the slab, far from every face
    assert w.paths_clear(pts, 30.0, margin).tolist() == expect.tolist()
    # scattered points (no path order) and a zero clearance decide alike
    shuffled = pts[:, rng.permutation(n)]
    assert w.paths_clear(shuffled, 30.0, margin).tolist() == expect.tolist()
    zero = (every >= 0.0).all(axis=1)
    assert w.paths_clear(pts, 0.0, np.zeros(m)).tolist() == zero.tolist()


# ----------------------------------------------------------------------- terrain
def ridge(height):
    """Ground 0 except a ridge along x = 0 (local m), peak ``height``, 50 m half-width."""
    return lambda x, y: np.maximum(0.0, height * (1 - np.abs(x) / 50.0)) + 0 * y


@pytest.mark.parametrize(
    "crs",
    [
        UTM33,
        CRS.from_proj4(
            "+proj=tmerc +lat_0=40 +lon_0=15 +k=1 +x_0=0 +y_0=0 +ellps=GRS80 +units=m"
        ).to_wkt(),
    ],
    ids=["utm", "custom-tm"],
)
def test_dem_ridge_blocks_and_lower_ridge_does_not(tmp_path, crs):
    bounds = (-300, -300, 300, 300)
    origin = (500_000.0, 4_500_000.0) if crs == UTM33 else (0.0, 0.0)
    for height, expect in ((30.0, True), (5.0, False)):
        path = write_dem(
            tmp_path, ridge(height), bounds, res=10, crs=crs, origin=origin, name=f"r{height:g}.tif"
        )
        terrain = read_dem(path, crs=UTM33)
        w = World.from_geodataframe(None, terrain)
        to_w = Transformer.from_crs(CRS.from_user_input(crs), w.crs, always_xy=True)
        x, y = to_w.transform(
            np.array([-200.0, 200.0]) + origin[0], np.array([0.0, 0.0]) + origin[1]
        )
        a = np.array([[x[0], y[0], 10.0]])
        b = np.array([[x[1], y[1], 10.0]])
        assert w.blocked(a, b)[0] == expect
        # Just above the summit always clears, through the middle of it always blocks.
        top = np.array([[x[0], y[0], height + 1.0]]), np.array([[x[1], y[1], height + 1.0]])
        assert not w.blocked(*top)[0]
        mid = np.array([[x[0], y[0], height / 2]]), np.array([[x[1], y[1], height / 2]])
        assert w.blocked(*mid)[0]
        assert w.buildings.empty and w.n_triangles > 0


def test_buildings_stand_on_terrain_and_ground_points_see_up(tmp_path):
    slope = write_dem(tmp_path, lambda x, y: 100 + 0.1 * x + 0 * y, (-200, -200, 200, 200), res=10)
    terrain = read_dem(slope, crs=UTM33)
    ox, oy = 500_000.0, 4_500_000.0
    w = world_of([box(0, 0, 20, 20)], [15.0], [2.0], terrain=terrain, shift=(ox, oy))
    row = w.buildings.iloc[0]
    assert row.ground_m == pytest.approx(100.0, abs=1e-4)  # lowest corner, x = 0
    assert row.base_m == pytest.approx(102.0, abs=1e-4)
    assert row.top_m == pytest.approx(115.0, abs=1e-4)
    # Points on the sloping ground (exact surface) are not blocked by the ground.
    rng = np.random.default_rng(3)
    gx = rng.uniform(-150, -20, 200) + ox
    gy = rng.uniform(-150, 150, 200) + oy
    ground = np.column_stack([gx, gy, w.ground_z(gx, gy)])
    assert np.allclose(ground[:, 2], 100 + 0.1 * (gx - ox), atol=1e-4)
    assert not w.blocked(ground, ground + [0, 0, 100]).any()
    # A point 1 m below the slope is blocked from above and has negative clearance.
    under = ground - [0, 0, 1.0]
    assert w.blocked(under, under + [0, 0, 100]).all()
    assert (w.clearance(under) < 0).all()
    np.testing.assert_allclose(w.surface_z(ox + 10, oy + 10), 115.0, atol=1e-3)


def test_dem_not_covering_the_buildings(tmp_path):
    path = write_dem(tmp_path, lambda x, y: 0 * x + 0 * y, (0, 0, 100, 100), name="small.tif")
    terrain = read_dem(path, crs=UTM33)
    with pytest.raises(InputError, match=r"small\.tif: DEM does not cover 1 of 2 buildings"):
        world_of(
            [box(10, 10, 20, 20), box(150, 10, 170, 20)],
            [5.0, 5.0],
            terrain=terrain,
            shift=(5e5, 4.5e6),
        )


def test_bad_inputs():
    with pytest.raises(InputError, match="no buildings and no DEM"):
        World.from_geodataframe(None)
    with pytest.raises(InputError, match="no buildings and no DEM"):
        World.from_files()
    empty = gpd.GeoDataFrame({"height_m": []}, geometry=[], crs=UTM33)
    with pytest.raises(InputError, match="no buildings and no DEM"):
        World.from_geodataframe(empty)
    nocrs = gpd.GeoDataFrame({"height_m": [5.0]}, geometry=[box(0, 0, 1, 1)])
    with pytest.raises(InputError, match="no CRS"):
        World.from_geodataframe(nocrs)
    assert World.from_geodataframe(nocrs, crs=UTM33).crs.to_epsg() == 32633
    with pytest.raises(InputError, match="height_m"):
        world_of([box(0, 0, 1, 1)], [0.0])
    with pytest.raises(InputError, match="min_height_m >= height_m"):
        world_of([box(0, 0, 1, 1)], [5.0], [5.0])
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        world_of([box(0, 0, 1, 1)], [5.0]).blocked(np.zeros((2, 2)), np.zeros((2, 2)))


@pytest.mark.parametrize("crs", ["EPSG:3857", "EPSG:32633"])
def test_a_crs_that_distorts_distances_is_refused(tmp_path, crs):
    # New York buildings in Web Mercator (a map metre is 1.32 m there) or in a UTM
    # zone 89 degrees of longitude away (scale 1.53): radii and clearances would be wrong
    path = write_box_city(
        tmp_path, [[0, 0, 20, 20, 10]], crs="EPSG:32618", origin=(583_000.0, 4_507_000.0)
    )
    gdf = gpd.read_file(path).to_crs(crs).assign(height_m=10.0)
    for make in (lambda: World.from_geodataframe(gdf), lambda: World.from_files(path, crs=crs)):
        with pytest.raises(InputError, match=r"distorts distances by .*EPSG:32618") as err:
            make()
        assert crs in str(err.value)
    assert World.from_files(path).crs.to_epsg() == 32618  # the local zone is accepted


def test_frames_and_report():
    lonlat = gpd.GeoDataFrame(
        {"height_m": [12.0, 8.0]},
        geometry=[box(13.40, 52.52, 13.4003, 52.5202), box(13.401, 52.52, 13.4012, 52.5201)],
        crs="EPSG:4326",
    )
    w = World.from_geodataframe(lonlat)
    assert w.crs.to_epsg() == 32633  # Berlin's UTM zone
    x, y = w.to_local(13.40, 52.52)
    lon, lat = w.to_lonlat(x, y)
    assert (lon, lat) == pytest.approx((13.40, 52.52), abs=1e-9)
    assert shapely.distance(shapely.Point(x, y), w.buildings.geometry[0].boundary) < 1e-6
    xmin, ymin, xmax, ymax = w.bounds
    np.testing.assert_allclose(w.bounds, w.buildings.total_bounds)
    np.testing.assert_allclose(w.origin[:2], [(xmin + xmax) / 2, (ymin + ymax) / 2])
    assert w.n_triangles == 2 * (2 * 4 + 2 * 2)  # walls + roof + floor per box
    assert w.z_range == (0.0, 12.0)  # flat ground, the taller roof
    assert w.report.kept == 2 and w.report.height_sources["height"] == 2
    assert "2 buildings" in repr(w) and "EPSG:32633" in repr(w)


def check_terrain_against_sampling(terrain, n=2000, samples=1500, seed=0):
    """World.blocked vs the terrain profile sampled densely along each segment."""
    w = World.from_geodataframe(None, terrain)
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = terrain.bounds
    a = np.column_stack([rng.uniform(xmin, xmax, n), rng.uniform(ymin, ymax, n)])
    r, th = rng.uniform(100, 1500, n), rng.uniform(0, 2 * np.pi, n)
    b = np.clip(a + np.column_stack([r * np.cos(th), r * np.sin(th)]), [xmin, ymin], [xmax, ymax])
    a = np.column_stack([a, terrain.ground_z(*a.T) + rng.uniform(1, 30, n)])
    b = np.column_stack([b, terrain.ground_z(*b.T) + rng.uniform(1, 30, n)])
    on_dem = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)  # NaN ground: no segment
    a, b = a[on_dem], b[on_dem]
    t = np.linspace(0, 1, samples)
    p = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    gap = p[..., 2] - terrain.ground_z(p[..., 0], p[..., 1])
    # Between samples the segment and the surface are both linear per piece; the
    # gap can dip by at most (steepest ground gradient + segment slope) x half the
    # horizontal spacing.
    slope = max(
        np.nanmax(np.abs(np.diff(terrain.z, axis=1))) / terrain.dx,
        np.nanmax(np.abs(np.diff(terrain.z, axis=0))) / terrain.dy,
    ) * np.sqrt(2)
    run = np.linalg.norm((b - a)[:, :2], axis=1)
    step = run / (samples - 1)  # horizontal sample spacing (m)
    tol = (slope + np.abs(b[:, 2] - a[:, 2]) / run) * step / 2
    blocked_bf = gap.min(axis=1) < 0
    decided = np.abs(gap.min(axis=1)) > tol
    assert decided.mean() > 0.8
    np.testing.assert_array_equal(w.blocked(a, b)[decided], blocked_bf[decided])
    assert 0.05 < blocked_bf.mean() < 0.95  # both outcomes well represented


def test_terrain_occlusion_against_sampled_profiles(tmp_path):
    def hills(x, y):
        return 80 * np.exp(-((x - 200) ** 2 + y**2) / 3e4) + 40 * np.sin(x / 90) * np.cos(y / 70)

    path = write_dem(tmp_path, hills, (-1000, -1000, 1000, 1000), res=20)
    check_terrain_against_sampling(read_dem(path, crs=UTM33))


@pytest.mark.shared_data
def test_terrain_occlusion_on_cape_town():
    path = SHARED_DATA / "capetown_woodstock_dem_utm34s.tif"
    if not path.is_file():
        pytest.skip(f"{path} not available")
    check_terrain_against_sampling(read_dem(path), seed=1)


# ----------------------------------------------------------------------- files
def test_from_files_buildings_in_lonlat_on_a_custom_tm_dem(tmp_path):
    tm = CRS.from_proj4("+proj=tmerc +lat_0=40 +lon_0=15 +k=1 +x_0=0 +y_0=0 +ellps=GRS80 +units=m")
    origin = (100.0, 200.0)  # local (0, 0) in the TM frame
    city = write_box_city(
        tmp_path,
        [(0, 0, 20, 20, 15.0), (60, 0, 80, 30, 30.0)],
        crs=tm.to_wkt(),
        origin=origin,
        out_crs="EPSG:4326",
    )
    dem = write_dem(
        tmp_path,
        lambda x, y: 50 + 0.2 * y + 0 * x,
        (-100, -100, 200, 200),
        crs=tm.to_wkt(),
        origin=origin,
    )
    w = World.from_files(city, dem)
    assert w.crs.to_epsg() == 32633 and w.terrain.crs == w.crs  # buildings decide the CRS
    assert len(w.buildings) == 2 and w.report.kept == 2
    assert any("reprojected" in n for n in w.report.notes)
    # Ground is 50 + 0.2 y in the TM frame: the lowest footprint points are at y = 0.
    np.testing.assert_allclose(w.buildings["ground_m"], [50.0, 50.0], atol=0.05)
    np.testing.assert_allclose(w.buildings["top_m"], [65.0, 80.0], atol=0.05)
    # Between the two boxes at 20 m above ground: blocked by the 30 m box, not by the 15 m one.
    to_w = Transformer.from_crs(tm, w.crs, always_xy=True)
    x, y = to_w.transform(np.array([-20.0, 40.0, 100.0]) + 100, np.array([10.0, 10.0, 10.0]) + 200)
    z = w.ground_z(x, y) + 20.0
    pts = np.column_stack([x, y, z])
    assert w.blocked(pts[[0, 1]], pts[[1, 2]]).tolist() == [False, True]

    dem_only = World.from_files(dem=dem)
    assert dem_only.crs.to_epsg() == 32633 and dem_only.buildings.empty

    far = write_dem(tmp_path, lambda x, y: 0 * x + 0 * y, (500, 500, 700, 700), name="far.tif")
    with pytest.raises(InputError, match=r"far\.tif: DEM does not cover the buildings' extent"):
        World.from_files(city, far)
    with pytest.raises(InputError, match=r"nothere\.tif: no such file"):
        World.from_files(city, tmp_path / "nothere.tif")


def test_from_files_bbox_crops_the_dem(tmp_path):
    city = write_box_city(tmp_path, [(0, 0, 20, 20, 10.0), (300, 300, 320, 320, 10.0)])
    dem = write_dem(tmp_path, lambda x, y: 5 + 0.01 * x + 0 * y, (-500, -500, 1000, 1000))
    ox, oy = 500_000.0, 4_500_000.0
    # A window (World CRS metres) that holds only the first box, half of it.
    bbox = (ox + 10, oy - 50, ox + 60, oy + 50)
    w = World.from_files(city, dem, crs=UTM33, bbox=bbox, bbox_crs=UTM33)
    assert len(w.buildings) == 1
    xmin, ymin, xmax, ymax = w.terrain.bounds
    # Nodes every 10 m at cell centres (local -495, -485, ...): the first node at or
    # before the building's x = 0 is -5, the first at or after the bbox's 60 is 65.
    assert (xmin - ox, ymin - oy, xmax - ox, ymax - oy) == pytest.approx((-5, -55, 65, 55))
    assert w.bounds == pytest.approx((ox - 5, oy - 55, ox + 65, oy + 55))
    assert any("cropped to the bbox" in n for n in w.report.notes)
    np.testing.assert_allclose(w.buildings["ground_m"], [5.0], atol=1e-4)


@pytest.mark.shared_data
def test_from_files_on_shared_data():
    nyc = SHARED_DATA / "nyc_union_square.geojson"
    cape = SHARED_DATA / "capetown_woodstock_dem_utm34s.tif"
    if not (nyc.is_file() and cape.is_file()):
        pytest.skip("../shared/data not available")
    w = World.from_files(nyc)
    assert w.crs.to_epsg() == 32618 and len(w.buildings) == 67 and w.n_triangles > 0
    x = w.buildings.geometry.representative_point()
    assert w.inside_building(x.x.to_numpy(), x.y.to_numpy()).all()
    np.testing.assert_allclose(
        w.surface_z(x.x.to_numpy(), x.y.to_numpy()), w.buildings["top_m"], atol=1e-3
    )
    t = World.from_files(dem=cape)
    assert t.crs.to_epsg() == 32734 and t.terrain.z.shape == (129, 110)


# ----------------------------------------------------------------------- brute force
def brute_blocked(a, b, polys, base, top, grow=0.0):
    """Independent 2.5-D check: segment against vertical prisms, with shapely only.

    ``grow`` > 0 inflates every prism by that many metres (footprint buffer,
    base and roof moved out); < 0 deflates it.
    """
    if grow:
        polys = shapely.buffer(polys, grow, join_style="mitre")
        base, top = base - grow, top + grow
    lines = shapely.linestrings(np.stack([a[:, :2], b[:, :2]], axis=1))
    li, pj = shapely.STRtree(polys).query(lines, predicate="intersects")
    parts, part_of = shapely.get_parts(
        shapely.intersection(lines[li], polys[pj]), return_index=True
    )
    keep = ~shapely.is_empty(parts)
    parts, part_of = parts[keep], part_of[keep]
    xy, coord_of = shapely.get_coordinates(parts, return_index=True)
    seg_i = li[part_of][coord_of]
    d = b[seg_i, :2] - a[seg_i, :2]
    s = np.einsum("ij,ij->i", xy - a[seg_i, :2], d) / np.einsum("ij,ij->i", d, d)
    first = np.searchsorted(coord_of, np.arange(len(parts)))
    smin = np.minimum.reduceat(s, first)
    smax = np.maximum.reduceat(s, first)
    i, j = li[part_of], pj[part_of]
    za = a[i, 2] + smin * (b[i, 2] - a[i, 2])
    zb = a[i, 2] + smax * (b[i, 2] - a[i, 2])
    hit = (smax > smin) & (np.minimum(za, zb) < top[j]) & (np.maximum(za, zb) > base[j])
    out = np.zeros(len(a), dtype=bool)
    out[i[hit]] = True
    return out


def in_solid(p, polys, base, top):
    """True where point ``p`` is inside (or on) a prism, by shapely containment."""
    i, j = shapely.STRtree(polys).query(shapely.points(p[:, :2]), predicate="intersects")
    inside = np.zeros(len(p), dtype=bool)
    inside[i[(base[j] <= p[i, 2]) & (p[i, 2] <= top[j])]] = True
    return inside


def random_segments(bounds, zmax, n, rng):
    """Half free-floating segments, half ground-to-UAV lines of sight (up to 300 m long)."""
    xmin, ymin, xmax, ymax = bounds
    h = n // 2
    a = np.column_stack(
        [rng.uniform(xmin, xmax, n), rng.uniform(ymin, ymax, n), rng.uniform(0, zmax, n)]
    )
    r, th = rng.uniform(5, 300, n), rng.uniform(0, 2 * np.pi, n)
    b = a + np.column_stack([r * np.cos(th), r * np.sin(th), np.zeros(n)])
    b[:, 2] = rng.uniform(0, zmax, n)
    a[h:, 2] = 1.5
    b[h:, 2] = rng.uniform(zmax, 3 * zmax, n - h)
    return a, b


def check_against_brute_force(gdf, n=6000, seed=0):
    w = World.from_geodataframe(gdf)
    b_ = w.buildings
    polys, base, top = b_.geometry.values, b_["base_m"].to_numpy(), b_["top_m"].to_numpy()
    rng = np.random.default_rng(seed)
    a, b = random_segments(w.bounds, float(top.max()) * 1.2, n, rng)
    # Lines of sight join points in free space; a segment wholly inside a solid
    # crosses no surface (World.blocked reports it clear), so resample those ends.
    for p in (a, b):
        bad = in_solid(p, polys, base, top)
        while bad.any():
            p[bad] = random_segments(w.bounds, float(top.max()) * 1.2, 2 * int(bad.sum()), rng)[0][
                : int(bad.sum())
            ]
            bad = in_solid(p, polys, base, top)
    got = w.blocked(a, b)
    sure = brute_blocked(a, b, polys, base, top, grow=-1e-3)
    maybe = brute_blocked(a, b, polys, base, top, grow=1e-3)
    # Where shrunk and grown prisms agree, the segment is further than 1e-3 m from
    # any face, edge or corner and the exact answer is that common value.
    decided = sure == maybe
    assert (~decided).sum() <= n // 500, f"{(~decided).sum()} segments within 1e-3 m"
    np.testing.assert_array_equal(got[decided], sure[decided])
    assert 0.1 < sure.mean() < 0.9  # a meaningful mix of blocked and clear
    return w, a, b, got


def fixture_city(n=300, seed=7):
    """Rotated boxes, L-shapes, courtyards and overhangs on a 600 m square."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(0, 600, (n, 2))
    w, h = rng.uniform(8, 30, n), rng.uniform(8, 30, n)
    polys = shapely.box(c[:, 0] - w / 2, c[:, 1] - h / 2, c[:, 0] + w / 2, c[:, 1] + h / 2)
    kind = np.arange(n) % 3
    cut = shapely.box(c[:, 0], c[:, 1], c[:, 0] + w, c[:, 1] + h)
    inner = shapely.box(c[:, 0] - w / 5, c[:, 1] - h / 5, c[:, 0] + w / 5, c[:, 1] + h / 5)
    polys = np.where(kind == 1, shapely.difference(polys, cut), polys)  # L-shapes
    polys = np.where(kind == 2, shapely.difference(polys, inner), polys)  # courtyards
    # Rotate each footprint about its own centre, all at once.
    xy, owner = shapely.get_coordinates(polys, return_index=True)
    angle = rng.uniform(0, np.pi / 2, n)[owner]
    rel = xy - c[owner]
    cos, sin = np.cos(angle), np.sin(angle)
    rotated = c[owner] + np.column_stack(
        [cos * rel[:, 0] - sin * rel[:, 1], sin * rel[:, 0] + cos * rel[:, 1]]
    )
    polys = shapely.set_coordinates(polys.copy(), rotated)
    heights = rng.uniform(5, 60, n)
    mins = np.where(rng.random(n) < 0.1, heights * 0.4, 0.0)
    gdf = gpd.GeoDataFrame({"height_m": heights, "min_height_m": mins}, geometry=polys, crs=UTM33)
    # Overlapping footprints are fine for LOS; keep them as separate solids.
    return gdf


def test_brute_force_on_generated_city_and_utm_translation():
    gdf = fixture_city()
    assert (shapely.get_num_interior_rings(gdf.geometry.values) == 1).sum() >= 50
    w, a, b, got = check_against_brute_force(gdf)
    shift = np.array([500_000.0, 4_500_000.0])
    moved = gdf.set_geometry(shapely.transform(gdf.geometry.values, lambda c: c + shift))
    w2 = World.from_geodataframe(moved)
    s3 = np.array([*shift, 0.0])
    np.testing.assert_array_equal(w2.blocked(a + s3, b + s3), got)


def real_buildings(name):
    path = SHARED_DATA / name
    if not path.is_file():
        pytest.skip(f"{path} not available")
    gdf = gpd.read_file(path)
    gdf = gdf[gdf.geom_type.isin(["Polygon", "MultiPolygon"])].explode(index_parts=False)
    gdf = gdf[gdf.is_valid & ~gdf.is_empty]
    height = pd.to_numeric(
        gdf.get("height", pd.Series(index=gdf.index, dtype=object))
        .astype(str)
        .str.extract(r"([\d.]+)")[0],
        errors="coerce",
    )
    gdf = gdf.assign(height_m=height.where(height > 0, 10.0).fillna(10.0).to_numpy())
    utm = estimate_utm_crs(*gdf.total_bounds)
    return gdf[["height_m", "geometry"]].to_crs(utm)


@pytest.mark.slow
@pytest.mark.shared_data
@pytest.mark.parametrize("name", ["nyc_union_square.geojson", "berlin_prenzlauer_berg.geojson"])
def test_brute_force_on_real_buildings(name):
    gdf = real_buildings(name)
    assert len(gdf) > 50
    check_against_brute_force(gdf, seed=len(gdf))
