"""Separation between the UAVs of one fleet: the rule every strategy plans by and its metric.

**The rule.** No two UAVs closer than :data:`MIN_SEPARATION_M` (3-D). Between the
groups of the several-target loop it is kept vertically, by the height layers
(:mod:`~geotrack.closedloop.layers`: :data:`MIN_SEPARATION_M` is their spacing); within
a group (and in the single-target loop, one group) by the strategies, which plan their
UAVs' trajectories :data:`PLANNED_SEPARATION_M` apart, time-aligned:

- ``pursuit`` plans its UAVs one after the other; a candidate path of UAV ``i`` is
  charged, per step within :data:`PLANNED_SEPARATION_M` of an earlier UAV's new path,
  as much as a step into an obstacle (:func:`conflicts`), in its beam search and in the
  final choice;
- ``horizon`` and ``oracle`` charge a candidate orbit alike, per step at which two UAVs
  of its rollout (the fleet flying onto and along it) come that close;
- ``oracle-path`` plans its UAVs one after the other; UAV ``i``'s lattice cells within
  :data:`PLANNED_SEPARATION_M` plus half a cell's diagonal of an earlier UAV's path at
  each lattice time cost as much as cells that are not free (:func:`near_cells`);
- ``centred``, ``paper``, ``global`` and ``visibility-volume`` fly one orbit with
  evenly spaced phases, ``2 r sin(pi / n)`` apart on the circle (200 m for two UAVs on
  a 100 m circle, 87 m for seven); only the flight between two orbits can bring them
  closer, which the metric reports (nothing checks it).

A step's distance is that of the two UAVs moving linearly between its samples
(:func:`segment_distances`, exact for the logged tracks' interpolation), so a crossing
between two samples is not missed.

**The metric** (:func:`closest_approach`, :func:`time_below`): from the logged tracks,
the smallest 3-D distance between two UAVs over a run and the time spent below
:data:`MIN_SEPARATION_M`; ``metrics.json`` (one target and several), the paired
evaluation's tables and ``simulate``'s summary report them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geotrack.closedloop.layers import LAYER_SPACING_M

#: Closest (m, 3-D) two UAVs of one fleet may come. Small fixed-wing UAVs span 2-4 m; each
#: flies within a few metres of its reference (path following, orbit guidance) and knows
#: its position to a few metres (GNSS), so 20 m leaves more than twice their combined
#: errors between two wingtips. It is the height layers' spacing
#: (:data:`~geotrack.closedloop.layers.LAYER_SPACING_M`), so the groups of the
#: several-target loop, stacked vertically, are separated by the same rule.
MIN_SEPARATION_M = LAYER_SPACING_M
#: Extra distance (m) the strategies plan with, for the flight's tracking error: the path
#: follower and the orbit guidance fly within metres of the plan, two UAVs' errors add.
TRACKING_MARGIN_M = 10.0
#: What the strategies keep between their UAVs' planned trajectories (m, 3-D).
PLANNED_SEPARATION_M = MIN_SEPARATION_M + TRACKING_MARGIN_M


@dataclass(frozen=True)
class Approach:
    """The closest two UAVs of a run came.

    Attributes
    ----------
    distance_m : float
        Smallest 3-D distance (m); ``inf`` with fewer than two UAVs.
    time_s : float
        When (s; NaN with fewer than two UAVs).
    uavs : tuple of int
        Which two (fleet numbers; empty with fewer than two UAVs).
    """

    distance_m: float
    time_s: float
    uavs: tuple[int, ...]


def segment_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest distance between two points moving linearly over each step of their tracks.

    Parameters
    ----------
    a, b : ndarray (..., L, d)
        Positions (m) at ``L >= 2`` common times (broadcast against each other).

    Returns
    -------
    ndarray (..., L - 1)
        For each step ``k``: ``min over s in [0, 1] of |r_k + s (r_{k+1} - r_k)|`` with
        ``r = a - b`` (m).

    Examples
    --------
    Two UAVs on parallel lines 10 m apart, passing each other between the samples:

    >>> a = np.array([[-20.0, 0.0], [20.0, 0.0]])
    >>> b = np.array([[20.0, 10.0], [-20.0, 10.0]])
    >>> segment_distances(a, b).round(6).tolist()
    [10.0]
    """
    return _closest_in_steps(np.asarray(a, float) - np.asarray(b, float))[1]


