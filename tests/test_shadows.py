"""Shadow maps (geotrack.maps._shadows.grid) against hand geometry and, cell for cell, the ray maps.

The ray map (``method="rays"``: one Embree ray per cell, waypoint and UAV)
is the referee: every shadow map here must equal it exactly (same float32
values, same NaN cells). Hand cases state their geometry in local metres
relative to ``DEFAULT_ORIGIN`` (flat ground at z = 0): a target at height
``h`` sees a UAV at ``(W, A)`` past a roof edge at height ``top`` a horizontal
distance ``d`` from it iff the roof edge is below the line of sight, i.e. by
similar triangles the shadow of a roof point ``p`` falls at
``W + (p - W) (A - h) / (A - top)``.
"""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
import rasterio
import shapely
from conftest import (
    DEFAULT_CRS,
    DEFAULT_ORIGIN,
    DEMO_CITY,
    DEMO_DEM,
    orbit_map,
    shared_file,
    whole_map,
)
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from geotrack.experiments.scenarios import random_scenario
from geotrack.io.rasters import read_dem
from geotrack.maps._shadows import grid as shadows
from geotrack.maps._shadows import terrain_kernels as terrain_k
from geotrack.maps._shadows.geometry import offset_edges
from geotrack.sensor import Sensor
from geotrack.world import World

E0, N0 = DEFAULT_ORIGIN


def world_of(polygons_local, heights, min_heights=None) -> World:
    """A flat-ground World of footprints given in local metres."""
    geoms = [shapely.affinity.translate(p, E0, N0) for p in polygons_local]
    columns = {"height_m": heights}
    if min_heights is not None:
        columns["min_height_m"] = min_heights
    gdf = gpd.GeoDataFrame(columns, geometry=geoms, crs=DEFAULT_CRS)
    return World.from_geodataframe(gdf, coverage=whole_map())


def local_area(xmin, ymin, xmax, ymax):
    return (E0 + xmin, N0 + ymin, E0 + xmax, N0 + ymax)


def both_maps(world: World, **kwargs):
    """The shadow map and the ray map of the same orbit; asserts the shadow method ran."""
    info = {}
    fast, transform = orbit_map(world, info=info, **kwargs)
    slow, transform_rays = orbit_map(world, method="rays", **kwargs)
    assert transform == transform_rays
    assert info["method"] == "shadows"
    return fast, slow, transform, info


def assert_same_map(fast: np.ndarray, slow: np.ndarray) -> None:
    assert fast.dtype == slow.dtype == np.float32
    np.testing.assert_array_equal(np.isnan(fast), np.isnan(slow))
    differ = np.flatnonzero(~((fast == slow) | np.isnan(slow)))
    assert differ.size == 0, f"{differ.size} cells differ, first {differ[:5]}"


def centres(values: np.ndarray, transform) -> tuple[np.ndarray, np.ndarray]:
    """Local coordinates (m) of every cell centre."""
    rows, cols = np.indices(values.shape)
    x, y = rasterio.transform.xy(transform, rows.ravel(), cols.ravel(), offset="center")
    return (np.asarray(x) - E0).reshape(values.shape), (np.asarray(y) - N0).reshape(values.shape)


# One waypoint straight above the local origin: radius 0, n_theta 1.
ABOVE_ORIGIN = {"centre_xy": (E0, N0), "radius_m": 0.0, "n_theta": 1}


