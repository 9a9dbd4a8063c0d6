"""Beer–Lambert foliage of a World: canopy lengths, transmittance, probabilities of sight."""

from __future__ import annotations

import numpy as np
import open3d as o3d
from numpy.typing import ArrayLike, NDArray

from geotrack.io.vegetation import Foliage
from geotrack.world.canopy import Canopy, crown_chords, scene_chords
from geotrack.world.sight import SightLines, _pair_points, _row_chunks, _segment_ends


class FoliageSight(SightLines):
    """The foliage methods of :class:`geotrack.world.World` (a mixin).

    Attributes used: ``foliage`` (``"opaque"`` or K, 1/m), ``canopy``,
    ``origin``, the crown boxes and canopy scene the World built, and its
    :meth:`blocked` / :meth:`visibility`.
    """

    foliage: Foliage
    canopy: Canopy | None
    _crowns: NDArray | None
    _foliage_scene: o3d.t.geometry.RaycastingScene | None

    @property
    def beer_lambert(self) -> bool:
        """True when lines of sight are probabilities: Beer–Lambert foliage with a canopy.

        Then :meth:`visibility_probability` (not :meth:`visibility`) is what a
        sensor sees: the one seen rule (:class:`geotrack.los.seen_rule.SeenRule`)
        reads this property, and with it the planner, the maps and the loop.
        """
        return self.foliage != "opaque" and self.canopy is not None

    def canopy_length(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        """Length (m) of each segment ``a[i] -> b[i]`` ((N, 3), m) inside Beer–Lambert foliage.

        Exact: analytic chords through the crown spheroids plus the entry and
        exit points of the area and 3-D model canopies (a separate scene);
        :func:`geotrack.world.canopy.crown_chords`, :func:`~geotrack.world.canopy.scene_chords`.

        Returns
        -------
        ndarray of float64, shape (N,)
            0 everywhere with ``foliage="opaque"`` (the canopy is then an obstacle)
            or without vegetation.
        """
        a, b = _segment_ends(a, b)
        length = np.zeros(len(a))
        if self._crowns is not None and self.canopy is not None:
            length += crown_chords(self.canopy, a, b, self._crowns)
        if self._foliage_scene is not None:
            length += scene_chords(self._foliage_scene, self.origin, a, b)
        return length

    def transmittance(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        """Probability that foliage lets each segment ``a[i] -> b[i]`` ((N, 3), m) through.

        Returns
        -------
        ndarray of float64, shape (N,)
            ``exp(-K * canopy_length)``, 1 with opaque foliage (its canopy is
            in :meth:`blocked`) or without vegetation.
        """
        length = self.canopy_length(a, b)
        if self.foliage == "opaque":
            return np.ones_like(length)
        return np.exp(-float(self.foliage) * length)

    def seen_probability(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        """Probability that each segment is a clear line of sight.

        Returns
        -------
        ndarray of float64, shape (N,)
            0 where :meth:`blocked`, else :meth:`transmittance`.
        """
        return np.where(self.blocked(a, b), 0.0, self.transmittance(a, b))

    def visibility_probability(self, uav: ArrayLike, ground: ArrayLike) -> NDArray[np.float64]:
        """:meth:`seen_probability` of every pair of ``uav`` (K, 3) and ``ground`` (M, 3) (m).

        Returns
        -------
        ndarray of float64, shape (K, M)
            0 where blocked, ``exp(-K L)`` through foliage, 1 where clear;
            equals :meth:`visibility` (as 0 / 1) without Beer–Lambert foliage.
        """
        seen = self.visibility(uav, ground).astype(np.float64)
        if not self.beer_lambert:
            return seen
        uav, ground = _pair_points(uav, ground)
        m = len(ground)
        for rows in _row_chunks(len(uav), m):
            u = uav[rows]
            a = np.repeat(u, m, axis=0)
            b = np.tile(ground, (len(u), 1))
            seen[rows] *= self.transmittance(a, b).reshape(len(u), m)
        return seen
