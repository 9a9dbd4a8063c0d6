"""Free-form references: path following, flight paths through the loop and its outputs."""

from __future__ import annotations

import json
from dataclasses import replace
from unittest import mock

import geopandas as gpd
import numpy as np
import pytest
import shapely
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, assert_flyable, box_polygons

from geotrack.closedloop import SimConfig, TargetTrack, simulate, write_outputs
from geotrack.closedloop.flight import FixedWing, FlightState, follow, planned_velocity
from geotrack.closedloop.lattice import LatticeConfig, best_path, primitives
from geotrack.closedloop.observation import TargetEstimate
from geotrack.closedloop.references import FlightPath
from geotrack.closedloop.strategies import REGISTRY
from geotrack.closedloop.strategies.base import Situation
from geotrack.closedloop.strategies.oracle_path import OraclePath, OraclePathConfig
from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.closedloop.strategies.pursuit import Pursuit, PursuitConfig, _missed
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.los.sensing import seen_probability
from geotrack.sensor import Sensor
from geotrack.world import World

ORIGIN = np.array(DEFAULT_ORIGIN)
AIRCRAFT = FixedWing(airspeed_mps=25.0, min_turn_radius_m=100.0, climb_rate_mps=4.0)


def _world(boxes: np.ndarray) -> World:
    gdf = gpd.GeoDataFrame(
        {"height_m": boxes[:, 4]}, geometry=box_polygons(boxes[:, :4]), crs=DEFAULT_CRS
    )
    return World.from_geodataframe(gdf)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _hand_path(dt: float = 0.25) -> tuple[FlightPath, np.ndarray]:
    """East at 25 m/s for 20 s, a left quarter turn of radius 120 m at 25 m/s, north at 28 m/s
    for 20 s, climbing 2 m/s in the last part: closed-form positions, every ``dt`` s."""
    t = np.arange(0.0, 20.0 + np.pi / 2 * 120.0 / 25.0 + 20.0 + 1e-9, dt)
    t_turn = np.pi / 2 * 120.0 / 25.0
    xyz = np.empty((len(t), 3))
    for k, s in enumerate(t):
        if s <= 20.0:
            xyz[k] = (25.0 * s, 0.0, 100.0)
        elif s <= 20.0 + t_turn:
            a = 25.0 * (s - 20.0) / 120.0  # angle turned (rad)
            xyz[k] = (500.0 + 120.0 * np.sin(a), 120.0 * (1 - np.cos(a)), 100.0)
        else:
            u = s - 20.0 - t_turn
            xyz[k] = (620.0, 120.0 + 28.0 * u, 100.0 + 2.0 * u)
    return FlightPath(t, xyz[:, None, :]), t


def test_path_following_flies_a_flyable_path_within_a_metre():
    """A path within the limits (turn radius 120 m >= 100 m, 25-28 m/s, climb 2 m/s), flown
    from its start: every logged position within 1 m of the planned one (0.25 m with the
    loop's 5 sub-steps), the limits recomputed from the logged positions alone."""
    path, t = _hand_path()
    start = FlightState(np.array([[0.0, 0.0, 100.0]]), np.zeros(1), np.full(1, 25.0), np.zeros(1))
    dt = 0.25
    _, log = follow(start, path, t[-1], AIRCRAFT, dt_s=dt, substeps=1)
    err = np.linalg.norm(log.xyz[:, 0] - path.position(log.times_s)[:, 0], axis=1)
    assert err.max() < 1.0
    _, fine = follow(start, path, t[-1], AIRCRAFT, dt_s=dt)
    assert np.linalg.norm(fine.xyz[:, 0] - path.position(fine.times_s)[:, 0], axis=1).max() < 0.25
    d = np.diff(log.xyz[:, 0], axis=0)
    horiz = np.hypot(d[:, 0], d[:, 1])
    assert (horiz / dt).max() <= AIRCRAFT.v_max + 1e-9
    heading = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs(_wrap(np.diff(heading)))
    radius = 0.5 * (horiz[1:] + horiz[:-1]) / np.maximum(turn, 1e-12)
    assert radius.min() >= AIRCRAFT.min_turn_radius_m * (1 - 1e-3)
    assert np.all((log.airspeed_mps >= AIRCRAFT.v_min) & (log.airspeed_mps <= AIRCRAFT.v_max))


