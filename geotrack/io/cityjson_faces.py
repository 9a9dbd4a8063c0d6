"""The geometry of CityJSON faces: triangulation, footprints, ground surfaces and points.

Faces (planar polygons with holes) are triangulated by
:func:`mapbox_earcut.triangulate_float64` after projection onto the
coordinate plane most parallel to the face (its Newell normal); triangles keep
the face's orientation. Footprints and ground: see :mod:`geotrack.io.cityjson`.
"""

from __future__ import annotations

from collections import Counter

import geopandas as gpd
import mapbox_earcut
import numpy as np
import pandas as pd
import shapely
from numpy.typing import NDArray
from pyproj import CRS

#: Height (m) given to an object whose surfaces are all at one height (a footprint table
#: needs top > base); its triangles are kept as they are.
FLAT_OBJECT_HEIGHT_M = 0.01

#: A ground surface more than this (m) above its building's lowest vertex is the floor of a
#: lifted part (an overhang, a bridge deck), not the ground.
GROUND_SURFACE_TOLERANCE_M = 1.0

#: Area (m²) below which a projected triangle does not count towards a footprint.
MIN_FOOTPRINT_AREA_M2 = 1e-6


class Faces:
    """Faces collected while walking the city objects (flat Python lists)."""

    def __init__(self) -> None:
        self.index: list[int] = []  # vertex indices of all rings, face after face
        self.ring_len: list[int] = []  # vertices per ring
        self.face_rings: list[int] = []  # rings per face
        self.face_owner: list[int] = []  # object row per face
        self.face_ground: list[bool] = []  # GroundSurface?

    def add_surface(self, rings: list, owner: int, ground: bool, offset: int) -> None:
        rings = [r for r in rings if len(r) >= 3]
        if not rings:
            return
        for ring in rings:
            self.index.extend(i + offset for i in ring)
            self.ring_len.append(len(ring))
        self.face_rings.append(len(rings))
        self.face_owner.append(owner)
        self.face_ground.append(ground)


def subset_triangles(
    tri: NDArray, owner: NDArray, keep: NDArray[np.bool_]
) -> tuple[NDArray, NDArray]:
    """Triangles of the kept owners, owners renumbered."""
    new = np.cumsum(keep) - 1
    sel = keep[owner] if len(owner) else np.zeros(0, bool)
    return tri[sel], new[owner[sel]]


