"""Which UAVs watch which targets: the layouts of a fleet, enumerated or searched.

A *layout* of ``N`` UAVs over ``K`` targets divides the targets into
clusters (each watched by one orbit) and gives each cluster a number of UAVs,
at least one, ``N`` in all: a set partition of the targets into ``m <= N``
blocks and a composition of ``N`` into ``m`` positive parts. The UAVs are
alike here (which vehicle takes which place is chosen afterwards, by
distance: :mod:`geotrack.planner.fleet`), so there are

``sum over partitions with m <= N blocks of C(N - 1, m - 1)``

layouts. A layout's value comes from planning its groups; the costly part is
the *group plans*, one per (cluster, number of UAVs), which layouts share.

- :func:`best_exact` scores every layout (:func:`layouts`), when the group
  plans they need (:func:`group_plans`) number at most
  :data:`EXACT_GROUP_PLANS`; :func:`best_bounded` finds the same best by
  branch and bound, taking only the steps (group plans) that bounds do not
  rule out;
- :func:`local_search` beyond: from a start layout (the ``split`` one), steepest
  ascent over the moves of :func:`neighbours` (move one UAV between groups,
  merge two clusters, detach one target with one UAV) until no move improves,
  at most :data:`MAX_ROUNDS` rounds.

Clusters may be restricted (``allowed``), e.g. to targets one orbit can
encircle. Groups are listed by their smallest target, so equal layouts are
equal tuples.

>>> [lay.groups for lay in layouts(2, 2)]
[((frozenset({0, 1}), 2),), ((frozenset({0}), 1), (frozenset({1}), 1))]
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

#: Most group plans the exact enumeration may need; beyond, :func:`local_search`.
EXACT_GROUP_PLANS = 24
#: Most rounds of :func:`local_search` (each round evaluates every neighbour once).
MAX_ROUNDS = 50

Cluster = frozenset[int]
#: A layout's value: a tuple of floats, compared in order (higher is better).
Score = tuple[float, ...]


@dataclass(frozen=True)
class Layout:
    """Clusters of targets and their UAV counts: ``groups[g] = (targets, n_uavs)``."""

    groups: tuple[tuple[Cluster, int], ...]

    @classmethod
    def of(cls, groups: Sequence[tuple[Iterable[int], int]]) -> Layout:
        """A layout from (targets, count) pairs, in the canonical order (by smallest target)."""
        canon = sorted(((frozenset(c), int(n)) for c, n in groups), key=lambda g: min(g[0]))
        return cls(tuple(canon))

    @property
    def n_uavs(self) -> int:
        """Number of UAVs of the layout."""
        return sum(n for _, n in self.groups)


def set_partitions(items: Sequence[int], max_blocks: int) -> Iterator[list[list[int]]]:
    """Every partition of ``items`` into at most ``max_blocks`` non-empty blocks, once.

    Each item joins one of the blocks so far or opens a new one (blocks in
    the order of their first item).

    >>> list(set_partitions([0, 1, 2], 2))
    [[[0, 1, 2]], [[0, 1], [2]], [[0, 2], [1]], [[0], [1, 2]]]
    """
    if not items:
        yield []
        return
    first, rest = items[-1], items[:-1]
    for part in set_partitions(rest, max_blocks):
        for i in range(len(part)):
            yield [*part[:i], [*part[i], first], *part[i + 1 :]]
        if len(part) < max_blocks:
            yield [*part, [first]]


def compositions(total: int, parts: int) -> Iterator[tuple[int, ...]]:
    """Every way to write ``total`` as ``parts`` positive integers, in order.

    >>> list(compositions(4, 2))
    [(1, 3), (2, 2), (3, 1)]
    """
    for cuts in itertools.combinations(range(1, total), parts - 1):
        edges = (0, *cuts, total)
        yield tuple(b - a for a, b in itertools.pairwise(edges))


def layouts(
    n_targets: int, n_uavs: int, allowed: Callable[[Cluster], bool] | None = None
) -> Iterator[Layout]:
    """Every layout of ``n_uavs`` UAVs over ``n_targets`` targets whose clusters are allowed.

    Parameters
    ----------
    n_targets, n_uavs : int
        ``K >= 1`` targets, ``N >= 1`` UAVs.
    allowed : callable, optional
        Whether a cluster (frozenset of target indices) may share one orbit;
        single targets always may. Default: every cluster.

    Yields
    ------
    Layout
        Each once, groups in the canonical order.
    """
    for part in set_partitions(list(range(n_targets)), n_uavs):
        blocks = [frozenset(b) for b in part]
        if allowed is not None and not all(len(b) == 1 or allowed(b) for b in blocks):
            continue
        for counts in compositions(n_uavs, len(blocks)):
            yield Layout.of(list(zip(blocks, counts, strict=True)))


def group_plans(candidates: Iterator[Layout], limit: int | None = None) -> set[tuple[Cluster, int]]:
    """The (cluster, number of UAVs) group plans that the layouts need.

    Stops once more than ``limit`` are needed (the set returned then has
    ``limit + 1`` of them), so a count over a huge enumeration ends early.
    """
    needed: set[tuple[Cluster, int]] = set()
    for lay in candidates:
        needed.update(lay.groups)
        if limit is not None and len(needed) > limit:
            break
    return needed


def best_exact(candidates: Sequence[Layout], value: Callable[[Layout], Score]) -> Layout:
    """The layout of highest ``value`` (the first of the best, in the given order).

    ``value`` returns a tuple of floats, compared in order; higher is better.
    """
    if not candidates:
        raise ValueError("no layout to choose from")
    return max(candidates, key=value)  # max keeps the first of equal values


def best_bounded(
    candidates: Sequence[Layout], bounds: Callable[[Layout], Iterator[Score]]
) -> tuple[Layout, int]:
    """The best layout by branch and bound: each layout's bounds, tightened step by step.

    ``bounds(layout)`` yields upper bounds of the layout's value, each no
    larger than the one before (each step may cost work: planning one more of
    its groups), the last being its value. A layout is dropped as soon as a
    bound is not above the best value found, so its remaining steps are never
    taken; the result is :func:`best_exact`'s value with ``value`` the last
    bound.

    Returns
    -------
    layout : Layout
        The best (the first of the best, in the given order).
    completed : int
        How many layouts were followed to their value.
    """
    if not candidates:
        raise ValueError("no layout to choose from")
    best: Layout | None = None
    best_value: Score | None = None
    completed = 0
    for lay in candidates:
        last = None
        for last in bounds(lay):
            if best_value is not None and not last > best_value:
                break
        else:
            completed += 1
            if last is not None and (best_value is None or last > best_value):
                best, best_value = lay, last
    assert best is not None
    return best, completed


def neighbours(lay: Layout, allowed: Callable[[Cluster], bool] | None = None) -> list[Layout]:
    """The layouts one move away: a UAV moved, two clusters merged, a target detached.

    - move one UAV from a group of two or more to another group;
    - merge two groups into one cluster (their UAVs together), when allowed;
    - detach one target of a cluster of two or more, with one of its UAVs
      (the cluster keeps at least one), as a group of its own (when what stays
      is allowed).
    """
    ok = allowed or (lambda c: True)
    groups = list(lay.groups)
    out: set[Layout] = set()
    for i, (ci, ni) in enumerate(groups):
        for j, (cj, nj) in enumerate(groups):
            if i == j:
                continue
            if ni >= 2:
                moved = groups.copy()
                moved[i], moved[j] = (ci, ni - 1), (cj, nj + 1)
                out.add(Layout.of(moved))
            if i < j and ok(ci | cj):
                merged = [g for k, g in enumerate(groups) if k not in (i, j)]
                out.add(Layout.of([*merged, (ci | cj, ni + nj)]))
        if len(ci) >= 2 and ni >= 2:
            for t in ci:
                rest = ci - {t}
                if len(rest) == 1 or ok(rest):
                    others = [g for k, g in enumerate(groups) if k != i]
                    out.add(Layout.of([*others, (rest, ni - 1), (frozenset({t}), 1)]))
    out.discard(lay)
    return sorted(out, key=lambda x: [(sorted(c), n) for c, n in x.groups])


def local_search(
    start: Layout,
    value: Callable[[Layout], Score],
    allowed: Callable[[Cluster], bool] | None = None,
    max_rounds: int = MAX_ROUNDS,
) -> tuple[Layout, int]:
    """Steepest ascent from ``start`` over :func:`neighbours` until no move improves.

    Returns
    -------
    layout : Layout
        The best layout met (a local optimum, or the last of ``max_rounds`` rounds).
    rounds : int
        Rounds made.
    """
    best, best_value = start, value(start)
    for rounds in range(1, max_rounds + 1):
        moves = neighbours(best, allowed)
        if not moves:
            return best, rounds
        top = max(moves, key=value)
        top_value = value(top)
        if not top_value > best_value:
            return best, rounds
        best, best_value = top, top_value
    return best, max_rounds
