"""The global method: coarse grid of centres (and radii), pattern search, finalists re-scored."""

from __future__ import annotations

import numpy as np

from geotrack.los.costs import ExactLos, LosModel
from geotrack.los.samples import TargetSamples
from geotrack.planner.problem import OrbitProblem, Score

COARSE_SAMPLES = 200
GRID_CELLS = 3
N_STARTS = 1
#: The pattern searches stop when their step (m) falls below this (2 m before issue 27:
#: the last halving moved the plans' visibility by < 0.1 point, benchmarks/README.md).
MIN_STEP_M = 4.0


def coarse_model(
    prob: OrbitProblem, los: LosModel, samples: TargetSamples, orbit_reach_m: float | None = None
) -> LosModel:
    """The global search's coarse model: exact lines of sight to the first
    :data:`COARSE_SAMPLES` samples, the clear ones settled by their horizons; ``los``
    itself when it is not exact.

    ``orbit_reach_m`` (m): how far from the target a scored waypoint may lie (default: the
    search radius plus the largest radius; the loiter shapes' search passes its own)."""
    if not isinstance(los, ExactLos):
        return los
    cfg = prob.config
    if orbit_reach_m is None:
        r_hi = cfg.radius_range_m[1] if cfg.radius_range_m else cfg.radius_m
        big_r = cfg.search_radius_m if cfg.search_radius_m is not None else cfg.radius_m
        orbit_reach_m = big_r + r_hi
    head = samples.head(COARSE_SAMPLES)
    reach = _reach_m(prob, head, orbit_reach_m)
    return ExactLos(prob.world, head, cfg.sensor, cfg.unknown, reach_m=reach)


def global_search(
    prob: OrbitProblem,
    los: LosModel,
    coarse: LosModel,
    paper: Score | None,
    objective: str,
    n: int,
    warm_start: np.ndarray | None = None,
) -> Score | None:
    """Coarse grid + pattern search; finalists re-scored on the full samples.

    ``coarse`` (:func:`coarse_model`) scores the grid and the pattern searches, ``los``
    the finalists; ``paper`` (the paper's step 1 on every sample, or None) is a start and
    a finalist,
    ``warm_start`` (a centre, m) one more start. The grid spans the centres of the
    search disc, and 3 radii (altitudes) across ``radius_range_m`` (``altitude_range``)
    when they are free.
    Scores are in waypoint units (``K`` x the mean blocked fraction), which
    do not depend on the radius, so radii compare fairly.
    """
    cfg = prob.config
    r_lo, r_hi = cfg.radius_range_m or (cfg.radius_m, cfg.radius_m)
    big_r = cfg.search_radius_m if cfg.search_radius_m is not None else cfg.radius_m
    h_lo, h_hi = prob.altitude_range
    radii = np.unique(np.linspace(r_lo, r_hi, 3))
    altitudes = np.unique(np.linspace(h_lo, h_hi, 3))
    h = big_r / GRID_CELLS
    g = np.arange(-GRID_CELLS, GRID_CELLS + 1) * h
    gx, gy = np.meshgrid(g, g)
    inside = np.hypot(gx, gy) <= big_r + 1e-9
    pts = np.column_stack([gx[inside], gy[inside]]) + prob.target
    grid_c, grid_r, grid_h = np.meshgrid(np.arange(len(pts)), radii, altitudes, indexing="ij")
    grid = prob.score_many(
        coarse, pts[grid_c.ravel()], grid_r.ravel(), objective, n, 0, altitudes=grid_h.ravel()
    )
    grid = sorted((s for s in grid if np.isfinite(s.cost)), key=lambda s: s.cost)
    starts = [(s.centre, s.radius, s.altitude) for s in grid[:N_STARTS]]
    if paper is not None:
        starts.append((paper.centre, paper.radius, paper.altitude))
    if warm_start is not None:
        starts.append((np.asarray(warm_start, dtype=float), float(cfg.radius_m), prob.altitude))
    finalists = pattern_searches(prob, coarse, starts, h / 2.0, objective, n)
    if paper is not None:
        finalists.append((paper.centre, paper.radius, paper.altitude))
    if not finalists:
        return None
    fc, fr, fh = (np.array([f[i] for f in finalists]) for i in range(3))
    final = prob.score_many(los, fc, fr, objective, n, altitudes=fh)
    best = final[int(np.argmin([s.cost for s in final]))]
    return best if np.isfinite(best.cost) else None