def test_box_shadow_has_the_similar_triangle_corners() -> None:
    """A 10 m x 10 m box, 20 m tall, 10-20 m east of a UAV at 100 m: its shadow on the
    plane of 1.5 m targets is the hull of the footprint and the roof scaled by
    s = (100 - 1.5) / (100 - 20) about the UAV, corner for corner."""
    box = shapely.box(10, -5, 20, 5)
    world = world_of([box], [20.0])
    h, a, top = 1.5, 100.0, 20.0
    s = (a - h) / (a - top)
    hull = shapely.convex_hull(shapely.union(box, shapely.affinity.scale(box, s, s, origin=(0, 0))))
    np.testing.assert_allclose(
        sorted(shapely.get_coordinates(hull)[:-1].tolist()),
        sorted([[10, -5], [10, 5], [10 * s, -5 * s], [10 * s, 5 * s], [20 * s, -5 * s],
                [20 * s, 5 * s]]),
    )  # fmt: skip
    fast, slow, transform, info = both_maps(
        world, **ABOVE_ORIGIN, altitude_m=a, target_height_m=h,
        area=local_area(0.03, -10.03, 30.03, 9.97), resolution_m=0.25,
    )  # fmt: skip
    assert_same_map(fast, slow)
    x, y = centres(fast, transform)
    pts = shapely.points(x.ravel(), y.ravel())
    assert shapely.distance(pts, shapely.boundary(hull)).min() > 1e-3  # no centre on an edge
    shadow = shapely.contains(hull, pts).reshape(x.shape) & ~shapely.intersects(box, pts).reshape(
        x.shape
    )
    ground = np.isfinite(fast)
    np.testing.assert_array_equal(fast[ground] == 0.0, shadow[ground])
    assert shadow.sum() > 1000 and (fast[ground] == 1.0).sum() > 1000
    # the far corners: just inside is dark, just outside is lit
    far_x = 20 * s
    assert fast[np.unravel_index(np.argmin(np.hypot(x - (far_x - 0.2), y)), x.shape)] == 0.0
    assert fast[np.unravel_index(np.argmin(np.hypot(x - (far_x + 0.2), y)), x.shape)] == 1.0
    assert info["rays"] < 0.05 * info["pairs"]


def test_building_taller_than_the_uav_shadows_to_the_map_edge() -> None:
    """A 150 m slab seen from 100 m: every cell whose ground track to the UAV crosses the
    footprint is dark, all the way to the edge of the map."""
    slab = shapely.box(20, -10, 24, 10)
    world = world_of([slab], [150.0])
    fast, slow, transform, info = both_maps(
        world, **ABOVE_ORIGIN, altitude_m=100.0, area=local_area(-10.1, -60.1, 160.1, 59.9),
        resolution_m=1.0,
    )  # fmt: skip
    assert_same_map(fast, slow)
    x, y = centres(fast, transform)
    tracks = shapely.linestrings(np.stack([np.stack([x, y], -1).reshape(-1, 2),
                                           np.zeros((x.size, 2))], axis=1))  # fmt: skip
    crosses = shapely.intersects(tracks, slab).reshape(x.shape)
    ground = np.isfinite(fast)
    np.testing.assert_array_equal(fast[ground] == 0.0, crosses[ground])
    edge = (x > 159) & (np.abs(y) < 60 * 24 / 160 * 0.9)  # inside the wedge at the map edge
    assert edge.any() and (fast[edge] == 0.0).all()


def test_courtyard_sees_the_uav_above_its_wall_line() -> None:
    """A 30 m ring with a 20 m x 20 m courtyard, UAV over the ring at (12, 0, 120): a target
    sees it iff its line of sight leaves the courtyard above the roof, i.e. when the
    height at the exit through the inner wall exceeds 30 m."""
    ring = shapely.Polygon(
        [(-20, -20), (20, -20), (20, 20), (-20, 20)],
        [[(-10, -10), (10, -10), (10, 10), (-10, 10)]],
    )
    world = world_of([ring], [30.0])
    h, a, top = 1.5, 120.0, 30.0
    fast, slow, transform, _ = both_maps(
        world, centre_xy=(E0 + 12.0, N0), radius_m=0.0, n_theta=1, altitude_m=a,
        target_height_m=h, area=local_area(-9.9, -9.9, 9.9, 9.9), resolution_m=0.45,
    )  # fmt: skip
    assert_same_map(fast, slow)
    x, y = centres(fast, transform)
    dx, dy = 12.0 - x, 0.0 - y
    # leave the square |x|, |y| <= 10 towards the UAV: first slab exit
    with np.errstate(divide="ignore"):
        u = np.minimum((10.0 - x) / dx, np.where(dy > 0, (10 - y) / dy, (-10 - y) / dy))
    z_exit = h + (a - h) * u
    court = (np.abs(x) < 10) & (np.abs(y) < 10)
    assert court.sum() > 1500 and np.isfinite(fast[court]).all()
    np.testing.assert_array_equal(fast[court] == 1.0, z_exit[court] > top)
    assert (fast[court] == 1.0).any() and (fast[court] == 0.0).any()


