"""The whole live loop against ``simulate``: sim-target -> track -> two sim-vehicles on loopback,
60 s of mission time, the demo city, the best flyable strategy at 5x (and ``centred``, whose
decisions are cheap enough to keep a 10x pace on a loaded machine); and the run's files.
At 10x the best flyable strategy's decisions (0.1-0.2 wall s, 1-2 mission s) made the fraction
seen differ by up to 0.06 on a machine loaded with the test suite (1 of 8 runs); at 5x 10 of 10
runs at a load of 3.5 were within 0.02.

The vehicles start where ``simulate`` starts its fleet (on the centred orbit at its
phases) and the target stream flags a fix unseen where the loop's sensor test says
no UAV sees it, so the live estimate is fed as the simulated one is. The fraction
of time seen, computed from what the run logged, must match ``simulate`` of the
same track and strategy over the same span (the live run's begins at the first fix, 1.5 s
in) within 0.05. The ``.tlog`` is read back with pymavlink.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import DEMO_CITY, DEMO_DEM
from pymavlink import mavutil

from geotrack.closedloop import SimConfig, simulate
from geotrack.closedloop.config import BEST_FLYABLE
from geotrack.closedloop.setup import default_start, target_motion
from geotrack.config import PlanConfig
from geotrack.live.companion import TrackConfig
from geotrack.live.events import read_events
from geotrack.live.record import live_simulation
from geotrack.live.rehearsal import Rehearsal, vehicles_on_orbit
from geotrack.outputs import OutputFolder
from geotrack.sensor import Sensor
from geotrack.world import World

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


@pytest.mark.parametrize(("strategy", "speedup"), [(BEST_FLYABLE, 5.0), ("centred", 10.0)])
def test_the_live_loop_sees_the_target_as_simulate_does_and_logs_the_run(
    tmp_path, strategy: str, speedup: float
) -> None:
    world = World.from_files(DEMO_CITY, DEMO_DEM)
    config = PlanConfig(n_uavs=2, radius_m=150.0, altitude_m=120.0, sensor=Sensor(400.0), seed=0)
    sim = SimConfig(duration_s=60.0)
    track = target_motion(world, default_start(world), 90.0, config)
    simulated = simulate(world, track, config, sim, (strategy,))
    rig = Rehearsal(
        world,
        config,
        sim,
        vehicles_on_orbit(world, track, config, sim),
        track,
        speedup=speedup,
        unseen="flag",
    )
    with OutputFolder(tmp_path / "live", argv=["test"]) as folder:
        result = rig.run(TrackConfig(strategy=strategy, duration_s=60.0), out=folder)
    # a loop that cannot keep its pace decides less often than simulate: not the same strategy
    decisions, due = result.run.figures["decisions"], int(60.0 / config.t_opt_s)
    if decisions < 2 * due / 3:
        decided = result.run.figures["decision_time_s"]["median"]
        pytest.skip(
            f"the machine is too loaded for a {speedup:g}x rehearsal: {decisions} of {due} "
            f"decisions (one took {decided:.2f} s, {decided * speedup:.1f} s at this speed)"
        )
    live = result.metrics["strategies"][strategy]
    reference = simulated.metrics()["strategies"][strategy]
    span = live_simulation(result.run.record, world, config, sim, strategy).runs[strategy].times_s
    run = simulated.runs[strategy]
    same_span = (run.times_s >= span[0] - 1e-9) & (run.times_s <= span[-1] + 1e-9)
    assert same_span.sum() == len(span)  # the same sample times
    reference_seen = float(run.seen_any[same_span].mean())
    assert abs(live["fraction_seen"] - reference_seen) <= 0.05, (live, reference_seen)
    assert result.metrics["simulation"]["duration_s"] >= 55.0
    assert set(live) == set(reference)  # the same metrics as simulate

    out = tmp_path / "live"
    assert sorted(p.name for p in out.iterdir()) == [
        "events.jsonl",
        "manifest.json",
        "mavlink.tlog",
        "metrics.json",
    ]
    events = read_events(out / "events.jsonl")
    assert [e["event"] for e in events] == [e["event"] for e in rig.events]
    assert json.loads((out / "metrics.json").read_text()) == json.loads(json.dumps(result.metrics))
    # the tlog, read back by pymavlink: every command sent, both vehicles' positions
    log = mavutil.mavlink_connection(str(out / "mavlink.tlog"))
    kinds: dict[tuple[int, str], int] = {}
    known: dict[int, int] = {}  # positions after the system's first HEARTBEAT (a vehicle then)
    stamps = []
    while (msg := log.recv_match(blocking=False)) is not None:
        key = (msg.get_srcSystem(), msg.get_type())
        kinds[key] = kinds.get(key, 0) + 1
        if key[1] == "GLOBAL_POSITION_INT" and kinds.get((key[0], "HEARTBEAT")):
            known[key[0]] = known.get(key[0], 0) + 1
        stamps.append(msg._timestamp)
    sent = [e for e in events if e["event"] == "command"]
    assert kinds.get((254, "COMMAND_INT"), 0) + kinds.get((254, "COMMAND_LONG"), 0) >= len(sent)
    for sysid in (1, 2):  # the loop used every position of a known vehicle the log holds
        assert known[sysid] == len(result.run.record.positions[sysid - 1])
        assert kinds[(sysid, "GLOBAL_POSITION_INT")] >= 60  # at least 1 Hz of mission time
        assert kinds[(sysid, "COMMAND_ACK")] >= 1 and kinds[(sysid, "HEARTBEAT")] >= 30
    assert kinds[(254, "HEARTBEAT")] >= 10
    start = events[0]["wall"]
    assert start - 1 <= min(stamps) and max(stamps) <= events[-1]["wall"] + 1
    assert np.all(np.diff(stamps) >= -0.05)  # in the order they passed
