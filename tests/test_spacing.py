"""Separation between the UAVs of one fleet: the metric by hand, the rule in every strategy.

The metric (:mod:`geotrack.closedloop.spacing`) is checked against hand geometry and
against brute force on finely interpolated tracks; the rule by fleets that want the same
place — two UAVs side by side flying at one target, two UAVs launched from one point —
with the rule and, for the path strategies, without it (the hooks switched off), to show
that the rule, not luck, keeps them apart.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DEFAULT_ORIGIN, assert_flyable, box_world
from test_several_targets_loop import CONFIG

import geotrack.closedloop.strategies.horizon as horizon_module
import geotrack.closedloop.strategies.pursuit as pursuit_module
from geotrack.closedloop import SimConfig, TargetTrack, simulate
from geotrack.closedloop.flight import FlightState, follow
from geotrack.closedloop.observation import TargetEstimate
from geotrack.closedloop.several_targets import run_targets
from geotrack.closedloop.spacing import (
    MIN_SEPARATION_M,
    PLANNED_SEPARATION_M,
    closest_approach,
    segment_distances,
    time_below,
)
from geotrack.closedloop.strategies.base import Situation
from geotrack.closedloop.strategies.horizon import Horizon
from geotrack.closedloop.strategies.oracle_path import OraclePath
from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.closedloop.strategies.pursuit import Pursuit
from geotrack.closedloop.summary import simulation_summary_lines
from geotrack.config import PlanConfig
from geotrack.orbit import Orbit
from geotrack.sensor import Sensor

ORIGIN = np.array(DEFAULT_ORIGIN)
#: How far (m) below the planned separation the flown tracks may come: the path follower
#: and the orbit guidance fly within metres of the plan
#: (:data:`~geotrack.closedloop.spacing.TRACKING_MARGIN_M` is what the strategies add).
TRACKING_TOLERANCE_M = 2.0
FLEET = PlanConfig(n_uavs=2, target_speed_mps=5.0, sensor=Sensor(max_range_m=300.0))
FINE = SimConfig(duration_s=40.0, dt_s=0.25, substeps=1)


@pytest.fixture(scope="module")
def open_ground():
    return box_world([(-3000, -3000, -2990, -2990, 5.0), (3000, 3000, 3010, 3010, 5.0)])


def dense_closest(times_s: np.ndarray, xyz: np.ndarray, per_step: int = 40) -> float:
    """Brute force: the smallest pairwise distance (m) on tracks interpolated linearly at
    ``per_step`` points per step."""
    fine = np.linspace(times_s[0], times_s[-1], per_step * (len(times_s) - 1) + 1)
    pos = np.stack(
        [
            np.stack([np.interp(fine, times_s, xyz[:, u, c]) for c in range(3)], -1)
            for u in range(xyz.shape[1])
        ],
        axis=1,
    )
    i, j = np.triu_indices(xyz.shape[1], 1)
    return float(np.linalg.norm(pos[:, i] - pos[:, j], axis=-1).min())


def still_target(xy) -> TargetTrack:
    return TargetTrack(np.array([0.0, 1000.0]), np.array([ORIGIN + xy, ORIGIN + xy]))


# ---------------------------------------------------------------------- the metric
def test_closest_approach_and_time_below_by_hand():
    """Two UAVs on parallel lines 10 m apart, 20 m/s each in opposite directions, sampled every
    0.5 s: they pass at t = 0.95 s, between two samples (20.6 and 10.2 m apart), 10 m
    apart; closer than 20 m while their along-track gap is under sqrt(20^2 - 10^2) = 17.32 m,
    for 2 x 17.32 / 40 = 0.866 s. A third UAV, 25 m above UAV 0's line and flying with it 5 m
    behind, is 25.5 m from UAV 0 all along: never below 20 m, never the closest."""
    t = np.arange(0.0, 4.01, 0.5)
    a = np.column_stack([20.0 * t - 19.0, 0.0 * t, 0.0 * t + 100.0])
    b = np.column_stack([19.0 - 20.0 * t, 0.0 * t + 10.0, 0.0 * t + 100.0])
    c = a + [-5.0, 0.0, 25.0]
    xyz = np.stack([a, b, c], axis=1)
    near = closest_approach(t, xyz)
    assert near.distance_m == pytest.approx(10.0)
    assert near.time_s == pytest.approx(0.95)
    assert near.uavs == (0, 1)
    sampled = np.linalg.norm(xyz[:, 0] - xyz[:, 1], axis=1).min()
    assert sampled == pytest.approx(np.hypot(2.0, 10.0))  # the samples alone miss it
    assert time_below(t, xyz, 20.0) == pytest.approx(2 * np.sqrt(300.0) / 40.0)
    assert time_below(t, xyz[:, [0, 2]], 20.0) == 0.0
    assert time_below(t, xyz[:, [0, 2]], 26.0) == pytest.approx(4.0)  # 25.5 m all along
    one = closest_approach(t, xyz[:, :1])
    assert one.distance_m == np.inf and one.uavs == ()


def test_time_below_is_the_union_over_the_pairs():
    """Three UAVs: UAV 1 (8 m to the side) passes UAV 0 at t = 3 s, UAV 2 (14 m to the
    other side, 3 m up) at t = 3.5 s, and UAVs 1 and 2 stay 22 m apart: the two close passes
    overlap, and the time below counts the union of their intervals (about 2.35 s, not the
    3.7 s of their sum), checked on a dense brute-force sampling of noisy tracks."""
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 6.01, 1.0)
    base = np.column_stack([10.0 * t, 0.0 * t, 0.0 * t])
    one = np.column_stack([60.0 - 10.0 * t, 0.0 * t + 8.0, 0.0 * t])
    two = np.column_stack([52.5 - 5.0 * t, 0.0 * t - 14.0, 0.0 * t + 3.0])
    xyz = np.stack([base, one, two], axis=1) + rng.normal(0.0, 0.3, (len(t), 3, 3))
    fine = np.linspace(0.0, 6.0, 600_001)
    pos = np.stack(
        [np.stack([np.interp(fine, t, xyz[:, u, c]) for c in range(3)], -1) for u in range(3)], 1
    )
    i, j = np.triu_indices(3, 1)
    below = np.linalg.norm(pos[:, i] - pos[:, j], axis=-1) < 20.0  # (fine, 3 pairs)
    brute = below.any(axis=1).mean() * 6.0
    pairs = below.mean(axis=0) * 6.0
    assert pairs[2] == 0.0 and brute < pairs.sum() - 1.0  # the passes overlap
    assert brute == pytest.approx(2.35, abs=0.2)
    assert time_below(t, xyz, 20.0) == pytest.approx(brute, abs=1e-4)
    assert closest_approach(t, xyz).distance_m == pytest.approx(dense_closest(t, xyz, 20_000))


def test_segment_distances_against_brute_force():
    rng = np.random.default_rng(1)
    a, b = rng.normal(0.0, 30.0, (2, 50, 2, 3))
    s = np.linspace(0.0, 1.0, 10_001)[:, None, None]
    brute = np.linalg.norm(
        (a[:, 0] - b[:, 0]) + s * ((a[:, 1] - b[:, 1]) - (a[:, 0] - b[:, 0])), axis=-1
    ).min(axis=0)
    np.testing.assert_allclose(segment_distances(a, b)[:, 0], brute, atol=1e-3)


# ---------------------------------------------------------------------- the rule
def side_by_side() -> FlightState:
    """Two UAVs 40 m apart (y = +-20 m), both heading east at 25 m/s, 120 m up."""
    xyz = np.array([[*(ORIGIN + [0.0, 20.0]), 120.0], [*(ORIGIN + [0.0, -20.0]), 120.0]])
    return FlightState(xyz, np.zeros(2), np.full(2, 25.0), np.zeros(2))


def switch_off(monkeypatch: pytest.MonkeyPatch) -> None:
    """The strategies without the rule: their separation hooks count no conflict."""
    monkeypatch.setattr(pursuit_module, "conflicts", lambda t, o: np.zeros(len(t), int))
    monkeypatch.setattr(horizon_module, "fleet_conflicts", lambda x: np.zeros(len(x), int))
    monkeypatch.setattr(OraclePath, "_kept_apart", staticmethod(lambda reward, *_: reward))


@pytest.mark.parametrize("rule", [True, False])
def test_pursuit_keeps_a_uav_off_the_path_planned_before_it(open_ground, rule, monkeypatch):
    """Two UAVs side by side flying at a target 300 m ahead that both see from anywhere near:
    both paths converge over it. With the rule the second UAV's path keeps the planned
    separation from the first's at every time (brute force on the interpolated paths), and
    the flown tracks keep it within the tracking tolerance, within the kinematic limits;
    without it the paths come within 10 m."""
    if not rule:
        switch_off(monkeypatch)
    target = ORIGIN + [300.0, 0.0]
    state = side_by_side()
    now = Situation(
        0.0, TargetEstimate.start(target), state, centred_orbit(open_ground, target, FLEET)
    )
    path = Pursuit(open_ground, FLEET, FINE).replan(now)
    planned = dense_closest(path.times_s, path.xyz)
    if not rule:
        assert planned < 10.0
        return
    assert planned >= PLANNED_SEPARATION_M - 1e-6
    _, log = follow(state, path, 20.0, FINE.aircraft, dt_s=FINE.dt_s, substeps=1)
    flown = np.concatenate([state.xyz[None], log.xyz])
    times = np.concatenate([[0.0], log.times_s])
    assert dense_closest(times, flown) >= PLANNED_SEPARATION_M - TRACKING_TOLERANCE_M
    assert_flyable(flown, FINE.aircraft, FINE.dt_s)


@pytest.mark.parametrize("rule", [True, False])
def test_oracle_path_plans_the_second_uav_apart_from_the_first(open_ground, rule, monkeypatch):
    """The same two UAVs, the target standing still: without the rule the programme gives
    both the same best cells (0 m apart); with it the second stays at least the planned
    separation from the first at every lattice time."""
    if not rule:
        switch_off(monkeypatch)
    track = still_target((300.0, 0.0))
    path = OraclePath(open_ground, FLEET, FINE, track).plan(side_by_side())
    planned = closest_approach(path.times_s, path.xyz).distance_m
    if rule:
        assert planned >= PLANNED_SEPARATION_M
    else:
        assert planned == 0.0


@pytest.mark.parametrize("rule", [True, False])
def test_horizon_leaves_an_orbit_whose_uavs_fly_too_close(open_ground, rule, monkeypatch):
    """A fleet on an orbit around a still target with its two UAVs 0.2 rad (29.9 m on the
    150 m circle) apart: on open ground with a 300 m camera every candidate sees the target all
    the time, so without the rule hysteresis keeps that orbit; with it ``stay`` loses more than
    any candidate can see and the fleet moves to an orbit whose UAVs are evenly spaced."""
    if not rule:
        switch_off(monkeypatch)
    target = ORIGIN + [0.0, 0.0]
    base = centred_orbit(open_ground, target, FLEET)
    tight = Orbit(base.centre_xy, base.radius_m, base.altitude_m, np.array([0.0, 0.2]))
    state = FlightState.on_orbit(tight, FINE.aircraft)
    assert np.linalg.norm(state.xyz[0] - state.xyz[1]) < PLANNED_SEPARATION_M
    strategy = Horizon(open_ground, FLEET, FINE)
    chosen = strategy.replan(Situation(0.0, TargetEstimate.start(target), state, tight))
    gap = abs(float(np.diff(chosen.phases_rad)[0]))
    if rule:
        assert gap == pytest.approx(np.pi)
        assert strategy.last_scores[("stay",)] < 0.0
    else:
        assert gap == pytest.approx(0.2)


@pytest.mark.parametrize("strategy", ["pursuit", "horizon", "oracle-path"])
def test_uavs_launched_together_part_and_stay_apart(open_ground, strategy):
    """Two UAVs launched from one point (the worst case: 0 m apart at t = 0) after a target
    walking north: once they have parted (10 s) the logged tracks keep the separation within
    the tracking tolerance (brute force); the metrics report the launch's 0 m and the time
    below it; the kinematic limits hold on the logged tracks."""
    track = TargetTrack.at_speed(ORIGIN + np.array([[300.0, 0.0], [300.0, 600.0]]), 5.0)
    sim = SimConfig(duration_s=40.0, dt_s=0.25, substeps=1, start_xy=tuple(ORIGIN))
    result = simulate(open_ground, track, FLEET, sim, (strategy,))
    run = result.runs[strategy]
    parted = run.times_s >= 10.0
    assert dense_closest(run.times_s[parted], run.uav_xyz[parted]) >= (
        MIN_SEPARATION_M - TRACKING_TOLERANCE_M
    )
    m = run.metrics(sim.dt_s)
    assert m["closest_approach_m"] == pytest.approx(
        dense_closest(run.times_s, run.uav_xyz), abs=0.05
    )
    assert m["closest_approach_m"] < 1.0 and m["closest_approach_t_s"] < 1.0
    assert 0.0 < m["time_below_separation_s"] < 10.0
    assert m["min_separation_m"] == MIN_SEPARATION_M
    assert_flyable(run.uav_xyz, sim.aircraft, sim.dt_s)
    line = simulation_summary_lines(result.metrics())[1]
    assert line.startswith(strategy) and line.rstrip().endswith("m*")


def test_one_uav_reports_no_closest_approach(open_ground):
    run = simulate(
        open_ground, still_target((0.0, 0.0)), FLEET.replace(n_uavs=1),
        SimConfig(duration_s=10.0), ("centred",),
    )  # fmt: skip
    m = run.metrics()["strategies"]["centred"]
    assert m["closest_approach_m"] is None and m["time_below_separation_s"] == 0.0
    assert simulation_summary_lines(run.metrics())[1].rstrip().endswith("-")


@pytest.mark.parametrize("strategy", ["pursuit", "horizon"])
def test_several_targets_uavs_of_one_group_kept_apart(open_ground, strategy):
    """Two targets 10 m apart that split after 20 s: both UAVs in one group first (one
    target's strategy flies them), one each after. The UAVs of one group (at every sample,
    from the logged groups) keep the separation within the tracking tolerance, and so does
    the fleet (the groups on their layers); the summary says so too. (This case keeps the
    separation without the rule as well: the rule's effect is shown on one fleet above; a
    group flies the same strategy object on its own UAVs.)"""
    apart = [
        TargetTrack(np.array([0.0, 20.0, 60.0, 1000.0]), ORIGIN + np.array(p, float))
        for p in ([[-5, 0], [-5, 0], [-325, 0], [-325, 0]], [[5, 0], [5, 0], [325, 0], [325, 0]])
    ]
    sim = SimConfig(duration_s=60.0, dt_s=0.5)
    run = run_targets(open_ground, apart, strategy, CONFIG, sim)
    assert run.groups[0] == (((0, 1), (0, 1)),)
    period = int(round(CONFIG.t_opt_s / sim.dt_s))
    shared = [k for k, groups in enumerate(run.groups) if any(len(u) == 2 for _, u in groups)]
    assert shared[:4] == [0, 1, 2, 3]  # together for the first 20 s at least
    floor = MIN_SEPARATION_M - TRACKING_TOLERANCE_M
    for k in shared:  # each segment flown as one group, its samples and both ends
        seg = slice(k * period, (k + 1) * period + 1)
        assert dense_closest(run.times_s[seg], run.uav_xyz[seg]) >= floor, k
    assert dense_closest(run.times_s, run.uav_xyz) >= floor
    assert run.summary()["closest_approach_m"] >= floor
    assert run.summary()["time_below_separation_s"] == 0.0


@pytest.mark.parametrize("strategy", ["centred", "paper", "global", "visibility-volume"])
def test_orbit_strategies_space_their_uavs_on_the_circle(open_ground, strategy):
    """The orbit strategies' rule is their phases: every orbit they choose puts its UAVs at
    least the planned separation apart along the circle (the chord ``2 r sin(dphi / 2)``
    between any two phases), and the fleet, starting on the first orbit and holding its
    phases while the orbits follow a walking target, keeps it on the logged tracks."""
    track = TargetTrack.at_speed(ORIGIN + np.array([[0.0, 0.0], [0.0, 300.0]]), 5.0)
    cfg = FLEET.replace(n_ground=60, n_theta=24)
    run = simulate(open_ground, track, cfg, SimConfig(duration_s=40.0), (strategy,)).runs[strategy]
    for orbit in run.references:
        assert isinstance(orbit, Orbit)
        gap = np.abs(orbit.phases_rad[:, None] - orbit.phases_rad[None, :])[
            np.triu_indices(len(orbit.phases_rad), 1)
        ]
        assert (2 * orbit.radius_m * np.abs(np.sin(gap / 2)) >= PLANNED_SEPARATION_M).all()
    assert dense_closest(run.times_s, run.uav_xyz) >= PLANNED_SEPARATION_M
