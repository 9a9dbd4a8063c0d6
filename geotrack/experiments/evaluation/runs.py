"""Flying the runs of a paired evaluation: every strategy on each run's target motion.

Run ``i`` draws one target motion from seed ``seed + i`` (free walk, road
drive or the given track, :func:`geotrack.closedloop.setup.target_motion`)
and flies **every** strategy on it (:func:`geotrack.closedloop.loop.simulate`;
the planners' seed is ``seed + i`` too): :func:`fly_runs` in process,
:func:`run_part` as a Dask task on the World of the spec.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from geotrack.closedloop.config import REFERENCES
from geotrack.closedloop.loop import simulate
from geotrack.closedloop.metrics import StrategyRun
from geotrack.closedloop.setup import target_motion
from geotrack.errors import InputError
from geotrack.experiments.evaluation.spec import (
    COLUMNS,
    TRACK_COLUMNS,
    EvaluationSpec,
    load_world,
)
from geotrack.io.roads import RoadNetwork
from geotrack.io.tracks import TargetTrack

if TYPE_CHECKING:
    from geotrack.world import World


def run_part(spec: EvaluationSpec, runs: Sequence[int]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """:func:`fly_runs` on the World of ``spec.world`` (a Dask task: runs on a worker)."""
    return fly_runs(load_world(spec.world), spec, runs)


def fly_runs(
    world: World,
    spec: EvaluationSpec,
    runs: Sequence[int],
    *,
    progress: Callable[[float], object] | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Fly every strategy on the target motion of each run of ``runs``, in this process.

    Parameters
    ----------
    world : World
        The World of ``spec.world``.
    spec : EvaluationSpec
        The evaluation.
    runs : sequence of int
        Run indices.
    progress : callable, optional
        Called with the simulated seconds of each finished loop segment.

    Returns
    -------
    rows : DataFrame
        :data:`COLUMNS`, one row per run x strategy; a strategy the loop
        refuses (:class:`InputError`, e.g. an impossible first plan) gets
        ``status == "failed"`` and the message in ``error``.
    tracks : DataFrame
        :data:`TRACK_COLUMNS`: every logged position (m, World CRS) of the
        target and each UAV, per run and strategy.
    """
    sim = spec.sim_config
    rows, tracks = [], []
    for i in runs:
        seed = spec.seed + int(i)
        cfg = spec.plan_config.replace(seed=seed)
        track = target_motion(
            world,
            spec.start_xy,
            sim.duration_s,
            cfg,
            np.random.default_rng(seed),
            roads=cfg.roads if isinstance(cfg.roads, RoadNetwork) else None,
            track_file=spec.track_file,
            track_speed_mps=spec.track_speed_mps,
        )
        base = {
            "run": int(i),
            "seed": seed,
            "track_digest": _digest(track),
            "track_length_m": track.length_m,
        }
        for name in spec.strategies:
            try:
                run = simulate(world, track, cfg, sim, (name,), progress=progress).runs[name]
            except InputError as exc:
                rows.append(strategy_row(base, name, exc))
                continue
            rows.append(strategy_row(base, name, _run_row(run, sim.dt_s)))
            tracks.append(_track_rows(int(i), run))
    table = pd.DataFrame(rows).reindex(columns=COLUMNS)
    logged = pd.concat(tracks, ignore_index=True) if tracks else pd.DataFrame(columns=TRACK_COLUMNS)
    return table, logged


def strategy_row(base: dict, strategy: str, result: dict | InputError) -> dict:
    """One row of a paired evaluation's table: the run's columns ``base``, the strategy,
    whether it is an upper reference, and its result columns with ``status == "ok"``, or,
    when the loop refused it (an :class:`InputError`), ``status == "failed"`` and the
    message in ``error``.

    Examples
    --------
    >>> strategy_row({"run": 0}, "oracle", InputError("no plan"))["status"]
    'failed'
    >>> row = strategy_row({"run": 0}, "centred", {"fraction_seen": 0.5})
    >>> row["strategy"], row["reference"], row["status"], row["fraction_seen"]
    ('centred', False, 'ok', 0.5)
    """
    row = {**base, "strategy": strategy, "reference": strategy in REFERENCES}
    if isinstance(result, InputError):
        return {**row, "status": "failed", "error": str(result)}
    return {**row, "status": "ok", "error": "", **result}


def _run_row(run: StrategyRun, dt_s: float) -> dict:
    """The result columns of one flown strategy."""
    m = run.metrics(dt_s)
    return {
        "fraction_seen": m["fraction_seen"],
        "longest_loss_s": m["longest_loss_s"],
        "n_losses": m["n_losses"],
        "n_losses_over_30s": m["n_losses_over_30s"],
        "mean_loss_s": m["mean_loss_s"],
        "reacquire_mean_s": m["reacquire_mean_s"],
        "reacquire_worst_s": m["reacquire_worst_s"],
        "mean_range_m": m["mean_range_m"],
        "distance_flown_m": float(np.sum(m["distance_flown_m"])),
        "min_clearance_m": float(np.min(m["min_clearance_m"])),
        "time_below_clearance_s": float(np.sum(m["time_below_clearance_s"])),
        "closest_approach_m": m["closest_approach_m"],
        "time_below_separation_s": m["time_below_separation_s"],
        "n_replans": m["n_replans"],
        "replan_failures": m["replan_failures"],
        "replan_time_mean_s": m["replan_time_s"],
        "replan_time_p95_s": m["replan_time_p95_s"],
        "replan_time_max_s": m["replan_time_max_s"],
        "replan_times_s": [float(t) for t in run.plan_time_s],
    }


def _track_rows(run_index: int, run: StrategyRun) -> pd.DataFrame:
    """Long-format rows of the target's and every UAV's logged positions."""
    paths = {"target": run.target_xyz}
    paths.update({f"uav{j}": run.uav_xyz[:, j] for j in range(run.uav_xyz.shape[1])})
    parts = [
        pd.DataFrame(
            {
                "run": run_index,
                "strategy": run.strategy,
                "vehicle": vehicle,
                "t": run.times_s,
                "x": xyz[:, 0],
                "y": xyz[:, 1],
                "z": xyz[:, 2],
            }
        )
        for vehicle, xyz in paths.items()
    ]
    return pd.concat(parts, ignore_index=True)


def _digest(track: TargetTrack) -> str:
    """A short digest of a target track (times and positions): equal tracks, equal digests."""
    h = hashlib.sha256(np.ascontiguousarray(track.times_s, float).tobytes())
    h.update(np.ascontiguousarray(track.xy, float).tobytes())
    return h.hexdigest()[:16]


# ---------------------------------------------------------------------- checkpoints
