"""``sim-vehicle``: the project's flight model behind ArduPlane's and PX4's MAVLink interface.

A plain pymavlink client (not geotrack's link) talks to a simulated vehicle on an
ephemeral loopback port and checks its answers against the autopilots' documented
rules (ArduPlane: DO_REPOSITION FAILED unless GUIDED or the change-mode flag,
DENIED outside the fence; PX4: UNSUPPORTED without exactly the change-mode flag,
DO_ORBIT's radius sign, a point outside the geofence acknowledged but not flown);
the loiter geometry is checked with pyproj's geodesic distances.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from pymavlink import mavutil
from pyproj import Geod

from geotrack.live.clock import MissionClock
from geotrack.live.link import Link, mavlink
from geotrack.live.sim_vehicle import Loiter, SimVehicle, VehicleSetup

pytestmark = pytest.mark.timeout(60)
GEOD = Geod(ellps="WGS84")
START = (-119.05, 40.85)


class Client:
    """A ground station: a raw pymavlink udpout connection to the vehicle."""

    def __init__(self, address: str) -> None:
        self.conn = mavutil.mavlink_connection(
            "udpout:" + address.split(":", 1)[1], source_system=255, source_component=190
        )
        self.seen: list = []

    def drain(self, seconds: float) -> list:
        end, got = time.monotonic() + seconds, []
        while time.monotonic() < end:
            msg = self.conn.recv_msg()
            if msg is None:
                time.sleep(0.002)
            else:
                got.append(msg)
        self.seen += got
        return got

    def command(
        self,
        kind: str,
        command: int,
        params: tuple,
        lat=40.851,
        lon=-119.05,
        alt=1400.0,
        frame=5,
        target=1,
    ) -> int:
        """Send one command; its COMMAND_ACK's result."""
        mav = self.conn.mav
        if kind == "int":
            mav.command_int_send(
                target, 1, frame, command, 0, 0, *params, int(lat * 1e7), int(lon * 1e7), alt
            )
        else:
            mav.command_long_send(target, 1, command, 0, *params, lat, lon, alt)
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            for msg in self.drain(0.01):
                if msg.get_type() == "COMMAND_ACK" and msg.command == command:
                    assert (msg.target_system, msg.target_component) == (255, 190)
                    return int(msg.result)
        raise AssertionError(f"no COMMAND_ACK for {command}")

    def last(self, kind: str):
        msgs = [m for m in self.seen if m.get_type() == kind]
        return msgs[-1] if msgs else None


def running(setup: VehicleSetup, speedup: float = 20.0) -> Iterator[tuple[SimVehicle, Client]]:
    link = Link("udpin:127.0.0.1:0", source_system=setup.sysid, source_component=1)
    vehicle = SimVehicle(setup, [link], MissionClock(speedup))
    stop = threading.Event()
    thread = threading.Thread(target=vehicle.run, kwargs={"stop": stop.is_set}, daemon=True)
    thread.start()
    client = Client(link.address)
    client.conn.mav.heartbeat_send(6, 8, 0, 0, 4)  # a udpin port learns its peer from a packet
    try:
        client.drain(0.3)
        yield vehicle, client
    finally:
        stop.set()
        thread.join(5)
        link.close()
        assert not thread.is_alive()


@pytest.fixture
def ardupilot() -> Iterator[tuple[SimVehicle, Client]]:
    yield from running(
        VehicleSetup("ardupilot", START, 1400.0, 90.0, mode="LOITER", fence_radius_m=2000.0)
    )


@pytest.fixture
def px4() -> Iterator[tuple[SimVehicle, Client]]:
    yield from running(
        VehicleSetup(
            "px4", START, 1400.0, 90.0, mode="LOITER", sysid=3, fence_radius_m=2000.0, mount=False
        )
    )


