"""The World as a 3-D mesh file: ``.ply``, ``.obj`` or ``.glb``, with its georeference.

The mesh is exactly what the ray caster sees (:meth:`World.mesh_parts`):
extruded buildings (light grey) and, with a DEM, the terrain surface (green).

Coordinates
-----------
By default vertices are **local**: metres relative to :attr:`World.origin`
(absolute CRS coordinate = vertex + origin), x east, y north, z up, so that
float32 viewers keep centimetres. ``frame="absolute"`` writes CRS coordinates
(PLY stores doubles, OBJ 4 decimals); glTF is float32 by specification, so a
``.glb`` is always local and, following glTF's convention (+Y up), its axes
are ``(east, up, -north)``.

Where to place it: every file gets a sidecar ``<file>.json``
(:func:`geotrack.io.mesh_files.sidecar_path`; CRS as EPSG and
WKT, origin in the CRS and in lon/lat, frame, axes, units, counts); PLY and
OBJ also carry the CRS and origin in their header comments.

Writers: all three are written here. PLY in the layout of Open3D's writer
(binary, double vertices, 8-bit colours), so that a failed write (a full disk)
is one Python error rather than a line per vertex from Open3D's RPly; Open3D's
OBJ writer keeps six significant digits (0.5 m steps at UTM northings) and its
GLB writer emits 16-bit indices with wrong accessor bounds that glTF readers
reject.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path
from typing import TYPE_CHECKING, Literal, get_args

import numpy as np

from geotrack.crs import crs_label
from geotrack.errors import InputError
from geotrack.io.mesh_files import sidecar_path
from geotrack.outputs import Inputs, OutputFiles, with_world_sources
from geotrack.outputs.atomic import write_json

if TYPE_CHECKING:
    from geotrack.world import World

Frame = Literal["local", "absolute"]
FRAMES: tuple[Frame, ...] = get_args(Frame)
FORMATS = (".ply", ".obj", ".glb")
#: RGB (0..1) of each part of the World.
PART_COLOURS = {
    "buildings": (0.82, 0.82, 0.80),
    "terrain": (0.55, 0.66, 0.44),
    "dsm": (0.70, 0.68, 0.62),
    "cityjson": (0.85, 0.78, 0.70),
    "mesh": (0.75, 0.75, 0.85),
    "vegetation": (0.25, 0.50, 0.20),
}
#: Local (east, north, up) -> glTF (x, y, z) = (east, up, -north): a rotation.
GLTF_AXES = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def world_mesh(
    world: World, *, frame: Frame = "local"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All triangles of the World in one indexed mesh.

    Parameters
    ----------
    world : World
        The buildings and terrain.
    frame : {"local", "absolute"}
        Vertices relative to :attr:`World.origin`, or absolute CRS coordinates (m).

    Returns
    -------
    vertices : ndarray (V, 3) float64
        Positions (m): x east, y north, z up.
    triangles : ndarray (T, 3) int64
        Vertex indices, counter-clockwise seen from outside the solids;
        ``T == world.n_triangles``.
    colours : ndarray (V, 3) float64
        RGB in 0..1 by part (:data:`PART_COLOURS`).
    """
    if frame not in FRAMES:
        raise InputError(f"mesh frame must be 'local' or 'absolute', got {frame!r}")
    parts = world.mesh_parts()
    vertices = np.concatenate([v for v, _ in parts.values()])
    offsets = np.cumsum([0] + [len(v) for v, _ in parts.values()])[:-1]
    triangles = np.concatenate(
        [t.astype(np.int64) + off for (_, t), off in zip(parts.values(), offsets, strict=True)]
    )
    colours = np.concatenate(
        [
            np.tile(PART_COLOURS[name.rstrip("0123456789")], (len(v), 1))
            for name, (v, _) in parts.items()
        ]
    )
    if frame == "absolute":
        vertices = vertices + world.origin
    return vertices, triangles, colours


