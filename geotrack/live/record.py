"""What a live run logged, and the same metrics as ``geotrack simulate`` computed from it.

:class:`LiveRecord` keeps each vehicle's reported positions, the target's fixes
and the decisions, on the mission clock. :func:`live_simulation` resamples them
every ``dt`` (positions linear between reports — across a telemetry gap too —
and the target's between its fixes) over the span they all cover, decides each
sample with the loop's sensor test (:func:`geotrack.los.sensing.seen`: the UAVs'
positions against the target at ``target_height_m`` above the map's ground) and
returns a :class:`~geotrack.closedloop.metrics.Simulation` whose ``metrics()`` is
``simulate``'s ``metrics.json``. The fraction seen is true of the world when
the fixes give the target's position whether or not it was detected (a tracker
on the target, a rehearsal); :func:`live_figures` adds what only a live run has:
the fraction of fixes reported seen, command counts and rates, ACK outcomes and
the loop's latency.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop.config import SimConfig
from geotrack.closedloop.loop import FOLIAGE_STREAM
from geotrack.closedloop.metrics import Simulation, StrategyRun, clearance_figures
from geotrack.config import PlanConfig
from geotrack.crs import crs_label
from geotrack.errors import InputError
from geotrack.io.tracks import TargetTrack
from geotrack.los.sensing import seen

if TYPE_CHECKING:
    from geotrack.closedloop.references import Reference
    from geotrack.world import World


@dataclass(frozen=True)
class LoggedDecision:
    """One decision of the live loop.

    Attributes
    ----------
    t_s : float
        Mission time the strategy decided at (s).
    wall_s : float
        The strategy's wall time (s).
    reference : Reference
        What it chose: an orbit or a flight path.
    observed_xy : (float, float)
        The observed target position it started from (m, World CRS).
    """

    t_s: float
    wall_s: float
    reference: Reference
    observed_xy: tuple[float, float]


@dataclass
class LiveRecord:
    """The run on the mission clock (s; positions m, World CRS, z AMSL).

    Attributes
    ----------
    n_vehicles : int
        Vehicles flown.
    positions : list of list of (t, x, y, z)
        Each vehicle's reported positions.
    fixes : list of (t, x, y, seen)
        The target's fixes (seen or not).
    decisions : list of LoggedDecision
        Each decision the strategy made, in order.
    latency_s : list of float
        Wall seconds from the last fix in to each decision's first command out.
    failures : int
        Decisions the strategy refused (the previous orders were kept).
    """

    n_vehicles: int
    positions: list[list[tuple[float, float, float, float]]] = field(default_factory=list)
    fixes: list[tuple[float, float, float, bool]] = field(default_factory=list)
    decisions: list[LoggedDecision] = field(default_factory=list)
    latency_s: list[float] = field(default_factory=list)
    failures: int = 0

    def __post_init__(self) -> None:
        if not self.positions:
            self.positions = [[] for _ in range(self.n_vehicles)]

    def span(self) -> tuple[float, float] | None:
        """``(start, end)`` mission times every vehicle and the target cover; None if empty."""
        if len(self.fixes) < 2 or any(len(p) < 2 for p in self.positions):
            return None
        starts = [self.fixes[0][0], *(p[0][0] for p in self.positions)]
        ends = [self.fixes[-1][0], *(p[-1][0] for p in self.positions)]
        start, end = max(0.0, *starts), min(ends)
        return (start, end) if end > start else None


def _series(rows: list, columns: slice) -> tuple[np.ndarray, np.ndarray]:
    """Times (k,) strictly increasing and values (k, c) of time-stamped rows (a later row wins
    at a repeated time)."""
    a = np.asarray(rows, dtype=float)
    t, idx = np.unique(a[::-1, 0], return_index=True)
    return t, a[::-1][idx][:, columns]


def live_simulation(
    record: LiveRecord, world: World, plan_config: PlanConfig, sim_config: SimConfig,
    strategy: str,
) -> Simulation:  # fmt: skip
    """The logged run as a :class:`Simulation` of one strategy, sampled every ``sim_config.dt_s``.

    Parameters
    ----------
    record : LiveRecord
        What was logged.
    world : World
        The map (the sensor test, ground heights, clearances).
    plan_config : PlanConfig
        ``sensor``, ``unknown``, ``target_height_m``, ``seed`` (foliage draws).
    sim_config : SimConfig
        ``dt_s``: the sampling step (s).
    strategy : str
        The strategy flown (the run's name).

    Returns
    -------
    Simulation
        With ``sim_config.duration_s`` the span covered.

    Raises
    ------
    InputError
        Fewer than two fixes or two positions of a vehicle, or no common span.
    """
    span = record.span()
    if span is None:
        raise InputError("the run logged too little for metrics (two fixes and two positions of "
                         "every vehicle over a common span)")  # fmt: skip
    dt = sim_config.dt_s
    start, end = span
    first = np.ceil(start / dt - 1e-9) * dt
    times = first + dt * np.arange(max(int(np.floor((end - first) / dt + 1e-9)) + 1, 0))
    if len(times) < 2:
        raise InputError(f"the run logged too little for metrics: {end - start:.1f} s common to "
                         "the target's fixes and every vehicle's positions")  # fmt: skip
    ft, fxy = _series(record.fixes, slice(1, 3))
    tgt_xy = np.column_stack([np.interp(times, ft, fxy[:, k]) for k in range(2)])
    tgt = np.column_stack([tgt_xy, world.ground_z(tgt_xy[:, 0], tgt_xy[:, 1])])
    tgt[:, 2] += plan_config.target_height_m
    uav = np.empty((len(times), record.n_vehicles, 3))
    distance = np.empty(record.n_vehicles)
    for i, rows in enumerate(record.positions):
        pt, pxyz = _series(rows, slice(1, 4))
        uav[:, i] = np.column_stack([np.interp(times, pt, pxyz[:, k]) for k in range(3)])
        inside = (pt >= times[0]) & (pt <= times[-1])
        path = np.concatenate([uav[:1, i], pxyz[inside], uav[-1:, i]])
        distance[i] = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    draws = np.random.default_rng((plan_config.seed, FOLIAGE_STREAM))
    hits = seen(world, uav, tgt[:, None, :], plan_config.sensor, draws, plan_config.unknown)
    dec = record.decisions
    lowest, below = clearance_figures(world, uav, plan_config.clearance_m, dt)
    run = StrategyRun(
        strategy=strategy,
        times_s=times,
        target_xyz=tgt,
        uav_xyz=uav,
        seen=hits,
        replan_times_s=np.array([d.t_s for d in dec], dtype=float),
        plan_time_s=np.array([d.wall_s for d in dec], dtype=float) if dec else np.zeros(1),
        references=[d.reference for d in dec],
        observed_xy=np.array([d.observed_xy for d in dec], dtype=float).reshape(-1, 2),
        distance_m=distance,
        clearance_m=lowest,
        below_clearance_s=below,
        replan_failures=record.failures,
    )
    track = TargetTrack(ft - ft[0], fxy)
    sim = SimConfig(
        duration_s=float(times[-1] - times[0]) or dt, dt_s=dt, substeps=sim_config.substeps,
        wind_xy=sim_config.wind_xy, max_lost_s=sim_config.max_lost_s,
        aircraft=sim_config.aircraft, guidance=sim_config.guidance,
    )  # fmt: skip
    return Simulation(track, {strategy: run}, plan_config, sim, crs_label(world.crs))


def percentiles(values: list[float]) -> dict:
    """``{"n", "median", "p95", "max"}`` of a list (None when empty)."""
    if not values:
        return {"n": 0, "median": None, "p95": None, "max": None}
    v = np.asarray(values, float)
    return {
        "n": len(v),
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "max": float(v.max()),
    }


def live_figures(record: LiveRecord, counts: dict, mission_s: float, wall_s: float) -> dict:
    """What only a live run measures: fixes, commands, ACKs, latency, rates.

    Parameters
    ----------
    record : LiveRecord
        The run.
    counts : dict
        ``commands`` (sent, first attempts), ``resent``, ``results`` (outcome
        name -> count), ``malformed`` (reports and frames), ``link_losses``.
    mission_s, wall_s : float
        The run's length in mission and wall seconds.

    Returns
    -------
    dict
        ``fixes``, ``fixes_seen``, ``fraction_fixes_seen``, ``commands``,
        ``command_rate_per_mission_s``, ``command_rate_per_wall_s``,
        ``latency_s`` (fix in -> command out, wall s: n, median, p95, max),
        ``decision_time_s`` (the strategy's wall time), and ``counts``.
    """
    n_fix = len(record.fixes)
    n_seen = sum(1 for f in record.fixes if f[3])
    sent = int(counts.get("commands", 0))
    return {
        "fixes": n_fix,
        "fixes_seen": n_seen,
        "fraction_fixes_seen": n_seen / n_fix if n_fix else None,
        "decisions": len(record.decisions),
        "commands": sent,
        "command_rate_per_mission_s": sent / mission_s if mission_s > 0 else None,
        "command_rate_per_wall_s": sent / wall_s if wall_s > 0 else None,
        "latency_s": percentiles(record.latency_s),
        "decision_time_s": percentiles([d.wall_s for d in record.decisions]),
        "counts": counts,
        "mission_s": mission_s,
        "wall_s": wall_s,
    }
