"""Step 2 of the paper (eq. 23): the phases of ``n`` UAVs sharing one orbit.

Exhaustive over the waypoint grid for two UAVs (every shift at once from the
``K x N`` blocked matrix), and for ``n >= 3`` exhaustive while the grid is
small (:data:`EXHAUSTIVE_LIMIT`), else coordinate descent (every UAV's best
response over all shifts in turn) from a greedy start, an evenly spaced start
and :data:`RESTARTS` random starts. Ties go to the most evenly spread UAVs.

Both searches hold a minimum separation ``gap`` (waypoints, >= 1) between any
two UAVs as a hard constraint: every candidate they score has all circular
gaps >= ``gap`` (:func:`min_gap`), so two UAVs never share a phase.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import ArrayLike

from geotrack.los.costs import Eq23Cost, JointCost
from geotrack.orbit import even_shifts

EXHAUSTIVE_LIMIT = 5e6
RESTARTS = 8
TIE_TOL = 1e-9

PhaseCost = Eq23Cost | JointCost


def min_gap(shifts: ArrayLike, k: int) -> np.ndarray:
    """Smallest circular gap (waypoints) between the UAVs of each row of ``shifts``.

    Parameters
    ----------
    shifts : array_like of int, shape (M, n)
        Waypoint shifts of ``n`` UAVs on an orbit of ``k`` waypoints.
    k : int
        Number of waypoints.

    Returns
    -------
    ndarray of int, shape (M,)
        ``min_i`` of the gap from each UAV to the next one along the orbit;
        0 when two UAVs share a waypoint, ``k // n`` at most (evenly spaced).
    """
    s = np.sort(np.asarray(shifts) % k, axis=1)
    return np.diff(np.column_stack([s, s[:, :1] + k]), axis=1).min(axis=1)


def _pick(shifts: np.ndarray, costs: np.ndarray, k: int) -> tuple[np.ndarray, float]:
    """The cheapest row of ``shifts`` (M, n); among equal costs (within
    :data:`TIE_TOL`), the most evenly spread one (largest :func:`min_gap`), so
    that UAVs never share a position when the cost cannot tell them apart."""
    tied = np.flatnonzero(costs <= costs.min() + TIE_TOL)
    i = tied[int(np.argmax(min_gap(shifts[tied], k)))]
    return shifts[i], float(costs[i])


def _check_gap(n: int, k: int, gap: int) -> None:
    """ValueError unless ``n`` UAVs ``gap`` waypoints apart fit on ``k`` waypoints."""
    if gap < 1 or n * gap > k:
        raise ValueError(f"{n} UAVs at least {gap} waypoints apart do not fit on {k} waypoints")


def separated_count(n: int, k: int, gap: int) -> int:
    """How many shift vectors ``0 = s_0 < s_1 < ... < s_{n-1} < K`` keep every circular
    gap >= ``gap``: ``comb(K - n gap + n - 1, n - 1)`` (the gaps minus ``gap`` are a
    composition of ``K - n gap`` into ``n`` parts)."""
    return math.comb(k - n * gap + n - 1, n - 1)


def exhaustive_phases(obj: PhaseCost, n: int, gap: int = 1) -> tuple[np.ndarray, float]:
    """Best waypoint shifts of ``n`` UAVs at least ``gap`` waypoints apart, by exhaustive search.

    Shifts ``0 = s_0 < s_1 < ... < s_{n-1} < K`` with every circular gap
    ``>= gap`` (the UAVs are interchangeable and the orbit is cyclic, so this
    loses nothing): ``s_i = u_i + i gap`` for every ``0 <= u_1 <= ... <=
    u_{n-1} <= K - n gap``. Ties go to the most evenly spread shifts
    (:func:`min_gap`).

    Parameters
    ----------
    obj : Eq23Cost or JointCost
        Cost of shift vectors (waypoint units).
    n : int
        Number of UAVs.
    gap : int
        Minimum separation (waypoints, >= 1, ``n gap <= K``).

    Returns
    -------
    shifts : ndarray (n,) of int
        Optimal shifts (waypoints).
    cost : float
        Their cost (waypoint units).
    """
    k = obj.k
    _check_gap(n, k, gap)
    if n == 1:
        return np.zeros(1, dtype=int), float(obj.cost(np.zeros((1, 1), dtype=int))[0])
    if n == 2:
        second = np.arange(gap, k - gap + 1)
        shifts = np.column_stack([np.zeros(len(second), dtype=int), second])
        return _pick(shifts, obj.response(np.zeros(2, dtype=int), 1)[second], k)
    free = k - n * gap
    grid = np.array(list(itertools.combinations_with_replacement(range(free + 1), n - 1)))
    shifts = np.column_stack([np.zeros(len(grid), dtype=int), grid + gap * np.arange(1, n)])
    return _pick(shifts, obj.cost(shifts), k)


def _allowed(shifts: np.ndarray, i: int, k: int, gap: int) -> np.ndarray:
    """Waypoints (K,) at least ``gap`` (circularly) from every UAV of ``shifts`` but ``i``."""
    others = np.delete(np.asarray(shifts), i)
    d = np.abs(np.arange(k)[:, None] - others[None, :]) % k
    return np.minimum(d, k - d).min(axis=1, initial=k) >= gap


def descent_phases(
    obj: PhaseCost, n: int, rng: np.random.Generator, restarts: int = RESTARTS, gap: int = 1
) -> tuple[np.ndarray, float]:
    """Waypoint shifts of ``n >= 2`` UAVs at least ``gap`` waypoints apart, by coordinate
    descent with restarts.

    Each sweep replaces every UAV's shift by its best response among the
    waypoints at least ``gap`` from the other UAVs (all ``K`` values at once,
    :meth:`Eq23Cost.response` / :meth:`JointCost.response`) until no sweep
    improves; every start holds the separation, so every iterate does. Starts:
    greedy (UAVs added one at a time at their best allowed response; dropped
    when a UAV finds no room), evenly spaced, and ``restarts`` uniformly random
    separated ones; the best result wins, ties going to the most evenly spread
    (:func:`min_gap`).

    Parameters
    ----------
    obj, n, gap
        As :func:`exhaustive_phases`.
    rng : numpy.random.Generator
        Source of the random starts.
    restarts : int
        Number of random starts.

    Returns
    -------
    shifts, cost
        The best shifts found (``shifts[0] == 0``) and their cost, as
        :func:`exhaustive_phases` returns them.
    """
    k = obj.k
    _check_gap(n, k, gap)
    starts = [even_shifts(n, k)]  # evenly spaced: gaps >= k // n >= gap
    greedy = [0]
    for m in range(1, n):
        trial = np.array([*greedy, 0])
        r = np.where(_allowed(trial, m, k, gap), obj.response(trial, m), np.inf)
        if not np.isfinite(r).any():
            break  # no room left for UAV m: no greedy start
        greedy.append(int(np.argmin(r)))
    if len(greedy) == n:
        starts.insert(0, np.array(greedy))
    u = np.sort(rng.integers(0, k - n * gap + 1, size=(restarts, n - 1)), axis=1)
    starts += list(np.column_stack([np.zeros(restarts, dtype=int), u + gap * np.arange(1, n)]))
    results, costs = [], []
    for s in starts:
        s = np.array(s, dtype=int)
        c = float(obj.cost(s[None])[0])
        improved = True
        while improved:
            improved = False
            for i in range(n):
                r = np.where(_allowed(s, i, k, gap), obj.response(s, i), np.inf)
                j = int(np.argmin(r))
                if r[j] < c - 1e-12:
                    s[i], c, improved = j, float(r[j]), True
        results.append(np.sort((s - s.min()) % k))
        costs.append(c)
    return _pick(np.array(results), np.array(costs), k)


def best_phases(
    obj: PhaseCost, n: int, rng: np.random.Generator, restarts: int = RESTARTS, gap: int = 1
) -> tuple[np.ndarray, float, str]:
    """Step 2: exhaustive search when affordable, else :func:`descent_phases`; both keep
    the UAVs at least ``gap`` waypoints apart.

    Parameters
    ----------
    obj, n, gap
        As :func:`exhaustive_phases`.
    rng, restarts
        As :func:`descent_phases` (used only by the descent).

    Returns
    -------
    shifts, cost
        As :func:`exhaustive_phases` (``shifts[0] == 0``).
    search : {"exhaustive", "descent"}
        Which search produced them.
    """
    k = obj.k
    columns = obj.b.shape[1] if isinstance(obj, JointCost) else 1
    work = separated_count(n, k, gap) * n * k * columns
    if n <= 2 or work <= EXHAUSTIVE_LIMIT:
        return (*exhaustive_phases(obj, n, gap), "exhaustive")
    return (*descent_phases(obj, n, rng, restarts, gap), "descent")
