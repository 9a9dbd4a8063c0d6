"""What a mission logged (:class:`StrategyRun`, :class:`Simulation`) and its metrics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geotrack.closedloop.config import PLANNED_FLIGHT_CHECKED, SimConfig
from geotrack.closedloop.references import Reference
from geotrack.closedloop.spacing import MIN_SEPARATION_M, closest_approach, time_below
from geotrack.config import PlanConfig
from geotrack.io.tracks import TargetTrack
from geotrack.orbit import Orbit
from geotrack.world import World

#: A sighting must last this long (s) to end a loss in the re-acquisition metrics.
REACQUIRE_HOLD_S = 2.0
#: Losses longer than this (s) are counted apart in the metrics.
LONG_LOSS_S = 30.0


@dataclass
class StrategyRun:
    """The logged mission of one strategy.

    Attributes
    ----------
    strategy : str
        One of :data:`geotrack.closedloop.config.STRATEGIES`.
    times_s : ndarray (m,)
        Sample times (s), from 0 every ``dt``.
    target_xyz : ndarray (m, 3)
        True target positions (m; z = ground + target height, AMSL).
    uav_xyz : ndarray (m, n, 3)
        UAV positions (m; z AMSL).
    seen : ndarray (m, n) of bool
        True where UAV ``i`` had a line of sight to the target.
    replan_times_s : ndarray (k,)
        Times of the replans (s).
    plan_time_s : ndarray (k,)
        Wall time of each replan (s).
    references : list of Reference
        What each replan chose (an :class:`~geotrack.orbit.Orbit` or a
        :class:`~geotrack.closedloop.references.FlightPath`).
    observed_xy : ndarray (k, 2)
        Observed target position each replan started from (m).
    distance_m : ndarray (n,)
        Distance flown by each UAV (m).
    clearance_m : ndarray (n,)
        Smallest clearance of each UAV's logged positions over buildings and
        terrain (m, :meth:`World.clearance`; transitions between orbits included).
    below_clearance_s : ndarray (n,)
        Time (s) each UAV's logged positions were closer to buildings or terrain than the
        planned clearance (:func:`clearance_figures`).
    replan_failures : int
        Replans the planner refused (the previous orbit was kept).
    """

    strategy: str
    times_s: np.ndarray
    target_xyz: np.ndarray
    uav_xyz: np.ndarray
    seen: np.ndarray
    replan_times_s: np.ndarray
    plan_time_s: np.ndarray
    references: list[Reference]
    observed_xy: np.ndarray
    distance_m: np.ndarray
    clearance_m: np.ndarray
    below_clearance_s: np.ndarray
    replan_failures: int = 0

    @property
    def centres_xy(self) -> np.ndarray:
        """ndarray (k, 2): the orbit centre of each replan (m); NaN where it chose a path."""
        return np.array(
            [r.centre_xy if isinstance(r, Orbit) else (np.nan, np.nan) for r in self.references],
            dtype=float,
        ).reshape(-1, 2)

    @property
    def seen_any(self) -> np.ndarray:
        """bool (m,): the target was seen by at least one UAV."""
        return np.asarray(self.seen.any(axis=1))

    def metrics(self, dt_s: float) -> dict:
        """Fractions seen, losses, distances and planning times (JSON-ready).

        Parameters
        ----------
        dt_s : float
            Time each sample stands for (s): a loss of ``j`` consecutive
            unseen samples lasts ``j * dt_s`` seconds.

        Returns
        -------
        dict
            ``fraction_seen`` (by at least one UAV, 0..1), ``longest_loss_s``,
            ``n_losses``, ``mean_loss_s`` (s), ``per_uav_fraction_seen``,
            ``n_losses_over_30s`` (losses longer than :data:`LONG_LOSS_S`),
            ``reacquire_mean_s`` and ``reacquire_worst_s`` (:func:`reacquire_times`;
            0 without a loss), ``distance_flown_m`` and ``min_clearance_m`` (m, per
            UAV), ``time_below_clearance_s`` (s per UAV closer to an obstacle than the
            planned clearance), ``replan_time_s`` (mean wall time per replan, s),
            ``replan_time_p50_s``, ``replan_time_p95_s``, ``replan_time_max_s``,
            ``n_replans``, ``replan_failures``, ``mean_range_m`` (mean UAV-target
            distance, m), ``closest_approach_m`` (the smallest 3-D distance between two
            UAVs, m, the logged tracks linear between samples; None with one UAV),
            ``closest_approach_t_s`` (when, s), ``time_below_separation_s`` (s with two
            UAVs closer than ``min_separation_m``,
            :data:`~geotrack.closedloop.spacing.MIN_SEPARATION_M`).
        """
        losses = loss_durations(self.seen_any, dt_s)
        again = reacquire_times(self.seen_any, dt_s)
        return {
            "fraction_seen": float(self.seen_any.mean()),
            "longest_loss_s": float(losses.max()) if len(losses) else 0.0,
            "n_losses": len(losses),
            "mean_loss_s": float(losses.mean()) if len(losses) else 0.0,
            "n_losses_over_30s": int((losses > LONG_LOSS_S).sum()),
            "reacquire_mean_s": float(again.mean()) if len(again) else 0.0,
            "reacquire_worst_s": float(again.max()) if len(again) else 0.0,
            "per_uav_fraction_seen": [float(f) for f in self.seen.mean(axis=0)],
            "distance_flown_m": [float(d) for d in self.distance_m],
            "min_clearance_m": [float(c) for c in self.clearance_m],
            "time_below_clearance_s": [float(c) for c in self.below_clearance_s],
            "replan_time_s": float(self.plan_time_s.mean()),
            "replan_time_p50_s": float(np.percentile(self.plan_time_s, 50)),
            "replan_time_p95_s": float(np.percentile(self.plan_time_s, 95)),
            "replan_time_max_s": float(self.plan_time_s.max()),
            "n_replans": len(self.plan_time_s),
            "replan_failures": int(self.replan_failures),
            "mean_range_m": float(
                np.linalg.norm(self.uav_xyz - self.target_xyz[:, None, :], axis=2).mean()
            ),
            **separation_metrics(self.times_s, self.uav_xyz),
        }


def clearance_figures(
    world: World, uav_xyz: np.ndarray, clearance_m: float, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Each UAV's smallest clearance and time below the planned clearance, from its log.

    Parameters
    ----------
    world : World
        The scene (:meth:`World.clearance`: distance to buildings and terrain, m).
    uav_xyz : ndarray (m, n, 3)
        Logged positions (m), one sample every ``dt_s``.
    clearance_m : float
        The planned clearance (m, ``PlanConfig.clearance_m``).
    dt_s : float
        Time each sample stands for (s).

    Returns
    -------
    (ndarray (n,), ndarray (n,))
        The smallest clearance (m) and the time below ``clearance_m`` (s) of each UAV.

    Examples
    --------
    A UAV at 40 m then 20 m, 25 m over flat ground, one sample a second:

    >>> import geopandas as gpd, shapely
    >>> flat = World.from_geodataframe(gpd.GeoDataFrame({"height_m": [1.0]},
    ...     geometry=[shapely.box(0, 0, 1, 1)], crs="EPSG:32633"))
    >>> xyz = np.array([[[500.0, 500, 40]], [[500.0, 500, 20]], [[500.0, 500, 25]]])
    >>> low, below = clearance_figures(flat, xyz, 30.0, 1.0)
    >>> low.round(6).tolist(), below.tolist()
    ([20.0], [2.0])
    """
    m, n, _ = uav_xyz.shape
    each = world.clearance(uav_xyz.reshape(-1, 3)).reshape(m, n)
    return each.min(axis=0), (each < clearance_m).sum(axis=0) * float(dt_s)


