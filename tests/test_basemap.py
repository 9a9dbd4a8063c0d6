"""Map backgrounds (geotrack.io.basemap): a local GeoTIFF reprojected under a figure, hillshades.

Hillshades are checked on planes, where the standard formula reduces to
``cos(angle between the light and the plane's normal)`` by hand; basemaps on
small GeoTIFFs written here in another CRS than the World's.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import rasterio
from conftest import DEFAULT_ORIGIN, write_box_city, write_coverage
from matplotlib.image import AxesImage
from pyproj import Transformer
from rasterio.transform import from_bounds
from test_export import hand_plan

from geotrack.errors import InputError
from geotrack.export.figures import plot_map
from geotrack.io.basemap import hillshade, read_basemap
from geotrack.world import World

E0, N0 = DEFAULT_ORIGIN
UTM = "EPSG:32633"


@pytest.mark.parametrize("facing, expected_offset", [("nw", -1), ("se", +1), ("flat", 0)])
def test_hillshade_of_planes(facing: str, expected_offset: int) -> None:
    cell, c = 5.0, 0.3  # m, rise per metre along x and along -y
    rows, cols = np.mgrid[0:20, 0:20] * cell  # rows grow southwards
    z = {"nw": c * (cols + rows), "se": -c * (cols + rows), "flat": 0.0 * rows}[facing]
    slope = math.atan(c * math.sqrt(2)) if facing != "flat" else 0.0
    # light from the north-west at 45 degrees: cos(45 deg -/+ slope) for a plane facing it / away
    expected = math.cos(math.radians(45.0) + expected_offset * slope)
    np.testing.assert_allclose(hillshade(z, cell), expected, atol=1e-12)


def write_rgb(path: Path, bounds_lonlat: tuple[float, float, float, float], rgb) -> Path:
    data = np.zeros((3, 40, 40), dtype=np.uint8)
    data[:] = np.asarray(rgb, dtype=np.uint8)[:, None, None]
    with rasterio.open(
        path, "w", driver="GTiff", width=40, height=40, count=3, dtype="uint8",
        crs="EPSG:4326", transform=from_bounds(*bounds_lonlat, 40, 40),
    ) as dst:  # fmt: skip
        dst.write(data)
    return path


def test_basemap_reprojected_onto_the_figure_grid(tmp_path: Path) -> None:
    to_lonlat = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True)
    w, s = to_lonlat.transform(E0 - 400, N0 - 400)
    e, n = to_lonlat.transform(E0, N0 + 400)  # covers the western half only
    path = write_rgb(tmp_path / "ortho.tif", (w, s, e, n), (200, 100, 50))
    base = read_basemap(path, UTM, (E0 - 200, N0 - 200, E0 + 200, N0 + 200), max_px=100)
    assert base.rgba.shape == (100, 100, 4)
    assert base.extent == pytest.approx((E0 - 200, E0 + 200, N0 - 200, N0 + 200))
    west, east = base.rgba[:, :45], base.rgba[:, 55:]
    colour = np.broadcast_to(np.array([200, 100, 50]) / 255, west[..., :3].shape)
    np.testing.assert_allclose(west[..., :3], colour, atol=1e-9)
    assert (west[..., 3] == 1.0).all() and (east[..., 3] == 0.0).all()


def test_basemap_refuses_the_network_and_bad_files(tmp_path: Path) -> None:
    extent = (E0 - 100, N0 - 100, E0 + 100, N0 + 100)
    for url in ("https://tile.example/x.tif", "/vsicurl/https://x/y.tif"):
        with pytest.raises(InputError, match="nothing is fetched from the network") as err:
            read_basemap(url, UTM, extent)
        assert err.value.params == ("basemap",)
    with pytest.raises(InputError, match="not found"):
        read_basemap(tmp_path / "missing.tif", UTM, extent)
    (tmp_path / "text.tif").write_text("not a raster")
    with pytest.raises(InputError, match="not a readable raster"):
        read_basemap(tmp_path / "text.tif", UTM, extent)


def test_plan_map_draws_the_basemap_underneath(tmp_path: Path) -> None:
    world = World.from_files(write_box_city(tmp_path, np.array([[40, -5, 60, 5, 20.0]])))
    to_lonlat = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True)
    w, s = to_lonlat.transform(E0 - 600, N0 - 600)
    e, n = to_lonlat.transform(E0 + 600, N0 + 600)
    path = write_rgb(tmp_path / "ortho.tif", (w, s, e, n), (10, 200, 10))
    ax = plot_map(hand_plan(), world, basemap=path)
    (image,) = [a for a in ax.get_children() if isinstance(a, AxesImage)]
    assert image.get_zorder() == 0
    assert min(c.get_zorder() for c in ax.collections) > 0  # everything else on top


def test_plan_cli_basemap_recorded_for_replan(tmp_path: Path) -> None:
    from click.testing import CliRunner
    from geotrack_cli.main import cli

    city = write_box_city(tmp_path, np.array([[40, -5, 60, 5, 20.0], [-300, -300, -280, -280, 5]]))
    to_lonlat = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True)
    w, s = to_lonlat.transform(E0 - 600, N0 - 600)
    e, n = to_lonlat.transform(E0 + 600, N0 + 600)
    ortho = write_rgb(tmp_path / "ortho.tif", (w, s, e, n), (10, 200, 10))
    lon, lat = to_lonlat.transform(E0, N0)
    known = write_coverage(tmp_path)  # empty surroundings, known everywhere
    args = ["plan", "--buildings", str(city), "--target", f"{lon!r},{lat!r}", "--basemap",
            str(ortho), "--coverage", str(known), "--n-ground", "200",
            "--out", str(tmp_path / "o")]  # fmt: skip
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "o" / "plan.json").read_text())
    assert doc["inputs"]["files"]["basemap"]["resolved"] == str(ortho.resolve())
    result = CliRunner().invoke(cli, ["replan", str(tmp_path / "o" / "plan.json"), "--out",
                                      str(tmp_path / "again")])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert (tmp_path / "again" / "plan.png").is_file()
