"""Step 1 of the paper (eq. 20): the line search of the orbit centre along ``e_worst``."""

from __future__ import annotations

import numpy as np

from geotrack.los.costs import LosModel
from geotrack.planner.problem import OrbitProblem, Score


def paper_step1(prob: OrbitProblem, los: LosModel, radius: float) -> tuple[Score | None, dict]:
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
    return Score(best_c, radius, prob.altitude, best_j, np.zeros(1, dtype=int), ""), info
