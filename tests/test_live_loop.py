"""``geotrack track``'s loop on loopback: simulated vehicles and a target stream in threads, the
companion in the test's thread (:class:`geotrack.live.rehearsal.Rehearsal`).

Each test flies a short mission at 20x on a small box city (flat ground, known
everywhere) with the ``centred`` strategy (instant decisions): the orbit centred
on the target, radius 150 m, 120 m up. They check what the issue asks of the
loop: a vehicle that refuses, one that never answers, a link that drops and
returns, malformed packets and reports, a target stream that stops, the
take-control rule and the pilot's take-over, the safety checks, Ctrl-C.
"""

from __future__ import annotations

import dataclasses
import json
import threading
import time

import numpy as np
import pytest
import shapely
from conftest import DEFAULT_ORIGIN, box_world
from pymavlink import mavutil

from geotrack.closedloop import SimConfig
from geotrack.config import PlanConfig
from geotrack.io.tracks import TargetTrack
from geotrack.live.clock import MissionClock
from geotrack.live.companion import TrackConfig, run_track
from geotrack.live.link import mavlink
from geotrack.live.rehearsal import Rehearsal as Rig
from geotrack.live.rehearsal import vehicles_on_orbit
from geotrack.live.sim_vehicle import VehicleSetup
from geotrack.live.targets import parse_source

pytestmark = pytest.mark.timeout(120)

X0, Y0 = DEFAULT_ORIGIN
CONFIG = PlanConfig(n_uavs=2, radius_m=150.0, altitude_m=120.0, seed=0)
SIM = SimConfig(duration_s=600.0)
FAST = TrackConfig(
    strategy="centred", ack_timeout_s=0.3, retries=2, link_timeout_s=1.0, source_timeout_s=0.5
)


@pytest.fixture(scope="module")
def world():
    # two low blocks well inside a map of +-2 km: every orbit of the tests clears them
    return box_world(
        [
            (-400, -400, -360, -360, 20.0),
            (380, 380, 420, 420, 20.0),
            (-2000, -2000, -1990, -1990, 5.0),
            (1990, 1990, 2000, 2000, 5.0),
        ]
    )


def straight_track(velocity: tuple[float, float], duration_s: float) -> TargetTrack:
    """A target driving from the map's centre in a straight line (m/s)."""
    return TargetTrack(
        np.array([0.0, duration_s]),
        np.array([[X0, Y0], [X0 + velocity[0] * duration_s, Y0 + velocity[1] * duration_s]]),
    )


def rig(world, duration_s: float = 60.0, velocity=(2.0, 1.0), **options) -> Rig:
    """A rehearsal at 20x: the vehicles on the centred orbit (``setups`` replaces some)."""
    track = straight_track(velocity, duration_s + 30.0)
    setups = vehicles_on_orbit(world, track, CONFIG, SIM)
    for name, setup in options.pop("setups", {}).items():
        setups[int(name[3:]) - 1] = setup
    return Rig(world, CONFIG, SIM, setups, track, speedup=20.0, **options)


def test_every_vehicle_is_commanded_onto_the_target_and_acknowledges(world) -> None:
    r = rig(world)
    result = r.run(dataclasses.replace(FAST, duration_s=30.0))
    assert result.run.reason == "duration"
    decisions = r.of("decision")
    # every 5 s from t = 0; on a busy machine a time the previous decision ran past is
    # reported as skipped, not lost
    skipped = [t for e in r.of("skipped") for t in e["due_s"]]
    assert len(decisions) >= 3 and len(decisions) + len(skipped) >= 5
    for uav in ("uav1", "uav2"):
        cmds = r.of("command", vehicle=uav, command="DO_REPOSITION")
        assert len(cmds) >= len(decisions) - 1
        acks = r.of("ack", vehicle=uav, command="DO_REPOSITION")
        assert acks and all(a["result"] == "ACCEPTED" for a in acks)
        roi = r.of("command", vehicle=uav, command="DO_SET_ROI_LOCATION")
        assert roi and r.of("ack", vehicle=uav, command="DO_SET_ROI_LOCATION")
    # the last orbit is centred on the last observed position, the ROI on the target
    last = decisions[-1]
    assert last["orders"][0]["lon"] == pytest.approx(last["observed"][0], abs=1e-7)
    assert not r.of("refused") and not r.of("malformed")
    for v in r.vehicles:  # flying the commanded loiter, counter-clockwise at 150 m, 120 m up
        assert v.mode == "GUIDED" and v.loiter.ccw and v.loiter.radius_m == 150.0
        assert v.loiter.altitude_m == pytest.approx(120.0)
    live = result.metrics["live"]
    assert live["latency_s"]["n"] >= 5 and live["commands"] == len(r.of("command"))