def test_raised_solid_is_exact_below_and_above_its_base() -> None:
    """A bridge deck 6-8 m above the ground (min_height 6 m) beside a plain box: targets
    below the deck's base get rays, and the map is the ray map."""
    deck = shapely.box(-40, -5, 40, 5)
    box = shapely.box(30, 20, 45, 35)
    world = world_of([deck, box], [8.0, 25.0], min_heights=[6.0, 0.0])
    fast, slow, _, info = both_maps(
        world, centre_xy=(E0, N0), radius_m=60.0, altitude_m=70.0, n_theta=12,
        area=local_area(-60.3, -60.3, 60.3, 60.3), resolution_m=1.0,
    )  # fmt: skip
    assert_same_map(fast, slow)
    assert (fast[np.isfinite(fast)] < 1).any()
    assert info["rays"] < 0.2 * info["pairs"]


def test_several_uavs_count_and_sensor_range_match_the_rays() -> None:
    boxes = [
        shapely.box(-40, 10, -15, 60),
        shapely.box(15, -50, 45, -12),
        shapely.box(20, 15, 35, 50),
    ]
    world = world_of(boxes, [28.0, 25.0, 45.0])
    common = {
        "centre_xy": (E0 + 5, N0 - 3), "radius_m": 90.0, "altitude_m": 60.0, "n_theta": 12,
        "phases_rad": (0.0, 2.0, 4.0), "area": local_area(-80.5, -80.5, 80.5, 80.5),
        "resolution_m": 1.0,
    }  # fmt: skip
    sensors = (
        {"sensor": Sensor(max_range_m=110.0)},
        {"sensor": Sensor(min_elevation_deg=30.0, max_elevation_deg=55.0)},
        {"sensor": Sensor(max_range_m=120.0, min_elevation_deg=25.0), "mode": "count"},
    )
    for extra in ({"mode": "fraction"}, {"mode": "count"}, *sensors):
        fast, slow, _, _ = both_maps(world, **common, **extra)
        assert_same_map(fast, slow)
        assert len(np.unique(fast[np.isfinite(fast)])) > 3
    for phases in ((0.0,), (0.0, 3.0)):  # one and two UAVs on flat ground, range-limited
        fast, slow, _, _ = both_maps(
            world, **(common | {"phases_rad": phases}), sensor=Sensor(max_range_m=125.0)
        )
        assert_same_map(fast, slow)
        unlimited, _ = orbit_map(world, **(common | {"phases_rad": phases}))
        less = (fast < unlimited)[np.isfinite(fast)].mean()
        assert 0.1 < less < 0.9  # the range cuts through the map


def test_uav_grazing_a_roof_falls_back_to_rays() -> None:
    """A UAV 1 mm above a roof is too close for the shadows: all its pairs are ray cast."""
    world = world_of([shapely.box(-10, -10, 10, 10)], [40.0])
    fast, slow, _, info = both_maps(
        world, **ABOVE_ORIGIN, altitude_m=40.001, area=local_area(-50.5, -50.5, 50.5, 50.5),
        resolution_m=1.0,
    )  # fmt: skip
    assert_same_map(fast, slow)
    assert info["rays"] == info["pairs"]


def test_other_obstacle_layers_use_the_rays(monkeypatch) -> None:
    """A scene with triangles that are not extruded footprints or DEM is mapped by rays."""
    world = world_of([shapely.box(-10, -10, 10, 10)], [20.0])
    assert shadows.footprint_scene(world)
    monkeypatch.setattr(world, "n_triangles", world.n_triangles + 2)
    assert not shadows.footprint_scene(world)
    info = {}
    orbit_map(world, (E0, N0), 30.0, 60.0, area=local_area(-20, -20, 20, 20),
                      n_theta=4, resolution_m=4.0, info=info)  # fmt: skip
    assert info["method"] == "rays" and info["rays"] == info["pairs"]


