"""``geotrack track --shape``: loiter shapes in the live loop, and decisions slower than ``t_opt``.

A rehearsal (:class:`geotrack.live.rehearsal.Rehearsal`: simulated ArduPlanes and a
target stream on loopback, at 20x) on a small box city, the target standing at the
map's centre, ``centred`` with ``--shape racetrack`` (instant decisions): the
reported positions must follow the stadium the decisions name, measured with the
stadium's own distance (``| distance to the segment between the turn centres -
arc radius |``), and every order must be the loiter circle tangent to it. A
strategy slowed to 12 mission seconds a decision must be reported (one warning,
then ``late`` and ``skipped`` events that account for every decision time) while
the loop keeps commanding. The CLI: ``track --shape`` with a strategy that ignores
it prints simulate's warning line; a wind no loop holds is a one-line error.
"""

from __future__ import annotations

import dataclasses
import math
import socket
import time

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import DEFAULT_ORIGIN, box_world, write_box_city
from geotrack_cli.main import cli

from geotrack.closedloop import SimConfig
from geotrack.closedloop.references import LoopPath
from geotrack.config import PlanConfig
from geotrack.io.tracks import TargetTrack
from geotrack.live.companion import TrackConfig
from geotrack.live.frames import MapFrame
from geotrack.live.orders import commands_for, orders_for, tangent_circle
from geotrack.live.rehearsal import Rehearsal, vehicles_on_orbit
from geotrack.live.vehicles import VehicleState
from geotrack.planner.shapes import FigureEight

pytestmark = pytest.mark.timeout(120)

X0, Y0 = DEFAULT_ORIGIN
RACETRACK = PlanConfig(n_uavs=2, radius_m=150.0, altitude_m=120.0, seed=0, shape="racetrack")
SIM = SimConfig(duration_s=600.0)
LOOP = TrackConfig(strategy="centred", ack_timeout_s=0.3, retries=2, link_timeout_s=1.0)
#: Mission seconds the vehicles take to join the loop from the centred circle.
JOIN_S = 30.0
#: Farthest a reported position may lie from the stadium once joined (m); measured 10-17 m
#: (the loiter of the re-sent tangent circles rounding the joints where the curvature jumps).
FOLLOW_M = 30.0


@pytest.fixture(scope="module")
def world():
    # low blocks far from the target: the stadium (400 x 200 m) and its circles clear them
    boxes = [(-600, -600, -560, -560, 20.0), (580, 580, 620, 620, 20.0),
             (-2000, -2000, -1990, -1990, 5.0), (1990, 1990, 2000, 2000, 5.0)]  # fmt: skip
    return box_world(boxes)


def rehearsal(world, duration_s: float) -> Rehearsal:
    """Two ArduPlanes on the circle centred on a target standing at the map's centre."""
    track = TargetTrack(np.array([0.0, duration_s + 30.0]), np.array([[X0, Y0], [X0, Y0]]))
    setups = vehicles_on_orbit(world, track, RACETRACK, SIM)
    return Rehearsal(world, RACETRACK, SIM, setups, track, speedup=20.0)


def stadium(world, loop: dict) -> tuple[np.ndarray, np.ndarray, float, float]:
    """A decision event's racetrack: centre (m), major-axis unit vector, arc radius, straight."""
    x, y = world.to_local(loop["lon"], loop["lat"])
    phi = math.radians(loop["orientation_deg"])
    centre = np.array([float(np.asarray(x).item()), float(np.asarray(y).item())])
    axis = np.array([math.cos(phi), math.sin(phi)])
    return centre, axis, loop["arc_radius_m"], loop["straight_m"]


def distance_to_core(xy: np.ndarray, centre, axis, straight: float) -> np.ndarray:
    """Distance (m) of points ``(..., 2)`` to the segment between the stadium's turn centres."""
    start = centre - 0.5 * straight * axis
    along = np.clip((xy - start) @ axis, 0.0, straight)
    return np.hypot(*np.moveaxis(xy - (start + along[..., None] * axis), -1, 0))


