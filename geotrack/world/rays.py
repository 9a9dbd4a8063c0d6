"""Embree rays of line-of-sight segments, prepared in one compiled pass (numba).

The one ray formula of :meth:`geotrack.world.World.blocked` and
:meth:`geotrack.world.World.visibility`: start ``a - origin`` and direction
``b - a``, each computed in float64 and rounded once to float32; then, in
float32, the segment is shortened by ``SEGMENT_EPS_M`` at both ends
(``s = eps / |d|``, at most 1/2: start ``+ d s``, direction ``d - 2 d s``), so
that ``t`` in ``[0, 1]`` covers the open segment. Every float32 operation is
the one numpy would make on float32 arrays, in the same order, so the rays are
the same bits as a numpy implementation's; one pass per ray instead of a
dozen numpy passes over temporaries, and the check for non-finite input is
part of it.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray


@njit(cache=True, nogil=True, error_model="numpy")
def _ray(ax, ay, az, bx, by, bz, ox, oy, oz, eps, out):
    """Write the ray of segment ``a -> b`` into ``out[:6]``; False if a coordinate is not finite."""
    if not (
        np.isfinite(ax)
        and np.isfinite(ay)
        and np.isfinite(az)
        and np.isfinite(bx)
        and np.isfinite(by)
        and np.isfinite(bz)
    ):
        return False
    dx = np.float32(bx - ax)
    dy = np.float32(by - ay)
    dz = np.float32(bz - az)
    norm2 = dx * dx
    norm2 += dy * dy
    norm2 += dz * dz
    s = eps / np.sqrt(norm2)
    if not s < np.float32(0.5):  # also for a zero length (s = inf): no direction
        s = np.float32(0.5)
    two = np.float32(2.0)
    step = dx * s
    out[0] = np.float32(ax - ox) + step
    out[3] = dx - step * two
    step = dy * s
    out[1] = np.float32(ay - oy) + step
    out[4] = dy - step * two
    step = dz * s
    out[2] = np.float32(az - oz) + step
    out[5] = dz - step * two
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def pair_rays(a, b, origin, eps, out):
    """Rays of the segments ``a[i] -> b[i]``.

    Parameters
    ----------
    a, b : ndarray (N, 3) float64
        End points (m, World CRS).
    origin : ndarray (3,) float64
        The World's local origin (m).
    eps : numpy.float32
        Length cut from both ends (m).
    out : ndarray (N, 6) float32
        Receives ``[start - origin, direction]`` of each segment.

    Returns
    -------
    int
        Index of the first segment with a non-finite coordinate, or -1.
    """
    ox, oy, oz = origin[0], origin[1], origin[2]
    for i in range(a.shape[0]):
        if not _ray(a[i, 0], a[i, 1], a[i, 2], b[i, 0], b[i, 1], b[i, 2], ox, oy, oz, eps, out[i]):
            return i
    return -1


@njit(cache=True, nogil=True, error_model="numpy")
def grid_rays(a, b, origin, eps, out):
    """Rays of the segments ``a[k] -> b[m]`` for every pair.

    Parameters
    ----------
    a : ndarray (K, 3) float64
        Start points (m, World CRS).
    b : ndarray (M, 3) float64
        End points (m, World CRS).
    origin : ndarray (3,) float64
        The World's local origin (m).
    eps : numpy.float32
        Length cut from both ends (m).
    out : ndarray (K, M, 6) float32
        Receives the rays.

    Returns
    -------
    int
        Flat index ``k * M + m`` of the first pair with a non-finite
        coordinate, or -1.
    """
    ox, oy, oz = origin[0], origin[1], origin[2]
    m = b.shape[0]
    for k in range(a.shape[0]):
        ax, ay, az = a[k, 0], a[k, 1], a[k, 2]
        for j in range(m):
            if not _ray(ax, ay, az, b[j, 0], b[j, 1], b[j, 2], ox, oy, oz, eps, out[k, j]):
                return k * m + j
    return -1


def first_non_finite(p: NDArray[np.float64]) -> int:
    """Index of the first row of ``p`` (N, 3) with a NaN or infinite coordinate, or -1."""
    bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
    return int(bad[0]) if bad.size else -1
