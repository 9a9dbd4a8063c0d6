"""Visibility rasters: hand-computed shadows, a courtyard's sky view, GeoTIFF georeferencing.

Geometry is stated in local metres relative to ``DEFAULT_ORIGIN`` (UTM 33N,
flat ground at z = 0 unless a DEM is written), so every expected value follows
from similar triangles: a line of sight from a target at height ``h_t`` to a
UAV at altitude ``A`` a horizontal distance ``L`` away is at height
``h_t + (A - h_t) s / L`` after ``s`` metres.
"""

from __future__ import annotations

import json
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import rasterio
import shapely
from click.testing import CliRunner
from conftest import (
    DEFAULT_CRS,
    DEFAULT_ORIGIN,
    SHARED_DATA,
    orbit_map,
    whole_map,
    write_box_city,
    write_coverage,
    write_dem,
)
from geotrack_cli.main import cli

from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.export import plan_json as planfile
from geotrack.maps.raster import (
    raster_grid,
    visibility_at_points,
    write_visibility_geotiff,
)
from geotrack.orbit import Orbit
from geotrack.planner import plan
from geotrack.world import World

E0, N0 = DEFAULT_ORIGIN
TARGET_H = 1.5


def world_of(polygons_local, heights) -> World:
    """A World of footprints given in local metres (shifted by ``DEFAULT_ORIGIN``)."""
    geoms = [shapely.affinity.translate(p, E0, N0) for p in polygons_local]
    gdf = gpd.GeoDataFrame({"height_m": heights}, geometry=geoms, crs=DEFAULT_CRS)
    return World.from_geodataframe(gdf, coverage=whole_map())


def local_area(xmin, ymin, xmax, ymax):
    return (E0 + xmin, N0 + ymin, E0 + xmax, N0 + ymax)


def cell_centres(values: np.ndarray, transform) -> tuple[np.ndarray, np.ndarray]:
    """Local coordinates (m) of every cell centre, from rasterio's own transform maths."""
    rows, cols = np.indices(values.shape)
    x, y = rasterio.transform.xy(transform, rows.ravel(), cols.ravel(), offset="center")
    return (np.asarray(x) - E0).reshape(values.shape), (np.asarray(y) - N0).reshape(values.shape)


# A 40 m x 200 m, 60 m tall slab at x in [200, 240]; the orbit (r = 50 m at 120 m)
# is centred at the origin, well to its west.
TOWER = shapely.box(200, -100, 240, 100)
TOWER_ORBIT = {"centre_xy": (E0, N0), "radius_m": 50.0, "altitude_m": 120.0}
TOWER_AREA = local_area(150, -60, 262, 60)


@pytest.fixture(scope="module")
def tower_world() -> World:
    return world_of([TOWER], [60.0])


@pytest.fixture(scope="module")
def tower_map(tower_world: World):
    return orbit_map(tower_world, **TOWER_ORBIT, area=TOWER_AREA, n_theta=12, resolution_m=2.0)


def test_tower_shadow_is_zero_open_ground_is_one(tower_map) -> None:
    values, transform = tower_map
    x, y = cell_centres(values, transform)
    # East of the slab: every line of sight reaches x = 240 after at most
    # 20 / (260 - 50) of its length, i.e. below 1.5 + 118.5 * 0.095 = 12.8 m < 60 m,
    # and within |y| <= 60 < 100: blocked from every waypoint.
    behind = x > 240
    # West of the slab no line of sight reaches x = 200: seen from every waypoint.
    open_ground = x < 200
    assert behind.sum() > 100 and open_ground.sum() > 100
    np.testing.assert_array_equal(values[behind], 0.0)
    np.testing.assert_array_equal(values[open_ground], 1.0)
    assert np.isnan(values[~behind & ~open_ground]).all()