def test_path_following_converges_from_an_offset_within_the_limits():
    path, t = _hand_path()
    # 60 m north of the start, heading south-east: it must turn and catch up
    start = FlightState(
        np.array([[0.0, 60.0, 90.0]]), np.array([-0.8]), np.full(1, 25.0), np.zeros(1)
    )
    dt = 0.25
    _, log = follow(start, path, t[-1], AIRCRAFT, dt_s=dt, substeps=1, wind_xy=(2.0, 1.0))
    err = np.linalg.norm(log.xyz[:, 0] - path.position(log.times_s)[:, 0], axis=1)
    assert err[0] > 50.0 and err[-40:].max() < 1.0
    air = np.diff(log.xyz[:, 0], axis=0) - np.array([2.0, 1.0, 0.0]) * dt
    horiz = np.hypot(air[:, 0], air[:, 1])
    assert (horiz / dt).max() <= AIRCRAFT.v_max + 1e-9
    assert (np.abs(air[:, 2]) / dt).max() <= AIRCRAFT.climb_rate_mps + 1e-9
    heading = np.arctan2(air[:, 1], air[:, 0])
    radius = 0.5 * (horiz[1:] + horiz[:-1]) / np.maximum(np.abs(_wrap(np.diff(heading))), 1e-12)
    assert radius.min() >= AIRCRAFT.min_turn_radius_m * (1 - 1e-3)


def test_planned_velocity_is_the_slope_smoothed_over_one_sample():
    path = FlightPath([0.0, 2.0, 4.0], np.array([[[0, 0, 0]], [[10, 0, 0]], [[10, 20, 4]]], float))
    # tau = 1 s: at 1 s the first chord's slope; at 2 s half of each; one-sided at the ends
    got = planned_velocity(path, np.array([0.0, 1.0, 2.0, 3.0, 4.0, 9.0]))[:, 0]
    want = [[5, 0, 0], [5, 0, 0], [2.5, 5, 1], [0, 10, 2], [0, 10, 2], [0, 0, 0]]
    np.testing.assert_allclose(got, want)


def test_following_a_path_for_another_fleet_is_an_input_error():
    path = FlightPath([0.0, 2.0], np.zeros((2, 1, 3)))
    state = FlightState(np.zeros((2, 3)), np.zeros(2), np.full(2, 25.0), np.zeros(2))
    with pytest.raises(InputError, match="for 1 UAV"):
        follow(state, path, 1.0, AIRCRAFT)


# ---------------------------------------------------------------------- the lattice programme
def test_primitives_are_the_vehicles_own_arcs_snapped_to_cells():
    ac = FixedWing(airspeed_mps=25.0, min_turn_radius_m=100.0)
    prims = primitives(ac, LatticeConfig(cell_m=10.0, n_headings=32, step_s=2.0), 4)
    assert prims.divisions == 5
    dpsi = 2 * np.pi / 32
    frac = (np.arange(1, 5) / 4)[:, None]
    for h in range(32):
        for a in range(prims.count[h]):
            k = prims.dh[h, a]
            cells = np.column_stack([prims.oi[h, a], prims.oj[h, a]])
            subs = np.column_stack([prims.fi[h, a], prims.fj[h, a]])
            end = np.array([prims.di[h, a], prims.dj[h, a]])
            speed = np.hypot(*end) * 10.0 / 2.0
            assert 20.0 - 1e-9 <= speed <= 30.0 + 1e-9
            # the turn is within v / r_min for the fastest airspeed that could fly it
            assert abs(k) * dpsi <= 30.0 * 2.0 / 100.0 + 1e-9
            # the arc ends in the cell nearest its end (hand formula of a circle); what is
            # flown is the arc corrected linearly onto that cell's centre
            arc = prims.arc[h, a]
            np.testing.assert_array_equal(end, np.rint(arc[-1] / 10.0))
            assert np.allclose(np.hypot(*arc[-1]), speed * 2.0, atol=10.0)
            flown = arc + frac * (10.0 * end - arc[-1])
            np.testing.assert_allclose(prims.flown[h, a], flown, atol=1e-9)
            # every flown sub-sample lies in its sub-cell (2 m) and in its cell (10 m), the
            # sub-cell inside the cell (the cell's centre is the sub-cell 5 i + 2)
            assert (np.abs(flown - 2.0 * subs) <= 1.0 + 1e-9).all()
            assert (np.abs(flown - 10.0 * cells) <= 5.0 + 1e-9).all()
            assert ((5 * cells - 2 <= subs) & (subs <= 5 * cells + 2)).all()
            np.testing.assert_array_equal(cells[-1], end)
    # heading 0, straight at 25 m/s: 12.5 m per 0.5 s, so sub-cells 6 (12.5 / 2 = 6.25), 12
    # (12.5 rounds to even: 23 .. 25 m, in cell 2: 25 m is on the boundary of cells 2 and 3),
    # 19 (18.75) and 25, in cells 1, 2, 4, 5
    h0 = [a for a in range(prims.count[0]) if prims.dh[0, a] == 0 and prims.di[0, a] == 5]
    assert prims.oi[0, h0[0]].tolist() == [1, 2, 4, 5] and prims.oj[0, h0[0]].tolist() == [0] * 4
    assert prims.fi[0, h0[0]].tolist() == [6, 12, 19, 25]


