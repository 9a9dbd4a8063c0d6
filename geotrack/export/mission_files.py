"""A plan's missions as files: QGroundControl ``.plan`` and ``QGC WPL 110`` ``.waypoints``.

:func:`qgc_plan` writes the mission of one UAV (:class:`~geotrack.export.missions.Missions`)
as a QGroundControl plan file (JSON, ``"fileType": "Plan"``; the no-fly zones
as its geofence) and :func:`waypoints_text` as the plain-text waypoint format
of ArduPilot, Mission Planner and MAVProxy (``QGC WPL 110``; no fence).
"""

from __future__ import annotations

import math

from geotrack.export.missions import (
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    Firmware,
    MissionItem,
    Missions,
)

MAV_TYPE_FIXED_WING = 1
#: ``firmwareType`` of each family: MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_ARDUPILOTMEGA.
FIRMWARE_TYPES: dict[Firmware, int] = {"px4": 12, "ardupilot": 3}
#: QGroundControl's AltitudeMode for each MAVLink frame used here (1 relative, 2 absolute).
QGC_ALTITUDE_MODES = {MAV_FRAME_GLOBAL: 2, MAV_FRAME_GLOBAL_RELATIVE_ALT: 1}
#: Header line of the plain-text waypoint format.
WPL_HEADER = "QGC WPL 110"


def _json_number(value: float) -> float | None:
    """A parameter for JSON: NaN becomes ``null`` (as QGroundControl writes it)."""
    return None if math.isnan(value) else float(value)


def _qgc_item(jump_id: int, item: MissionItem) -> dict:
    """A QGroundControl SimpleItem; items with a position also carry their AltitudeMode."""
    doc: dict = {
        "autoContinue": True,
        "command": item.command,
        "doJumpId": jump_id,
        "frame": item.frame,
        "params": [_json_number(p) for p in item.params],
        "type": "SimpleItem",
    }
    if item.frame in QGC_ALTITUDE_MODES:
        doc.update(
            {
                "AMSLAltAboveTerrain": None,
                "Altitude": float(item.params[6]),
                "AltitudeMode": QGC_ALTITUDE_MODES[item.frame],
            }
        )
    return doc


def qgc_plan(missions: Missions, vehicle: int = 0) -> dict:
    """UAV ``vehicle``'s mission as a QGroundControl plan file (JSON-ready).

    Parameters
    ----------
    missions : Missions
        The plan's missions (:func:`geotrack.export.missions.plan_missions`).
    vehicle : int
        Which UAV.

    Returns
    -------
    dict
        ``fileType`` ``"Plan"``, ``version`` 1, ``mission`` (version 2,
        ``firmwareType`` of the firmware, fixed wing, the items of
        :meth:`Missions.items`, ``plannedHomePosition`` ``[lat, lon, ground
        AMSL]``), ``geoFence`` (version 2, the no-fly zones as exclusion
        polygons) and ``rallyPoints`` (version 2, none).
    """
    items = [_qgc_item(n, item) for n, item in enumerate(missions.items(vehicle), start=1)]
    lon, lat = (float(v) for v in missions.home_lonlat)
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE_TYPES[missions.config.firmware],
            "vehicleType": MAV_TYPE_FIXED_WING,
            "globalPlanAltitudeMode": QGC_ALTITUDE_MODES[missions.frame],
            "cruiseSpeed": float(missions.airspeed_mps),
            "hoverSpeed": 5.0,
            "plannedHomePosition": [lat, lon, float(missions.home_ground_m)],
            "items": items,
        },
        "geoFence": {
            "version": 2,
            "circles": [],
            "polygons": [
                {"inclusion": False, "polygon": ring.tolist(), "version": 1}
                for ring in missions.fence
            ],
        },
        "rallyPoints": {"version": 2, "points": []},
    }


def _wpl_line(index: int, current: int, item: MissionItem) -> str:
    """One tab-separated line: index, current, frame, command, params 1-7, autocontinue."""
    fields = [str(index), str(current), str(item.frame), str(item.command)]
    fields += [repr(float(p)) for p in item.params]
    return "\t".join([*fields, "1"])


def waypoints_text(missions: Missions, vehicle: int = 0) -> str:
    """UAV ``vehicle``'s mission in the plain-text waypoint format (``QGC WPL 110``).

    The first line after the header is item 0, the home position
    (``MAV_CMD_NAV_WAYPOINT`` in ``MAV_FRAME_GLOBAL`` at the ground height,
    marked current), as ArduPilot numbers its missions; the items of
    :meth:`Missions.items` follow from 1. Fields are tab-separated, numbers
    written in full precision.

    Parameters
    ----------
    missions, vehicle
        As :func:`qgc_plan`.

    Returns
    -------
    str
        The file's text (ends with a newline).
    """
    lon, lat = (float(v) for v in missions.home_lonlat)
    home = MissionItem(
        MAV_CMD_NAV_WAYPOINT,
        MAV_FRAME_GLOBAL,
        (0.0, 0.0, 0.0, 0.0, lat, lon, float(missions.home_ground_m)),
    )
    lines = [WPL_HEADER, _wpl_line(0, 1, home)]
    lines += [_wpl_line(n, 0, item) for n, item in enumerate(missions.items(vehicle), start=1)]
    return "\n".join(lines) + "\n"


__all__ = ["qgc_plan", "waypoints_text"]