def test_raster_matches_brute_force_per_segment(tower_world: World) -> None:
    # A second, shorter tower inside the area makes partial values appear.
    world = world_of([TOWER, shapely.box(170, -5, 180, 5)], [60.0, 40.0])
    area = local_area(150, -30, 200, 30)
    values, transform = orbit_map(
        world, **TOWER_ORBIT, area=area, n_theta=8, resolution_m=5.0, batch=7
    )
    x, y = cell_centres(values, transform)
    wp = Orbit(**TOWER_ORBIT).waypoints(8).reshape(-1, 3)
    expected = np.full(values.shape, np.nan)
    for idx in zip(*np.nonzero(~world.inside_building(x + E0, y + N0)), strict=True):
        target = np.array([[x[idx] + E0, y[idx] + N0, TARGET_H]])
        seen = [not world.blocked(u[None, :], target)[0] for u in wp]
        expected[idx] = np.mean(seen)
    assert ((expected > 0) & (expected < 1)).any()  # the small tower casts partial shadows
    np.testing.assert_allclose(values, expected, equal_nan=True)


# A wall taller than the orbit through its centre, along the north-south axis.
# With n_theta = 10 no waypoint lies above the wall (theta = 36 k deg, never 90
# or 270), 5 waypoints are east of it and 5 west: every cell sees exactly half.
WALL = shapely.box(-1, -2000, 1, 2000)
WALL_ORBIT = {"centre_xy": (E0, N0), "radius_m": 100.0, "altitude_m": 120.0}


@pytest.fixture(scope="module")
def wall_world() -> World:
    return world_of([WALL], [200.0])


def test_long_wall_hides_half_the_orbit(wall_world: World) -> None:
    values, _ = orbit_map(
        wall_world, **WALL_ORBIT, area=local_area(-60, -60, 60, 60), n_theta=10, resolution_m=4.0
    )
    assert values.shape == (30, 30)
    np.testing.assert_array_equal(values, 0.5)
    # ... and which half: the waypoints on the cell's side of the wall.
    wp = Orbit(**WALL_ORBIT).waypoints(10)
    east = np.cos(2 * np.pi * np.arange(10) / 10) > 0
    for x_local, side in ((30.0, east), (-30.0, ~east)):
        target = np.array([[E0 + x_local, N0 + 7.0, TARGET_H]])
        assert visibility_at_points(wall_world, target, wp[side])[0] == 1.0
        assert visibility_at_points(wall_world, target, wp[~side])[0] == 0.0


def test_count_mode_two_opposite_uavs(wall_world: World) -> None:
    # UAVs half an orbit apart: at every waypoint exactly one is on each side.
    kw = dict(area=local_area(-40, -40, 40, 40), n_theta=10, resolution_m=8.0)
    kw |= WALL_ORBIT | {"phases_rad": (0.0, np.pi)}
    count, _ = orbit_map(wall_world, mode="count", **kw)
    fraction, _ = orbit_map(wall_world, mode="fraction", **kw)
    np.testing.assert_array_equal(count, 1.0)
    np.testing.assert_array_equal(fraction, 1.0)


def test_courtyard_seen_only_within_its_sky_view() -> None:
    # A 60 m square block, 30 m tall, around a 20 m square courtyard; orbit r = 41 m
    # at 100 m over the courtyard centre. From the centre, towards orbit angle phi
    # the courtyard wall is d(phi) = 10 / max(|cos phi|, |sin phi|) away and the
    # line of sight is at 1.5 + 98.5 d / 41 m there: it clears the 30 m roof iff
    # that exceeds 30, i.e. for phi within 30.2 deg of a diagonal.
    block = shapely.box(-30, -30, 30, 30).difference(shapely.box(-10, -10, 10, 10))
    world = world_of([block], [30.0])
    orbit = {"centre_xy": (E0, N0), "radius_m": 41.0, "altitude_m": 100.0}
    phi = 2 * np.pi * np.arange(72) / 72
    d = 10.0 / np.maximum(np.abs(np.cos(phi)), np.abs(np.sin(phi)))
    z_at_wall = TARGET_H + (100.0 - TARGET_H) * d / 41.0
    assert np.abs(z_at_wall - 30.0).min() > 0.5  # no waypoint is a near-graze
    sees = z_at_wall > 30.0
    assert sees.sum() == 20  # 35, 40, 45, 50, 55 deg in each quadrant

    wp = Orbit(**orbit).waypoints(72)
    centre = np.array([[E0, N0, TARGET_H]])
    assert visibility_at_points(world, centre, wp[sees])[0] == 1.0
    assert visibility_at_points(world, centre, wp[~sees])[0] == 0.0

    values, transform = orbit_map(
        world, **orbit, area=local_area(-35.5, -35.5, 35.5, 35.5), n_theta=72, resolution_m=1.0
    )
    x, y = cell_centres(values, transform)
    assert values[(x == 0) & (y == 0)] == pytest.approx(20 / 72)
    ring = (np.maximum(np.abs(x), np.abs(y)) < 30) & (np.maximum(np.abs(x), np.abs(y)) > 10)
    assert np.isnan(values[ring]).all()
    assert np.isfinite(values[np.maximum(np.abs(x), np.abs(y)) < 10]).all()