def test_ardupilot_heartbeat_telemetry_and_the_reposition_rules(ardupilot) -> None:
    vehicle, gs = ardupilot
    hb = gs.last("HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.custom_mode) == (1, 3, 12)  # fixed wing, ArduPilot, LOITER
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert {"GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD"} <= {m.get_type() for m in gs.seen}
    int_, long_ = "int", "long"
    # not GUIDED and no change-mode flag: FAILED, and the mode stays
    assert gs.command(int_, 192, (-1, 0, 150, 1)) == mavlink.MAV_RESULT_FAILED
    assert vehicle.mode == "LOITER"
    assert gs.command(int_, 192, (-1, 1, 150, 1), frame=10) == mavlink.MAV_RESULT_DENIED
    assert gs.command(int_, 192, (-1, 1, 150, 1), lat=40.9) == mavlink.MAV_RESULT_DENIED  # fence
    assert gs.command(int_, 192, (-1, 1, 150, 1)) == mavlink.MAV_RESULT_ACCEPTED
    gs.drain(0.2)
    assert gs.last("HEARTBEAT").custom_mode == 15  # GUIDED
    assert (vehicle.loiter.radius_m, vehicle.loiter.ccw, vehicle.loiter.altitude_m) == (
        150.0,
        True,
        1400.0,
    )
    # in GUIDED a reposition needs no flag; relative frame: + home altitude (0 m here)
    assert gs.command(int_, 192, (-1, 0, 120, 0), frame=6, alt=130.0) == 0
    assert (vehicle.loiter.radius_m, vehicle.loiter.ccw, vehicle.loiter.altitude_m) == (
        120.0,
        False,
        130.0,
    )
    assert gs.command(int_, 195, (0, 0, 0, 0)) == mavlink.MAV_RESULT_ACCEPTED  # ROI: a mount
    assert gs.command(int_, 34, (-150, math.nan, 3, 0)) == mavlink.MAV_RESULT_UNSUPPORTED
    assert gs.command(long_, 512, (242, 0, 0, 0)) == mavlink.MAV_RESULT_ACCEPTED
    gs.drain(0.1)
    home = gs.last("HOME_POSITION")
    assert (home.latitude, home.longitude, home.altitude) == (408500000, -1190500000, 0)
    assert gs.command(long_, 20, (0, 0, 0, 0)) == mavlink.MAV_RESULT_ACCEPTED
    gs.drain(0.2)
    assert gs.last("HEARTBEAT").custom_mode == 11  # RTL


def test_px4_reposition_orbit_and_geofence(px4) -> None:
    vehicle, gs = px4
    assert gs.last("HEARTBEAT").autopilot == mavlink.MAV_AUTOPILOT_PX4
    # DO_REPOSITION without exactly the change-mode flag is UNSUPPORTED
    assert gs.command("int", 192, (-1, 0, 0, math.nan), target=3) == 3
    assert gs.command("int", 192, (-1, 3, 0, math.nan), target=3) == 3
    # the altitude of a COMMAND_INT is AMSL whatever its frame
    assert gs.command("int", 192, (-1, 1, 0, math.nan), frame=6, alt=1350.0, target=3) == 0
    assert vehicle.mode == "LOITER" and vehicle.loiter.altitude_m == 1350.0
    assert gs.command("int", 34, (-130.0, math.nan, 3, 0), target=3) == 0
    assert (vehicle.loiter.radius_m, vehicle.loiter.ccw) == (130.0, True)
    before = vehicle.loiter
    assert gs.command("int", 34, (130.0, math.nan, 3, 0), lat=41.0, target=3) == 0
    assert vehicle.loiter is before  # outside the geofence: acknowledged, not flown
    gs.drain(0.1)
    texts = [m.text for m in gs.seen if m.get_type() == "STATUSTEXT"]
    assert "Orbit is outside geofence" in texts
    assert gs.command("int", 195, (0, 0, 0, 0), target=3) == mavlink.MAV_RESULT_UNSUPPORTED
    hb = gs.last("HEARTBEAT")
    assert (hb.custom_mode >> 16 & 0xFF, hb.custom_mode >> 24) == (4, 3)  # AUTO / LOITER


@pytest.mark.parametrize(
    "ccw, wind, tolerance_m",
    # In a 6.7 m/s wind the turn rate (25 m/s / 100 m) saturates where the wind carries the
    # aircraft outward: the circle bulges there by a few metres.
    [
        (True, (0.0, 0.0), 0.5),
        (False, (0.0, 0.0), 0.5),
        (True, (6.0, -3.0), 10.0),
        (False, (6.0, -3.0), 10.0),
    ],
)
def test_a_loiter_is_flown_at_its_radius_in_its_direction(
    ccw: bool, wind: tuple[float, float], tolerance_m: float
) -> None:
    setup = VehicleSetup("ardupilot", START, 1400.0, 90.0, mode="GUIDED", wind_xy=wind)
    vehicle = SimVehicle(setup, [], MissionClock(1.0))
    lon, lat = -119.05, 40.852
    vehicle.set_loiter(0.0, Loiter(vehicle.xy(lon, lat), 150.0, 1420.0, ccw))
    times = np.arange(60.0, 120.0, 0.5)
    pts = [vehicle.lonlat(*vehicle.state_at(t).xyz[0, :2]) for t in times]
    az, _, dist = GEOD.inv(
        np.full(len(pts), lon), np.full(len(pts), lat), [p[0] for p in pts], [p[1] for p in pts]
    )
    assert np.abs(np.asarray(dist) - 150.0).max() < tolerance_m
    turned = np.diff(np.unwrap(np.radians(az)))  # azimuths grow clockwise
    assert (turned < 0).all() if ccw else (turned > 0).all()
    assert vehicle.state_at(119.0).xyz[0, 2] == pytest.approx(1420.0, abs=0.5)


def test_a_blackout_is_silent_both_ways() -> None:
    # 30 mission s without traffic from t = 2 s (3 wall s at 10x); looked at from t = 6 to 26 s
    setup = VehicleSetup("ardupilot", START, 1400.0, mode="LOITER", blackouts=((2.0, 30.0),))
    for vehicle, gs in running(setup, speedup=10.0):
        while vehicle.clock.now() < 6.0:
            gs.drain(0.02)
        gs.conn.mav.command_int_send(1, 1, 5, 192, 0, 0, -1, 1, 150, 1, 408510000,
                                     -1190500000, 1400.0)  # fmt: skip
        heard = []
        while vehicle.clock.now() < 26.0:
            heard += gs.drain(0.05)
        assert not heard and vehicle.mode == "LOITER"  # nothing sent, the command unheard
        while vehicle.clock.now() < 33.0:
            time.sleep(0.02)
        assert [m for m in gs.drain(0.3) if m.get_type() == "HEARTBEAT"]
        assert gs.command("int", 192, (-1, 1, 150, 1)) == mavlink.MAV_RESULT_ACCEPTED