def test_tangent_circles_of_a_figure_eight_by_hand(world) -> None:
    # lobes of 100 m centred at (+-200, 0): the eastern one flown counter-clockwise, the western
    # one clockwise; the straights cross at the centre at +-30 deg from the major axis
    eight = FigureEight(np.zeros(2), 120.0, 0.0, np.zeros(1), lobe_radius_m=100.0,
                        major_radius_m=300.0)  # fmt: skip
    c, s = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
    cases = [  # (where, course), circle centre, counter-clockwise
        (((300.0, 0.0), math.pi / 2), (200.0, 0.0), True),  # on the lobes: the lobes themselves
        (((-300.0, 0.0), math.pi / 2), (-200.0, 0.0), False),
        # at the crossing, told apart by the course: the next lobe's side, 100 m off the straight
        (((0.0, 0.0), math.pi + math.radians(30.0)), (-100.0 * s, 100.0 * c), False),
        (((0.0, 0.0), -math.radians(30.0)), (100.0 * s, 100.0 * c), True),
    ]
    for (xy, course), centre, ccw in cases:
        got, turn = tangent_circle(eight, np.array(xy), course, 100.0)
        assert np.hypot(*(got - centre)) < 1.0 and turn == ccw, (xy, got, turn)
    # orders: at each vehicle's own place (its report), else at its planned one
    path = LoopPath(*eight.to_path(0.0, 60.0, 25.0, 0.5, np.pi / 2), loop=eight)  # at the crossing
    flying = [(300.0, 0.0, math.pi / 2, 25.0)]
    (mine,) = orders_for(path, 0.0, 1, lookahead_s=10.0, loiter_radius_m=100.0, flying=flying)
    assert (mine.kind, mine.radius_m, mine.altitude_m, mine.ccw) == ("loop", 100.0, 120.0, True)
    assert np.hypot(*(mine.centre_xy - (200.0, 0.0))) < 1.0
    (planned,) = orders_for(path, 0.0, 1, lookahead_s=10.0, loiter_radius_m=100.0)
    course = math.atan2(*path.position(0.1)[0, 1::-1] - path.position(0.0)[0, 1::-1])
    want, ccw = tangent_circle(eight, np.zeros(2), course, 100.0)
    assert np.allclose(planned.centre_xy, want) and planned.ccw == ccw
    # the firmware's commands: ArduPlane's loiter radius and direction, PX4's orbit
    frame = MapFrame(world, "amsl")
    ardu = VehicleState(1, 1, firmware="ardupilot", mode="GUIDED")
    cw = dataclasses.replace(mine, ccw=False)
    (repo,) = commands_for(cw, ardu, frame, change_mode=False)
    assert (repo.name, repo.params[2], repo.params[3]) == ("DO_REPOSITION", 100.0, 0.0)
    (orbit,) = commands_for(mine, VehicleState(2, 1, firmware="px4"), frame, change_mode=True)
    assert (orbit.name, orbit.params[0]) == ("DO_ORBIT", -100.0)


def test_a_racetrack_is_flown_along_the_stadium_by_tangent_circles(world) -> None:
    r = rehearsal(world, 120.0)
    result = r.run(dataclasses.replace(LOOP, duration_s=120.0))
    assert result.run.reason == "duration" and not r.of("refused") and not r.of("safety")
    decisions = r.of("decision")
    assert len(decisions) >= 20 and {d["reference"] for d in decisions} == {"loop"}
    loops = [d["loop"] for d in decisions]  # the target stands still: one stadium throughout
    assert all(loop == loops[0] for loop in loops) and loops[0]["kind"] == "racetrack"
    centre, axis, rho, straight = stadium(world, loops[0])
    assert np.hypot(*(centre - (X0, Y0))) < 0.05 and rho == 100.0  # centred (lon, lat to 1e-7)
    # every order is the loiter circle of the turn radius tangent to the stadium, turning left:
    # with turns of that radius its centre lies on the segment between the turn centres
    orders = [o for d in decisions for o in d["orders"]]
    assert {(o["kind"], o["radius_m"], o["direction"]) for o in orders} == {("loop", 100.0, "ccw")}
    sent = [c for c in r.of("command", command="DO_REPOSITION") if c["purpose"] == "loop"]
    assert len(sent) >= 2 * 90  # re-sent about once a mission second to each vehicle
    for o in orders:
        assert distance_to_core(np.array([o["x"], o["y"]]), centre, axis, straight) < 1.5
    for v, rows in enumerate(result.run.record.positions):
        track = np.array([row[1:3] for row in rows if row[0] >= JOIN_S])
        assert len(track) >= 80, v
        gap = np.abs(distance_to_core(track, centre, axis, straight) - rho)
        assert gap.max() <= FOLLOW_M and gap.mean() <= FOLLOW_M / 2, (v, gap.max(), gap.mean())
        along, across = (track - centre) @ axis, (track - centre) @ np.array([-axis[1], axis[0]])
        # the whole stadium, end to end (+-300 m), not the 150 m circle (+-150 m both ways)
        assert along.min() < -0.5 * straight - rho + FOLLOW_M < 0 < 0.5 * straight + rho - FOLLOW_M
        assert along.max() > 0.5 * straight + rho - FOLLOW_M
        assert np.abs(across).max() <= rho + FOLLOW_M