def georeference(world: World, path: str | os.PathLike, frame: Frame, n_vertices: int) -> dict:
    """The sidecar document telling GIS users where a mesh file sits.

    Parameters
    ----------
    world : World
        The World the mesh was made from.
    path : path-like
        The mesh file.
    frame : {"local", "absolute"}
        Frame of its vertices.
    n_vertices : int
        Number of vertices written.

    Returns
    -------
    dict
        ``file``, ``crs`` (EPSG label or WKT), ``crs_wkt``, ``frame``,
        ``origin`` (m, CRS; add it to a local vertex), ``origin_lonlat``
        (degrees), ``axes``, ``units``, ``vertical``, ``n_vertices``,
        ``n_triangles``, ``coverage_wkt`` (the World's coverage, where its
        obstacle data is known: WKT in absolute CRS coordinates, m; a mesh
        read back knows its obstacles there only, not over all its terrain);
        ``inputs`` (the map's files and options,
        :meth:`~geotrack.world.source.WorldSource.inputs_document`) for a World
        built from files.
    """
    suffix = Path(path).suffix.lower()
    lon, lat = world.to_lonlat(world.origin[0], world.origin[1])
    if suffix == ".glb":
        axes = "glTF Y-up: x = east, y = up, z = -north (metres)"
    else:
        axes = "x = east, y = north, z = up (metres)"
    if frame == "absolute":
        placement = "absolute CRS coordinates"
    else:
        placement = "CRS coordinate = vertex + origin"
    doc: dict = {
        "file": Path(path).name,
        "crs": crs_label(world.crs),
        "crs_wkt": world.crs.to_wkt(),
        "frame": frame,
        "origin": [float(v) for v in world.origin],
        "origin_lonlat": [float(lon), float(lat)],
        "placement": placement,
        "axes": axes,
        "units": "metre",
        "vertical": "z above the DEM's vertical datum (mean sea level); 0 = ground without a DEM",
        "n_vertices": int(n_vertices),
        "n_triangles": int(world.n_triangles),
        "coverage_wkt": world.coverage.wkt,
    }
    if world.source is not None:
        doc["inputs"] = world.source.inputs_document()
    return doc


def write_world_mesh(
    world: World, path: str | os.PathLike, *, frame: Frame = "local", inputs: Inputs | None = None
) -> Path:
    """Write the World's mesh to ``.ply`` / ``.obj`` / ``.glb`` and its ``<file>.json``.

    Parameters
    ----------
    world : World
        The buildings and terrain.
    path : path-like
        Output file; its suffix chooses the format.
    frame : {"local", "absolute"}
        Local vertices (m relative to :attr:`World.origin`, the default) or
        absolute CRS coordinates (PLY and OBJ only).
    inputs : mapping of parameter name to path, optional
        Input files that neither the mesh nor its sidecar may replace (the
        files the World was read from are protected in any case).

    Returns
    -------
    Path
        ``path``. Both files are written to temporary names, then renamed
        into place (:class:`geotrack.outputs.OutputFiles`).

    Raises
    ------
    InputError
        Unknown suffix, or ``frame="absolute"`` for a ``.glb``.
    """
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in FORMATS:
        raise InputError(f"{target}: unknown mesh format; use one of {', '.join(FORMATS)}")
    if suffix == ".glb" and frame == "absolute":
        raise InputError(
            f"{target}: glTF stores float32, too coarse for absolute CRS coordinates; "
            "use the local frame (the origin is in the .json sidecar)"
        )
    vertices, triangles, colours = world_mesh(world, frame=frame)
    meta = georeference(world, target, frame, len(vertices))
    comments = [
        f"geotrack mesh, CRS {meta['crs']}, frame {frame}: {meta['placement']}",
        "origin " + " ".join(f"{v:.4f}" for v in meta["origin"]) + f"; axes {meta['axes']}",
    ]

    def write_mesh(tmp: Path) -> None:
        if suffix == ".ply":
            _write_ply(tmp, vertices, triangles, colours, comments)
        elif suffix == ".obj":
            _write_obj(tmp, vertices, triangles, colours, comments)
        else:
            _write_glb(tmp, vertices @ GLTF_AXES.T, triangles, colours, meta)

    sidecar = sidecar_path(target)
    with mesh_outputs(target, with_world_sources(inputs, world)) as files:
        files.write({target: write_mesh, sidecar: lambda p: write_json(p, meta)})
    return target


