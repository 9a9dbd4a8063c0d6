"""What a vehicle reports of itself: autopilot, mode, position, heading, airspeed, home.

:class:`VehicleState` is filled from the messages the autopilot streams
(fields and units as the MAVLink common set defines them):

- ``HEARTBEAT``: ``autopilot`` (``MAV_AUTOPILOT_ARDUPILOTMEGA`` = ArduPilot,
  ``MAV_AUTOPILOT_PX4``), ``type`` (``MAV_TYPE_FIXED_WING``, or a VTOL type for a
  QuadPlane), ``base_mode`` (``MAV_MODE_FLAG_SAFETY_ARMED``) and ``custom_mode``:
  ArduPlane's mode number (MANUAL 0, CIRCLE 1, AUTO 10, RTL 11, LOITER 12,
  GUIDED 15, ...), PX4's main mode in bits 16-23 and sub mode in bits 24-31 (AUTO
  = 4 with LOITER 3, MISSION 4, RTL 5). Mode names are pymavlink's
  (``mode_string_v10``): ``GUIDED``, ``LOITER``, ``AUTO`` (ArduPlane), ``LOITER``
  (PX4 Hold), ``MISSION``, ...
- ``GLOBAL_POSITION_INT``: ``lat``/``lon`` in degE7, ``alt`` in mm above mean sea
  level, ``relative_alt`` in mm above home, ``vx``/``vy``/``vz`` in cm/s
  (north, east, down), ``hdg`` in cdeg (UINT16_MAX: unknown).
- ``ATTITUDE``: ``yaw`` (rad, clockwise from north): the air heading.
- ``VFR_HUD``: ``airspeed`` (m/s).
- ``HOME_POSITION``: ``latitude``/``longitude`` in degE7, ``altitude`` in mm AMSL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil

from geotrack.live.link import mavlink

#: MAV_TYPEs of aeroplanes (a fixed wing, or a QuadPlane's VTOL types).
PLANE_TYPES = frozenset(
    {mavlink.MAV_TYPE_FIXED_WING}
    | {k for k, v in mavlink.enums["MAV_TYPE"].items() if v.name.startswith("MAV_TYPE_VTOL_")}
)
#: Firmware names by MAV_AUTOPILOT.
AUTOPILOTS = {mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", mavlink.MAV_AUTOPILOT_PX4: "px4"}


def is_vehicle_heartbeat(msg: Any) -> bool:
    """Whether a HEARTBEAT comes from an autopilot (not a ground station, gimbal or camera)."""
    return (
        msg.get_type() == "HEARTBEAT"
        and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
        and msg.type not in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
    )


@dataclass
class VehicleState:
    """The last report of one vehicle (degrees, metres, m/s, radians).

    Attributes
    ----------
    sysid, compid : int
        Its MAVLink ids (of the autopilot's HEARTBEAT).
    firmware : str or None
        ``"ardupilot"``, ``"px4"``, or None for another autopilot.
    plane : bool
        Its MAV_TYPE is an aeroplane's.
    mode : str
        Flight mode name (pymavlink's).
    armed : bool
        ``MAV_MODE_FLAG_SAFETY_ARMED``.
    lat_deg, lon_deg, alt_amsl_m, relative_alt_m : float
        Position (NaN until the first GLOBAL_POSITION_INT).
    velocity_ned_mps : (float, float, float)
        Ground velocity north, east, down.
    yaw_rad : float
        Heading clockwise from north (ATTITUDE; else GLOBAL_POSITION_INT's ``hdg``).
    airspeed_mps : float
        VFR_HUD airspeed (NaN until reported).
    home : (lat, lon, alt_amsl) or None
        HOME_POSITION.
    """

    sysid: int
    compid: int
    firmware: str | None = None
    plane: bool = True
    mode: str = "?"
    armed: bool = False
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_amsl_m: float = math.nan
    relative_alt_m: float = math.nan
    velocity_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = math.nan
    airspeed_mps: float = math.nan
    home: tuple[float, float, float] | None = None
    positions: int = 0

    @property
    def located(self) -> bool:
        """Whether a position has been reported."""
        return self.positions > 0

    @property
    def groundspeed_mps(self) -> float:
        """Horizontal ground speed (m/s)."""
        vn, ve, _ = self.velocity_ned_mps
        return math.hypot(vn, ve)

    def update(self, msg: Any) -> str | None:
        """Take in one message of this vehicle; the name of what changed that matters, or None.

        Returns
        -------
        str or None
            ``"mode"`` when the flight mode changed, ``"position"`` for a new
            position, ``"home"`` for a home position; None otherwise.
        """
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.firmware = AUTOPILOTS.get(msg.autopilot)
            self.plane = msg.type in PLANE_TYPES
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            mode = mavutil.mode_string_v10(msg)
            changed, self.mode = mode != self.mode, mode
            return "mode" if changed else None
        if kind == "GLOBAL_POSITION_INT":
            lat, lon = msg.lat / 1e7, msg.lon / 1e7
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                return None
            self.lat_deg, self.lon_deg = lat, lon
            self.alt_amsl_m, self.relative_alt_m = msg.alt / 1000.0, msg.relative_alt / 1000.0
            self.velocity_ned_mps = (msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0)
            if msg.hdg != 65535 and math.isnan(self.yaw_rad):
                self.yaw_rad = math.radians(msg.hdg / 100.0)
            self.positions += 1
            return "position"
        if kind == "ATTITUDE" and math.isfinite(msg.yaw):
            self.yaw_rad = float(msg.yaw)
        elif kind == "VFR_HUD" and math.isfinite(msg.airspeed):
            self.airspeed_mps = float(msg.airspeed)
        elif kind == "HOME_POSITION":
            lat, lon = msg.latitude / 1e7, msg.longitude / 1e7
            if -90 <= lat <= 90 and -180 <= lon <= 180:
                self.home = (lat, lon, msg.altitude / 1000.0)
                return "home"
        return None

    def heading_rad(self) -> float:
        """Air heading counter-clockwise from east (rad), the flight model's convention."""
        yaw = self.yaw_rad
        if math.isnan(yaw):
            vn, ve, _ = self.velocity_ned_mps
            yaw = math.atan2(ve, vn)
        return math.pi / 2 - yaw

    def speed_mps(self) -> float:
        """Airspeed (m/s), else the ground speed."""
        return self.airspeed_mps if math.isfinite(self.airspeed_mps) else self.groundspeed_mps