def _brute_force(reward, weight, wi, wj, free, prims, start, n_steps):
    """The best value over every sequence of primitives, by enumeration (plain Python)."""
    s, d = prims.oi.shape[2], prims.divisions
    w = reward.shape[1]
    best = -np.inf

    def walk(n, i, j, h, value):
        nonlocal best
        if n == n_steps:
            best = max(best, value)
            return
        for a in range(prims.count[h]):
            total, ok = value, True
            for f in range(s):
                ci, cj = i + prims.oi[h, a, f], j + prims.oj[h, a, f]
                # the sub-cell of the free check (d per cell side, the centre's is d i + d // 2)
                gi, gj = d * i + d // 2 + prims.fi[h, a, f], d * j + d // 2 + prims.fj[h, a, f]
                if not (0 <= gi < free.shape[0] and 0 <= gj < free.shape[1]):
                    ok = False
                    break
                if not free[gi, gj]:  # blocked: costs more than all the rewards, earns none
                    total -= len(reward) + 1
                    continue
                k = n * s + f + 1
                if 0 <= ci - wi[k] < w and 0 <= cj - wj[k] < w:
                    total += float(weight[k]) * float(reward[k, ci - wi[k], cj - wj[k]])
            ti, tj = i + prims.di[h, a], j + prims.dj[h, a]
            k = (n + 1) * s
            if ok and 0 <= ti - wi[k] < w and 0 <= tj - wj[k] < w:
                walk(n + 1, ti, tj, (h + prims.dh[h, a]) % prims.di.shape[0], total)

    walk(0, *start, 0.0)
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_programme_equals_brute_force_on_a_tiny_lattice(seed):
    rng = np.random.default_rng(seed)
    ac = FixedWing(airspeed_mps=25.0, min_turn_radius_m=100.0)
    prims = primitives(ac, LatticeConfig(cell_m=20.0, n_headings=8, step_s=4.0), 2)
    assert prims.count.min() >= 4  # straight and turning, at two speeds
    n_steps, s, w = 4, 2, 31
    k_n = n_steps * s + 1
    reward = rng.random((k_n, w, w)).astype(np.float32)
    weight = rng.uniform(0.2, 1.0, k_n).astype(np.float32)
    wi = 30 + np.cumsum(rng.integers(-1, 2, k_n))
    wj = 30 + np.cumsum(rng.integers(-1, 2, k_n))
    # d x d sub-cells of the free check per cell, mostly blocked with seed 2 (penalties);
    # cells with every sub-cell free, none, and some (each looked up)
    d = prims.divisions
    free = rng.random((d * 90, d * 90)) < (0.95 if seed < 2 else 0.6)
    whole = rng.choice(3, size=(90, 90), p=[0.2, 0.4, 0.4] if seed < 2 else [0.4, 0.2, 0.4])
    whole = np.repeat(np.repeat(whole, d, axis=0), d, axis=1)
    free = np.where(whole == 0, False, np.where(whole == 1, True, free))
    start = (int(wi[0]) + 15, int(wj[0]) + 15, int(rng.integers(8)))
    got = best_path(reward, weight, wi, wj, free, prims, start)
    want = _brute_force(reward, weight, wi, wj, free, prims, start, n_steps)
    assert got.value == pytest.approx(want, rel=1e-5)
    # the path it returns collects what it says, by the same plain-Python sum
    cells, subs = got.sub_cells(prims), got.sub_free_cells(prims)
    k = np.arange(1, k_n)
    li, lj = cells[:, 0] - wi[k], cells[:, 1] - wj[k]
    blocked = ~free[subs[:, 0], subs[:, 1]]
    inside = (li >= 0) & (li < w) & (lj >= 0) & (lj < w) & ~blocked
    again = (weight[k] * np.where(inside, reward[k, li.clip(0, w - 1), lj.clip(0, w - 1)], 0)).sum()
    blocked = blocked.sum()
    assert again - blocked * (k_n + 1) == pytest.approx(got.value, rel=1e-5)
    assert seed == 2 or blocked == 0
    assert tuple(got.cells[0]) == start[:2] and got.headings[0] == start[2]


def _corridor(with_tower: bool) -> World:
    """A straight east-west street 40 m wide between 60 m walls, 3 km long; optionally a
    200 m tower (taller than the 120 m orbit) in the north wall at x = 200 .. 260 m."""
    north = [[-1500, 20, 1500, 220, 60.0]]
    if with_tower:
        north = [[-1500, 20, 200, 220, 60.0], [260, 20, 1500, 220, 60.0], [200, 20, 260, 220, 200]]
    return _world(np.array([*north, [-1500, -220, 1500, -20, 60.0]], float))


