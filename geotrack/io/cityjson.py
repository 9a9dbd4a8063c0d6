"""CityJSON 3-D city models (1.0, 1.1, 2.0 and CityJSONSeq) as obstacles.

What is read
------------
* Files: ``.city.json`` and any ``.json`` whose top level says
  ``"type": "CityJSON"``; CityJSONSeq (``.city.jsonl`` / ``.jsonl``: a
  ``CityJSON`` header line, then one ``CityJSONFeature`` per line with its own
  vertices, in the header's ``transform``).
* Vertices: integers times ``transform.scale`` plus ``transform.translate``
  (CityJSON 1.1 and 2.0 always have one; 1.0 may store plain coordinates).
  Templates (``geometry-templates``) are instanced by ``GeometryInstance``:
  template vertex ``v`` becomes ``M @ v + p``, ``M`` the 4 x 4
  ``transformationMatrix`` (row-major) and ``p`` the reference vertex.
* Object types: :data:`OBSTACLE_TYPES` (``Building``, ``BuildingPart``,
  ``Bridge``, ...) become obstacles, :data:`TUNNEL_TYPES` only with
  ``include_tunnels=True`` (a tunnel is mostly underground),
  :data:`VEGETATION_TYPES` (``PlantCover``, ``SolitaryVegetationObject``) the
  model's vegetation, ``TINRelief`` ground points; every other type (roads,
  land use, water, ...) is skipped and counted.
* Geometry types ``MultiSurface``, ``CompositeSurface``, ``Solid`` (all
  shells), ``MultiSolid``, ``CompositeSolid`` and ``GeometryInstance`` of
  those; points and lines are skipped and counted. Level of detail: per
  object, the geometries of the highest LoD (``lod="highest"``), or of the
  LoD asked for (``"1.2"``, ``"2.2"``, ...; objects without it are skipped
  and counted). An object with LoD0 only (a footprint or roof outline
  without a solid) is skipped and counted too.
* Faces (planar polygons with holes, convex or not) are triangulated by
  :func:`mapbox_earcut.triangulate_float64` after projection onto the
  coordinate plane most parallel to the face (the plane of its Newell
  normal); triangles keep the face's orientation, so the outward normals of
  a solid stay outward.

CRS and heights
---------------
The CRS comes from ``metadata.referenceSystem`` (``urn:ogc:def:crs:EPSG::7415``,
``https://www.opengis.net/def/crs/EPSG/0/2056``, ...); a compound CRS (such as
EPSG:7415, RD New + NAP) gives its horizontal part, heights are used as given
(absolute, on the file's vertical datum). A file without one is an error
unless ``crs=`` says what it is in.

Footprints and ground
---------------------
Every obstacle object gets a 2-D footprint for sampling (no target inside)
and for plots: the union of its ``GroundSurface`` faces when it has any, else
the union of the vertical projection of its triangles. Its ``ground_m`` is the
lowest vertex of its whole building (the root object and every part below it),
so a ``BuildingPart`` lifted above the ground (an overhang) has
``min_height_m > 0``. :attr:`CityModel.ground_points` (the vertices of the
ground surfaces, the footprint corners of buildings without one at their
ground height, and ``TINRelief`` vertices) give the ground between buildings
when there is no DEM.
"""

from __future__ import annotations

import json
import os
import re
from collections import Counter
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pyproj import CRS

from geotrack.crs import parse_crs
from geotrack.errors import InputError
from geotrack.io.cityjson_faces import (
    Faces,
    face_footprints,
    ground_points,
    ground_surfaces,
    subset_triangles,
    triangulate_faces,
)
from geotrack.io.cityjson_model import CityModel
from geotrack.io.report import LoadReport

CITYJSON_SUFFIXES = (".city.json", ".city.jsonl", ".jsonl")
"""File names ending like this are CityJSON (``.json`` files are sniffed)."""

SUPPORTED_VERSIONS = ("1.0", "1.1", "2.0")

OBSTACLE_TYPES = frozenset(
    {
        "Building",
        "BuildingPart",
        "BuildingInstallation",
        "BuildingConstructiveElement",
        "Bridge",
        "BridgePart",
        "BridgeInstallation",
        "BridgeConstructiveElement",
        "OtherConstruction",
        "CityFurniture",
        "GenericCityObject",
    }
)
"""City object types that block a line of sight."""

TUNNEL_TYPES = frozenset(
    {"Tunnel", "TunnelPart", "TunnelInstallation", "TunnelConstructiveElement"}
)
"""Obstacles only when asked for (``include_tunnels=True``)."""

VEGETATION_TYPES = frozenset({"PlantCover", "SolitaryVegetationObject"})
"""The model's vegetation (returned apart: foliage is not a wall)."""

