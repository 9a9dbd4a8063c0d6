"""The plan's summary for people, made of ``plan.json`` alone: the console's lines and the report's.

``geotrack plan`` prints :func:`plan_summary_lines` of the document it writes
(then the files written); ``report.html`` shows the same lines from the
``plan.json`` it reads, so the two cannot differ.
"""

from __future__ import annotations

import math

from geotrack.los.costs import percent_change
from geotrack.planner.shapes import loop_from_plan_document, plan_shape_kind
from geotrack.sensor import Sensor


def plan_summary_lines(doc: dict) -> list[str]:
    """A few lines: centre, orbit, UAVs, visibility and cost, sensor, coverage, notes, times.

    Parameters
    ----------
    doc : dict
        A ``plan.json`` document (:func:`geotrack.export.plan_json.plan_document`).

    Returns
    -------
    list of str
        One line each (``target``, ``centre``, ``orbit``, ``UAVs``, ``seen``,
        ``cost``, ``sensor``, ``unknown``, each note, ``time``); angles in
        degrees (bearing clockwise from north), distances in m.
    """
    target, centre = doc["target"], doc["centre"]
    dx, dy = centre["x"] - target["x"], centre["y"] - target["y"]
    bearing = math.degrees(math.atan2(dx, dy)) % 360.0  # clockwise from north
    phases = ", ".join(f"{p:.0f}°" for p in doc["phases_deg"])
    seen, cost, timing = doc["visibility"], doc["cost"], doc.get("timing_s", {})
    unknown = seen.get("unknown", {"initial": 0.0, "optimised": 0.0})
    policy = doc.get("config", {}).get("unknown", doc.get("coverage", {}).get("policy", "blocked"))
    area = doc.get("coverage", {}).get("area_m2", float("nan"))
    change = percent_change(cost["initial"], cost["optimised"]) / 100
    sensor = Sensor(**doc["sensor"]) if "sensor" in doc else Sensor()
    return [
        f"target   {target['lon']:.6f}, {target['lat']:.6f} (lon, lat)",
        f"centre   {centre['lon']:.6f}, {centre['lat']:.6f}"
        f" ({math.hypot(dx, dy):.1f} m from the target, bearing {bearing:.0f}°)",
        f"orbit    {_path_text(doc)}; clearance {doc['clearance_m']:.1f} m",
        f"UAVs     {doc['n_uavs']}, phases {phases}",
        f"seen     {seen['initial']:.1%} -> {seen['optimised']:.1%}"
        f" of the target region, initial -> optimised orbit ({doc['method']},"
        f" {doc['los']} line of sight; plan.json visibility)",
        f"cost     {cost['initial']:.1f} -> {cost['optimised']:.1f} m"
        f" ({change:+.1%}, {cost['definition']})",
        f"sensor   {sensor.describe()}",
        f"unknown  {unknown['initial']:.1%} -> {unknown['optimised']:.1%} of the sight"
        f" lines leave the map's coverage ({area / 1e6:.3g} km²), counted as"
        f" {'not seen' if policy == 'blocked' else 'open sky'} (--unknown {policy})",
        *(f"note     {note}" for note in doc.get("notes", [])),
        f"time     plan {timing.get('plan', 0.0):.2f} s, map load {timing.get('load', 0.0):.2f} s",
    ]


def _path_text(doc: dict) -> str:
    """The orbit's radius, or the loiter shape and its tightest turn; altitude, direction."""
    altitude = f"at {doc['altitude_m']:.1f} m AMSL"
    if plan_shape_kind(doc) == "circle":
        return f"radius {doc['radius_m']:.0f} m {altitude}, counter-clockwise"
    loop = loop_from_plan_document(doc)
    way = "counter-clockwise"
    if loop.kind == "figure-eight":
        way = "one lobe counter-clockwise, the other clockwise"
    turn = loop.min_radius_of_curvature_m
    return f"{loop.describe()}, tightest turn {turn:.0f} m, {altitude}, {way}"
