"""The commands ``geotrack track`` sends, as ArduPlane and PX4 document them (docs/live.md).

Every command is packed by pymavlink and decoded again by a fresh MAVLink 2
parser (what an autopilot receives), and its fields are compared with the
documented meaning written out by hand: MAV_CMD_DO_REPOSITION = 192 (param2 bit 1
the change-mode flag, param3 the loiter radius, param4 0 clockwise / non-zero
counter-clockwise), MAV_CMD_DO_ORBIT = 34 (param1 radius, negative
counter-clockwise), MAV_CMD_DO_SET_ROI_LOCATION = 195, MAV_FRAME_GLOBAL_INT = 5
(AMSL), MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6 (above home), latitude and
longitude in degE7.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from geotrack.closedloop.references import FlightPath
from geotrack.live.commands import (
    ardupilot_reposition,
    px4_orbit,
    px4_reposition,
    request_message,
    return_to_launch,
    roi_location,
)
from geotrack.live.frames import MapFrame
from geotrack.live.link import mavlink
from geotrack.live.orders import Order, commands_for, orders_for
from geotrack.live.vehicles import VehicleState
from geotrack.orbit import Orbit


def on_the_wire(command, target=(7, 1)):
    """The command as an autopilot decodes it: packed by pymavlink, parsed by a new parser."""
    sender = mavlink.MAVLink(None, srcSystem=254, srcComponent=191)
    frame = command.message(sender, *target).pack(sender)
    assert frame[0] == 0xFD  # MAVLink 2
    return mavlink.MAVLink(None).decode(bytearray(frame))


def test_ardupilot_reposition_loiter_radius_direction_and_change_mode_flag() -> None:
    msg = on_the_wire(
        ardupilot_reposition(
            40.8512345, -119.0498765, 1317.5, 5, radius_m=150.0, ccw=True, change_mode=True
        )
    )
    assert msg.get_type() == "COMMAND_INT" and msg.command == 192
    assert (msg.target_system, msg.target_component, msg.frame) == (7, 1, 5)
    assert (msg.param1, msg.param2, msg.param3, msg.param4) == (-1.0, 1.0, 150.0, 1.0)
    assert (msg.x, msg.y) == (408512345, -1190498765) and msg.z == pytest.approx(1317.5)
    # already in GUIDED: no flag; clockwise: param4 = 0; above home: frame 6
    cw = on_the_wire(
        ardupilot_reposition(40.85, -119.05, 120.0, 6, radius_m=90.0, ccw=False, change_mode=False)
    )
    assert (cw.frame, cw.param2, cw.param3, cw.param4) == (6, 0.0, 90.0, 0.0)


def test_px4_orbit_radius_sign_is_the_direction_and_altitude_is_amsl() -> None:
    ccw = on_the_wire(px4_orbit(40.85, -119.05, 1317.0, radius_m=150.0, ccw=True))
    assert ccw.get_type() == "COMMAND_INT" and ccw.command == 34 and ccw.frame == 5
    assert ccw.param1 == -150.0 and math.isnan(ccw.param2)  # default tangential velocity
    assert ccw.param3 == 3.0 and ccw.param4 == 0.0  # front tangent to the circle; forever
    assert on_the_wire(px4_orbit(40.85, -119.05, 1317.0, radius_m=150.0, ccw=False)).param1 == 150


def test_px4_reposition_sets_exactly_the_change_mode_flag() -> None:
    msg = on_the_wire(px4_reposition(40.85, -119.05, 1317.0, 120.0))
    assert (msg.command, msg.frame, msg.param1, msg.param2, msg.param3) == (192, 5, -1, 1, 120)
    assert math.isnan(msg.param4)  # keep the yaw behaviour


def test_roi_rtl_and_home_request() -> None:
    roi = on_the_wire(roi_location(40.85, -119.05, 1198.0, 5))
    assert (roi.get_type(), roi.command, roi.param1, roi.x, roi.y) == (
        "COMMAND_INT",
        195,
        0.0,
        408500000,
        -1190500000,
    )
    rtl = on_the_wire(return_to_launch())
    assert (rtl.get_type(), rtl.command) == ("COMMAND_LONG", 20)
    home = on_the_wire(request_message(242))
    assert (home.get_type(), home.command, home.param1) == ("COMMAND_LONG", 512, 242.0)


def test_orders_of_an_orbit_and_of_a_flight_path() -> None:
    orbit = Orbit(np.array([100.0, 200.0]), 150.0, 1300.0, np.radians([0.0, 180.0]))
    orders = orders_for(orbit, 3.0, 2, lookahead_s=10.0, loiter_radius_m=80.0)
    assert [(o.kind, o.centre_xy.tolist(), o.radius_m, o.altitude_m, o.ccw) for o in orders] == [
        ("orbit", [100.0, 200.0], 150.0, 1300.0, True)
    ] * 2
    # two UAVs flying east and north at 20 m/s: 10 s ahead of t = 3 s is t = 13 s
    path = FlightPath([0.0, 20.0], [[[0, 0, 100], [0, 0, 110]], [[400, 0, 100], [0, 400, 110]]])
    ahead = orders_for(path, 3.0, 2, lookahead_s=10.0, loiter_radius_m=80.0)
    assert [o.centre_xy.tolist() for o in ahead] == [[260.0, 0.0], [0.0, 260.0]]
    assert [(o.kind, o.radius_m, o.altitude_m) for o in ahead] == [
        ("point", 80.0, 100.0),
        ("point", 80.0, 110.0),
    ]


class FlatWorld:
    """A map's coordinates without a scene: x, y = (lon, lat) * 1e5 m, the ground 1200 m."""

    def to_lonlat(self, x, y):
        return np.asarray(x) / 1e5, np.asarray(y) / 1e5

    def to_local(self, lon, lat):
        return np.asarray(lon) * 1e5, np.asarray(lat) * 1e5

    def ground_z(self, x, y):
        return np.full(np.broadcast(np.asarray(x), np.asarray(y)).shape, 1200.0)


