"""Paired closed-loop evaluation on Dask: N target motions x every strategy, with CIs.

An :class:`EvaluationSpec` fixes everything a result depends on: the map (a
:class:`WorldSource`, rebuilt on each worker — Open3D scenes do not pickle),
the target's start, the planner and loop parameters, the strategies and the
run seed. Run ``i`` draws one target motion from seed ``seed + i`` (free walk,
road drive or the given track, :func:`geotrack.target.target_motion`) and flies
**every** strategy on it (:func:`geotrack.simulate.simulate`; the planners'
seed is ``seed + i`` too), so the strategies are compared run by run: paired.

:func:`evaluate` submits one Dask task per chunk of runs (:func:`run_part`)
— on a new :func:`geotrack.montecarlo.local_cluster` by default, or on an
existing scheduler — and checkpoints each finished chunk as
``DIR/parts/part-<first run>.parquet`` (rows) beside ``tracks-<first
run>.parquet`` (the logged tracks), written atomically; ``resume=True`` skips
the runs already there, so an interrupted evaluation ends with the same table
as an uninterrupted one. When every run is in it writes

- ``runs.parquet``: one row per run x strategy (:data:`COLUMNS`);
- ``metrics.json``: per strategy the mean fraction of time seen with its 95 %
  confidence interval and the paired difference against ``centred`` with its
  interval (:mod:`geotrack.stats`: Student t on the per-run values / paired
  differences), the other metrics' means, the pooled replan-time distribution,
  and the share of the ``centred`` -> ``oracle`` gap that ``horizon`` closes;
- ``summary.md`` (the table), ``comparison.png`` (distributions and paired
  differences) and ``tracks.geojson`` (every vehicle, strategy and run, with a
  ``run`` property).

The ``oracle`` is labelled as an upper reference everywhere: it knows the
target's future.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from geotrack.atomic import atomic_path, write_json, write_text
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.simulate import COLOURS, STRATEGIES, SimConfig, StrategyRun, simulate
from geotrack.stats import CI_METHOD, mean_interval, paired_difference
from geotrack.strategies import REFERENCES
from geotrack.target import TargetTrack, target_motion

if TYPE_CHECKING:
    import geopandas as gpd
    from distributed import Client
    from matplotlib.figure import Figure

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
#: Per-run metrics whose mean metrics.json and summary.md report beside the fraction seen.
MEAN_METRICS = (
    "longest_loss_s",
    "n_losses",
    "n_losses_over_30s",
    "reacquire_mean_s",
    "reacquire_worst_s",
    "mean_range_m",
    "distance_flown_m",
    "replan_failures",
)
TRACK_COLUMNS = ["run", "strategy", "vehicle", "t", "x", "y", "z"]
LEVEL = 0.95

_WORLDS: dict[str, World] = {}  # per worker process: the World of the last source used


@dataclass(frozen=True)
class WorldSource:
    """How to build the World on a worker: files (and loader options) or a building frame.

    Parameters
    ----------
    buildings, dem : str or None
        Files for :meth:`World.from_files`.
    options : tuple of (str, value)
        Its keyword options (``bbox``, ``crs``, ``default_height``, ...).
    frame : GeoDataFrame or None
        Buildings with ``height_m`` for :meth:`World.from_geodataframe`
        (generated maps), instead of files.
    label : str
        Name of a generated map (reports).
    """

    buildings: str | None = None
    dem: str | None = None
    options: tuple[tuple[str, object], ...] = ()
    frame: gpd.GeoDataFrame | None = field(default=None, compare=False, hash=False)
    label: str = ""

    @classmethod
    def files(
        cls, buildings: str | os.PathLike | None = None, dem: str | os.PathLike | None = None, **o
    ) -> WorldSource:
        """The World of :meth:`World.from_files(buildings, dem, **o) <World.from_files>`."""
        return cls(
            None if buildings is None else str(Path(buildings).resolve()),
            None if dem is None else str(Path(dem).resolve()),
            tuple(sorted(o.items())),
        )

    @classmethod
    def geodataframe(cls, frame: gpd.GeoDataFrame, label: str) -> WorldSource:
        """The World of :meth:`World.from_geodataframe(frame) <World.from_geodataframe>`."""
        return cls(frame=frame, label=label)

    def to_dict(self) -> dict:
        """JSON-ready description (a generated map by its label and a digest of its frame)."""
        if self.frame is not None:
            digest = hashlib.sha256(self.frame.to_json(sort_keys=True).encode()).hexdigest()
            return {"generated": self.label, "sha256": digest}
        return {"buildings": self.buildings, "dem": self.dem, "options": _jsonable(self.options)}

    @property
    def key(self) -> str:
        """A digest of :meth:`to_dict` (the workers' World cache key)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()

    def build(self) -> World:
        """Build the World (cached per process: a worker builds each map once)."""
        from geotrack.world import World

        key = self.key
        if key not in _WORLDS:
            _WORLDS.clear()
            if self.frame is not None:
                _WORLDS[key] = World.from_geodataframe(self.frame)
            else:
                _WORLDS[key] = World.from_files(self.buildings, self.dem, **dict(self.options))
        return _WORLDS[key]


@dataclass(frozen=True)
class EvaluationSpec:
    """What a paired evaluation computes (everything that changes its results).

    Parameters
    ----------
    world : WorldSource
        The map.
    start_xy : (float, float)
        Start of the generated target motion (m, World CRS).
    n_runs : int
        Runs ``0 .. n_runs - 1``; run ``i`` uses seed ``seed + i``.
    seed : int
        Seed of run 0.
    strategies : tuple of str
        Strategies flown on every run (:data:`geotrack.simulate.STRATEGIES`).
    plan_config : PlanConfig
        Planner parameters (its ``seed`` is replaced by each run's); with
        ``target_model == "roads"`` the target drives on ``plan_config.roads``.
    sim_config : SimConfig
        Loop parameters (duration, dt, wind, aircraft, start).
    track_file : str or None
        A given target track instead of generated motion (every run flies it).
    track_speed_mps : float or None
        Constant speed along ``track_file`` (m/s).
    """

    world: WorldSource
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
            raise InputError(f"simulate: --runs must be >= 1, got {self.n_runs}")
        bad = [s for s in self.strategies if s not in STRATEGIES]
        if bad or not self.strategies or len(set(self.strategies)) != len(self.strategies):
            raise InputError(
                f"simulate: --strategies {','.join(self.strategies)} is not a list of distinct "
                f"strategies from {', '.join(STRATEGIES)}"
            )

    def to_dict(self) -> dict:
        """JSON-ready form (``run.json``; the roads by a digest of their graph)."""
        roads = self.plan_config.roads
        digest = None
        if roads is not None and hasattr(roads, "node_xy"):
            h = hashlib.sha256(np.ascontiguousarray(roads.node_xy).tobytes())
            h.update(np.ascontiguousarray(roads.edges).tobytes())
            digest = h.hexdigest()
        return _jsonable(
            {
                "world": self.world.to_dict(),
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
    """Fly every strategy on the target motion of each run of ``runs`` (runs on a worker).

    Parameters
    ----------
    spec : EvaluationSpec
        The evaluation.
    runs : sequence of int
        Run indices.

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
    world = spec.world.build()
    sim = spec.sim_config
    rows, tracks = [], []
    for i in runs:
        seed = spec.seed + int(i)
        cfg = spec.plan_config.replace(seed=seed)
        track = target_motion(
            world,
            np.asarray(spec.start_xy),
            sim.duration_s,
            cfg,
            np.random.default_rng(seed),
            roads=cfg.roads if cfg.target_model == "roads" else None,
            track_file=None if spec.track_file is None else Path(spec.track_file),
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
                run = simulate(world, track, cfg, sim, (name,)).runs[name]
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
def read_parts(out_dir: str | os.PathLike, kind: str = "part") -> pd.DataFrame:
    """Every checkpointed table of one kind under ``out_dir/parts``.

    Parameters
    ----------
    out_dir : path
        An evaluation's output folder.
    kind : {"part", "tracks"}
        Rows (``part-*.parquet``) or tracks (``tracks-*.parquet``); temporary,
        dot-named files of an interrupted write are ignored.

    Returns
    -------
    DataFrame
        Empty with the kind's columns when there is none.
    """
    files = sorted((Path(out_dir) / "parts").glob(f"{kind}-*.parquet"))
    if not files:
        return pd.DataFrame(columns=COLUMNS if kind == "part" else TRACK_COLUMNS)
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)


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


def _prepare_out(out: Path, spec: EvaluationSpec, resume: bool) -> set[int]:
    """Create ``out``, record ``run.json``; the runs already checkpointed."""
    run_json = out / "run.json"
    parts = read_parts(out)
    if len(parts):
        if not resume:
            raise InputError(
                f"{out}: already holds evaluation results; pass --resume or a new --out"
            )
        try:
            recorded = json.loads(run_json.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"{run_json}: not an evaluation description ({exc})") from None
        if not isinstance(recorded, dict) or not spec.compatible(recorded):
            raise InputError(
                f"{run_json}: the recorded evaluation differs from this one; resume needs the "
                "same map, target, strategies, seed and parameters"
            )
    out.mkdir(parents=True, exist_ok=True)
    write_json(run_json, spec.to_dict())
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
) -> EvaluationResult:
    """Run the paired evaluation ``spec`` on Dask, checkpointing to ``out_dir``.

    Parameters
    ----------
    spec : EvaluationSpec
        What to compute.
    out_dir : path
        Output folder (``run.json``, ``parts/``, the outputs of the module docstring).
    client : distributed.Client, optional
        An existing client (then ``scheduler`` and ``n_workers`` are ignored).
    scheduler : str, optional
        Address of a running scheduler; default: a new
        :func:`geotrack.montecarlo.local_cluster` of ``n_workers`` processes.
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

    from geotrack.montecarlo import _open_client, chunk_indices

    t0 = time.perf_counter()
    out = Path(out_dir)
    done = _prepare_out(out, spec, resume)
    todo = [i for i in range(spec.n_runs) if i not in done]
    with contextlib.ExitStack() as stack:
        if todo:
            client = client or _open_client(stack, scheduler, n_workers, connect_timeout_s)
            futures = [
                client.submit(run_part, spec, chunk, retries=retries, pure=False)
                for chunk in chunk_indices(todo, max(1, int(chunk_size)))
            ]
            bar = stack.enter_context(
                tqdm(
                    total=len(todo),
                    unit="run",
                    file=sys.stderr,
                    disable=not (sys.stderr.isatty() if progress is None else progress),
                )
            )
            seen: dict[str, list[float]] = {}
            for future in as_completed(futures):
                rows, tracks = future.result()
                first = int(rows["run"].min())
                with atomic_path(out / "parts" / f"tracks-{first:07d}.parquet") as tmp:
                    tracks.to_parquet(tmp, index=False)
                path = out / "parts" / f"part-{first:07d}.parquet"
                with atomic_path(path) as tmp:
                    rows.to_parquet(tmp, index=False)
                if on_part is not None:
                    on_part(path)
                for s, v in zip(rows["strategy"], rows["fraction_seen"], strict=True):
                    seen.setdefault(s, []).append(v)
                bar.update(int(rows["run"].nunique()))
                bar.set_postfix_str(
                    " ".join(f"{s} {np.nanmean(v):.2f}" for s, v in seen.items()), refresh=False
                )
    table = final_table(read_parts(out), spec)
    metrics = summarise(table, spec)
    wall = time.perf_counter() - t0
    metrics["wall_s"] = wall
    paths = write_results(table, read_parts(out, "tracks"), metrics, spec, out)
    return EvaluationResult(table, metrics, paths, wall, len(todo))


# ---------------------------------------------------------------------- statistics
def summarise(table: pd.DataFrame, spec: EvaluationSpec) -> dict:
    """The ``metrics.json`` document of a run table.

    Only *complete* runs (every strategy flown without failure) enter the
    statistics, so every strategy is averaged over the same target motions.

    Parameters
    ----------
    table : DataFrame
        :func:`final_table` output.
    spec : EvaluationSpec
        The evaluation.

    Returns
    -------
    dict
        ``ci_method``, ``level``, ``n_runs``, ``n_complete``, ``failed`` (rows
        that failed: run, strategy, error), ``strategies`` (per strategy:
        ``reference``, ``fraction_seen`` (mean, CI, sd, n), ``vs_centred``
        (paired difference and CI; absent for ``centred``), the means of
        :data:`MEAN_METRICS`, ``replan_time_s`` (mean, p50, p95, max over
        every replan), ``horizon_gap_closed`` (the share of the centred ->
        oracle gap in mean fraction seen that horizon closes, when all three
        were flown), ``evaluation`` (the spec).
    """
    ok = table[table["status"] == "ok"]
    per_run = ok.groupby("run")["strategy"].nunique()
    complete = sorted(per_run.index[per_run == len(spec.strategies)].astype(int))
    good = ok[ok["run"].isin(complete)]
    wide = good.pivot(index="run", columns="strategy", values="fraction_seen")
    doc: dict = {
        "ci_method": CI_METHOD,
        "level": LEVEL,
        "n_runs": spec.n_runs,
        "n_complete": len(complete),
        "failed": [
            {"run": int(r.run), "strategy": r.strategy, "error": r.error}
            for r in table[table["status"] != "ok"].itertuples()
        ],
        "strategies": {},
    }
    for name in spec.strategies:
        g = good[good["strategy"] == name]
        entry: dict = {
            "reference": name in REFERENCES,
            "fraction_seen": mean_interval(g["fraction_seen"], LEVEL).to_dict(),
        }
        if name != BASELINE and BASELINE in wide:
            d = paired_difference(wide[name], wide[BASELINE], LEVEL)
            entry["vs_centred"] = d.to_dict()
        for col in MEAN_METRICS:
            entry[col] = float(g[col].mean()) if len(g) else None
        times = np.concatenate([np.asarray(t, float) for t in g["replan_times_s"]] or [[]])
        entry["replan_time_s"] = {
            k: (float(f(times)) if len(times) else None)
            for k, f in (
                ("mean", np.mean),
                ("p50", lambda v: np.percentile(v, 50)),
                ("p95", lambda v: np.percentile(v, 95)),
                ("max", np.max),
            )
        }
        doc["strategies"][name] = entry
    if {"centred", "horizon", "oracle"} <= set(wide) and len(wide):
        c, h, o = (float(wide[s].mean()) for s in ("centred", "horizon", "oracle"))
        doc["horizon_gap_closed"] = (h - c) / (o - c) if o != c else None
    doc["evaluation"] = spec.to_dict()
    return _jsonable(doc)


# ---------------------------------------------------------------------- outputs
def summary_markdown(metrics: dict) -> str:
    """The text of ``summary.md``: one row per strategy, the CI method and the gap closed.

    Parameters
    ----------
    metrics : dict
        :func:`summarise` output.

    Returns
    -------
    str
        Markdown.
    """
    ev = metrics["evaluation"]

    def ci(d: dict | None, fmt: str = ".3f", signed: bool = False) -> str:
        if not d or d.get("mean") is None:
            return "–"
        f = ("+" if signed else "") + fmt
        if d.get("ci_low") is None:
            return format(d["mean"], f)
        return f"{d['mean']:{f}} [{d['ci_low']:{f}}, {d['ci_high']:{f}}]"

    def num(v: float | None, fmt: str) -> str:
        return "–" if v is None else format(v, fmt)

    level = round(100 * metrics["level"])
    lines = [
        f"# Closed-loop evaluation: {metrics['n_complete']} paired runs",
        "",
        f"{metrics['n_complete']} of {metrics['n_runs']} runs complete (seeds {ev['seed']} .. "
        f"{ev['seed'] + ev['n_runs'] - 1}), {ev['plan_config']['n_uavs']} UAV(s), "
        f"{ev['simulation']['duration_s']:g} s each, sensor range "
        + (
            f"{ev['plan_config']['max_range_m']:g} m"
            if ev["plan_config"]["max_range_m"]
            else "unlimited"
        )
        + f"; wall time {metrics.get('wall_s', float('nan')):.0f} s.",
        "",
        f"| strategy | fraction of time seen ({level} % CI) | paired difference vs centred "
        f"({level} % CI) | longest loss (s) | losses > 30 s | re-acquire mean / worst (s) "
        "| mean range (m) | replan p50 / p95 (ms) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, s in metrics["strategies"].items():
        label = f"{name} (upper reference, not flyable)" if s["reference"] else name
        rt = s["replan_time_s"]
        p50 = num(None if rt["p50"] is None else 1000 * rt["p50"], ".0f")
        p95 = num(None if rt["p95"] is None else 1000 * rt["p95"], ".0f")
        lines.append(
            f"| {label} | {ci(s['fraction_seen'])} | {ci(s.get('vs_centred'), signed=True)} "
            f"| {num(s['longest_loss_s'], '.1f')} | {num(s['n_losses_over_30s'], '.2f')} "
            f"| {num(s['reacquire_mean_s'], '.1f')} / {num(s['reacquire_worst_s'], '.1f')} "
            f"| {num(s['mean_range_m'], '.0f')} | {p50} / {p95} |"
        )
    lines += ["", f"Intervals: {metrics['ci_method']}, {level} %."]
    if metrics.get("horizon_gap_closed") is not None:
        lines.append(
            f"horizon closes {100 * metrics['horizon_gap_closed']:.0f} % of the gap between "
            "centred and the oracle (mean fraction of time seen)."
        )
    if metrics["failed"]:
        lines.append(f"{len(metrics['failed'])} strategy runs failed (left out with their runs).")
    return "\n".join(lines) + "\n"


def plot_comparison(table: pd.DataFrame, metrics: dict) -> Figure:
    """Per-strategy distributions of the fraction seen, and the paired differences vs centred.

    Parameters
    ----------
    table : DataFrame
        ``runs.parquet`` rows.
    metrics : dict
        :func:`summarise` output (means and intervals).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    names = list(metrics["strategies"])
    ok = table[table["status"] == "ok"]
    wide = ok.pivot(index="run", columns="strategy", values="fraction_seen").reindex(columns=names)
    wide = wide.dropna()
    fig = Figure(figsize=(12, 4.8), layout="constrained")
    ax_d, ax_p = fig.subplots(1, 2)
    jitter = np.random.default_rng(0).uniform(-0.12, 0.12, len(wide))
    for k, name in enumerate(names):
        v = 100 * wide[name].to_numpy()
        ax_d.boxplot(v, positions=[k], widths=0.5, showfliers=False)
        ax_d.plot(k + jitter, v, "o", ms=3, alpha=0.6, color=COLOURS.get(name, "k"))
    ax_d.set_xticks(range(len(names)), [_short(n, metrics) for n in names], fontsize=8)
    ax_d.set_ylabel("time seen by >= 1 UAV (%)")
    ax_d.set_title(f"fraction of time seen, {len(wide)} paired runs", fontsize=10)
    others = [n for n in names if n != BASELINE and "vs_centred" in metrics["strategies"][n]]
    for k, name in enumerate(others):
        d = 100 * (wide[name] - wide[BASELINE]).to_numpy()
        ax_p.plot(k + jitter, d, "o", ms=3, alpha=0.5, color=COLOURS.get(name, "k"))
        iv = metrics["strategies"][name]["vs_centred"]
        if iv["ci_low"] is not None:
            lo, hi = 100 * iv["ci_low"], 100 * iv["ci_high"]
            ax_p.errorbar(
                k + 0.3, 100 * iv["mean"], yerr=[[100 * iv["mean"] - lo], [hi - 100 * iv["mean"]]],
                fmt="s", color="k", capsize=4,
            )  # fmt: skip
    ax_p.axhline(0.0, color="0.5", lw=0.8)
    ax_p.set_xticks(range(len(others)), [_short(n, metrics) for n in others], fontsize=8)
    ax_p.set_ylabel("minus centred, same run (percentage points)")
    ax_p.set_title(
        f"paired differences; mean and {round(100 * metrics['level'])} % CI (black)", fontsize=10
    )
    return fig


def _short(name: str, metrics: dict) -> str:
    """Axis label: the strategy, marked when it is a reference."""
    return f"{name}\n(reference)" if metrics["strategies"][name]["reference"] else name


def tracks_geojson(tracks: pd.DataFrame, world: World, runs: Sequence[int]) -> dict:
    """GeoJSON FeatureCollection (EPSG:4326) of every vehicle per run and strategy.

    Parameters
    ----------
    tracks : DataFrame
        :data:`TRACK_COLUMNS` rows (m, World CRS).
    world : World
        Gives the lon/lat conversion.
    runs : sequence of int
        The runs to include.

    Returns
    -------
    dict
        One 3-D LineString (lon, lat in degrees with 8 decimals, z AMSL in m
        with 2) per run, strategy and vehicle, properties ``run``,
        ``strategy``, ``vehicle`` and ``times_s``.
    """
    t = tracks[tracks["run"].isin(list(runs))]
    lon, lat = world.to_lonlat(t["x"].to_numpy(float), t["y"].to_numpy(float))
    t = t.assign(lon=np.round(lon, 8), lat=np.round(lat, 8), z=np.round(t["z"].to_numpy(float), 2))
    feats = []
    for (run, strategy, vehicle), g in t.groupby(["run", "strategy", "vehicle"], sort=True):
        g = g.sort_values("t")
        feats.append(
            {
                "type": "Feature",
                "geometry": {
                    "type": "LineString",
                    "coordinates": g[["lon", "lat", "z"]].to_numpy().tolist(),
                },
                "properties": {
                    "run": int(run),
                    "strategy": strategy,
                    "vehicle": vehicle,
                    "times_s": [round(float(x), 3) for x in g["t"]],
                },
            }
        )
    return {"type": "FeatureCollection", "features": feats}


def write_results(
    table: pd.DataFrame,
    tracks: pd.DataFrame,
    metrics: dict,
    spec: EvaluationSpec,
    out_dir: str | os.PathLike,
) -> dict[str, Path]:
    """Write the evaluation's outputs, each atomically.

    Parameters
    ----------
    table : DataFrame
        :func:`final_table` output.
    tracks : DataFrame
        Checkpointed tracks.
    metrics : dict
        :func:`summarise` output.
    spec : EvaluationSpec
        The evaluation (its World gives lon/lat).
    out_dir : path
        Output folder.

    Returns
    -------
    dict of str to Path
        ``runs``, ``metrics``, ``summary``, ``plot``, ``tracks``.
    """
    out = Path(out_dir)
    paths = {
        "runs": out / "runs.parquet",
        "metrics": out / "metrics.json",
        "summary": out / "summary.md",
        "plot": out / "comparison.png",
        "tracks": out / "tracks.geojson",
    }
    with atomic_path(paths["runs"]) as tmp:
        table.to_parquet(tmp, index=False)
    write_json(paths["metrics"], metrics)
    write_text(paths["summary"], summary_markdown(metrics))
    with atomic_path(paths["plot"]) as tmp:
        plot_comparison(table, metrics).savefig(tmp, dpi=110)
    doc = tracks_geojson(tracks, spec.world.build(), range(spec.n_runs))
    write_json(paths["tracks"], doc)
    return paths


def _jsonable(obj: object) -> object:
    """Tuples as lists, numpy scalars as Python numbers, NaN as None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
