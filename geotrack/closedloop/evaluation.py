"""Paired closed-loop evaluation on Dask: N target motions x every strategy, with CIs.

An :class:`EvaluationSpec` fixes everything a result depends on: the map (a
:class:`geotrack.tiled_maps.WorldSource` of files, or a
:class:`GeneratedWorld`; rebuilt once per worker — Open3D scenes do not
pickle), the target's start, the planner and loop parameters, the strategies
and the run seed. Run ``i`` draws one target motion from seed ``seed + i``
(free walk, road drive or the given track,
:func:`geotrack.closedloop.mission.target_motion`) and flies **every**
strategy on it (:func:`geotrack.closedloop.loop.simulate`; the planners' seed
is ``seed + i`` too), so the strategies are compared run by run: paired.

:func:`evaluate` submits one Dask task per chunk of runs (:func:`run_part`)
— on a new :func:`geotrack.montecarlo.cluster.local_cluster` by default, or
on an existing scheduler — and checkpoints each finished chunk with the
Monte-Carlo's store (:mod:`geotrack.montecarlo.store`) as
``parts/tracks-<first run>.parquet`` (the logged tracks) then
``parts/part-<first run>.parquet`` (the rows), atomically; ``resume=True``
skips the runs already there, so an interrupted evaluation ends with the same
table as an uninterrupted one. When every run is in,
:func:`geotrack.closedloop.evaluation_report.write_results` writes the
results as one set with a manifest (:class:`geotrack.outputs.OutputFolder`,
the checkpoints carried into it): ``runs.parquet``, ``metrics.json``,
``summary.md``, ``comparison.png`` and ``tracks.geojson``.

The ``oracle`` is labelled as an upper reference everywhere: it knows the
target's future.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np
import pandas as pd

from geotrack.closedloop.config import REFERENCES, STRATEGIES, SimConfig
from geotrack.closedloop.loop import check_mission_memory, simulate
from geotrack.closedloop.metrics import StrategyRun
from geotrack.closedloop.mission import target_motion
from geotrack.closedloop.target import TargetTrack
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.montecarlo.cluster import machine_label, open_client
from geotrack.montecarlo.run import chunk_indices
from geotrack.montecarlo.store import (
    RUN_JSON,
    is_checkpoint,
    is_scratch,
    read_parts,
    write_part,
)
from geotrack.outputs import Inputs, OutputFolder
from geotrack.roads import RoadNetwork
from geotrack.tiled_maps import WorldSource

if TYPE_CHECKING:
    import os

    import geopandas as gpd
    from distributed import Client

    from geotrack.world import World

#: The strategy every other is compared with (paired differences).
BASELINE = "centred"
#: Columns of ``runs.parquet``.
COLUMNS = [
    "run",
    "seed",
    "strategy",
    "reference",
    "status",
    "error",
    "track_digest",
    "track_length_m",
    "fraction_seen",
    "longest_loss_s",
    "n_losses",
    "n_losses_over_30s",
    "mean_loss_s",
    "reacquire_mean_s",
    "reacquire_worst_s",
    "mean_range_m",
    "distance_flown_m",
    "min_clearance_m",
    "n_replans",
    "replan_failures",
    "replan_time_mean_s",
    "replan_time_p95_s",
    "replan_time_max_s",
    "replan_times_s",
]
#: Columns that measure the machine, not the result; left out when comparing runs.
TIMING_COLUMNS = ("replan_time_mean_s", "replan_time_p95_s", "replan_time_max_s", "replan_times_s")
#: Columns of the logged tracks (``parts/tracks-*.parquet``; positions in m, World CRS).
TRACK_COLUMNS = ["run", "strategy", "vehicle", "t", "x", "y", "z"]

_GENERATED: dict[str, World] = {}  # per worker process: the World of the last generated map


@dataclass(frozen=True)
class GeneratedWorld:
    """A map given as a building frame (a generated city), rebuilt on each worker.

    Parameters
    ----------
    frame : GeoDataFrame
        Buildings with ``height_m`` for :meth:`World.from_geodataframe`.
    label : str
        Its name in reports.
    """

    frame: gpd.GeoDataFrame = field(compare=False, hash=False, repr=False)
    label: str
    sha256: str = field(init=False)

    def __post_init__(self) -> None:
        digest = hashlib.sha256(self.frame.to_json(sort_keys=True).encode()).hexdigest()
        object.__setattr__(self, "sha256", digest)

    def to_dict(self) -> dict:
        """JSON-ready description: the label and a digest of the frame."""
        return {"generated": self.label, "sha256": self.sha256}

    def load(self) -> World:
        """The World (built once per process and frame)."""
        from geotrack.world import World

        if self.sha256 not in _GENERATED:
            _GENERATED.clear()
            _GENERATED[self.sha256] = World.from_geodataframe(self.frame)
        return _GENERATED[self.sha256]


def source_dict(source: WorldSource | GeneratedWorld) -> dict:
    """JSON-ready description of a map source (``run.json``, ``metrics.json``)."""
    if isinstance(source, GeneratedWorld):
        return source.to_dict()
    return cast("dict", jsonable(asdict(source)))


@dataclass(frozen=True)
class EvaluationSpec:
    """What a paired evaluation computes (everything that changes its results).

    Parameters
    ----------
    world : WorldSource or GeneratedWorld
        The map.
    start_xy : (float, float)
        Start of the generated target motion (m, World CRS).
    n_runs : int
        Runs ``0 .. n_runs - 1``; run ``i`` uses seed ``seed + i``.
    seed : int
        Seed of run 0.
    strategies : tuple of str
        Strategies flown on every run (:data:`geotrack.closedloop.config.STRATEGIES`).
    plan_config : PlanConfig
        Planner parameters (its ``seed`` is replaced by each run's); with
        ``target_model == "roads"`` the target drives on ``plan_config.roads``.
    sim_config : SimConfig
        Loop parameters (duration, dt, wind, aircraft, start).
    track_file : str or None
        A given target track instead of generated motion (every run flies it).
    track_speed_mps : float or None
        Constant speed along ``track_file`` (m/s).

    Raises
    ------
    InputError
        ``n_runs < 1``, unknown or repeated strategies, or a mission whose logs
        would exceed the memory budget
        (:func:`geotrack.closedloop.loop.check_mission_memory`).
    """

    world: WorldSource | GeneratedWorld
    start_xy: tuple[float, float]
    n_runs: int
    seed: int = 0
    strategies: tuple[str, ...] = STRATEGIES
    plan_config: PlanConfig = field(default_factory=PlanConfig)
    sim_config: SimConfig = field(default_factory=SimConfig)
    track_file: str | None = None
    track_speed_mps: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "strategies", tuple(self.strategies))
        object.__setattr__(self, "start_xy", tuple(float(v) for v in self.start_xy))
        if self.n_runs < 1:
            raise InputError(f"n_runs must be >= 1, got {self.n_runs}", params=("n_runs",))
        bad = [s for s in self.strategies if s not in STRATEGIES]
        if bad or not self.strategies or len(set(self.strategies)) != len(self.strategies):
            raise InputError(
                f"strategies {','.join(self.strategies)} is not a list of distinct "
                f"strategies from {', '.join(STRATEGIES)}",
                params=("strategies",),
            )
        # each run flies one strategy at a time: refuse logs over budget before any work
        check_mission_memory(self.sim_config, self.plan_config.n_uavs, 1)

    def to_dict(self) -> dict:
        """JSON-ready form (``run.json``; the roads by a digest of their graph)."""
        roads = self.plan_config.roads
        digest = None
        if isinstance(roads, RoadNetwork):
            h = hashlib.sha256(np.ascontiguousarray(roads.node_xy).tobytes())
            h.update(np.ascontiguousarray(roads.edges).tobytes())
            digest = h.hexdigest()
        doc = jsonable(
            {
                "world": source_dict(self.world),
                "start_xy": list(self.start_xy),
                "n_runs": self.n_runs,
                "seed": self.seed,
                "strategies": list(self.strategies),
                "plan_config": {**self.plan_config.to_dict(), "roads_sha256": digest},
                "simulation": self.sim_config.to_dict(),
                "track_file": self.track_file,
                "track_speed_mps": self.track_speed_mps,
            }
        )
        return cast("dict", doc)

    def compatible(self, recorded: dict) -> bool:
        """Whether an output folder's ``run.json`` (``recorded``) can be resumed by this spec.

        Parameters
        ----------
        recorded : dict
            A :meth:`to_dict` of an earlier evaluation.

        Returns
        -------
        bool
            True when everything but ``n_runs`` agrees.
        """
        a, b = dict(self.to_dict()), dict(recorded)
        a.pop("n_runs", None)
        b.pop("n_runs", None)
        return a == b


@dataclass
class EvaluationResult:
    """What :func:`evaluate` produced.

    Attributes
    ----------
    table : DataFrame
        ``runs.parquet``: one row per run x strategy (:data:`COLUMNS`).
    metrics : dict
        ``metrics.json``.
    paths : dict of str to Path
        Files written (``runs``, ``metrics``, ``summary``, ``plot``, ``tracks``).
    wall_s : float
        Wall time (s), cluster start included.
    n_computed : int
        Runs computed by this call (the others came from checkpoints).
    """

    table: pd.DataFrame
    metrics: dict
    paths: dict
    wall_s: float
    n_computed: int


def run_part(spec: EvaluationSpec, runs: Sequence[int]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """:func:`fly_runs` on the World of ``spec.world`` (a Dask task: runs on a worker)."""
    return fly_runs(spec.world.load(), spec, runs)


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
            row = {**base, "strategy": name, "reference": name in REFERENCES}
            try:
                run = simulate(world, track, cfg, sim, (name,), progress=progress).runs[name]
            except InputError as exc:
                rows.append({**row, "status": "failed", "error": str(exc)})
                continue
            rows.append({**row, **_run_row(run, sim.dt_s)})
            tracks.append(_track_rows(int(i), run))
    table = pd.DataFrame(rows).reindex(columns=COLUMNS)
    logged = pd.concat(tracks, ignore_index=True) if tracks else pd.DataFrame(columns=TRACK_COLUMNS)
    return table, logged


def _run_row(run: StrategyRun, dt_s: float) -> dict:
    """The result columns of one flown strategy."""
    m = run.metrics(dt_s)
    return {
        "status": "ok",
        "error": "",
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
def final_table(parts: pd.DataFrame, spec: EvaluationSpec) -> pd.DataFrame:
    """``runs.parquet``: the rows of runs ``< n_runs``, by run then in the spec's strategy order.

    Parameters
    ----------
    parts : DataFrame
        Checkpointed rows.
    spec : EvaluationSpec
        The evaluation.

    Returns
    -------
    DataFrame
        Columns :data:`COLUMNS`; the same for an interrupted and resumed
        evaluation as for an uninterrupted one.
    """
    t = parts[parts["run"] < spec.n_runs].copy()
    order = {s: k for k, s in enumerate(spec.strategies)}
    t["_order"] = t["strategy"].map(order)
    t = t.sort_values(["run", "_order"], kind="stable").drop(columns="_order")
    return t.reset_index(drop=True)[COLUMNS]


def check_resume(out: Path, spec: EvaluationSpec, resume: bool) -> set[int]:
    """The runs already checkpointed in ``out`` that this evaluation may reuse.

    Checkpoints of another evaluation are never mixed in or overwritten:
    without ``resume`` any checkpoint is an error, with it the recorded
    evaluation must agree (:meth:`EvaluationSpec.compatible`). Nothing is written.
    """
    run_json = out / RUN_JSON
    parts = read_parts(out, "part", COLUMNS)
    if len(parts):
        if not resume:
            raise InputError(
                f"{out}: already holds evaluation results; pass resume to continue that "
                "evaluation, or another out_dir",
                params=("resume", "out_dir"),
            )
        try:
            recorded = json.loads(run_json.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"{run_json}: not an evaluation description ({exc})") from None
        if not isinstance(recorded, dict) or not spec.compatible(recorded):
            raise InputError(
                f"{run_json}: the recorded evaluation differs from this one; resume needs the "
                "same map, target, strategies, seed and parameters, or another out_dir",
                params=("out_dir",),
            )
    return set(parts["run"].astype(int))


# ---------------------------------------------------------------------- run
def evaluate(
    spec: EvaluationSpec,
    out_dir: str | os.PathLike,
    *,
    client: Client | None = None,
    scheduler: str | None = None,
    n_workers: int | None = None,
    resume: bool = False,
    chunk_size: int = 1,
    retries: int = 2,
    progress: bool | None = None,
    on_part: Callable[[Path], None] | None = None,
    connect_timeout_s: float = 10.0,
    inputs: Inputs | None = None,
    argv: Sequence[str] | None = None,
) -> EvaluationResult:
    """Run the paired evaluation ``spec`` on Dask, checkpointing to ``out_dir``.

    Parameters
    ----------
    spec : EvaluationSpec
        What to compute.
    out_dir : path
        Output folder (``run.json``, ``parts/``, the outputs of the module
        docstring, ``manifest.json``). The checkpoints are written into it as
        runs finish; the results then replace the folder's content as one set.
        Concurrent evaluations into one folder are refused.
    client : distributed.Client, optional
        An existing client (then ``scheduler`` and ``n_workers`` are ignored).
    scheduler : str, optional
        Address of a running scheduler; default: a new
        :func:`geotrack.montecarlo.cluster.local_cluster` of ``n_workers`` processes.
    n_workers : int, optional
        Workers of the local cluster (default: the CPU count).
    resume : bool
        Reuse the checkpoints of an earlier evaluation of the same spec (but
        ``n_runs``); without it an ``out_dir`` holding results is an error.
    chunk_size : int
        Runs per Dask task.
    retries : int
        Dask retries of a task that raised.
    progress : bool, optional
        tqdm bar on stderr; default: when stderr is a terminal.
    on_part : callable, optional
        Called with the path of each part once written.
    connect_timeout_s : float
        How long to try to reach ``scheduler`` (s).
    inputs : mapping of parameter name to path(s), optional
        The input files, which the output folder may never replace.
    argv : sequence of str, optional
        Command line recorded in the manifest (default ``sys.argv``).

    Returns
    -------
    EvaluationResult

    Raises
    ------
    InputError
        ``out_dir`` holds results of another evaluation (or any, without
        ``resume``), or the scheduler is unreachable.
    """
    from distributed import as_completed
    from tqdm import tqdm

    from geotrack.closedloop.evaluation_report import summarise, write_results

    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        folder = stack.enter_context(
            OutputFolder(out_dir, inputs=inputs, keep=is_checkpoint, scratch=is_scratch, argv=argv)
        )
        out = folder.path
        done = check_resume(out, spec, resume)
        todo = [i for i in range(spec.n_runs) if i not in done]
        machine = machine_label(None)
        if todo:
            client = client or open_client(stack, scheduler, n_workers, connect_timeout_s)
            machine = machine_label(len(client.scheduler_info(n_workers=-1)["workers"]) or 1)
            futures = [
                client.submit(run_part, spec, chunk, retries=retries, pure=False)
                for chunk in chunk_indices(todo, max(1, int(chunk_size)))
            ]
            bar = stack.enter_context(
                tqdm(
                    total=len(todo),
                    desc="evaluating",
                    unit="run",
                    file=sys.stderr,
                    disable=not (sys.stderr.isatty() if progress is None else progress),
                )
            )
            seen: dict[str, list[float]] = {}
            for future in as_completed(futures):
                rows, tracks = future.result()
                first = int(rows["run"].min())
                write_part(out, spec, tracks, f"tracks-{first:07d}")
                path = write_part(out, spec, rows, f"part-{first:07d}")
                if on_part is not None:
                    on_part(path)
                for s, v in zip(rows["strategy"], rows["fraction_seen"], strict=True):
                    seen.setdefault(s, []).append(v)
                bar.update(int(rows["run"].nunique()))
                bar.set_postfix_str(
                    " ".join(f"{s} {np.nanmean(v):.2f}" for s, v in seen.items()), refresh=False
                )
        table = final_table(read_parts(out, "part", COLUMNS), spec)
        metrics = summarise(table, spec)
        metrics["wall_s"] = time.perf_counter() - t0
        metrics["machine"] = machine
        tracks = read_parts(out, "tracks", TRACK_COLUMNS)
        paths = write_results(table, tracks, metrics, spec, folder)
    return EvaluationResult(table, metrics, paths, metrics["wall_s"], len(todo))


def jsonable(obj: object) -> object:
    """Tuples as lists, numpy scalars as Python numbers, NaN as None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
