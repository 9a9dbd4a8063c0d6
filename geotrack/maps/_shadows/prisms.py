"""Buildings as small convex prisms, for :func:`geotrack.maps._shadows.prism_kernels.burn_prisms`
(terrain).

Over terrain the shadow of a convex prism is one interval per row for both
``P+`` and ``P-``; every other footprint is cut into convex pieces first
(:func:`convex_pieces`: a constrained Delaunay triangulation, adjacent
triangles merged into convex quadrilaterals). A segment meets a footprint's
prism iff it meets one of its pieces' prisms, so the pieces' shadows are the
footprint's. Each piece is grown and shrunk on its own: the grown pieces
cover the footprint grown by ``eta`` (growing distributes over a union), and
a point at depth ``eta`` in a piece is at depth ``eta`` in the footprint, so
the shrunk pieces keep the surely-shadowed test sound (they miss only thin
strips along the cuts, which cost a few rays).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

#: Most vertices of a piece (the kernel's cell loops are written out for this many planes).
PRISM_VERTICES = 4

#: Mitre limit of the grown pieces: corners sharper than ``2 asin(1 / limit)`` (11.5 degrees)
#: would be bevelled (a fifth vertex), and such a footprint is left to the wedges.
_MITRE_LIMIT = 10.0


@dataclass
class Prisms:
    """Paired convex pieces: ``plus_*`` of ``P+`` and ``minus_*`` of ``P-`` (an empty ``P-``
    piece when shrinking removed it), counter-clockwise, piece ``k`` owning vertices
    ``*_start[k] : *_start[k + 1]``, with roofs (m), ``P-``'s base (m) and building."""

    plus_x: NDArray[np.float64]
    plus_y: NDArray[np.float64]
    plus_start: NDArray[np.int64]
    plus_top: NDArray[np.float64]
    minus_x: NDArray[np.float64]
    minus_y: NDArray[np.float64]
    minus_start: NDArray[np.int64]
    minus_top: NDArray[np.float64]
    minus_base: NDArray[np.float64]
    building: NDArray[np.int64]

    def subset(self, keep: NDArray[np.bool_]) -> Prisms:
        """The pieces where ``keep`` (one bool per piece)."""
        out = []
        for side in ("plus", "minus"):
            start = getattr(self, f"{side}_start")
            counts = np.diff(start)[keep]
            take = np.repeat(start[:-1][keep], counts) + (
                np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            )
            new_start = np.r_[0, np.cumsum(counts)].astype(np.int64)
            out.append((getattr(self, f"{side}_x")[take], getattr(self, f"{side}_y")[take],
                        new_start))  # fmt: skip
        (px, py, ps), (mx, my, ms) = out
        return Prisms(px, py, ps, self.plus_top[keep], mx, my, ms, self.minus_top[keep],
                      self.minus_base[keep], self.building[keep])  # fmt: skip


def convex_pieces(
    polygon: shapely.Polygon, max_vertices: int | None = PRISM_VERTICES
) -> list[shapely.Polygon]:
    """Convex pieces covering ``polygon`` exactly, of at most ``max_vertices`` vertices.

    Parameters
    ----------
    polygon : shapely.Polygon
        A footprint (holes allowed).
    max_vertices : int or None
        Most vertices of a piece (at least 4); None: a convex polygon is one
        piece whatever its vertices.

    Returns
    -------
    list of shapely.Polygon
        The polygon itself when it is convex and small enough; else its
        constrained Delaunay triangles, adjacent pairs merged (greedily, in
        triangulation order) where their union is a convex quadrilateral.
    """
    coords = shapely.get_num_coordinates(shapely.get_exterior_ring(polygon)) - 1
    small = max_vertices is None or coords <= max_vertices
    if not polygon.interiors and small and _convex(polygon):
        return [polygon]
    tris = list(shapely.get_parts(shapely.constrained_delaunay_triangles(polygon)))
    edge_of: dict[frozenset, list[int]] = {}
    for i, t in enumerate(tris):
        ring = list(t.exterior.coords)[:3]
        for a, b in zip(ring, ring[1:] + ring[:1], strict=True):
            edge_of.setdefault(frozenset((a, b)), []).append(i)
    merged = [False] * len(tris)
    pieces = []
    for i, t in enumerate(tris):
        if merged[i]:
            continue
        merged[i] = True
        ring = list(t.exterior.coords)[:3]
        for a, b in zip(ring, ring[1:] + ring[:1], strict=True):
            j = next((k for k in edge_of[frozenset((a, b))] if not merged[k]), None)
            if j is None:
                continue
            quad = shapely.union(t, tris[j])
            if (
                isinstance(quad, shapely.Polygon)
                and len(quad.exterior.coords) == 5
                and _convex(quad)
            ):
                merged[j] = True
                t = quad
                break
        pieces.append(t)
    return pieces


