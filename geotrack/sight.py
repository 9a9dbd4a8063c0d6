"""Whether a UAV sees the target: the one test every closed-loop figure and strategy uses.

:func:`seen` is where the sensor model lives for the closed loop: the loop's
line-of-sight log (the metrics), the ``visibility-volume`` strategy's
visibility region and the ``horizon`` / ``oracle`` rollouts all call it, so a
richer sensor (elevation limits, field of view) changes every one of them in
this one place.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from geotrack.world import World


def seen(
    world: World, uav_xyz: np.ndarray, target_xyz: np.ndarray, max_range_m: float | None = None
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

    Returns
    -------
    ndarray of bool, the broadcast shape without its last axis
        True where the segment UAV -> target is clear of every building and
        terrain triangle (:meth:`World.blocked`) and within range.
    """
    a, b = np.broadcast_arrays(np.asarray(uav_xyz, float), np.asarray(target_xyz, float))
    shape = a.shape[:-1]
    a, b = a.reshape(-1, 3), b.reshape(-1, 3)
    clear = ~world.blocked(a, b)
    if max_range_m is not None:
        d = a - b
        clear &= np.einsum("ij,ij->i", d, d) <= float(max_range_m) ** 2
    return clear.reshape(shape)
