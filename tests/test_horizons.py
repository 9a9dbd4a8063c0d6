"""Horizons settle clear lines of sight without Embree: the same answer as every ray cast."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
import shapely

from geotrack.io.terrain import Terrain
from geotrack.los.costs import ExactLos
from geotrack.los.samples import TargetSamples
from geotrack.sensor import Sensor
from geotrack.world import World
from geotrack.world.horizons import MARGIN_M, Horizons, height_grid

UTM33 = "EPSG:32633"
X0, Y0 = 500_000.0, 4_500_000.0


def _city(terrain: bool) -> World:
    """Random boxes (5-40 m tall) over 400 m x 400 m, on rough terrain or on z = 0."""
    rng = np.random.default_rng(7)
    boxes = []
    for _ in range(60):
        x, y = rng.uniform(0, 380, 2)
        w, d = rng.uniform(4, 25, 2)
        boxes.append(shapely.box(X0 + x, Y0 + y, X0 + x + w, Y0 + y + d))
    b = gpd.GeoDataFrame({"height_m": rng.uniform(5, 40, len(boxes))}, geometry=boxes, crs=UTM33)
    t = None
    if terrain:
        x = X0 - 50 + 5.0 * np.arange(101)
        y = Y0 - 50 + 5.0 * np.arange(101)
        gx, gy = np.meshgrid(x, y)
        z = 100 + 0.05 * (gx - X0) + 3 * np.sin((gy - Y0) / 30) + rng.uniform(0, 0.5, gx.shape)
        t = Terrain(x, y, z, UTM33)
    return World.from_geodataframe(b, t)


def _ground_points(world: World, n: int, rng: np.random.Generator) -> np.ndarray:
    xy = rng.uniform([X0, Y0], [X0 + 400, Y0 + 400], (4 * n, 2))
    xy = xy[~world.inside_building(xy[:, 0], xy[:, 1])][:n]
    return np.column_stack([xy, world.ground_z(xy[:, 0], xy[:, 1]) + 1.5])


@pytest.mark.parametrize("terrain", [False, True])
def test_horizons_equal_every_ray(terrain: bool) -> None:
    """The visibility of random segments (UAVs 20-150 m up, some below the roofs) equals
    Embree's on every segment, and the horizons settle a good share of them."""
    world = _city(terrain)
    rng = np.random.default_rng(1)
    starts = _ground_points(world, 150, rng)
    ends = np.column_stack(
        [
            rng.uniform([X0 - 60, Y0 - 60], [X0 + 460, Y0 + 460], (400, 2)),
            world.z_range[0] + rng.uniform(-5, 150, 400),
        ]
    )
    h = Horizons(world, starts, 300.0)
    got = h.visibility(ends)
    assert np.array_equal(got, world.visibility(starts, ends))
    assert h.n_settled + h.n_cast == got.size
    assert h.n_settled > 0.2 * got.size
    assert got.mean() > 0.3 and not got.all()


def test_height_grid_bounds_every_triangle() -> None:
    """Every scene vertex lies at or below the grid's height of its cell (hand check)."""
    world = _city(True)
    grid = height_grid(world)
    assert grid is not None
    for vertices, triangles in world.mesh_parts().values():
        used = vertices[np.unique(triangles)]
        j = np.floor((used[:, 0] - grid.x0) / grid.cell_m).astype(int)
        i = np.floor((used[:, 1] - grid.y0) / grid.cell_m).astype(int)
        assert np.all(used[:, 2] <= grid.levels[0][i, j])
    top = grid.levels[0]
    assert grid.levels[1][3, 4] == top[6:8, 8:10].max()


def test_a_wall_by_hand() -> None:
    """A 20 m wall 10 m east of a target on flat ground: a segment to a UAV rising over
    it by more than the margin is settled, one grazing the wall's top is cast (and
    Embree finds it clear), one through the wall is cast and blocked."""
    wall = shapely.box(X0 + 10, Y0 - 50, X0 + 12, Y0 + 50)
    world = World.from_geodataframe(
        gpd.GeoDataFrame({"height_m": [20.0]}, geometry=[wall], crs=UTM33)
    )
    start = np.array([[X0, Y0, 1.5]])
    # at the wall's near edge (10 m): 27.5 m up; 20 m + MARGIN / 2; 15 m (blocked)
    ends = np.array([[X0 + 40, Y0, 1.5 + 4 * z] for z in (26.0, 18.5 + MARGIN_M / 2, 13.5)])
    h = Horizons(world, start, 100.0)
    got = h.visibility(ends)
    assert got[0].tolist() == [True, True, False]
    assert got[0].tolist() == world.visibility(start, ends)[0].tolist()
    assert h.n_settled == 1 and h.n_cast == 2


def test_exact_los_with_reach_equals_without() -> None:
    """ExactLos with horizons (``reach_m``) evaluates to the same LosEval, sensor limits
    and coverage included."""
    world = _city(True)
    rng = np.random.default_rng(3)
    pts = _ground_points(world, 80, rng)
    samples = TargetSamples(pts, np.full(len(pts), 1.0 / len(pts)), "uniform")
    sensor = Sensor(max_range_m=200.0)
    uav = np.column_stack(
        [rng.uniform([X0, Y0], [X0 + 400, Y0 + 400], (144, 2)), np.full(144, 230.0)]
    )
    a = ExactLos(world, samples, sensor).evaluate(uav)
    b = ExactLos(world, samples, sensor, reach_m=250.0).evaluate(uav)
    assert np.array_equal(a.blocked, b.blocked) and np.array_equal(a.unknown, b.unknown)
    assert a.blocked.any() and not a.blocked.all()
