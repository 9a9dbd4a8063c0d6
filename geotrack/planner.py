"""Orbit planning: the paper's method (eq. 20, 23) and a global optimiser.

:func:`plan` draws one sample set per plan (common random numbers: every
candidate orbit is scored on the same target samples, seeded by
``config.seed``), then

- ``method="paper"`` (Kim & Kim): step 1 (eq. 20) — from the orbit centred on
  the target, ``e_worst`` points from the centre to its worst waypoint; the
  centre moves by constant steps ``Δr`` along ``+e_worst`` while the eq. 11
  cost of UAV 0 improves, along ``-e_worst`` instead when the first step
  worsens it, and stops when a step does not improve. Step 2 (eq. 23) then
  chooses the phases of the ``n`` UAVs on that orbit minimising
  ``sum_k min_i f[k + s_i]``.
- ``method="global"``: coarse grid of centres (and radii, when
  ``config.radius_range_m`` is set) over the disc of radius
  ``config.search_radius_m`` (default ``radius_m``) around the target, scored
  on the first :data:`COARSE_SAMPLES` samples with the phases optimised
  jointly; compass pattern search from the best grid points and from the
  paper's result; the finalists are re-scored on the full sample set, the
  paper's centre among them, so the result is never worse than the paper's on
  the same samples. With exact lines of sight the global method minimises the
  *joint* cost (a sample counts as seen when at least one UAV sees it); with
  the approximate model, whose per-waypoint re-sampling makes per-sample
  agreement between UAVs meaningless, it minimises eq. 23. With a variable
  radius the objective is the mean blocked fraction (eq. 11 divided by
  ``2 pi r``), so a smaller circle is not favoured by its length alone.

Phases (step 2, both methods): exhaustive over the waypoint grid for two UAVs
(every shift at once from the ``K x N`` blocked matrix), and for ``n >= 3``
exhaustive while the grid is small (:data:`EXHAUSTIVE_LIMIT`), else
coordinate descent (every UAV's best response over all shifts in turn) from a
greedy start, an evenly spaced start and :data:`RESTARTS` random starts.

Constraints: the circle must clear buildings and terrain by
``config.clearance_m`` everywhere (``world.clearance`` at points every
:data:`CIRCLE_SPACING_M` metres along it, with the Lipschitz margin of half a
spacing, so the bound holds between the points too), must stay over the DEM
when there is one (beyond it the terrain is unknown, so no clearance can be
shown), must not cross ``config.no_fly`` polygons; segments longer than
``config.max_range_m`` count as blocked. Infeasible centres are rejected; when
none is feasible an :class:`~geotrack.errors.InfeasibleError` gives the lowest
altitude at which the centred orbit clears the obstacles (or says that it
leaves the DEM).

The figures of the returned :class:`~geotrack.result.Plan` (cost, profile,
visibility) are always exact (ray cast on the full sample set); with
``los="approx"`` the approximation only steers the search and its own
estimates are in ``plan.extra["approx"]``.
"""

from __future__ import annotations

import itertools
import math
import os
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely
from numpy.typing import ArrayLike

from geotrack.config import PlanConfig
from geotrack.cost import (
    ApproxLos,
    Eq23Cost,
    ExactLos,
    JointCost,
    LosEval,
    LosModel,
    arc_length,
)
from geotrack.crs import crs_label
from geotrack.errors import InfeasibleError, InputError
from geotrack.result import Plan
from geotrack.sampling import TargetSamples, sample_roofs, sample_target

if TYPE_CHECKING:
    from geotrack.world import World

#: Spacing (m) of the clearance check points along the orbit.
CIRCLE_SPACING_M = 2.0
#: Margin (m) for float32 rounding when the height above the scene settles a clearance.
BOUND_TOL_M = 0.01
#: Samples (a prefix of the plan's i.i.d. draw) scoring the global coarse stage.
COARSE_SAMPLES = 200
#: Largest ``combinations x n x K x columns`` an exhaustive n >= 3 phase search may cost.
EXHAUSTIVE_LIMIT = 5e6
#: Random starts of the n >= 3 coordinate-descent phase search.
RESTARTS = 8
#: Coarse grid of the global search: this many cells across the search radius.
GRID_CELLS = 3
#: Pattern-search starts taken from the coarse grid (plus the paper's centre).
N_STARTS = 1
#: Pattern search stops below this step (m).
MIN_STEP_M = 2.0
#: Phase costs (waypoint units) closer than this are ties, broken by spread.
TIE_TOL = 1e-9

