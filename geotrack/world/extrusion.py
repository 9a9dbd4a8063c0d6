"""Footprint extrusion: building polygons into closed triangle meshes.

Each footprint becomes a vertical prism between ``base_z`` and ``top_z``:

* roof and floor caps from :func:`shapely.constrained_delaunay_triangles`
  (the triangulation respects interior rings, so a courtyard stays open to the
  sky and to the ground);
* walls, one quad (two triangles) per edge of every ring, exterior and interior.

Polygons are first oriented with :func:`shapely.orient_polygons` (exterior
counter-clockwise, holes clockwise seen from above), so every triangle's
normal ``(v1 - v0) x (v2 - v0)`` points out of the solid: roofs up, floors
down, walls away from the footprint's interior (into a courtyard for a hole).
Everything is vectorised over all buildings: no Python loop per building.
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray


def _signed_area2(tri: NDArray[np.float64]) -> NDArray[np.float64]:
    """Twice the signed area (m²) of triangles ``tri`` (T, 3, 2); > 0 when counter-clockwise."""
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]


def extrude_footprints(
    polygons: ArrayLike,
    base_z: ArrayLike,
    top_z: ArrayLike,
    origin: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """Extrude 2-D footprints into closed, outward-oriented prisms.

    Parameters
    ----------
    polygons : array_like of shapely.Polygon, shape (N,)
        Valid 2-D footprints in a projected CRS (m). Holes are kept.
    base_z, top_z : array_like of float, shape (N,) or scalar
        Bottom and top of each prism (m, same vertical datum as ``origin[2]``);
        ``top_z > base_z``.
    origin : array_like of float, shape (3,)
        Local origin (m) subtracted from every vertex, so the result can be cast
        to float32 without losing precision at UTM magnitudes.

    Returns
    -------
    vertices : ndarray of float64, shape (V, 3)
        Vertex positions relative to ``origin`` (m).
    triangles : ndarray of int32, shape (T, 3)
        Vertex indices; normals ``(v1 - v0) x (v2 - v0)`` point out of the solids.
    """
    polys = shapely.orient_polygons(np.asarray(polygons, dtype=object), exterior_cw=False)
    n = len(polys)
    base = np.broadcast_to(np.asarray(base_z, dtype=np.float64), (n,))
    top = np.broadcast_to(np.asarray(top_z, dtype=np.float64), (n,))
    origin = np.asarray(origin, dtype=np.float64)
    if n == 0:
        return np.empty((0, 3)), np.empty((0, 3), dtype=np.int32)

    # Walls: consecutive coordinates of the same (closed) ring form an edge.
    rings, ring_poly = shapely.get_rings(polys, return_index=True)
    ring_xy, ring_of_pt = shapely.get_coordinates(rings, return_index=True)
    poly_of_pt = ring_poly[ring_of_pt]
    m = len(ring_xy)
    xy = ring_xy - origin[:2]
    bottom = np.column_stack([xy, base[poly_of_pt] - origin[2]])
    upper = np.column_stack([xy, top[poly_of_pt] - origin[2]])
    start = np.flatnonzero(ring_of_pt[:-1] == ring_of_pt[1:])
    b0, b1, t0, t1 = start, start + 1, start + 1 + m, start + m
    walls = np.concatenate([np.column_stack([b0, b1, t0]), np.column_stack([b0, t0, t1])])

    # Caps: every triangle of the constrained Delaunay triangulation, as a soup.
    cdt = shapely.constrained_delaunay_triangles(polys)
    tri_xy, tri_poly = shapely.get_coordinates(cdt, return_index=True)
    tri = tri_xy.reshape(-1, 4, 2)[:, :3] - origin[:2]
    tri_poly = tri_poly[::4]
    cw = _signed_area2(tri) < 0
    tri[cw] = tri[cw][:, ::-1]  # now counter-clockwise: roof normal up
    k = len(tri)
    roof = np.concatenate(
        [tri, np.broadcast_to((top[tri_poly] - origin[2])[:, None, None], (k, 3, 1))], axis=2
    )
    floor = np.concatenate(
        [tri[:, ::-1], np.broadcast_to((base[tri_poly] - origin[2])[:, None, None], (k, 3, 1))],
        axis=2,
    )
    caps = np.arange(2 * m, 2 * m + 6 * k).reshape(-1, 3)

    vertices = np.concatenate([bottom, upper, roof.reshape(-1, 3), floor.reshape(-1, 3)])
    triangles = np.concatenate([walls, caps]).astype(np.int32)
    return vertices, triangles
