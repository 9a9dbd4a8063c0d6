"""Surface models (DSM): obstacle heightfield, ground for targets, reading."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
import rasterio
import shapely
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, write_dem
from pyproj import CRS, Transformer
from rasterio.transform import Affine

from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.io.dsm import DSM_LOW_M, ground_estimate, no_target_cells
from geotrack.io.rasters import read_surface
from geotrack.io.terrain import Terrain
from geotrack.los.samples import sample_target
from geotrack.world import World

RES = 1.0  # m, DSM cell size
EXTENT = (-50.0, -50.0, 450.0, 450.0)  # local m


def random_city(rng: np.random.Generator, n: int = 25) -> gpd.GeoDataFrame:
    """Non-overlapping boxes, not aligned with the grid, 8-40 m tall, in local 0..400 m."""
    boxes: list[shapely.Polygon] = []
    while len(boxes) < n:
        x, y = rng.uniform(0.0, 370.0, 2)
        w, h = rng.uniform(10.0, 30.0, 2)
        b = shapely.box(x, y, x + w, y + h)
        if not any(b.buffer(6.0).intersects(o) for o in boxes):
            boxes.append(b)
    polys = shapely.transform(np.array(boxes), lambda c: c + np.array(DEFAULT_ORIGIN))
    return gpd.GeoDataFrame(
        {"height_m": rng.uniform(8.0, 40.0, n)}, geometry=polys, crs=DEFAULT_CRS
    )


def rasterise(city: gpd.GeoDataFrame, path, ground=lambda x, y: 0.0 * x + 0.0 * y):
    """A DSM GeoTIFF: at each cell centre the roof of the building over it, else the ground."""
    xmin, ymin, xmax, ymax = EXTENT
    nx, ny = round((xmax - xmin) / RES), round((ymax - ymin) / RES)
    x = xmin + RES * (np.arange(nx) + 0.5)
    y = ymax - RES * (np.arange(ny) + 0.5)
    gx, gy = np.meshgrid(x, y)
    z = ground(gx, gy).astype(float)
    ox, oy = DEFAULT_ORIGIN
    for poly, h in zip(city.geometry, city["height_m"], strict=True):
        inside = shapely.contains_xy(poly, gx + ox, gy + oy)
        z[inside] = np.maximum(z[inside], ground(gx[inside], gy[inside]) + h)
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=nx,
        height=ny,
        count=1,
        dtype="float32",
        crs=DEFAULT_CRS,
        transform=Affine(RES, 0.0, ox + xmin, 0.0, -RES, oy + ymax),
        nodata=-9999.0,
    ) as dst:
        dst.write(z.astype(np.float32), 1)
    return path


def _offset(city: gpd.GeoDataFrame, d: float) -> World:
    """The footprint World with every box grown (d > 0) or shrunk (d < 0) by d metres."""
    grown = city.set_geometry(city.geometry.buffer(d, join_style="mitre"))
    return World.from_geodataframe(grown)


@pytest.fixture(scope="module")
def city_and_dsm(tmp_path_factory):
    rng = np.random.default_rng(7)
    city = random_city(rng)
    path = rasterise(city, tmp_path_factory.mktemp("dsm") / "dsm.tif")
    return city, path


def test_dsm_gives_the_footprints_line_of_sight_away_from_edges(city_and_dsm):
    city, path = city_and_dsm
    footprints = World.from_geodataframe(city)
    surface = World.from_files(dsm=path)
    assert surface.ground_kind == "DSM" and set(surface.mesh_parts()) == {"terrain"}
    # Its raised areas are the footprint table: one per building, at its roof height,
    # covering it to within the cells along its edges.
    fp = surface.buildings
    assert len(fp) == len(city) and set(fp["solid"]) == {"dsm"}
    got = fp.assign(k=[int(np.argmax(city.intersection(g).area)) for g in fp.geometry])
    assert sorted(got["k"]) == list(range(len(city)))
    np.testing.assert_allclose(
        got.sort_values("k")["top_m"], city["height_m"].to_numpy(), atol=1e-4
    )
    inter = [
        g.intersection(city.geometry.iloc[k]).area
        for g, k in zip(got.geometry, got["k"], strict=True)
    ]
    assert np.all(np.asarray(inter) / city.geometry.iloc[got["k"]].area.to_numpy() > 0.99)
    # The DSM surface lies between the city shrunk and grown by 2 cells (its nodes
    # are the cell centres, its triangles span one cell): where those two agree, a
    # segment is 2 cells from every edge it could touch.
    shrunk, grown = _offset(city, -2.0 * RES), _offset(city, 2.0 * RES)
    rng = np.random.default_rng(3)
    n = 20_000
    lo, hi = EXTENT[0] + 2 * RES, EXTENT[2] - 2 * RES  # ends >= 2 cells inside the raster
    a = np.column_stack([rng.uniform(lo, hi, (n, 2)), rng.uniform(0.5, 20.0, n)])
    b = np.column_stack([rng.uniform(lo, hi, (n, 2)), rng.uniform(15.0, 80.0, n)])
    a[:, :2] += DEFAULT_ORIGIN
    b[:, :2] += DEFAULT_ORIGIN
    keep = ~grown.inside_building(a[:, 0], a[:, 1])
    a, b = a[keep], b[keep]
    robust = shrunk.blocked(a, b) == grown.blocked(a, b)
    expected = footprints.blocked(a, b)
    got = surface.blocked(a, b)
    assert robust.mean() > 0.8
    assert 0.2 < expected[robust].mean() < 0.8  # both answers are well represented
    np.testing.assert_array_equal(got[robust], expected[robust])


@pytest.mark.parametrize("with_dem", [False, True])
def test_targets_are_never_placed_on_roofs(city_and_dsm, tmp_path, with_dem):
    city, path = city_and_dsm
    dem = write_dem(tmp_path, lambda x, y: 0.0 * x + 0.0 * y, EXTENT, res=5.0) if with_dem else None
    world = World.from_files(dem=dem, dsm=path)
    assert world.ground_kind == ("DEM" if with_dem else "DSM")
    centre = np.array(city.geometry.iloc[0].centroid.coords[0])  # on a roof
    config = PlanConfig(n_ground=3000, t_opt_s=5.0, target_speed_mps=20.0)
    samples = sample_target(world, centre, config, np.random.default_rng(1))
    xyz = samples.xyz
    # Every sample stands on the ground (z = 0), none on a roof ...
    np.testing.assert_allclose(xyz[:, 2], config.target_height_m, atol=1e-3)
    # ... and none is more than a cell inside a footprint (a corner between nodes).
    deep = shapely.union_all(city.geometry.buffer(-RES).values)
    assert not shapely.contains_xy(deep, xyz[:, 0], xyz[:, 1]).any()
    # A clear line of sight from a sample does not start inside the DSM surface.
    up = xyz + [0.0, 0.0, 500.0]
    assert not world.blocked(xyz, up).any()


def test_ground_rule_flat_and_low_on_a_hill(tmp_path):
    # A 10 % slope with one 25 x 25 m, 15 m building: the slope is ground, the roof is not.
    def hill(x, y):
        return 200.0 + 0.1 * x + 0.0 * y

    x = np.arange(0.0, 200.0, 2.0) + 1.0
    y = np.arange(0.0, 200.0, 2.0) + 1.0
    gx, gy = np.meshgrid(x, y)
    z = hill(gx, gy)
    roof = (np.abs(gx - 100) < 12.5) & (np.abs(gy - 100) < 12.5)
    z[roof] += 15.0
    dsm = Terrain(x, y, z, CRS.from_epsg(32633), source="hill")
    np.testing.assert_allclose(ground_estimate(dsm)[~roof], z[~roof], atol=1e-9)
    mask = no_target_cells(dsm)
    cx, cy = (x[:-1] + x[1:]) / 2, (y[:-1] + y[1:]) / 2
    ccx, ccy = np.meshgrid(cx, cy)
    near = (np.abs(ccx - 100) < 15.5) & (np.abs(ccy - 100) < 15.5)
    on_roof = (np.abs(ccx - 100) < 11) & (np.abs(ccy - 100) < 11)
    assert mask.cells[on_roof].all()
    assert not mask.cells[~near].any()
    assert mask.contains([100.0, 20.0], [100.0, 20.0]).tolist() == [True, False]
    # A steeper slope than DSM_MAX_SLOPE is no ground even where it is "low".
    steep = Terrain(x, y, 0.5 * gx, CRS.from_epsg(32633), source="steep")
    assert no_target_cells(steep).cells.all()
    # With a DEM, "low" is the height above the DEM.
    dem = Terrain(x, y, hill(gx, gy), CRS.from_epsg(32633), source="dem")
    with_dem = no_target_cells(Terrain(x, y, z + 0.9 * DSM_LOW_M, dsm.crs, "s"), dem)
    assert not with_dem.cells[~near].any() and with_dem.cells[on_roof].all()


def test_dsm_with_a_dem_is_an_obstacle_layer_in_the_scene(city_and_dsm, tmp_path):
    city, path = city_and_dsm
    dem = write_dem(tmp_path, lambda x, y: 0.0 * x + 0.0 * y, EXTENT, res=5.0)
    world = World.from_files(dem=dem, dsm=path)
    parts = world.mesh_parts()
    assert set(parts) == {"terrain", "dsm"}
    assert world.n_triangles == sum(len(t) for _, t in parts.values())
    assert "dsm" in world.extents and "terrain" in world.extents
    # The DSM's known extent is its raster (cell centres), about 499 x 499 m.
    assert world.extents["dsm"].area == pytest.approx(499.0 * 499.0, rel=1e-6)
    # A segment through the tallest building at half its height is blocked.
    tall = city.iloc[int(city["height_m"].argmax())]
    cx, cy = tall.geometry.centroid.coords[0]
    z = tall["height_m"] / 2
    a, b = [[cx - 40.0, cy, z]], [[cx + 40.0, cy, z]]
    assert world.blocked(a, b).tolist() == [True]
    assert any("DSM" in n and "targets only where" in n for n in world.report.notes)


def test_dsm_in_a_custom_wkt_crs(tmp_path):
    tm = CRS.from_proj4("+proj=tmerc +lat_0=40 +lon_0=15 +k=1 +x_0=0 +y_0=0 +ellps=GRS80 +units=m")

    def wall(x, y):  # a 30 m wall across x = 100 .. 110 (local TM metres)
        return np.where((x > 100) & (x < 110), 30.0, 0.0) + 0.0 * y

    path = write_dem(tmp_path, wall, (0, 0, 200, 200), res=2.0, crs=tm.to_wkt(), origin=(0, 0))
    world = World.from_files(dsm=path)
    assert world.crs.to_epsg() == 32633
    to_w = Transformer.from_crs(tm, world.crs, always_xy=True)
    x, y = to_w.transform([60.0, 160.0, 60.0], [100.0, 100.0, 150.0])
    pts = np.column_stack([x, y, [5.0, 5.0, 5.0]])
    assert world.blocked(pts[[0, 0]], pts[[1, 2]]).tolist() == [True, False]


def test_dsm_bad_input(tmp_path):
    with pytest.raises(InputError, match=r"nothere\.tif: no such file"):
        read_surface(tmp_path / "nothere.tif", kind="DSM")
    bad = tmp_path / "bad.tif"
    bad.write_text("not a raster")
    with pytest.raises(InputError, match=r"bad\.tif: not a raster"):
        World.from_files(dsm=bad)


def test_merged_flat_runs_are_the_same_surface(city_and_dsm):
    import open3d as o3d

    _, path = city_and_dsm
    dsm = read_surface(path, kind="DSM")
    origin = np.array([OX := DEFAULT_ORIGIN[0], OY := DEFAULT_ORIGIN[1], 0.0]) + [200, 200, 0]
    scenes, counts = {}, {}
    for merge in (False, True):
        v, t = dsm.mesh(origin, merge_flat=merge)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(t.astype(np.uint32))
        )
        scenes[merge], counts[merge] = scene, len(t)
    assert counts[True] < counts[False] / 10  # flat ground and roofs: long runs
    rng = np.random.default_rng(8)
    n = 20_000
    px, py = rng.uniform(-45, 445, n) + OX, rng.uniform(-45, 445, n) + OY
    down = np.zeros((n, 6), np.float32)
    down[:, 0], down[:, 1], down[:, 2], down[:, 5] = px - origin[0], py - origin[1], 100.0, -1.0
    t_hit = scenes[True].cast_rays(o3d.core.Tensor(down))["t_hit"].numpy()
    # float32 vertices: on a 30 m wall across one cell 1e-5 m across is 3e-4 m up
    np.testing.assert_allclose(100.0 - t_hit, dsm.ground_z(px, py), atol=1e-3)
    a = np.column_stack([px, py, rng.uniform(0.5, 20, n)]) - origin
    b = np.column_stack([rng.uniform(-45, 445, (n, 2)) + [OX, OY], rng.uniform(15, 80, n)]) - origin
    rays = o3d.core.Tensor(np.hstack([a, b - a]).astype(np.float32))
    hit = {m: s.test_occlusions(rays, tnear=0.0, tfar=1.0).numpy() for m, s in scenes.items()}
    assert 0.1 < hit[False].mean() < 0.9
    np.testing.assert_array_equal(hit[True], hit[False])