def test_dem_raises_the_targets_and_outside_is_nodata(tmp_path: Path, tower_map) -> None:
    # The tower scene lifted onto a flat 50 m plateau, orbit 50 m higher: same map
    # where the DEM has nodes (x up to 245 m), nodata east of it.
    dem = write_dem(tmp_path, lambda x, y: np.full(np.broadcast(x, y).shape, 50.0),
                    (-100, -110, 250, 110))  # fmt: skip
    city = write_box_city(tmp_path, [[200, -100, 240, 100, 60.0]])
    world = World.from_files(city, dem, coverage=whole_map())
    orbit = TOWER_ORBIT | {"altitude_m": 170.0}
    values, transform = orbit_map(world, **orbit, area=TOWER_AREA, n_theta=12, resolution_m=2.0)
    flat, flat_transform = tower_map
    assert transform == flat_transform
    x, _ = cell_centres(values, transform)
    np.testing.assert_array_equal(values[x < 245], flat[x < 245])
    assert np.isnan(values[x > 245]).all()


def test_geotiff_round_trip_georeferencing(tmp_path: Path) -> None:
    # Two buildings with edges between cell centres; 300 x 300 cells so the
    # file gets an overview level.
    boxes = [shapely.box(-100, 20, -60, 90), shapely.box(80, -120, 96, -20)]
    world = world_of(boxes, [25.0, 40.0])
    values, transform = orbit_map(
        world, (E0, N0), 200.0, 150.0, area=local_area(-300, -300, 300, 300),
        n_theta=4, resolution_m=2.0,
    )  # fmt: skip
    path = write_visibility_geotiff(tmp_path / "vis.tif", values, transform, world.crs)
    with rasterio.open(path) as ds:
        assert ds.crs.to_epsg() == 32633
        assert ds.dtypes == ("float32",)
        assert ds.res == (2.0, 2.0)
        assert (ds.bounds.left, ds.bounds.top) == (E0 - 300, N0 + 300)
        assert ds.compression.name == "deflate" and ds.block_shapes == [(256, 256)]
        assert ds.overviews(1) == [2]
        assert ds.tags()["mode"] == "fraction"
        data = ds.read(1)
        # Known points of each building read back as nodata; their neighbours do not.
        for px, py in ((-80, 55), (-99, 89), (87.5, -70)):
            assert np.isnan(data[ds.index(E0 + px, N0 + py)])
        for px, py in ((-101, 55), (96, -70), (0, 0)):
            assert np.isfinite(data[ds.index(E0 + px, N0 + py)])
        # Every nodata cell is one whose centre lies in a footprint (rasterio's maths).
        rows, cols = np.indices(data.shape)
        cx, cy = ds.xy(rows.ravel(), cols.ravel())
    inside = shapely.contains_xy(
        shapely.union_all([shapely.affinity.translate(b, E0, N0) for b in boxes]), cx, cy
    ).reshape(data.shape)
    np.testing.assert_array_equal(np.isnan(data), inside)
    assert (tmp_path / "vis.tif.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["vis.tif", "vis.tif.png"]


def test_failed_write_leaves_the_old_file(tmp_path: Path, monkeypatch) -> None:
    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(rasterio.io.DatasetWriter, "build_overviews", broken)
    path = tmp_path / "vis.tif"
    path.write_bytes(b"old")
    _, _, transform = raster_grid(local_area(0, 0, 400, 400), 1.0)
    with pytest.raises(RuntimeError, match="disk full"):
        write_visibility_geotiff(path, np.zeros((400, 400)), transform, DEFAULT_CRS)
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["vis.tif"]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"area": local_area(10, 0, 0, 10)}, "area"),
        ({"resolution_m": 0.0}, "resolution"),
        ({"resolution_m": 0.001}, "coarser resolution"),
        ({"mode": "percent"}, "mode"),
        ({"n_theta": 0}, "n_theta"),
        ({"phases_rad": ()}, "UAV"),
    ],
)
def test_bad_arguments_raise_input_error(tower_world: World, kwargs: dict, message: str) -> None:
    args = {"area": TOWER_AREA, "n_theta": 4, "resolution_m": 10.0} | kwargs
    with pytest.raises(InputError, match=message):
        orbit_map(tower_world, **TOWER_ORBIT, **args)