def _exactly_convex(polys: NDArray) -> NDArray[np.bool_]:
    """Which polygons (counter-clockwise, no holes; empty ones count) turn left or go straight
    at every vertex, in exact signs of their float64 cross products."""
    ring = shapely.get_exterior_ring(polys)
    xy, which = shapely.get_coordinates(ring, return_index=True)
    ok = np.ones(len(polys), dtype=bool)
    if len(xy) == 0:
        return ok
    start = np.searchsorted(which, np.arange(len(polys) + 1))
    count = np.diff(start) - 1  # vertices without the closing one
    local = np.arange(len(xy)) - start[which]
    keep = local < count[which]
    idx = np.flatnonzero(keep)
    nxt = start[which[idx]] + (local[idx] + 1) % count[which[idx]]
    nxt2 = start[which[idx]] + (local[idx] + 2) % count[which[idx]]
    d1 = xy[nxt] - xy[idx]
    d2 = xy[nxt2] - xy[nxt]
    turn = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    ok[which[idx[turn < 0]]] = False
    ok &= shapely.get_num_interior_rings(polys) <= 0
    return ok


def _convex(polygon: shapely.Polygon) -> bool:
    """Whether ``polygon`` (no holes) equals its convex hull, up to float rounding."""
    return bool(shapely.convex_hull(polygon).area - polygon.area <= 1e-9 * max(polygon.area, 1.0))


def building_prisms(
    polygons: NDArray,
    top: NDArray,
    base: NDArray,
    eta: float,
    pad: float,
    max_vertices: int | None = PRISM_VERTICES,
) -> Prisms:
    """:class:`Prisms` of every footprint whose pieces all grow and shrink into convex
    polygons of at most ``max_vertices`` vertices (the others are left out).

    Parameters
    ----------
    polygons : ndarray of shapely.Polygon (N,)
        Footprints (m).
    top, base : ndarray (N,)
        Roof and base heights (m).
    eta : float
        The perturbation bound (m): ``P+`` roofs are raised, ``P-`` roofs lowered and bases
        raised by it.
    pad : float
        Growth and shrinkage of the pieces (m, ``eta`` plus the rasteriser's margin).
    max_vertices : int or None
        Most vertices of a piece (:func:`convex_pieces`); None: no limit (every
        footprint is kept, a convex one whole).
    """
    pieces, owner = [], []
    for k, poly in enumerate(polygons):
        for piece in convex_pieces(poly, max_vertices):
            pieces.append(piece)
            owner.append(k)
    pieces_arr = np.array(pieces, dtype=object)
    owner_arr = np.array(owner, dtype=np.int64)
    # the hull of a grown piece contains it (convex up to the buffer's rounding)
    grown = shapely.orient_polygons(
        shapely.convex_hull(
            shapely.buffer(pieces_arr, pad, join_style="mitre", mitre_limit=_MITRE_LIMIT)
        ),
        exterior_cw=False,
    )
    shrunk = shapely.buffer(pieces_arr, -pad / np.cos(np.pi / 4.0), quad_segs=1)
    shrunk = shapely.orient_polygons(shrunk, exterior_cw=False)
    # a shrunk piece that is not one exactly convex polygon is dropped (nothing surely
    # shadowed by it)
    shrunk[(shapely.get_type_id(shrunk) != 3) | ~_exactly_convex(shrunk)] = shapely.Polygon()
    grown_n = shapely.get_num_coordinates(grown) - 1
    shrunk_n = np.where(shapely.is_empty(shrunk), 0, shapely.get_num_coordinates(shrunk) - 1)
    fits = shapely.get_type_id(grown) == 3  # one polygon each (3: Polygon)
    if max_vertices is not None:
        fits &= (grown_n <= max_vertices) & (shrunk_n <= max_vertices)
    whole = np.ones(len(polygons), dtype=bool)
    whole[owner_arr[~fits]] = False  # a building is burned here whole or not at all
    keep = whole[owner_arr]
    grown, shrunk, owner_arr = grown[keep], shrunk[keep], owner_arr[keep]

    def vertices(polys: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        ring = shapely.get_exterior_ring(polys)
        xy, which = shapely.get_coordinates(ring, return_index=True)
        last = np.r_[which[1:] != which[:-1], True] if len(which) else np.empty(0, bool)
        xy, which = xy[~last], which[~last]  # without each ring's closing vertex
        start = np.searchsorted(which, np.arange(len(polys) + 1)).astype(np.int64)
        return np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1]), start

    px, py, ps = vertices(grown)
    mx, my, ms = vertices(shrunk)
    return Prisms(px, py, ps, top[owner_arr] + eta, mx, my, ms, top[owner_arr] - eta,
                  base[owner_arr] + eta, owner_arr)  # fmt: skip