def _closest_in_steps(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a relative position ``r`` (..., L, d) linear over each step: where in each step
    (fraction 0..1) it is shortest, and its length then (m), both (..., L - 1)."""
    r0, dr = r[..., :-1, :], np.diff(r, axis=-2)
    dd = (dr * dr).sum(axis=-1)
    s = np.divide(-(r0 * dr).sum(axis=-1), dd, out=np.zeros_like(dd), where=dd > 0)
    s = np.clip(s, 0.0, 1.0)
    return s, np.asarray(np.linalg.norm(r0 + s[..., None] * dr, axis=-1))


def pair_distances(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pair's distance at every sample (m), and the pairs.

    Parameters
    ----------
    xyz : ndarray (m, n, d)
        The fleet's positions (m) at ``m`` samples.

    Returns
    -------
    distances : ndarray (m, P)
        For the ``P = n (n - 1) / 2`` pairs ``(i[p], j[p])``, ``i < j``.
    i, j : ndarray (P,) of int
    """
    pos = np.asarray(xyz, float)
    i, j = np.triu_indices(pos.shape[1], 1)
    return np.linalg.norm(pos[:, i] - pos[:, j], axis=-1), i, j


def closest_approach(times_s: np.ndarray, xyz: np.ndarray) -> Approach:
    """The closest two UAVs came over a logged run (the tracks linear between samples).

    Parameters
    ----------
    times_s : ndarray (m,)
        Sample times (s).
    xyz : ndarray (m, n, 3)
        Logged positions (m).

    Returns
    -------
    Approach

    Examples
    --------
    Two UAVs flying past each other 10 m apart at 20 m/s each, sampled every 0.5 s:

    >>> t = np.arange(0.0, 2.01, 0.5)
    >>> a = np.column_stack([20.0 * t - 19.0, 0 * t, 0 * t + 100.0])
    >>> b = np.column_stack([19.0 - 20.0 * t, 0 * t + 10.0, 0 * t + 100.0])
    >>> c = closest_approach(t, np.stack([a, b], axis=1))
    >>> round(c.distance_m, 6), round(c.time_s, 6), c.uavs
    (10.0, 0.95, (0, 1))
    """
    pos = np.asarray(xyz, float)
    m, n = pos.shape[:2]
    if n < 2 or m == 0:
        return Approach(float("inf"), float("nan"), ())
    i, j = np.triu_indices(n, 1)
    a, b = np.moveaxis(pos[:, i], 1, 0), np.moveaxis(pos[:, j], 1, 0)  # (P, m, 3)
    if m == 1:
        d = np.linalg.norm(a - b, axis=-1)[:, 0]
        p = int(np.argmin(d))
        return Approach(float(d[p]), float(np.asarray(times_s)[0]), (int(i[p]), int(j[p])))
    where, seg = _closest_in_steps(a - b)  # (P, m - 1)
    p, k = (int(x) for x in np.unravel_index(int(np.argmin(seg)), seg.shape))
    t = np.asarray(times_s, float)
    at = t[k] + float(where[p, k]) * (t[k + 1] - t[k])
    return Approach(float(seg[p, k]), float(at), (int(i[p]), int(j[p])))


def time_below(times_s: np.ndarray, xyz: np.ndarray, min_m: float = MIN_SEPARATION_M) -> float:
    """Time (s) during which some two UAVs were closer than ``min_m`` (3-D), the logged
    tracks linear between samples.

    Parameters
    ----------
    times_s, xyz : ndarray
        The sample times (s) and logged positions (m), as :func:`closest_approach`'s.
    min_m : float
        The separation (m).

    Returns
    -------
    float
        The length (s) of the union over the pairs of the times at which a pair is
        closer than ``min_m`` (0 with one UAV).

    Examples
    --------
    Two UAVs 10 m apart laterally, passing each other at 40 m/s relative: closer than
    20 m while their along-track gap is under ``sqrt(20**2 - 10**2)`` = 17.3 m, for
    2 x 17.3 / 40 = 0.866 s:

    >>> t = np.array([0.0, 1.0, 2.0])
    >>> a = np.column_stack([20.0 * t - 20.0, 0 * t, 0 * t])
    >>> b = np.column_stack([20.0 - 20.0 * t, 0 * t + 10.0, 0 * t])
    >>> round(time_below(t, np.stack([a, b], axis=1), 20.0), 4)
    0.866
    """
    pos = np.asarray(xyz, float)
    if pos.shape[1] < 2 or pos.shape[0] < 2:
        return 0.0
    i, j = np.triu_indices(pos.shape[1], 1)
    r = pos[:, i] - pos[:, j]  # (m, P, 3)
    r0, dr = r[:-1], np.diff(r, axis=0)
    a = (dr * dr).sum(axis=-1)
    b = (r0 * dr).sum(axis=-1)
    c = (r0 * r0).sum(axis=-1) - float(min_m) ** 2
    disc = b * b - a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    moving = a > 0
    safe = np.where(moving, a, 1.0)
    lo = np.where(moving, (-b - root) / safe, np.where(c < 0, 0.0, 1.0))
    hi = np.where(moving, (-b + root) / safe, np.where(c < 0, 1.0, 0.0))
    none = moving & (disc <= 0)
    lo, hi = np.clip(lo, 0.0, 1.0), np.clip(hi, 0.0, 1.0)
    hi = np.where(none, lo, np.maximum(hi, lo))  # (m - 1, P): the step's fraction below
    order = np.argsort(lo, axis=1)
    lo, hi = np.take_along_axis(lo, order, 1), np.take_along_axis(hi, order, 1)
    before = np.maximum.accumulate(np.concatenate([np.zeros((len(hi), 1)), hi[:, :-1]], 1), 1)
    union = np.maximum(hi - np.maximum(lo, before), 0.0).sum(axis=1)  # (m - 1,)
    return float((union * np.diff(np.asarray(times_s, float))).sum())


def conflicts(
    tracks: np.ndarray, others: np.ndarray, radius_m: float = PLANNED_SEPARATION_M
) -> np.ndarray:
    """Steps at which candidate tracks come within ``radius_m`` of other UAVs' plans.

    Parameters
    ----------
    tracks : ndarray (M, L, d)
        ``M`` candidate tracks of one UAV (m) at ``L >= 2`` times.
    others : ndarray (L, k, d)
        The other UAVs' planned positions (m) at the same times (``k`` may be 0).
    radius_m : float
        The separation kept (m).

    Returns
    -------
    ndarray (M,) of int
        For each candidate, the steps (of ``L - 1``) in which it comes within
        ``radius_m`` of any of the others (:func:`segment_distances`).

    Examples
    --------
    One UAV planned along the x axis; a candidate crossing it behind and one crossing
    at the same time:

    >>> other = np.array([[[0.0, 0.0]], [[25.0, 0.0]], [[50.0, 0.0]]])
    >>> behind = [[0.0, -50.0], [0.0, 0.0], [0.0, 50.0]]
    >>> across = [[25.0, -50.0], [25.0, 0.0], [25.0, 50.0]]
    >>> conflicts(np.array([behind, across]), other, 20.0).tolist()
    [0, 2]
    """
    c = np.asarray(tracks, float)
    o = np.asarray(others, float)
    if o.shape[1] == 0:
        return np.zeros(len(c), dtype=int)
    near = np.zeros((len(c), c.shape[1] - 1), bool)
    for j in range(o.shape[1]):
        near |= segment_distances(c, o[None, :, j]) < radius_m
    return near.sum(axis=1)


def fleet_conflicts(xyz: np.ndarray, radius_m: float = PLANNED_SEPARATION_M) -> np.ndarray:
    """Steps at which two UAVs of each candidate's fleet rollout come within ``radius_m``.

    Parameters
    ----------
    xyz : ndarray (M, L, n, d)
        ``M`` candidates' fleet tracks (m) at ``L >= 2`` times.
    radius_m : float
        The separation kept (m).

    Returns
    -------
    ndarray (M,) of int
        For each candidate, the steps (of ``L - 1``) in which some pair is within ``radius_m``.

    Examples
    --------
    >>> apart = [[[0.0, 0.0], [100.0, 0.0]], [[0.0, 10.0], [100.0, 10.0]]]
    >>> closing = [[[0.0, 0.0], [100.0, 0.0]], [[40.0, 0.0], [60.0, 0.0]]]
    >>> fleet_conflicts(np.array([apart, closing]), 30.0).tolist()
    [0, 1]
    """
    pos = np.asarray(xyz, float)
    n = pos.shape[2]
    near = np.zeros((len(pos), pos.shape[1] - 1), bool)
    for i, j in zip(*np.triu_indices(n, 1), strict=True):
        near |= segment_distances(pos[:, :, i], pos[:, :, j]) < radius_m
    return near.sum(axis=1)


def near_cells(centres_xy: np.ndarray, others_xy: np.ndarray, radius_m: float) -> np.ndarray:
    """Which cells are within ``radius_m`` of another UAV's planned position at each time.

    Parameters
    ----------
    centres_xy : ndarray (K, W, W, 2)
        Cell centres (m) of each time's window.
    others_xy : ndarray (K, k, 2)
        The other UAVs' planned positions (m) at those times.
    radius_m : float
        Distance (m).

    Returns
    -------
    ndarray (K, W, W) of bool

    Examples
    --------
    >>> centres = np.array([[[[0.0, 0.0], [10.0, 0.0], [40.0, 0.0]]]])  # K = 1, 1 x 3 cells
    >>> near_cells(centres, np.array([[[5.0, 0.0]]]), 20.0).tolist()
    [[[True, True, False]]]
    """
    out = np.zeros(centres_xy.shape[:-1], bool)
    for j in range(others_xy.shape[1]):
        gap = centres_xy - others_xy[:, None, None, j]
        out |= (gap * gap).sum(axis=-1) < radius_m * radius_m
    return out