PhaseCost = Eq23Cost | JointCost


# ---------------------------------------------------------------------- phases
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


# ---------------------------------------------------------------------- problem
@dataclass
class _Score:
    """An orbit scored with its best phases (cost in waypoint units)."""

    centre: np.ndarray
    radius: float
    cost: float
    shifts: np.ndarray
    search: str


class _Problem:
    """Orbit evaluation with caches: waypoints, feasibility, scores."""

    def __init__(
        self, world: World, config: PlanConfig, target_xy: np.ndarray, altitude: float, seed: int
    ) -> None:
        self.world = world
        self.config = config
        self.target = target_xy
        self.altitude = altitude
        self.k = int(config.n_theta)
        self.theta = 2.0 * np.pi * np.arange(self.k) / self.k
        self.phase_rng = np.random.default_rng((seed, 2))
        self.no_fly = None
        if config.no_fly:
            self.no_fly = shapely.union_all(np.asarray(list(config.no_fly), dtype=object))
            shapely.prepare(self.no_fly)
        self._feasible: dict[tuple, bool] = {}
        self._scores: dict[tuple, _Score] = {}
        self._evals: dict[tuple, LosEval] = {}
        self.n_evaluations = 0

    @staticmethod
    def batch(centres: ArrayLike, radii: ArrayLike) -> tuple[np.ndarray, np.ndarray, list]:
        """Centres (M, 2) and radii (M,) (m) of M orbits, and their cache keys (µm-rounded)."""
        c = np.asarray(centres, dtype=float).reshape(-1, 2)
        r = np.broadcast_to(np.asarray(radii, dtype=float), (len(c),))
        keys = list(map(tuple, np.round(np.column_stack([c, r]), 6).tolist()))
        return c, r, keys

    def ring(self, centres: ArrayLike, radii: ArrayLike, angles: np.ndarray) -> np.ndarray:
        """Points (M, A, 3) (m) at ``angles`` (rad) on M circles at the orbit altitude."""
        c = np.asarray(centres, dtype=float).reshape(-1, 2)
        r = np.asarray(radii, dtype=float).reshape(-1)[:, None]
        x = c[:, :1] + r * np.cos(angles)
        y = c[:, 1:] + r * np.sin(angles)
        return np.stack([x, y, np.full(x.shape, self.altitude)], axis=-1)

    def waypoints(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """UAV 0 positions (M*K, 3) for M orbits, orbit after orbit."""
        return self.ring(centres, radii, self.theta).reshape(-1, 3)

    def evaluate(self, los: LosModel, centres: np.ndarray, radii: np.ndarray) -> list[LosEval]:
        """One LOS call for the M orbits not seen before (cached); a :class:`LosEval` each."""
        c, r, orbits = self.batch(centres, radii)
        keys = [(id(los), key) for key in orbits]
        todo = list({keys[i]: i for i in range(len(c)) if keys[i] not in self._evals}.values())
        if todo:
            ev = los.evaluate(self.waypoints(c[todo], r[todo]))
            self.n_evaluations += len(todo)
            w = ev.weights
            for j, i in enumerate(todo):
                rows = slice(j * self.k, (j + 1) * self.k)
                self._evals[keys[i]] = LosEval(ev.blocked[rows], w if w.ndim == 1 else w[rows])
        return [self._evals[key] for key in keys]

    def circle(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """Clearance check points (M, P, 3) along each circle, at most CIRCLE_SPACING_M apart."""
        p = max(8, math.ceil(2.0 * np.pi * float(np.max(radii)) / CIRCLE_SPACING_M))
        return self.ring(centres, radii, 2.0 * np.pi * np.arange(p) / p)

    def over_dem(self, pts: np.ndarray) -> np.ndarray:
        """Whether every point of each row of ``pts`` (M, P, 3) has known ground, (M,)."""
        return np.isfinite(self.world.ground_z(pts[..., 0], pts[..., 1])).all(axis=-1)

    def min_clearance(self, pts: np.ndarray) -> np.ndarray:
        """Smallest ``world.clearance`` (m) of the points of each row of ``pts`` (M, P, 3), (M,)."""
        return self.world.clearance(pts.reshape(-1, 3)).reshape(pts.shape[:2]).min(axis=1)

    def feasible(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """Feasibility (M,) of M circles, batched and cached.

        A circle is feasible over the DEM, off the no-fly zones, and when its
        check points clear the obstacles by ``clearance_m`` plus half their
        spacing. The orbit's height above the scene's highest point
        (``world.z_range``) is a lower bound of every clearance: the exact
        distances are computed only for the circles that bound does not settle.
        """
        c, r, keys = self.batch(centres, radii)
        todo = [i for i, key in enumerate(keys) if key not in self._feasible]
        if todo:
            pts = self.circle(c[todo], r[todo])
            half = np.pi * r[todo] / pts.shape[1]  # half the spacing of the check points
            ok = self.over_dem(pts)
            above = self.altitude - self.world.z_range[1] - BOUND_TOL_M
            exact = ok & (above - half < self.config.clearance_m)
            if exact.any():
                clear = self.min_clearance(pts[exact])
                ok[exact] = clear - half[exact] >= self.config.clearance_m
            if self.no_fly is not None:
                rings = shapely.linearrings(pts[..., :2])
                ok &= ~shapely.intersects(self.no_fly, rings)
            self._feasible.update(zip([keys[i] for i in todo], ok.tolist(), strict=True))
        return np.array([self._feasible[key] for key in keys])

    def score(
        self, ev: LosEval, objective: str, n: int, restarts: int = RESTARTS
    ) -> tuple[float, np.ndarray, str]:
        """Best phases and cost (waypoint units) of one evaluated orbit."""
        if n == 1:
            return float(ev.fractions.sum()), np.zeros(1, dtype=int), "exhaustive"
        obj = JointCost(ev.blocked, ev.weights) if objective == "joint" else Eq23Cost(ev.fractions)
        s, c, how = best_phases(obj, n, self.phase_rng, restarts)
        return c, s, how

    def score_many(
        self,
        los: LosModel,
        centres: np.ndarray,
        radii: np.ndarray,
        objective: str,
        n: int,
        restarts: int = RESTARTS,
    ) -> list[_Score]:
        """Score M candidate orbits (cached per model); infeasible ones cost ``inf``."""
        c, r, orbits = self.batch(centres, radii)
        keys = [(id(los), restarts, key) for key in orbits]
        ok = self.feasible(c, r)
        for i in np.flatnonzero(~ok):
            self._scores[keys[i]] = _Score(c[i], float(r[i]), np.inf, np.zeros(n, dtype=int), "")
        todo = list({keys[i]: i for i in range(len(c)) if keys[i] not in self._scores}.values())
        if todo:
            for i, ev in zip(todo, self.evaluate(los, c[todo], r[todo]), strict=True):
                cost, s, how = self.score(ev, objective, n, restarts)
                self._scores[keys[i]] = _Score(c[i], float(r[i]), cost, s, how)
        return [self._scores[key] for key in keys]


# ---------------------------------------------------------------------- public
def plan(
    world: World,
    target: ArrayLike,
    config: PlanConfig | None = None,
    *,
    load_s: float = 0.0,
    samples: TargetSamples | None = None,
    warm_start: np.ndarray | None = None,
) -> Plan:
    """Plan the orbit of ``config.n_uavs`` UAVs around a target.

    Parameters
    ----------
    world : World
        Buildings and terrain.
    target : array-like (2,)
        Last known target position ``(x, y)`` (m, World CRS).
    config : PlanConfig, optional
        Planner parameters (defaults: :class:`PlanConfig()`).
    load_s : float
        Time (s) spent loading the World, reported in ``timing_s["load"]``.
    samples : TargetSamples, optional
        Target samples to score on instead of drawing ``config.target_model``'s
        (a custom target region, e.g. the closed loop's motion-aware one; the
        samples must be in random order: the global coarse stage uses a prefix).
    warm_start : array-like (2,), optional
        A previous orbit centre (m): one more start of the global pattern search.

    Returns
    -------
    Plan
        Orbit centre, radius, altitude (AMSL), phases and their exact cost,
        visibility and profile, initial (centred) and optimised.

    Raises
    ------
    InputError
        Bad parameters; a target outside the map, outside the DEM or inside a
        building; a target region without free ground.
    InfeasibleError
        No orbit clears the obstacles (the message gives the lowest altitude
        that would) or avoids the no-fly zones.
    """
    t0 = time.perf_counter()
    config = PlanConfig() if config is None else config
    _check_config(config)
    txy = _target_xy(world, target)
    z0 = float(world.ground_z(txy[:1], txy[1:])[0])
    altitude = z0 + config.altitude_m if config.altitude_ref == "agl" else config.altitude_m
    rng = np.random.default_rng(config.seed)
    samples = sample_target(world, txy, config, rng) if samples is None else samples
    exact = ExactLos(world, samples, config.max_range_m)
    approx_info: dict = {}
    if config.los == "approx":
        roofs = sample_roofs(world, txy, config, altitude, rng)
        los: LosModel = ApproxLos(
            samples,
            roofs,
            config.n_ground_sub,
            config.n_roof_sub,
            np.random.default_rng((config.seed, 1)),
            max_range_m=config.max_range_m,
        )
        approx_info = {"r_blg_m": roofs.r_blg_m, "d_near_m": los.d_near_m, "n_roof": len(roofs.xyz)}
    else:
        los = exact
    prob = _Problem(world, config, txy, altitude, config.seed)
    n, r0 = int(config.n_uavs), float(config.radius_m)
    objective = "joint" if config.method == "global" and config.los == "exact" else "eq23"

    paper, info = _paper_step1(prob, los, r0)
    if config.method == "global":
        best = _global_search(prob, los, samples, paper, objective, n, warm_start)
    else:
        if paper is None:
            raise _infeasible(prob, r0, z0)
        ev = prob.evaluate(los, paper.centre, paper.radius)[0]
        cost, s, how = prob.score(ev, objective, n)
        best = _Score(paper.centre, paper.radius, cost, s, how)
    if best is None:
        raise _infeasible(prob, r0, z0)

    ev_init = prob.evaluate(los, txy, r0)[0]
    _, s_init, _ = prob.score(ev_init, objective, n)
    if los is not exact:
        approx_info["cost_initial"] = _eq_cost(ev_init, s_init, objective, r0)
        approx_info["cost_optimised"] = _eq_cost(
            prob.evaluate(los, best.centre, best.radius)[0], best.shifts, objective, best.radius
        )
        ex_init, ex_best = prob.evaluate(exact, np.vstack([txy, best.centre]), [r0, best.radius])
    else:
        ex_init = ev_init
        ex_best = prob.evaluate(exact, best.centre, best.radius)[0]
    eq23 = {
        "initial": _eq_cost(ex_init, s_init, "eq23", r0),
        "optimised": _eq_cost(ex_best, best.shifts, "eq23", best.radius),
    }
    joint = {
        "initial": _eq_cost(ex_init, s_init, "joint", r0),
        "optimised": _eq_cost(ex_best, best.shifts, "joint", best.radius),
    }
    chosen = joint if objective == "joint" else eq23
    ok_init = prob.feasible(txy, r0)
    clear = prob.min_clearance(prob.circle(best.centre, best.radius))
    extra = {
        "objective": objective,
        "phase_search": best.search,
        "n_evaluations": prob.n_evaluations,
        "n_segments": int(exact.n_segments + (los.n_segments if los is not exact else 0)),
        "centre_shift_m": float(np.hypot(*(best.centre - txy))),
        "initial_feasible": bool(ok_init[0]),
        "cost_eq23": eq23,
        "cost_joint": joint,
        **info,
    }
    if approx_info:
        extra["approx"] = approx_info
    lon, lat = world.to_lonlat(
        np.array([txy[0], best.centre[0]]), np.array([txy[1], best.centre[1]])
    )
    return Plan(
        config=config,
        crs=crs_label(world.crs),
        target_xy=txy,
        target_lonlat=np.array([lon[0], lat[0]]),
        centre_xy=np.asarray(best.centre, dtype=float),
        centre_lonlat=np.array([lon[1], lat[1]]),
        radius_m=float(best.radius),
        altitude_m=float(altitude),
        phases_rad=2.0 * np.pi * np.asarray(best.shifts, dtype=float) / prob.k,
        theta=prob.theta,
        samples_xyz=samples.xyz,
        sample_weights=samples.weights,
        profile_initial=ex_init.fractions,
        profile_optimised=ex_best.fractions,
        cost_initial=chosen["initial"],
        cost_optimised=chosen["optimised"],
        visibility_initial=1.0 - joint["initial"] / (2.0 * np.pi * r0),
        visibility_optimised=1.0 - joint["optimised"] / (2.0 * np.pi * best.radius),
        clearance_m=float(clear[0]),
        timing_s={"load": float(load_s), "plan": time.perf_counter() - t0},
        extra=extra,
    )


def orbits_feasible(
    world: World, config: PlanConfig, centres: ArrayLike, radii: ArrayLike, altitude_m: float
) -> np.ndarray:
    """Which circular orbits the planner would accept (its own feasibility test).

    Parameters
    ----------
    world : World
        Buildings and terrain.
    config : PlanConfig
        ``clearance_m`` (m) and ``no_fly``.
    centres : array-like (M, 2)
        Orbit centres (m, World CRS).
    radii : array-like (M,) or float
        Orbit radii (m).
    altitude_m : float
        Orbit altitude (m AMSL).

    Returns
    -------
    ndarray (M,) of bool
        True where the circle clears buildings and terrain by ``clearance_m``
        everywhere, stays over the DEM and crosses no no-fly zone.
    """
    c = np.asarray(centres, dtype=float).reshape(-1, 2)
    return _Problem(world, config, c[0], float(altitude_m), config.seed).feasible(c, radii)


def _eq_cost(ev: LosEval, shifts: np.ndarray, objective: str, radius: float) -> float:
    """Cost (m) of given shifts: eq. 23 (= eq. 11 for one UAV) or joint."""
    s = np.asarray(shifts)[None]
    if objective == "joint":
        units = JointCost(ev.blocked, ev.weights).cost(s)[0]
    else:
        units = Eq23Cost(ev.fractions).cost(s)[0]
    return float(units * arc_length(radius, len(ev.blocked)))


# ---------------------------------------------------------------------- step 1
def _paper_step1(prob: _Problem, los: LosModel, radius: float) -> tuple[_Score | None, dict]:
    """Eq. 20 line search of the centre; ``None`` when no feasible centre was met.

    Scored by the eq. 11 cost of UAV 0 (waypoint units).
    """
    cfg = prob.config
    c0 = prob.target
    f0 = prob.evaluate(los, c0, radius)[0].fractions
    kw = int(np.argmax(f0))
    e = np.array([np.cos(prob.theta[kw]), np.sin(prob.theta[kw])])
    step = cfg.step_m if cfg.step_m is not None else cfg.r_tgt_m / 10.0
    best_c, best_j = c0, float(f0.sum())
    best_ok = bool(prob.feasible(c0, radius)[0])
    steps = 0
    for sign in (1.0, -1.0):
        moved = False
        for m in range(1, cfg.max_steps + 1):
            cand = c0 + sign * m * step * e
            if not prob.feasible(cand, radius)[0]:
                if best_ok:
                    break
                continue
            j = float(prob.evaluate(los, cand, radius)[0].fractions.sum())
            if best_ok and j >= best_j:
                break
            best_c, best_j, best_ok, moved = cand, j, True, True
            steps = int(sign * m)
        if moved:
            break
    info = {
        "e_worst_deg": float(np.degrees(prob.theta[kw])),
        "step_m": float(step),
        "line_search_steps": steps,
    }
    if not best_ok:
        return None, info
    return _Score(best_c, radius, best_j, np.zeros(1, dtype=int), ""), info


# ---------------------------------------------------------------------- global
def _global_search(
    prob: _Problem,
    los: LosModel,
    samples: TargetSamples,
    paper: _Score | None,
    objective: str,
    n: int,
    warm_start: np.ndarray | None = None,
) -> _Score | None:
    """Coarse grid + pattern search; finalists re-scored on the full samples.

    Scores are in waypoint units (``K`` x the mean blocked fraction), which
    do not depend on the radius, so radii compare fairly.
    """
    cfg = prob.config
    coarse = (
        ExactLos(prob.world, samples.head(COARSE_SAMPLES), cfg.max_range_m)
        if isinstance(los, ExactLos)
        else los
    )
    free = cfg.radius_range_m is not None
    radii = np.linspace(*cfg.radius_range_m, 3) if free else np.array([cfg.radius_m])
    big_r = cfg.search_radius_m if cfg.search_radius_m is not None else cfg.radius_m
    h = big_r / GRID_CELLS
    g = np.arange(-GRID_CELLS, GRID_CELLS + 1) * h
    gx, gy = np.meshgrid(g, g)
    inside = np.hypot(gx, gy) <= big_r + 1e-9
    pts = np.column_stack([gx[inside], gy[inside]]) + prob.target
    cand_c = np.repeat(pts, len(radii), axis=0)
    cand_r = np.tile(radii, len(pts))
    grid = prob.score_many(coarse, cand_c, cand_r, objective, n, 0)
    grid = sorted((s for s in grid if np.isfinite(s.cost)), key=lambda s: s.cost)
    starts = [(s.centre, s.radius) for s in grid[:N_STARTS]]
    if paper is not None:
        starts.append((paper.centre, paper.radius))
    if warm_start is not None:
        starts.append((np.asarray(warm_start, dtype=float), float(cfg.radius_m)))
    finalists = [_pattern_search(prob, coarse, c, r, h / 2.0, objective, n) for c, r in starts]
    if paper is not None:
        finalists.append((paper.centre, paper.radius))
    if not finalists:
        return None
    fc = np.array([f[0] for f in finalists])
    fr = np.array([f[1] for f in finalists])
    final = prob.score_many(los, fc, fr, objective, n)
    best = final[int(np.argmin([s.cost for s in final]))]
    return best if np.isfinite(best.cost) else None


def _pattern_search(
    prob: _Problem,
    los: LosModel,
    centre: np.ndarray,
    radius: float,
    step: float,
    objective: str,
    n: int,
) -> tuple[np.ndarray, float]:
    """Compass search of (centre, radius): poll ±step on each axis, halve on failure."""
    cfg = prob.config
    lo, hi = cfg.radius_range_m if cfg.radius_range_m is not None else (radius, radius)
    free_r = hi > lo
    cur = prob.score_many(los, centre, radius, objective, n, 0)[0]
    while step >= MIN_STEP_M:
        moves = [(step, 0.0, 0.0), (-step, 0.0, 0.0), (0.0, step, 0.0), (0.0, -step, 0.0)]
        if free_r:
            moves += [(0.0, 0.0, step), (0.0, 0.0, -step)]
        mv = np.array(moves)
        cs = cur.centre + mv[:, :2]
        rs = np.clip(cur.radius + mv[:, 2], lo, hi)
        polls = prob.score_many(los, cs, rs, objective, n, 0)
        best = min(polls, key=lambda s: s.cost)
        if best.cost < cur.cost - 1e-12:
            cur = best
        else:
            step /= 2.0
    return cur.centre, cur.radius


# ---------------------------------------------------------------------- checks
def _where(world: World) -> str:
    """Names of the files the World was read from, for messages."""
    sources = getattr(world.report, "sources", None) or []
    return ", ".join(os.path.basename(str(s)) for s in sources) or "map"


def _check_config(config: PlanConfig) -> None:
    """InputError on a parameter outside its domain."""
    checks = [
        (config.n_uavs >= 1, f"n_uavs must be >= 1, got {config.n_uavs}"),
        (config.radius_m > 0, f"radius_m must be > 0, got {config.radius_m}"),
        (config.n_theta >= 4, f"n_theta must be >= 4, got {config.n_theta}"),
        (config.n_ground >= 1, f"n_ground must be >= 1, got {config.n_ground}"),
        (math.isfinite(config.altitude_m), f"altitude_m must be finite, got {config.altitude_m}"),
        (
            config.target_height_m >= 0,
            f"target_height_m must be >= 0, got {config.target_height_m}",
        ),
        (config.max_steps >= 1, f"max_steps must be >= 1, got {config.max_steps}"),
        (
            min(config.n_roof, config.n_ground_sub, config.n_roof_sub) >= 1,
            "n_roof, n_ground_sub and n_roof_sub must be >= 1, got "
            f"{config.n_roof}, {config.n_ground_sub}, {config.n_roof_sub}",
        ),
        (config.r_tgt_m > 0, f"t_opt_s * target_speed_mps must be > 0, got {config.r_tgt_m}"),
        (config.clearance_m >= 0, f"clearance_m must be >= 0, got {config.clearance_m}"),
        (config.step_m is None or config.step_m > 0, f"step_m must be > 0, got {config.step_m}"),
        (config.method in ("paper", "global"), f"unknown method {config.method!r}"),
        (config.los in ("exact", "approx"), f"unknown los {config.los!r}"),
        (config.altitude_ref in ("agl", "amsl"), f"unknown altitude_ref {config.altitude_ref!r}"),
        (
            config.target_model in ("paper", "uniform", "gaussian", "roads"),
            f"unknown target_model {config.target_model!r}",
        ),
        (
            config.max_range_m is None or config.max_range_m > 0,
            f"max_range_m must be > 0, got {config.max_range_m}",
        ),
        (
            config.search_radius_m is None or config.search_radius_m > 0,
            f"search_radius_m must be > 0, got {config.search_radius_m}",
        ),
    ]
    if config.radius_range_m is not None:
        lo, hi = config.radius_range_m
        checks.append(
            (0 < lo <= hi, f"radius_range_m must satisfy 0 < r_min <= r_max, got {(lo, hi)}")
        )
    for ok, msg in checks:
        if not ok:
            raise InputError(f"config: {msg}")


def _target_xy(world: World, target: ArrayLike) -> np.ndarray:
    """The target as (2,) float64, checked against the map."""
    try:
        xy = np.asarray(target, dtype=float).ravel()
    except (TypeError, ValueError):
        xy = np.array([])
    if xy.size != 2 or not np.all(np.isfinite(xy)):
        raise InputError(f"target: expected finite (x, y) in the World CRS, got {target!r}")
    x, y = xy
    xmin, ymin, xmax, ymax = world.bounds
    where = _where(world)
    if not (xmin <= x <= xmax and ymin <= y <= ymax):
        crs = crs_label(world.crs, short=True)
        raise InputError(
            f"{where}: target ({x:.1f}, {y:.1f}) is outside the map "
            f"[{xmin:.1f}, {xmax:.1f}] x [{ymin:.1f}, {ymax:.1f}] ({crs})"
        )
    if world.inside_building(xy[:1], xy[1:])[0]:
        raise InputError(f"{where}: target ({x:.1f}, {y:.1f}) is inside a building footprint")
    if not np.isfinite(world.ground_z(xy[:1], xy[1:])[0]):
        raise InputError(f"{where}: target ({x:.1f}, {y:.1f}) is outside the DEM")
    return xy


def _infeasible(prob: _Problem, radius: float, z0: float) -> InfeasibleError:
    """The error when no centre is feasible, with the altitude that would clear.

    The lowest clearing altitude of the centred orbit is the highest obstacle
    surface (``world.surface_z``) within ``clearance_m`` horizontally of the
    circle, plus ``clearance_m`` (then every point of the circle is at least
    ``clearance_m`` above everything within ``clearance_m`` of it).
    """
    cfg = prob.config
    c = cfg.clearance_m
    ring = prob.circle(prob.target, radius)[0]
    offsets = np.linspace(-c, c, max(3, math.ceil(2 * c / CIRCLE_SPACING_M) + 1))
    band = prob.circle(np.tile(prob.target, (len(offsets), 1)), radius + offsets)
    top = float(np.nanmax(prob.world.surface_z(band[..., 0], band[..., 1])))
    need = top + c + CIRCLE_SPACING_M / 2.0
    where = _where(prob.world)
    if need > prob.altitude:
        return InfeasibleError(
            f"{where}: no orbit of radius {radius:g} m at {prob.altitude:.1f} m AMSL clears the "
            f"obstacles by {c:g} m; the centred orbit needs at least {need:.1f} m AMSL "
            f"({need - z0:.1f} m above the target's ground)"
        )
    if not prob.over_dem(ring[None])[0]:
        return InfeasibleError(
            f"{where}: every candidate orbit of radius {radius:g} m leaves the DEM "
            f"{prob.world.terrain.source} (terrain unknown there); use a smaller radius, "
            "a target further from the DEM's edge or a DEM (or --bbox) covering the orbit"
        )
    return InfeasibleError(
        f"{where}: every candidate orbit of radius {radius:g} m crosses a no-fly zone "
        "or fails the clearance; move the target or change the no-fly zones"
    )