def separation_metrics(times_s: np.ndarray, uav_xyz: np.ndarray) -> dict:
    """How close the fleet's UAVs came (:mod:`~geotrack.closedloop.spacing`), JSON-ready.

    Parameters
    ----------
    times_s : ndarray (m,)
        Sample times (s).
    uav_xyz : ndarray (m, n, 3)
        Logged positions (m).

    Returns
    -------
    dict
        ``closest_approach_m`` (m; None with one UAV), ``closest_approach_t_s`` (s; None
        with one UAV), ``time_below_separation_s`` (s), ``min_separation_m`` (m).

    Examples
    --------
    >>> t = np.array([0.0, 1.0])
    >>> xyz = np.array([[[0.0, 0, 100], [30.0, 5, 100]], [[30.0, 0, 100], [0.0, 5, 100]]])
    >>> m = separation_metrics(t, xyz)
    >>> m["closest_approach_m"], m["closest_approach_t_s"], round(m["time_below_separation_s"], 4)
    (5.0, 0.5, 0.6455)
    """
    near = closest_approach(times_s, uav_xyz)
    two = bool(near.uavs)
    return {
        "closest_approach_m": near.distance_m if two else None,
        "closest_approach_t_s": near.time_s if two else None,
        "time_below_separation_s": time_below(times_s, uav_xyz),
        "min_separation_m": MIN_SEPARATION_M,
    }