def _real_or_generated(tmp_path: Path, which: str) -> Path:
    if which == "generated":
        boxes = [[-60, -40, -20, 30, 35.0], [10, -70, 50, -45, 12.0], [25, 20, 70, 60, "18 m"]]
        return write_box_city(
            tmp_path, [b[:4] for b in boxes], out_crs="EPSG:4326",
            properties={"height": [str(b[4]) for b in boxes]},
        )  # fmt: skip
    path = SHARED_DATA / "nyc_union_square.geojson"
    if not path.is_file():
        pytest.skip(f"{path} not available")
    return path


@pytest.mark.parametrize("which", ["generated", pytest.param("nyc", marks=pytest.mark.shared_data)])
def test_city_map_nodata_is_the_footprints(tmp_path: Path, which: str) -> None:
    world = World.from_files(_real_or_generated(tmp_path, which))
    xmin, ymin, xmax, ymax = world.bounds
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    area = (cx - 99.3, cy - 99.3, cx + 100.7, cy + 100.7)  # no cell centre on a metre line
    top = float(world.buildings["top_m"].max())
    values, transform = orbit_map(
        world, (cx, cy), 150.0, top + 60.0, area=area, n_theta=8, resolution_m=2.0
    )
    path = write_visibility_geotiff(tmp_path / "city.tif", values, transform, world.crs)
    with rasterio.open(path) as ds:
        data = ds.read(1)
        rows, cols = np.indices(data.shape)
        x, y = ds.xy(rows.ravel(), cols.ravel())
        assert ds.crs == rasterio.crs.CRS.from_wkt(world.crs.to_wkt())
    union = shapely.union_all(world.buildings.geometry.values)
    inside = shapely.contains_xy(union, x, y).reshape(data.shape)
    assert inside.any() and (~inside).any()
    np.testing.assert_array_equal(np.isnan(data), inside)
    finite = data[~inside]
    assert ((finite >= 0) & (finite <= 1)).all()
    np.testing.assert_allclose(finite * 8, np.round(finite * 8), atol=1e-5)  # k of 8 waypoints


# A plan over a small box city: 2 UAVs, paper target model (eq. 14).
PLAN_BOXES = [
    [-40, 10, -15, 60, 28.0],
    [15, -50, 45, -12, 25.0],
    [20, 15, 35, 50, 30.0],
    [-45, -40, -20, -15, 20.0],
    [-8, -70, 8, -55, 26.0],
]
PLAN_CONFIG = PlanConfig(
    n_uavs=2, n_ground=2000, n_theta=36, radius_m=100.0, altitude_m=60.0,
    t_opt_s=4.0, target_speed_mps=10.0,
)  # fmt: skip


@pytest.fixture(scope="module")
def plan_city(tmp_path_factory) -> Path:
    return write_box_city(tmp_path_factory.mktemp("plan"), PLAN_BOXES)


@pytest.fixture(scope="module")
def known(plan_city: Path) -> Path:
    """The plan city's surroundings are empty: a coverage far beyond it."""
    return write_coverage(plan_city.parent)


@pytest.fixture(scope="module")
def planned(plan_city: Path):
    world = World.from_files(plan_city, coverage=whole_map())
    return world, plan(world, (E0, N0), PLAN_CONFIG)