def test_commands_for_each_firmware_and_altitude_frame() -> None:
    order = Order("orbit", np.array([-11905000.0, 4085000.0]), 150.0, 1320.0, True)
    ardu = VehicleState(1, 1, firmware="ardupilot", mode="LOITER")
    roi = np.array([-11905010.0, 4085020.0, 1201.5])
    amsl = commands_for(order, ardu, MapFrame(FlatWorld(), "amsl"), change_mode=True, roi_xyz=roi)
    assert [c.name for c in amsl] == ["DO_REPOSITION", "DO_SET_ROI_LOCATION"]
    assert (amsl[0].lon_deg, amsl[0].lat_deg, amsl[0].alt_m, amsl[0].frame) == (
        -119.05,
        40.85,
        1320.0,
        5,
    )
    assert amsl[0].params == (-1.0, 1.0, 150.0, 1.0)
    assert (amsl[1].lon_deg, amsl[1].lat_deg, amsl[1].alt_m) == (-119.0501, 40.8502, 1201.5)
    relative = MapFrame(FlatWorld(), "relative")
    assert commands_for(order, ardu, relative, change_mode=True) is None  # no home yet
    ardu.home = (40.8, -119.1, 1210.0)  # the map's ground there is 1200 m
    rel = commands_for(order, ardu, relative, change_mode=False)
    assert (rel[0].alt_m, rel[0].frame, rel[0].params[1]) == (120.0, 6, 0.0)
    # PX4 reads a COMMAND_INT's altitude as AMSL whatever the frame: always AMSL
    px4 = VehicleState(2, 1, firmware="px4", mode="LOITER")
    (orbit_cmd,) = commands_for(order, px4, relative, change_mode=True, roi_xyz=roi)
    assert (orbit_cmd.name, orbit_cmd.alt_m, orbit_cmd.frame, orbit_cmd.params[0]) == (
        "DO_ORBIT",
        1320.0,
        5,
        -150.0,
    )
    point = Order("point", order.centre_xy, 80.0, 1320.0)
    (repo,) = commands_for(point, px4, relative, change_mode=True)
    assert (repo.name, repo.params[1], repo.alt_m) == ("DO_REPOSITION", 1.0, 1320.0)
