"""Step 2 of the paper (eq. 23): the phases of ``n`` UAVs sharing one orbit.

Exhaustive over the waypoint grid for two UAVs (every shift at once from the
``K x N`` blocked matrix), and for ``n >= 3`` exhaustive while the grid is
small (:data:`EXHAUSTIVE_LIMIT`), else coordinate descent (every UAV's best
response over all shifts in turn) from a greedy start, an evenly spaced start
and :data:`RESTARTS` random starts. Ties go to the most evenly spread UAVs.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import ArrayLike

from geotrack.cost import Eq23Cost, JointCost

EXHAUSTIVE_LIMIT = 5e6
EXHAUSTIVE_LIMIT = 5e6
RESTARTS = 8
RESTARTS = 8
TIE_TOL = 1e-9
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


def exhaustive_phases(obj: PhaseCost, n: int) -> tuple[np.ndarray, float]:
    """Best waypoint shifts of ``n`` UAVs by exhaustive search.

    Shifts ``0 = s_0 <= s_1 <= ... <= s_{n-1} < K`` (the UAVs are
    interchangeable and the orbit is cyclic, so this loses nothing). Ties
    go to the most evenly spread shifts (:func:`min_gap`).

    Parameters
    ----------
    obj : Eq23Cost or JointCost
        Cost of shift vectors (waypoint units).
    n : int
        Number of UAVs.

    Returns
    -------
    shifts : ndarray (n,) of int
        Optimal shifts (waypoints).
    cost : float
        Their cost (waypoint units).
    """
    k = obj.k
    if n == 1:
        return np.zeros(1, dtype=int), float(obj.cost(np.zeros((1, 1), dtype=int))[0])
    if n == 2:
        shifts = np.column_stack([np.zeros(k, dtype=int), np.arange(k)])
        return _pick(shifts, obj.response(shifts[0], 1), k)
    grid = np.array(list(itertools.combinations_with_replacement(range(k), n - 1)))
    shifts = np.column_stack([np.zeros(len(grid), dtype=int), grid])
    return _pick(shifts, obj.cost(shifts), k)


def descent_phases(
    obj: PhaseCost, n: int, rng: np.random.Generator, restarts: int = RESTARTS
) -> tuple[np.ndarray, float]:
    """Waypoint shifts of ``n >= 2`` UAVs by coordinate descent with restarts.

    Each sweep replaces every UAV's shift by its best response (all ``K``
    values at once, :meth:`Eq23Cost.response` / :meth:`JointCost.response`)
    until no sweep improves. Starts: greedy (UAVs added one at a time at their
    best response), evenly spaced, and ``restarts`` uniformly random; the best
    result wins, ties going to the most evenly spread (:func:`min_gap`).

    Parameters
    ----------
    obj : Eq23Cost or JointCost
        Cost of shift vectors (waypoint units).
    n : int
        Number of UAVs.
    rng : numpy.random.Generator
        Source of the random starts.
    restarts : int
        Number of random starts.

    Returns
    -------
    shifts : ndarray (n,) of int
        Best shifts found, ``shifts[0] == 0``.
    cost : float
        Their cost (waypoint units).
    """
    k = obj.k
    greedy = np.zeros(1, dtype=int)
    for m in range(1, n):
        trial = np.append(greedy, 0)
        greedy = np.append(greedy, int(np.argmin(obj.response(trial, m))))
    starts = [greedy, (np.arange(n) * k) // n]
    starts += list(rng.integers(0, k, size=(restarts, n)))
    results, costs = [], []
    for s in starts:
        s = np.array(s, dtype=int)
        c = float(obj.cost(s[None])[0])
        improved = True
        while improved:
            improved = False
            for i in range(n):
                r = obj.response(s, i)
                j = int(np.argmin(r))
                if r[j] < c - 1e-12:
                    s[i], c, improved = j, float(r[j]), True
        results.append(np.sort((s - s.min()) % k))
        costs.append(c)
    return _pick(np.array(results), np.array(costs), k)


def best_phases(
    obj: PhaseCost, n: int, rng: np.random.Generator, restarts: int = RESTARTS
) -> tuple[np.ndarray, float, str]:
    """Step 2: exhaustive search when affordable, else :func:`descent_phases`.

    Parameters
    ----------
    obj : Eq23Cost or JointCost
        Cost of shift vectors (waypoint units).
    n : int
        Number of UAVs.
    rng : numpy.random.Generator
        Source of the descent's random starts.
    restarts : int
        Random starts of the descent.

    Returns
    -------
    shifts : ndarray (n,) of int
        Shifts (waypoints), ``shifts[0] == 0``.
    cost : float
        Cost (waypoint units).
    search : {"exhaustive", "descent"}
        Which search produced them.
    """
    k = obj.k
    columns = obj.b.shape[1] if isinstance(obj, JointCost) else 1
    work = math.comb(k + n - 2, n - 1) * n * k * columns
    if n <= 2 or work <= EXHAUSTIVE_LIMIT:
        return (*exhaustive_phases(obj, n), "exhaustive")
    return (*descent_phases(obj, n, rng, restarts), "descent")