@dataclass
class Simulation:
    """Every strategy's run on one target track.

    Attributes
    ----------
    track : TargetTrack
        The target's motion.
    runs : dict of str to StrategyRun
        One run per strategy, in the order simulated.
    plan_config : PlanConfig
        Planner parameters (``t_opt_s`` is the replanning period).
    sim_config : SimConfig
        Loop parameters.
    crs : str
        World CRS label.
    """

    track: TargetTrack
    runs: dict[str, StrategyRun]
    plan_config: PlanConfig
    sim_config: SimConfig
    crs: str

    def metrics(self) -> dict:
        """The ``metrics.json`` document: per-strategy metrics, the parameters, and
        ``warnings`` (:func:`clearance_warnings`)."""
        return {
            "strategies": {
                name: run.metrics(self.sim_config.dt_s) for name, run in self.runs.items()
            },
            "target": {
                "duration_s": self.track.duration_s,
                "length_m": self.track.length_m,
                "max_speed_mps": self.track.max_speed_mps,
            },
            "crs": self.crs,
            "n_uavs": int(self.plan_config.n_uavs),
            "simulation": self.sim_config.to_dict(),
            "plan_config": self.plan_config.to_dict(),
            "sensor": self.plan_config.sensor.to_dict(),
            "warnings": clearance_warnings(self.runs, self.plan_config.clearance_m),
        }


def clearance_warnings(runs: dict[str, StrategyRun], clearance_m: float) -> list[str]:
    """One sentence per strategy whose UAVs flew closer to an obstacle than ``clearance_m``.

    Parameters
    ----------
    runs : dict of str to StrategyRun
        The logged missions (their ``clearance_m``: each UAV's smallest clearance, m;
        ``below_clearance_s``: its time under ``clearance_m``, s).
    clearance_m : float
        The planned clearance (m, ``PlanConfig.clearance_m``).

    Returns
    -------
    list of str
        E.g. ``"closed loop: strategy horizon: UAV 1 came 28.96 m from an obstacle, under
        the planned clearance of 30 m for 1.5 s (...)"``; empty when every UAV kept it.
    """
    out = []
    for name, run in runs.items():
        if not len(run.clearance_m) or float(run.clearance_m.min()) >= clearance_m:
            continue
        uav = int(np.argmin(run.clearance_m))
        out.append(
            f"closed loop: strategy {name}: UAV {uav} came {float(run.clearance_m[uav]):.2f} m "
            f"from an obstacle, under the planned clearance of {clearance_m:g} m for "
            f"{float(run.below_clearance_s[uav]):.1f} s {clearance_why(name)}"
        )
    return out


def clearance_why(strategy: str) -> str:
    """Why a UAV of ``strategy`` may fly closer to an obstacle than the planned clearance.

    Parameters
    ----------
    strategy : str
        A closed-loop strategy's name.

    Returns
    -------
    str
        The reason, in parentheses, for the end of a clearance warning.

    Examples
    --------
    >>> clearance_why("centred")[:60]
    '(orbits are checked when planned, the centred one is not, an'
    >>> clearance_why("horizon")[:60]
    '(its planned flight is checked at its samples, not between t'
    """
    if strategy in PLANNED_FLIGHT_CHECKED:
        return (
            "(its planned flight is checked at its samples, not between them or as flown; "
            "where no plan kept the clearance it flew the least blocked)"
        )
    return (
        "(orbits are checked when planned, the centred one is not, and the flight onto and "
        "between them is not)"
    )


def loss_durations(seen_any: np.ndarray, dt_s: float) -> np.ndarray:
    """Durations (s) of the runs of consecutive unseen samples, in time order.

    Parameters
    ----------
    seen_any : ndarray (m,) of bool
        Target seen by at least one UAV, per sample.
    dt_s : float
        Time each sample stands for (s).

    Returns
    -------
    ndarray (n_losses,)
        Loss durations (s).
    """
    edges = np.diff(np.concatenate([[0], (~np.asarray(seen_any, bool)).astype(np.int8), [0]]))
    return (np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)) * float(dt_s)


def reacquire_times(
    seen_any: np.ndarray, dt_s: float, hold_s: float = REACQUIRE_HOLD_S
) -> np.ndarray:
    """Time (s) to re-acquire the target after each loss, in time order.

    A loss ends when the target is seen again for at least ``hold_s`` seconds
    in a row: a glimpse through a gap between buildings does not re-acquire
    it (the glimpse counts in the loss). A sighting still going on at the end
    of the mission counts whatever its length; a loss that lasts to the end
    counts to the end. With ``hold_s <= dt_s`` these are the loss durations.

    Parameters
    ----------
    seen_any, dt_s :
        As :func:`loss_durations`.
    hold_s : float
        Shortest sighting (s) that re-acquires the target.

    Returns
    -------
    ndarray (n,)
        From the first unseen sample of each loss to the first sample of the
        sighting that ends it (s).
    """
    seen = np.asarray(seen_any, bool).copy()
    edges = np.diff(np.concatenate([[0], seen.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    glimpse = ((ends - starts) * float(dt_s) < hold_s - 1e-9) & (ends < len(seen))
    for a, b in zip(starts[glimpse], ends[glimpse], strict=True):
        seen[a:b] = False
    return loss_durations(seen, dt_s)