def test_footprint_cells_equal_inside_building() -> None:
    """The fast footprint mask equals World.inside_building, centres on edges included;
    the near mask holds the cells outside within the given distance."""
    world = world_of(
        [shapely.box(0, 0, 10, 10), shapely.Polygon([(20, 0), (30, 5), (20, 10)]),
         shapely.box(-10, -10, -2, -2).difference(shapely.box(-8, -8, -4, -4))],
        [10.0, 10.0, 10.0],
    )  # fmt: skip
    x = E0 + np.arange(-12.0, 32.0, 0.5)  # centres on the box edges and corners
    y = N0 + np.arange(12.0, -12.0, -0.5)
    mask, near = shadows.footprint_cells(world, x, y, near_m=0.3)
    gx, gy = np.meshgrid(x, y)
    np.testing.assert_array_equal(mask, world.inside_building(gx, gy))
    assert mask.sum() > 400
    dist = shapely.distance(shapely.union_all(world.buildings.geometry.values),
                            shapely.points(gx, gy))  # fmt: skip
    assert not (near & mask).any()
    assert near[(dist > 0) & (dist <= 0.3)].all()
    assert not near[dist > 0.6].any()  # mitred growth reaches at most twice as far


def test_shrunk_courtyards_keep_their_holes_at_utm_magnitudes() -> None:
    """The inside mask's shrunk footprints stay inside the footprints, courtyards open: a
    one-chord negative buffer of GEOS drops the hole of about 1 in 130 rotations of a
    courtyard block this far from the origin (the inside mask then filled the courtyard)."""
    rng = np.random.default_rng(0)
    block = shapely.box(20, 20, 60, 60).difference(shapely.box(32, 32, 48, 48))
    polys = np.array([
        shapely.affinity.translate(shapely.affinity.rotate(block, a, origin="centroid"), E0, N0)
        for a in rng.uniform(0.0, 90.0, 1000)
    ])  # fmt: skip
    parts, owner = offset_edges(polys, -shadows.RASTER_PAD_M)
    assert owner.tolist() == list(range(len(polys)))
    assert shapely.get_num_interior_rings(parts).tolist() == [1] * len(polys)
    assert shapely.contains(polys, parts).all()


@pytest.mark.parametrize("index", range(4))
def test_random_scenario_cities(index: int) -> None:
    """The Monte-Carlo's random box cities (rotated blocks, 10-80 m), flat and on hills."""
    sc = random_scenario(7, index, terrain=index % 2 == 1)
    world = World.from_geodataframe(sc.buildings, sc.terrain)
    tx, ty = sc.target_xy
    fast, slow, _, info = both_maps(
        world, centre_xy=(tx, ty), radius_m=150.0, altitude_m=sc.config.altitude_m, n_theta=8,
        area=(tx - 160.3, ty - 160.3, tx + 160.3, ty + 160.3), resolution_m=2.0,
    )  # fmt: skip
    assert_same_map(fast, slow)
    assert info["rays"] < 0.35 * info["pairs"]


