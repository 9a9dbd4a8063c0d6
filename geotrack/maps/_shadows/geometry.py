"""The geometry of a shadow map: footprint edges and solids, casters, footprint cells, eta.

The pieces :func:`geotrack.maps._shadows.grid.grid_visibility` rasterises and the bounds
that make it exact (the proof is in :mod:`geotrack.maps._shadows.grid`).
"""

from __future__ import annotations

import os
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely
from numpy.typing import NDArray

from geotrack.maps._shadows import cell_kernels as cells_k
from geotrack.maps._shadows.prisms import Prisms, building_prisms

if TYPE_CHECKING:
    from geotrack.world import World

#: Threads that share the waypoints (the kernels release the GIL; Embree has its own).
THREADS = min(2, os.cpu_count() or 1)

#: Distance (m) that Embree's 1 mm end cuts and the waypoint margin add to ``eta``.
END_CUT_M = 1e-3

#: Extra growth / shrinkage (m) of the footprints covering the rasteriser's float64 rounding.
RASTER_PAD_M = 1e-6

#: Float32 machine epsilon.
_F32_EPS = float(np.finfo(np.float32).eps)


def perturbation_bound(extent: float) -> float:
    """The distance ``eta`` (m) that float32 rounding may move a point of the scene or a ray.

    Parameters
    ----------
    extent : float
        Largest coordinate magnitude relative to the World origin plus the
        longest segment (m).

    Returns
    -------
    float
        ``32 * eps32 * extent + 1e-6`` (m): each coordinate rounds by at most
        ``eps32 / 2`` of its magnitude, the ray direction by as much of the
        segment length, and Embree's watertight test errs by a few ulps of
        the vertex coordinates relative to the ray origin.
    """
    return 32.0 * _F32_EPS * float(extent) + 1e-6


def ring_edges(polys: NDArray, owner: NDArray) -> tuple[NDArray, NDArray]:
    """Directed ring edges (interior on the left) of polygons, and the building of each.

    Returns ``(xy (E, 4) = [px, py, qx, qy], building index (E,))``.
    """
    polys = shapely.orient_polygons(polys, exterior_cw=False)
    rings, ring_poly = shapely.get_rings(polys, return_index=True)
    xy, ring_of_pt = shapely.get_coordinates(rings, return_index=True)
    start = np.flatnonzero(ring_of_pt[:-1] == ring_of_pt[1:])
    edges = np.column_stack([xy[start], xy[start + 1]])
    return edges, owner[ring_poly[ring_of_pt[start]]]


def grow(polys: NDArray, distance: float) -> NDArray:
    """``polys`` grown by ``distance`` (m, > 0), limited mitres: a superset of the exact offset."""
    return shapely.buffer(polys, distance, join_style="mitre", mitre_limit=2.0)


def offset_edges(polys: NDArray, distance: float) -> tuple[NDArray, NDArray]:
    """Polygons grown (``distance > 0``) or shrunk by at least ``|distance|`` (m).

    Growing uses mitred joins, cut (GEOS's limited mitre) no nearer than
    twice the distance from the vertex: the result contains every point within
    ``distance`` of the polygon, without adding vertices at convex corners.
    Shrinking uses round joins, which :func:`shapely.buffer` approximates by
    chords whose ends lie on the offset circle; with one chord per quarter
    circle the chords are within ``cos(pi / 4)`` of the radius, so buffering by
    ``distance / cos(pi / 4)`` stays inside the exactly shrunk polygon.
    The outer rings are shrunk that way and the holes, grown as above, are cut
    out of them: GEOS's one-chord negative buffer of a polygon with a hole
    loses the hole now and then at such small distances (about 1 in 130
    rotations of a courtyard block at UTM magnitudes), which would make a
    courtyard "inside".
    Returns the polygon parts and the index of the input polygon of each.
    """
    if distance > 0:
        out = grow(polys, distance)
    else:
        shells = shapely.polygons(shapely.get_exterior_ring(polys))
        holes = shapely.difference(shells, polys)
        shrunk = shapely.buffer(shells, distance / np.cos(np.pi / 4.0), quad_segs=1)
        out = shapely.difference(shrunk, grow(holes, -distance))
    parts, owner = shapely.get_parts(out, return_index=True)
    keep = ~shapely.is_empty(parts)
    return parts[keep], owner[keep]


@dataclass
class PolygonEdges:
    """The ring edges of polygons, polygon by polygon, and their boxes (for
    :func:`~geotrack.maps._shadows.cell_kernels.burn_polygons`): polygon ``k`` owns the
    edges ``start[k] : start[k + 1]`` of ``ex0, ey0 -> ex1, ey1`` (m) and has the box
    ``box[k] = (xmin, ymin, xmax, ymax)``."""

    ex0: NDArray[np.float64]
    ey0: NDArray[np.float64]
    ex1: NDArray[np.float64]
    ey1: NDArray[np.float64]
    start: NDArray[np.int64]
    box: NDArray[np.float64]


