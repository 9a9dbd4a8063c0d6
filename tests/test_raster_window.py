"""Rasters read only where the World needs them (windowed reads, memory budget)."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rasterio
from conftest import DEFAULT_ORIGIN, write_box_city, write_dem
from pyproj import Transformer
from rasterio.enums import Resampling
from rasterio.transform import Affine
from rasterio.windows import Window

from geotrack.errors import InputError
from geotrack.io.rasters import BYTES_PER_CELL, read_dem, surface_bytes
from geotrack.world import World

HUGE = 60_000  # cells per side of the national DEM
RES = 5.0  # m
# Local (0, 0) of the box-city fixtures sits at block (row, col) = BLOCK of the huge grid.
BLOCK = (30_000, 30_000)
WEST = DEFAULT_ORIGIN[0] - BLOCK[1] * RES
NORTH = DEFAULT_ORIGIN[1] + BLOCK[0] * RES


def plane(x, y):
    """Ground height (m) at local coordinates (m): a tilted plane."""
    return 100.0 + 0.02 * x - 0.01 * y


def write_huge_sparse(path: Path) -> Path:
    """A 60,000 x 60,000 float32 GeoTIFF of which only 1,024 x 1,024 cells are written.

    Sparse tiles: the unwritten blocks take no space (and read as nodata).
    The written block covers local -2,560 .. 2,560 m around the fixtures' origin.
    """
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=HUGE,
        height=HUGE,
        count=1,
        dtype="float32",
        crs="EPSG:32633",
        transform=Affine(RES, 0.0, WEST, 0.0, -RES, NORTH),
        nodata=-9999.0,
        tiled=True,
        blockxsize=512,
        blockysize=512,
        compress="deflate",
        sparse_ok=True,
    ) as dst:
        n = 1024
        r0, c0 = BLOCK[0] - n // 2, BLOCK[1] - n // 2
        x = (c0 + np.arange(n) + 0.5) * RES + WEST - DEFAULT_ORIGIN[0]
        y = NORTH - (r0 + np.arange(n) + 0.5) * RES - DEFAULT_ORIGIN[1]
        z = plane(x[None, :], y[:, None]).astype(np.float32)
        dst.write(z, 1, window=Window(c0, r0, n, n))
    return path


@pytest.fixture(scope="module")
def huge(tmp_path_factory) -> Path:
    return write_huge_sparse(tmp_path_factory.mktemp("huge") / "huge_sparse.tif")


def test_the_fixture_is_small_but_declares_a_national_raster(huge):
    assert huge.stat().st_size < 5_000_000
    with rasterio.open(huge) as src:
        assert (src.width, src.height) == (HUGE, HUGE)
    assert surface_bytes(HUGE * HUGE) > 1000 * 2**30  # would never fit


def test_whole_huge_raster_is_refused_with_the_window_and_what_fits(huge):
    with pytest.raises(InputError) as err:
        read_dem(huge)
    msg = str(err.value)
    assert "huge_sparse.tif: the DEM window is 60,000 x 60,000 cells" in msg
    fits = 4 * 2**30 // BYTES_PER_CELL
    assert f"fits about {fits:,} cells" in msg
    # A smaller budget is honoured too, for a window that would fit 4 GiB.
    with pytest.raises(InputError, match="window is 402 x 402 cells"):
        read_dem(huge, bbox=_box(1000.0), bbox_crs="EPSG:32633", max_bytes=1_000)
    part = read_dem(huge, bbox=_box(1000.0), bbox_crs="EPSG:32633")
    assert part.z.shape == (402, 402)


def _box(half: float) -> tuple[float, float, float, float]:
    """The square of half side ``half`` (m) around the fixtures' origin, in EPSG:32633."""
    ox, oy = DEFAULT_ORIGIN
    return (ox - half, oy - half, ox + half, oy + half)


def test_world_reads_the_buildings_extent_plus_margin(huge, tmp_path):
    city = write_box_city(tmp_path, [(0, 0, 20, 20, 10.0), (100, 50, 130, 80, 25.0)])
    w = World.from_files(city, huge, raster_margin_m=300.0)
    ny, nx = w.terrain.z.shape
    # (130 + 600) / 5 and (80 + 600) / 5 nodes, plus the one-cell read margin.
    assert 146 <= nx <= 150 and 136 <= ny <= 140
    assert any("read" in n and "of 60000 x 60000" in n for n in w.report.notes)
    gx, gy = w.buildings.geometry.iloc[1].exterior.coords[0]
    np.testing.assert_allclose(
        w.ground_z(gx, gy), plane(gx - DEFAULT_ORIGIN[0], gy - DEFAULT_ORIGIN[1]), atol=1e-3
    )
    # The lowest point under the first box is its (20, 0) corner on the tilted plane.
    np.testing.assert_allclose(w.buildings["ground_m"].iloc[0], plane(0.0, 20.0), atol=1e-3)


