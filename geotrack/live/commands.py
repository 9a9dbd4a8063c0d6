"""The MAVLink commands ``geotrack track`` sends, built as ArduPlane and PX4 document them.

Each builder returns a :class:`Command` (what is sent, in MAVLink's own numbers);
:meth:`Command.message` packs it for one vehicle. Semantics relied on (the
sources are listed in ``docs/live.md``):

- ``MAV_CMD_DO_REPOSITION`` (192) as ``COMMAND_INT``: param1 ground speed (-1:
  default), param2 ``MAV_DO_REPOSITION_FLAGS`` (bit 1 ``CHANGE_MODE``), param3
  loiter radius (m, > 0; 0 or NaN ignored), param4 yaw — for planes the loiter
  direction, 0 clockwise and non-zero counter-clockwise — x/y latitude/longitude
  in degE7, z altitude in the command's frame. ArduPlane answers FAILED unless it
  is in GUIDED or the ``CHANGE_MODE`` flag is set (it then switches to GUIDED),
  DENIED for a bad position or one outside its fence. PX4 answers UNSUPPORTED
  unless param2 is exactly ``CHANGE_MODE`` (it then switches to Hold, loitering
  at the point with its default radius ``NAV_LOITER_RAD``) and ignores param3.
- ``MAV_CMD_DO_ORBIT`` (34) as ``COMMAND_INT`` (PX4): param1 radius, its sign the
  direction (positive clockwise, negative counter-clockwise), param2 tangential
  velocity (NaN: default), param3 ``ORBIT_YAW_BEHAVIOUR``, param4 orbits (0:
  forever); a fixed wing switches to Hold and loiters there.
- ``MAV_CMD_DO_SET_ROI_LOCATION`` (195) as ``COMMAND_INT`` (ArduPlane): param1
  gimbal device id (0: all), x/y/z the location; UNSUPPORTED without a mount.
- ``MAV_CMD_NAV_RETURN_TO_LAUNCH`` (20) and ``MAV_CMD_REQUEST_MESSAGE`` (512) as
  ``COMMAND_LONG``.
- PX4's MAVLink receiver copies a ``COMMAND_INT``'s z into the command without
  looking at its frame and its navigator reads it as AMSL: PX4 commands are
  always sent in ``MAV_FRAME_GLOBAL_INT`` (AMSL). ArduPlane honours the frame:
  ``MAV_FRAME_GLOBAL_INT`` (AMSL) or ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` (above
  home). The ``_INT`` frames are the superseded names of ``MAV_FRAME_GLOBAL`` /
  ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (same meaning in a ``COMMAND_INT``); every
  ArduPilot release accepts them, the oldest accept nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from geotrack.live.link import mavlink

#: MAV_FRAME of a COMMAND_INT whose z is above mean sea level (MAV_FRAME_GLOBAL_INT, 5).
FRAME_AMSL = mavlink.MAV_FRAME_GLOBAL_INT
#: MAV_FRAME of a COMMAND_INT whose z is above home (MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 6).
FRAME_RELATIVE = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
#: The firmwares ``track`` commands.
FIRMWARES = ("ardupilot", "px4")


def result_name(result: int) -> str:
    """``"ACCEPTED"``, ``"DENIED"``, ... of a MAV_RESULT number (``"RESULT_9"`` if unknown)."""
    entry = mavlink.enums["MAV_RESULT"].get(int(result))
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else f"RESULT_{result}"


@dataclass(frozen=True)
class Command:
    """One MAVLink command as it goes on the wire.

    Attributes
    ----------
    name : str
        The command's name without ``MAV_CMD_`` (``"DO_REPOSITION"``).
    command : int
        Its MAV_CMD number.
    params : tuple of 4 floats
        param1 .. param4.
    lat_deg, lon_deg, alt_m : float
        Location (degrees, m in ``frame``); NaN when the command has none.
    frame : int
        MAV_FRAME of a COMMAND_INT.
    as_int : bool
        Sent as COMMAND_INT (location as degE7 integers), else COMMAND_LONG.
    """

    name: str
    command: int
    params: tuple[float, float, float, float]
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_m: float = math.nan
    frame: int = FRAME_AMSL
    as_int: bool = True

    def message(self, mav: Any, target_system: int, target_component: int,
                attempt: int = 0) -> Any:  # fmt: skip
        """The pymavlink message for one vehicle (``attempt``: COMMAND_LONG's confirmation)."""
        p1, p2, p3, p4 = self.params
        if self.as_int:
            return mav.command_int_encode(
                target_system, target_component, self.frame, self.command, 0, 0, p1, p2, p3, p4,
                int(round(self.lat_deg * 1e7)), int(round(self.lon_deg * 1e7)), self.alt_m,
            )  # fmt: skip
        p5, p6, p7 = (0.0 if math.isnan(v) else v for v in (self.lat_deg, self.lon_deg, self.alt_m))
        return mav.command_long_encode(
            target_system, target_component, self.command, min(attempt, 255), p1, p2, p3, p4,
            p5, p6, p7,
        )  # fmt: skip

    def to_dict(self) -> dict:
        """JSON-ready fields (NaN as None)."""

        def num(v: float) -> float | None:
            return None if math.isnan(v) else round(float(v), 7)

        return {
            "command": self.name,
            "id": self.command,
            "params": [num(p) for p in self.params],
            "lat": num(self.lat_deg),
            "lon": num(self.lon_deg),
            "alt_m": num(self.alt_m),
            "frame": mavlink.enums["MAV_FRAME"][self.frame].name.removeprefix("MAV_FRAME_"),
            "message": "COMMAND_INT" if self.as_int else "COMMAND_LONG",
        }


def ardupilot_reposition(
    lat_deg: float, lon_deg: float, alt_m: float, frame: int, *, radius_m: float, ccw: bool,
    change_mode: bool,
) -> Command:  # fmt: skip
    """ArduPlane: fly to a point and loiter there (GUIDED), ``MAV_CMD_DO_REPOSITION``.

    Parameters
    ----------
    lat_deg, lon_deg : float
        The loiter centre (degrees).
    alt_m : float
        Its altitude (m) in ``frame`` (:data:`FRAME_AMSL` or :data:`FRAME_RELATIVE`).
    frame : int
        MAV_FRAME of the altitude.
    radius_m : float
        Loiter radius (m), param3.
    ccw : bool
        Counter-clockwise loiter (param4 = 1), else clockwise (param4 = 0).
    change_mode : bool
        Set ``MAV_DO_REPOSITION_FLAGS_CHANGE_MODE`` (needed unless already in GUIDED).

    Examples
    --------
    >>> cmd = ardupilot_reposition(40.85, -119.05, 150.0, FRAME_RELATIVE, radius_m=120.0,
    ...                            ccw=True, change_mode=True)
    >>> cmd.command, cmd.params
    (192, (-1.0, 1.0, 120.0, 1.0))
    """
    flags = float(mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) if change_mode else 0.0
    return Command(
        "DO_REPOSITION", mavlink.MAV_CMD_DO_REPOSITION,
        (-1.0, flags, float(radius_m), 1.0 if ccw else 0.0), lat_deg, lon_deg, alt_m, frame,
    )  # fmt: skip


def px4_reposition(lat_deg: float, lon_deg: float, alt_amsl_m: float, radius_m: float) -> Command:
    """PX4: fly to a point and hold there (loiter at ``NAV_LOITER_RAD``), ``MAV_CMD_DO_REPOSITION``.

    param2 is ``CHANGE_MODE`` (PX4 refuses anything else), param3 the loiter
    radius the MAVLink spec defines (PX4 keeps its default), param4 NaN (keep
    the yaw behaviour); the altitude is AMSL.

    >>> px4_reposition(40.85, -119.05, 1350.0, 120.0).params[:3]
    (-1.0, 1.0, 120.0)
    """
    return Command(
        "DO_REPOSITION", mavlink.MAV_CMD_DO_REPOSITION,
        (-1.0, float(mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), float(radius_m), math.nan),
        lat_deg, lon_deg, alt_amsl_m, FRAME_AMSL,
    )  # fmt: skip


def px4_orbit(
    lat_deg: float, lon_deg: float, alt_amsl_m: float, *, radius_m: float, ccw: bool
) -> Command:
    """PX4: orbit a point forever, ``MAV_CMD_DO_ORBIT`` (a fixed wing loiters in Hold).

    param1 is the radius, negative for counter-clockwise; param2 NaN (default
    velocity); param3 ``ORBIT_YAW_BEHAVIOUR_HOLD_FRONT_TANGENT_TO_CIRCLE`` (what a
    fixed wing does); param4 0 (orbit forever); the altitude is AMSL.

    >>> px4_orbit(40.85, -119.05, 1350.0, radius_m=150.0, ccw=True).params[0]
    -150.0
    """
    yaw = float(mavlink.ORBIT_YAW_BEHAVIOUR_HOLD_FRONT_TANGENT_TO_CIRCLE)
    return Command(
        "DO_ORBIT", mavlink.MAV_CMD_DO_ORBIT,
        (-float(radius_m) if ccw else float(radius_m), math.nan, yaw, 0.0),
        lat_deg, lon_deg, alt_amsl_m, FRAME_AMSL,
    )  # fmt: skip


def roi_location(lat_deg: float, lon_deg: float, alt_m: float, frame: int) -> Command:
    """Point the cameras at a location, ``MAV_CMD_DO_SET_ROI_LOCATION`` (param1 0: every gimbal)."""
    return Command(
        "DO_SET_ROI_LOCATION", mavlink.MAV_CMD_DO_SET_ROI_LOCATION, (0.0, 0.0, 0.0, 0.0),
        lat_deg, lon_deg, alt_m, frame,
    )  # fmt: skip


def return_to_launch() -> Command:
    """Return to launch, ``MAV_CMD_NAV_RETURN_TO_LAUNCH`` (COMMAND_LONG, no parameters)."""
    return Command(
        "NAV_RETURN_TO_LAUNCH", mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, (0.0, 0.0, 0.0, 0.0),
        as_int=False,
    )  # fmt: skip


def request_message(message_id: int) -> Command:
    """Ask for one message (e.g. HOME_POSITION), ``MAV_CMD_REQUEST_MESSAGE`` (COMMAND_LONG)."""
    return Command(
        "REQUEST_MESSAGE", mavlink.MAV_CMD_REQUEST_MESSAGE, (float(message_id), 0.0, 0.0, 0.0),
        as_int=False,
    )  # fmt: skip
