"""The metrics of a logged run (``geotrack.live.record``) against ``simulate``'s own.

A live run's metrics are computed from what it logged: the vehicles' reported
positions and the target's fixes, linear between reports. Logging a simulated
mission (every position and target fix at its step) must give back the
simulation's own seen flags, fraction seen, losses and distances; a log at a
coarser rate, positions every second and fixes every two, must still agree
within what linear interpolation of a 25 m/s orbit loses.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DEMO_CITY, DEMO_DEM

from geotrack.closedloop import SimConfig, simulate
from geotrack.closedloop.setup import default_start, target_motion
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.live.record import LiveRecord, LoggedDecision, live_simulation, percentiles
from geotrack.sensor import Sensor
from geotrack.world import World

STRATEGY = "centred"


@pytest.fixture(scope="module")
def mission():
    world = World.from_files(DEMO_CITY, DEMO_DEM)
    config = PlanConfig(n_uavs=2, radius_m=150.0, altitude_m=120.0, sensor=Sensor(400.0), seed=3)
    sim = SimConfig(duration_s=60.0)
    track = target_motion(world, default_start(world), 90.0, config)
    result = simulate(world, track, config, sim, (STRATEGY,))
    return world, config, sim, result


def logged(run, every: int, fixes_every: int) -> LiveRecord:
    """The record a live loop would have kept of ``run``: positions every ``every`` steps,
    fixes every ``fixes_every`` steps (and both at the last step)."""
    m = len(run.times_s)
    record = LiveRecord(n_vehicles=run.uav_xyz.shape[1])
    for k in sorted({*range(0, m, every), m - 1}):
        for i, p in enumerate(run.uav_xyz[k]):
            record.positions[i].append((float(run.times_s[k]), *map(float, p)))
    for k in sorted({*range(0, m, fixes_every), m - 1}):
        x, y = run.target_xyz[k, :2]
        record.fixes.append((float(run.times_s[k]), float(x), float(y), True))
    for t, plan_s, ref, (ox, oy) in zip(
        run.replan_times_s, run.plan_time_s, run.references, run.observed_xy, strict=True
    ):
        decision = LoggedDecision(float(t), float(plan_s), ref, (float(ox), float(oy)))
        record.decisions.append(decision)
    return record


def test_a_log_of_every_step_gives_back_the_simulation(mission) -> None:
    world, config, sim, result = mission
    run = result.runs[STRATEGY]
    live = live_simulation(logged(run, 1, 1), world, config, sim, STRATEGY)
    again = live.runs[STRATEGY]
    np.testing.assert_allclose(again.times_s, run.times_s, atol=1e-9)
    np.testing.assert_allclose(again.target_xyz, run.target_xyz, atol=1e-6)
    np.testing.assert_array_equal(again.seen, run.seen)
    # simulate measures the flown path at its sub-steps, the log its chords of dt: shorter by
    # at most 1 - chord/arc = theta^2 / 24 of a turn at the tightest radius (theta = v dt / r)
    theta = config.airspeed_mps * sim.dt_s / sim.aircraft.min_turn_radius_m
    ratio = again.distance_m / run.distance_m
    assert np.all(ratio <= 1.0 + 1e-12) and np.all(ratio >= 1.0 - theta**2 / 24), ratio
    ours, theirs = live.metrics()["strategies"][STRATEGY], result.metrics()["strategies"][STRATEGY]
    for key in ("fraction_seen", "longest_loss_s", "n_losses", "mean_loss_s"):
        assert ours[key] == pytest.approx(theirs[key], abs=1e-12), key
    assert 0.0 < theirs["fraction_seen"] < 1.0  # the mission has losses to get right


def test_a_coarser_log_agrees_within_its_interpolation(mission) -> None:
    world, config, sim, result = mission
    run = result.runs[STRATEGY]
    step = round(1.0 / sim.dt_s)  # positions at 1 Hz, fixes at 0.5 Hz
    live = live_simulation(logged(run, step, 2 * step), world, config, sim, STRATEGY)
    again = live.runs[STRATEGY]
    # a chord of a turn flown at v for 1 s is within v^2 dt^2 / (8 r) of the arc; twice the sag
    # at the tightest turn allows for the guidance's transients (about 1.6 m)
    sag = config.airspeed_mps**2 * 1.0**2 / (8 * sim.aircraft.min_turn_radius_m)
    off = np.linalg.norm(again.uav_xyz - run.uav_xyz, axis=2)
    assert 0.0 < off.max() <= 2 * sag
    agree = (again.seen == run.seen).mean()
    assert agree >= 0.95, agree
    ours, theirs = live.metrics()["strategies"][STRATEGY], result.metrics()["strategies"][STRATEGY]
    assert abs(ours["fraction_seen"] - theirs["fraction_seen"]) <= 0.05


def test_too_little_logged_is_an_input_error(mission) -> None:
    world, config, sim, _ = mission
    record = LiveRecord(n_vehicles=2)
    record.fixes = [(0.0, 0.0, 0.0, True), (1.0, 1.0, 0.0, True)]
    record.positions[0] = [(0.0, 0.0, 0.0, 100.0), (1.0, 1.0, 0.0, 100.0)]
    with pytest.raises(InputError, match="too little"):  # the second vehicle never reported
        live_simulation(record, world, config, sim, STRATEGY)


def test_percentiles_of_a_small_list() -> None:
    assert percentiles([]) == {"n": 0, "median": None, "p95": None, "max": None}
    got = percentiles([3.0, 1.0, 2.0, 10.0])
    # numpy's linear percentile by hand: rank 0.95 * 3 = 2.85 between 3 and 10
    assert got == {"n": 4, "median": 2.5, "p95": pytest.approx(3.0 + 0.85 * 7.0), "max": 10.0}
