"""Pursuit's airspace: the free-cell grid is conservative, and no planned chord crosses a wall."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, box_polygons

from geotrack.closedloop import SimConfig
from geotrack.closedloop.airspace import Airspace, grid_margin
from geotrack.closedloop.flight import FlightState
from geotrack.closedloop.observation import TargetEstimate
from geotrack.closedloop.strategies.base import Situation
from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.closedloop.strategies.pursuit import Pursuit, PursuitConfig
from geotrack.config import PlanConfig
from geotrack.world import World

ORIGIN = np.array(DEFAULT_ORIGIN)
#: Boxes (xmin, ymin, xmax, ymax, height), local metres: some above the test altitude.
BOXES = np.array(
    [
        [-60.0, -40.0, -20.0, 30.0, 90.0],
        [10.0, 5.0, 35.0, 50.0, 45.0],
        [40.0, -70.0, 52.0, -10.0, 120.0],
        [-10.0, -90.0, 20.0, -60.0, 70.0],
    ]
)
#: A wall 1 m thick from y = -400 to 400 m, 300 m tall, at x = 0 (local metres).
WALL = np.array([[-0.5, -400.0, 0.5, 400.0, 300.0]])


def _world(boxes: np.ndarray) -> World:
    gdf = gpd.GeoDataFrame(
        {"height_m": boxes[:, 4]}, geometry=box_polygons(boxes[:, :4]), crs=DEFAULT_CRS
    )
    return World.from_geodataframe(gdf)


def _box_clearance(xyz: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Closed form: the distance (m) from local points (N, 3) to the nearest box solid (from
    the ground up) or to the ground plane z = 0."""
    lo = np.column_stack([boxes[:, :2], np.zeros(len(boxes))])
    hi = np.column_stack([boxes[:, 2:4], boxes[:, 4]])
    gap = np.maximum(np.maximum(lo[None] - xyz[:, None], 0.0), xyz[:, None] - hi[None])
    return np.minimum(np.linalg.norm(gap, axis=2).min(axis=1), xyz[:, 2])


@pytest.mark.parametrize("cell", [5.0, 2.5, 2.0])
def test_the_grid_bound_holds_at_every_point_and_loses_at_most_a_cell_diagonal(cell):
    """Random points at 60 m among boxes (some taller): the grid's clearance bound is never
    above the closed-form distance to the boxes and the ground, nor (outside the boxes) more
    than a cell's diagonal below it; a point the grid calls free (clearance 20 m) is free by
    :meth:`Airspace.free` and clears the boxes by 20 m."""
    world = _world(BOXES)
    air = Airspace(world, PlanConfig(clearance_m=20.0), cell_m=cell)
    rng = np.random.default_rng(3)
    local = rng.uniform(-130.0, 130.0, (20_000, 2))
    bound = air.clearance_on_grid(ORIGIN + local, 60.0)
    exact = _box_clearance(np.column_stack([local, np.full(len(local), 60.0)]), BOXES)
    assert (bound <= exact).all()
    outside = exact > 0  # inside a box the World's clearance is negative, the closed form 0
    assert (bound[outside] >= exact[outside] - 2 * grid_margin(cell) - 1e-3).all()
    assert np.median(exact - bound) > 0.2 * grid_margin(cell)  # not exact: a real bound
    on_grid = air.free_on_grid(ORIGIN + local, 60.0)
    np.testing.assert_array_equal(on_grid, bound >= 20.0)
    assert (exact[on_grid] >= 20.0).all()
    assert air.free(np.column_stack([ORIGIN + local, np.full(len(local), 60.0)])[on_grid]).all()
    assert 1000 < on_grid.sum() < len(local) - 1000


