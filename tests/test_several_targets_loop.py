"""The closed loop after several targets: sightings by geometry, metrics by hand, reassignment.

The map is open ground (two small boxes far away, known everywhere) seen by a
range-limited camera: a UAV sees a target exactly when the slant range is at
most :data:`RANGE_M`, so every sighting is recomputed here with numpy from
the logged positions, and every metric from those sightings by a plain loop.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DEFAULT_ORIGIN, box_world

from geotrack.closedloop.config import SimConfig
from geotrack.closedloop.several_targets import TargetsRun, run_targets
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.io.tracks import TargetTrack
from geotrack.sensor import Sensor

RANGE_M = 200.0
CONFIG = PlanConfig(
    n_uavs=2, n_ground=60, n_theta=24, method="global", t_opt_s=5.0,
    sensor=Sensor(max_range_m=RANGE_M),
)  # fmt: skip
SIM = SimConfig(duration_s=40.0, dt_s=0.5)
ORIGIN = np.array(DEFAULT_ORIGIN)


@pytest.fixture(scope="module")
def open_ground():
    return box_world([(-3000, -3000, -2990, -2990, 5.0), (3000, 3000, 3010, 3010, 5.0)])


def still(xy) -> TargetTrack:
    return TargetTrack(np.array([0.0, 1000.0]), np.array([ORIGIN + xy, ORIGIN + xy]))


def moving(a, b, seconds: float) -> TargetTrack:
    """From ``a`` to ``b`` (local m) in ``seconds``, then standing there."""
    return TargetTrack(
        np.array([0.0, seconds, 1000.0]), np.array([ORIGIN + a, ORIGIN + b, ORIGIN + b])
    )


def longest_loss_by_hand(seen: np.ndarray, dt: float) -> float:
    best = run = 0
    for s in seen:
        run = 0 if s else run + 1
        best = max(best, run)
    return best * dt


def check_against_geometry(run: TargetsRun) -> None:
    """Sightings are the slant range; every metric follows from them by hand."""
    d = np.linalg.norm(run.uav_xyz[:, :, None, :] - run.target_xyz[:, None, :, :], axis=-1)
    np.testing.assert_array_equal(run.seen, d <= RANGE_M)
    assert np.allclose(run.times_s, SIM.dt_s * np.arange(len(run.times_s)))
    anyone = (d <= RANGE_M).any(axis=1)
    k = anyone.shape[1]
    fractions = [anyone[:, t].sum() / len(anyone) for t in range(k)]
    assert run.fractions == pytest.approx(fractions)
    assert run.mean_fraction == pytest.approx(sum(fractions) / k)
    assert run.min_fraction == pytest.approx(min(fractions))
    assert run.all_seen_fraction == pytest.approx(np.mean([all(row) for row in anyone]))
    loss = [longest_loss_by_hand(anyone[:, t], SIM.dt_s) for t in range(k)]
    assert run.longest_loss_s == pytest.approx(loss)


@pytest.mark.parametrize("strategy", ["split", "assign"])
def test_two_targets_far_apart_one_uav_each(open_ground, strategy: str) -> None:
    tracks = [still((-400.0, 0.0)), still((400.0, 0.0))]
    run = run_targets(open_ground, tracks, strategy, CONFIG, SIM)
    check_against_geometry(run)
    assert all(
        g == (((0,), (0,)), ((1,), (1,))) or g == (((0,), (1,)), ((1,), (0,))) for g in run.groups
    )
    assert run.reassignments == 0  # the UAVs keep their targets
    assert run.fractions.min() > 0.5  # each UAV reaches its target's orbit
    assert run.seen[-20:].any(axis=1).all()  # and at the end both are watched


def test_two_targets_50_m_apart_share_one_orbit_while_split_divides(open_ground) -> None:
    tracks = [still((-25.0, 0.0)), still((25.0, 0.0))]
    shared = run_targets(open_ground, tracks, "assign", CONFIG, SIM)
    split = run_targets(open_ground, tracks, "split", CONFIG, SIM)
    check_against_geometry(shared)
    assert set(shared.groups) == {(((0, 1), (0, 1)),)}
    assert all(len(g) == 2 for g in split.groups)
    assert shared.mean_fraction >= split.mean_fraction


def test_targets_that_split_and_merge_are_reassigned(open_ground) -> None:
    # together (10 m apart), then 8 m/s each in opposite directions: 650 m apart at 40 s
    apart = [moving((-5.0, 0.0), (-325.0, 0.0), 40.0), moving((5.0, 0.0), (325.0, 0.0), 40.0)]
    run = run_targets(open_ground, apart, "assign", CONFIG, SIM)
    check_against_geometry(run)
    assert run.groups[0] == (((0, 1), (0, 1)),)  # one orbit watches both
    assert [len(g[0]) for g in run.groups[-1]] == [1, 1] and run.reassignments >= 1
    # the reverse: 650 m apart, meeting after 25 s
    together = [moving((-325.0, 0.0), (-5.0, 0.0), 25.0), moving((325.0, 0.0), (5.0, 0.0), 25.0)]
    run = run_targets(open_ground, together, "assign", CONFIG, SIM)
    assert len(run.groups[0]) == 2 and run.groups[-1] == (((0, 1), (0, 1)),)


def test_more_targets_than_uavs_and_bad_inputs(open_ground) -> None:
    tracks = [still((-30.0, 0.0)), still((30.0, 0.0)), still((0.0, 40.0))]
    run = run_targets(open_ground, tracks, "assign", CONFIG.replace(n_uavs=1), SIM)
    check_against_geometry(run)
    assert set(run.groups) == {(((0, 1, 2), (0,)),)}
    split = run_targets(open_ground, tracks, "split", CONFIG.replace(n_uavs=1), SIM)
    assert set(split.groups) == {(((0, 1, 2), (0,)),)}
    with pytest.raises(InputError, match="no target track"):
        run_targets(open_ground, [], "split", CONFIG, SIM)
    with pytest.raises(InputError, match="outside the map"):
        run_targets(open_ground, [still((9000.0, 0.0))], "split", CONFIG, SIM)
    with pytest.raises(InputError, match="loiter shapes are flown for one target"):
        run_targets(open_ground, tracks, "split", CONFIG.replace(shape="racetrack"), SIM)
