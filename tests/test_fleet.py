"""Several targets: layouts against brute force, the assignment planner on hand-solvable maps.

The maps are open ground (one small box far away, known everywhere) seen with
a range-limited camera, so whether a UAV sees a sample is plain geometry: the
slant range. Every fraction asserted is recomputed here with numpy from the
returned orbits and the planner's samples, not through the seen rule.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from conftest import DEFAULT_ORIGIN, box_world

from geotrack import plan
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.los.samples import sample_target
from geotrack.orbit import MIN_SEPARATION_M, Orbit
from geotrack.planner import layouts as lay_mod
from geotrack.planner.fleet import GroupPlanner, plan_fleet, split_layout
from geotrack.planner.fleet_result import FleetPlan
from geotrack.planner.layouts import (
    Layout,
    best_bounded,
    best_exact,
    layouts,
    local_search,
    neighbours,
)
from geotrack.planner.problem import OrbitCache
from geotrack.planner.separation import horizontal_gap_m
from geotrack.planner.targets import Target, check_targets, enclosing_circle
from geotrack.sensor import Sensor

RANGE_M = 200.0  # horizontal reach sqrt(200² - 120²) = 160 m at 120 m above the ground
CONFIG = PlanConfig(
    n_uavs=2, n_ground=120, n_theta=24, method="global", sensor=Sensor(max_range_m=RANGE_M)
)
ORIGIN = np.array(DEFAULT_ORIGIN)


@pytest.fixture(scope="module")
def open_ground():
    """Flat open ground at z = 0, one 5 m box 5 km away (a World needs something)."""
    return box_world([(5000.0, 5000.0, 5010.0, 5010.0, 5.0)])


# --- layouts: enumeration against brute force -------------------------------------------


def brute_layouts(k: int, n: int) -> set[Layout]:
    """Every layout by brute force: any labelling of the targets, any counts summing to n."""
    out = set()
    for labels in itertools.product(range(k), repeat=k):
        blocks = {frozenset(t for t in range(k) if labels[t] == b) for b in set(labels)}
        if len(blocks) > n:
            continue
        for counts in itertools.product(range(1, n + 1), repeat=len(blocks)):
            if sum(counts) == n:
                out.add(Layout.of(list(zip(sorted(blocks, key=min), counts, strict=True))))
    return out


def stirling2(k: int, m: int) -> int:
    """Stirling number of the second kind (partitions of k items into m blocks)."""
    return sum((-1) ** j * math.comb(m, j) * (m - j) ** k for j in range(m + 1)) // math.factorial(
        m
    )


@pytest.mark.parametrize(("k", "n"), [(1, 1), (1, 3), (2, 3), (3, 2), (3, 4), (4, 3), (4, 5)])
def test_layouts_are_every_layout_once(k: int, n: int) -> None:
    got = list(layouts(k, n))
    assert len(got) == len(set(got))
    assert set(got) == brute_layouts(k, n)
    count = sum(stirling2(k, m) * math.comb(n - 1, m - 1) for m in range(1, min(k, n) + 1))
    assert len(got) == count


def additive_value(table: dict, objective: str):
    """A layout's value from a table of group values: (aggregate, -groups)."""

    def value(lay: Layout) -> tuple[float, ...]:
        v = np.array([table[g][t] for g in lay.groups for t in sorted(g[0])])
        return (v.mean() if objective == "mean" else v.min(), -float(len(lay.groups)))

    return value


@pytest.mark.parametrize("objective", ["mean", "min"])
def test_the_exact_choice_is_the_brute_force_best(objective: str) -> None:
    rng = np.random.default_rng(7)
    k, n = 3, 4
    groups = {g for lay in brute_layouts(k, n) for g in lay.groups}
    table = {g: dict(zip(sorted(g[0]), rng.random(len(g[0])), strict=True)) for g in groups}
    value = additive_value(table, objective)
    brute = max(value(lay) for lay in brute_layouts(k, n))
    assert value(best_exact(list(layouts(k, n)), value)) == brute
    # bounds tightening to the value (ties included) find the same best, not always to the end
    bump = {lay: rng.random() * 0.3 for lay in layouts(k, n)}

    def bounds(lay: Layout):
        yield from ((value(lay)[0] + f * bump[lay], 0.0) for f in (1.0, 0.5, 0.0))
        yield value(lay)

    best, completed = best_bounded(list(layouts(k, n)), bounds)
    assert value(best) == brute and 1 <= completed < len(bump)


def test_local_search_ends_at_a_local_optimum() -> None:
    rng = np.random.default_rng(3)
    k, n = 4, 5
    groups = {g for lay in brute_layouts(k, n) for g in lay.groups}
    table = {g: dict(zip(sorted(g[0]), rng.random(len(g[0])), strict=True)) for g in groups}
    value = additive_value(table, "mean")
    start = split_layout(k, n)
    best, rounds = local_search(start, value)
    assert value(best) >= value(start) and rounds >= 1
    assert all(value(m) <= value(best) for m in neighbours(best))
    assert best in set(layouts(k, n))