def test_a_chord_the_pursuit_calls_free_clears_the_boxes_everywhere():
    """Random chords of 5-40 m among the boxes, clearance 20 m, 2.5 m cells, pieces of 2 m:
    every chord :meth:`Pursuit._blocked` passes clears the boxes by 20 m at each of 200
    points along it (closed form); many chords pass within 5 m of that limit."""
    world = _world(BOXES)
    cfg = PlanConfig(n_uavs=1, clearance_m=20.0, altitude_m=60.0)
    p = Pursuit(world, cfg, SimConfig(), PursuitConfig(airspace_cell_m=2.5, check_spacing_m=2.0))
    rng = np.random.default_rng(5)
    a = rng.uniform(-130.0, 130.0, (5000, 2))
    angle, length = rng.uniform(0.0, 2 * np.pi, 5000), rng.uniform(5.0, 40.0, 5000)
    b = a + length[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
    blocked = p._blocked(ORIGIN + a, (ORIGIN + b)[:, None], 60.0)[:, 0]
    f = np.linspace(0.0, 1.0, 200)
    along = a[:, None] + (b - a)[:, None] * f[None, :, None]
    xyz = np.concatenate([along, np.full((*along.shape[:2], 1), 60.0)], axis=-1)
    low = _box_clearance(xyz.reshape(-1, 3), BOXES).reshape(along.shape[:2]).min(axis=1)
    assert (low[~blocked] >= 20.0).all()
    assert (low[~blocked] < 25.0).sum() > 100
    assert blocked.sum() > 500


def _wall_pursuit(config: PursuitConfig) -> Pursuit:
    cfg = PlanConfig(n_uavs=1, clearance_m=5.0, altitude_m=100.0)
    return Pursuit(_world(WALL), cfg, SimConfig(), config)


def test_a_chord_across_a_thin_wall_is_blocked_though_both_score_samples_are_free():
    """Score samples 31.2 m apart, 15.1 m either side of a 1 m wall, clearance 5 m: each
    sample clears by 15 m, so score-step checks alone pass the chord through the wall; the
    chord checks (2.5 m cells, pieces of 2 m) block it, and a chord parallel to the wall, 9 m
    from it (the 5 m clearance plus the cells' 1.77 m margin and half a piece, 1 m), is
    free."""
    across = np.array([[[15.6, 0.0]]]) + ORIGIN
    start = np.array([[-15.6, 0.0]]) + ORIGIN
    parallel_start = np.array([[-9.5, -15.6]]) + ORIGIN
    parallel = np.array([[[-9.5, 15.6]]]) + ORIGIN
    coarse = _wall_pursuit(PursuitConfig(check_spacing_m=0.0))
    assert not coarse._blocked(start, across, 100.0).any()
    fine = _wall_pursuit(PursuitConfig(airspace_cell_m=2.5, check_spacing_m=2.0))
    assert fine._blocked(start, across, 100.0).all()
    assert not fine._blocked(parallel_start, parallel, 100.0).any()


@pytest.mark.parametrize("spacing", [0.0, 2.0])
def test_pursuit_never_plans_through_a_thin_wall(spacing):
    """The UAV flies north at 25 m/s, 60 m west of a 1 m wall, 300 m tall and 800 m long,
    clearance 5 m; the target was last seen 150 m east of the wall. With chord checks (2.5 m
    cells, pieces of 2 m) the planned path, read every 0.05 s, never comes within the 5 m
    clearance of the wall (closed form); with score-step checks only it flies through the
    wall between two samples."""
    p = _wall_pursuit(PursuitConfig(airspace_cell_m=2.5, check_spacing_m=spacing))
    target = ORIGIN + [150.0, 0.0]
    estimate = TargetEstimate.start(target)
    orbit = centred_orbit(p.world, target, p.plan_config)
    west = np.array([[ORIGIN[0] - 60.0, ORIGIN[1], 100.0]])
    state = FlightState(west, np.full(1, np.pi / 2), np.full(1, 25.0), np.zeros(1))
    path = p.replan(Situation(0.0, estimate, state, orbit))
    t = np.arange(0.0, path.times_s[-1], 0.05)
    local = path.position(t)[:, 0] - np.array([*ORIGIN, 0.0])
    low = _box_clearance(local, WALL).min()
    assert low >= 5.0 if spacing > 0 else low == 0.0