def polygon_edges(polys: NDArray) -> PolygonEdges:
    """:class:`PolygonEdges` of ``polys``."""
    if len(polys) == 0:
        empty = np.empty(0)
        return PolygonEdges(empty, empty, empty, empty, np.zeros(1, np.int64), np.empty((0, 4)))
    edges, owner = ring_edges(polys, np.arange(len(polys)))
    order = np.argsort(owner, kind="stable")
    edges, owner = edges[order], owner[order]
    start = np.searchsorted(owner, np.arange(len(polys) + 1)).astype(np.int64)
    ex0, ey0, ex1, ey1 = (np.ascontiguousarray(edges[:, i]) for i in range(4))
    return PolygonEdges(ex0, ey0, ex1, ey1, start, shapely.bounds(polys).reshape(-1, 4))


def burn_mask(
    shape: tuple[int, int], x0: float, y0: float, res: float, polys: PolygonEdges
) -> NDArray[np.bool_]:
    """Cells whose centre is inside or on any of the polygons ``polys``."""
    rows, cols = shape
    mask = np.zeros(shape, dtype=bool)
    b = polys.box
    which = np.flatnonzero(
        (b[:, 2] >= x0) & (b[:, 0] <= x0 + cols * res) & (b[:, 3] >= y0 - rows * res)
        & (b[:, 1] <= y0)
    )  # fmt: skip
    cells_k.burn_polygons(
        mask, x0, y0, res, polys.ex0, polys.ey0, polys.ex1, polys.ey1, polys.start, b[:, 1].copy(),
        b[:, 3].copy(), which,
    )  # fmt: skip
    return mask


@dataclass
class Solids:
    """One set of prisms (all grown, or all shrunk) as edges, for the wedges over terrain.

    ``edges`` (E, 4) ``[px, py, qx, qy]`` with ``top`` / ``base`` per edge: every
    ring edge (:func:`~geotrack.maps._shadows.wedge_kernels.burn_wedges`).
    ``building``: the World building (row of :attr:`World.buildings`) of each edge.
    """

    edges: NDArray[np.float64]
    top: NDArray[np.float64]
    base: NDArray[np.float64]
    building: NDArray[np.int64]


def solids(parts: NDArray, top: NDArray, base: NDArray, building: NDArray) -> Solids:
    """:class:`Solids` of polygon ``parts`` with per-part roof and base heights (m) and
    buildings."""
    parts = shapely.orient_polygons(parts, exterior_cw=False)
    n = len(parts)
    edges, owner = ring_edges(parts, np.arange(n)) if n else (np.empty((0, 4)), np.empty(0, int))
    return Solids(
        np.ascontiguousarray(edges), top[owner], base[owner], building[owner].astype(np.int64)
    )


@dataclass
class Casters:
    """Over a DEM: the grown prisms ``P+`` (may shadow) and the shrunk ones ``P-`` (surely
    shadow), as edges and as pieces.

    ``on_terrain`` (one per building): the terrain fills the footprint's column
    below the base (a DEM under the whole footprint, nowhere below the base:
    :func:`terrain_fills_columns`). ``prisms``: the buildings as small convex
    pieces (:func:`geotrack.maps._shadows.prisms.building_prisms`, for the terrain
    kernel); ``plus_handed`` / ``minus_handed`` (one per edge of ``plus`` /
    ``minus``): the roof of ``P+`` of a building in ``prisms`` (``+inf`` for
    the others), whose edges the wedges skip when the UAV is above it.
    """

    plus: Solids
    minus: Solids
    on_terrain: NDArray[np.bool_]
    prisms: Prisms
    plus_handed: NDArray[np.float64]
    minus_handed: NDArray[np.float64]


def terrain_fills_columns(world: World) -> NDArray[np.bool_]:
    """Buildings whose footprint's column below the base is all terrain (one bool each).

    True when the building stands on the ground (``min_height_m == 0``) and the
    DEM's lowest point under the whole footprint (:meth:`Terrain.min_under`,
    NaN where part of it has no data) is not below ``base_m``: then the prism
    and the ground under it together fill ``footprint x (-inf, top]``.
    """
    b = world.buildings
    if world.terrain is None or len(b) == 0:
        return np.zeros(len(b), dtype=bool)
    base = b["base_m"].to_numpy(dtype=np.float64)
    under = world.terrain.min_under(b.geometry.values)
    with np.errstate(invalid="ignore"):
        return (b["min_height_m"].to_numpy(dtype=np.float64) == 0.0) & (under >= base)