def pattern_searches(
    prob: OrbitProblem,
    los: LosModel,
    starts: list[tuple[np.ndarray, float, float]],
    step: float,
    objective: str,
    n: int,
) -> list[tuple[np.ndarray, float, float]]:
    """Compass searches of (centre, radius, altitude) from each start, in lock step.

    Each search polls ±step (m) on each free axis, moves to the best poll when it
    lowers the cost, else halves its step, until the step is below
    :data:`MIN_STEP_M`; radius and altitude stay in their ranges. The searches are
    independent (each is what it would be alone: scores are cached per orbit and do not
    depend on what else is scored); the polls of every search still running are scored
    together, one line-of-sight call a round instead of one per search.

    Returns
    -------
    list of (centre, radius, altitude)
        Where each search stopped, in the order of ``starts``.
    """
    cfg = prob.config
    h_lo, h_hi = prob.altitude_range
    bounds, polls = [], []
    for _, radius, _ in starts:
        r_lo, r_hi = cfg.radius_range_m if cfg.radius_range_m is not None else (radius, radius)
        axes = [0, 1] + ([2] if r_hi > r_lo else []) + ([3] if h_hi > h_lo else [])
        mv = np.zeros((2 * len(axes), 4))
        for j, axis in enumerate(axes):
            mv[2 * j : 2 * j + 2, axis] = (1.0, -1.0)
        bounds.append((r_lo, r_hi))
        polls.append(mv)
    if not starts:
        return []
    c0, r0, a0 = (np.array([s[i] for s in starts], dtype=float) for i in range(3))
    cur = prob.score_many(los, c0.reshape(-1, 2), r0, objective, n, 0, altitudes=a0)
    steps = [step] * len(starts)
    live = [i for i in range(len(starts)) if steps[i] >= MIN_STEP_M]
    while live:
        cs, rs, hs = [], [], []
        for i in live:
            mv = polls[i] * steps[i]
            cs.append(cur[i].centre + mv[:, :2])
            rs.append(np.clip(cur[i].radius + mv[:, 2], *bounds[i]))
            hs.append(np.clip(cur[i].altitude + mv[:, 3], h_lo, h_hi))
        scores = prob.score_many(
            los, np.vstack(cs), np.concatenate(rs), objective, n, 0, altitudes=np.concatenate(hs)
        )
        at = 0
        for i in live:
            mine, at = scores[at : at + len(polls[i])], at + len(polls[i])
            best = min(mine, key=lambda s: s.cost)
            if best.cost < cur[i].cost - 1e-12:
                cur[i] = best
            else:
                steps[i] /= 2.0
        live = [i for i in live if steps[i] >= MIN_STEP_M]
    return [(s.centre, s.radius, s.altitude) for s in cur]


def _reach_m(prob: OrbitProblem, samples: TargetSamples, orbit_reach_m: float) -> float:
    """The longest horizontal distance (m) from a sample to a UAV the search may score:
    the samples' spread around the target, plus how far a waypoint may be from it
    (``orbit_reach_m``: search radius plus the largest radius), plus the pattern search's
    first step, within the sensor's range (a longer segment is not seen anyway)."""
    spread = float(np.hypot(*(samples.xyz[:, :2] - prob.target).T).max(initial=0.0))
    reach = spread + orbit_reach_m * 1.5
    limit = prob.config.sensor.max_range_m
    return reach if limit is None else min(reach, float(limit))
