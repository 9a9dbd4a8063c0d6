"""Where a World's map is known: its coverage and the lines of sight that leave it.

The companions of :meth:`~geotrack.world.World.blocked` and
:meth:`~geotrack.world.World.visibility` for the third state of a line of
sight, *unknown* (:mod:`geotrack.world.coverage`).
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from geotrack.io.terrain import broadcast_xy
from geotrack.world.coverage import Coverage
from geotrack.world.rays import first_non_finite
from geotrack.world.sight import SightLines, _non_finite, _pair_points, _points, _segment_ends


class CoverageQueries(SightLines):
    """The coverage methods of :class:`geotrack.world.World` (a mixin).

    Attributes used: ``_coverage`` (a :class:`~geotrack.world.coverage.Coverage`,
    set by the World's constructor).
    """

    _coverage: Coverage

    @property
    def coverage(self) -> shapely.Geometry:
        """Where the map is known: a (Multi)Polygon (m, World CRS), maybe empty.

        The intersection of :attr:`extents` (each obstacle source's known
        area), or the polygon given as ``coverage``. A line of sight whose
        ground track leaves it is *unknown* (:meth:`unknown`): there may be
        obstacles the World does not have. See :mod:`geotrack.world.coverage`.
        """
        return self._coverage.area

    @property
    def coverage_area_m2(self) -> float:
        """Area of :attr:`coverage` (m²)."""
        return self._coverage.area_m2

    def covered(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.bool_]:
        """Whether points ``(x, y)`` (m, World CRS; broadcast) are in :attr:`coverage`.

        Points on its boundary are inside.
        """
        x, y = broadcast_xy(x, y)
        return self._coverage.contains(x, y)

    def unknown(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.bool_]:
        """Whether the ground track of each segment ``a[i] -> b[i]`` leaves :attr:`coverage`.

        The companion of :meth:`blocked`: a segment is *unknown* when an end
        point is outside the coverage or it crosses the coverage's boundary.

        Parameters
        ----------
        a, b : array_like of float, shape (N, 3)
            As :meth:`blocked`.

        Returns
        -------
        ndarray of bool, shape (N,)

        Raises
        ------
        InputError
            Shapes that differ, or a NaN or infinite coordinate.
        """
        a, b = _segment_ends(a, b)
        if first_non_finite(a) >= 0 or first_non_finite(b) >= 0:
            raise _non_finite({"a": a, "b": b})
        return self._coverage.unknown(a, b)

    def unknown_pairs(self, uav: ArrayLike, ground: ArrayLike) -> NDArray[np.bool_]:
        """:meth:`unknown` for every pair of ``uav`` (K, 3) and ``ground`` (M, 3) (m, World
        CRS): the companion of :meth:`visibility`.

        Returns
        -------
        ndarray of bool, shape (K, M)
            True where the segment's ground track leaves :attr:`coverage`.

        Raises
        ------
        InputError
            A NaN or infinite coordinate.
        """
        uav, ground = _pair_points(uav, ground)
        if first_non_finite(uav) >= 0 or first_non_finite(ground) >= 0:
            raise _non_finite({"uav": uav, "ground": ground})
        return self._coverage.unknown_pairs(uav, ground)

    def unknown_from(self, uav: ArrayLike, ground: ArrayLike) -> NDArray[np.bool_] | None:
        """:meth:`unknown_pairs` for one UAV position and ground points in :attr:`coverage`.

        The per-position half of a map's coverage test: which ground points
        are :meth:`covered` does not depend on the UAV, so a map tests them
        once and asks this for each position.

        Parameters
        ----------
        uav : array_like of float, shape (3,)
            UAV position (m, World CRS), finite.
        ground : array_like of float, shape (M, 3)
            Ground points (m), finite, each in :attr:`coverage`.

        Returns
        -------
        ndarray of bool (M,) or None
            True where the segment's ground track leaves :attr:`coverage`;
            None when no segment does.
        """
        uav = np.asarray(uav, dtype=np.float64).reshape(3)
        ground = _points(ground, "ground")
        return self._coverage.unknown_from(uav, ground)