def mesh_outputs(path: str | os.PathLike, inputs: Inputs | None = None) -> OutputFiles:
    """The outputs of a mesh file ``path``: it and its sidecar (not entered; its
    :meth:`~geotrack.outputs.OutputFiles.check` refuses collisions before any work)."""
    target = Path(path)
    owned = {sidecar_path(target): lambda p: is_sidecar_of(p, target.name)}
    return OutputFiles([target, sidecar_path(target)], inputs=inputs, owned=owned)


def is_sidecar_of(path: str | os.PathLike, name: str) -> bool:
    """Whether the file at ``path`` is the sidecar geotrack wrote for the mesh file ``name``
    (:func:`georeference`'s document: ``file`` is ``name``; ``crs_wkt``, ``placement``)."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return (
        isinstance(doc, dict) and doc.get("file") == name and {"crs_wkt", "placement"} <= set(doc)
    )


def _write_ply(path: Path, vertices, triangles, colours, comments: list[str]) -> None:
    """A binary little-endian PLY: double vertices, 8-bit colours, uint32 triangles (the
    layout Open3D writes; written here so that a failed write is one Python error)."""
    header = [
        "ply",
        "format binary_little_endian 1.0",
        *(f"comment {c}" for c in comments),
        f"element vertex {len(vertices)}",
        *(f"property double {axis}" for axis in "xyz"),
        *(f"property uchar {band}" for band in ("red", "green", "blue")),
        f"element face {len(triangles)}",
        "property list uchar uint vertex_indices",
        "end_header",
    ]
    vertex = np.empty(len(vertices), dtype=[("xyz", "<f8", 3), ("rgb", "u1", 3)])
    vertex["xyz"] = vertices
    vertex["rgb"] = np.clip(np.round(np.asarray(colours) * 255.0), 0, 255)
    face = np.empty(len(triangles), dtype=[("n", "u1"), ("v", "<u4", 3)])
    face["n"] = 3
    face["v"] = triangles
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        f.write(vertex.tobytes())
        f.write(face.tobytes())


def _write_obj(path: Path, vertices, triangles, colours, comments: list[str]) -> None:
    with open(path, "w", encoding="ascii") as f:
        f.writelines(f"# {c}\n" for c in comments)
        np.savetxt(f, np.hstack([vertices, colours]), fmt="v %.4f %.4f %.4f %.3f %.3f %.3f")
        np.savetxt(f, triangles + 1, fmt="f %d %d %d")


def _write_glb(path: Path, vertices, triangles, colours, meta: dict) -> None:
    """A glTF 2.0 binary: one mesh, float32 positions and colours, uint32 indices."""
    pos = vertices.astype("<f4")
    col = colours.astype("<f4")
    idx = triangles.astype("<u4")
    blobs = [idx.tobytes(), pos.tobytes(), col.tobytes()]
    offsets = np.cumsum([0] + [len(b) for b in blobs])  # every blob is a multiple of 4 bytes
    doc = {
        "asset": {"version": "2.0", "generator": "geotrack", "extras": meta},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "world"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 1, "COLOR_0": 2}, "indices": 0}]}],
        "buffers": [{"byteLength": int(offsets[-1])}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": int(offsets[i]), "byteLength": len(b), "target": t}
            for i, (b, t) in enumerate(zip(blobs, (34963, 34962, 34962), strict=True))
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5125, "count": int(idx.size), "type": "SCALAR"},
            {
                "bufferView": 1,
                "componentType": 5126,
                "count": len(pos),
                "type": "VEC3",
                "min": pos.min(axis=0).tolist(),
                "max": pos.max(axis=0).tolist(),
            },
            {"bufferView": 2, "componentType": 5126, "count": len(col), "type": "VEC3"},
        ],
    }
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    binary = b"".join(blobs)
    total = 12 + 8 + len(text) + 8 + len(binary)
    with open(path, "wb") as f:
        f.write(struct.pack("<4sII", b"glTF", 2, total))
        f.write(struct.pack("<I4s", len(text), b"JSON") + text)
        f.write(struct.pack("<I4s", len(binary), b"BIN\x00") + binary)