@pytest.mark.parametrize("with_tower", [False, True])
def test_oracle_path_in_a_corridor_city_sees_the_target_all_the_time(with_tower):
    """By hand: lines of sight over a 60 m wall 20 m from the street's centre reach a target
    1.5 m up on it from a UAV at 120 m within 118.5 * 20 / 58.5 = 40.5 m of the centre line
    (and from anywhere along the street), so a UAV flying along the street at the target's
    25 m/s sees it all the time: the best path sees it 100 % of the time, and the programme
    must find such a path. Next to the tower a UAV must stay 30 m (+ half a cell's diagonal)
    from it, so south of y = -17 m: inside the visible strip, but not above the target."""
    world = _corridor(with_tower)
    track = TargetTrack.at_speed(ORIGIN + np.array([[-600.0, 0.0], [1200.0, 0.0]]), 25.0)
    cfg = PlanConfig(n_uavs=1, unknown="open", clearance_m=30.0, sensor=Sensor(max_range_m=300.0))
    sim = SimConfig(duration_s=60.0, start_xy=tuple(ORIGIN + [-600.0, 0.0]))
    oracle = OraclePath(world, cfg, sim, track)
    start = FlightState(np.array([[*(ORIGIN + [-600.0, 0.0]), 120.0]]), np.zeros(1),
                        np.full(1, 25.0), np.zeros(1))  # fmt: skip
    path = oracle.plan(start)
    assert oracle.expected_fraction == 1.0
    runs = simulate(world, track, cfg, sim, ("centred", "oracle-path")).runs
    flown = runs["oracle-path"]
    assert flown.seen.all()
    assert runs["centred"].seen_any.mean() < 0.7
    clearance = world.clearance(flown.uav_xyz.reshape(-1, 3))
    assert clearance.min() >= 30.0
    y = flown.uav_xyz[:, 0, 1] - ORIGIN[1]
    assert np.abs(y).max() <= 40.5
    if with_tower:
        x = flown.uav_xyz[:, 0, 0] - ORIGIN[0]
        beside = (x > 200.0) & (x < 260.0)
        assert beside.any() and (y[beside] < -17.0).all()
    # the flown track follows the planned one
    err = np.linalg.norm(flown.uav_xyz - path.position(flown.times_s), axis=2)
    assert err.max() < 8.0


def _wall_tables(no_fly: tuple = ()):
    """oracle-path's tables beside a 200 m wall whose south face is at y = 40 m (clearance
    30 m, 120 m orbit, the target along y = 0), and the cell column of x = -100 m and the
    cell row of y = 0 (from the origin) in their grid."""
    wall = _world(np.array([[-1500, 40, 1500, 240, 200.0]]))
    track = TargetTrack.at_speed(ORIGIN + np.array([[-300.0, 0.0], [300.0, 0.0]]), 25.0)
    cfg = PlanConfig(n_uavs=1, unknown="open", clearance_m=30.0, no_fly=no_fly or None,
                     sensor=Sensor(max_range_m=150.0))  # fmt: skip
    sim = SimConfig(duration_s=10.0, start_xy=tuple(ORIGIN + [-300.0, -40.0]))
    oracle = OraclePath(wall, cfg, sim, track)
    start = FlightState(np.array([[*(ORIGIN + [-300.0, -40.0]), 120.0]]), np.zeros(1),
                        np.full(1, 25.0), np.zeros(1))  # fmt: skip
    oracle.plan(start)
    tables = oracle._tables
    assert tables is not None and tables.altitude == 120.0
    i0 = round((ORIGIN[0] - 100.0 - tables.origin[0]) / 10.0)  # cells of x = -100 .. +100 m
    j0 = round((ORIGIN[1] - tables.origin[1]) / 10.0)  # the cell row whose centre is y = 0
    return tables, i0, j0


