"""Target fixes: the UDP JSON lines (README), FOLLOW_TARGET and GLOBAL_POSITION_INT, senders'
clocks; a malformed report is a counted reason, never an exception."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
from pymavlink import mavutil

from geotrack.live.clock import ClockAlignment, MissionClock
from geotrack.live.link import Link, mavlink
from geotrack.live.targets import (
    Malformed,
    MavlinkTargetSource,
    TargetFix,
    UdpJsonSource,
    fix_json,
    parse_fix,
    parse_source,
)

pytestmark = pytest.mark.timeout(30)


@pytest.mark.parametrize(
    "line, why",
    [
        (b"not json at all", "not JSON"),
        (b"[1, 2]", "not a JSON object"),
        (b'{"lon": 1, "lat": 2}', "t is missing"),
        (b'{"t": 1, "lon": "1", "lat": 2}', "lon is missing or not a number"),
        (b'{"t": NaN, "lon": 1, "lat": 2}', "t is not finite"),
        (b'{"t": 1, "lon": 1, "lat": 91}', "lat 91 is outside [-90, 90]"),
        (b'{"t": 1, "lon": 1, "lat": 2, "seen": "yes"}', "seen is not true or false"),
        (b'{"t": 1, "lon": 1, "lat": 2, "alt_m": Infinity}', "alt_m is not finite"),
        (b"\xff\xfe\x00", "not JSON"),
    ],
)
def test_malformed_json_reports_say_why(line: bytes, why: str) -> None:
    with pytest.raises(Malformed, match=why.replace("[", r"\[")):
        parse_fix(line)


def test_json_fix_round_trip_and_defaults() -> None:
    fix = parse_fix(b'{"t": 1700000000.25, "lon": -119.05, "lat": 40.85}')
    assert fix == TargetFix(1700000000.25, -119.05, 40.85, None, True, True)
    both = TargetFix(12.5, 2.0, 3.0, 1201.5, False)
    assert parse_fix(fix_json(both)) == both


def test_udp_source_reads_lines_and_datagrams_and_keeps_going_after_garbage() -> None:
    source = UdpJsonSource("127.0.0.1", 0)
    host, port = source.address.split(":")[1:]
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        out.sendto(
            b'{"t": 1, "lon": 1, "lat": 2}\n{"t": 2, "lon": 1.5, "lat": 2, "seen": false}\n',
            (host, int(port)),
        )
        out.sendto(b"\x00\x01garbage", (host, int(port)))
        out.sendto(b'{"t": 3, "lon": 2, "lat": 2}', (host, int(port)))
        got: list = []
        end = time.monotonic() + 5
        while len(got) < 4 and time.monotonic() < end:
            got += source.poll()
            time.sleep(0.01)
    finally:
        out.close()
        source.close()
    assert [type(g).__name__ for g in got] == ["TargetFix", "TargetFix", "Malformed", "TargetFix"]
    assert [g.t_s for g in got if isinstance(g, TargetFix)] == [1.0, 2.0, 3.0]
    assert got[1].seen is False


def test_follow_target_and_global_position_int_of_a_tracker() -> None:
    rx = Link("udpin:127.0.0.1:0", source_system=254, source_component=191)
    tx = mavutil.mavlink_connection(
        "udpout:" + rx.address.split(":", 1)[1], source_system=42, source_component=1
    )
    source = MavlinkTargetSource(42, rx)
    try:
        args = ([0.0] * 3, [0.0] * 3, [1.0, 0, 0, 0], [0.0] * 3, [0.0] * 3, 0)
        tx.mav.follow_target_send(12_500, 1, 408512345, -1190498765, 1201.5, *args)
        tx.mav.follow_target_send(13_000, 0, 0, 0, 0.0, *args)  # no position
        tx.mav.global_position_int_send(14_000, 408500000, -1190500000, 1199000, 0, 0, 0, 0, 0)
        got: list = []
        end = time.monotonic() + 5
        while len(got) < 3 and time.monotonic() < end:
            got += source.poll()
            time.sleep(0.01)
    finally:
        source.close()
        tx.close()
    first, second, third = got
    assert first == TargetFix(12.5, -119.0498765, 40.8512345, 1201.5, True, unix=False)
    assert isinstance(second, Malformed)
    assert (third.t_s, third.lon_deg, third.lat_deg, third.alt_m) == (14.0, -119.05, 40.85, 1199.0)
    # another system's FOLLOW_TARGET is not the target's
    other = mavlink.MAVLink(None, srcSystem=43, srcComponent=1)
    msg = other.follow_target_encode(1, 1, 1, 1, 0.0, *args)
    msg.pack(other)
    assert not MavlinkTargetSource(42).take(mavlink.MAVLink(None).decode(msg.get_msgbuf()))


def test_sources_by_name() -> None:
    assert parse_source("udp:0.0.0.0:14570").port == 14570
    spec = parse_source("mavlink:42@udpin:127.0.0.1:14560")
    assert (spec.kind, spec.sysid, spec.connection) == ("mavlink", 42, "udpin:127.0.0.1:14560")
    assert parse_source("file:track.gpx").path == "track.gpx"
    for bad in ("udp:nowhere", "mavlink:0", "tcp:1.2.3.4:5", "file:"):
        with pytest.raises(ValueError, match="--target-source"):
            parse_source(bad)


def test_a_senders_clock_is_aligned_by_its_least_delayed_report() -> None:
    clock = MissionClock(10.0, start_unix=1_000.0)
    align = ClockAlignment()
    # UNIX stamps at mission 0, 5 and 10 s (10x: 0.5 s of wall clock apart), late by 2, 0.5, 1 s
    arrivals = [(1000.0, 2.0), (1000.5, 5.5), (1001.0, 11.0)]
    mapped = [align.to_mission(clock.at(unix), received) for unix, received in arrivals]
    assert mapped == [2.0, 5.5, 10.5]  # from the 2nd on, all by the 0.5 s delay
    assert math.isclose(align.offset_s, 0.5)


def test_sim_target_flags_a_fix_by_the_sensor_test_and_streams_follow_target() -> None:
    from conftest import DEFAULT_ORIGIN, box_world

    from geotrack.io.tracks import TargetTrack
    from geotrack.live.sim_target import FollowTargetSink, SimTarget
    from geotrack.live.vehicles import VehicleState
    from geotrack.sensor import Sensor

    x0, y0 = DEFAULT_ORIGIN
    world = box_world([(100, -50, 120, 50, 60.0)])  # a 60 m wall 100 m east of the target
    track = TargetTrack(np.array([0.0, 100.0]), np.array([[x0, y0], [x0, y0 + 100.0]]))
    rx = Link("udpin:127.0.0.1:0", source_system=254, source_component=191)
    tx = Link("udpout:" + rx.address.split(":", 1)[1], source_system=200, source_component=1)
    sink = FollowTargetSink(tx)
    target = SimTarget(track, world, MissionClock(1.0), sink, unseen="drop", watch=[tx],
                       sensor=Sensor(400.0))  # fmt: skip

    def uav_at(dx: float, dy: float, height: float) -> None:
        lon, lat = world.to_lonlat(x0 + dx, y0 + dy)
        state = VehicleState(1, 1, firmware="ardupilot", positions=1, lat_deg=float(lat),
                             lon_deg=float(lon), alt_amsl_m=height)  # fmt: skip
        target.uavs = {(0, 1): state}

    uav_at(-200.0, 0.0, 100.0)  # 224 m away, clear: seen
    assert target.fix_at(0.0).seen
    uav_at(-450.0, 0.0, 100.0)  # 461 m: beyond the 400 m sensor
    assert not target.fix_at(0.0).seen
    uav_at(300.0, 0.0, 30.0)  # behind the wall, below its top: blocked
    assert not target.fix_at(0.0).seen
    uav_at(0.0, 0.0, 100.0)
    fix = target.fix_at(50.0)
    assert fix.seen and (fix.lon_deg, fix.lat_deg) == pytest.approx(world.to_lonlat(x0, y0 + 50))
    sink.send(fix, 50.0)
    source = MavlinkTargetSource(200, rx)
    got: list = []
    end = time.monotonic() + 5
    while not got and time.monotonic() < end:
        got += source.poll()
        time.sleep(0.01)
    source.close()
    sink.close()
    assert got[0].t_s == 50.0 and got[0].lat_deg == pytest.approx(fix.lat_deg, abs=1e-7)
    assert got[0].alt_m == pytest.approx(fix.alt_m, abs=1e-3)  # float32 on the wire
