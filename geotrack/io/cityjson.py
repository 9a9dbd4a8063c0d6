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

import os
import re
from collections import Counter
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pyproj import CRS

from geotrack.crs import check_units, parse_crs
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
from geotrack.io.cityjson_schema import (
    BOUNDARY_DEPTH,
    GROUND_TYPES,
    OBSTACLE_TYPES,
    SURFACE_TYPES,
    TUNNEL_TYPES,
    VEGETATION_TYPES,
    check_cityjson,
    check_feature,
)
from geotrack.io.report import LoadReport
from geotrack.io.schema import load_json, parse_json, where

CITYJSON_SUFFIXES = (".city.json", ".city.jsonl", ".jsonl")
"""File names ending like this are CityJSON (``.json`` files are sniffed)."""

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


def _load_documents(path: Path) -> tuple[dict, list[tuple[dict, str]]]:
    """(header, [(document, where it is)]): one document for CityJSON (``""``), one per
    feature for CityJSONSeq (``"line N: "``), each checked against the schema
    (:mod:`geotrack.io.cityjson_schema`)."""
    name = str(path)
    if not path.name.lower().endswith(".jsonl"):
        doc = load_json(path, "a CityJSON file")
        if not isinstance(doc, dict) or doc.get("type") != "CityJSON":
            raise InputError(f'{path}: not a CityJSON file (no "type": "CityJSON")')
        check_cityjson(doc, name)
        return doc, [(doc, "")]
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read the file ({exc})") from None
    lines = [(n, line) for n, line in enumerate(text.splitlines(), 1) if line.strip()]
    if not lines:
        raise InputError(f"{path}: not a CityJSON file (empty)")
    what = "a CityJSONSeq file"
    header = parse_json(lines[0][1], path, what, line=lines[0][0])
    if not isinstance(header, dict) or header.get("type") != "CityJSON":
        raise InputError(f"{path}: not a CityJSON file (the first line of a CityJSONSeq must be "
                         "a CityJSON header)")  # fmt: skip
    check_cityjson(header, name, header=True)
    if header.get("CityObjects"):
        raise InputError(f"{path}: line 1: a CityJSONSeq header must have no city objects")
    features = []
    for n, line in lines[1:]:
        feature = parse_json(line, path, what, line=n)
        check_feature(feature, name, n)
        assert isinstance(feature, dict)
        features.append((feature, f"line {n}: "))
    return header, features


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


def _vertices(doc: dict, transform: dict | None, path: Path, at: str) -> NDArray[np.float64]:
    """A document's vertices (m): ``transform`` applied, all finite (or refused)."""
    v = np.asarray(doc["vertices"], dtype=np.float64).reshape(-1, 3)
    if transform:
        v = v * np.asarray(transform["scale"], float) + np.asarray(transform["translate"], float)
    if not np.isfinite(v).all():
        raise InputError(f"{path}: {at}vertices: not finite once the transform is applied")
    return v


def _max_index(boundaries: list, depth: int) -> int:
    """The largest vertex index of ``boundaries`` nested ``depth`` deep (-1 if none)."""
    items = boundaries
    for _ in range(depth - 1):
        items = [x for sub in items for x in sub]
    return max(items, default=-1)


def _check_indices(
    geoms: list, oid: str, at: str, n_vertices: int, n_templates: int, path: Path
) -> None:
    """Refuse a geometry of object ``oid`` whose indices point past what exists."""
    for j, g in enumerate(geoms):
        here = f"{path}: {at}{where(('CityObjects', oid, 'geometry', j))}"
        if g["type"] == "GeometryInstance":
            if g["template"] >= n_templates:
                raise InputError(
                    f"{here}.template: refers to template {g['template']}, but "
                    f"geometry-templates has {n_templates}"
                )
            top = g["boundaries"][0]
        else:
            top = _max_index(g["boundaries"], BOUNDARY_DEPTH[g["type"]])
        if top >= n_vertices:
            raise InputError(
                f"{here}.boundaries: vertex index {top} refers to a vertex that does not exist "
                f"({n_vertices} vertices)"
            )


def _lod_value(lod: object) -> float:
    try:
        return float(str(lod))
    except ValueError:
        return -1.0