def shadow_casters(world: World, eta: float) -> Casters:
    """:class:`Casters` of every building, for the per-cell path over a DEM (computed once
    per World and ``eta``)."""

    def make() -> Casters:
        b = world.buildings
        top = b["top_m"].to_numpy(dtype=np.float64)
        base = b["base_m"].to_numpy(dtype=np.float64)
        pad = eta + RASTER_PAD_M
        grown, gown = offset_edges(b.geometry.values, pad)
        shrunk, sown = offset_edges(b.geometry.values, -pad)
        plus = solids(grown, top[gown] + eta, base[gown], gown)
        minus = solids(shrunk, top[sown] - eta, base[sown] + eta, sown)
        prisms = building_prisms(b.geometry.values, top, base, eta, pad)
        handed = np.full(len(b), np.inf)
        handed[prisms.building] = prisms.plus_top
        return Casters(
            plus, minus, terrain_fills_columns(world), prisms, handed[plus.building],
            handed[minus.building],
        )  # fmt: skip

    return cached(world, ("casters", eta), make)


def flat_casters(world: World, eta: float) -> Prisms:
    """On flat ground: every building as convex pieces of any size (a convex footprint
    whole), grown into ``P+`` and shrunk into ``P-`` by ``eta``
    (:func:`~geotrack.maps._shadows.kernels.burn_flat`; computed once per World and ``eta``)."""

    def make() -> Prisms:
        b = world.buildings
        top = b["top_m"].to_numpy(dtype=np.float64)
        base = b["base_m"].to_numpy(dtype=np.float64)
        return building_prisms(b.geometry.values, top, base, eta, eta + RASTER_PAD_M, None)

    return cached(world, ("flat casters", eta), make)


def footprints_offset(world: World, distance: float) -> PolygonEdges:
    """The edges of the World's footprints grown or shrunk by ``distance`` (:func:`offset_edges`,
    cached)."""
    return cached(
        world,
        ("offset", distance),
        lambda: polygon_edges(offset_edges(world.buildings.geometry.values, distance)[0]),
    )


def building_bounds(world: World) -> NDArray[np.float64]:
    """``(xmin, ymin, xmax, ymax, base, top)`` (m) of every building (N, 6), cached."""

    def make() -> NDArray[np.float64]:
        b = world.buildings
        box = shapely.bounds(b.geometry.values).reshape(-1, 4)
        return np.column_stack([box, b["base_m"].to_numpy(float), b["top_m"].to_numpy(float)])

    return cached(world, ("bounds",), make)


def clear_of_obstacles(world: World, pos: NDArray[np.float64], margin: float) -> NDArray[np.bool_]:
    """Whether each point ``pos`` (N, 3) is more than ``margin`` (m) from every obstacle:
    :meth:`World.clearance` ``> margin``, asked only for the points that are within
    ``margin`` of a building's box (its footprint's bounds from its base to its top) or, over
    a DEM, of any point (the ground plane z = 0 is checked here)."""
    if world.terrain is not None:
        return world.clearance(pos) > margin
    b = building_bounds(world)
    ask = np.abs(pos[:, 2]) <= margin  # the ground plane
    for start in range(0, len(pos), 256):  # (positions x buildings) booleans in chunks
        p = pos[start : start + 256, None, :]
        near = (
            (p[..., 0] >= b[:, 0] - margin) & (p[..., 0] <= b[:, 2] + margin)
            & (p[..., 1] >= b[:, 1] - margin) & (p[..., 1] <= b[:, 3] + margin)
            & (p[..., 2] >= b[:, 4] - margin) & (p[..., 2] <= b[:, 5] + margin)
        )  # fmt: skip
        ask[start : start + 256] |= near.any(axis=1)
    clear = np.ones(len(pos), dtype=bool)
    if ask.any():
        clear[ask] = world.clearance(pos[ask]) > margin
    return clear


#: Per-World results that depend only on the World and a distance (the tiles of a map share them).
_WORLD_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def cached(world: World, key: tuple, make: Callable[[], object]):
    """``make()``, computed once per World and ``key`` (dropped with the World)."""
    store = _WORLD_CACHE.setdefault(world, {})
    if key not in store:
        if len(store) >= 16:
            store.clear()
        store[key] = make()
    return store[key]


