"""What a Dask task does: generate scenarios and plan them (:func:`run_chunk`)."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import pandas as pd

from geotrack.errors import InputError
from geotrack.experiments.montecarlo.spec import COLUMNS, RunSpec
from geotrack.experiments.scenarios import random_scenario
from geotrack.planner import plan
from geotrack.planner.result import Plan


def run_chunk(spec: RunSpec, indices: Sequence[int]) -> pd.DataFrame:
    """Plan scenarios ``indices`` of ``spec`` for every method and LOS mode (runs on a worker).

    Parameters
    ----------
    spec : RunSpec
        The run.
    indices : sequence of int
        Scenario indices of this chunk.

    Returns
    -------
    DataFrame
        Rows of :data:`COLUMNS`, one per index x method x LOS mode. A scenario
        the planner rejects (:class:`InputError`, e.g. infeasible) gets
        ``status == "failed"`` and the message in ``error``; other exceptions
        propagate (and fail the task after its retries).
    """
    rows = []
    for index in indices:
        scenario = random_scenario(spec.seed, int(index), terrain=spec.terrain)
        t0 = time.perf_counter()
        world = scenario.world()
        world_s = time.perf_counter() - t0
        for method in spec.methods:
            for los in spec.los:
                config = spec.plan_config(
                    scenario.config, method=method, los=los, n_uavs=spec.n_uavs
                )
                row = {
                    "index": int(index),
                    "method": method,
                    "los": los,
                    "n_uavs": spec.n_uavs,
                    "n_buildings": len(scenario.buildings),
                    "world_time_s": world_s,
                }
                try:
                    result = plan(world, scenario.target_xy, config)
                except InputError as exc:
                    rows.append({**row, "status": "failed", "error": str(exc)})
                    continue
                rows.append({**row, **_plan_row(result)})
    return pd.DataFrame(rows).reindex(columns=COLUMNS)


def _plan_row(result: Plan) -> dict:
    """The table columns of one Plan (a zero initial cost counts as a 0 % change)."""
    return {
        "status": "ok",
        "error": "",
        "cost_eq11_initial": float(result.cost_eq11_initial),
        "cost_eq11_optimised": float(result.cost_eq11_optimised),
        "cost_eq23_initial": float(result.cost_eq23_initial),
        "cost_eq23_optimised": float(result.cost_eq23_optimised),
        "cost_change_pct": float(result.cost_change_pct),
        "visibility_initial": float(result.visibility_initial),
        "visibility_optimised": float(result.visibility_optimised),
        "visibility_gain": float(result.visibility_optimised - result.visibility_initial),
        "centre_shift_m": float(np.hypot(*(result.centre_xy - result.target_xy))),
        "phases_deg": ";".join(f"{v:.3f}" for v in np.degrees(result.phases_rad)),
        "radius_m": float(result.radius_m),
        "altitude_m": float(result.altitude_m),
        "plan_time_s": float(result.timing_s.get("plan", np.nan)),
    }