def plan_map(world: World, p, resolution_m: float = 1.0):
    r = p.config.r_tgt_m + 1.0
    tx, ty = p.target_xy
    return orbit_map(
        world, p.centre_xy, p.radius_m, p.altitude_m, phases_rad=p.phases_rad,
        n_theta=p.config.n_theta, target_height_m=p.config.target_height_m,
        area=(tx - r, ty - r, tx + r, ty + r), resolution_m=resolution_m,
    )  # fmt: skip


def test_plan_visibility_equals_the_map_at_the_plan_samples(planned) -> None:
    # At the plan's own sample points the map's quantity, weighted by the sample
    # weights, is plan.json's visibility exactly (same waypoints, same exact LOS).
    world, p = planned
    assert 0.3 < p.visibility_optimised < 0.99  # a non-trivial case
    wp = p.orbit.waypoints(p.config.n_theta)
    seen = visibility_at_points(world, p.samples_xyz, wp)
    assert seen @ p.sample_weights == pytest.approx(p.visibility_optimised, abs=1e-12)


def test_plan_map_weighted_by_the_target_law_matches_plan_json(planned) -> None:
    world, p = planned
    values, transform = plan_map(world, p)
    # (a) The raster read at each sample's cell: differs only where a cell
    # centre and a sample sit on different sides of a shadow edge.
    rows, cols = rasterio.transform.rowcol(transform, p.samples_xyz[:, 0], p.samples_xyz[:, 1])
    at_samples = values[rows, cols]
    ok = np.isfinite(at_samples)
    assert ok.mean() > 0.99
    w = p.sample_weights[ok] / p.sample_weights[ok].sum()
    assert at_samples[ok] @ w == pytest.approx(p.visibility_optimised, abs=0.01)
    # (b) The raster integrated against eq. 14's density, 1 / (2 pi r_tgt r) on the
    # free ground of the disc (renormalised): agrees within the Monte-Carlo error
    # of plan.json's 2000 samples (sd <= 0.5 / sqrt(2000) = 0.011).
    x, y = cell_centres(values, transform)
    r = np.hypot(x + E0 - p.target_xy[0], y + N0 - p.target_xy[1])
    density = np.where((r < p.config.r_tgt_m) & np.isfinite(values), 1.0 / r, 0.0)
    integral = np.nansum(values * density) / density.sum()
    assert integral == pytest.approx(p.visibility_optimised, abs=0.03)


def run(*args) -> object:
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_cli_plan_map_is_the_library_map(
    tmp_path: Path, plan_city: Path, known: Path, planned
) -> None:
    world, p = planned
    plan_json = planfile.write_plan_json(p, tmp_path / "plan.json")
    out = tmp_path / "maps" / "vis.tif"
    args = ["visibility", "--plan", plan_json, "--buildings", plan_city, "--out", out,
            "--coverage", known]  # fmt: skip
    result = run(*args, "--around", p.config.r_tgt_m + 1.0, "--resolution", 2, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["shape"] == [41, 41] and summary["mode"] == "fraction"
    expected, transform = plan_map(world, p, resolution_m=2.0)
    with rasterio.open(out) as ds:
        np.testing.assert_array_equal(ds.read(1), expected)
        assert ds.transform == transform
        assert float(ds.tags()["altitude_m"]) == p.altitude_m
    assert (tmp_path / "maps" / "vis.tif.png").is_file()


def test_cli_centre_mode_and_count(tmp_path: Path, plan_city: Path, known: Path, planned) -> None:
    world, _ = planned
    lon, lat = world.to_lonlat(E0 + 10.0, N0 - 5.0)
    out = tmp_path / "count.tif"
    result = run(
        "visibility", "--centre", f"{lon},{lat}", "--radius", 90, "--altitude", 70,
        "--uavs", 2, "--buildings", plan_city, "--around", 40, "--resolution", 4,
        "--n-theta", 12, "--count", "--out", out, "--coverage", known,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output
    cx, cy = world.to_local(lon, lat)
    expected, _ = orbit_map(
        world, (cx, cy), 90.0, 70.0, phases_rad=(0.0, np.pi), n_theta=12, mode="count",
        area=(cx - 40, cy - 40, cx + 40, cy + 40), resolution_m=4.0,
    )  # fmt: skip
    with rasterio.open(out) as ds:
        np.testing.assert_allclose(ds.read(1), expected)
        assert ds.tags()["mode"] == "count"
        assert ds.tags()["phases_deg"] == "0.000,180.000"


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--out", "vis.png"], "must be a GeoTIFF"),
        (["--plan", "missing.json", "--out", "v.tif"], "missing.json: plan file not found"),
        (["--radius", 50, "--out", "v.tif"], "give --plan FILE, or --centre"),
        (["--plan", "p.json", "--uavs", 3, "--out", "v.tif"], "either --plan or"),
        (["--centre", "15,40.6", "--radius", 50, "--altitude", 60, "--uavs", 3,
          "--phases", "0,90", "--out", "v.tif"], "3 but 2 phases"),
        (["--centre", "15,40.6", "--radius", 50, "--altitude", 60, "--area", "15,40,15.1,40.1",
          "--around", 10, "--out", "v.tif"], "--area or --around"),
    ],
)  # fmt: skip
def test_cli_bad_input_exits_2(tmp_path: Path, plan_city: Path, extra: list, message: str) -> None:
    args = [tmp_path / a if str(a).endswith((".json", ".tif", ".png")) else a for a in extra]
    result = run("visibility", "--buildings", plan_city, *args)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert not list(tmp_path.glob("v*"))