def _surfaces(geom: dict) -> tuple[list, list]:
    """(surfaces, semantic values) of a surface-type geometry, flattened to faces (the
    schema has checked that ``semantics.values`` has the shape of the surfaces)."""
    faces = geom["boundaries"]
    values = (geom.get("semantics") or {}).get("values")
    for _ in range(BOUNDARY_DEPTH[geom["type"]] - 3):  # Solid: shells; MultiSolid: solids
        faces = [s for part in faces for s in part]
        values = None if values is None else [v for part in values for v in part]
    return faces, [None] * len(faces) if values is None else values


def _is_ground(geom: dict, value: int | None) -> bool:
    if value is None:
        return False
    return geom["semantics"]["surfaces"][value]["type"] == "GroundSurface"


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
    version = header["version"]
    if lod != "highest" and _lod_value(lod) < 0:
        raise InputError(f"lod: expected 'highest' or a number such as 1.2 or 2.2, got {lod!r}")
    horizontal = file_crs(header, crs, path)
    transform = header.get("transform")
    templates = header.get("geometry-templates") or {"templates": [], "vertices-templates": []}
    template_geoms = templates["templates"]
    template_vertices = np.asarray(templates["vertices-templates"], float).reshape(-1, 3)
    for k, t in enumerate(template_geoms):
        top = _max_index(t["boundaries"], BOUNDARY_DEPTH[t["type"]])
        if top >= len(template_vertices):
            raise InputError(
                f"{path}: geometry-templates.templates[{k}].boundaries: vertex index {top} refers "
                f"to a vertex that does not exist ({len(template_vertices)} template vertices)"
            )

    blocks: list[NDArray] = []
    n_vertices = 0
    rows: list[dict] = []
    veg_rows: list[dict] = []
    faces, veg_faces, tin = Faces(), Faces(), Faces()
    counts: Counter = Counter()
    parents: dict[str, str] = {}
    for doc, at in docs:
        verts = _vertices(doc, transform, path, at)
        blocks.append(verts)
        offset = n_vertices
        n_vertices += len(verts)
        for oid, obj in doc["CityObjects"].items():
            kind = obj["type"]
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
            _check_indices(geoms, oid, at, len(verts), len(template_geoms), path)
            chosen, why = _choose_lod(geoms, template_geoms, lod)
            if not chosen:
                counts[(kind, why)] += 1
                continue
            owner = len(table) if table is not None else -1
            before = len(target.face_owner)
            for geom in chosen:
                if geom["type"] == "GeometryInstance":
                    base, v_new = _instance(geom, template_geoms, template_vertices, verts)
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
    if len(vertices):
        lo, hi = vertices[:, :2].min(axis=0), vertices[:, :2].max(axis=0)
        check_units([lo[0], lo[1], hi[0], hi[1]], horizontal, f"{path}: vertices")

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
    """The geometries of the wanted LoD, or ``([], why)`` (indices already checked)."""

    def own(g: dict) -> dict:
        return templates[g["template"]] if g["type"] == "GeometryInstance" else g

    usable = [g for g in geoms if own(g)["type"] in SURFACE_TYPES]
    if not usable:
        return [], "no surface geometry (points or lines only)"
    levels = np.array([_lod_value(own(g).get("lod")) for g in usable])
    if lod == "highest" and levels.max() < 1.0:
        return [], "only LoD0 geometry (a footprint without height)"
    want = levels.max() if lod == "highest" else _lod_value(lod)
    chosen = [g for g, lv in zip(usable, levels, strict=True) if abs(lv - want) < 1e-9]
    if not chosen:
        return [], f"no LoD {lod} geometry"
    return chosen, ""


def _instance(geom: dict, templates: list, tverts: NDArray, verts: NDArray) -> tuple[dict, NDArray]:
    """(template geometry, its vertices placed by the instance's matrix and reference point)."""
    base = templates[geom["template"]]
    ref = verts[geom["boundaries"][0]]
    m = np.asarray(geom.get("transformationMatrix", np.eye(4).ravel()), float).reshape(4, 4)
    return base, tverts @ m[:3, :3].T + m[:3, 3] + ref  # affine (checked by the schema)


def _add_geometry(target: Faces, geom: dict, owner: int, offset: int) -> None:
    surfaces, values = _surfaces(geom)
    for rings, value in zip(surfaces, values, strict=True):
        target.add_surface(rings, owner, _is_ground(geom, value), offset)


# ----------------------------------------------------------------------------- triangulation
