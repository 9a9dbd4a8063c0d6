"""Which UAVs watch which targets in the closed loop: clusters, UAV counts, hysteresis.

The assignment layer under every single-target strategy flown after several
targets (:mod:`geotrack.closedloop.group_strategies`). At each replan
:func:`next_layout` turns the targets' last observed positions into a
:class:`~geotrack.planner.layouts.Layout` (clusters of targets that share one
orbit, and the UAVs of each), changing the previous one only where a rule
says so (:class:`LayoutRule`, lengths in units of the orbit radius ``r``):

- **merge**: two clusters become one when the smallest circle enclosing their
  targets has a radius of at most ``merge * r`` (closest pair first); a
  target is both where it was last seen and where its observed velocity takes
  it by the end of the next segment (the caller's points), so targets
  driving apart split before the orbit loses them;
- **split**: a cluster whose enclosing circle has grown beyond ``split * r``
  (``split > merge``: the band between them is the hysteresis) falls apart
  into single targets, which merge again where the merge rule allows;
- **more targets than UAVs**: while there are more clusters than UAVs, the
  two whose union has the smallest enclosing circle are merged;
- **UAV counts**: one UAV per cluster, the others dealt one at a time to the
  cluster that needs one most: a cluster with a *lost* target (unseen for
  ``lost_s`` seconds) first, then the most targets per UAV, then the
  cluster of the smallest target number. With the clusters unchanged, the
  counts change only when the dealt counts differ and ``hold_s`` seconds
  have passed since they last changed (a group does not flap between sizes).

:func:`match_groups` then gives the UAVs their groups: a group whose cluster
and count are unchanged keeps its UAVs; the others' UAVs take the places
(the entry points of each new group's centred orbit) nearest them
(:func:`~geotrack.planner.fleet.match_uavs`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from geotrack.errors import InputError
from geotrack.orbit import Orbit
from geotrack.planner.fleet import match_uavs
from geotrack.planner.layouts import Cluster, Layout
from geotrack.planner.targets import enclosing_circle


@dataclass(frozen=True)
class LayoutRule:
    """The assignment layer's thresholds.

    Parameters
    ----------
    merge : float
        Clusters merge when their targets' enclosing circle has a radius of at most
        ``merge`` orbit radii.
    split : float
        A cluster splits when that radius exceeds ``split`` orbit radii (``> merge``).
    lost_s : float
        A target unseen for this long (s) is lost: its cluster is dealt spare UAVs first.
    hold_s : float
        Least time (s) between two changes of the UAV counts of unchanged clusters.
    """

    merge: float = 0.5
    split: float = 0.8
    lost_s: float = 10.0
    hold_s: float = 20.0

    def __post_init__(self) -> None:
        if not 0 < self.merge < self.split:
            raise InputError(
                f"layout rule: need 0 < merge ({self.merge:g}) < split ({self.split:g})"
            )
        if self.lost_s < 0 or self.hold_s < 0:
            raise InputError("layout rule: lost_s and hold_s must be >= 0 s")


def _radius(xy: np.ndarray, members: Cluster) -> float:
    """Radius (m) of the circle enclosing every point of the members (``xy`` (K, P, 2))."""
    return enclosing_circle(xy[sorted(members)].reshape(-1, 2))[1]


def clusters(
    xy: np.ndarray, previous: Sequence[Cluster], n_uavs: int, radius_m: float, rule: LayoutRule
) -> list[Cluster]:
    """The clusters after the split, merge and more-targets-than-UAVs rules (module docstring).

    Parameters
    ----------
    xy : ndarray (K, 2) or (K, P, 2)
        Each target's last observed position (m), or ``P`` points per target (its
        position now and where it is predicted to be: a cluster encloses them all).
    previous : sequence of frozenset
        The previous clusters (empty at the start: every target alone).
    n_uavs : int
        UAVs of the fleet.
    radius_m : float
        The orbit radius ``r`` (m).
    rule : LayoutRule
        The thresholds.

    Returns
    -------
    list of frozenset
        The clusters, ordered by their smallest target.

    Examples
    --------
    Two targets 50 m apart share an orbit of radius 150 m; 400 m apart they do not;
    a shared cluster 200 m apart (enclosing radius 100 m, inside the band) stays shared:

    >>> rule = LayoutRule()
    >>> near = np.array([[0.0, 0.0], [50.0, 0.0]])
    >>> far = np.array([[0.0, 0.0], [400.0, 0.0]])
    >>> mid = np.array([[0.0, 0.0], [200.0, 0.0]])
    >>> [sorted(c) for c in clusters(near, [], 3, 150.0, rule)]
    [[0, 1]]
    >>> [sorted(c) for c in clusters(far, [frozenset({0, 1})], 3, 150.0, rule)]
    [[0], [1]]
    >>> [sorted(c) for c in clusters(mid, [frozenset({0, 1})], 3, 150.0, rule)]
    [[0, 1]]
    >>> [sorted(c) for c in clusters(mid, [], 3, 150.0, rule)]
    [[0], [1]]
    """
    xy = np.asarray(xy, float).reshape(len(xy), -1, 2)
    k = len(xy)
    seen: set[int] = set()
    out: list[Cluster] = []
    for c in previous:
        if len(c) > 1 and _radius(xy, c) > rule.split * radius_m:
            out.extend(frozenset({t}) for t in sorted(c))
        else:
            out.append(frozenset(c))
        seen |= c
    out.extend(frozenset({t}) for t in range(k) if t not in seen)
    while len(out) > 1:
        pairs = [
            (_radius(xy, a | b), i, j)
            for i, a in enumerate(out)
            for j, b in enumerate(out)
            if i < j
        ]
        best, i, j = min(pairs)
        if best > rule.merge * radius_m and len(out) <= n_uavs:
            break
        out = [c for m, c in enumerate(out) if m not in (i, j)] + [out[i] | out[j]]
    return sorted(out, key=min)


def dealt_counts(
    cluster_list: Sequence[Cluster], lost: Sequence[bool], n_uavs: int
) -> tuple[int, ...]:
    """UAVs per cluster: one each, the rest dealt to the neediest (module docstring).

    >>> dealt_counts([frozenset({0}), frozenset({1})], [False, False], 3)
    (2, 1)
    >>> dealt_counts([frozenset({0}), frozenset({1})], [False, True], 3)
    (1, 2)
    >>> dealt_counts([frozenset({0}), frozenset({1, 2})], [False, False, False], 3)
    (1, 2)
    """
    if len(cluster_list) > n_uavs:
        raise InputError(f"{len(cluster_list)} clusters for {n_uavs} UAVs")
    counts = [1] * len(cluster_list)
    for _ in range(n_uavs - len(cluster_list)):
        need = [
            (any(lost[t] for t in c), len(c) / n, -min(c))
            for c, n in zip(cluster_list, counts, strict=True)
        ]
        counts[max(range(len(need)), key=need.__getitem__)] += 1
    return tuple(counts)


@dataclass(frozen=True)
class LayoutState:
    """The layout flown and when its UAV counts last changed (s)."""

    layout: Layout
    changed_s: float


def next_layout(
    xy: np.ndarray,
    ages_s: Sequence[float],
    previous: LayoutState | None,
    n_uavs: int,
    radius_m: float,
    rule: LayoutRule,
    t_s: float,
) -> LayoutState:
    """The layout at ``t_s``: the clusters (:func:`clusters`) and their UAV counts.

    Parameters
    ----------
    xy : ndarray (K, 2) or (K, P, 2)
        Each target's points (m): as :func:`clusters`.
    ages_s : sequence of float (K,)
        Time since each target was last seen (s).
    previous : LayoutState or None
        The layout flown so far (None at the start).
    n_uavs : int
        UAVs of the fleet.
    radius_m : float
        Orbit radius (m).
    rule : LayoutRule
        Thresholds.
    t_s : float
        Now (s).

    Returns
    -------
    LayoutState
        Unchanged counts while the clusters are unchanged and either the dealt
        counts are the same or ``hold_s`` has not passed since the last change.

    Examples
    --------
    Target 1 lost: its cluster claims the spare UAV, but only ``hold_s`` after the last
    change:

    >>> xy = np.array([[0.0, 0.0], [1000.0, 0.0]])
    >>> s0 = next_layout(xy, [0.0, 0.0], None, 3, 150.0, LayoutRule(hold_s=20.0), 0.0)
    >>> [n for _, n in s0.layout.groups]
    [2, 1]
    >>> s1 = next_layout(xy, [0.0, 15.0], s0, 3, 150.0, LayoutRule(hold_s=20.0), 15.0)
    >>> [n for _, n in s1.layout.groups], s1.changed_s
    ([2, 1], 0.0)
    >>> s2 = next_layout(xy, [0.0, 25.0], s1, 3, 150.0, LayoutRule(hold_s=20.0), 25.0)
    >>> [n for _, n in s2.layout.groups], s2.changed_s
    ([1, 2], 25.0)
    """
    before = [c for c, _ in previous.layout.groups] if previous is not None else []
    found = clusters(xy, before, n_uavs, radius_m, rule)
    lost = [a >= rule.lost_s for a in ages_s]
    counts = dealt_counts(found, lost, n_uavs)
    layout = Layout.of(list(zip(found, counts, strict=True)))
    if previous is None:
        return LayoutState(layout, float(t_s))
    if layout == previous.layout:
        return previous
    if found == before and t_s - previous.changed_s < rule.hold_s:
        return previous
    return LayoutState(layout, float(t_s))


def match_groups(
    layout: Layout,
    previous: dict[tuple[Cluster, int], tuple[int, ...]],
    orbits: Sequence[Orbit],
    uav_xy: np.ndarray,
) -> list[tuple[int, ...]]:
    """Each group's UAVs (fleet numbers, in its orbit's place order).

    Parameters
    ----------
    layout : Layout
        The groups to man.
    previous : dict
        The groups flown so far: ``(cluster, count) -> UAVs``; a group found
        there keeps its UAVs.
    orbits : sequence of Orbit
        One per group of ``layout``: where its UAVs are to go (its entry points are
        the places the free UAVs are matched to).
    uav_xy : ndarray (N, 2)
        The UAVs' positions (m).

    Returns
    -------
    list of tuple of int
        One per group of ``layout``.

    Examples
    --------
    >>> from geotrack.planner.layouts import Layout
    >>> a = Orbit.initial((0.0, 0.0), 100.0, 50.0, 1, 36)
    >>> b = Orbit.initial((1000.0, 0.0), 100.0, 50.0, 2, 36)
    >>> lay = Layout.of([({0}, 1), ({1}, 2)])
    >>> xy = np.array([[1000.0, 0.0], [0.0, 0.0], [990.0, 0.0]])
    >>> match_groups(lay, {}, [a, b], xy)
    [(1,), (0, 2)]
    >>> match_groups(lay, {(frozenset({1}), 2): (1, 2)}, [a, b], xy)
    [(0,), (1, 2)]
    """
    out: list[tuple[int, ...] | None] = [previous.get(g) for g in layout.groups]
    taken = {u for uavs in out if uavs is not None for u in uavs}
    free = np.array([u for u in range(len(uav_xy)) if u not in taken], dtype=int)
    todo = [g for g, uavs in enumerate(out) if uavs is None]
    if todo:
        numbers = match_uavs([orbits[g] for g in todo], uav_xy[free])
        for g, local in zip(todo, numbers, strict=True):
            out[g] = tuple(int(free[u]) for u in local)
    return [uavs for uavs in out if uavs is not None]
