"""The schema of the parts of a CityJSON document that geotrack reads (1.0, 1.1, 2.0, CityJSONSeq).

Checked by :func:`check_cityjson` / :func:`check_feature` (with
:mod:`geotrack.io.schema`) before :func:`geotrack.io.cityjson.read_cityjson`
reads anything: the document's types, the depth of every ``boundaries``
(by geometry type), vertex indices (integers >= 0), vertices (``[x, y, z]``,
finite; integers from 1.1 on, when a ``transform`` is required), the
``transform`` (a scale > 0), ``semantics`` (its ``values`` shaped like the
surfaces of ``boundaries``, each ``null`` or the index of one of its
``surfaces``), ``geometry-templates`` and a ``GeometryInstance``'s
``transformationMatrix`` (16 finite numbers, an affine transform that does
not flatten the template). City objects of types geotrack does not read
(roads, land use, ...) are checked only for ``type``, ``parents`` and
``children``.

Examples
--------
>>> doc = {"type": "CityJSON", "version": "2.0", "CityObjects": {"b": {"type": "Building",
...        "geometry": [{"type": "Solid", "lod": "1", "boundaries": [[[0, 1, 2]]]}]}},
...        "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
...        "transform": {"scale": [1, 1, 1], "translate": [0, 0, 0]}}
>>> try:
...     check_cityjson(doc, "a.city.json")
... except InputError as exc:
...     print(exc)
a.city.json: CityObjects.b.geometry[0].boundaries[0][0][0]: expected an array, got a number (0)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from geotrack.errors import InputError
from geotrack.io.schema import (
    Any,
    Arr,
    Either,
    Invalid,
    Nested,
    Node,
    Nullable,
    Num,
    Obj,
    Path_,
    Points,
    Str,
    Tagged,
    validate,
)

SUPPORTED_VERSIONS = ("1.0", "1.1", "2.0")

#: Nesting depth of ``boundaries`` by geometry type (the innermost arrays are rings of
#: vertex indices; for points, the array of indices itself).
BOUNDARY_DEPTH = {
    "MultiPoint": 1,
    "MultiLineString": 2,
    "MultiSurface": 3,
    "CompositeSurface": 3,
    "Solid": 4,
    "MultiSolid": 5,
    "CompositeSolid": 5,
}
GEOMETRY_TYPES = (*BOUNDARY_DEPTH, "GeometryInstance")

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

READ_TYPES = OBSTACLE_TYPES | TUNNEL_TYPES | VEGETATION_TYPES | GROUND_TYPES
"""The object types whose geometry geotrack reads (the others: type and hierarchy only)."""

#: The geometry types made of surfaces (the others are points and lines).
SURFACE_TYPES = tuple(t for t, depth in BOUNDARY_DEPTH.items() if depth >= 3)

INDEX = Num(integer=True, low=0)
LOD = Either(Str(), Num())
SURFACE = Obj({"type": Str()}, required=("type",))


def _semantics_fit(depth: int) -> Callable[[dict, Path_], None]:
    """The rule that ``semantics.values`` has one value per surface of ``boundaries``."""

    def rule(geom: dict, path: Path_) -> None:
        semantics = geom.get("semantics")
        if not isinstance(semantics, dict) or semantics.get("values") is None:
            return
        n_surfaces = len(semantics.get("surfaces") or [])
        here = (*path, "semantics", "values")

        def walk(values: list, bounds: list, at: Path_, level: int) -> None:
            if len(values) != len(bounds):
                n, m = len(bounds), len(values)
                raise Invalid(at, f"expected {n} items (as in boundaries), got {m}")
            if level == 1:
                for i, v in enumerate(values):
                    if v is not None and v >= n_surfaces:
                        message = f"refers to surface {v}, but semantics.surfaces has {n_surfaces}"
                        raise Invalid((*at, i), message)
                return
            for i, (v, b) in enumerate(zip(values, bounds, strict=True)):
                walk(v, b, (*at, i), level - 1)

        walk(semantics["values"], geom["boundaries"], here, depth - 2)

    return rule


def _surface_geometry(depth: int, types: tuple[str, ...]) -> Obj:
    semantics: Node = Any()
    if depth >= 3:
        values = Nullable(Nested(depth - 2, Nullable(INDEX)))
        semantics = Nullable(Obj({"surfaces": Arr(SURFACE), "values": values}))
    return Obj(
        {
            "type": Str(types),
            "lod": LOD,
            "boundaries": Nested(depth, INDEX, what=f"arrays {depth} deep of vertex indices"),
            "semantics": semantics,
        },
        required=("type", "boundaries"),
        check=_semantics_fit(depth) if depth >= 3 else None,
    )


def _affine(geom: dict, path: Path_) -> None:
    """A ``transformationMatrix`` that places a template without flattening it."""
    if "transformationMatrix" not in geom:
        return
    m = np.asarray(geom["transformationMatrix"], dtype=float).reshape(4, 4)
    at = (*path, "transformationMatrix")
    if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise Invalid(at, f"expected an affine matrix (last row 0, 0, 0, 1), got {m[3].tolist()}")
    det = float(np.linalg.det(m[:3, :3]))
    if not abs(det) > 1e-12:
        raise Invalid(at, f"singular (determinant {det:.3g}): it flattens the template")


_BY_DEPTH = {
    depth: _surface_geometry(depth, tuple(t for t, d in BOUNDARY_DEPTH.items() if d == depth))
    for depth in sorted(set(BOUNDARY_DEPTH.values()))
}
INSTANCE = Obj(
    {
        "type": Str(["GeometryInstance"]),
        "template": INDEX,
        "boundaries": Arr(INDEX, min_items=1, max_items=1),
        "transformationMatrix": Arr(Num(), min_items=16, max_items=16),
    },
    required=("type", "template", "boundaries"),
    check=_affine,
)
GEOMETRY = Tagged(
    "type",
    {**{t: _BY_DEPTH[d] for t, d in BOUNDARY_DEPTH.items()}, "GeometryInstance": INSTANCE},
    Obj({"type": Str(GEOMETRY_TYPES)}, required=("type",)),
)
TEMPLATE = Tagged(
    "type",
    {t: _BY_DEPTH[d] for t, d in BOUNDARY_DEPTH.items()},
    Obj({"type": Str(tuple(BOUNDARY_DEPTH))}, required=("type",)),
)
HIERARCHY = {"type": Str(), "parents": Arr(Str()), "children": Arr(Str())}
READ_OBJECT = Obj({**HIERARCHY, "geometry": Arr(GEOMETRY)}, required=("type",))
CITY_OBJECT = Tagged(
    "type", dict.fromkeys(sorted(READ_TYPES), READ_OBJECT), Obj(HIERARCHY, required=("type",))
)
CITY_OBJECTS = Obj(values=CITY_OBJECT)
TRANSFORM = Obj(
    {
        "scale": Arr(Num(low=0, low_open=True), min_items=3, max_items=3),
        "translate": Arr(Num(), min_items=3, max_items=3),
    },
    required=("scale", "translate"),
)
TEMPLATES = Obj(
    {"templates": Arr(TEMPLATE), "vertices-templates": Points(3)},
    required=("templates", "vertices-templates"),
)
METADATA = Obj({"referenceSystem": Str()})
HEAD = Obj({"type": Str(["CityJSON"]), "version": Str()}, required=("type", "version"))


def _document(version: str, header_only: bool = False) -> Obj:
    """The schema of a CityJSON document (or a CityJSONSeq header) of ``version``."""
    integer = not version.startswith("1.0")
    fields: dict[str, Node] = {
        "type": Str(["CityJSON"]),
        "version": Str(),
        "metadata": METADATA,
        "transform": TRANSFORM,
        "geometry-templates": TEMPLATES,
        "CityObjects": Obj() if header_only else CITY_OBJECTS,
        "vertices": Arr(max_items=0) if header_only else Points(3, integer=integer),
    }
    required = ["type", "version"] + (["transform"] if integer else [])
    if not header_only:
        required += ["CityObjects", "vertices"]
    return Obj(fields, required=required)


FEATURE = Obj(
    {
        "type": Str(["CityJSONFeature"]),
        "id": Str(),
        "CityObjects": CITY_OBJECTS,
        "vertices": Points(3, integer=True),
    },
    required=("type", "CityObjects", "vertices"),
)


def check_cityjson(doc: object, name: str, *, header: bool = False) -> None:
    """Check a CityJSON document (``header``: a CityJSONSeq's first line) against the schema.

    Parameters
    ----------
    doc : object
        The parsed document.
    name : str
        The file, for messages.
    header : bool
        The header line of a CityJSONSeq (no city objects, no vertices).

    Raises
    ------
    InputError
        Naming the file and the key that does not fit.
    """
    validate(doc, HEAD, name, prefix="line 1" if header else None)
    assert isinstance(doc, dict)
    version = doc["version"]
    if not any(version == v or version.startswith(v + ".") for v in SUPPORTED_VERSIONS):
        raise InputError(
            f"{name}: CityJSON version {version or '(none)'} is not supported "
            f"({', '.join(SUPPORTED_VERSIONS)})"
        )
    validate(doc, _document(version, header), name, prefix="line 1" if header else None)


def check_feature(doc: object, name: str, line: int) -> None:
    """Check one ``CityJSONFeature`` (line ``line`` of a CityJSONSeq file).

    Raises
    ------
    InputError
        Naming the file, the line and the key that does not fit.
    """
    validate(doc, FEATURE, name, prefix=f"line {line}")


__all__ = [
    "BOUNDARY_DEPTH",
    "GEOMETRY_TYPES",
    "GROUND_TYPES",
    "OBSTACLE_TYPES",
    "READ_TYPES",
    "SUPPORTED_VERSIONS",
    "SURFACE_TYPES",
    "TUNNEL_TYPES",
    "VEGETATION_TYPES",
    "check_cityjson",
    "check_feature",
]