def footprint_cells(
    world: World, x: NDArray[np.float64], y: NDArray[np.float64], near_m: float = RASTER_PAD_M
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Grid cells in or on a footprint (:meth:`World.inside_building`, faster), and cells near one.

    Centres inside the footprints shrunk by :data:`RASTER_PAD_M` are inside,
    centres outside the footprints grown by ``near_m`` are outside and not
    near (the rasteriser's rounding is far below both); only the centres in
    between are asked of :meth:`World.inside_building`. The inside mask is
    the same as that method's.

    Parameters
    ----------
    world : World
    x : ndarray (cols,)
        Cell-centre eastings (m), ascending, evenly spaced.
    y : ndarray (rows,)
        Cell-centre northings (m), descending, same spacing.
    near_m : float
        Distance (m, at least :data:`RASTER_PAD_M`) within which a cell outside
        the footprints counts as near one.

    Returns
    -------
    inside : ndarray (rows, cols) bool
        Centre in or on a footprint.
    near : ndarray (rows, cols) bool
        Centre outside every footprint, within ``near_m`` of one (possibly
        a little farther: a superset).
    """
    rows, cols = len(y), len(x)
    res = grid_spacing(x, y)
    x0, y0 = float(x[0]) - res / 2.0, float(y[0]) + res / 2.0
    near_m = max(near_m, RASTER_PAD_M)
    grown = burn_mask((rows, cols), x0, y0, res, footprints_offset(world, near_m))
    inside = burn_mask((rows, cols), x0, y0, res, footprints_offset(world, -RASTER_PAD_M))
    r, c = np.nonzero(grown & ~inside)
    inside[r, c] = world.inside_building(x[c], y[r])
    return inside, grown & ~inside


def grid_spacing(x: NDArray[np.float64], y: NDArray[np.float64]) -> float:
    """Cell size (m) of a grid given by its cell-centre coordinates."""
    return float(x[1] - x[0]) if len(x) > 1 else float(y[0] - y[1])


def row_min(zt: NDArray[np.float64]) -> NDArray[np.float64]:
    """Lowest target height (m) of each row of ``zt`` (rows, cols); inf for rows without one."""
    return np.where(np.isnan(zt), np.inf, zt).min(axis=1)


def bit_rows(mask: NDArray[np.bool_]) -> NDArray[np.uint64]:
    """``mask`` (rows, cols) as rows of uint64 words, cell ``c`` at bit ``c % 64`` of word
    ``c // 64`` (:func:`geotrack.maps._shadows.kernels.all_settled`)."""
    rows, cols = mask.shape
    padded = np.zeros((rows, -(-cols // 64) * 64), dtype=bool)
    padded[:, :cols] = mask
    return np.packbits(padded, axis=1, bitorder="little").view("<u8").astype(np.uint64)


def tile_min(zt: NDArray[np.float64], tile: int) -> NDArray[np.float64]:
    """Lowest target height (m) of each ``tile`` x ``tile`` tile of ``zt`` (rows, cols); inf for
    tiles without one."""
    low = np.where(np.isnan(zt), np.inf, zt)
    low = np.minimum.reduceat(low, np.arange(0, zt.shape[0], tile), axis=0)
    return np.minimum.reduceat(low, np.arange(0, zt.shape[1], tile), axis=1)


def row_blocks(zt: NDArray[np.float64], block: int) -> tuple[NDArray, NDArray]:
    """Lowest and highest target height (m) of each run of ``block`` cells of each row of
    ``zt`` (rows, cols): two (rows, ceil(cols / block)) arrays, inf / -inf without targets."""
    start = np.arange(0, zt.shape[1], block)
    known = ~np.isnan(zt)
    low = np.minimum.reduceat(np.where(known, zt, np.inf), start, axis=1)
    high = np.maximum.reduceat(np.where(known, zt, -np.inf), start, axis=1)
    return low, high


def reach_of(pos: NDArray[np.float64], grid_box: NDArray[np.float64]) -> NDArray[np.float64]:
    """Horizontal distance (m) from each UAV position to the farthest corner of the grid."""
    far = np.abs(pos[:, None, :2] - grid_box[None, :, :]).max(axis=1)
    return np.hypot(far[:, 0], far[:, 1])


def eta_bound(
    world: World,
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    ground: NDArray[np.float64],
    target_height_m: float,
    pos: NDArray[np.float64],
) -> float:
    """:func:`perturbation_bound` of a map (the scene, the grid's targets, the UAVs), rounded
    up to a power of two."""
    res = grid_spacing(x, y)
    box = np.array([[x[0] - res, y[-1] - res], [x[-1] + res, y[0] + res]])
    known = ground[np.isfinite(ground)]
    zlo, zhi = (float(known.min()), float(known.max())) if known.size else (0.0, 0.0)
    pts = np.concatenate(
        [
            np.column_stack([box, [zlo, zhi + target_height_m]]),
            pos,
            np.array(
                [[*world.bounds[:2], world.z_range[0]], [*world.bounds[2:], world.z_range[1]]]
            ),
        ]
    )
    magnitude = float(np.abs(pts - world.origin).max())
    length = float(np.hypot(reach_of(pos, box), np.abs(pos[:, 2] - zlo)).max())
    eta = perturbation_bound(magnitude + length)
    return float(2.0 ** np.ceil(np.log2(eta)))  # a power of two: the tiles of a map share it
