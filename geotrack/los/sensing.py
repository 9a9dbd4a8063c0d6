"""Whether a UAV sees the target: the one sensor test of the closed loop.

:func:`seen` decides every logged sample of the loop (its metrics), and
:func:`seen_probability` is what the strategies that score lines of sight
themselves (``visibility-volume``, ``horizon``, ``oracle``) count, so the
sensor changes every one of them in this one place. A line of sight is seen
when it is clear of every building and terrain triangle, inside the sensor's
range and elevation limits (:meth:`geotrack.sensor.Sensor.in_view`, the test
of every figure of geotrack) and, under ``unknown="blocked"``, inside the
map's coverage (:meth:`World.unknown`); through Beer–Lambert foliage
(``world.beer_lambert``) it is seen with the foliage's transmittance
(:meth:`World.seen_probability`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from geotrack.sensor import Sensor

if TYPE_CHECKING:
    from geotrack.config import UnknownPolicy
    from geotrack.world import World


def _segments(
    uav_xyz: np.ndarray, target_xyz: np.ndarray
) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """Both ends broadcast together, as (N, 3) rows, and the broadcast shape without xyz."""
    a, b = np.broadcast_arrays(np.asarray(uav_xyz, float), np.asarray(target_xyz, float))
    return a.reshape(-1, 3), b.reshape(-1, 3), a.shape[:-1]


def _in_view(
    world: World, a: np.ndarray, b: np.ndarray, sensor: Sensor | None, unknown: UnknownPolicy
) -> np.ndarray:
    """Segments (N,) inside the sensor's limits and, under ``"blocked"``, the coverage."""
    ok = (Sensor() if sensor is None else sensor).in_view(a, b)
    return ok & ~world.unknown(a, b) if unknown == "blocked" else ok


def seen_probability(
    world: World,
    uav_xyz: np.ndarray,
    target_xyz: np.ndarray,
    sensor: Sensor | None = None,
    unknown: UnknownPolicy = "blocked",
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
    sensor : Sensor, optional
        Range and elevation limits (default :class:`Sensor()`, no range limit).
    unknown : {"blocked", "open"}
        A line of sight leaving the World's coverage: not seen, or as ray cast.

    Returns
    -------
    ndarray of float64, the broadcast shape without its last axis
        0 outside the sensor's limits, unknown (under ``"blocked"``) or
        blocked (:meth:`World.blocked`, one Embree call), the foliage's
        transmittance with Beer–Lambert foliage, else 1.
    """
    a, b, shape = _segments(uav_xyz, target_xyz)
    if getattr(world, "beer_lambert", False):
        p = world.seen_probability(a, b)
    else:
        p = (~world.blocked(a, b)).astype(float)
    return np.where(_in_view(world, a, b, sensor, unknown), p, 0.0).reshape(shape)


def seen(
    world: World,
    uav_xyz: np.ndarray,
    target_xyz: np.ndarray,
    sensor: Sensor | None = None,
    rng: np.random.Generator | None = None,
    unknown: UnknownPolicy = "blocked",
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
    sensor : Sensor, optional
        Range and elevation limits (default :class:`Sensor()`, no range limit).
    rng : numpy.random.Generator, optional
        Draws the outcomes through Beer–Lambert foliage (one uniform number
        per line of sight); needed with such foliage.
    unknown : {"blocked", "open"}
        A line of sight leaving the World's coverage: not seen, or as ray cast.

    Returns
    -------
    ndarray of bool, the broadcast shape without its last axis
        True where the segment UAV -> target is clear, inside the sensor's
        limits and (under ``"blocked"``) known (with foliage: drawn with its
        :func:`seen_probability`).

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
    return (clear & _in_view(world, a, b, sensor, unknown)).reshape(shape)
