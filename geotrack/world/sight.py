"""Lines of sight in a World's scene: blocked segments, visibility of all pairs, clearance.

Every query prepares its Embree rays with :mod:`geotrack.world.rays` (the one
ray formula; NaN or infinite coordinates are an :class:`InputError`).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import open3d as o3d
from numpy.typing import ArrayLike, NDArray

from geotrack.errors import InputError
from geotrack.world.ground import GroundQueries
from geotrack.world.rays import first_non_finite, grid_rays, pair_rays

#: Length (m) cut from both ends of every segment in :meth:`World.blocked`.
SEGMENT_EPS_M = 1e-3
_EPS32 = np.float32(SEGMENT_EPS_M)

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


class SightLines(GroundQueries):
    """The line-of-sight methods of :class:`geotrack.world.World` (a mixin).

    Attributes used: ``scene`` (Embree), ``origin``, ``terrain`` and the
    World's ground and footprint queries.
    """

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
        q = (p - self.origin).astype(np.float32)
        d = self.scene.compute_distance(o3d.core.Tensor(q)).numpy().astype(np.float64)
        ground = self.ground_z(p[:, 0], p[:, 1])
        if self.terrain is None:
            d = np.minimum(d, np.abs(p[:, 2]))
        below = p[:, 2] < np.where(np.isnan(ground), -np.inf, ground)
        i, j = self._solids_containing(p[:, 0], p[:, 1])
        z = p[i, 2]
        within = (self.buildings["base_m"].to_numpy()[j] <= z) & (
            z <= self.buildings["top_m"].to_numpy()[j]
        )
        inside = below
        inside[i[within]] = True
        return np.where(inside, -d, d)
