"""A strategy's reference as each vehicle's orders, and the orders as the firmware's commands.

An :class:`~geotrack.orbit.Orbit` tells every vehicle to loiter on its circle
(centre, radius, altitude, direction): ArduPlane ``DO_REPOSITION`` with the loiter
radius and direction, PX4 ``DO_ORBIT``. The planned separation angles cannot be
commanded this way (each autopilot flies its own loiter); the vehicles keep the
phases they have. A :class:`~geotrack.closedloop.references.FlightPath` tells
vehicle ``i`` to fly to its planned position ``lookahead_s`` ahead,
``path.position(t + lookahead_s)[i]`` (a guided point, re-sent as time goes on,
where it would loiter at ``loiter_radius_m`` if no newer point came): ArduPlane
``DO_REPOSITION``, PX4 ``DO_REPOSITION``. A
:class:`~geotrack.closedloop.references.LoopPath` (a loiter shape) tells each
vehicle to loiter on the circle of radius ``loiter_radius_m`` tangent to the loop
where the vehicle will be on it a moment ahead (its reported position and ground
velocity; its planned position while unknown), on the side the loop turns to there
(on a straight, its next turn's), turning that way (:func:`tangent_circle`): on a
turn of the loop's radius that circle is the turn itself, on a straight it slides
along the straight as the orders are re-sent, and the autopilot's own loiter keeps
the vehicle on the loop (a point ``lookahead_s`` ahead would be pursued with the
loiter guidance's offset, tens of metres outside a loop with turns at the turn
radius). As on an orbit, the vehicles keep the distances along the loop they have
(no autopilot command holds a planned phase). ArduPlane ``DO_REPOSITION`` with the
radius and direction, PX4 ``DO_ORBIT``.
ArduPlane is also pointed at the target estimate (``DO_SET_ROI_LOCATION``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from geotrack.closedloop.references import FlightPath, LoopPath, Reference
from geotrack.errors import InputError
from geotrack.live.commands import (
    Command,
    ardupilot_reposition,
    px4_orbit,
    px4_reposition,
    roi_location,
)
from geotrack.orbit import Orbit
from geotrack.planner.shapes import join_cost

if TYPE_CHECKING:
    from geotrack.live.frames import MapFrame
    from geotrack.live.vehicles import VehicleState
    from geotrack.planner.shapes import Loop


@dataclass(frozen=True)
class Order:
    """What one vehicle is told to fly: a loiter circle.

    Attributes
    ----------
    kind : {"orbit", "point", "loop"}
        The strategy's orbit, a guided point on its flight path, or the circle tangent to
        its loiter shape (:func:`tangent_circle`).
    centre_xy : ndarray (2,)
        The circle's centre (m, World CRS).
    radius_m : float
        Its radius (m).
    altitude_m : float
        Its altitude (m AMSL).
    ccw : bool
        Counter-clockwise.
    """

    kind: Literal["orbit", "point", "loop"]
    centre_xy: np.ndarray
    radius_m: float
    altitude_m: float
    ccw: bool = True

    def circle(self) -> Orbit:
        """The circle as an :class:`~geotrack.orbit.Orbit` of one UAV (for the safety checks)."""
        return Orbit(self.centre_xy, self.radius_m, self.altitude_m,
                     direction="ccw" if self.ccw else "cw")  # fmt: skip

    def to_dict(self, frame: MapFrame) -> dict:
        """JSON-ready: kind, centre (lon, lat and x, y), radius, altitude, direction."""
        lon, lat = frame.lonlat(*self.centre_xy)
        return {
            "kind": self.kind,
            "lon": round(lon, 7),
            "lat": round(lat, 7),
            "x": round(float(self.centre_xy[0]), 2),
            "y": round(float(self.centre_xy[1]), 2),
            "radius_m": round(self.radius_m, 2),
            "altitude_m": round(self.altitude_m, 2),
            "direction": "ccw" if self.ccw else "cw",
        }


#: A vehicle's position (m), course over the ground (rad) and ground speed (m/s).
Flying = tuple[float, float, float, float]


#: Spacing (m) of the loop points searched for a vehicle's place on a loiter shape.
LOOP_STEP_M = 1.0


def tangent_circle(loop: Loop, xy: np.ndarray, course_rad: float,
                   radius_m: float) -> tuple[np.ndarray, bool]:  # fmt: skip
    """The circle of ``radius_m`` tangent to ``loop`` where a vehicle at ``xy`` joins it.

    The vehicle's place on the loop is the loop point (every :data:`LOOP_STEP_M` m) of
    the least :func:`~geotrack.planner.shapes.join_cost` (distance plus ``radius_m`` x the
    turn from ``course_rad`` to the loop's direction there); the circle lies on the side
    the loop turns to there (on a straight: its next turn's side), through that point,
    and is flown in that direction.

    Parameters
    ----------
    loop : Loop
        The loiter shape.
    xy : ndarray (2,)
        The vehicle's position (m).
    course_rad : float
        Its direction of travel (rad, counter-clockwise from east).
    radius_m : float
        The circle's radius (m).

    Returns
    -------
    centre_xy : ndarray (2,)
        The circle's centre (m).
    ccw : bool
        Flown counter-clockwise (the loop turns left there).

    Examples
    --------
    On the straight of a racetrack (turns of 100 m, straights of 200 m), flying east
    along its southern side, the circle of 100 m is the one the next turn lies on:

    >>> from geotrack.planner.shapes import Racetrack
    >>> loop = Racetrack(np.zeros(2), 100.0, 0.0, np.zeros(1), arc_radius_m=100.0, straight_m=200.0)
    >>> centre, ccw = tangent_circle(loop, np.array([30.0, -110.0]), 0.0, 100.0)
    >>> np.round(centre).tolist(), ccw
    ([30.0, 0.0], True)
    """
    n = max(8, math.ceil(loop.length_m / LOOP_STEP_M))
    s = loop.length_m * np.arange(n) / n
    points, heading, curvature = loop.along(s)
    j = int(np.argmin(join_cost(points, heading, xy, course_rad, radius_m)))
    ahead = np.roll(curvature, -j)
    turning = np.flatnonzero(np.abs(ahead) > 1e-12)
    side = 1.0 if not len(turning) else float(np.sign(ahead[turning[0]]))
    left = np.array([-math.sin(heading[j]), math.cos(heading[j])])
    return points[j] + side * radius_m * left, side > 0


def orders_for(
    reference: Reference, t_s: float, n_vehicles: int, *, lookahead_s: float,
    loiter_radius_m: float, loop_lead_s: float = 0.0,
    flying: Sequence[Flying | None] | None = None,
) -> list[Order]:  # fmt: skip
    """Each vehicle's order for ``reference`` at mission time ``t_s``.

    Parameters
    ----------
    reference : Orbit or FlightPath
        What the strategy returned.
    t_s : float
        Now (mission s).
    n_vehicles : int
        Vehicles commanded (a FlightPath must plan for that many UAVs).
    lookahead_s : float
        How far ahead on a flight path the guided point lies (s).
    loiter_radius_m : float
        Loiter radius around a guided point, and of a loiter shape's tangent circle (m).
    loop_lead_s : float
        How far ahead of each vehicle a loiter shape's tangent circle touches the loop (s).
    flying : sequence of (x, y, course_rad, speed_mps) or None, optional
        Each vehicle's position (m), course over the ground (rad, counter-clockwise from
        east) and ground speed (m/s) at ``t_s``, None where unknown (a loiter shape's
        tangent circle is then taken at the vehicle's planned position).

    Returns
    -------
    list of Order
        One per vehicle, in the order of the vehicles.

    Examples
    --------
    >>> path = FlightPath([0.0, 10.0], [[[0.0, 0.0, 100.0]], [[200.0, 0.0, 100.0]]])
    >>> order = orders_for(path, 2.0, 1, lookahead_s=5.0, loiter_radius_m=80.0)[0]
    >>> order.kind, order.centre_xy.tolist(), order.radius_m
    ('point', [140.0, 0.0], 80.0)
    """
    if isinstance(reference, FlightPath):
        if reference.n_uavs != n_vehicles:
            raise InputError(
                f"the strategy planned paths for {reference.n_uavs} UAVs, {n_vehicles} fly"
            )
        if isinstance(reference, LoopPath):
            return _loop_orders(reference, float(t_s), float(loop_lead_s), loiter_radius_m,
                                flying or [None] * n_vehicles)  # fmt: skip
        ahead = reference.position(float(t_s) + float(lookahead_s))
        return [Order("point", p[:2].copy(), float(loiter_radius_m), float(p[2])) for p in ahead]
    ccw = reference.direction == "ccw"
    return [
        Order(
            "orbit",
            np.asarray(reference.centre_xy, float),
            reference.radius_m,
            reference.altitude_m,
            ccw,
        )  # fmt: skip
        for _ in range(n_vehicles)
    ]


def _loop_orders(path: LoopPath, t_s: float, lead_s: float, radius_m: float,
                 flying: Sequence[Flying | None]) -> list[Order]:  # fmt: skip
    """Each vehicle's circle tangent to the loop ``lead_s`` ahead of it: where its course takes
    it, or (unknown) its planned position then, the path's course there (0.1 s either side)."""
    t = t_s + lead_s
    here, before, after = path.position(np.array([t, t - 0.1, t + 0.1]))
    orders = []
    for i, now in enumerate(flying):
        if now is None:
            xy, course = here[i, :2], math.atan2(*(after[i, 1::-1] - before[i, 1::-1]))
        else:
            x, y, course, speed = now
            xy = np.array([x, y]) + lead_s * speed * np.array([math.cos(course), math.sin(course)])
        centre, ccw = tangent_circle(path.loop, xy, course, float(radius_m))
        orders.append(Order("loop", centre, float(radius_m), float(path.loop.altitude_m), ccw))
    return orders


def commands_for(
    order: Order, vehicle: VehicleState, frame: MapFrame, *, change_mode: bool,
    roi_xyz: np.ndarray | None = None,
) -> list[Command] | None:  # fmt: skip
    """The firmware's commands for ``order``; None while the vehicle's altitude frame is unknown.

    Parameters
    ----------
    order : Order
        What to fly.
    vehicle : VehicleState
        Its firmware and (for the relative frame) its home.
    frame : MapFrame
        Coordinates and altitude frame.
    change_mode : bool
        ArduPlane: the vehicle is not in GUIDED yet (set the change-mode flag).
    roi_xyz : ndarray (3,), optional
        Where the cameras should look (m, World CRS; z AMSL): ArduPlane's ROI.

    Returns
    -------
    list of Command or None
    """
    lon, lat = frame.lonlat(*order.centre_xy)
    alt = frame.command_altitude(order.altitude_m, vehicle)
    if alt is None:
        return None
    z, mav_frame = alt
    if vehicle.firmware == "px4":
        if order.kind in ("orbit", "loop"):
            return [px4_orbit(lat, lon, z, radius_m=order.radius_m, ccw=order.ccw)]
        return [px4_reposition(lat, lon, z, order.radius_m)]
    commands = [
        ardupilot_reposition(
            lat, lon, z, mav_frame, radius_m=order.radius_m, ccw=order.ccw, change_mode=change_mode
        )  # fmt: skip
    ]
    if roi_xyz is not None:
        roi_alt = frame.command_altitude(float(roi_xyz[2]), vehicle)
        if roi_alt is not None:
            r_lon, r_lat = frame.lonlat(roi_xyz[0], roi_xyz[1])
            commands.append(roi_location(r_lat, r_lon, roi_alt[0], roi_alt[1]))
    return commands
