"""A loiter shape as a closed loop of waypoints: where they go and how far apart.

Autopilot missions have no loiter item for an ellipse, a racetrack or a figure
eight (ArduPilot and PX4 loiter on circles only; PX4's figure eight is a
command, not a mission item: :mod:`geotrack.export.missions`), so a UAV flies
such a loop as waypoints on the shape, evenly spaced by arc length from its
entry point (its phase), and a jump back to the first.

Each leg between two consecutive waypoints is a chord of the shape. A curve
whose curvature never exceeds ``1 / rho`` stays within ``rho (1 - cos(ds / (2
rho)))`` (``<= ds^2 / (8 rho)``) of the chord of any of its arcs of length
``ds`` (the arc of a circle of radius ``rho`` is the farthest such curve), so
with the shape's tightest radius of curvature ``rho`` (at least the UAVs' turn
radius) the legs stay within :func:`chord_deviation_m` of the shape.
:func:`waypoint_loop` takes the fewest waypoints that keep this within
:data:`CHORD_TOLERANCE_M`. How closely a UAV's track then follows the legs is
its autopilot's guidance: the track flown by geotrack's flight model under L1
guidance is measured in ``benchmarks/bench_shape_missions.py``
(docs/shapes.md states the figure).

>>> import numpy as np
>>> from geotrack.planner.shapes import Racetrack
>>> loop = Racetrack(np.zeros(2), 100.0, arc_radius_m=100.0, straight_m=200.0)
>>> w = waypoint_loop(loop, 0.0)
>>> len(w.xy), round(w.spacing_m, 2), round(w.chord_deviation_m, 3)
(52, 19.78, 0.488)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from geotrack.planner.shapes import Loop

#: Largest distance (m) between a leg of a waypoint loop and the shape.
CHORD_TOLERANCE_M = 0.5
#: Fewest waypoints of a loop.
MIN_LOOP_WAYPOINTS = 8


def chord_deviation_m(radius_of_curvature_m: float, arc_m: float) -> float:
    """Farthest distance (m) between an arc of length ``arc_m`` (m) of a curve whose radius of
    curvature is never below ``radius_of_curvature_m`` (m) and its chord.

    ``rho (1 - cos(ds / (2 rho)))``: the sagitta of the arc of a circle of radius
    ``rho`` (valid for ``ds <= pi rho``).

    >>> round(chord_deviation_m(100.0, 20.0), 4)
    0.4996
    """
    rho = float(radius_of_curvature_m)
    return rho * (1.0 - math.cos(min(arc_m / (2.0 * rho), math.pi / 2.0)))


@dataclass(frozen=True)
class WaypointLoop:
    """One UAV's waypoints of a loop.

    Attributes
    ----------
    xy : ndarray (M, 2)
        Waypoints (m, World CRS) in the order flown, the first at the UAV's entry
        point; the loop closes from the last back to the first.
    spacing_m : float
        Arc length (m) of the shape between consecutive waypoints.
    chord_deviation_m : float
        Farthest distance (m) between a leg and the shape (:func:`chord_deviation_m`).
    """

    xy: np.ndarray
    spacing_m: float
    chord_deviation_m: float


def waypoint_loop(
    loop: Loop, theta0: float, tolerance_m: float = CHORD_TOLERANCE_M
) -> WaypointLoop:
    """The waypoints of ``loop`` from loop angle ``theta0``: the fewest evenly spaced by arc
    length whose legs stay within ``tolerance_m`` of the shape.

    Parameters
    ----------
    loop : Loop
        The shape (m, World CRS).
    theta0 : float
        Loop angle of the first waypoint (rad): the UAV's phase.
    tolerance_m : float
        Largest distance (m) between a leg and the shape.

    Returns
    -------
    WaypointLoop
        ``M = max(8, ceil(L / ds))`` waypoints, ``ds`` the longest arc whose chord
        stays within ``tolerance_m`` of a curve of the shape's tightest radius of
        curvature.
    """
    rho = loop.min_radius_of_curvature_m
    longest = 2.0 * rho * math.acos(max(1.0 - tolerance_m / rho, -1.0))
    m = max(MIN_LOOP_WAYPOINTS, math.ceil(loop.length_m / longest))
    spacing = loop.length_m / m
    s0 = theta0 / (2.0 * np.pi) * loop.length_m
    xy = loop.along(s0 + spacing * np.arange(m))[0]
    return WaypointLoop(xy, spacing, chord_deviation_m(rho, spacing))


__all__ = ["CHORD_TOLERANCE_M", "WaypointLoop", "chord_deviation_m", "waypoint_loop"]
