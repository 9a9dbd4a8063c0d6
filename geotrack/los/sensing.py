"""Whether a UAV sees the target in the closed loop: entry points of the one seen rule.

:func:`seen` decides every logged sample of the loop (its metrics), and
:func:`seen_probability` is what the strategies that score lines of sight
themselves (``visibility-volume``, ``horizon``, ``oracle``) count. Both are
the segment form of :class:`geotrack.los.seen_rule.SeenRule` (clear of the
obstacles, inside the sensor's limits, known under ``unknown="blocked"``;
through Beer–Lambert foliage seen with the foliage's transmittance), so the
loop, the planner and the maps apply the same rule.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from geotrack.los.seen_rule import SeenRule
from geotrack.sensor import Sensor

if TYPE_CHECKING:
    from geotrack.config import UnknownPolicy
    from geotrack.world import World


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
        :meth:`SeenRule.probability <geotrack.los.seen_rule.SeenRule.probability>`.
    """
    return SeenRule(world, Sensor() if sensor is None else sensor, unknown).probability(
        uav_xyz, target_xyz
    )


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
    world, uav_xyz, target_xyz, sensor, unknown :
        As :func:`seen_probability`.
    rng : numpy.random.Generator, optional
        Draws the outcomes through Beer–Lambert foliage (one uniform number
        per line of sight); needed with such foliage.

    Returns
    -------
    ndarray of bool, the broadcast shape without its last axis
        :meth:`SeenRule.seen <geotrack.los.seen_rule.SeenRule.seen>`.

    Raises
    ------
    ValueError
        Beer–Lambert foliage and no ``rng``.
    """
    return SeenRule(world, Sensor() if sensor is None else sensor, unknown).seen(
        uav_xyz, target_xyz, rng
    )
