"""The global method: coarse grid of centres (and radii), pattern search, finalists re-scored."""

from __future__ import annotations

import numpy as np

from geotrack.cost import ExactLos, LosModel
from geotrack.planner.problem import OrbitProblem, Score
from geotrack.sampling import TargetSamples

COARSE_SAMPLES = 200
COARSE_SAMPLES = 200
GRID_CELLS = 3
GRID_CELLS = 3
N_STARTS = 1
N_STARTS = 1
MIN_STEP_M = 2.0
MIN_STEP_M = 2.0


def global_search(
    prob: OrbitProblem,
    los: LosModel,
    samples: TargetSamples,
    paper: Score | None,
    objective: str,
    n: int,
    warm_start: np.ndarray | None = None,
) -> Score | None:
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
    if cfg.radius_range_m is not None:
        radii = np.linspace(*cfg.radius_range_m, 3)
    else:
        radii = np.array([cfg.radius_m])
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
    finalists = [pattern_search(prob, coarse, c, r, h / 2.0, objective, n) for c, r in starts]
    if paper is not None:
        finalists.append((paper.centre, paper.radius))
    if not finalists:
        return None
    fc = np.array([f[0] for f in finalists])
    fr = np.array([f[1] for f in finalists])
    final = prob.score_many(los, fc, fr, objective, n)
    best = final[int(np.argmin([s.cost for s in final]))]
    return best if np.isfinite(best.cost) else None


def pattern_search(
    prob: OrbitProblem,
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