def test_a_vehicle_that_refuses_is_one_warning_and_keeps_its_previous_command(world) -> None:
    def fenced(base: VehicleSetup) -> VehicleSetup:  # its fence: 50 m around a home 1 km away
        return dataclasses.replace(
            base, home=(*_lonlat(world, X0 + 1000, Y0), 0.0), fence_radius_m=50.0
        )

    probe = rig(world)
    r = rig(world, setups={"uav2": fenced(probe.setups[1])})
    initial = r.setups[1].loiter_at
    r.run(dataclasses.replace(FAST, duration_s=25.0))
    refused = r.of("refused", vehicle="uav2")
    assert len(refused) == 1 and refused[0]["result"] == "DENIED"
    assert "uav2: DO_REPOSITION DENIED" in refused[0]["message"]
    assert len(r.of("ack", vehicle="uav2", command="DO_REPOSITION", result="DENIED")) >= 4
    assert r.of("ack", vehicle="uav1", command="DO_REPOSITION", result="ACCEPTED")
    lon, lat = r.vehicles[1].lonlat(*r.vehicles[1].loiter.centre_xy)
    assert (lon, lat) == pytest.approx(initial, abs=1e-6)  # still its first loiter


def test_a_vehicle_that_never_acknowledges_ends_as_no_ack_after_the_retries(
    world, tmp_path
) -> None:
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=9, source_component=1)
    address = f"udpout:127.0.0.1:{conn.port.getsockname()[1]}"
    stop = threading.Event()

    def mute_vehicle() -> None:  # a vehicle that reports but never answers
        lon, lat = _lonlat(world, X0 + 150, Y0)
        while not stop.is_set():
            conn.mav.heartbeat_send(1, 3, 0x99, 15, 4)
            conn.mav.global_position_int_send(
                0, int(lat * 1e7), int(lon * 1e7), 120000, 0, 0, 2500, 0, 0
            )
            while conn.recv_msg() is not None:  # learns the ground station, drops its commands
                pass
            time.sleep(0.02)

    # the target replayed from a file: standing at the map's centre for 40 s
    (lon, lat) = _lonlat(world, X0, Y0)
    track = tmp_path / "still.geojson"
    line = {"type": "LineString", "coordinates": [[lon, lat], [lon, lat + 1e-6]]}
    feature = {"type": "Feature", "geometry": line, "properties": {"times_s": [0.0, 40.0]}}
    track.write_text(json.dumps(feature))
    events: list = []
    thread = threading.Thread(target=mute_vehicle, daemon=True)
    thread.start()
    try:
        result = run_track(
            world,
            dataclasses.replace(CONFIG, n_uavs=1),
            SIM,
            dataclasses.replace(FAST, duration_s=20.0),
            [address],
            parse_source(f"file:{track}"),
            MissionClock(20.0),
            listeners=[events.append],
        )
    finally:
        stop.set()
        thread.join(5)
        conn.close()
    assert result.run.reason == "duration"
    no_ack = [e for e in events if e["event"] == "ack" and e["result"] == "NO_ACK"]
    assert no_ack and all(e["attempts"] == 3 for e in no_ack)  # sent once, then 2 retries
    warned = [e for e in events if e["event"] == "refused"]
    assert warned and [w["result"] for w in warned] == ["NO_ACK"] * len(warned)
    assert result.run.figures["counts"]["resent"] >= 2 * len(no_ack)


