"""A closed-loop mission after several targets: their tracks, every strategy flown, the metrics.

What ``geotrack simulate --targets FILE`` (or ``--n-targets K``) runs:

- the targets' motions: the tracks of a file (:func:`read_target_tracks`: GeoJSON
  LineStrings or GPX tracks, each with an id, checked to stay on the map and off the
  buildings), or ``K`` generated walks that start together (:func:`target_walks`:
  starts :data:`TOGETHER_M` apart, each its own random walk, so they split);
- :func:`simulate_targets`: every strategy's
  :func:`~geotrack.closedloop.several_targets.run_targets` on the same tracks,
  ``split`` (the baseline) first;
- :class:`TargetsSimulation.metrics`: the ``metrics.json`` document, per target
  (by id) and for the fleet, with each strategy's difference from ``split`` on this
  one mission (a paired evaluation over many missions gives the confidence
  intervals: ``--runs``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from geotrack.closedloop.config import SimConfig
from geotrack.closedloop.setup import DEFAULT_DURATION_S, default_start, target_motion
from geotrack.closedloop.several_targets import TARGET_STRATEGIES, TargetsRun, run_targets
from geotrack.config import PlanConfig
from geotrack.crs import crs_label
from geotrack.errors import InputError
from geotrack.io.tracks import TargetTrack, read_tracks
from geotrack.world.open_ground import check_off_buildings, check_on_map, open_ground_near

if TYPE_CHECKING:
    from geotrack.io.roads import RoadNetwork
    from geotrack.planner.fleet_result import Objective
    from geotrack.world import World

#: Generated targets start this far apart (m), in a row east of the start: together.
TOGETHER_M = 10.0
#: The figures compared with ``split``.
FLEET_FIGURES = ("mean", "min", "all_seen")


def read_target_tracks(
    world: World, path: str | os.PathLike, speed_mps: float | None = None
) -> tuple[list[str], list[TargetTrack]]:
    """The ids and tracks of a several-target file, checked against the map.

    Parameters
    ----------
    world : World
        The map (its CRS; the tracks must stay on it and off its buildings).
    path : path-like
        GeoJSON LineStrings or GPX tracks, each with an id
        (:func:`~geotrack.io.tracks.read_tracks`).
    speed_mps : float, optional
        Constant speed (m/s) along every track.

    Returns
    -------
    (list of str, list of TargetTrack)

    Raises
    ------
    InputError
        One line: as :func:`~geotrack.io.tracks.read_tracks`, or a track leaving the
        map or entering a building (naming the file and the track).
    """
    named = read_tracks(path, world.crs, speed_mps=speed_mps)
    ids, tracks = [], []
    for name, track in named:
        label = f"{path}: track {name!r}"
        ids.append(name)
        tracks.append(check_off_buildings(world, check_on_map(world, track, label), label))
    return ids, tracks


def target_walks(
    world: World,
    start_xy: np.ndarray,
    n_targets: int,
    duration_s: float,
    config: PlanConfig,
    seed: int,
    *,
    roads: RoadNetwork | None = None,
    attempt: int = 0,
) -> list[TargetTrack]:
    """``n_targets`` generated motions that start together and split.

    Target ``t`` starts on the open ground nearest ``start + (t * TOGETHER_M, 0)``
    and walks freely (or drives on ``roads``) by
    :func:`~geotrack.closedloop.setup.target_motion` with its own random stream,
    ``default_rng((seed, t))`` (``(seed, t, attempt)`` for ``attempt > 0``): the walks
    leave in different directions.

    Parameters
    ----------
    world : World
        The map.
    start_xy : ndarray (2,)
        The first target's start (m).
    n_targets : int
        ``K >= 1``.
    duration_s : float
        Length of the motions (s).
    config : PlanConfig
        Target speed, orbit margin (as :func:`~geotrack.closedloop.setup.target_motion`).
    seed : int
        The walks' seed.
    roads : RoadNetwork, optional
        Drive on this network.
    attempt : int
        Draw again (a start no walk can leave, a courtyard, raises InputError).

    Returns
    -------
    list of TargetTrack

    Raises
    ------
    InputError
        ``n_targets < 1``, or a walk that cannot leave its start.
    """
    if n_targets < 1:
        raise InputError(f"--n-targets must be at least 1, got {n_targets}")
    first = np.asarray(start_xy, float)
    starts = [first] + [
        open_ground_near(world, first + (t * TOGETHER_M, 0.0)) for t in range(1, n_targets)
    ]
    return [
        target_motion(
            world,
            start,
            duration_s,
            config,
            np.random.default_rng((seed, t, attempt) if attempt else (seed, t)),
            roads=roads,
        )
        for t, start in enumerate(starts)
    ]


def targets_motion(
    world: World,
    config: PlanConfig,
    *,
    targets_file: str | os.PathLike | None = None,
    n_targets: int | None = None,
    start_xy: ArrayLike | None = None,
    roads: RoadNetwork | None = None,
    track_speed_mps: float | None = None,
    duration_s: float | None = None,
) -> tuple[list[str], list[TargetTrack], float]:
    """The targets of a mission: a file's tracks, or ``n_targets`` generated walks.

    Parameters
    ----------
    world, config
        The map; the planner's parameters (target speed, seed).
    targets_file : path-like, optional
        :func:`read_target_tracks` (with ``track_speed_mps``).
    n_targets : int, optional
        Else :func:`target_walks` from ``start_xy`` (default: the open ground nearest the
        map's centre), seed ``config.seed``, on ``roads`` when given.
    duration_s : float, optional
        Mission length (s) [default: the longest track of the file, else
        :data:`~geotrack.closedloop.setup.DEFAULT_DURATION_S`].

    Returns
    -------
    (list of str, list of TargetTrack, float)
        The ids (``t0``, ``t1``... for generated walks), the tracks, the mission length (s).
    """
    if targets_file is not None:
        ids, tracks = read_target_tracks(world, targets_file, track_speed_mps)
        return ids, tracks, float(duration_s or max(t.duration_s for t in tracks))
    if n_targets is None:
        raise InputError("several targets: give a track file or a number of targets")
    begin = default_start(world) if start_xy is None else np.asarray(start_xy, float)
    length = float(duration_s or DEFAULT_DURATION_S)
    tracks = target_walks(world, begin, n_targets, length, config, config.seed, roads=roads)
    return [f"t{k}" for k in range(n_targets)], tracks, length


@dataclass
class TargetsSimulation:
    """Every strategy's mission after the same targets.

    Attributes
    ----------
    ids : list of str
        The targets' ids.
    tracks : list of TargetTrack
        Their motions (m, s).
    runs : dict of str to TargetsRun
        One run per strategy, ``split`` first.
    plan_config : PlanConfig
        Planner parameters.
    sim_config : SimConfig
        Loop parameters.
    crs : str
        The World CRS (label).
    """

    ids: list[str]
    tracks: list[TargetTrack]
    runs: dict[str, TargetsRun]
    plan_config: PlanConfig
    sim_config: SimConfig
    crs: str

    def strategy_metrics(self, run: TargetsRun) -> dict:
        """One strategy's figures: per target (by id) and for the fleet (JSON-ready)."""
        minutes = self.sim_config.duration_s / 60.0
        ids = self.ids
        return {
            "fraction_seen": dict(zip(ids, run.fractions.tolist(), strict=True)),
            "longest_loss_s": dict(zip(ids, run.longest_loss_s.tolist(), strict=True)),
            "mean_fraction_seen": run.mean_fraction,
            "min_fraction_seen": run.min_fraction,
            "all_seen_fraction": run.all_seen_fraction,
            "regroupings": run.reassignments,
            "regroupings_per_min": run.reassignments / minutes,
            "closest_approach_m": run.closest_approach_m,
            "time_below_separation_s": run.time_below_separation_s,
            "replan_failures": run.replan_failures,
            "replan_time_s": float(run.plan_time_s.mean()),
            "assignment": [
                {
                    "t_s": round(k * float(self.plan_config.t_opt_s), 3),
                    "groups": [
                        {"targets": [ids[t] for t in targets], "uavs": list(uavs)}
                        for targets, uavs in groups
                    ],
                }
                for k, groups in enumerate(run.groups)
            ],
        }

    def metrics(self) -> dict:
        """The ``metrics.json`` document (module docstring)."""
        per = {name: self.strategy_metrics(run) for name, run in self.runs.items()}
        base = self.runs["split"]
        keys = {"mean": "mean_fraction", "min": "min_fraction", "all_seen": "all_seen_fraction"}
        diff = {
            name: {fig: getattr(run, keys[fig]) - getattr(base, keys[fig]) for fig in FLEET_FIGURES}
            for name, run in self.runs.items()
            if name != "split"
        }
        return {
            "kind": "several-targets",
            "targets": [
                {
                    "id": name,
                    "duration_s": track.duration_s,
                    "length_m": track.length_m,
                    "max_speed_mps": track.max_speed_mps,
                }
                for name, track in zip(self.ids, self.tracks, strict=True)
            ],
            "strategies": per,
            "difference_vs_split": diff,
            "note": "one mission: differences without confidence intervals (use --runs)",
            "crs": self.crs,
            "n_uavs": int(self.plan_config.n_uavs),
            "simulation": self.sim_config.to_dict(),
            "plan_config": self.plan_config.to_dict(),
            "sensor": self.plan_config.sensor.to_dict(),
            "warnings": [],
        }


def target_strategies(names: Sequence[str]) -> tuple[str, ...]:
    """The strategies to fly after several targets: ``split`` first, then ``names``' others.

    >>> target_strategies(["horizon", "split", "pursuit"])
    ('split', 'horizon', 'pursuit')

    Raises
    ------
    InputError
        An unknown name.
    """
    bad = [s for s in names if s not in TARGET_STRATEGIES]
    if bad:
        raise InputError(
            f"unknown strategy {bad[0]!r} for several targets; choose from "
            f"{', '.join(TARGET_STRATEGIES)}"
        )
    return ("split", *dict.fromkeys(s for s in names if s != "split"))


def simulate_targets(
    world: World,
    ids: Sequence[str],
    tracks: Sequence[TargetTrack],
    plan_config: PlanConfig,
    sim: SimConfig,
    strategies: Sequence[str],
    *,
    objective: Objective = "mean",
) -> TargetsSimulation:
    """Fly ``split`` and every strategy named after the same targets.

    Parameters
    ----------
    world : World
        The scene.
    ids : sequence of str
        The targets' ids (unique).
    tracks : sequence of TargetTrack
        Their motions (m, s), ``K >= 1`` (``K > n_uavs`` allowed).
    plan_config, sim, objective
        As :func:`~geotrack.closedloop.several_targets.run_targets`.
    strategies : sequence of str
        From :data:`~geotrack.closedloop.several_targets.TARGET_STRATEGIES`; ``split``
        is flown in any case, first.

    Returns
    -------
    TargetsSimulation

    Raises
    ------
    InputError
        An unknown strategy, ids not unique or not one per track, the UAVs' turn radius
        above the orbit radius, or any refusal of
        :func:`~geotrack.closedloop.several_targets.run_targets`.
    """
    names = target_strategies(strategies)
    if len(ids) != len(tracks) or len(set(ids)) != len(ids):
        raise InputError("several targets need one unique id per track")
    r_min = min(plan_config.radius_range_m or (plan_config.radius_m,))
    if sim.aircraft.min_turn_radius_m > r_min:
        raise InputError(
            f"the UAVs' minimum turn radius {sim.aircraft.min_turn_radius_m:g} m exceeds the "
            f"orbit radius {r_min:g} m: they could not fly the orbit"
        )
    runs = {s: run_targets(world, tracks, s, plan_config, sim, objective=objective) for s in names}
    return TargetsSimulation(list(ids), list(tracks), runs, plan_config, sim, crs_label(world.crs))
