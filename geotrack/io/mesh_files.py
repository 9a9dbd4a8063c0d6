"""Triangle meshes (OBJ, PLY, glTF / GLB) as obstacles, georeferenced.

Reader: :mod:`trimesh` (``process=False``: vertices and faces as stored). It
is chosen over Open3D's reader because it applies a glTF file's scene graph
(node matrices, every mesh and primitive), keeps OBJ and PLY coordinates in
float64, triangulates polygons, and raises an exception on a file it cannot
read (Open3D prints a warning and returns an empty mesh).

Georeference, in order of precedence:

1. ``crs`` and ``origin = (X, Y[, Z])``: a vertex is metres from that point
   of that CRS;
2. ``origin = (lon, lat[, Z])`` without ``crs``: metres in a local
   east-north-up frame at that point (an azimuthal equidistant projection
   centred there, heights added to ``Z``; Earth curvature, 8 cm at 1 km, is
   ignored);
3. the ``<file>.json`` sidecar that ``geotrack mesh`` writes (CRS, origin,
   frame, axes; :func:`sidecar_path`; ``<file>.json``, its name before issue 25,
   is read too).

Axes (``up``): ``"z"`` (x east, y north, z up) or ``"y"`` (the glTF
convention, also OSM2World's: x east, y up, z south). Default: the
sidecar's, else ``"y"`` for glTF / GLB and ``"z"`` for OBJ / PLY.

Without a DEM, the ground under a mesh and where a target may stand come from
the mesh itself (:func:`mesh_ground`): on a grid, the lowest surface a
vertical ray meets is the ground, and cells where a surface lies more than
:data:`geotrack.io.dsm.DSM_LOW_M` above it (roofs, overhangs) take no target.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import shapely
from numpy.typing import NDArray
from pyproj import CRS, Transformer
from scipy import ndimage

from geotrack.crs import LONLAT, parse_crs, require_projected
from geotrack.errors import InputError
from geotrack.io.dsm import CellMask, no_target_cells
from geotrack.io.layers import ObstacleLayer
from geotrack.io.report import LoadReport
from geotrack.io.schema import Arr, Invalid, Num, Obj, Path_, Str, load_json, validate
from geotrack.io.terrain import Terrain, grid_axes
from geotrack.outputs.files import side_path

MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf")
#: Spacing (m) of the grid on which the ground under a mesh is found (coarser when the
#: grid would have more than :data:`MESH_GRID_MAX_NODES` nodes).
MESH_GRID_CELL_M = 2.0
MESH_GRID_MAX_NODES = 2_000_000

#: Local (east, north, up) from the file's axes, by ``up``: a row per output axis.
AXES = {
    "z": np.eye(3),
    "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
}


def _sidecar_rule(meta: dict, path: Path_) -> None:
    if "crs" not in meta and "crs_wkt" not in meta:
        raise Invalid((*path, "crs"), "missing (expected a string)")
    if meta.get("frame") != "absolute" and "origin" not in meta:
        raise Invalid((*path, "origin"), "missing (expected [x, y, z], or frame 'absolute')")


#: The parts of a ``<mesh>.json`` sidecar geotrack reads (as :mod:`geotrack.export.world_mesh`
#: writes it): ``crs`` / ``crs_wkt``, ``frame``, ``origin`` (m), ``axes``.
SIDECAR = Obj(
    {
        "crs": Str(),
        "crs_wkt": Str(),
        "frame": Str(["local", "absolute"]),
        "origin": Arr(Num(), min_items=3, max_items=3),
        "axes": Str(),
    },
    check=_sidecar_rule,
)


@dataclass(frozen=True)
class Georeference:
    """Where a mesh file's vertices are.

    Attributes
    ----------
    crs : pyproj.CRS
        Projected CRS of the placed vertices.
    origin : ndarray of float64, shape (3,)
        Added to every vertex after the axis change (m, ``crs``; z on the
        heights' datum).
    up : {"z", "y"}
        The file's up axis.
    how : str
        Where this came from (for the report).
    known : shapely geometry or None
        Where the mesh's obstacles are known (m, absolute ``crs`` coordinates):
        the sidecar's ``coverage_wkt`` (the coverage of the World a geotrack
        mesh was made from); None: the mesh's own extent.
    """

    crs: CRS
    origin: NDArray[np.float64]
    up: str
    how: str
    known: shapely.Geometry | None = None


def sidecar_path(path: str | os.PathLike) -> Path:
    """The georeference sidecar of a mesh file: ``<file>.json`` beside it
    (:func:`~geotrack.outputs.side_path`: ``city.obj`` and ``city.glb`` in one folder
    never share one).

    Examples
    --------
    >>> sidecar_path("out/city.glb").as_posix()
    'out/city.glb.json'
    """
    return side_path(path, ".json")


def georeference(
    path: str | os.PathLike,
    *,
    crs: object | None = None,
    origin: tuple[float, ...] | None = None,
    up: str | None = None,
) -> Georeference:
    """The georeference of a mesh file (see the module docstring for the precedence).

    Parameters
    ----------
    path : path-like
        The mesh file (its sidecar is :func:`sidecar_path`).
    crs : CRS-like, optional
        CRS of ``origin``.
    origin : (X, Y) or (X, Y, Z), optional
        In ``crs``, or lon/lat degrees (and metres) without ``crs``.
    up : {"z", "y"}, optional
        The file's up axis.

    Returns
    -------
    Georeference

    Raises
    ------
    InputError
        No sidecar and no origin, a bad sidecar, a bad origin or axis.
    """
    path = Path(path)
    if up is not None and up not in AXES:
        raise InputError(f"{path}: mesh up axis must be 'z' or 'y', got {up!r}")
    default_up = "y" if path.suffix.lower() in (".glb", ".gltf") else "z"
    if origin is not None:
        values = [float(v) for v in origin]
        if len(values) not in (2, 3) or not np.all(np.isfinite(values)):
            raise InputError(f"{path}: mesh origin must be 2 or 3 finite numbers, got {origin!r}")
        x, y, z = (*values, 0.0)[:3]
        if crs is not None:
            frame = require_projected(parse_crs(crs, "mesh crs"), "mesh crs")
            return Georeference(frame, np.array([x, y, z]), up or default_up, "given origin")
        if not (abs(x) <= 180.0 and abs(y) <= 90.0):
            raise InputError(f"{path}: mesh origin {x}, {y} is not lon/lat (give its CRS)")
        enu = CRS.from_proj4(f"+proj=aeqd +lat_0={y} +lon_0={x} +datum=WGS84 +units=m")
        return Georeference(enu, np.array([0.0, 0.0, z]), up or default_up, "east-north-up")
    sidecar = sidecar_path(path)
    if not sidecar.is_file():
        raise InputError(
            f"{path}: mesh has no georeference: no {sidecar.name} sidecar; give its CRS and "
            "origin, or its origin in lon/lat"
        )
    meta = load_json(sidecar, "a mesh georeference sidecar")
    validate(meta, SIDECAR, sidecar)
    assert isinstance(meta, dict)
    frame = parse_crs(meta.get("crs_wkt") or meta["crs"], str(sidecar))
    absolute = meta.get("frame") == "absolute"
    placed = np.zeros(3) if absolute else np.asarray(meta["origin"], dtype=np.float64)
    axes = meta.get("axes", "")
    try:
        known = shapely.from_wkt(meta["coverage_wkt"]) if "coverage_wkt" in meta else None
    except (TypeError, shapely.errors.GEOSException) as exc:
        raise InputError(f"{sidecar}: coverage_wkt: not a WKT geometry ({exc})") from None
    sidecar_up = "y" if "y = up" in axes else "z" if axes else default_up
    return Georeference(
        require_projected(frame, str(sidecar)), placed, up or sidecar_up, f"{sidecar.name}", known
    )


def read_mesh(
    path: str | os.PathLike, georef: Georeference
) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """Vertices (placed, m, ``georef.crs``) and triangles of a mesh file.

    Parameters
    ----------
    path : path-like
        ``.obj``, ``.ply``, ``.glb`` or ``.gltf``.
    georef : Georeference
        From :func:`georeference`.

    Returns
    -------
    vertices : ndarray of float64, shape (V, 3)
        ``origin + axes @ vertex`` (m): x east, y north, z up in ``georef.crs``.
    triangles : ndarray of int32, shape (T, 3)

    Raises
    ------
    InputError
        Missing file, an unknown suffix, a file trimesh cannot read, or no triangles.
    """
    import trimesh  # imported here: only mesh inputs need it

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"{path}: unknown mesh format; use one of {', '.join(MESH_SUFFIXES)}")
    try:
        scene = cast(trimesh.Scene, trimesh.load(str(path), force="scene", process=False))
        geometry = cast(trimesh.Trimesh, scene.to_geometry()) if len(scene.geometry) else None
    except Exception as exc:  # trimesh raises many types for a bad file
        reason = " ".join(str(exc).split())
        raise InputError(f"{path}: not a mesh trimesh can read ({reason})") from None
    if geometry is None or not hasattr(geometry, "faces") or len(geometry.faces) == 0:
        raise InputError(f"{path}: mesh has no triangles")
    v = np.asarray(geometry.vertices, dtype=np.float64) @ AXES[georef.up].T + georef.origin
    faces = np.asarray(geometry.faces, dtype=np.int64)
    if faces.min() < 0 or faces.max() >= len(v):
        raise InputError(f"{path}: a mesh face refers to a vertex that does not exist")
    bad = ~np.isfinite(v[np.unique(faces)]).all(axis=1)
    if bad.any():
        raise InputError(
            f"{path}: {int(bad.sum()):,} mesh vertices of its faces are not finite (NaN or inf)"
        )
    return v, faces.astype(np.int32)


def mesh_layer(
    path: str | os.PathLike,
    world_crs: CRS | None,
    *,
    crs: object | None = None,
    origin: tuple[float, ...] | None = None,
    up: str | None = None,
    report: LoadReport | None = None,
) -> tuple[ObstacleLayer, CRS]:
    """A mesh file as an obstacle layer in the World CRS.

    Parameters
    ----------
    path : path-like
        The mesh.
    world_crs : pyproj.CRS or None
        The World CRS; None: the mesh's own CRS, or the UTM zone of its origin
        for an east-north-up frame.
    crs, origin, up
        Georeference (:func:`georeference`).
    report : LoadReport, optional
        ``sources`` and a note (triangles, georeference).

    Returns
    -------
    layer : ObstacleLayer
        ``name="mesh"``; extent the convex hull of its vertices (within the
        sidecar's ``coverage_wkt`` when it has one).
    crs : pyproj.CRS
        The CRS of the layer (``world_crs`` when given).
    """
    from geotrack.crs import estimate_utm_crs

    report = report if report is not None else LoadReport()
    georef = georeference(path, crs=crs, origin=origin, up=up)
    vertices, triangles = read_mesh(path, georef)
    target = world_crs
    if target is None:
        if georef.how == "east-north-up":
            lon, lat = Transformer.from_crs(georef.crs, LONLAT, always_xy=True).transform(0, 0)
            target = estimate_utm_crs(lon, lat, lon, lat)
        else:
            target = georef.crs
    known = georef.known
    if target != georef.crs:
        t = Transformer.from_crs(georef.crs, target, always_xy=True)
        vertices[:, 0], vertices[:, 1] = t.transform(vertices[:, 0], vertices[:, 1])
        if known is not None:
            known = shapely.transform(known, lambda xy: np.column_stack(t.transform(*xy.T)))
    used = vertices[np.unique(triangles)]
    extent = shapely.convex_hull(shapely.multipoints(used[:, :2]))
    if known is not None:  # a geotrack mesh: where the World it was made from was known
        extent = shapely.intersection(extent, known)
    report.sources.append(str(path))
    report.note(
        f"mesh {Path(path).name}: {len(triangles):,} triangles, placed by {georef.how}, "
        f"{georef.up} up"
    )
    return ObstacleLayer("mesh", vertices, triangles, extent, str(path)), target


def mesh_ground(
    layers: list[ObstacleLayer], crs: CRS, cell_m: float = MESH_GRID_CELL_M
) -> tuple[Terrain, CellMask, Terrain]:
    """The ground under meshes and where a target may stand, from vertical rays.

    Parameters
    ----------
    layers : list of ObstacleLayer
        The meshes (World CRS).
    crs : pyproj.CRS
        The World CRS.
    cell_m : float
        Grid spacing (m); coarser when the grid would exceed :data:`MESH_GRID_MAX_NODES`.

    Returns
    -------
    ground : Terrain
        At each node the lowest surface a vertical ray meets; where no ray
        meets anything (between the buildings of a mesh without terrain), the
        ground of the nearest node that has one.
    no_target : CellMask
        Cells where the highest surface is more than :data:`geotrack.io.dsm.DSM_LOW_M`
        above the ground (:func:`geotrack.io.dsm.no_target_cells` on the two grids).
    top : Terrain
        At each node the highest surface (the ground where there is none).
    """
    import open3d as o3d

    vertices = np.concatenate([layer.vertices for layer in layers])
    offsets = np.cumsum([0] + [len(layer.vertices) for layer in layers])[:-1]
    triangles = np.concatenate(
        [layer.triangles + off for layer, off in zip(layers, offsets, strict=True)]
    )
    used = vertices[np.unique(triangles)]
    lo, hi = used.min(axis=0), used.max(axis=0)
    centre = (lo + hi) / 2.0
    area = float(np.prod(hi[:2] - lo[:2]))
    cell = max(cell_m, float(np.sqrt(area / MESH_GRID_MAX_NODES)))
    x, y = grid_axes((lo[0], lo[1], hi[0], hi[1]), cell)
    gx, gy = np.meshgrid(x, y)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor((vertices - centre).astype(np.float32)),
        o3d.core.Tensor(triangles.astype(np.uint32)),
    )
    n = gx.size
    rays = np.zeros((2 * n, 6), np.float32)
    rays[:, 0] = np.tile(gx.ravel() - centre[0], 2)
    rays[:, 1] = np.tile(gy.ravel() - centre[1], 2)
    below, above = lo[2] - 1.0 - centre[2], hi[2] + 1.0 - centre[2]
    rays[:n, 2], rays[:n, 5] = below, 1.0  # up from below: the lowest surface
    rays[n:, 2], rays[n:, 5] = above, -1.0  # down from above: the highest
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    low = np.where(np.isfinite(t[:n]), below + t[:n] + centre[2], np.nan).reshape(gx.shape)
    top = np.where(np.isfinite(t[n:]), above - t[n:] + centre[2], np.nan).reshape(gx.shape)
    hit = np.isfinite(low)
    if not hit.any():
        raise InputError("meshes: no surface under any point of the grid")
    nearest = ndimage.distance_transform_edt(~hit, return_distances=False, return_indices=True)
    low = low[tuple(nearest)]  # nodes without a surface: the nearest node's ground
    names = ", ".join(Path(layer.source).name for layer in layers)
    ground = Terrain(x, y, low, crs, source=f"under {names}")
    surface = Terrain(
        ground.x, ground.y, np.where(np.isfinite(top), top, low), crs, source=f"top of {names}"
    )
    return ground, no_target_cells(surface, ground), surface