def test_a_link_that_drops_is_reported_and_used_again_when_it_returns(world) -> None:
    probe = rig(world)
    dropout = dataclasses.replace(probe.setups[0], blackouts=((10.0, 30.0),))  # 1.5 s at 20x
    r = rig(world, setups={"uav1": dropout})
    r.run(dataclasses.replace(FAST, duration_s=70.0))
    lost, back = r.of("link_lost", vehicle="uav1"), r.of("link_restored", vehicle="uav1")
    assert len(lost) == 1 and len(back) == 1 and 10.0 < lost[0]["t"] < back[0]["t"]
    assert "uav1: link lost" in lost[0]["message"]
    cmds = [e["t"] for e in r.of("command", vehicle="uav1", command="DO_REPOSITION")]
    assert not [t for t in cmds if lost[0]["t"] < t < back[0]["t"]]  # nothing sent meanwhile
    assert [t for t in cmds if t > back[0]["t"]]  # commanded again
    assert not r.of("link_lost", vehicle="uav2")


def test_malformed_frames_and_reports_never_stop_the_loop(world) -> None:
    r = rig(world)

    def noise(rig_: Rig) -> None:
        while rig_.companion is None:
            time.sleep(0.01)
        jsock = __import__("socket").socket(2, 2)
        port = int(rig_.companion.source.address.rsplit(":", 1)[1])
        garbage = [b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00junk!!", b"hello", bytes(range(256))]
        other = mavlink.MAVLink(None, srcSystem=99, srcComponent=1)
        strays = [other.heartbeat_encode(6, 8, 0, 0, 4), other.command_ack_encode(192, 0)]
        for k in range(20):
            for v in rig_.vehicles:  # strangers' messages, then raw bytes, on the vehicles' links
                for m in strays if k < 10 else []:
                    v.links[0].conn.write(m.pack(other))
                for g in garbage if k >= 10 else []:
                    v.links[0].conn.write(g)
            for line in (b"{oops", b'{"t": 1, "lon": 999, "lat": 0}', b'{"t": 1}'):
                jsock.sendto(line, ("127.0.0.1", port))
            time.sleep(0.01)
        jsock.close()

    result = r.run(dataclasses.replace(FAST, duration_s=30.0), during=noise)
    assert result.run.reason == "duration"
    assert result.run.figures["counts"]["malformed"] >= 60
    assert len([e for e in r.of("malformed") if e.get("level") == "warning"]) == 3
    assert sum(s.link.bad for s in r.companion.slots) >= 10
    assert result.run.figures["counts"]["other_messages"] >= 20
    assert len(r.of("decision")) >= 5 and r.of("ack", result="ACCEPTED")


def test_a_target_stream_that_stops_makes_the_fleet_hold_on_its_last_position(world) -> None:
    r = rig(world, target_until_s=20.0)
    loop = dataclasses.replace(FAST, duration_s=50.0, max_lost_s=10.0, lost="hold")
    r.run(loop)
    silent = r.of("source_silent")
    assert len(silent) == 1 and "target source silent" in silent[0]["message"]
    last_fix = r.of("fix")[-1]
    assert 18.0 <= last_fix["t_fix"] <= 20.5  # the stream stopped at 20 s
    lost = r.of("target_lost")  # max_lost_s after the last fix, not before
    assert len(lost) == 1 and lost[0]["policy"] == "hold"
    assert last_fix["t_fix"] + 10.0 < lost[0]["t"] < last_fix["t_fix"] + 15.0  # 0.25 s wall
    holds = r.of("decision", how="hold")
    assert holds and all(d["t"] >= lost[0]["t"] for d in holds)
    for d in holds:  # centred on the last observed position
        assert (d["orders"][0]["lon"], d["orders"][0]["lat"]) == pytest.approx(
            (last_fix["lon"], last_fix["lat"]), abs=1e-7
        )


def test_take_control_and_the_pilots_take_over(world) -> None:
    probe = rig(world)
    in_auto = dataclasses.replace(probe.setups[0], mode="AUTO")
    r = rig(world, setups={"uav1": in_auto})
    r.run(dataclasses.replace(FAST, duration_s=15.0))
    assert not r.of("command", vehicle="uav1", command="DO_REPOSITION")
    (warning,) = r.of("control", vehicle="uav1")
    assert "uav1: in AUTO: not commanded (--take-control" in warning["message"]
    assert r.vehicles[0].mode == "AUTO" and r.vehicles[1].mode == "GUIDED"

    taken = rig(world, setups={"uav1": in_auto})

    def pilot(rig_: Rig) -> None:  # the pilot switches uav1 to MANUAL once geotrack flies it
        while not (rig_.vehicles and rig_.vehicles[0].mode == "GUIDED"):
            time.sleep(0.01)
        time.sleep(0.3)
        address = rig_.vehicles[0].links[0].address.split(":", 1)[1]
        gcs = mavutil.mavlink_connection(
            f"udpout:{address}", source_system=255, source_component=190
        )
        gcs.mav.command_long_send(1, 1, 176, 0, 1, 0, 0, 0, 0, 0, 0)  # DO_SET_MODE MANUAL
        time.sleep(0.2)
        gcs.close()

    taken.run(dataclasses.replace(FAST, duration_s=40.0, take_control=True), during=pilot)
    first = taken.of("command", vehicle="uav1", command="DO_REPOSITION")[0]
    assert first["params"][1] == 1.0  # out of AUTO with the change-mode flag
    (released,) = taken.of("control", vehicle="uav1")
    assert "switched to MANUAL (not by geotrack): no longer commanded" in released["message"]
    later = [e for e in taken.of("command", vehicle="uav1") if e["t"] > released["t"]]
    assert not later and taken.vehicles[0].mode == "MANUAL"


def test_nothing_is_sent_into_a_no_fly_zone_or_out_of_the_coverage(world) -> None:
    zone = shapely.box(X0 - 50, Y0 + 100, X0 + 50, Y0 + 200)  # across the northern arc
    r = rig(world)
    r.plan_config = dataclasses.replace(CONFIG, no_fly=(zone,))
    r.run(dataclasses.replace(FAST, duration_s=12.0))
    assert not r.of("command", command="DO_REPOSITION")
    reasons = {e["reason"] for e in r.of("safety")}
    assert reasons == {"crosses a no-fly zone"}
    assert len([e for e in r.of("safety") if e.get("level")]) == 2  # once per vehicle
    small = box_world(
        [(-30, -30, -20, -20, 5.0)], coverage=shapely.box(X0 - 100, Y0 - 100, X0 + 100, Y0 + 100)
    )
    r2 = rig(small)
    r2.run(dataclasses.replace(FAST, duration_s=8.0))
    assert {e["reason"] for e in r2.of("safety")} == {
        "leaves the map's coverage (obstacles unknown there)"
    }


@pytest.mark.parametrize("on_exit", ["loiter", "rtl"])
def test_ctrl_c_leaves_each_vehicle_loitering_or_returning(world, on_exit: str) -> None:
    r = rig(world)

    def ctrl_c_after_10_s(rig_: Rig) -> bool:
        if rig_.companion is not None and rig_.companion.clock.now() > 10.0:
            raise KeyboardInterrupt
        return False

    result = r.run(dataclasses.replace(FAST, on_exit=on_exit), stop=ctrl_c_after_10_s)
    assert result.run.reason == "interrupted"
    assert [(e["vehicle"], e["action"], e["result"]) for e in result.run.exit] == [
        ("uav1", on_exit, "ACCEPTED"),
        ("uav2", on_exit, "ACCEPTED"),
    ]
    exits = r.of("command", purpose="exit")
    want = "DO_REPOSITION" if on_exit == "loiter" else "NAV_RETURN_TO_LAUNCH"
    assert [e["command"] for e in exits] == [want, want]
    stop = r.of("stop")[0]
    assert stop["reason"] == "interrupted"
    modes = [v.mode for v in r.vehicles]
    assert modes == (["GUIDED", "GUIDED"] if on_exit == "loiter" else ["RTL", "RTL"])
    if on_exit == "loiter":  # at the last point it was sent
        last = r.of("decision")[-1]["orders"][0]
        for v in r.vehicles:
            assert v.lonlat(*v.loiter.centre_xy) == pytest.approx(
                (last["lon"], last["lat"]), abs=1e-6
            )


def _lonlat(world, x: float, y: float) -> tuple[float, float]:
    lon, lat = world.to_lonlat(float(x), float(y))
    return float(lon), float(lat)
