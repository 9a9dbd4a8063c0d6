"""Whether a UAV sees the target: the one sensor test of the closed loop.

:func:`seen` decides every logged sample of the loop (its metrics), and
:func:`seen_probability` is what the strategies that score lines of sight
themselves (``visibility-volume``, ``horizon``, ``oracle``) count, so a richer
sensor (elevation limits, field of view) changes every one of them in this
one place. A line of sight is seen when it is clear of every building and
terrain triangle and no longer than the sensor range; through Beer–Lambert
foliage (``world.beer_lambert``) it is seen with the foliage's transmittance
(:meth:`World.seen_probability`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from geotrack.world import World


def _segments(
    uav_xyz: np.ndarray, target_xyz: np.ndarray
) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """Both ends broadcast together, as (N, 3) rows, and the broadcast shape without xyz."""
    a, b = np.broadcast_arrays(np.asarray(uav_xyz, float), np.asarray(target_xyz, float))
    return a.reshape(-1, 3), b.reshape(-1, 3), a.shape[:-1]


def _in_range(a: np.ndarray, b: np.ndarray, max_range_m: float | None) -> np.ndarray:
    """Segments (N,) no longer than the sensor range (all of them without one)."""
    if max_range_m is None:
        return np.ones(len(a), dtype=bool)
    d = a - b
    return np.einsum("ij,ij->i", d, d) <= float(max_range_m) ** 2


def seen_probability(
    world: World, uav_xyz: np.ndarray, target_xyz: np.ndarray, max_range_m: float | None = None
) -> np.ndarray:
    """Probability that each UAV position sees each target position (broadcast).

    Parameters
    ----------
    world : World
        The scene.
    uav_xyz : ndarray (..., 3)
        UAV positions (m, World CRS; z AMSL).
    target_xyz : ndarray (..., 3)
        Target positions (m), broadcast against ``uav_xyz``.
    max_range_m : float or None
        Sensor range (m): a longer line of sight is not seen. ``None``: unlimited.

    Returns
    -------
    ndarray of float64, the broadcast shape without its last axis
        0 beyond range or where blocked (:meth:`World.blocked`, one Embree
        call), the foliage's transmittance with Beer–Lambert foliage, else 1.
    """
    a, b, shape = _segments(uav_xyz, target_xyz)
    if getattr(world, "beer_lambert", False):
        p = world.seen_probability(a, b)
    else:
        p = (~world.blocked(a, b)).astype(float)
    return np.where(_in_range(a, b, max_range_m), p, 0.0).reshape(shape)


def seen(
    world: World,
    uav_xyz: np.ndarray,
    target_xyz: np.ndarray,
    max_range_m: float | None = None,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Whether each UAV position sees each target position (broadcast), in one Embree call.

    Parameters
    ----------
    world : World
        The scene.
    uav_xyz : ndarray (..., 3)
        UAV positions (m, World CRS; z AMSL).
    target_xyz : ndarray (..., 3)
        Target positions (m), broadcast against ``uav_xyz``.
    max_range_m : float or None
        Sensor range (m): a longer line of sight is not seen. ``None``: unlimited.
    rng : numpy.random.Generator, optional
        Draws the outcomes through Beer–Lambert foliage (one uniform number
        per line of sight); needed with such foliage.

    Returns
    -------
    ndarray of bool, the broadcast shape without its last axis
        True where the segment UAV -> target is clear and within range (with
        foliage: drawn with its :func:`seen_probability`).

    Raises
    ------
    ValueError
        Beer–Lambert foliage and no ``rng``.
    """
    a, b, shape = _segments(uav_xyz, target_xyz)
    if getattr(world, "beer_lambert", False):
        if rng is None:
            raise ValueError("seen: Beer-Lambert foliage needs an rng for its draws")
        clear = rng.random(len(a)) < world.seen_probability(a, b)
    else:
        clear = ~world.blocked(a, b)
    return (clear & _in_range(a, b, max_range_m)).reshape(shape)