def test_world_reads_around_a_point_without_buildings(huge):
    to_ll = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True)
    lon, lat = to_ll.transform(DEFAULT_ORIGIN[0] + 200.0, DEFAULT_ORIGIN[1] - 100.0)
    w = World.from_files(dem=huge, around=(lon, lat), raster_margin_m=500.0)
    xmin, ymin, xmax, ymax = w.bounds
    assert 1000.0 <= xmax - xmin <= 1030.0 and 1000.0 <= ymax - ymin <= 1030.0
    assert abs((xmin + xmax) / 2 - DEFAULT_ORIGIN[0] - 200.0) < 10.0
    assert any("500 m around lon" in n for n in w.report.notes)
    with pytest.raises(InputError, match="around"):
        World.from_files(dem=huge, around=(200.0, 40.0))


def test_coarser_resolution_reads_fewer_cells_of_the_same_surface(tmp_path):
    dem = write_dem(tmp_path, plane, (-500, -500, 500, 500), res=2.0)
    with rasterio.open(dem, "r+") as src:
        src.build_overviews([2, 4, 8], Resampling.average)  # read for a decimated window
    fine = read_dem(dem)
    coarse = read_dem(dem, resolution=8.0)
    assert fine.dx == pytest.approx(2.0) and coarse.dx == pytest.approx(8.0)
    assert coarse.z.size * 16 == pytest.approx(fine.z.size, rel=0.02)
    rng = np.random.default_rng(0)
    px = rng.uniform(-480, 480, 200) + DEFAULT_ORIGIN[0]
    py = rng.uniform(-480, 480, 200) + DEFAULT_ORIGIN[1]
    expected = plane(px - DEFAULT_ORIGIN[0], py - DEFAULT_ORIGIN[1])
    np.testing.assert_allclose(coarse.ground_z(px, py), expected, atol=1e-3)
    same = read_dem(dem, resolution=1.0)  # finer than the file: ignored
    assert same.z.shape == fine.z.shape
    with pytest.raises(InputError, match="resolution must be"):
        read_dem(dem, resolution=-1.0)


def _limit_memory() -> None:
    limit = 3 * 2**30  # 3 GiB of address space: the whole raster would need 13.4 GiB
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def _geotrack(*args: str) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("geotrack")
    return subprocess.run(
        [str(exe), *args], capture_output=True, text=True, preexec_fn=_limit_memory, timeout=120
    )


def test_cli_info_on_the_huge_dem_under_a_memory_limit(huge):
    refused = _geotrack("info", "--dem", str(huge))
    assert refused.returncode == 2, refused.stderr
    lines = refused.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"geotrack: error: {huge}: the DEM window")
    assert "60,000 x 60,000 cells" in lines[0]

    to_ll = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True)
    west, south = to_ll.transform(DEFAULT_ORIGIN[0] - 400.0, DEFAULT_ORIGIN[1] - 400.0)
    east, north = to_ll.transform(DEFAULT_ORIGIN[0] + 400.0, DEFAULT_ORIGIN[1] + 400.0)
    box = f"{west},{south},{east},{north}"
    ok = _geotrack("info", "--dem", str(huge), "--bbox", box, "--json")
    assert ok.returncode == 0, ok.stderr
    assert '"n_triangles"' in ok.stdout


def test_cli_plan_reads_the_huge_dem_around_the_target(huge, tmp_path):
    to_ll = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True)
    lon, lat = to_ll.transform(DEFAULT_ORIGIN[0] + 100.0, DEFAULT_ORIGIN[1])
    out = tmp_path / "plan"
    result = _geotrack(
        "plan", "--dem", str(huge), "--target", f"{lon},{lat}", "--radius", "150",
        "--altitude", "100", "--json", "--out", str(out),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    plan = json.loads((out / "plan.json").read_text())
    ground = plane(100.0, 0.0)
    assert plan["altitude_m"] == pytest.approx(ground + 100.0, abs=0.01)  # AGL over the plane
