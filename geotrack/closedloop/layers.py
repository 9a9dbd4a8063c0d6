"""Vertical separation between the groups of the several-target closed loop: one layer each.

With several groups each flies its own layer: layer ``L`` at the mission
altitude minus ``L *`` :data:`LAYER_SPACING_M`, layers ``0 .. G - 1`` for
``G`` groups (one group: the mission altitude, as before). Layers are stacked
**below** the mission altitude because the configured altitude is the highest
allowed (the planner never lifts an orbit above it, as in the paper: a
ceiling such as 120 m above the ground is the user's to set). A group's
strategy plans at its layer's altitude, so its own clearance and airspace
checks (:class:`~geotrack.closedloop.airspace.Airspace`, the planner's
feasibility) hold at the altitude flown.

Which group gets which layer (:func:`assign_layers`): the assignment that
moves the fewest layer steps summed over the UAVs (each UAV's step count
``|from - to|``: a group kept from the previous replan keeps its layer, a
regrouping moves only the UAVs that must move), ties to the larger group
higher. A layer change is flown by the loop's flight model, the climb rate
clipped to ``aircraft.climb_rate_mps``.

Within a group the group's strategy keeps its UAVs apart
(:mod:`~geotrack.closedloop.spacing`, whose minimum separation is
:data:`LAYER_SPACING_M`): UAVs on one orbit keep their phase separation; the
UAVs of a group flying paths (``pursuit``, ``oracle-path``) share one altitude
and are planned clear of each other.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from geotrack.config import PlanConfig
from geotrack.orbit import Orbit

#: Height (m) between two groups' layers. Larger than the altitude-tracking error of the
#: loop's flight model (well under 1 m on an orbit, a few metres while a path climbs), small
#: enough that three groups stay within 40 m of the mission altitude.
LAYER_SPACING_M = 20.0


def assign_layers(uav_layers: Sequence[int], groups: Sequence[Sequence[int]]) -> list[int]:
    """Each group's layer ``0 .. len(groups) - 1``, moving the UAVs the fewest layer steps.

    Parameters
    ----------
    uav_layers : sequence of int (N,)
        The layer each UAV of the fleet flies now (0: the mission altitude).
    groups : sequence of sequences of int
        Each group's UAVs (fleet numbers); every UAV in one group.

    Returns
    -------
    list of int
        One distinct layer per group: the assignment minimising the layer steps
        ``sum |uav_layers[u] - layer|`` over the UAVs, ties to the larger group higher.

    Examples
    --------
    Two groups of a kept layout keep their layers; when the group at layer 1 grows,
    only the UAV joining it moves:

    >>> assign_layers([0, 0, 1], [(0, 1), (2,)])
    [0, 1]
    >>> assign_layers([0, 0, 1], [(0,), (1, 2)])
    [0, 1]
    >>> assign_layers([1, 1, 0], [(0, 1, 2)])
    [0]
    """
    n = len(groups)
    now = np.asarray(uav_layers, dtype=int)
    levels = np.arange(n)
    cost = np.array([np.abs(now[list(g)][:, None] - levels).sum(axis=0) for g in groups], float)
    sizes = np.array([len(g) for g in groups], float)
    cost += 1e-6 * sizes[:, None] * levels  # ties: the larger group higher
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(n, dtype=int)
    out[rows] = cols
    return out.tolist()


def layer_altitude_m(altitude_m: float, layer: int) -> float:
    """The altitude (m, in the mission's reference) of ``layer``.

    >>> layer_altitude_m(120.0, 2)
    80.0
    """
    return float(altitude_m) - LAYER_SPACING_M * int(layer)


def layer_config(config: PlanConfig, layer: int) -> PlanConfig:
    """``config`` flown at ``layer``: its altitude, and any searched altitude range, lowered
    by ``layer *`` :data:`LAYER_SPACING_M` (layer 0: ``config`` itself).

    >>> layer_config(PlanConfig(altitude_m=120.0, altitude_range_m=(80.0, 120.0)), 1).altitude_m
    100.0
    """
    if layer == 0:
        return config
    span = config.altitude_range_m
    return config.replace(
        altitude_m=layer_altitude_m(config.altitude_m, layer),
        altitude_range_m=None
        if span is None
        else (layer_altitude_m(span[0], layer), layer_altitude_m(span[1], layer)),
    )


def lowered(orbit: Orbit, layer: int) -> Orbit:
    """``orbit`` flown at ``layer``: ``layer *`` :data:`LAYER_SPACING_M` lower.

    >>> lowered(Orbit.initial((0.0, 0.0), 150.0, 120.0, 2, 36), 1).altitude_m
    100.0
    """
    return replace(orbit, altitude_m=layer_altitude_m(orbit.altitude_m, layer))
