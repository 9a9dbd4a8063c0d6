"""City-wide maps: tiles on Dask into one COG equal the untiled map; interrupted runs resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
from conftest import DEFAULT_ORIGIN, waypoints_map, write_box_city, write_dem

from geotrack.errors import InputError
from geotrack.maps.raster import MapGrid, SeenOptions
from geotrack.maps.tiled import map_tile, tiled_map, tiles
from geotrack.orbit import Orbit
from geotrack.sensor import Sensor
from geotrack.world import World
from geotrack.world.source import WorldSource

E0, N0 = DEFAULT_ORIGIN
BOXES = [[-140, 10, -95, 60, 28.0], [15, -150, 45, -112, 45.0], [20, 15, 35, 50, 30.0],
         [90, 80, 130, 140, 60.0], [-60, -90, -20, -40, 18.0]]  # fmt: skip


@pytest.fixture(scope="module")
def client():
    from distributed import Client

    with Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None) as c:
        yield c


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiles")
    city = write_box_city(d, BOXES)
    dem = write_dem(d, lambda x, y: 20 + 0.03 * x + 4 * np.sin(y / 60), (-300, -300, 300, 300),
                    res=10)  # fmt: skip
    world = World.from_files(city, dem)
    source = world.source
    wp = Orbit((E0, N0), 120.0, float(world.ground_z(E0, N0)) + 110, (0.0, 2.0)).waypoints(12)
    return source, world, wp


SEEN = SeenOptions(1.5, Sensor(), "blocked")


def test_tiles_cover_the_grid_once():
    t = tiles(5, 7, 3)
    assert t == [((0, 3), (0, 3)), ((0, 3), (3, 6)), ((0, 3), (6, 7)),
                 ((3, 5), (0, 3)), ((3, 5), (3, 6)), ((3, 5), (6, 7))]  # fmt: skip


def test_tiled_map_equals_the_untiled_map(tmp_path: Path, scene, client) -> None:
    source, world, wp = scene
    area = (E0 - 250.3, N0 - 240.3, E0 + 270.3, N0 + 250.3)  # 521 x 491 cells at 1 m
    out = tmp_path / "city.tif"
    res = tiled_map(source, world.crs, wp, SEEN, MapGrid(area, 1.0), out,
                           tile_cells=256, client=client, tags={"orbit": "test"})  # fmt: skip
    assert res["tiles"] == 6 and res["tiles_reused"] == 0
    assert 0 < res["rays"] < 0.2 * res["pairs"]
    expected, transform = waypoints_map(world, wp, area=area, resolution_m=1.0)
    with rasterio.open(out) as ds:
        np.testing.assert_array_equal(ds.read(1), expected)
        assert ds.transform == transform and ds.crs == rasterio.crs.CRS.from_wkt(world.crs.to_wkt())
        assert ds.block_shapes == [(256, 256)] and ds.compression.name == "deflate"
        assert ds.overviews(1)  # COG layout: internal overviews
        assert ds.tags()["orbit"] == "test" and ds.tags()["mode"] == "fraction"
    assert res["mean"] == pytest.approx(float(np.nanmean(expected.astype(np.float64))), rel=1e-9)
    assert (tmp_path / "city.tif.png").is_file() and not (tmp_path / "city.tif.parts").exists()


def test_an_interrupted_map_resumes_from_its_tiles(tmp_path: Path, scene, client) -> None:
    source, world, wp = scene
    area = (E0 - 200.5, N0 - 200.5, E0 + 200.5, N0 + 200.5)
    out = tmp_path / "city.tif"
    first = tiled_map(source, world.crs, wp, SEEN, MapGrid(area, 2.0), out,
                             tile_cells=256, client=client)  # fmt: skip
    with rasterio.open(out) as ds:
        full = ds.read(1)
    # An interrupted run left two tiles of this map (one of them corrupted on purpose so that
    # reuse shows in the result) and the key of the map in <out>.parts/map.json.
    parts = tmp_path / "city.tif.parts"
    parts.mkdir()
    from geotrack.maps.tiled import _Job

    x, y, _ = MapGrid(area, 2.0).cells()
    job = _Job(source, wp, x, y, SEEN, "fraction", "shadows")
    (parts / "map.json").write_text(json.dumps({"key": job.key()}))
    map_tile(job, (0, 201), (0, 201), str(parts / "r0_c0.npy"))
    np.save(parts / "r0_c0.npy", np.full((201, 201), 0.25, np.float32))
    second = tiled_map(source, world.crs, wp, SEEN, MapGrid(area, 2.0), out,
                              tile_cells=256, client=client)  # fmt: skip
    assert second["tiles_reused"] == 1 and second["tiles"] == first["tiles"] == 1
    with rasterio.open(out) as ds:
        assert (ds.read(1) == 0.25).all()  # the saved tile was used, not recomputed
    # parts of another map (another target height) are discarded
    parts.mkdir()
    (parts / "map.json").write_text(json.dumps({"key": "another map"}))
    np.save(parts / "r0_c0.npy", np.zeros((201, 201), np.float32))
    third = tiled_map(source, world.crs, wp, SEEN, MapGrid(area, 2.0), out,
                             tile_cells=256, client=client)  # fmt: skip
    assert third["tiles_reused"] == 0
    with rasterio.open(out) as ds:
        np.testing.assert_array_equal(ds.read(1), full)


def test_bad_tile_size_is_an_input_error(tmp_path: Path, scene) -> None:
    source, world, wp = scene
    with pytest.raises(InputError, match="multiple of 256"):
        tiled_map(source, world.crs, wp, SEEN, MapGrid((E0, N0, E0 + 10, N0 + 10)),
                  tmp_path / "x.tif", tile_cells=100)  # fmt: skip


def test_cli_city_wide_map_is_tiled_on_a_local_cluster(tmp_path: Path, monkeypatch) -> None:
    """Above TILED_MIN_CELLS the command maps in tiles on a local Dask cluster (one worker
    process here): the same cells as the untiled library map."""
    from click.testing import CliRunner
    from geotrack_cli.main import cli

    from geotrack.maps import tiled as tiled_maps

    city = write_box_city(tmp_path, BOXES)
    world = World.from_files(city)
    lon, lat = world.to_lonlat(E0, N0)
    monkeypatch.setattr(tiled_maps, "TILED_MIN_CELLS", 10_000)
    out = tmp_path / "wide.tif"
    args = ["visibility", "--centre", f"{lon},{lat}", "--radius", "100", "--altitude", "90",
            "--buildings", str(city), "--around", "300", "--resolution", "2", "--n-theta", "8",
            "--out", str(out), "--json"]  # fmt: skip
    res = CliRunner().invoke(cli, [*args, "--workers", "1"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)
    cx, cy = world.to_local(lon, lat)
    wp = Orbit((cx, cy), 100.0, 90.0, (0.0,)).waypoints(8)
    expected, _ = waypoints_map(world, wp, area=(cx - 300, cy - 300, cx + 300, cy + 300),
                                   resolution_m=2.0)  # fmt: skip
    with rasterio.open(out) as ds:
        np.testing.assert_array_equal(ds.read(1), expected)
    assert summary["shape"] == [300, 300] and summary["rays"] < summary["pairs"]
    monkeypatch.setattr(tiled_maps, "TILED_MIN_CELLS", 10**9)
    small = CliRunner().invoke(cli, [*args, "--scheduler", "tcp://127.0.0.1:1"])
    assert small.exit_code == 2 and "city-wide maps" in small.output


def test_world_source_rebuilds_every_kind_of_world(tmp_path: Path) -> None:
    """Workers rebuild the client's World from world.source: a DSM, vegetation and
    Beer-Lambert foliage come along (every World.from_files argument), hashable and picklable."""
    import pickle

    import geopandas as gpd
    import shapely
    from conftest import DEFAULT_CRS

    city = write_box_city(tmp_path, BOXES)
    dem = write_dem(tmp_path, lambda x, y: 0.0 * x, (-200, -200, 200, 200), res=5.0)
    dsm = write_dem(tmp_path, lambda x, y: np.where(np.hypot(x, y) < 20, 15.0, 0.0),
                    (-200, -200, 200, 200), res=2.0, name="dsm.tif")  # fmt: skip
    trees = tmp_path / "trees.geojson"
    gpd.GeoDataFrame({"height": [12.0]}, geometry=[shapely.Point(E0 - 60, N0 + 20)],
                     crs=DEFAULT_CRS).to_file(trees)  # fmt: skip
    arguments = {"buildings": city, "dem": dem, "dsm": dsm, "meshes": [], "vegetation": [trees],
                 "foliage": 0.4, "crs": None, "bbox": None}  # fmt: skip
    world = World.from_files(**arguments)
    source = world.source
    assert source.files == WorldSource.of(**arguments).files  # every file, recorded
    assert source == pickle.loads(pickle.dumps(source))
    assert hash(source) == hash(pickle.loads(pickle.dumps(source)))
    again = World.from_source(source, shared=True)
    assert again is World.from_source(source, shared=True)  # built once per process
    assert set(again.layers) == set(world.layers) == {"dsm"}
    assert (again.foliage, again.n_triangles, again.crs) == (0.4, world.n_triangles, world.crs)
    a = np.array([[E0 - 90, N0 + 20, 5.0], [E0, N0 - 60, 3.0]])
    b = np.array([[E0 - 30, N0 + 20, 5.0], [E0, N0 + 60, 3.0]])
    np.testing.assert_array_equal(again.seen_probability(a, b), world.seen_probability(a, b))
    assert 0.0 < world.seen_probability(a, b)[0] < 1.0  # through the tree's crown
    assert world.seen_probability(a, b)[1] == 0.0  # through the DSM's block