@st.composite
def cities(draw):
    """Rotated boxes (some with courtyards, some raised, some taller than the UAV)."""
    n = draw(st.integers(1, 8))
    polys, heights, mins = [], [], []
    for _ in range(n):
        cx, cy = draw(st.floats(-50, 50)), draw(st.floats(-50, 50))
        w, d = draw(st.floats(2, 25)), draw(st.floats(2, 25))
        angle = draw(st.floats(0, 90))
        p = shapely.box(cx - w / 2, cy - d / 2, cx + w / 2, cy + d / 2)
        if draw(st.booleans()) and min(w, d) > 8:
            p = p.difference(shapely.box(cx - w / 4, cy - d / 4, cx + w / 4, cy + d / 4))
        polys.append(shapely.affinity.rotate(p, angle, origin=(cx, cy)))
        heights.append(draw(st.sampled_from([5.0, 12.0, 30.0, 58.0, 75.0])))
        mins.append(draw(st.sampled_from([0.0, 0.0, 0.0, 3.0])))
    union = shapely.union_all(polys)
    if not union.is_valid or union.is_empty:
        union = shapely.make_valid(union)
    return polys, heights, mins


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    city=cities(),
    altitude=st.sampled_from([40.0, 60.0, 100.0]),
    radius=st.floats(0.0, 80.0),
    offset=st.floats(0.0, 1.0),
    res=st.sampled_from([1.0, 1.7, 2.5]),
    height=st.sampled_from([0.0, 1.5, 4.0]),
)
@example(  # targets on the ground 6e-8 m from a wall: only the near-footprint rays decide them
    city=([shapely.box(-1, 0.5, 1, 2.5), shapely.box(-1, -1, 1, 1)], [5.0, 5.0], [0.0, 0.0]),
    altitude=40.0, radius=0.0, offset=5.960464477539063e-08, res=1.0, height=0.0,
)  # fmt: skip
def test_property_random_cities_equal_the_rays(city, altitude, radius, offset, res, height):
    polys, heights, mins = city
    world = world_of(polys, heights, mins)
    fast, slow, _, _ = both_maps(
        world, centre_xy=(E0 + 3.0, N0 - 2.0), radius_m=radius, altitude_m=altitude,
        n_theta=5, target_height_m=height, resolution_m=res,
        area=local_area(-70 + offset, -70 + offset, 70 + offset, 70 + offset),
    )  # fmt: skip
    assert_same_map(fast, slow)


@pytest.mark.parametrize(
    ("n_uavs", "max_range", "mode"),
    [(1, None, "fraction"), (1, 230.0, "fraction"), (2, 230.0, "fraction"), (2, 230.0, "count")],
)
def test_demo_city_on_its_dem(n_uavs: int, max_range: float | None, mode: str) -> None:
    """One UAV, and the README's case: two UAVs with a range that cuts through the map (the
    cells out of range are settled before the shadows are burnt)."""
    world = World.from_files(DEMO_CITY, DEMO_DEM)
    xmin, ymin, xmax, ymax = world.buildings.total_bounds
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    orbit = dict(
        centre_xy=(cx, cy), radius_m=150.0, altitude_m=float(world.ground_z(cx, cy)) + 120,
        n_theta=12, area=(cx - 250, cy - 250, cx + 250, cy + 250), resolution_m=2.0,
        phases_rad=tuple(np.arange(n_uavs) * np.pi), mode=mode,
    )  # fmt: skip
    fast, slow, _, info = both_maps(world, **orbit, sensor=Sensor(max_range_m=max_range))
    assert_same_map(fast, slow)
    assert info["rays"] < 0.2 * info["pairs"]
    if max_range is not None:  # some cells are out of range at some waypoints, not at all
        unlimited, _ = orbit_map(world, **orbit)
        less = fast < unlimited
        assert 0.05 < less[np.isfinite(fast)].mean() < 0.95


@pytest.mark.shared_data
def test_capetown_dem_with_buildings() -> None:
    """Real slopes (Cape Town, 25 m DEM, 0-320 m) with box buildings added on them."""
    terrain = read_dem(shared_file("capetown_woodstock_dem_utm34s.tif"), crs="EPSG:32734")
    xmin, ymin, xmax, ymax = terrain.bounds
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    rng = np.random.default_rng(3)
    centres_xy = rng.uniform(-300, 300, (60, 2)) + (cx, cy)
    boxes = shapely.box(*(centres_xy - 8).T, *(centres_xy + 8).T)
    gdf = gpd.GeoDataFrame({"height_m": rng.uniform(6, 40, 60)}, geometry=boxes, crs="EPSG:32734")
    world = World.from_geodataframe(gdf, terrain)
    alt = float(world.ground_z(cx, cy)) + 150
    fast, slow, _, _ = both_maps(
        world, centre_xy=(cx, cy), radius_m=200.0, altitude_m=alt, n_theta=8,
        area=(cx - 400, cy - 400, cx + 400, cy + 400), resolution_m=4.0,
    )  # fmt: skip
    assert_same_map(fast, slow)


