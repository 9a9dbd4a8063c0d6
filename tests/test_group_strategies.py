"""Every single-target strategy after several targets: the assignment layer by hand.

The open-ground world and the range-limited camera of ``test_several_targets_loop``:
every sighting is the slant range, every metric recomputed from the logged positions
(:func:`check_against_geometry`). The layout rule's thresholds are fractions of the
orbit radius (150 m): two targets share an orbit while the circle enclosing them (now
and one segment ahead) has a radius of at most 75 m, and split beyond 120 m.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import box_world
from test_several_targets_loop import CONFIG, SIM, check_against_geometry, moving, still

from geotrack.closedloop.config import SimConfig
from geotrack.closedloop.group_strategies import GroupedStrategy
from geotrack.closedloop.layers import LAYER_SPACING_M
from geotrack.closedloop.several_targets import run_targets
from geotrack.closedloop.target_layout import LayoutRule, clusters, next_layout
from geotrack.errors import InputError


@pytest.fixture(scope="module")
def open_ground():
    return box_world([(-3000, -3000, -2990, -2990, 5.0), (3000, 3000, 3010, 3010, 5.0)])


#: The strategies cheap enough for a test on every case (pursuit and the references below).
FAST = ("centred", "paper", "global", "visibility-volume", "horizon")


@pytest.mark.parametrize("strategy", FAST)
def test_far_apart_each_group_its_target_50_m_apart_one_orbit(open_ground, strategy) -> None:
    far = run_targets(
        open_ground, [still((-400.0, 0.0)), still((400.0, 0.0))], strategy, CONFIG, SIM
    )
    check_against_geometry(far)
    # one UAV each, the nearer one (the fleet starts on the orbit around (0, 0): UAV 0 at
    # angle 0, east, so UAV 0 takes the eastern target 1), never changed
    assert set(far.groups) == {(((0,), (1,)), ((1,), (0,)))}
    assert far.reassignments == 0
    assert far.seen[-20:].any(axis=1).all()  # both watched at the end
    gap = min(np.linalg.norm(p[0] - p[1]) for p in far.uav_xyz)  # two UAVs: one pair
    assert far.closest_approach_m == pytest.approx(gap)
    near = run_targets(
        open_ground, [still((-25.0, 0.0)), still((25.0, 0.0))], strategy, CONFIG, SIM
    )
    check_against_geometry(near)
    assert set(near.groups) == {(((0, 1), (0, 1)),)}  # one orbit over both, both UAVs


@pytest.mark.parametrize("strategy", ["centred", "horizon", "pursuit", "oracle"])
def test_targets_that_split_and_merge_are_regrouped(open_ground, strategy) -> None:
    # 10 m apart, then 8 m/s each in opposite directions: 650 m apart at 40 s
    apart = [moving((-5.0, 0.0), (-325.0, 0.0), 40.0), moving((5.0, 0.0), (325.0, 0.0), 40.0)]
    run = run_targets(open_ground, apart, strategy, CONFIG, SIM)
    check_against_geometry(run)
    assert run.groups[0] == (((0, 1), (0, 1)),)
    assert [g[0] for g in run.groups[-1]] == [(0,), (1,)]
    # the estimate at each sample: the target where it was last seen (its start before that)
    last = [0, 0]
    for i, row in enumerate(run.seen_any):
        last = [i if row[t] else last[t] for t in range(2)]
        want = [run.target_xyz[last[t], t, :2] for t in range(2)]
        np.testing.assert_array_equal(run.observed_xy[i], want)
    # the reverse: 650 m apart, meeting after 25 s
    meet = [moving((-325.0, 0.0), (-5.0, 0.0), 25.0), moving((325.0, 0.0), (5.0, 0.0), 25.0)]
    run = run_targets(open_ground, meet, strategy, CONFIG, SIM)
    assert [g[0] for g in run.groups[0]] == [(0,), (1,)]
    assert run.groups[-1] == (((0, 1), (0, 1)),)


def test_more_targets_than_uavs(open_ground) -> None:
    # 1 UAV, 3 targets: one group over all; 2 UAVs, a pair and a far one: the pair shares
    tracks = [still((-30.0, 0.0)), still((30.0, 0.0)), still((0.0, 40.0))]
    run = run_targets(open_ground, tracks, "global", CONFIG.replace(n_uavs=1), SIM)
    check_against_geometry(run)
    assert set(run.groups) == {(((0, 1, 2), (0,)),)}
    tracks = [still((-500.0, 0.0)), still((400.0, 0.0)), still((500.0, 0.0))]
    run = run_targets(open_ground, tracks, "centred", CONFIG, SIM)
    check_against_geometry(run)
    assert set(run.groups) == {(((0,), (1,)), ((1, 2), (0,)))}


def test_layout_rule_by_hand() -> None:
    rule = LayoutRule(merge=0.5, split=0.8)
    r = 100.0
    # three targets in a row 40 m apart: all within a 40 m circle -> one cluster
    row = np.array([[0.0, 0.0], [40.0, 0.0], [80.0, 0.0]])
    assert clusters(row, [], 3, r, rule) == [frozenset({0, 1, 2})]
    # the third at 200 m: the pair (radius 20 m) merges, the third stays alone
    row[2] = (200.0, 0.0)
    assert clusters(row, [], 3, r, rule) == [frozenset({0, 1}), frozenset({2})]
    # hysteresis: a pair 140 m apart (radius 70 m) is not merged, but kept once merged;
    # 170 m apart (85 m > 80 m) it splits
    pair = np.array([[0.0, 0.0], [140.0, 0.0]])
    assert clusters(pair, [], 2, r, rule) == [frozenset({0}), frozenset({1})]
    assert clusters(pair, [frozenset({0, 1})], 2, r, rule) == [frozenset({0, 1})]
    pair[1] = (170.0, 0.0)
    assert clusters(pair, [frozenset({0, 1})], 2, r, rule) == [frozenset({0}), frozenset({1})]
    # a predicted point counts: together now, 300 m apart one segment ahead -> apart
    ahead = np.array([[[0.0, 0.0], [-150.0, 0.0]], [[10.0, 0.0], [160.0, 0.0]]])
    assert clusters(ahead, [], 2, r, rule) == [frozenset({0}), frozenset({1})]
    # K > N: 3 far targets, 2 UAVs: the closest two (1000 m vs 1500 m) are forced together
    far = np.array([[0.0, 0.0], [1000.0, 0.0], [2500.0, 0.0]])
    assert clusters(far, [], 2, r, rule) == [frozenset({0, 1}), frozenset({2})]
    # a split cluster recounts its UAVs at once; unchanged clusters wait hold_s
    s0 = next_layout(pair[:, None], [0.0, 0.0], None, 3, r, rule, 0.0)
    assert [n for _, n in s0.layout.groups] == [2, 1]
    with pytest.raises(InputError, match="merge"):
        LayoutRule(merge=0.9, split=0.8)


def test_references_need_tracks_and_unknown_names(open_ground) -> None:
    with pytest.raises(InputError, match="upper reference"):
        GroupedStrategy("oracle", open_ground, CONFIG, SIM, None)
    with pytest.raises(InputError, match="unknown strategy 'nope'"):
        run_targets(open_ground, [still((0.0, 0.0))], "nope", CONFIG, SIM)


def test_groups_whose_orbits_cross_fly_layers_apart(open_ground) -> None:
    # two still targets 200 m apart: one UAV each on its 150 m orbit, and the two circles
    # cross (200 < 2 x 150); pursuit's free paths bring the UAVs within a few metres
    # horizontally, so only the height between the layers keeps them apart
    targets = [still((-100.0, 0.0)), still((100.0, 0.0))]
    sim = SimConfig(duration_s=90.0, dt_s=SIM.dt_s)
    run = run_targets(open_ground, targets, "pursuit", CONFIG, sim)
    check_against_geometry(run)
    assert set(run.groups) == {(((0,), (1,)), ((1,), (0,)))}
    z = run.uav_xyz[:, :, 2]
    # the ground is at 0 m: UAV 1 (target 0's) keeps the mission altitude, UAV 0 one layer down
    layer = np.array([CONFIG.altitude_m - LAYER_SPACING_M, CONFIG.altitude_m])
    settled = run.times_s >= 10.0  # the 20 m descent, at most 5 m/s, then k_altitude 0.5 /s
    tracking = float(np.abs(z[settled] - layer).max())
    assert tracking < 0.5
    horizontal = np.linalg.norm(run.uav_xyz[:, 0, :2] - run.uav_xyz[:, 1, :2], axis=-1)
    assert horizontal.min() < LAYER_SPACING_M / 2
    distance = np.linalg.norm(run.uav_xyz[:, 0] - run.uav_xyz[:, 1], axis=-1)
    assert distance.min() >= LAYER_SPACING_M - tracking
    # the tracks linear between samples: brute force on 20 sub-samples of every step
    fine = np.linspace(0.0, run.times_s[-1], 20 * (len(run.times_s) - 1) + 1)
    dense = [
        np.stack([np.interp(fine, run.times_s, run.uav_xyz[:, u, c]) for c in range(3)], -1)
        for u in (0, 1)
    ]
    brute = np.linalg.norm(dense[0] - dense[1], axis=-1).min()
    assert brute - 0.05 <= run.closest_approach_m <= min(brute, distance.min()) + 1e-9
    assert run.closest_horizontal_m == pytest.approx(horizontal.min())
    # before the descent ends they are far apart: the fleet starts on one orbit, 180 deg apart
    assert horizontal[~settled].min() > 2 * LAYER_SPACING_M


@pytest.mark.parametrize("strategy", ["centred", "horizon"])
def test_one_group_flies_the_mission_altitude(open_ground, strategy) -> None:
    # one shared orbit throughout: every UAV at the mission altitude (ground 0 m), always
    near = run_targets(
        open_ground, [still((-25.0, 0.0)), still((25.0, 0.0))], strategy, CONFIG, SIM
    )
    assert set(near.groups) == {(((0, 1), (0, 1)),)}
    np.testing.assert_array_equal(near.uav_xyz[:, :, 2], CONFIG.altitude_m)


@pytest.mark.parametrize("strategy", ["split", "centred"])
def test_targets_that_split_move_one_uav_one_layer_down(open_ground, strategy) -> None:
    # together, then apart: of the two UAVs exactly one leaves the mission altitude, once,
    # though split rematches the UAVs to the orbits at every replan
    apart = [moving((-5.0, 0.0), (-325.0, 0.0), 40.0), moving((5.0, 0.0), (325.0, 0.0), 40.0)]
    run = run_targets(open_ground, apart, strategy, CONFIG, SIM)
    end = np.sort(run.uav_xyz[-1, :, 2])
    np.testing.assert_allclose(end, [CONFIG.altitude_m - LAYER_SPACING_M, CONFIG.altitude_m])
    climb = np.diff(run.uav_xyz[:, :, 2], axis=0)
    assert (climb < 0).any(axis=0).sum() == 1  # one UAV ever descends
    assert not (climb > 0).any()  # and none climbs back
    # within the climb-rate limit
    assert np.abs(climb).max() <= SIM.aircraft.climb_rate_mps * SIM.dt_s + 1e-9