def test_split_layout_deals_uavs_and_targets_evenly() -> None:
    assert split_layout(2, 3).groups == ((frozenset({0}), 2), (frozenset({1}), 1))
    assert split_layout(3, 3).groups == tuple((frozenset({t}), 1) for t in range(3))
    assert split_layout(5, 2).groups == ((frozenset({0, 1, 2}), 1), (frozenset({3, 4}), 1))


def test_enclosing_circle_by_hand() -> None:
    c, r = enclosing_circle([(0.0, 0.0), (60.0, 0.0), (30.0, 10.0)])
    assert np.allclose(c, (30.0, 0.0), atol=1e-6) and r == pytest.approx(30.0, abs=1e-6)
    c, r = enclosing_circle([(0.0, 0.0), (60.0, 0.0), (30.0, 60.0)])  # circumcircle
    assert np.allclose(c, (30.0, 22.5), atol=1e-3) and r == pytest.approx(37.5, abs=1e-3)


# --- the planner on open ground -------------------------------------------------------------


def seen_by_geometry(orbit: Orbit, samples: np.ndarray, n_theta: int) -> float:
    """Share of (waypoint, sample) pairs within range of at least one UAV: numpy only."""
    uavs = orbit.waypoints(n_theta)  # (K, n, 3)
    d2 = ((uavs[:, :, None, :] - samples[None, None, :, :]) ** 2).sum(axis=-1)
    return float((d2 <= RANGE_M**2).any(axis=1).mean())


def own_samples(world, xy: np.ndarray, config: PlanConfig) -> np.ndarray:
    """The samples the planner draws for a target (its single-target plan's draw)."""
    return sample_target(world, xy, config, np.random.default_rng(config.seed)).xyz


def fractions_by_geometry(world, fleet: FleetPlan, groups) -> np.ndarray:
    out = np.zeros(fleet.n_targets)
    for g in groups:
        for t in g.targets:
            xyz = own_samples(world, fleet.targets[t].xy, fleet.config)
            out[t] = seen_by_geometry(g.orbit, xyz, fleet.config.n_theta)
    return out


def test_two_targets_far_apart_each_uav_goes_to_the_nearer(open_ground) -> None:
    a, b = ORIGIN, ORIGIN + (2000.0, 0.0)
    uav_xy = np.array([b + (0.0, 300.0), a + (0.0, -300.0)])  # UAV 0 near b, UAV 1 near a
    fleet = plan_fleet(open_ground, [a, b], CONFIG, uav_xy=uav_xy)
    assert [g.targets for g in fleet.groups] == [(0,), (1,)]  # no orbit can watch both
    assert [g.uavs for g in fleet.groups] == [(1,), (0,)]
    assert np.allclose(fleet.fractions, fractions_by_geometry(open_ground, fleet, fleet.groups))
    # a heavier target gets the third UAV, and the two UAVs near it
    uav_xy = np.array([b + (0.0, 300.0), a + (0.0, -300.0), a + (0.0, 300.0)])
    heavy = [Target("a", a, weight=3.0), Target("b", b)]
    fleet = plan_fleet(open_ground, heavy, CONFIG.replace(n_uavs=3), uav_xy=uav_xy)
    assert [(g.targets, sorted(g.uavs)) for g in fleet.groups] == [((0,), [1, 2]), ((1,), [0])]
    assert fleet.value >= fleet.split_value - 1e-12


def test_two_targets_50_m_apart_share_one_orbit_that_sees_both(open_ground) -> None:
    a, b = ORIGIN, ORIGIN + (50.0, 0.0)
    fleet = plan_fleet(open_ground, [Target("a", a), Target("b", b)], CONFIG)
    (group,) = fleet.groups
    assert group.targets == (0, 1) and sorted(group.uavs) == [0, 1]
    seen = fractions_by_geometry(open_ground, fleet, fleet.groups)
    assert np.allclose(fleet.fractions, seen, atol=1e-12)
    # one UAV centred on each target sees less of each: its far side is out of range
    split = fractions_by_geometry(open_ground, fleet, fleet.split)
    assert np.allclose(fleet.split_fractions, split, atol=1e-12)
    assert (seen > split + 0.05).all()
    # the split's two circles, centred 50 m apart, cross: it shares airspace
    assert horizontal_gap_m(*(g.orbit for g in fleet.split)) == 0.0
    assert any("split baseline's orbits of groups 0 and 1" in n for n in fleet.notes)
    doc = fleet.to_dict()
    assert [t["group"] for t in doc["targets"]] == [0, 0]
    assert doc["groups"][0]["targets"] == ["a", "b"]
    assert doc["objective"]["gain"] == pytest.approx(fleet.value - fleet.split_value)


def test_separate_groups_keep_the_missions_separation(open_ground) -> None:
    # 330 m apart: two orbits of 150 m centred on them would pass 30 m apart
    a, b = ORIGIN, ORIGIN + (330.0, 0.0)
    fleet = plan_fleet(open_ground, [a, b], CONFIG)
    assert [g.targets for g in fleet.groups] == [(0,), (1,)]
    assert horizontal_gap_m(*(g.orbit for g in fleet.groups)) >= 50.0 - 1e-6
    assert horizontal_gap_m(*(g.orbit for g in fleet.split)) == pytest.approx(30.0, abs=0.01)
    assert fleet.groups[1].kept_clear and not fleet.groups[0].kept_clear


