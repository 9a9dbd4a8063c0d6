"""The global method: coarse grid of centres (and radii), pattern search, finalists re-scored."""

from __future__ import annotations

import numpy as np

from geotrack.los.costs import ExactLos, LosModel
from geotrack.los.samples import TargetSamples
from geotrack.planner.problem import OrbitProblem, Score

COARSE_SAMPLES = 200
GRID_CELLS = 3
N_STARTS = 1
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

    The grid spans the centres of the search disc, and 3 radii (altitudes)
    across ``radius_range_m`` (``altitude_range``) when they are free.
    Scores are in waypoint units (``K`` x the mean blocked fraction), which
    do not depend on the radius, so radii compare fairly.
    """
    cfg = prob.config
    r_lo, r_hi = cfg.radius_range_m or (cfg.radius_m, cfg.radius_m)
    big_r = cfg.search_radius_m if cfg.search_radius_m is not None else cfg.radius_m
    coarse = los
    if isinstance(los, ExactLos):
        head = samples.head(COARSE_SAMPLES)
        coarse = ExactLos(
            prob.world, head, cfg.sensor, cfg.unknown, reach_m=_reach_m(prob, head, big_r + r_hi)
        )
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
    finalists = [pattern_search(prob, coarse, *start, h / 2.0, objective, n) for start in starts]
    if paper is not None:
        finalists.append((paper.centre, paper.radius, paper.altitude))
    if not finalists:
        return None
    fc, fr, fh = (np.array([f[i] for f in finalists]) for i in range(3))
    final = prob.score_many(los, fc, fr, objective, n, altitudes=fh)
    best = final[int(np.argmin([s.cost for s in final]))]
    return best if np.isfinite(best.cost) else None


def pattern_search(
    prob: OrbitProblem,
    los: LosModel,
    centre: np.ndarray,
    radius: float,
    altitude: float,
    step: float,
    objective: str,
    n: int,
) -> tuple[np.ndarray, float, float]:
    """Compass search of (centre, radius, altitude): poll ±step (m) on each free axis,
    halve on failure; radius and altitude stay in their ranges."""
    cfg = prob.config
    r_lo, r_hi = cfg.radius_range_m if cfg.radius_range_m is not None else (radius, radius)
    h_lo, h_hi = prob.altitude_range
    axes = [0, 1] + ([2] if r_hi > r_lo else []) + ([3] if h_hi > h_lo else [])
    cur = prob.score_many(los, centre, radius, objective, n, 0, altitudes=altitude)[0]
    while step >= MIN_STEP_M:
        mv = np.zeros((2 * len(axes), 4))
        for j, axis in enumerate(axes):
            mv[2 * j : 2 * j + 2, axis] = (step, -step)
        cs = cur.centre + mv[:, :2]
        rs = np.clip(cur.radius + mv[:, 2], r_lo, r_hi)
        hs = np.clip(cur.altitude + mv[:, 3], h_lo, h_hi)
        polls = prob.score_many(los, cs, rs, objective, n, 0, altitudes=hs)
        best = min(polls, key=lambda s: s.cost)
        if best.cost < cur.cost - 1e-12:
            cur = best
        else:
            step /= 2.0
    return cur.centre, cur.radius, cur.altitude


def _reach_m(prob: OrbitProblem, samples: TargetSamples, orbit_reach_m: float) -> float:
    """The longest horizontal distance (m) from a sample to a UAV the search may score:
    the samples' spread around the target, plus how far a waypoint may be from it
    (``orbit_reach_m``: search radius plus the largest radius), plus the pattern search's
    first step, within the sensor's range (a longer segment is not seen anyway)."""
    spread = float(np.hypot(*(samples.xyz[:, :2] - prob.target).T).max(initial=0.0))
    reach = spread + orbit_reach_m * 1.5
    limit = prob.config.sensor.max_range_m
    return reach if limit is None else min(reach, float(limit))