def test_cli_area_in_degrees(tmp_path: Path, plan_city: Path, planned) -> None:
    world, _ = planned
    west, south = world.to_lonlat(E0 - 50.0, N0 - 30.0)
    east, north = world.to_lonlat(E0 + 50.0, N0 + 30.0)
    centre = world.to_lonlat(E0, N0)
    out = tmp_path / "area.tif"
    result = run(
        "visibility", "--centre", f"{centre[0]},{centre[1]}", "--radius", 80, "--altitude", 70,
        "--buildings", plan_city, "--area", f"{west},{south},{east},{north}", "--resolution", 5,
        "--n-theta", 8, "--out", out,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    # The lon/lat box, reprojected, encloses the local 100 m x 60 m rectangle (UTM
    # meridian convergence near the central meridian is tiny: within a metre).
    with rasterio.open(out) as ds:
        left, bottom, right, top = ds.bounds
    assert left == pytest.approx(E0 - 50.0, abs=1.0) and top == pytest.approx(N0 + 30.0, abs=1.0)
    assert (right - left, top - bottom) == pytest.approx((100.0, 60.0), abs=5.0)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("phases_deg", ["north"]),
        ("radius_m", "wide"),
        ("n_theta", None),
        ("config", [1]),
        ("config", {"altitude_ref": "agl", "altitude_m": "high"}),
    ],
)
def test_cli_malformed_plan_exits_2(tmp_path: Path, plan_city: Path, planned, key, value) -> None:
    """A plan.json whose orbit values are not numbers: one line naming the file, no traceback."""
    _, p = planned
    doc = planfile.plan_document(p)
    doc[key] = value
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    result = run("visibility", "--plan", bad, "--buildings", plan_city, "--out", tmp_path / "v.tif")
    assert result.exit_code == 2, result.output
    assert f"{bad}: orbit values are not numbers" in result.output
    assert "Traceback" not in result.output and not list(tmp_path.glob("v*"))


def test_cli_plan_over_other_ground_exits_2(tmp_path: Path, plan_city: Path, planned) -> None:
    """A plan flown 60 m above flat ground at z = 0, mapped over a DEM at 50 m: refused.

    Without the check the orbit (60 m AMSL) would sit 10 m above the new
    ground and the map would describe another mission.
    """
    _, p = planned
    plan_json = planfile.write_plan_json(p, tmp_path / "plan.json")
    flat50 = lambda x, y: np.full(np.broadcast(x, y).shape, 50.0)  # noqa: E731
    dem = write_dem(tmp_path, flat50, (-300, -300, 300, 300))
    out = tmp_path / "v.tif"
    result = run("visibility", "--plan", plan_json, "--buildings", plan_city, "--dem", dem,
                 "--out", out)  # fmt: skip
    assert result.exit_code == 2, result.output
    assert "plan's ground at its target is 0.0 m, this map's is 50.0 m" in result.output
    assert not out.exists()
