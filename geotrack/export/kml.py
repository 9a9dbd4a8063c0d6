"""Plans as KML for Google Earth: orbit at altitude, UAVs, centre, target, target region.

The orbit (or loiter shape) is a closed ``LineString`` at the plan's altitude, extruded down to
the ground so its height reads at a glance; each UAV's entry point is a
``Point`` at altitude (extruded too). The orbit centre, the target and the
target region are clamped to the ground.

Altitudes: ``plan.json``'s ``altitude_m`` is above the vertical datum of the
DEM (about mean sea level), which is what KML's ``altitudeMode`` ``absolute``
means (Google Earth: above the EGM96 geoid). A World built without a DEM has
its ground at z = 0, so its altitudes are heights above the local ground:
write those with ``altitude_mode="relativeToGround"``.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Literal

import numpy as np
import shapely
from pyproj import Transformer

from geotrack.crs import LONLAT, parse_crs
from geotrack.export.plan_json import check_plan_document, read_plan_json
from geotrack.outputs.atomic import write_text
from geotrack.planner.result import Plan
from geotrack.planner.shapes import Circle, loop_from_plan_document

KML_NS = "http://www.opengis.net/kml/2.2"
AltitudeMode = Literal["absolute", "relativeToGround"]

# KML colours are aabbggrr.
_STYLES = {
    "orbit": {"LineStyle": {"color": "ff0000ff", "width": "3"}, "PolyStyle": {"color": "400000ff"}},
    "uav": {"IconStyle": {"color": "ff0000ff", "scale": "1.1"}, "LineStyle": {"color": "ff0000ff"}},
    "centre": {"IconStyle": {"color": "ffff00ff", "scale": "0.8"}},
    "target": {"IconStyle": {"color": "ff00ffff", "scale": "1.2"}},
    "region": {
        "LineStyle": {"color": "ff00ffff", "width": "2"},
        "PolyStyle": {"color": "5500ffff"},
    },
}


def plan_kml(
    plan: Plan | dict | str | os.PathLike,
    *,
    region: shapely.Geometry | None = None,
    altitude_mode: AltitudeMode = "absolute",
    n_vertices: int = 181,
) -> str:
    """The KML document of a plan.

    Parameters
    ----------
    plan : Plan, dict or path-like
        A :class:`Plan`, its ``to_dict()`` / ``plan.json`` document, or the
        path of a ``plan.json``.
    region : shapely.Geometry or None
        Target region in the plan's CRS (m), e.g.
        :func:`geotrack.export.plan_outputs.target_region` (the disc minus footprints, or road
        segments, drawn as lines);
        default: the disc of radius ``r_tgt_m`` around the target.
    altitude_mode : {"absolute", "relativeToGround"}
        KML altitude mode of the orbit and UAV points (see the module
        docstring).
    n_vertices : int
        Vertices of the orbit polyline, first == last.

    Returns
    -------
    str
        The KML text (UTF-8, KML 2.2).
    """
    doc = _document(plan)
    to_lonlat = Transformer.from_crs(parse_crs(doc["crs"], "plan crs"), LONLAT, always_xy=True)
    orbit = loop_from_plan_document(doc)
    alt = orbit.altitude_m
    phases = orbit.phases_rad
    ring = orbit.outline(n_vertices)
    orbit_lon, orbit_lat = to_lonlat.transform(ring[:, 0], ring[:, 1])
    uavs = orbit.uav_positions(0.0)
    uav_lon, uav_lat = to_lonlat.transform(uavs[:, 0], uavs[:, 1])
    centre_lon, centre_lat = to_lonlat.transform(*orbit.centre_xy)
    target = doc["target"]
    if region is None:
        region = shapely.Point(target["x"], target["y"]).buffer(float(doc["r_tgt_m"]), quad_segs=64)
    region_ll = shapely.transform(region, lambda xy: np.column_stack(to_lonlat.transform(*xy.T)))

    root = ET.Element("kml", xmlns=KML_NS)
    document = ET.SubElement(root, "Document")
    _text(document, "name", "geotrack plan")
    _text(document, "description", _summary(doc))
    for style_id, parts in _STYLES.items():
        style = ET.SubElement(document, "Style", id=style_id)
        for tag, fields in parts.items():
            sub = ET.SubElement(style, tag)
            for key, value in fields.items():
                _text(sub, key, value)

    size = f"r = {orbit.radius_m:.0f} m" if isinstance(orbit, Circle) else orbit.describe()
    circle = _placemark(document, "orbit", "orbit", f"{size} at {alt:.0f} m")
    line = ET.SubElement(circle, "LineString")
    _text(line, "extrude", "1")
    _text(line, "tessellate", "0")
    _text(line, "altitudeMode", altitude_mode)
    _text(line, "coordinates", _coords(orbit_lon, orbit_lat, ring[:, 2]))

    for k in range(len(phases)):
        mark = _placemark(
            document, f"UAV {k}", "uav", f"entry point, phase {np.degrees(phases[k]):.1f} deg"
        )
        point = ET.SubElement(mark, "Point")
        _text(point, "extrude", "1")
        _text(point, "altitudeMode", altitude_mode)
        _text(point, "coordinates", _coords([uav_lon[k]], [uav_lat[k]], [alt]))

    for name, style_id, lon, lat in (
        ("orbit centre", "centre", centre_lon, centre_lat),
        ("target", "target", target["lon"], target["lat"]),
    ):
        point = ET.SubElement(_placemark(document, name, style_id), "Point")
        _text(point, "altitudeMode", "clampToGround")
        _text(point, "coordinates", _coords([lon], [lat], [0.0]))

    area = _placemark(document, "target region", "region", f"r_tgt = {float(doc['r_tgt_m']):.0f} m")
    parts = shapely.get_parts(region_ll)
    kinds = shapely.get_type_id(parts)
    parts = parts[np.isin(kinds, (1, 3)) & ~shapely.is_empty(parts)]  # lines (roads), polygons
    holder = ET.SubElement(area, "MultiGeometry") if len(parts) != 1 else area
    for part in parts:
        (_polygon if shapely.get_type_id(part) == 3 else _line)(holder, part)

    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode")


def write_plan_kml(
    plan: Plan | dict | str | os.PathLike,
    path: str | os.PathLike,
    *,
    region: shapely.Geometry | None = None,
    altitude_mode: AltitudeMode = "absolute",
) -> Path:
    """Write :func:`plan_kml` to ``path`` (``.kml``) atomically.

    Parameters
    ----------
    plan : Plan, dict or path-like
        The plan, its ``plan.json`` document or the path of a ``plan.json``.
    path : path-like
        Output ``.kml`` file.
    region : shapely.Geometry or None
        Target region in the plan's CRS (m); default the ``r_tgt_m`` disc.
    altitude_mode : {"absolute", "relativeToGround"}
        KML altitude mode of the orbit (``"relativeToGround"`` for a World
        without DEM).

    Returns
    -------
    Path
        ``path``.
    """
    return write_text(path, plan_kml(plan, region=region, altitude_mode=altitude_mode))


def _document(plan: Plan | dict | str | os.PathLike) -> dict:
    if isinstance(plan, Plan):
        return plan.to_dict()
    if isinstance(plan, dict):
        return check_plan_document(plan)
    return read_plan_json(plan)


def _summary(doc: dict) -> str:
    vis = doc.get("visibility", {})
    loop = loop_from_plan_document(doc)
    path = (
        f"an orbit of radius {float(doc['radius_m']):.0f} m"
        if isinstance(loop, Circle)
        else f"a loop: {loop.describe()}"
    )
    parts = [
        f"{doc.get('n_uavs', len(doc['phases_deg']))} UAV(s) on {path} at "
        f"{float(doc['altitude_m']):.0f} m",
        "phases " + ", ".join(f"{float(p):.1f}" for p in doc["phases_deg"]) + " deg",
        f"CRS {doc['crs']}",
    ]
    if {"initial", "optimised"} <= vis.keys():
        parts.append(
            f"visibility {float(vis['optimised']):.3f} (centred orbit {float(vis['initial']):.3f})"
        )
    return "; ".join(parts)


def _text(parent: ET.Element, tag: str, text: str) -> ET.Element:
    el = ET.SubElement(parent, tag)
    el.text = text
    return el


def _placemark(parent: ET.Element, name: str, style: str, description: str = "") -> ET.Element:
    mark = ET.SubElement(parent, "Placemark")
    _text(mark, "name", name)
    if description:
        _text(mark, "description", description)
    _text(mark, "styleUrl", f"#{style}")
    return mark


def _coords(lon, lat, alt) -> str:
    return " ".join(f"{x:.7f},{y:.7f},{z:.2f}" for x, y, z in zip(lon, lat, alt, strict=True))


def _line(parent: ET.Element, line: shapely.LineString) -> None:
    el = ET.SubElement(parent, "LineString")
    _text(el, "tessellate", "1")
    _text(el, "altitudeMode", "clampToGround")
    xy = np.asarray(line.coords)[:, :2]
    _text(el, "coordinates", _coords(xy[:, 0], xy[:, 1], np.zeros(len(xy))))


def _polygon(parent: ET.Element, poly: shapely.Polygon) -> None:
    el = ET.SubElement(parent, "Polygon")
    _text(el, "tessellate", "1")
    _text(el, "altitudeMode", "clampToGround")
    for tag, ring in [("outerBoundaryIs", poly.exterior)] + [
        ("innerBoundaryIs", r) for r in poly.interiors
    ]:
        xy = np.asarray(ring.coords)[:, :2]
        lr = ET.SubElement(ET.SubElement(el, tag), "LinearRing")
        _text(lr, "coordinates", _coords(xy[:, 0], xy[:, 1], np.zeros(len(xy))))