def test_every_flown_sub_sample_the_programme_may_take_clears_a_wall():
    """By hand: a 200 m wall (taller than the 120 m orbit) whose south face is at y = 40 m, so
    a UAV at 120 m clears it by 40 - y (m) south of it: the free 2 m sub-cells are those
    whose centre clears it by 30 m plus half their diagonal. From every cell of a strip along the
    wall and with every primitive the programme may take there (every sub-sample in a free
    sub-cell of the reference's own table), every point flown every dt clears the wall by
    the 30 m clearance. The cell-centre rule (the cells nearest the arc's sub-samples free
    when their centres clear) does not: a turn of two heading bins at 30 m/s from heading
    168.75 degrees (nearly west) along the row of centres at y = 10 m (clearing the wall by
    exactly 30 m) bows 2.94 m north of it (the arc's sagitta over 60 m at radius 153 m),
    so within 27.06 m of the wall."""
    tables, i0, j0 = _wall_tables()
    prims, d, free = tables.prims, tables.prims.divisions, tables.free
    assert d == 5
    cells = np.array([(i, j) for i in range(i0, i0 + 21) for j in range(j0 - 4, j0 + 2)])
    centre_y = 10.0 * (cells[:, 1] - j0)
    # the free sub-cells (2 m) are those whose centre clears the wall by 30 m + sqrt 2 m
    q = np.arange(d) - d // 2
    sub_y = (centre_y[:, None] + 2.0 * q[None, :]).ravel()
    gj = (d * cells[:, 1, None] + d // 2 + q[None, :]).ravel()
    gi = np.repeat(d * cells[:, 0] + d // 2, d)
    np.testing.assert_array_equal(free[gi, gj], 40.0 - sub_y >= 30.0 + np.sqrt(2.0))
    taken, closest, centre_rule_closest = 0, np.inf, np.inf
    for h in range(prims.di.shape[0]):
        for a in range(prims.count[h]):
            subs = d * cells[:, None] + d // 2 + np.stack([prims.fi[h, a], prims.fj[h, a]], -1)
            ok = free[subs[..., 0], subs[..., 1]].all(axis=1)
            flown_y = centre_y[:, None] + prims.flown[h, a, :, 1]  # (cells, S)
            clear = 40.0 - flown_y.max(axis=1)
            taken += ok.sum()
            closest = min(closest, clear[ok].min(initial=np.inf))
            # the rows the cell-centre rule checked: the cells nearest the exact arc
            rows = cells[:, 1, None] + np.rint(prims.arc[h, a, :, 1] / 10.0) - j0
            by_centres = (40.0 - 10.0 * rows >= 30.0).all(axis=1)
            centre_rule_closest = min(centre_rule_closest, clear[by_centres].min(initial=np.inf))
    assert taken > 1000 and 30.0 <= closest < 35.0
    radius = 30.0 * 2.0 / (2 * 2 * np.pi / 32)  # v step / (2 bins)
    sagitta = radius * (1 - np.cos(2 * np.pi / 32))  # half the turn: one bin
    assert centre_rule_closest == pytest.approx(30.0 - sagitta, abs=1e-6)


def test_the_free_sub_cells_leave_out_a_no_fly_zone_crossing_clear_cells():
    """By hand: the wall of the test above and a no-fly zone (x -51 .. -19 m, y -43 .. -27 m
    from the origin) whose edges cross cells whose centres clear everything by far (the
    shortcut that settles a whole cell from its centre): a 2 m sub-cell is free exactly
    when its centre clears the wall by 30 m + sqrt 2 m and lies outside the zone."""
    zone = shapely.box(*(ORIGIN + [-51.0, -43.0]), *(ORIGIN + [-19.0, -27.0]))
    tables, i0, j0 = _wall_tables((zone,))
    d, free = tables.prims.divisions, tables.free
    gi, gj = np.meshgrid(np.arange(d * i0, d * (i0 + 21)), np.arange(d * (j0 - 6), d * (j0 + 2)),
                         indexing="ij")  # fmt: skip
    x = 2.0 * (gi - d // 2) + tables.origin[0] - ORIGIN[0]  # sub-cell centres (m from ORIGIN)
    y = 2.0 * (gj - d // 2) + tables.origin[1] - ORIGIN[1]
    inside = (x >= -51.0) & (x <= -19.0) & (y >= -43.0) & (y <= -27.0)
    assert inside.sum() == 16 * 8  # x -50 .. -20, y -42 .. -28 (2 m apart)
    np.testing.assert_array_equal(free[gi, gj], (40.0 - y >= 30.0 + np.sqrt(2.0)) & ~inside)


def _corridor_mission(duration_s: float = 60.0):
    world = _corridor(False)
    track = TargetTrack.at_speed(ORIGIN + np.array([[-600.0, 0.0], [1200.0, 0.0]]), 25.0)
    cfg = PlanConfig(n_uavs=1, unknown="open", clearance_m=30.0, sensor=Sensor(max_range_m=300.0))
    sim = SimConfig(duration_s=duration_s, start_xy=tuple(ORIGIN + [-600.0, 0.0]))
    start = FlightState(np.array([[*(ORIGIN + [-600.0, 0.0]), 120.0]]), np.zeros(1),
                        np.full(1, 25.0), np.zeros(1))  # fmt: skip
    return world, track, cfg, sim, start


def test_a_receding_plan_is_the_whole_mission_plan_of_a_mission_ending_with_its_window():
    """Planned at t = 10 s over 20 s, from the tables built at t = 0 for 60 s, the paths are
    those a fresh reference computes for a 30 s mission from the same state at 10 s (its own
    tables, windows and origin: the slicing of the shared tables is checked against them)."""
    world, track, cfg, sim, start = _corridor_mission()
    receding = OraclePath(world, cfg, sim, track, OraclePathConfig(receding_s=20.0))
    receding.plan(start, 0.0, 20.0)
    at10 = FlightState(np.array([[*(ORIGIN + [-350.0, 10.0]), 120.0]]), np.full(1, 0.2),
                       np.full(1, 25.0), np.zeros(1))  # fmt: skip
    got = receding.plan(at10, 10.0, 20.0)
    fresh = OraclePath(world, cfg, replace(sim, duration_s=30.0), track).plan(at10, 10.0)
    np.testing.assert_array_equal(got.times_s, fresh.times_s)
    np.testing.assert_allclose(got.xyz, fresh.xyz, atol=1e-9)
    assert got.times_s[0] == 10.0 and got.times_s[-1] == 30.0


def test_a_committed_receding_plan_keeps_the_previous_paths_to_their_next_node():
    """With ``receding_commit`` the plan at t = 5 s keeps the paths planned at 0 s up to their
    next lattice node (2 s steps: 6 s), the same positions, and plans on from that node: its
    position at 6 s is the node's cell centre, whatever the fleet's state at 5 s."""
    world, track, cfg, sim, start = _corridor_mission()
    oc = OraclePathConfig(receding_s=20.0, receding_commit=True)
    oracle = OraclePath(world, cfg, sim, track, oc)
    first = oracle.plan(start, 0.0, 20.0)
    elsewhere = FlightState(np.array([[*(ORIGIN + [-470.0, 30.0]), 120.0]]), np.full(1, 1.0),
                            np.full(1, 25.0), np.zeros(1))  # fmt: skip
    got = oracle.plan(elsewhere, 5.0, 20.0)
    assert got.times_s[0] == 5.0 and got.times_s[-1] == pytest.approx(26.0)
    before = got.times_s <= 6.0
    np.testing.assert_allclose(got.xyz[before], first.position(got.times_s[before]), atol=1e-9)
    np.testing.assert_allclose(got.position(6.0), first.position(6.0), atol=1e-9)
    # a node: the centre of a 10 m cell (the grid's cells lie on multiples of 10 m)
    np.testing.assert_allclose(np.remainder(got.position(6.0)[0, :2] + 5.0, 10.0), 5.0)
    # from the fleet's state instead, the plan starts at the cell of that state at 5 s
    fresh = OraclePath(world, cfg, sim, track, OraclePathConfig(receding_s=20.0))
    fresh.plan(start, 0.0, 20.0)
    np.testing.assert_allclose(fresh.plan(elsewhere, 5.0, 20.0).xyz[0, 0, :2], ORIGIN + [-470, 30])


def _flown_receding(commit: bool, **sim_fields: object):
    """The corridor mission flown by oracle-path re-planned over 10 s, and the reference in
    force at each logged time (T, 1, 3)."""
    world, track, cfg, sim, _ = _corridor_mission()
    sim = replace(sim, **sim_fields)
    pc = OraclePathConfig(receding_s=10.0, receding_commit=commit)
    factory = {"oracle-path": lambda w, c, s, t: OraclePath(w, c, s, t, pc)}
    with mock.patch.dict(REGISTRY, factory):
        run = simulate(world, track, cfg, sim, ("oracle-path",)).runs["oracle-path"]
    at = np.searchsorted(run.replan_times_s, run.times_s, side="right") - 1
    planned = np.stack(
        [run.references[j].position(t) for j, t in zip(at, run.times_s, strict=True)]
    )
    return world, track, cfg, sim, run, planned


def test_committed_receding_paths_see_the_corridor_target_all_the_time():
    """Committed to the previous paths' next node, the references in force run through
    cell centres inside the visible strip (above), so they see the target at every logged
    time (exact rays); the flown track stays within 8 m of them (oracle-path's follow bound)
    and, with one exact arc per step, keeps the aircraft's limits."""
    world, track, cfg, sim, run, planned = _flown_receding(True)
    tx = track.position(run.times_s)
    tgt = np.column_stack([tx, world.ground_z(tx[:, 0], tx[:, 1]) + cfg.target_height_m])
    assert (seen_probability(world, planned, tgt[:, None], cfg.sensor, cfg.unknown) == 1).all()
    assert np.linalg.norm(run.uav_xyz - planned, axis=2).max() < 8.0
    exact = _flown_receding(True, substeps=1)[4]
    assert_flyable(exact.uav_xyz, sim.aircraft, sim.dt_s)


def test_receding_oracle_path_flown_by_the_loop_sees_the_corridor_target_all_the_time():
    """The corridor above (every point of the street within 40.5 m of its centre line sees
    the target): re-planned every t_opt over 10 s of the true future, the paths still see
    it all the time, and each replan's path lasts 10 s from the replan (or reaches past the
    mission's end). Flown again with one
    exact arc per logged step, the tracks keep the aircraft's limits."""
    world, track, cfg, sim, _ = _corridor_mission()
    pc = OraclePathConfig(receding_s=10.0)
    factory = {"oracle-path": lambda w, c, s, t: OraclePath(w, c, s, t, pc)}
    with mock.patch.dict(REGISTRY, factory):
        run = simulate(world, track, cfg, sim, ("oracle-path",)).runs["oracle-path"]
        one_arc = replace(sim, substeps=1)
        exact = simulate(world, track, cfg, one_arc, ("oracle-path",)).runs["oracle-path"]
    assert run.seen.all()
    assert np.abs(run.uav_xyz[:, 0, 1] - ORIGIN[1]).max() <= 40.5
    assert len(run.references) == round(sim.duration_s / cfg.t_opt_s)
    for t0, ref in zip(run.replan_times_s, run.references, strict=True):
        end = ref.times_s[-1]
        assert ref.times_s[0] == t0
        assert end == pytest.approx(t0 + 10.0) or sim.duration_s <= end < t0 + 10.0
    assert_flyable(exact.uav_xyz, sim.aircraft, sim.dt_s)


def test_a_lattice_over_the_memory_budget_is_refused_with_what_fits(monkeypatch):
    world = _corridor(False)
    track = TargetTrack.at_speed(ORIGIN + np.array([[-600.0, 0.0], [1200.0, 0.0]]), 25.0)
    cfg = PlanConfig(n_uavs=1, unknown="open", sensor=Sensor())  # no range: the sizes below
    oracle = OraclePath(world, cfg, SimConfig(duration_s=600.0), track)
    start = FlightState(np.array([[*(ORIGIN + [-600.0, 0.0]), 120.0]]), np.zeros(1),
                        np.full(1, 25.0), np.zeros(1))  # fmt: skip
    # 121 x 121 cells x 32 headings x 300 steps: 2 bytes per state and step, about 281 MiB
    monkeypatch.setenv("GEOTRACK_MEMORY_BUDGET", "100M")
    with pytest.raises(InputError, match=r"121 x 121 cells .* 300 steps .* at most about 89 steps"):
        oracle.plan(start)


def test_two_uavs_count_the_second_reward_table_in_the_memory_check(monkeypatch):
    """With two UAVs the programme keeps one more reward table (the second UAV's, with the
    cells near the first one's path priced as blocked): 4 bytes a cell and sub-sample more
    per step, so fewer steps fit than for one UAV (89 above)."""
    world = _corridor(False)
    track = TargetTrack.at_speed(ORIGIN + np.array([[-600.0, 0.0], [1200.0, 0.0]]), 25.0)
    cfg = PlanConfig(n_uavs=2, unknown="open", sensor=Sensor())
    sim = SimConfig(duration_s=600.0)
    oracle = OraclePath(world, cfg, sim, track)
    start = FlightState(np.array([[*(ORIGIN + [-600.0, 0.0]), 120.0],
                                  [*(ORIGIN + [-600.0, 60.0]), 120.0]]), np.zeros(2),
                        np.full(2, 25.0), np.zeros(2))  # fmt: skip
    cells, headings = 121 * 121, 32
    sub = round(oracle.config.lattice.step_s / sim.dt_s)
    per_step = cells * headings * 2 + 2 * sub * cells * 4  # back pointers, two reward tables
    fits = 100 * 2**20 // per_step
    monkeypatch.setenv("GEOTRACK_MEMORY_BUDGET", "100M")
    with pytest.raises(InputError, match=rf"121 x 121 cells .* at most about {fits} steps"):
        oracle.plan(start)
    assert fits < 89


# ---------------------------------------------------------------------- pursuit and the outputs
def _blocks() -> World:
    boxes = np.array(
        [[x, y, x + 60.0, y + 60.0, 30.0 + (i % 4) * 12] for i, (x, y) in
         enumerate((x, y) for x in range(-400, 400, 80) for y in range(-400, 400, 80))]
    )  # fmt: skip
    return _world(boxes)


@pytest.fixture(scope="module")
def pursuit_mission():
    """A 60 s mission over a grid of blocks: pursuit and centred, in a light wind."""
    world = _blocks()
    track = TargetTrack.at_speed(
        ORIGIN + np.array([[-370.0, -10.0], [10.0, -10.0], [10.0, 300.0]]), 12.0
    )
    cfg = PlanConfig(n_uavs=2, target_speed_mps=12.0, sensor=Sensor(max_range_m=300.0))
    sim = SimConfig(duration_s=60.0, dt_s=0.25, substeps=1, wind_xy=(2.0, -1.0))
    return world, simulate(world, track, cfg, sim, ("centred", "pursuit"))


def test_pursuit_never_violates_the_kinematic_limits(pursuit_mission):
    """One exact arc per logged step (substeps=1): speed, climb and turn radius recomputed
    from the logged positions alone, in the air mass (the wind taken out)."""
    _, sim = pursuit_mission
    run = sim.runs["pursuit"]
    radius = assert_flyable(run.uav_xyz, sim.sim_config.aircraft, 0.25, (2.0, -1.0))
    assert radius <= 1.5 * sim.sim_config.aircraft.min_turn_radius_m  # it does turn hard


def test_pursuit_flies_its_planned_paths(pursuit_mission):
    """Each replan's FlightPath starts where the UAVs are; the flown track stays within 8 m of
    the path of the replan in force (the path follower, flyable primitives; a path planned at
    v_max, or an orbit candidate's rollout that changes airspeed for phase keeping, leaves the
    follower no speed to catch up with: the bound of oracle-path's paths in the corridor)."""
    _, sim = pursuit_mission
    run = sim.runs["pursuit"]
    assert all(isinstance(r, FlightPath) for r in run.references)
    period = sim.plan_config.t_opt_s
    for k, (t0, ref) in enumerate(zip(run.replan_times_s, run.references, strict=True)):
        at = (run.times_s >= t0) & (run.times_s <= t0 + period)
        assert ref.times_s[0] == t0
        np.testing.assert_allclose(ref.xyz[0, :, :2], run.uav_xyz[run.times_s == t0][0, :, :2])
        planned = ref.position(run.times_s[at])[..., :2]
        err = np.linalg.norm(run.uav_xyz[at, :, :2] - planned, axis=2)
        assert err.max() < 8.0, (k, err.max())


def test_references_round_trip_through_the_outputs(pursuit_mission, tmp_path):
    """tracks.geojson holds every replan's reference: read back with json and the World's
    own lon/lat conversion, they are the logged Orbits and FlightPaths."""
    world, sim = pursuit_mission
    files = write_outputs(sim, world, tmp_path / "out")
    doc = json.loads(files["tracks"].read_text())
    planned = [f for f in doc["features"] if f["properties"]["vehicle"].startswith("planned")]
    for name, run in sim.runs.items():
        mine = [f for f in planned if f["properties"]["strategy"] == name]
        for t0, ref in zip(run.replan_times_s, run.references, strict=True):
            feats = [f for f in mine if f["properties"]["replan_t_s"] == round(float(t0), 3)]
            if isinstance(ref, FlightPath):
                assert sorted(f["properties"]["vehicle"] for f in feats) == [
                    "planned-uav0", "planned-uav1"]  # fmt: skip
                for f in feats:
                    i = int(f["properties"]["vehicle"][len("planned-uav") :])
                    xyz = np.asarray(f["geometry"]["coordinates"])
                    x, y = world.to_local(xyz[:, 0], xyz[:, 1])
                    np.testing.assert_allclose(np.column_stack([x, y]), ref.xyz[:, i, :2],
                                               atol=1e-3)  # fmt: skip
                    np.testing.assert_allclose(xyz[:, 2], ref.xyz[:, i, 2], atol=0.01)
                    np.testing.assert_allclose(f["properties"]["times_s"], ref.times_s, atol=1e-3)
            else:
                (f,) = feats
                assert f["properties"]["kind"] == "orbit"
                assert f["properties"]["radius_m"] == ref.radius_m
                lon, lat = f["properties"]["centre_lonlat"]
                np.testing.assert_allclose(world.to_local(lon, lat), ref.centre_xy, atol=1e-3)
    geo = gpd.read_file(files["tracks"])  # GDAL reads it: one layer of 3-D lines
    assert set(geo.geom_type) == {"LineString"}


def test_pursuit_rules_out_the_particles_its_fleet_would_have_seen():
    """Negative information, by hand: in the 40 m corridor the target was last seen at x = 0
    heading north (into the wall: the particles turn away east or west); for 10 s the UAV was
    over the centre line at x = +300 m, 120 m up, with a 300 m sensor: it sees the street within
    sqrt(300^2 - 118.5^2) = 275.6 m, so east of x = +24.4 m, and nothing west of it. Particles
    that never went east of x = +20 m keep the largest weight (1); those that went east of
    +60 m (within 240 m of the UAV, on the street) are ruled out (below 0.2); all stay in the
    street."""
    world = _corridor(False)
    cfg = PlanConfig(
        n_uavs=1, unknown="open", target_speed_mps=12.0, sensor=Sensor(max_range_m=300.0)
    )
    pursuit = Pursuit(world, cfg, SimConfig(), PursuitConfig(n_particles=64, miss_trust=0.9))
    t = pursuit.dt_s * np.arange(1, 9)
    uav = ORIGIN + [300.0, 0.0]
    pursuit.flown = [(t, np.tile(uav, (len(t), 1, 1)))]
    estimate = TargetEstimate(np.array([-1.0, 0.0]), np.array([ORIGIN - [0.0, 12.0], ORIGIN]))
    state = FlightState(np.array([[*uav, 120.0]]), np.zeros(1), np.full(1, 25.0), np.zeros(1))
    now = Situation(float(t[-1]), estimate, state, centred_orbit(world, ORIGIN, cfg), None)
    past_t, past_xy = pursuit._flown_since(estimate.last_t_s)
    np.testing.assert_allclose(past_t, t)
    future = now.t_s + pursuit.dt_s * np.arange(1, pursuit.n_steps + 1)
    xyz, w0 = pursuit.predictor.predicted(now, np.concatenate([past_t, future]))  # as _sight
    p = len(past_t)
    assert (np.abs(xyz[..., 1] - ORIGIN[1]) < 20.0).all()
    east = (xyz[:, :p, 0] - ORIGIN[0]).max(axis=1)
    like = _missed(pursuit._particles(xyz[:, :p, :2], 120.0, w0[:p]), past_xy, 0.9)
    assert (east < 20.0).sum() >= 10 and (east > 60.0).sum() >= 5
    np.testing.assert_array_equal(like[east < 20.0], 1.0)
    assert (like[east > 60.0] < 0.2).all()
    # the replan's particle weights: the prior's times that likelihood, normalised per step
    posterior = w0[p:] * like
    posterior /= posterior.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(pursuit._sight(now, 120.0).weights, posterior, atol=1e-12)