GROUND_TYPES = frozenset({"TINRelief"})
"""Terrain in the model: its vertices are ground points."""

SURFACE_TYPES = ("MultiSurface", "CompositeSurface", "Solid", "MultiSolid", "CompositeSolid")

_EPSG = re.compile(r"EPSG(?:/\d+/|::|:)(\d+)", re.IGNORECASE)
_SNIFF = re.compile(rb'"type"\s*:\s*"CityJSON"')


def is_cityjson_path(path: str | os.PathLike) -> bool:
    """True for ``.city.json`` / ``.city.jsonl`` / ``.jsonl`` files and for ``.json``
    files whose first 64 kB say ``"type": "CityJSON"``."""
    name = str(path).lower()
    if name.endswith(CITYJSON_SUFFIXES):
        return True
    if name.endswith(".json") and Path(path).is_file():
        with open(path, "rb") as f:
            return _SNIFF.search(f.read(65536)) is not None
    return False


# ----------------------------------------------------------------------------- reading


def _load_documents(path: Path) -> tuple[dict, list[dict]]:
    """(header, documents): one document for CityJSON, one per feature for CityJSONSeq."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read the file ({exc})") from None
    try:
        if not path.name.lower().endswith(".jsonl"):
            doc = json.loads(text)
        else:
            lines = [line for line in text.splitlines() if line.strip()]
            header = json.loads(lines[0]) if lines else {}
            if not isinstance(header, dict) or header.get("type") != "CityJSON":
                raise ValueError("the first line of a CityJSONSeq must be a CityJSON header")
            if header.get("CityObjects"):
                raise ValueError("a CityJSONSeq header must have no city objects")
            features = [json.loads(line) for line in lines[1:]]
            bad = [f.get("type") for f in features if f.get("type") != "CityJSONFeature"]
            if bad:
                raise ValueError(f"line of type {bad[0]!r} where a CityJSONFeature was expected")
            return header, features
    except (json.JSONDecodeError, ValueError, AttributeError) as exc:
        raise InputError(f"{path}: not a CityJSON file ({' '.join(str(exc).split())})") from None
    if not isinstance(doc, dict) or doc.get("type") != "CityJSON":
        raise InputError(f'{path}: not a CityJSON file (no "type": "CityJSON")')
    return doc, [doc]


def horizontal_crs(crs: CRS) -> CRS:
    """The horizontal part of a compound CRS (EPSG:7415 -> EPSG:28992); ``crs`` otherwise."""
    if crs.is_compound:
        return next((c for c in crs.sub_crs_list if c.is_projected or c.is_geographic), crs)
    return crs


def file_crs(header: dict, crs: object | None, path: Path) -> CRS:
    """The horizontal CRS of a CityJSON header (``metadata.referenceSystem``), else ``crs``."""
    ref = (header.get("metadata") or {}).get("referenceSystem")
    if ref:
        match = _EPSG.search(str(ref))
        if match is None:
            found = parse_crs(ref, str(path))
        else:
            found = parse_crs(f"EPSG:{match.group(1)}", str(path))
    elif crs is not None:
        found = parse_crs(crs, "crs")
    else:
        raise InputError(
            f"{path}: CityJSON file has no metadata.referenceSystem; say which CRS it is in"
        )
    found = horizontal_crs(found)
    if not found.is_projected:
        raise InputError(f"{path}: CityJSON CRS {found.name} is not a projected metric CRS")
    return found


def _vertices(doc: dict, transform: dict | None, path: Path) -> NDArray[np.float64]:
    v = np.asarray(doc.get("vertices", []), dtype=np.float64).reshape(-1, 3)
    if transform:
        try:
            v = v * np.asarray(transform["scale"], float) + np.asarray(
                transform["translate"], float
            )
        except (KeyError, ValueError) as exc:
            raise InputError(f"{path}: bad CityJSON transform ({exc})") from None
    return v


def _lod_value(lod: object) -> float:
    try:
        return float(str(lod))
    except ValueError:
        return -1.0


def _surfaces(geom: dict) -> tuple[list, list]:
    """(surfaces, semantic values) of a surface-type geometry, flattened to faces."""
    b = geom.get("boundaries") or []
    values = (geom.get("semantics") or {}).get("values")
    kind = geom["type"]
    if kind in ("MultiSurface", "CompositeSurface"):
        faces, vals = b, values if values is not None else [None] * len(b)
    elif kind == "Solid":
        faces = [s for shell in b for s in shell]
        vals = [v for shell in values for v in shell] if values else [None] * len(faces)
    else:  # MultiSolid, CompositeSolid
        faces = [s for solid in b for shell in solid for s in shell]
        if values:
            vals = [v for solid in values for shell in solid for v in shell]
        else:
            vals = [None] * len(faces)
    return faces, vals


def _is_ground(geom: dict, value) -> bool:
    surfaces = (geom.get("semantics") or {}).get("surfaces") or []
    if value is None or not isinstance(value, int) or value >= len(surfaces):
        return False
    return surfaces[value].get("type") == "GroundSurface"


def read_cityjson(
    path: str | os.PathLike,
    *,
    crs: object | None = None,
    lod: str = "highest",
    include_tunnels: bool = False,
    report: LoadReport | None = None,
) -> CityModel:
    """Read a CityJSON or CityJSONSeq file (see the module docstring).

    Parameters
    ----------
    path : str or path-like
        The file.
    crs : CRS-like, optional
        CRS of a file without ``metadata.referenceSystem`` (ignored otherwise).
    lod : str
        ``"highest"`` (per object) or a level of detail such as ``"1.2"``, ``"2.2"``.
    include_tunnels : bool
        Treat tunnels as obstacles.
    report : LoadReport, optional
        ``sources``, ``read`` (city objects), ``skipped`` (by type and
        reason) and a note with the counts by type.

    Returns
    -------
    CityModel
        In the file's horizontal CRS.

    Raises
    ------
    InputError
        Missing or unreadable file, not CityJSON, an unsupported version, no
        CRS, bad vertex indices, or no obstacle or vegetation at all.
    """
    report = report if report is not None else LoadReport()
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    header, docs = _load_documents(path)
    version = str(header.get("version", ""))
    if not any(version == v or version.startswith(v + ".") for v in SUPPORTED_VERSIONS):
        raise InputError(
            f"{path}: CityJSON version {version or '(none)'} is not supported "
            f"({', '.join(SUPPORTED_VERSIONS)})"
        )
    if lod != "highest" and _lod_value(lod) < 0:
        raise InputError(f"lod: expected 'highest' or a number such as 1.2 or 2.2, got {lod!r}")
    horizontal = file_crs(header, crs, path)
    transform = header.get("transform")
    templates = header.get("geometry-templates") or {}
    template_geoms = templates.get("templates") or []
    template_vertices = np.asarray(templates.get("vertices-templates") or [], float).reshape(-1, 3)

    blocks: list[NDArray] = []
    n_vertices = 0
    rows: list[dict] = []
    veg_rows: list[dict] = []
    faces, veg_faces, tin = Faces(), Faces(), Faces()
    counts: Counter = Counter()
    parents: dict[str, str] = {}
    for doc in docs:
        verts = _vertices(doc, transform, path)
        blocks.append(verts)
        offset = n_vertices
        n_vertices += len(verts)
        objects = doc.get("CityObjects") or {}
        for oid, obj in objects.items():
            kind = str(obj.get("type", "?"))
            if obj.get("parents"):
                parents[oid] = obj["parents"][0]
            if kind in OBSTACLE_TYPES or (include_tunnels and kind in TUNNEL_TYPES):
                target, table = faces, rows
            elif kind in VEGETATION_TYPES:
                target, table = veg_faces, veg_rows
            elif kind in GROUND_TYPES:
                target, table = tin, None
            elif kind in TUNNEL_TYPES:
                counts[(kind, "tunnel (not an obstacle unless asked)")] += 1
                continue
            else:
                counts[(kind, "not an obstacle")] += 1
                continue
            geoms = obj.get("geometry") or []
            if not geoms:
                why = "no geometry (drawn by its parts)" if obj.get("children") else "no geometry"
                counts[(kind, why)] += 1
                continue
            chosen, why = _choose_lod(geoms, template_geoms, lod)
            if not chosen:
                counts[(kind, why)] += 1
                continue
            owner = len(table) if table is not None else -1
            before = len(target.face_owner)
            for geom in chosen:
                if geom["type"] == "GeometryInstance":
                    base, v_new = _instance(geom, template_geoms, template_vertices, verts, path)
                    blocks.append(v_new)
                    _add_geometry(target, base, owner, n_vertices)
                    n_vertices += len(v_new)
                else:
                    _add_geometry(target, geom, owner, offset)
            if len(target.face_owner) == before:
                counts[(kind, "no surface geometry (points or lines only)")] += 1
                continue
            if table is not None:
                table.append({"id": oid, "type": kind, "lod": str(chosen[0].get("lod", ""))})
            counts[(kind, "ground" if table is None else "kept")] += 1
    vertices = np.concatenate(blocks) if blocks else np.zeros((0, 3))
    for f in (faces, veg_faces, tin):
        if f.index and (min(f.index) < 0 or max(f.index) >= len(vertices)):
            raise InputError(f"{path}: a CityJSON boundary refers to a vertex that does not exist")

    tri, tri_face = triangulate_faces(vertices, faces)
    vtri, vtri_face = triangulate_faces(vertices, veg_faces)
    footprints = face_footprints(vertices, faces, tri, tri_face, rows, horizontal)
    footprints = ground_surfaces(footprints, parents, counts)
    vegetation = face_footprints(vertices, veg_faces, vtri, vtri_face, veg_rows, horizontal)
    ground = ground_points(vertices, faces, footprints, tin)
    keep = footprints.geometry.notna().to_numpy()
    keep_veg = vegetation.geometry.notna().to_numpy()
    for kind in footprints.loc[~keep, "type"]:
        counts[(kind, "kept")] -= 1
        counts[(kind, "faces all vertical or degenerate")] += 1
    tri_owner = np.asarray(faces.face_owner, dtype=np.int64)[tri_face]
    veg_owner = np.asarray(veg_faces.face_owner, dtype=np.int64)[vtri_face]
    tri, tri_owner = subset_triangles(tri, tri_owner, keep)
    vtri, veg_owner = subset_triangles(vtri, veg_owner, keep_veg)
    footprints = footprints[keep].reset_index(drop=True)
    vegetation = vegetation[keep_veg].reset_index(drop=True)

    counts = +counts
    report.sources.append(str(path))
    report.read += sum(counts.values())
    for (kind, outcome), n in counts.items():
        if outcome not in ("kept", "ground"):
            report.skip(f"CityJSON {kind}: {outcome}", n)
    by_type: Counter[str] = Counter()
    for (kind, outcome), n in counts.items():
        if outcome in ("kept", "ground"):
            by_type[kind] += n
    kept = ", ".join(f"{n} {kind}" for kind, n in by_type.most_common()) or "none"
    report.note(f"{path.name}: CityJSON {version}, {sum(counts.values())} objects, used {kept}")
    if len(footprints) == 0 and len(vegetation) == 0:
        raise InputError(f"{path}: no obstacle or vegetation objects with surfaces")
    return CityModel(
        crs=horizontal,
        footprints=footprints,
        vertices=vertices,
        triangles=tri,
        triangle_object=tri_owner,
        vegetation=vegetation,
        vegetation_triangles=vtri,
        vegetation_object=veg_owner,
        ground_points=ground,
        source=str(path),
        version=version,
        counts=counts,
    )


def _choose_lod(geoms: list, templates: list, lod: str) -> tuple[list, str]:
    """The geometries of the wanted LoD, or ``([], why)``."""

    def level(g: dict) -> float:
        if g.get("type") == "GeometryInstance":
            i = g.get("template")
            return (
                _lod_value(templates[i].get("lod"))
                if isinstance(i, int) and i < len(templates)
                else -1.0
            )
        return _lod_value(g.get("lod"))

    def surface(g: dict) -> bool:
        if g.get("type") == "GeometryInstance":
            i = g.get("template")
            return (
                isinstance(i, int)
                and i < len(templates)
                and templates[i]["type"] in (SURFACE_TYPES)
            )
        return g.get("type") in SURFACE_TYPES

    usable = [g for g in geoms if surface(g)]
    if not usable:
        return [], "no surface geometry (points or lines only)"
    levels = np.array([level(g) for g in usable])
    if lod == "highest" and levels.max() < 1.0:
        return [], "only LoD0 geometry (a footprint without height)"
    want = levels.max() if lod == "highest" else _lod_value(lod)
    chosen = [g for g, lv in zip(usable, levels, strict=True) if abs(lv - want) < 1e-9]
    if not chosen:
        return [], f"no LoD {lod} geometry"
    return chosen, ""


def _instance(geom: dict, templates: list, tverts: NDArray, verts: NDArray, path: Path):
    """(template geometry, its vertices placed by the instance's matrix and reference point)."""
    try:
        base = templates[geom["template"]]
        ref = verts[geom["boundaries"][0]]
        m = np.asarray(geom.get("transformationMatrix", np.eye(4).ravel()), float).reshape(4, 4)
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: bad GeometryInstance ({exc!r})") from None
    homogeneous = np.column_stack([tverts, np.ones(len(tverts))])
    placed = homogeneous @ m.T
    return base, placed[:, :3] / placed[:, 3:4] + ref


def _add_geometry(target: Faces, geom: dict, owner: int, offset: int) -> None:
    surfaces, values = _surfaces(geom)
    for rings, value in zip(surfaces, values, strict=False):
        target.add_surface(rings, owner, _is_ground(geom, value), offset)


# ----------------------------------------------------------------------------- triangulation