@pytest.mark.shared_data
@pytest.mark.parametrize(
    ("name", "below_top"),
    [("nyc_union_square.geojson", 10.0), ("berlin_prenzlauer_berg.geojson", -3.0)],
)
def test_real_cities_equal_the_rays(name: str, below_top: float) -> None:
    """Above every roof with one UAV; with two UAVs below NYC's tallest tower (its shadow
    reaches the map edge; two positions are inside it), just above Berlin's 22 m eaves."""
    world = World.from_files(shared_file(name))
    assert shadows.footprint_scene(world)
    xmin, ymin, xmax, ymax = world.bounds
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    top = float(world.buildings["top_m"].max())
    for altitude, n_uavs in ((top + 40.0, 1), (top - below_top, 2)):
        fast, slow, _, info = both_maps(
            world, centre_xy=(cx, cy), radius_m=150.0, altitude_m=altitude, n_theta=12,
            phases_rad=tuple(np.arange(n_uavs) * np.pi), resolution_m=1.0,
            area=(cx - 230, cy - 230, cx + 230, cy + 230),
        )  # fmt: skip
        assert_same_map(fast, slow)
        # positions inside a tower (NYC's orbit below its top crosses one) are all rays
        fallback = info["fallback_positions"] / (12 * n_uavs)
        assert fallback < 0.1
        assert info["rays"] < (fallback + 0.05) * info["pairs"]


@pytest.mark.parametrize(("iw", "jw"), [(0, 0), (3, 5), (6, 8), (6, 0), (2, 8)])
def test_rectangle_max_is_the_brute_force_maximum(iw: int, jw: int) -> None:
    """Every cell gets the maximum over the rectangle between it and (iw, jw), whatever the
    output buffer held before (it is filled with garbage here)."""
    values = np.random.default_rng(iw * 10 + jw).normal(size=(7, 9))
    out = np.full_like(values, 1e9)
    terrain_k.rectangle_max(values, iw, jw, out)
    for i in range(7):
        for j in range(9):
            block = values[min(i, iw) : max(i, iw) + 1, min(j, jw) : max(j, jw) + 1]
            assert out[i, j] == block.max()


def test_shadow_maps_do_not_depend_on_the_thread_count(monkeypatch) -> None:
    """Two threads take the waypoints as they come; one thread takes them all: same map, same
    rays."""
    world = World.from_files(DEMO_CITY, DEMO_DEM)
    xmin, ymin, xmax, ymax = world.buildings.total_bounds
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    kwargs = dict(
        centre_xy=(cx, cy), radius_m=150.0, altitude_m=float(world.ground_z(cx, cy)) + 120,
        n_theta=6, area=(cx - 200, cy - 200, cx + 200, cy + 200), resolution_m=4.0,
    )  # fmt: skip
    runs = []
    for threads in (1, 2):
        monkeypatch.setattr(shadows, "THREADS", threads)
        info = {}
        runs.append((orbit_map(world, info=info, **kwargs)[0], info["rays"]))
    assert_same_map(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]


def test_cli_methods_write_the_same_map(tmp_path) -> None:
    """``geotrack visibility`` (shadows by default) and ``--method rays``: identical GeoTIFFs;
    ``--json`` tells the method and the rays cast."""
    import json

    from click.testing import CliRunner
    from conftest import write_box_city
    from geotrack_cli.main import cli

    city = write_box_city(tmp_path, [[-40, 10, -15, 60, 28.0], [15, -50, 45, -12, 45.0]])
    world = World.from_files(city)
    lon, lat = world.to_lonlat(E0, N0)
    maps, summaries = [], []
    for method in ("shadows", "rays"):
        out = tmp_path / f"{method}.tif"
        result = CliRunner().invoke(cli, [
            "visibility", "--centre", f"{lon},{lat}", "--radius", "80", "--altitude", "60",
            "--buildings", str(city), "--around", "70", "--n-theta", "12", "--method", method,
            "--out", str(out), "--json",
        ])  # fmt: skip
        assert result.exit_code == 0, result.output
        summaries.append(json.loads(result.output))
        with rasterio.open(out) as ds:
            maps.append(ds.read(1))
    assert_same_map(*maps)
    fast, slow = summaries
    assert (fast["method"], slow["method"]) == ("shadows", "rays")
    assert fast["pairs"] == slow["pairs"] == slow["rays"] > 10 * fast["rays"]