class Slow:
    """A strategy that takes ``wall_s`` wall seconds more than the one it wraps."""

    def __init__(self, strategy, wall_s: float) -> None:
        self.strategy, self.wall_s = strategy, wall_s

    def replan(self, now):
        time.sleep(self.wall_s)
        return self.strategy.replan(now)


def test_decisions_slower_than_t_opt_are_reported_and_the_loop_keeps_commanding(world) -> None:
    r = rehearsal(world, 60.0)

    def slowed(rig: Rehearsal) -> bool:  # 0.6 wall s = 12 mission s at 20x: past two periods
        if rig.companion is not None and not isinstance(rig.companion.strategy, Slow):
            rig.companion.strategy = Slow(rig.companion.strategy, 0.6)
        return False

    result = r.run(dataclasses.replace(LOOP, duration_s=60.0), stop=slowed)
    starts = [d["t_decided"] for d in r.of("decision")]
    assert len(starts) >= 3
    running = r.companion.decision  # the one the run's end left unfinished, if any
    begun = starts + ([round(running.t_s, 3)] if running is not None else [])
    late = r.of("late")  # each decision ran past the next one's time: said, the first loudly
    assert [e.get("level") for e in late] == ["warning"] + [None] * (len(late) - 1)
    assert "still running" in late[0]["message"] and "skipped" in late[0]["message"]
    assert {e["t_decided"] for e in late} >= set(starts)
    # every decision time after the first decision, up to the last one's start, was decided
    # (one each, late) or listed as skipped, once
    skipped = [t for e in r.of("skipped") for t in e["due_s"]]
    due = set(5.0 * np.arange(math.floor(begun[0] / 5.0) + 1, math.floor(begun[-1] / 5.0) + 1))
    assert skipped and len(skipped) == len(set(skipped)) and set(skipped) <= due
    assert len(skipped) + len(begun) - 1 == len(due)
    counts = result.run.figures["counts"]
    assert counts["skipped_decisions"] == len(skipped) and counts["late_decisions"] == len(late)
    assert "late" in r.companion.status()[0] and "skipped" in r.companion.status()[0]
    # while a decision ran, the loop kept commanding the loop flown and reading the ACKs
    ends = [e["t"] for e in r.of("decision")]
    for begin, end in zip(starts[1:], ends[1:], strict=True):
        window = [c for c in r.of("command", purpose="loop") if begin < c["t"] < end]
        acks = [a for a in r.of("ack", result="ACCEPTED") if begin < a["t"] < end]
        assert len(window) >= 2 * 8 and acks, (begin, end)  # 12 s at 1 Hz, two vehicles


def test_cli_shape_options_warning_and_wind_error(tmp_path) -> None:
    city = write_box_city(tmp_path, np.array([[-400.0, -400.0, -360.0, -360.0, 20.0]]),
                          out_crs="EPSG:4326")  # fmt: skip
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a vehicle that never answers
    peer.bind(("127.0.0.1", 0))
    try:
        common = ["track", "--buildings", str(city), "--vehicle",
                  f"udpout:127.0.0.1:{peer.getsockname()[1]}", "--target-source",
                  "udp:127.0.0.1:0", "--duration", "2", "--speedup", "50",
                  "--alt-frame", "relative"]  # fmt: skip
        runner = CliRunner()
        res = runner.invoke(cli, [*common, "--shape", "ellipse", "--strategy", "horizon"],
                            catch_exceptions=False)  # fmt: skip
        assert res.exit_code == 0, res.output
        assert res.stderr.splitlines() == [
            "geotrack: warning: shape 'ellipse' applies to centred, paper and global only, "
            "not to horizon (they choose their own references)"
        ]
        res = runner.invoke(cli, [*common, "--shape", "ellipse", "--strategy", "centred"],
                            catch_exceptions=False)  # fmt: skip
        assert res.exit_code == 0 and res.stderr == "", res.stderr
        res = runner.invoke(cli, [*common, "--shape", "racetrack", "--strategy", "global",
                                  "--wind", "6,0"], catch_exceptions=False)  # fmt: skip
        assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.stderr
        assert "wind 6.0 m/s: a loiter shape is flown at one ground speed" in res.stderr
    finally:
        peer.close()
