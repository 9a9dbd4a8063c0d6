"""Hand-built CityJSON models for the tests, written in every supported version.

A model is a list of city objects, each ``(id, type, geometries, extra)`` with
geometries ``(lod, solid boundaries as lists of faces of rings of (x, y, z)
local metres, semantic type per face)``. :func:`write_cityjson` turns it into
a CityJSON 1.0 / 1.1 / 2.0 file or a CityJSONSeq (vertices deduplicated,
integer vertices with a ``transform`` from 1.1 on, the EPSG code in the form
each version uses).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from conftest import DEFAULT_ORIGIN

EPSG = 32633


def prism(rings_xy: list, z0: float, z1: float) -> tuple[list, list]:
    """A vertical prism over a footprint with holes: (faces, semantic types).

    ``rings_xy[0]`` is the exterior (counter-clockwise seen from above), the
    others holes (clockwise). Faces are oriented outwards (counter-clockwise
    seen from outside), as CityJSON requires.
    """
    floor = [[(x, y, z0) for x, y in ring[::-1]] for ring in rings_xy]
    roof = [[(x, y, z1) for x, y in ring] for ring in rings_xy]
    faces, kinds = [floor, roof], ["GroundSurface", "RoofSurface"]
    for ring in rings_xy:
        for (ax, ay), (bx, by) in zip(ring, ring[1:] + ring[:1], strict=True):
            faces.append([[(ax, ay, z0), (bx, by, z0), (bx, by, z1), (ax, ay, z1)]])
            kinds.append("WallSurface")
    return faces, kinds


def box(x0: float, y0: float, x1: float, y1: float, z0: float, z1: float) -> tuple[list, list]:
    """A box solid (see :func:`prism`)."""
    return prism([[(x0, y0), (x1, y0), (x1, y1), (x0, y1)]], z0, z1)


def gable(x0: float, y0: float, x1: float, y1: float, eave: float, ridge: float):
    """A gable-roofed house: ridge along y at the middle of x, walls up to ``eave``."""
    xm = (x0 + x1) / 2
    faces = [
        [[(x0, y0, 0.0), (x0, y1, 0.0), (x1, y1, 0.0), (x1, y0, 0.0)]],  # floor
        [[(x0, y0, 0.0), (x1, y0, 0.0), (x1, y0, eave), (xm, y0, ridge), (x0, y0, eave)]],
        [[(x1, y1, 0.0), (x0, y1, 0.0), (x0, y1, eave), (xm, y1, ridge), (x1, y1, eave)]],
        [[(x1, y0, 0.0), (x1, y1, 0.0), (x1, y1, eave), (x1, y0, eave)]],
        [[(x0, y1, 0.0), (x0, y0, 0.0), (x0, y0, eave), (x0, y1, eave)]],
        [[(x1, y0, eave), (x1, y1, eave), (xm, y1, ridge), (xm, y0, ridge)]],  # east roof
        [[(x0, y1, eave), (x0, y0, eave), (xm, y0, ridge), (xm, y1, ridge)]],  # west roof
    ]
    kinds = ["GroundSurface"] + ["WallSurface"] * 4 + ["RoofSurface"] * 2
    return faces, kinds


def _encode(geometries, vertex_index, version: str) -> list[dict]:
    out = []
    for lod, (faces, kinds) in geometries:
        boundaries = [[[vertex_index(p) for p in ring] for ring in face] for face in faces]
        types = sorted(set(kinds))
        out.append(
            {
                "type": "Solid",
                "lod": float(lod) if version == "1.0" else str(lod),
                "boundaries": [boundaries],
                "semantics": {
                    "surfaces": [{"type": t} for t in types],
                    "values": [[types.index(k) for k in kinds]],
                },
            }
        )
    return out


def _document(objects, version: str, extra: dict | None = None) -> tuple[dict, list]:
    vertices: list[tuple] = []
    index: dict[tuple, int] = {}

    def vertex_index(p) -> int:
        key = tuple(round(float(c), 3) for c in p)
        if key not in index:
            index[key] = len(vertices)
            vertices.append(key)
        return index[key]

    city_objects = {}
    for oid, kind, geometries, more in objects:
        obj = {"type": kind, "geometry": _encode(geometries, vertex_index, version)}
        obj.update(more or {})
        city_objects[oid] = obj
    doc = {"type": "CityJSON", "version": version, "CityObjects": city_objects}
    ox, oy = DEFAULT_ORIGIN
    if version == "1.0":
        doc["metadata"] = {"referenceSystem": f"urn:ogc:def:crs:EPSG::{EPSG}"}
        doc["vertices"] = [[x + ox, y + oy, z] for x, y, z in vertices]
    else:
        doc["metadata"] = {"referenceSystem": f"https://www.opengis.net/def/crs/EPSG/0/{EPSG}"}
        doc["transform"] = {"scale": [0.001, 0.001, 0.001], "translate": [ox, oy, 0.0]}
        doc["vertices"] = [[round(c * 1000) for c in v] for v in vertices]
    doc.update(extra or {})
    return doc, vertices


def write_cityjson(directory, objects, version: str = "2.0", name: str | None = None, **extra):
    """Write ``objects`` as CityJSON ``version`` ("1.0", "1.1", "2.0" or "seq")."""
    directory = Path(directory)
    if version == "seq":
        path = directory / (name or "model.city.jsonl")
        header, _ = _document([], "2.0")
        header["CityObjects"], header["vertices"] = {}, []
        lines = [json.dumps(header)]
        for obj in objects:
            doc, _ = _document([obj], "2.0")
            lines.append(
                json.dumps(
                    {
                        "type": "CityJSONFeature",
                        "id": obj[0],
                        "CityObjects": doc["CityObjects"],
                        "vertices": doc["vertices"],
                    }
                )
            )
        path.write_text("\n".join(lines) + "\n")
        return path
    path = directory / (name or f"model-{version}.city.json")
    doc, _ = _document(objects, version, extra)
    path.write_text(json.dumps(doc))
    return path


def winding_number(vertices: np.ndarray, triangles: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Generalised winding number of a triangle surface at ``points`` (Van Oosterom &
    Strackee's solid angle): 1 inside and 0 outside a closed, outward-oriented surface
    (T-junctions do not matter), fractional where the surface has holes."""
    a = vertices[triangles[:, 0]][None] - points[:, None]
    b = vertices[triangles[:, 1]][None] - points[:, None]
    c = vertices[triangles[:, 2]][None] - points[:, None]
    la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
    det = np.einsum("pti,pti->pt", a, np.cross(b, c))
    den = (
        la * lb * lc
        + np.einsum("pti,pti->pt", a, b) * lc
        + np.einsum("pti,pti->pt", b, c) * la
        + np.einsum("pti,pti->pt", c, a) * lb
    )
    return (2.0 * np.arctan2(det, den)).sum(axis=1) / (4.0 * np.pi)