def triangulate_faces(
    vertices: NDArray[np.float64], faces: Faces
) -> tuple[NDArray[np.int32], NDArray[np.int64]]:
    """Triangulate planar faces with holes (earcut on the face's dominant plane).

    Parameters
    ----------
    vertices : ndarray (V, 3)
        Vertex positions (m).
    faces : Faces
        The faces: rings of vertex indices; the first ring of a face is its
        exterior, the others its holes.

    Returns
    -------
    triangles : ndarray of int32, shape (T, 3)
        Vertex indices, oriented like their face (the face's Newell normal).
    face : ndarray of int64, shape (T,)
        Face of each triangle.
    """
    n_faces = len(faces.face_rings)
    if n_faces == 0:
        return np.zeros((0, 3), np.int32), np.zeros(0, np.int64)
    index = np.asarray(faces.index, dtype=np.int64)
    ring_len = np.asarray(faces.ring_len, dtype=np.int64)
    face_rings = np.asarray(faces.face_rings, dtype=np.int64)
    ring_start = np.cumsum(ring_len) - ring_len
    face_first_ring = np.cumsum(face_rings) - face_rings
    face_start = ring_start[face_first_ring]
    face_len = np.add.reduceat(ring_len, face_first_ring)
    p = vertices[index]

    # Newell normal of each face's exterior ring (robust for non-convex polygons).
    ext_len = ring_len[face_first_ring]
    pos = np.arange(len(index))
    ring_of = np.repeat(np.arange(len(ring_len)), ring_len)
    nxt = pos + 1
    last = ring_start[ring_of] + ring_len[ring_of] - 1
    nxt[pos == last] = ring_start[ring_of[pos == last]]
    a, b = p, p[nxt]
    cross = np.column_stack(
        [
            (a[:, 1] - b[:, 1]) * (a[:, 2] + b[:, 2]),
            (a[:, 2] - b[:, 2]) * (a[:, 0] + b[:, 0]),
            (a[:, 0] - b[:, 0]) * (a[:, 1] + b[:, 1]),
        ]
    )
    exterior = np.zeros(len(index), bool)
    exterior[np.repeat(face_start, ext_len) + _ranges(ext_len)] = True
    normal = np.zeros((n_faces, 3))
    face_of = np.repeat(np.arange(n_faces), face_len)
    np.add.at(normal, face_of[exterior], cross[exterior])
    axis = np.argmax(np.abs(normal), axis=1)  # drop this coordinate

    tris: list[NDArray] = []
    owners: list[NDArray] = []
    simple = (face_rings == 1) & (face_len == 3)
    if simple.any():
        s = face_start[simple]
        tris.append(index[np.column_stack([s, s + 1, s + 2])])
        owners.append(np.flatnonzero(simple))
    keep_axes = np.array([[1, 2], [2, 0], [0, 1]])
    for f in np.flatnonzero(~simple):
        s, n = face_start[f], face_len[f]
        xy = p[s : s + n][:, keep_axes[axis[f]]]
        ends = np.cumsum(ring_len[face_first_ring[f] : face_first_ring[f] + face_rings[f]])
        t = mapbox_earcut.triangulate_float64(xy, ends.astype(np.uint32))
        if len(t):
            tris.append(index[s + t.astype(np.int64).reshape(-1, 3)])
            owners.append(np.full(len(t) // 3, f))
    if not tris:
        return np.zeros((0, 3), np.int32), np.zeros(0, np.int64)
    tri = np.concatenate(tris)
    face = np.concatenate(owners)
    order = np.argsort(face, kind="stable")
    tri, face = tri[order], face[order]
    # Orient every triangle like its face.
    v0, v1, v2 = vertices[tri[:, 0]], vertices[tri[:, 1]], vertices[tri[:, 2]]
    tn = np.cross(v1 - v0, v2 - v0)
    flip = np.einsum("ij,ij->i", tn, normal[face]) < 0
    tri[flip] = tri[flip][:, ::-1]
    area2 = np.linalg.norm(tn, axis=1)
    ok = area2 > 1e-12  # drop zero-area triangles (collinear vertices)
    return tri[ok].astype(np.int32), face[ok]


def _ranges(lengths: NDArray[np.int64]) -> NDArray[np.int64]:
    """``concatenate([arange(n) for n in lengths])`` without the loop."""
    total = int(lengths.sum())
    starts = np.cumsum(lengths) - lengths
    return np.arange(total) - np.repeat(starts, lengths)


# ----------------------------------------------------------------------------- footprints


def face_footprints(
    vertices: NDArray,
    faces: Faces,
    tri: NDArray,
    tri_face: NDArray,
    rows: list[dict],
    crs: CRS,
) -> gpd.GeoDataFrame:
    """One row per object: footprint, lowest and highest vertex (m)."""
    n = len(rows)
    table = pd.DataFrame(rows, columns=["id", "type", "lod"])
    if n == 0:
        table["base_m"] = pd.Series(dtype=float)
        table["top_m"] = pd.Series(dtype=float)
        return gpd.GeoDataFrame(table, geometry=gpd.GeoSeries([], crs=crs), crs=crs)
    face_owner = np.asarray(faces.face_owner, dtype=np.int64)
    owner = face_owner[tri_face]
    z = vertices[tri, 2]
    base = np.full(n, np.inf)
    top = np.full(n, -np.inf)
    np.minimum.at(base, owner, z.min(axis=1))
    np.maximum.at(top, owner, z.max(axis=1))
    # Footprint: the ground faces' triangles where an object has any, else all its triangles.
    ground_face = np.asarray(faces.face_ground, bool)[tri_face]
    has_ground = np.zeros(n, bool)
    has_ground[owner[ground_face]] = True
    use = np.where(has_ground[owner], ground_face, True)
    xy = vertices[tri[use]][:, :, :2]
    polys = shapely.polygons(np.concatenate([xy, xy[:, :1]], axis=1))
    big = shapely.area(polys) > MIN_FOOTPRINT_AREA_M2
    parts = gpd.GeoDataFrame({"owner": owner[use][big]}, geometry=polys[big], crs=crs).dissolve(
        by="owner"
    )
    geometry = np.full(n, None, dtype=object)
    geometry[parts.index.to_numpy()] = parts.geometry.values
    table["base_m"] = np.where(np.isfinite(base), base, np.nan)
    table["top_m"] = np.where(np.isfinite(top), top, np.nan)
    return gpd.GeoDataFrame(table, geometry=geometry, crs=crs)


def ground_surfaces(
    footprints: gpd.GeoDataFrame, parents: dict, counts: Counter
) -> gpd.GeoDataFrame:
    """Add ``ground_m`` (lowest vertex of the object's building), heights and columns."""

    def root(oid: str) -> str:
        seen = set()
        while oid in parents and oid not in seen:
            seen.add(oid)
            oid = parents[oid]
        return oid

    fp = footprints.copy()
    fp["root"] = [root(o) for o in fp["id"]]
    fp["ground_m"] = fp.groupby("root")["base_m"].transform("min")
    fp["height_m"] = fp["top_m"] - fp["ground_m"]
    fp["min_height_m"] = fp["base_m"] - fp["ground_m"]
    flat = ~(fp["height_m"] > fp["min_height_m"])
    if flat.any():  # a single horizontal surface: give it a sliver of height
        fp.loc[flat, "height_m"] = fp.loc[flat, "min_height_m"] + FLAT_OBJECT_HEIGHT_M
    fp["height_source"] = "model"
    fp["solid"] = "cityjson"
    return fp.drop(columns="root")


def ground_points(
    vertices: NDArray, faces: Faces, footprints: gpd.GeoDataFrame, tin: Faces
) -> NDArray[np.float64]:
    """Ground points: the vertices of ground surfaces at most
    :data:`GROUND_SURFACE_TOLERANCE_M` above their building's lowest vertex (not
    the floor of a lifted part), footprint corners at ground height, TIN vertices."""
    pts = [vertices[np.asarray(tin.index, dtype=np.int64)]] if tin.index else []
    ring_len = np.asarray(faces.ring_len, dtype=np.int64)
    if len(ring_len):
        face_of_ring = np.repeat(np.arange(len(faces.face_rings)), faces.face_rings)
        on = np.repeat(np.asarray(faces.face_ground, bool)[face_of_ring], ring_len)
        owner = np.repeat(np.asarray(faces.face_owner)[face_of_ring], ring_len)[on]
        p = vertices[np.asarray(faces.index, dtype=np.int64)[on]]
        low = p[:, 2] <= footprints["ground_m"].to_numpy()[owner] + GROUND_SURFACE_TOLERANCE_M
        pts.append(p[low])
    geoms = footprints.geometry.values
    has = ~shapely.is_missing(geoms)
    if has.any():
        parts, owners = shapely.get_parts(geoms[has], return_index=True)
        xy, part = shapely.get_coordinates(shapely.get_exterior_ring(parts), return_index=True)
        z = footprints["ground_m"].to_numpy()[has][owners[part]]
        pts.append(np.column_stack([xy, z]))
    return np.concatenate(pts) if pts else np.zeros((0, 3))
