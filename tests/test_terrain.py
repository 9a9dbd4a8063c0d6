"""Terrain: the piecewise-linear surface, footprint minima and DEM reading."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
import rasterio
from pyproj import CRS, Transformer
from rasterio.transform import from_origin
from shapely import Polygon, box

from geotrack.errors import InputError
from geotrack.io.geotiff import write_geotiff
from geotrack.io.rasters import MAX_FILL_CELLS, read_dem
from geotrack.io.report import LoadReport
from geotrack.io.terrain import Terrain

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
CAPE_TOWN = SHARED / "capetown_woodstock_dem_utm34s.tif"
UTM33 = CRS.from_epsg(32633)
# A Transverse Mercator with no EPSG code (lon_0 = 15.5 E, odd false origin).
CUSTOM_TM = CRS.from_proj4(
    "+proj=tmerc +lat_0=45 +lon_0=15.5 +k=0.9999 +x_0=20000 +y_0=30000 +ellps=WGS84 +units=m"
)
F32_MAX = float(np.finfo(np.float32).max)


def write_tif(path, z_rows_north_first, x0, y_top, res, crs, nodata=None):
    """A single-band float32 GeoTIFF; pixel (0, 0) covers [x0, x0+res] x [y_top-res, y_top]."""
    return write_geotiff(
        path, z_rows_north_first, from_origin(x0, y_top, res, res), crs, nodata=nodata
    )


# ----------------------------------------------------------------------- surface
def test_ground_z_uses_the_lower_left_to_upper_right_diagonal():
    # One cell with z = 1 at its upper-right node only.
    t = Terrain([0.0, 1.0], [0.0, 1.0], [[0.0, 0.0], [0.0, 1.0]], UTM33)
    # Lower triangle (00, 10, 11): z = v; upper triangle (00, 11, 01): z = u.
    z = t.ground_z([0.75, 0.25, 0.5, 1.0, 0.0], [0.25, 0.75, 0.5, 1.0, 0.0])
    np.testing.assert_allclose(z, [0.25, 0.25, 0.5, 1.0, 0.0])
    with warnings.catch_warnings():  # no arithmetic on points outside (issue 25)
        warnings.simplefilter("error", RuntimeWarning)
        outside = t.ground_z([-0.01, 1.01, 0.5, np.nan, np.inf], [0.5, 0.5, 1.5, 0.5, 0.5])
    assert np.isnan(outside).all()


def test_ground_z_reproduces_a_plane_and_the_mesh_surface():
    x = np.arange(10) * 5.0 + 100.0
    y = np.arange(8) * 5.0 + 200.0
    gx, gy = np.meshgrid(x, y)
    rng = np.random.default_rng(1)
    t = Terrain(x, y, 50 + 0.1 * gx - 0.2 * gy, UTM33)
    px = rng.uniform(x[0], x[-1], 500)
    py = rng.uniform(y[0], y[-1], 500)
    np.testing.assert_allclose(t.ground_z(px, py), 50 + 0.1 * px - 0.2 * py, atol=1e-9)

    # Random heights: ground_z must equal what a ray cast down onto the mesh sees.
    rough = Terrain(x, y, rng.uniform(0, 30, gx.shape), UTM33)
    origin = np.array([120.0, 215.0, 10.0])
    v, tri = rough.mesh(origin)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(tri.astype(np.uint32))
    )
    rays = np.zeros((len(px), 6), np.float32)
    rays[:, 0], rays[:, 1], rays[:, 2], rays[:, 5] = px - 120, py - 215, 100.0, -1.0
    t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    np.testing.assert_allclose(110.0 - t_hit, rough.ground_z(px, py), atol=1e-4)


def test_terrain_grid_checks():
    with pytest.raises(InputError, match="at least 2 x 2"):
        Terrain([0.0], [0.0, 1.0], [[0.0], [0.0]], UTM33)
    with pytest.raises(InputError, match="evenly spaced"):
        Terrain([0.0, 1.0, 3.0], [0.0, 1.0], np.zeros((2, 3)), UTM33)
    with pytest.raises(InputError, match="no valid heights"):
        Terrain([0.0, 1.0], [0.0, 1.0], np.full((2, 2), np.nan), UTM33)
    with pytest.raises(InputError, match="not projected"):
        Terrain([0.0, 1.0], [0.0, 1.0], np.zeros((2, 2)), "EPSG:4326")


def test_crop_keeps_the_surface_over_the_box():
    x = np.arange(20) * 2.0
    gx, gy = np.meshgrid(x, x)
    rng = np.random.default_rng(8)
    t = Terrain(x, x, rng.uniform(0, 10, gx.shape), UTM33)
    c = t.crop(5.0, 3.0, 11.0, 12.5)
    assert (c.x[0], c.x[-1], c.y[0], c.y[-1]) == (4.0, 12.0, 2.0, 14.0)
    px, py = rng.uniform(5, 11, 200), rng.uniform(3, 12.5, 200)
    np.testing.assert_array_equal(c.ground_z(px, py), t.ground_z(px, py))
    with pytest.raises(InputError, match="does not cover the box"):
        t.crop(100.0, 100.0, 120.0, 120.0)


def test_mesh_skips_triangles_with_no_data():
    z = np.zeros((3, 3))
    z[2, 2] = np.nan
    t = Terrain([0.0, 1.0, 2.0], [0.0, 1.0, 2.0], z, UTM33)
    v, tri = t.mesh((0, 0, 0))
    # Node (2, 2) is the upper-right node of the upper-right cell, shared by both
    # of its triangles: 8 - 2 remain, none referencing node 8.
    assert len(tri) == 6 and not (tri == 8).any()
    assert np.isfinite(v).all()
    assert np.isnan(t.ground_z(1.6, 1.5)) and t.ground_z(0.5, 1.5) == 0.0


def test_min_under_finds_valley_between_nodes_and_on_diagonals():
    x = np.arange(11.0)
    y = np.arange(5.0)
    gx, _ = np.meshgrid(x, y)
    valley = Terrain(x, y, np.abs(gx - 5.0), UTM33)
    # No node inside, vertices at z = 0.5, the valley floor (z = 0) crosses at x = 5.
    thin = box(4.5, 1.2, 5.5, 1.8)
    # Saddle cell: z = 0 on the 00-11 diagonal, vertices at 0.1 and 0.3.
    saddle = Terrain([0.0, 1.0], [0.0, 1.0], [[0.0, 1.0], [1.0, 0.0]], UTM33)
    low = saddle.min_under([box(0.4, 0.3, 0.6, 0.5)])
    np.testing.assert_allclose(low, [0.0], atol=1e-12)
    np.testing.assert_allclose(valley.min_under([thin]), [0.0], atol=1e-12)


def test_min_under_node_inside_and_outside_coverage():
    x = np.arange(5.0)
    gx, gy = np.meshgrid(x, x)
    bowl = Terrain(x, x, (gx - 2) ** 2 + (gy - 2) ** 2 + 7.0, UTM33)
    diamond = Polygon([(2, 1.2), (2.8, 2), (2, 2.8), (1.2, 2)])  # vertices at z = 7.64
    out = bowl.min_under([diamond, box(3.5, 3.5, 4.5, 4.5), box(0.1, 0.1, 0.9, 0.9)])
    assert out[0] == pytest.approx(7.0)
    assert np.isnan(out[1])
    # Brute force on a dense sample of the third footprint.
    sx, sy = np.meshgrid(np.linspace(0.1, 0.9, 81), np.linspace(0.1, 0.9, 81))
    assert out[2] == pytest.approx(bowl.ground_z(sx, sy).min())


# ----------------------------------------------------------------------- read_dem
def plane_dem(path, crs, *, x0=1000.0, y_top=2000.0, res=10.0, shape=(40, 50), nodata=None):
    h, w = shape
    cx = x0 + res * (np.arange(w) + 0.5)
    cy = y_top - res * (np.arange(h) + 0.5)
    gx, gy = np.meshgrid(cx, cy)
    z = 100.0 + 0.05 * (gx - x0) + 0.02 * (y_top - gy)
    return write_tif(path, z, x0, y_top, res, crs, nodata=nodata), z


def test_read_dem_same_crs_keeps_the_grid(tmp_path):
    path, z = plane_dem(tmp_path / "plane.tif", UTM33, x0=500000.0, y_top=5000000.0)
    report = LoadReport()
    t = read_dem(path, crs="EPSG:32633", report=report)
    assert t.crs == UTM33 and t.z.shape == z.shape
    assert t.dx == 10.0 and t.x[0] == 500005.0 and t.y[-1] == 4999995.0
    np.testing.assert_allclose(t.z, z[::-1], rtol=0, atol=1e-4)  # float32 file
    assert report.sources == [str(path)]


def test_read_dem_refuses_a_misspelt_keyword(tmp_path):
    """The keywords shared through RasterRead are checked like named ones."""
    path, _ = plane_dem(tmp_path / "plane.tif", UTM33, x0=500000.0, y_top=5000000.0)
    with pytest.raises(TypeError, match="resoluton"):
        read_dem(path, crs="EPSG:32633", resoluton=20.0)  # type: ignore[call-arg]


def test_read_dem_custom_tm_without_epsg_is_reprojected(tmp_path):
    assert CUSTOM_TM.to_epsg() is None
    path, _ = plane_dem(tmp_path / "tm.tif", CUSTOM_TM.to_wkt(), shape=(60, 60))
    report = LoadReport()
    t = read_dem(path, report=report)  # no crs: the DEM's own UTM zone
    assert t.crs.to_epsg() == 32633  # lon 15.5 E, lat 45 N
    assert any("reprojected" in n for n in report.notes)
    assert 9.0 < t.dx < 11.0  # about the source resolution
    # Compare with the analytic plane, evaluated in the source TM frame.
    back = Transformer.from_crs(t.crs, CUSTOM_TM, always_xy=True)
    rng = np.random.default_rng(2)
    xmin, ymin, xmax, ymax = t.bounds
    px, py = rng.uniform(xmin, xmax, 400), rng.uniform(ymin, ymax, 400)
    tx, ty = back.transform(px, py)
    inside = (tx > 1010) & (tx < 1590) & (ty > 1410) & (ty < 1990)  # away from the edges
    z = t.ground_z(px, py)[inside]
    expected = 100.0 + 0.05 * (tx - 1000.0) + 0.02 * (2000.0 - ty)
    np.testing.assert_allclose(z, expected[inside], atol=0.02)
    assert inside.sum() > 250


def test_read_dem_geographic_grid_to_utm(tmp_path):
    # 60 x 80 cells of 0.0002 deg (about 22 x 15 m at 45 N) around 15.5 E, 45 N.
    res = 0.0002
    lon = 15.49 + res * (np.arange(80) + 0.5)
    lat = 45.01 - res * (np.arange(60) + 0.5)
    glon, glat = np.meshgrid(lon, lat)
    path = write_tif(
        tmp_path / "ll.tif", 10 + 2000 * (glon - 15.49), 15.49, 45.01, res, "EPSG:4326"
    )
    t = read_dem(path)
    assert t.crs.to_epsg() == 32633
    assert 14.0 < t.dx < 23.0  # metres, about the source cell size
    to_ll = Transformer.from_crs(t.crs, "EPSG:4326", always_xy=True)
    xmin, ymin, xmax, ymax = t.bounds
    rng = np.random.default_rng(4)
    px, py = rng.uniform(xmin, xmax, 300), rng.uniform(ymin, ymax, 300)
    plon, plat = to_ll.transform(px, py)
    inner = (plon > lon[1]) & (plon < lon[-2]) & (plat > lat[-2]) & (plat < lat[1])
    # GDAL's approximate warp transformer may shift samples by up to 0.125 cell
    # (about 2.8 m here); the slope is 2000 m/deg = 0.025 m per metre of easting.
    np.testing.assert_allclose(
        t.ground_z(px, py)[inner], 10 + 2000 * (plon[inner] - 15.49), atol=0.125 * 22 * 0.026
    )
    assert inner.sum() > 150


def test_read_dem_bbox_is_a_windowed_read(tmp_path):
    path, _ = plane_dem(tmp_path / "big.tif", CUSTOM_TM.to_wkt(), shape=(200, 200))
    full = read_dem(path, crs=UTM33)
    to_ll = Transformer.from_crs(CUSTOM_TM, "EPSG:4326", always_xy=True)
    west, south = to_ll.transform(1500.0, 600.0)
    east, north = to_ll.transform(1700.0, 800.0)
    part = read_dem(path, crs=UTM33, bbox=(west, south, east, north))
    assert part.z.size < full.z.size / 10
    to_w = Transformer.from_crs(CUSTOM_TM, UTM33, always_xy=True)
    rng = np.random.default_rng(9)
    px, py = to_w.transform(rng.uniform(1510, 1690, 300), rng.uniform(610, 790, 300))
    np.testing.assert_allclose(part.ground_z(px, py), full.ground_z(px, py), atol=0.02)
    with pytest.raises(InputError, match=r"big\.tif: DEM does not cover the bbox"):
        read_dem(path, bbox=(0.0, 0.0, 0.01, 0.01))


def test_read_dem_fills_small_holes_and_keeps_edge_nodata(tmp_path):
    path, z = plane_dem(tmp_path / "holes.tif", UTM33)
    z = z.copy()
    z[10:13, 20:23] = F32_MAX  # 9 interior cells
    z[0, :5] = F32_MAX  # 5 cells on the edge
    write_tif(path, z, 1000.0, 2000.0, 10.0, UTM33, nodata=F32_MAX)
    report = LoadReport()
    t = read_dem(path, crs=UTM33, report=report)
    assert any("9 no-data cells filled" in n for n in report.notes)
    assert any("5 no-data cells at the edge" in n for n in report.notes)
    filled = t.z[::-1][10:13, 20:23]
    assert np.isfinite(filled).all()
    # Inverse-distance fill of a plane stays within the surrounding values.
    ring = t.z[::-1][9:14, 19:24]
    assert ring.min() <= filled.min() and filled.max() <= ring.max()
    assert np.isnan(t.z[-1, :5]).all()  # north edge row, left without terrain
    assert np.isnan(t.ground_z(1005.0, 1995.0))


def test_read_dem_hole_too_large(tmp_path):
    path, z = plane_dem(tmp_path / "lake.tif", UTM33)
    z = z.copy()
    side = 2 * MAX_FILL_CELLS + 6
    z[5 : 5 + side, 10 : 10 + side] = np.nan
    write_tif(path, z, 1000.0, 2000.0, 10.0, UTM33, nodata=float("nan"))
    with pytest.raises(InputError, match=r"lake\.tif: DEM has a no-data hole"):
        read_dem(path, crs=UTM33)


def test_read_dem_bad_files(tmp_path):
    with pytest.raises(InputError, match=r"missing\.tif: no such file"):
        read_dem(tmp_path / "missing.tif")
    junk = tmp_path / "junk.tif"
    junk.write_text("not a raster\n")
    with pytest.raises(InputError, match=r"junk\.tif: not a raster"):
        read_dem(junk)
    vector = tmp_path / "b.geojson"
    vector.write_text('{"type": "FeatureCollection", "features": []}')
    with pytest.raises(InputError, match=r"b\.geojson: not a raster"):
        read_dem(vector)
    degrees, _ = plane_dem(tmp_path / "deg.tif", UTM33, x0=15.0, y_top=45.0, res=0.001)
    with pytest.raises(InputError, match=r"deg\.tif: coordinates .* look like lon/lat degrees"):
        read_dem(degrees)
    path, _ = plane_dem(tmp_path / "nocrs.tif", None)
    with pytest.raises(InputError, match=r"nocrs\.tif: DEM has no CRS"):
        read_dem(path)
    with pytest.raises(InputError, match=r"nocrs\.tif: DEM has no CRS; say which"):
        read_dem(path, crs=UTM33)  # the target CRS says nothing of the file's: never guessed
    assert read_dem(path, dem_crs=UTM33, crs=UTM33).crs == UTM33  # the file's CRS, as told
    with pytest.raises(InputError, match=r"nocrs\.tif: coordinates reach 2000, too large for deg"):
        read_dem(path, dem_crs="EPSG:4326")  # metres taken as degrees
    lonlat, _ = plane_dem(tmp_path / "ll.tif", "EPSG:4326", x0=15.0, y_top=45.0, res=0.001)
    with pytest.raises(InputError, match=r"ll\.tif: CRS EPSG:4326 is not projected"):
        read_dem(lonlat, crs="EPSG:4326")


@pytest.mark.shared_data
@pytest.mark.skipif(not CAPE_TOWN.exists(), reason="../shared/data absent")
def test_cape_town_dem():
    report = LoadReport()
    t = read_dem(CAPE_TOWN, report=report)
    assert t.crs.to_epsg() == 32734 and t.z.shape == (129, 110)
    with rasterio.open(CAPE_TOWN) as src:
        raw = src.read(1)
        r, c = 40, 70
        cx, cy = src.xy(r, c)  # cell centre
    assert t.ground_z(cx, cy) == pytest.approx(float(raw[r, c]))
    lo, hi = t.z_range
    assert -16 < lo < 0 and 300 < hi < 320
    assert not any("filled" in n for n in report.notes)
