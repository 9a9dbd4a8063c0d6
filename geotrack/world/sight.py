"""Lines of sight in a World's scene: blocked segments, visibility of all pairs, clearance.

Every query prepares its Embree rays with :mod:`geotrack.world.rays` (the one
ray formula; NaN or infinite coordinates are an :class:`InputError`).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import open3d as o3d
import shapely
from numpy.typing import ArrayLike, NDArray

from geotrack.errors import InputError
from geotrack.world.ground import GroundQueries
from geotrack.world.rays import first_non_finite, grid_rays, pair_rays

#: Length (m) cut from both ends of every segment in :meth:`World.blocked`.
SEGMENT_EPS_M = 1e-3
_EPS32 = np.float32(SEGMENT_EPS_M)

#: Stride (points) of the first distances :meth:`World.paths_clear` computes along a path.
FIRST_STRIDE = 32
#: Slack (m) of the bounds :meth:`World.paths_clear` settles points with (float32 distances).
CERTIFY_SLACK_M = 0.01

#: Segments per Embree call in :meth:`World.visibility` (bounds the memory used).
_CHUNK_RAYS = 2_000_000


def _points(p: ArrayLike, what: str) -> NDArray[np.float64]:
    """``p`` as a C-contiguous float64 (N, 3) array, else :class:`InputError`."""
    arr = np.ascontiguousarray(p, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{what}: expected an (N, 3) array of points, got shape {arr.shape}")
    return arr


def _pair_points(
    uav: ArrayLike, ground: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """UAV positions and ground points of a pair query, each as :func:`_points`."""
    return _points(uav, "uav"), _points(ground, "ground")


def _row_chunks(k: int, m: int) -> Iterator[slice]:
    """Slices of ``k`` UAV rows, each with at most :data:`_CHUNK_RAYS` pairs with ``m`` points."""
    rows = max(1, _CHUNK_RAYS // max(m, 1))
    return (slice(r0, r0 + rows) for r0 in range(0, k, rows))


def _segment_ends(a: ArrayLike, b: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """End points ``a``, ``b`` as :func:`_points`, as many of each, else :class:`InputError`."""
    a = _points(a, "a")
    b = _points(b, "b")
    if len(a) != len(b):
        raise InputError(f"a, b: expected the same number of points, got {len(a)} and {len(b)}")
    return a, b


def _non_finite(points: dict[str, NDArray[np.float64]]) -> InputError:
    """The error for the first named point array with a NaN or infinite coordinate."""
    for what, p in points.items():
        row = first_non_finite(p)
        if row >= 0:
            return InputError(f"{what}: point {row} has a non-finite coordinate {p[row].tolist()}")
    raise AssertionError("no non-finite coordinate")  # pragma: no cover - callers checked


def _node_window(nodes: NDArray[np.float64], lo: float, hi: float) -> slice:
    """The nodes of a grid axis (ascending or descending) covering ``[lo, hi]`` and one beyond."""
    asc = nodes[0] <= nodes[-1]
    axis = nodes if asc else nodes[::-1]
    i0 = max(int(np.searchsorted(axis, lo, side="right")) - 2, 0)
    i1 = min(int(np.searchsorted(axis, hi, side="left")) + 2, len(axis))
    return slice(i0, i1) if asc else slice(len(axis) - i1, len(axis) - i0)


class SightLines(GroundQueries):
    """The line-of-sight methods of :class:`geotrack.world.World` (a mixin).

    Attributes used: ``scene`` (Embree), ``origin``, ``terrain``, ``layers`` and the
    World's ground and footprint queries.
    """

    layers: dict  # the World's obstacle layers by name (geotrack.world.core.World.layers)

    def blocked(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.bool_]:
        """Exact occlusion of the open segments ``a[i] -> b[i]``.

        Parameters
        ----------
        a, b : array_like of float, shape (N, 3)
            Segment end points (m, World CRS).

        Returns
        -------
        ndarray of bool, shape (N,)
            True when the segment, shortened by :data:`SEGMENT_EPS_M` at both
            ends, hits a building or terrain triangle (one Embree call).

        Raises
        ------
        InputError
            Shapes that differ, or a point with a NaN or infinite coordinate.

        Examples
        --------
        From a target in the demo city's central square, to a UAV straight
        above it, to one 150 m west (behind the towers west of the square) and
        to one 150 m south (over the park), both 60 m above the ground:

        >>> from geotrack.world import World
        >>> world = World.from_files("data/demo_city.geojson", "data/demo_dem.tif")
        >>> x, y = world.to_local(-119.05, 40.85)
        >>> ground = float(world.ground_z(x, y))
        >>> target = np.array([[x, y, ground + 1.5]] * 3)
        >>> uavs = np.array([[x, y, ground + 120.0], [x - 150.0, y, ground + 60.0],
        ...                  [x, y - 150.0, ground + 60.0]])
        >>> world.blocked(uavs, target).tolist()
        [False, True, False]
        """
        a, b = _segment_ends(a, b)
        rays = np.empty((len(a), 6), dtype=np.float32)
        if pair_rays(a, b, self.origin, _EPS32, rays) >= 0:
            raise _non_finite({"a": a, "b": b})
        return self._occluded(rays)

    def _occluded(self, rays: NDArray[np.float32]) -> NDArray[np.bool_]:
        """One Embree occlusion call on prepared rays ``(..., 6)`` (:mod:`geotrack.world.rays`)."""
        hit = self.scene.test_occlusions(o3d.core.Tensor.from_numpy(rays), tnear=0.0, tfar=1.0)
        return hit.numpy()

    def visibility(self, uav: ArrayLike, ground: ArrayLike) -> NDArray[np.bool_]:
        """Line of sight between every UAV position and every ground point.

        Parameters
        ----------
        uav : array_like of float, shape (K, 3)
            UAV positions (m, World CRS).
        ground : array_like of float, shape (M, 3)
            Ground points (m, World CRS).

        Returns
        -------
        ndarray of bool, shape (K, M)
            True where the segment is clear (not :meth:`blocked`).

        Raises
        ------
        InputError
            A point with a NaN or infinite coordinate.
        """
        uav, ground = _pair_points(uav, ground)
        k, m = len(uav), len(ground)
        out = np.empty((k, m), dtype=bool)
        for rows in _row_chunks(k, m):  # each one batched Embree call
            part = uav[rows]
            rays = np.empty((len(part), m, 6), dtype=np.float32)
            if grid_rays(part, ground, self.origin, _EPS32, rays) >= 0:
                raise _non_finite({"uav": uav, "ground": ground})
            np.logical_not(self._occluded(rays), out=out[rows])
        if k == 0 and first_non_finite(ground) >= 0:
            raise _non_finite({"ground": ground})
        return out

    def clearance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Distance (m) from each point to the nearest obstacle surface.

        Parameters
        ----------
        points : array_like of float, shape (N, 3)
            Positions (m, World CRS).

        Returns
        -------
        ndarray of float64, shape (N,)
            3-D distance to the nearest building or terrain triangle (or to the
            ground plane z = 0 without a DEM); negative inside a building solid
            or below the ground. For footprints of 3-D models (``solid`` not
            ``"extruded"``) "inside" is the prism from their lowest to their
            highest point (conservative under a gable or over an overhang).

        Raises
        ------
        InputError
            A point with a NaN or infinite coordinate.
        """
        p = _points(points, "points")
        if first_non_finite(p) >= 0:
            raise _non_finite({"points": p})
        d = self._distance(p)
        return np.where(self._inside(p), -d, d)

    def paths_clear(
        self, paths: ArrayLike, clearance_m: float, margin_m: ArrayLike
    ) -> NDArray[np.bool_]:
        """Whether every point of each path clears the obstacles: the decision of :meth:`clearance`.

        Row ``i`` passes when ``clearance(p) - margin_m[i] >= clearance_m`` at
        each of its points ``p`` (the same float64 expression as on
        :meth:`clearance`'s values), but without computing every distance:
        the distance to the obstacle surfaces is 1-Lipschitz, so a point at
        distance ``d`` from the surfaces puts every point within ``e`` of it at
        least ``d - e`` away. The distances are computed on every
        :data:`FIRST_STRIDE`-th point of each path first, then on halving
        strides only at the points those bounds do not settle (with a slack of
        :data:`CERTIFY_SLACK_M` for the float32 distances) and only on the
        paths not yet refused; at stride 1 every point left is computed. The
        inside test (building solids, below the ground) runs on every point,
        against the footprints whose boxes and height ranges meet the path's.

        Parameters
        ----------
        paths : array_like of float, shape (M, P, 3)
            Points of M paths (m, World CRS); neighbours in a row should be
            close (points along a path) for the bounds to settle many.
        clearance_m : float
            Required clearance (m).
        margin_m : array_like of float, shape (M,)
            Extra clearance (m) per path (e.g. the Lipschitz margin between
            check points).

        Returns
        -------
        ndarray of bool, shape (M,)
            Equal to ``(clearance(pts) - margin_m[:, None] >= clearance_m).all(axis=1)``.

        Raises
        ------
        InputError
            A point with a NaN or infinite coordinate.

        Examples
        --------
        >>> import geopandas as gpd, shapely
        >>> from geotrack.world import World
        >>> box = gpd.GeoDataFrame({"height_m": [50.0]}, geometry=[shapely.box(0, 0, 10, 10)],
        ...                        crs="EPSG:32633")
        >>> world = World.from_geodataframe(box)
        >>> # 20 m from a wall; then 10 m over the roof
        >>> paths = [[[5, -20, 20], [5, -40, 20]], [[5, -20, 60], [5, 5, 60]]]
        >>> world.paths_clear(paths, 15.0, [0.0, 0.0]).tolist()
        [True, False]
        """
        pts = np.ascontiguousarray(paths, dtype=np.float64)
        if pts.ndim != 3 or pts.shape[2] != 3:
            raise InputError(f"paths: expected an (M, P, 3) array of points, got {pts.shape}")
        m, n = pts.shape[:2]
        flat = pts.reshape(-1, 3)
        if first_non_finite(flat) >= 0:
            raise _non_finite({"paths": flat})
        margin = np.broadcast_to(np.asarray(margin_m, dtype=np.float64), (m,))
        ok = np.ones(m, dtype=bool)
        # settled by the local heights: clear, without a distance
        rows = ~self._above_everything_near(pts, clearance_m + margin + CERTIFY_SLACK_M)
        if rows.any():
            ok[rows] = self._clear_by_distances(pts[rows], clearance_m, margin[rows, None])
        return ok

    def _clear_by_distances(
        self, pts: NDArray[np.float64], clearance_m: float, margin: NDArray[np.float64]
    ) -> NDArray[np.bool_]:
        """:meth:`paths_clear` of finite paths (M, P, 3), ``margin`` (M, 1): the distances
        on halving strides where the Lipschitz bounds do not settle the points."""
        m, n = pts.shape[:2]
        flat = pts.reshape(-1, 3)
        ok = np.ones(m, dtype=bool)
        if flat[:, 2].min() > self.z_range[1]:  # above every roof and the ground
            inside = np.zeros((m, n), dtype=bool)
        else:
            inside = self._inside(flat, self._maybe_in_footprint(pts)).reshape(m, n)
        dist = np.full((m, n), np.nan)  # the distances computed (NaN: not computed)
        low = np.full((m, n), -np.inf)  # lower bounds of the distances

        def compute(todo: NDArray[np.bool_]) -> None:
            """Distances of the points ``todo`` (M, P); refuse the rows where one fails."""
            r, c = np.nonzero(todo)
            if not len(r):
                return
            d = self._distance(flat[r * n + c])
            dist[r, c] = d
            clear = np.where(inside[r, c], -d, d)
            bad = np.zeros(m, dtype=bool)
            bad[r[~(clear - margin[r, 0] >= clearance_m)]] = True
            ok[bad] = False

        compute(inside & ok[:, None])  # inside: never settled by a bound
        stride = max(1, FIRST_STRIDE)
        while stride > n // 2 and stride > 1:
            stride //= 2
        j = np.arange(n)
        while True:
            grid = np.zeros(n, dtype=bool)
            grid[::stride] = True
            settled = ~inside & (low - margin >= clearance_m + CERTIFY_SLACK_M)
            compute(grid[None, :] & ok[:, None] & np.isnan(dist) & ~settled)
            if stride == 1 or not ok.any():
                return ok
            # bounds from the two nearest grid points of each point (the path is closed),
            # on the rows still open
            live = np.flatnonzero(ok & (np.isnan(dist) & ~settled).any(axis=1))
            if not len(live):
                return ok
            p, lo = pts[live], low[live]
            for a in ((j // stride) * stride, ((j // stride + 1) * stride) % n):
                diff = p - p[:, a]
                gap = np.sqrt(np.einsum("mpk,mpk->mp", diff, diff))
                lo = np.fmax(lo, dist[live][:, a] - gap)
            low[live] = lo
            stride //= 2

    def _above_everything_near(
        self, pts: NDArray[np.float64], reach_m: NDArray[np.float64]
    ) -> NDArray[np.bool_]:
        """Paths (M, P, 3) at least ``reach_m`` (M,) above every obstacle within that reach.

        The highest obstacle near a path is bounded by the tops of the footprints
        whose boxes meet the path's box grown by ``reach_m``, and the highest DEM node
        of that box grown by one node (a terrain triangle is below its highest
        vertex) or the ground plane z = 0 without a DEM. A path that high above it
        clears every obstacle by ``reach_m``: its distances need not be computed.
        Only for scenes of extruded footprints and terrain (no other layers): else
        all False.
        """
        m = len(pts)
        if self.layers or not m:
            return np.zeros(m, dtype=bool)
        lo, hi = pts.min(axis=1), pts.max(axis=1)  # (M, 3)
        x0, y0 = lo[:, 0] - reach_m, lo[:, 1] - reach_m
        x1, y1 = hi[:, 0] + reach_m, hi[:, 1] + reach_m
        top = np.zeros(m) if self.terrain is None else np.full(m, -np.inf)
        if len(self.buildings):
            rows, cols = self._tree.query(shapely.box(x0, y0, x1, y1))
            np.maximum.at(top, rows, self._solid_z()[1][cols])
        if self.terrain is not None:
            t = self.terrain
            for i in range(m):
                zx = _node_window(t.x, x0[i], x1[i])
                zy = _node_window(t.y, y0[i], y1[i])
                z = t.z[zy][:, zx]
                # NaN nodes (no data) bound nothing: over_dem refuses those paths
                top[i] = np.inf if not z.size or np.isnan(z).any() else max(top[i], z.max())
        return lo[:, 2] - top >= reach_m

    def _distance(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unsigned distance (m) from finite points (N, 3) to the nearest obstacle surface."""
        q = (p - self.origin).astype(np.float32)
        d = self.scene.compute_distance(o3d.core.Tensor(q)).numpy().astype(np.float64)
        if self.terrain is None:
            d = np.minimum(d, np.abs(p[:, 2]))
        return d

    def _inside(
        self, p: NDArray[np.float64], maybe: NDArray[np.bool_] | None = None
    ) -> NDArray[np.bool_]:
        """Whether points (N, 3) lie inside a building solid or below the ground.

        ``maybe`` (N,): the points that can lie in a footprint (the others are
        known to lie outside every footprint's box or height range); default all.
        """
        ground = self.ground_z(p[:, 0], p[:, 1])
        inside = p[:, 2] < np.where(np.isnan(ground), -np.inf, ground)
        idx = np.arange(len(p)) if maybe is None else np.flatnonzero(maybe)
        i, j = self._solids_containing(p[idx, 0], p[idx, 1])
        i = idx[i]
        z = p[i, 2]
        base, top = self._solid_z()
        inside[i[(base[j] <= z) & (z <= top[j])]] = True
        return inside

    def _solid_z(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The buildings' ``base_m`` and ``top_m`` (m) as arrays, read once."""
        cached = self.__dict__.get("_solid_z_arrays")
        if cached is None:
            b = self.buildings
            cached = (b["base_m"].to_numpy(np.float64), b["top_m"].to_numpy(np.float64))
            self.__dict__["_solid_z_arrays"] = cached
        return cached

    def _maybe_in_footprint(self, pts: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Points of paths (M, P, 3) inside the box of a footprint whose height range meets theirs.

        Returns (M * P,). One STRtree query with the paths' boxes; a point in
        a footprint of its height is in this set (exact prefilter).
        """
        m, n = pts.shape[:2]
        lo, hi = pts.min(axis=1), pts.max(axis=1)  # (M, 3)
        rows, cols = self._tree.query(shapely.box(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1]))
        base, top = self._solid_z()
        keep = (base[cols] <= hi[rows, 2]) & (top[cols] >= lo[rows, 2])
        rows, cols = rows[keep], cols[keep]
        maybe = np.zeros((m, n), dtype=bool)
        if len(rows):
            box = shapely.bounds(self._tree.geometries[cols])  # (K, 4)
            x, y = pts[rows, :, 0], pts[rows, :, 1]  # (K, P)
            hit = (x >= box[:, :1]) & (x <= box[:, 2:3]) & (y >= box[:, 1:2]) & (y <= box[:, 3:4])
            k, c = np.nonzero(hit)
            maybe[rows[k], c] = True
        return maybe.reshape(-1)
