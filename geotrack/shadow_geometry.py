"""The geometry of a shadow map: footprint edges and solids, casters, cells, terrain bounds, eta.

The pieces :func:`geotrack.shadows.grid_visibility` rasterises and the bounds
that make it exact (the proof is in :mod:`geotrack.shadows`).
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

from geotrack import cell_kernels as cells_k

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

#: A seen-predicate: ``(targets (M, 3), uav (3,)) -> bool (M,)``, False = not seen
#: whatever the line of sight (sensor range, elevation limits, coverage).
SeenPredicate = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.bool_]]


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


def offset_edges(polys: NDArray, distance: float) -> tuple[NDArray, NDArray]:
    """Polygons grown (``distance > 0``) or shrunk by at least ``|distance|`` (m).

    Growing uses mitred joins, cut (GEOS's limited mitre) no nearer than
    twice the distance from the vertex: the result contains every point within
    ``distance`` of the polygon, without adding vertices at convex corners.
    Shrinking uses round joins, which :func:`shapely.buffer` approximates by
    chords whose ends lie on the offset circle; with one chord per quarter
    circle the chords are within ``cos(pi / 4)`` of the radius, so buffering by
    ``distance / cos(pi / 4)`` stays inside the exactly shrunk polygon.
    Returns the polygon parts and the index of the input polygon of each.
    """
    if distance > 0:
        out = shapely.buffer(polys, distance, join_style="mitre", mitre_limit=2.0)
    else:
        out = shapely.buffer(polys, distance / np.cos(np.pi / 4.0), quad_segs=1)
    parts, owner = shapely.get_parts(out, return_index=True)
    keep = ~shapely.is_empty(parts)
    return parts[keep], owner[keep]


def burn_mask(
    shape: tuple[int, int], x0: float, y0: float, res: float, polys: NDArray
) -> NDArray[np.bool_]:
    """Cells whose centre is inside or on any of ``polys``."""
    mask = np.zeros(shape, dtype=bool)
    if len(polys) == 0:
        return mask
    edges, owner = ring_edges(polys, np.arange(len(polys)))
    order = np.argsort(owner, kind="stable")
    edges, owner = edges[order], owner[order]
    start = np.searchsorted(owner, np.arange(len(polys) + 1))
    box = shapely.bounds(polys)
    ex0, ey0, ex1, ey1 = (np.ascontiguousarray(edges[:, i]) for i in range(4))
    cells_k.burn_polygons(
        mask, x0, y0, res, ex0, ey0, ex1, ey1, start.astype(np.int64), box[:, 1].copy(),
        box[:, 3].copy(),
    )  # fmt: skip
    return mask


@dataclass
class Solids:
    """One set of prisms (all grown, or all shrunk) in the two forms the kernels take.

    ``edges`` (E, 4) ``[px, py, qx, qy]`` with ``top`` / ``base`` per edge:
    every ring edge (wedges, :func:`~geotrack.shadow_kernels.burn_wedges`).
    ``concave_*``: the same for the prisms that are not convex
    (:func:`~geotrack.shadow_kernels.burn_intervals` on flat ground).
    ``hull_*``: the convex ones' vertices and heights
    (:func:`~geotrack.shadow_kernels.burn_hulls`).
    """

    edges: NDArray[np.float64]
    top: NDArray[np.float64]
    base: NDArray[np.float64]
    concave_edges: NDArray[np.float64]
    concave_top: NDArray[np.float64]
    concave_base: NDArray[np.float64]
    hull_x: NDArray[np.float64]
    hull_y: NDArray[np.float64]
    hull_start: NDArray[np.int64]
    hull_top: NDArray[np.float64]
    hull_base: NDArray[np.float64]


def solids(parts: NDArray, top: NDArray, base: NDArray) -> Solids:
    """:class:`Solids` of polygon ``parts`` with per-part roof and base heights (m)."""
    parts = shapely.orient_polygons(parts, exterior_cw=False)
    n = len(parts)
    edges, owner = ring_edges(parts, np.arange(n)) if n else (np.empty((0, 4)), np.empty(0, int))
    # convex: no hole and no clockwise turn between consecutive edges of the exterior
    nxt = np.roll(np.arange(len(edges)), -1)
    ring_end = np.r_[owner[1:] != owner[:-1], True] if len(edges) else np.empty(0, bool)
    first = np.r_[True, owner[1:] != owner[:-1]] if len(edges) else np.empty(0, bool)
    nxt[ring_end] = np.flatnonzero(first)  # the last edge of each ring turns into its first
    d = edges[:, 2:] - edges[:, :2]
    turn = d[:, 0] * d[nxt, 1] - d[:, 1] * d[nxt, 0]
    convex = np.ones(n, dtype=bool)
    convex[owner[turn < 0]] = False
    convex &= shapely.get_num_interior_rings(parts) == 0
    concave = ~convex[owner]
    hull_xy, hull_owner = shapely.get_coordinates(
        shapely.get_exterior_ring(parts[convex]), return_index=True
    )
    keep = np.r_[hull_owner[1:] == hull_owner[:-1], False][: len(hull_owner)]  # no closing vertex
    hull_xy, hull_owner = hull_xy[keep], hull_owner[keep]
    start = np.searchsorted(hull_owner, np.arange(int(convex.sum()) + 1))
    return Solids(
        np.ascontiguousarray(edges), top[owner], base[owner],
        np.ascontiguousarray(edges[concave]), top[owner[concave]], base[owner[concave]],
        np.ascontiguousarray(hull_xy[:, 0]), np.ascontiguousarray(hull_xy[:, 1]),
        start.astype(np.int64), top[convex], base[convex],
    )  # fmt: skip


@dataclass
class Casters:
    """The grown prisms ``P+`` (may shadow) and the shrunk ones ``P-`` (surely shadow)."""

    plus: Solids
    minus: Solids


def shadow_casters(world: World, eta: float) -> Casters:
    """``P+`` (roof raised by ``eta``) and ``P-`` (roof lowered, base raised by ``eta``) of
    every building (computed once per World and ``eta``)."""

    def make() -> Casters:
        b = world.buildings
        top = b["top_m"].to_numpy(dtype=np.float64)
        base = b["base_m"].to_numpy(dtype=np.float64)
        pad = eta + RASTER_PAD_M
        grown, gown = offset_edges(b.geometry.values, pad)
        shrunk, sown = offset_edges(b.geometry.values, -pad)
        return Casters(
            solids(grown, top[gown] + eta, base[gown]),
            solids(shrunk, top[sown] - eta, base[sown] + eta),
        )

    return cached(world, ("casters", eta), make)


def footprints_offset(world: World, distance: float) -> NDArray:
    """The World's footprints grown or shrunk by ``distance`` (:func:`offset_edges`, cached)."""
    return cached(
        world,
        ("offset", distance),
        lambda: offset_edges(world.buildings.geometry.values, distance)[0],
    )


#: Per-World results that depend only on the World and a distance (the tiles of a map share them).
_WORLD_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def cached(world: World, key: tuple, make: Callable[[], object]):
    """``make()``, computed once per World and ``key`` (dropped with the World)."""
    store = _WORLD_CACHE.setdefault(world, {})
    if key not in store:
        if len(store) >= 8:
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


class TerrainBounds:
    """Per-waypoint bounds of the terrain between each map cell and the waypoint.

    The DEM cells over the map and the waypoints, each with its highest node
    and its steepest triangle's slope (``+inf`` with a no-data node), and for
    every map cell its DEM cell. :meth:`clear` takes the rectangle maxima of
    both towards the waypoint's DEM cell (:func:`geotrack.shadow_kernels.rectangle_max`)
    and applies :func:`geotrack.shadow_kernels.terrain_clear`.
    """

    def __init__(
        self,
        world: World,
        grid_box: NDArray[np.float64],
        pos: NDArray[np.float64],
        px: NDArray[np.float64],
        py: NDArray[np.float64],
        ground: NDArray[np.float64],
    ) -> None:
        t = world.terrain
        if t is None:
            raise ValueError("terrain bounds need a World with terrain")
        lo = np.minimum(grid_box[0], pos[:, :2].min(axis=0))
        hi = np.maximum(grid_box[1], pos[:, :2].max(axis=0))
        ny, nx = t.z.shape
        j0 = int(np.clip(np.floor((lo[0] - t.x[0]) / t.dx), 0, nx - 2))
        j1 = int(np.clip(np.ceil((hi[0] - t.x[0]) / t.dx), j0 + 1, nx - 1))
        i0 = int(np.clip(np.floor((lo[1] - t.y[0]) / t.dy), 0, ny - 2))
        i1 = int(np.clip(np.ceil((hi[1] - t.y[0]) / t.dy), i0 + 1, ny - 1))
        z = t.z[i0 : i1 + 1, j0 : j1 + 1]
        z00, z10, z01, z11 = z[:-1, :-1], z[:-1, 1:], z[1:, :-1], z[1:, 1:]
        with np.errstate(invalid="ignore"):
            top = np.maximum(np.maximum(z00, z10), np.maximum(z01, z11))
            slope = np.maximum(
                np.hypot((z10 - z00) / t.dx, (z11 - z10) / t.dy),  # triangle (00, 10, 11)
                np.hypot((z11 - z01) / t.dx, (z01 - z00) / t.dy),  # triangle (00, 11, 01)
            )
        self.top = np.where(np.isfinite(top), top, np.inf)
        self.slope = np.where(np.isfinite(slope), slope, np.inf)
        self.x0, self.y0, self.dx, self.dy = t.x[j0], t.y[i0], t.dx, t.dy
        self.px, self.py, self.ground = px, py, ground
        self.i, self.j = self._cell(px, py)

    def _cell(self, x: NDArray, y: NDArray) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """DEM cell (row, column in the window) holding each point, clipped into the window."""
        n, m = self.top.shape
        i = np.clip(np.floor((np.asarray(y) - self.y0) / self.dy), 0, n - 1).astype(np.int64)
        j = np.clip(np.floor((np.asarray(x) - self.x0) / self.dx), 0, m - 1).astype(np.int64)
        return i, j

    def scratch(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Buffers for :meth:`clear` (one pair per thread)."""
        return np.empty_like(self.top), np.empty_like(self.slope)

    def clear(
        self,
        uav: NDArray[np.float64],
        zt: NDArray[np.float64],
        margin: float,
        cells: NDArray[np.int64],
        out: NDArray[np.bool_],
        scratch: tuple[NDArray[np.float64], NDArray[np.float64]],
    ) -> None:
        """Set ``out[cells]``: the segment from each cell's target (heights ``zt``,
        flat) to ``uav`` stays ``margin`` (m) above the terrain."""
        iw, jw = self._cell(uav[0], uav[1])
        top_rect, slope_rect = scratch
        cells_k.rectangle_max(self.top, int(iw), int(jw), top_rect)
        cells_k.rectangle_max(self.slope, int(iw), int(jw), slope_rect)
        cells_k.terrain_clear(
            top_rect, slope_rect, self.i, self.j, cells, self.px, self.py, zt[cells],
            self.ground, float(uav[0]), float(uav[1]), float(uav[2]), margin, out,
        )  # fmt: skip


def row_min(zt: NDArray[np.float64]) -> NDArray[np.float64]:
    """Lowest target height (m) of each row of ``zt`` (rows, cols); inf for rows without one."""
    return np.where(np.isnan(zt), np.inf, zt).min(axis=1)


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
