"""Where the map is known (:class:`Coverage`), and which lines of sight leave it.

Every obstacle source of a World knows its data only over some area (its
*extent*, :attr:`geotrack.world.World.extents`): buildings the bbox they were
read in, else the convex hull of every feature read (skipped ones too); a
ground or surface grid its valid cells; each layer and the vegetation their
own. Beyond that area there may be buildings, hills or trees the World does
not have. The World's *coverage* is the intersection of its sources' extents,
or a polygon the user gives instead.

A line of sight is **unknown** when its ground track (the horizontal
projection of the segment UAV -> target) leaves the coverage: an end point
outside it, or the segment crossing its boundary (out and back in, for a
coverage that is not convex). Points on the boundary are inside.

- A convex coverage (one polygon equal to its convex hull, the usual case:
  a convex hull of buildings, a box) contains every segment between two of
  its points, so the end points decide: two vectorised point-in-polygon tests.
- Otherwise the boundary is extruded into tall vertical walls in a second
  Embree scene; a segment with both ends inside crosses the boundary iff it
  hits a wall: one batched occlusion call, on rays prepared exactly as the
  World's own (:mod:`geotrack.world.rays`). For all the segments from one UAV
  position to a cloud of targets, a distance test first settles the UAVs far
  enough from the boundary (no ray for them).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable

import numpy as np
import open3d as o3d
import shapely
from numpy.typing import ArrayLike, NDArray

from geotrack.errors import InputError
from geotrack.world.rays import grid_rays, pair_rays

#: Height (m) the boundary walls reach below the lowest and above the highest point of the
#: World: far beyond any UAV or target, so a segment cannot pass over or under them.
WALL_MARGIN_M = 100_000.0
#: Relative area difference under which a polygon counts as its own convex hull.
CONVEX_TOL = 1e-12
#: Point tests from which :meth:`Coverage.contains` bins the points into boxes first.
BIN_MIN_POINTS = 4096
#: Boxes per side of that binning.
BIN_SIDE = 32
#: Margin (m) each box is grown by, so that it holds every point binned into it.
BIN_MARGIN_M = 1e-3
#: Segments per Embree call (bounds the memory of the rays).
CHUNK_RAYS = 2_000_000

#: Held around every GEOS predicate on a coverage: a prepared geometry builds its indexes
#: lazily and is not thread-safe (libgeos/geos#825; two threads of an in-process Dask worker
#: mapping tiles of one World crashed the interpreter in ``shapely.covers``).
_PREPARED_LOCK = threading.Lock()


def polygonal(geometry: shapely.Geometry | None) -> shapely.Geometry:
    """The polygonal part of ``geometry``, valid (empty when it has none).

    Lines and points (e.g. where two extents only touch) are dropped.
    """
    if geometry is None or geometry.is_empty:
        return shapely.MultiPolygon()
    g = shapely.make_valid(geometry)
    if g.geom_type == "GeometryCollection":
        parts = [polygonal(p) for p in shapely.get_parts(g)]
        parts = [p for p in parts if not p.is_empty]
        return shapely.union_all(parts) if parts else shapely.MultiPolygon()
    return g if g.geom_type in ("Polygon", "MultiPolygon") else shapely.MultiPolygon()


def known_area(extents: Iterable[shapely.Geometry | None]) -> shapely.Geometry:
    """The intersection of the sources' extents (m): where every source is known.

    Returns
    -------
    shapely geometry
        Polygonal (:func:`polygonal`); empty without any extent, or when two
        do not overlap.
    """
    areas = [polygonal(e) for e in extents if e is not None]
    if not areas:
        return shapely.MultiPolygon()
    return polygonal(shapely.intersection_all(areas))


class Coverage:
    """The known part of a World's map and the test of its lines of sight.

    Parameters
    ----------
    area : shapely geometry
        Where the map is known (m, World CRS); its polygonal part is kept.
    origin : ndarray (3,)
        The World's local origin (m): the walls are stored relative to it, in
        float32, like the World's scene.
    z_range : (float, float)
        Lowest and highest point of the World (m).
    eps : numpy.float32
        The World's segment shortening (m, ``SEGMENT_EPS_M``): its rays are this
        coverage's rays.

    Attributes
    ----------
    area : shapely (Multi)Polygon
        The coverage (m, World CRS).
    area_m2 : float
        Its area (m²).
    convex : bool
        Whether it is one convex polygon (the end points decide every segment).
    """

    def __init__(
        self,
        area: shapely.Geometry,
        origin: NDArray,
        z_range: tuple[float, float],
        eps: np.float32,
    ) -> None:
        self.area = polygonal(area)
        self.eps = eps
        self.area_m2 = float(self.area.area)
        self.origin = np.asarray(origin, dtype=np.float64)
        shapely.prepare(self.area)
        hull_area = float(shapely.convex_hull(self.area).area)
        self.convex = (
            isinstance(self.area, shapely.Polygon)
            and self.area_m2 > 0
            and hull_area - self.area_m2 <= CONVEX_TOL * hull_area
        )
        self._boundary = self.area.boundary
        self._walls = None if self.convex else _wall_scene(self.area, self.origin, z_range)

    def contains(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.bool_]:
        """Whether points ``(x, y)`` (m, broadcast) are in the coverage or on its boundary.

        Many points are binned into :data:`BIN_SIDE` x :data:`BIN_SIDE` boxes over
        their extent, each grown by :data:`BIN_MARGIN_M`: a box the coverage
        covers holds only points inside, a box disjoint from it only points
        outside (GEOS's exact predicates); the points of the other boxes are
        tested one by one.
        """
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        with _PREPARED_LOCK:
            return self._contains(x, y)

    def _contains(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.bool_]:
        """:meth:`contains` of broadcast arrays, :data:`_PREPARED_LOCK` held."""
        if x.size < BIN_MIN_POINTS or not (np.isfinite(x).all() and np.isfinite(y).all()):
            return np.asarray(shapely.intersects_xy(self.area, x, y))
        xf, yf = x.ravel(), y.ravel()
        lo = np.array([xf.min(), yf.min()])
        size = np.maximum(np.array([xf.max(), yf.max()]) - lo, 1e-9) / BIN_SIDE
        ix = np.clip(((xf - lo[0]) / size[0]).astype(np.int64), 0, BIN_SIDE - 1)
        iy = np.clip(((yf - lo[1]) / size[1]).astype(np.int64), 0, BIN_SIDE - 1)
        gx, gy = np.meshgrid(np.arange(BIN_SIDE), np.arange(BIN_SIDE), indexing="ij")
        # each box spans its bin and a margin far beyond the rounding of the bin index
        bx, by = lo[0] + gx.ravel() * size[0], lo[1] + gy.ravel() * size[1]
        boxes = shapely.box(
            bx - BIN_MARGIN_M, by - BIN_MARGIN_M,
            bx + size[0] + BIN_MARGIN_M, by + size[1] + BIN_MARGIN_M,
        )  # fmt: skip
        state = np.where(
            shapely.covers(self.area, boxes), 1, np.where(shapely.disjoint(self.area, boxes), 0, -1)
        )[ix * BIN_SIDE + iy]
        mixed = np.flatnonzero(state < 0)
        state[mixed] = shapely.intersects_xy(self.area, xf[mixed], yf[mixed])
        return (state == 1).reshape(x.shape)

    def unknown(self, a: NDArray, b: NDArray) -> NDArray[np.bool_]:
        """Whether each segment ``a[i] -> b[i]`` ((N, 3), m) leaves the coverage, (N,)."""
        out = ~self.contains(a[:, 0], a[:, 1]) | ~self.contains(b[:, 0], b[:, 1])
        todo = np.flatnonzero(~out) if self._walls is not None else np.empty(0, int)
        for start in range(0, len(todo), CHUNK_RAYS):
            rows = todo[start : start + CHUNK_RAYS]
            rays = np.empty((len(rows), 6), dtype=np.float32)
            pair_rays(a[rows], b[rows], self.origin, self.eps, rays)
            out[rows] = self._hits_wall(rays)
        return out

    def unknown_pairs(self, uav: NDArray, ground: NDArray) -> NDArray[np.bool_]:
        """Whether the segment from each UAV position to each ground point leaves the coverage.

        Parameters
        ----------
        uav : ndarray (K, 3)
            UAV positions (m, World CRS).
        ground : ndarray (M, 3)
            Ground points (m).

        Returns
        -------
        ndarray of bool, shape (K, M)
        """
        inside_u = self.contains(uav[:, 0], uav[:, 1])
        inside_g = self.contains(ground[:, 0], ground[:, 1])
        out = ~inside_u[:, None] | ~inside_g[None, :]
        if self._walls is None or not out.size:
            return out
        g = np.ascontiguousarray(ground[inside_g])
        cols = np.flatnonzero(inside_g)
        u_rows = np.flatnonzero(inside_u & ~self._rows_inside(uav, g))
        rows_per_call = max(1, CHUNK_RAYS // max(len(g), 1))
        for start in range(0, len(u_rows), rows_per_call):
            rows = u_rows[start : start + rows_per_call]
            rays = np.empty((len(rows), len(g), 6), dtype=np.float32)
            grid_rays(np.ascontiguousarray(uav[rows]), g, self.origin, self.eps, rays)
            out[np.ix_(rows, cols)] = self._hits_wall(rays)
        return out

    def unknown_from(self, uav: NDArray, ground: NDArray) -> NDArray[np.bool_] | None:
        """:meth:`unknown_pairs` for one UAV position and ground points inside the coverage.

        Parameters
        ----------
        uav : ndarray (3,)
            UAV position (m, World CRS).
        ground : ndarray (M, 3)
            Ground points (m), each in the coverage (:meth:`contains`).

        Returns
        -------
        ndarray of bool (M,) or None
            Whether each segment leaves the coverage; None when none does
            (sure from bounds, or the coverage is convex and holds ``uav``).
        """
        if not self.contains(uav[0], uav[1]):
            return np.ones(len(ground), dtype=bool)
        u = uav[None, :]
        if self._walls is None or not len(ground) or self._rows_inside(u, ground)[0]:
            return None
        out = np.empty(len(ground), dtype=bool)
        for start in range(0, len(ground), CHUNK_RAYS):
            g = np.ascontiguousarray(ground[start : start + CHUNK_RAYS])
            rays = np.empty((1, len(g), 6), dtype=np.float32)
            grid_rays(u, g, self.origin, self.eps, rays)
            out[start : start + len(g)] = self._hits_wall(rays)[0]
        return out

    def _rows_inside(self, uav: NDArray, ground: NDArray) -> NDArray[np.bool_]:
        """For each UAV position, whether every segment to ``ground`` stays in the coverage
        for sure (no ray needed), given that ``uav`` and ``ground`` are inside it.

        With ``c`` the centre of the ground points' bounding box and ``R`` their
        largest distance to it, every segment from ``u`` to a ground point
        ``p`` lies within ``R`` of the segment ``u -> c`` (at parameter ``t``
        the two are ``t |p - c| <= R`` apart); when the coverage's boundary is
        farther than ``R`` from ``u -> c``, that neighbourhood, which holds
        ``u``, is inside.
        """
        if not len(ground):
            return np.ones(len(uav), dtype=bool)
        lo, hi = ground[:, :2].min(axis=0), ground[:, :2].max(axis=0)
        c = (lo + hi) / 2.0
        reach = float(np.sqrt(((ground[:, :2] - c) ** 2).sum(axis=1).max()))
        ends = np.stack([uav[:, :2], np.broadcast_to(c, (len(uav), 2))], axis=1)
        spokes = shapely.linestrings(ends)
        with _PREPARED_LOCK:
            return np.asarray(shapely.distance(self._boundary, spokes) > reach)

    def _hits_wall(self, rays: NDArray[np.float32]) -> NDArray[np.bool_]:
        assert self._walls is not None
        hit = self._walls.test_occlusions(o3d.core.Tensor.from_numpy(rays), tnear=0.0, tfar=1.0)
        return hit.numpy()


def coverage_geojson(
    area: shapely.Geometry, to_lonlat: Callable[[NDArray, NDArray], tuple] | None = None
) -> dict:
    """A coverage as a GeoJSON geometry, in the World CRS or through ``to_lonlat``.

    Parameters
    ----------
    area : shapely geometry
        The coverage (m, World CRS), e.g. :attr:`geotrack.world.World.coverage`.
    to_lonlat : callable, optional
        ``(x, y) -> (lon, lat)`` (e.g. :meth:`geotrack.world.World.to_lonlat`):
        the geometry in degrees (RFC 7946); else in the World CRS (m).
    """
    if to_lonlat is not None:
        convert = to_lonlat
        area = shapely.transform(area, lambda xy: np.column_stack(convert(xy[:, 0], xy[:, 1])))
    return shapely.geometry.mapping(area)


def read_coverage(path: object, crs: object) -> shapely.Geometry:
    """The union of the polygons of a GIS file, in ``crs``: a coverage the user gives.

    Raises
    ------
    InputError
        As :func:`geotrack.io.vector.read_polygons` (no polygons, no CRS, ...).
    """
    from geotrack.io.vector import read_polygons

    zones = read_polygons(path, crs=crs)  # type: ignore[arg-type]
    area = polygonal(shapely.union_all(zones.geometry.values))
    if area.is_empty:
        raise InputError(f"{path}: the coverage polygons have no area", params=("coverage",))
    return area


def _wall_scene(
    area: shapely.Geometry, origin: NDArray, z_range: tuple[float, float]
) -> o3d.t.geometry.RaycastingScene:
    """Embree scene of the boundary of ``area`` extruded into vertical walls (two triangles
    per edge, from ``z_range[0] - WALL_MARGIN_M`` to ``z_range[1] + WALL_MARGIN_M``)."""
    scene = o3d.t.geometry.RaycastingScene()
    rings = shapely.get_rings(shapely.get_parts(area)) if not area.is_empty else []
    edges = []
    for ring in rings:
        xy = shapely.get_coordinates(ring)
        edges.append(np.column_stack([xy[:-1], xy[1:]]))
    if not edges:
        return scene
    e = np.concatenate(edges) - np.tile(origin[:2], 2)  # (E, 4): x0, y0, x1, y1
    lo = z_range[0] - WALL_MARGIN_M - origin[2]
    hi = z_range[1] + WALL_MARGIN_M - origin[2]
    n = len(e)
    vertices = np.empty((n, 4, 3))
    vertices[:, 0] = np.column_stack([e[:, 0], e[:, 1], np.full(n, lo)])
    vertices[:, 1] = np.column_stack([e[:, 2], e[:, 3], np.full(n, lo)])
    vertices[:, 2] = np.column_stack([e[:, 2], e[:, 3], np.full(n, hi)])
    vertices[:, 3] = np.column_stack([e[:, 0], e[:, 1], np.full(n, hi)])
    base = 4 * np.arange(n)[:, None]
    triangles = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]])
    scene.add_triangles(
        o3d.core.Tensor(vertices.reshape(-1, 3).astype(np.float32)),
        o3d.core.Tensor(triangles.astype(np.uint32)),
    )
    scene.test_occlusions(o3d.core.Tensor(np.zeros((1, 6), dtype=np.float32)))  # build the BVH
    return scene