@pytest.mark.parametrize(("n_uavs", "objective"), [(3, "mean"), (4, "min")])
def test_the_exact_search_is_the_best_of_every_layout_fully_planned(
    open_ground, n_uavs: int, objective: str
) -> None:
    # 200 m apart (one orbit may encircle both) and a third 430 m away: 3 and 6 layouts
    # whose scores all differ, the best a 2 + 1 and a 2 + 2 layout (not the split's)
    xy = [ORIGIN, ORIGIN + (200.0, 0.0), ORIGIN + (100.0, 420.0)]
    cfg = CONFIG.replace(n_uavs=n_uavs)
    fleet = plan_fleet(open_ground, xy, cfg, objective=objective)
    assert fleet.search["method"] == "exact"
    # brute force: a fresh planner scores every layout (same clusters allowed), no bound
    every = GroupPlanner(
        open_ground, check_targets(open_ground, xy), cfg, objective, MIN_SEPARATION_M,
        OrbitCache(open_ground),
    )  # fmt: skip
    scores = {lay: every.value(lay) for lay in layouts(3, n_uavs, every.encircled)}
    best = max(scores, key=scores.__getitem__)
    assert fleet.value == pytest.approx(scores[best][0], abs=1e-12)
    chosen = Layout.of([(g.targets, len(g.uavs)) for g in fleet.groups])
    assert scores[chosen] == max(scores.values()) and len(chosen.groups) == 2
    assert fleet.search["group_plans"] <= every.n_group_plans  # the bound spared some, or none
    # and the fractions are the slant-range geometry of the chosen orbits
    assert np.allclose(fleet.fractions, fractions_by_geometry(open_ground, fleet, fleet.groups))


def test_more_targets_than_uavs(open_ground) -> None:
    xy = [ORIGIN, ORIGIN + (60.0, 0.0), ORIGIN + (1500.0, 0.0)]
    fleet = plan_fleet(open_ground, xy, CONFIG)
    assert sorted(t for g in fleet.groups for t in g.targets) == [0, 1, 2]
    assert sorted(u for g in fleet.groups for u in g.uavs) == [0, 1]
    assert [g.targets for g in fleet.groups] == [(0, 1), (2,)]
    assert np.allclose(fleet.fractions, fractions_by_geometry(open_ground, fleet, fleet.groups))
    one = plan_fleet(open_ground, xy, CONFIG.replace(n_uavs=1))
    assert [g.targets for g in one.groups] == [(0, 1, 2)]  # far apart, but one UAV must serve all


def test_one_target_is_the_single_target_plan(open_ground) -> None:
    cfg = CONFIG.replace(n_uavs=3)
    fleet = plan_fleet(open_ground, [ORIGIN], cfg)
    alone = plan(open_ground, ORIGIN, cfg)
    got, want = fleet.groups[0].plan.to_dict(), alone.to_dict()
    for doc in (got, want):
        for key in ("timing_s", "n_segments", "n_evaluations"):
            doc.pop(key)
    assert got == want
    assert fleet.fractions[0] == pytest.approx(alone.visibility_optimised, abs=1e-9)
    assert fleet.split_fractions[0] == pytest.approx(alone.visibility_initial, abs=1e-9)


def test_the_local_search_beyond_the_exact_limit(open_ground, monkeypatch) -> None:
    xy = [ORIGIN, ORIGIN + (60.0, 0.0), ORIGIN + (1500.0, 0.0)]
    exact = plan_fleet(open_ground, xy, CONFIG.replace(n_uavs=3))
    monkeypatch.setattr("geotrack.planner.fleet.EXACT_GROUP_PLANS", 0)
    searched = plan_fleet(open_ground, xy, CONFIG.replace(n_uavs=3))
    assert exact.search["method"] == "exact" and searched.search["method"] == "local"
    assert searched.value >= searched.split_value - 1e-12
    assert searched.value == pytest.approx(exact.value, abs=1e-9)
    assert lay_mod.EXACT_GROUP_PLANS == 24


def test_repeated_and_bad_targets_are_one_line_errors(open_ground) -> None:
    a = ORIGIN
    with pytest.raises(InputError, match=r"'0' and '1' are the same target given twice"):
        check_targets(open_ground, [a, a + (0.5, 0.0)])
    with pytest.raises(InputError, match=r"id 'x' is given twice"):
        check_targets(open_ground, [Target("x", a), Target("x", a + (100.0, 0.0))])
    with pytest.raises(InputError, match=r"weight -1"):
        check_targets(open_ground, [Target("x", a, weight=-1.0)])
    with pytest.raises(InputError, match="objective"):
        plan_fleet(open_ground, [a], CONFIG, objective="max")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="uav_xy"):
        plan_fleet(open_ground, [a], CONFIG, uav_xy=np.zeros((3, 2)))
