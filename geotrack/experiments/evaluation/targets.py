"""The paired closed-loop evaluation after several targets, on Dask: per-target and fleet figures.

A :class:`TargetsEvaluationSpec` fixes what the results depend on, as the
single-target :class:`~geotrack.experiments.evaluation.spec.EvaluationSpec`:
the map, the first target's start, ``K``, the planner and loop parameters, the
strategies (``split``, the baseline, first) and the run seed. Run ``i`` draws
``K`` walks that start together from seed ``seed + i``
(:func:`~geotrack.closedloop.targets_mission.target_walks`; a start no walk can
leave draws again, up to :data:`ATTEMPTS` times), or flies the tracks of a file
(the same every run; the planners' seed and the foliage still follow the
run), and flies **every** strategy on them
(:func:`~geotrack.closedloop.several_targets.run_targets`): paired.

:func:`evaluate_targets` runs the chunks of runs with the batch runner
(:func:`~geotrack.batch.runner.run_batch`, one Dask task per chunk,
checkpointed as ``parts/part-<first run>.parquet``, resumable), then writes
``runs.parquet`` (:data:`TARGET_COLUMNS`: one row per run and strategy),
``metrics.json`` (:func:`summarise_targets`: per strategy the mean, the
minimum over the targets and the all-seen fraction with 95 % CIs, each one's
paired difference from ``split`` with its CI, per-target means by target
number, regroupings per minute) and ``summary.md``, with ``run.json``, as one
output set.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, cast

import numpy as np
import pandas as pd

from geotrack.batch.checkpoints import (
    RUN_JSON,
    Checkpoints,
    final_table,
    is_checkpoint,
    is_scratch,
)
from geotrack.batch.runner import Batch, BatchOptions, run_batch
from geotrack.closedloop.config import REFERENCES, SimConfig
from geotrack.closedloop.loop import check_mission_memory
from geotrack.closedloop.several_targets import run_targets
from geotrack.closedloop.targets_mission import read_target_tracks, target_strategies, target_walks
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.experiments.evaluation.report import LEVEL, complete_runs
from geotrack.experiments.evaluation.runs import strategy_row
from geotrack.experiments.evaluation.spec import (
    RUN_COLUMNS,
    GeneratedWorld,
    load_world,
    resume_conflict,
    settle_runs,
    source_dict,
)
from geotrack.experiments.stats import mean_interval, paired_difference
from geotrack.io.roads import RoadNetwork
from geotrack.outputs import Inputs, OutputFolder, Writer, output_folder
from geotrack.outputs.atomic import jsonable, write_json, write_text
from geotrack.planner.fleet_result import Objective
from geotrack.world.source import WorldSource

if TYPE_CHECKING:
    import os

    from typing_extensions import Unpack

    from geotrack.world import World

#: The strategy every other is compared with.
BASELINE = "split"
#: Draws of a run's walks before it is given up (a start no walk can leave).
ATTEMPTS = 20
#: The fleet figures, with their columns.
FIGURES = {
    "mean": "mean_fraction_seen",
    "min": "min_fraction_seen",
    "all_seen": "all_seen_fraction",
}
#: Columns of ``runs.parquet`` (per-target values as lists in target order).
TARGET_COLUMNS = [
    *RUN_COLUMNS,
    "apart_end_m",
    "mean_fraction_seen",
    "min_fraction_seen",
    "all_seen_fraction",
    "fraction_seen",
    "longest_loss_s",
    "regroupings",
    "regroupings_per_min",
    "closest_approach_m",
    "time_below_separation_s",
    "replan_failures",
    "replan_time_mean_s",
]
FILES = {"runs": "runs.parquet", "metrics": "metrics.json", "summary": "summary.md"}


@dataclass(frozen=True)
class TargetsEvaluationSpec:
    """What a several-target paired evaluation computes.

    Parameters
    ----------
    world : WorldSource or GeneratedWorld
        The map.
    start_xy : (float, float)
        The first target's start (m, World CRS); the others start beside it.
    n_targets : int
        ``K`` (ignored with ``track_file``: the file's tracks).
    n_runs : int
        Runs ``0 .. n_runs - 1``; run ``i`` uses seed ``seed + i``.
    seed : int
        Seed of run 0.
    strategies : tuple of str
        Flown on every run, ``split`` first (added when missing).
    plan_config, sim_config
        Planner and loop parameters (``plan_config.seed`` is replaced by each run's).
    objective : {"mean", "min"}
        ``assign``'s objective.
    track_file, track_speed_mps
        The targets' tracks instead of generated walks (every run flies them).

    Raises
    ------
    InputError
        ``n_runs < 1``, ``n_targets < 1``, unknown strategies, logs over the memory budget.
    """

    world: WorldSource | GeneratedWorld
    start_xy: tuple[float, float]
    n_targets: int
    n_runs: int
    seed: int = 0
    strategies: tuple[str, ...] = ("split", "horizon")
    plan_config: PlanConfig = field(default_factory=PlanConfig)
    sim_config: SimConfig = field(default_factory=SimConfig)
    objective: Objective = "mean"
    track_file: str | None = None
    track_speed_mps: float | None = None

    def __post_init__(self) -> None:
        settle_runs(self, target_strategies(self.strategies))
        if self.n_targets < 1:
            raise InputError(f"n_targets must be >= 1, got {self.n_targets}")
        check_mission_memory(self.sim_config, self.plan_config.n_uavs * self.n_targets, 1)

    def to_dict(self) -> dict:
        """JSON-ready form (``run.json``)."""
        return cast(
            "dict",
            jsonable(
                {
                    "kind": "several-targets",
                    "world": source_dict(self.world),
                    "start_xy": list(self.start_xy),
                    "n_targets": self.n_targets,
                    "n_runs": self.n_runs,
                    "seed": self.seed,
                    "strategies": list(self.strategies),
                    "objective": self.objective,
                    "plan_config": self.plan_config.to_dict(),
                    "simulation": self.sim_config.to_dict(),
                    "track_file": self.track_file,
                    "track_speed_mps": self.track_speed_mps,
                }
            ),
        )

    def resume_conflict(self, recorded: object, name: str) -> InputError | None:
        """None when ``recorded`` (``run.json``) differs from this spec in ``n_runs`` only."""
        return resume_conflict(self.to_dict(), recorded, name, "targets")


def run_walks(world: World, spec: TargetsEvaluationSpec, seed: int, config: PlanConfig) -> list:
    """The targets' motions of the run of ``seed`` (module docstring)."""
    if spec.track_file is not None:
        return read_target_tracks(world, spec.track_file, spec.track_speed_mps)[1]
    roads = config.roads if isinstance(config.roads, RoadNetwork) else None
    for attempt in range(ATTEMPTS):
        try:
            return target_walks(
                world, np.asarray(spec.start_xy), spec.n_targets, spec.sim_config.duration_s,
                config, seed, roads=roads, attempt=attempt,
            )  # fmt: skip
        except InputError:
            continue
    raise InputError(f"seed {seed}: no draw of {spec.n_targets} walks leaves the start")


def fly_target_runs(world: World, spec: TargetsEvaluationSpec, runs: Sequence[int]) -> pd.DataFrame:
    """Every strategy on the targets of each run of ``runs``, in this process.

    Returns
    -------
    DataFrame
        :data:`TARGET_COLUMNS`, one row per run and strategy; a run the loop refuses gets
        ``status == "failed"`` and the message in ``error``.
    """
    sim = spec.sim_config
    rows = []
    for i in runs:
        seed = spec.seed + int(i)
        cfg = spec.plan_config.replace(seed=seed)
        tracks = run_walks(world, spec, seed, cfg)
        end = np.array([t.position(sim.duration_s) for t in tracks])
        apart = float(np.max(np.hypot(*(end[:, None] - end[None]).transpose(2, 0, 1))))
        base = {"run": int(i), "seed": seed, "apart_end_m": apart}
        for name in spec.strategies:
            try:
                run = run_targets(world, tracks, name, cfg, sim, objective=spec.objective)
            except InputError as exc:
                rows.append(strategy_row(base, name, exc))
                continue
            result = {
                "mean_fraction_seen": run.mean_fraction,
                "min_fraction_seen": run.min_fraction,
                "all_seen_fraction": run.all_seen_fraction,
                "fraction_seen": run.fractions.tolist(),
                "longest_loss_s": run.longest_loss_s.tolist(),
                "regroupings": run.reassignments,
                "regroupings_per_min": run.reassignments / (sim.duration_s / 60.0),
                "closest_approach_m": run.closest_approach_m,
                "time_below_separation_s": run.time_below_separation_s,
                "replan_failures": run.replan_failures,
                "replan_time_mean_s": float(run.plan_time_s.mean()),
            }
            rows.append(strategy_row(base, name, result))
    return pd.DataFrame(rows).reindex(columns=TARGET_COLUMNS)


def run_targets_part(spec: TargetsEvaluationSpec, runs: Sequence[int]) -> pd.DataFrame:
    """:func:`fly_target_runs` on the World of ``spec.world`` (a Dask task)."""
    return fly_target_runs(load_world(spec.world), spec, runs)


def summarise_targets(table: pd.DataFrame, spec: TargetsEvaluationSpec) -> dict:
    """The ``metrics.json`` document: complete runs only (every strategy flown).

    Returns
    -------
    dict
        ``ci_method``, ``level``, ``n_runs``, ``n_complete``, ``failed``; per strategy
        (``strategies``): ``reference``, for each of :data:`FIGURES` its mean with CI
        and (but for ``split``) ``vs_split``, the paired difference with its CI; the
        per-target mean fraction seen and longest loss (by target number), the mean
        regroupings per minute; ``evaluation`` (the spec).
    """
    good, doc = complete_runs(table, len(spec.strategies), spec.n_runs)
    doc["apart_end_m_median"] = float(good["apart_end_m"].median()) if len(good) else None
    for name in spec.strategies:
        g = good[good["strategy"] == name].sort_values("run")
        entry: dict = {"reference": name in REFERENCES}
        for fig, col in FIGURES.items():
            entry[fig] = mean_interval(g[col].to_numpy(float), LEVEL).to_dict()
            if name != BASELINE:
                base = good[good["strategy"] == BASELINE].sort_values("run")
                d = paired_difference(g[col].to_numpy(float), base[col].to_numpy(float), LEVEL)
                entry[f"{fig}_vs_split"] = d.to_dict()
        if len(g):
            entry["per_target_fraction_seen"] = np.mean(
                np.stack(g["fraction_seen"]), axis=0
            ).tolist()
            entry["per_target_longest_loss_s"] = np.mean(
                np.stack(g["longest_loss_s"]), axis=0
            ).tolist()
        entry["regroupings_per_min"] = float(g["regroupings_per_min"].mean()) if len(g) else None
        entry["closest_approach_m_min"] = float(g["closest_approach_m"].min()) if len(g) else None
        entry["time_below_separation_s_mean"] = (
            float(g["time_below_separation_s"].mean()) if len(g) else None
        )
        doc["strategies"][name] = entry
    doc["evaluation"] = spec.to_dict()
    return cast("dict", jsonable(doc))


def targets_summary_markdown(metrics: dict) -> str:
    """``summary.md``: each strategy's fleet figures with CIs and its differences from split."""
    ev = metrics["evaluation"]
    lines = [
        f"# Several targets: {ev['n_targets']} targets, {ev['plan_config']['n_uavs']} UAVs, "
        f"{ev['simulation']['duration_s']:g} s, {metrics['n_complete']} of "
        f"{metrics['n_runs']} runs complete",
        "",
        "| strategy | mean seen | vs split (95 % CI) | min seen | vs split (95 % CI) | "
        "all seen | regroupings/min | closest (m) | below separation (s) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def vs(d: dict | None) -> str:
        if not d or d.get("mean") is None:
            return "-"
        low, high = d.get("ci_low"), d.get("ci_high")
        ci = "" if low is None or high is None else f" ({low:+.3f} .. {high:+.3f})"
        return f"{d['mean']:+.3f}{ci}"

    def mean(d: dict) -> str:
        return "-" if d.get("mean") is None else f"{d['mean']:.3f}"

    def num(v: float | None, fmt: str) -> str:
        return "-" if v is None or not np.isfinite(v) else format(v, fmt)

    for name, e in metrics["strategies"].items():
        label = f"{name} (reference)" if e["reference"] else name
        rpm = e["regroupings_per_min"]
        lines.append(
            f"| {label} | {mean(e['mean'])} | {vs(e.get('mean_vs_split'))} | {mean(e['min'])} | "
            f"{vs(e.get('min_vs_split'))} | {mean(e['all_seen'])} | "
            f"{'-' if rpm is None else f'{rpm:.2f}'} | "
            f"{num(e.get('closest_approach_m_min'), '.1f')} | "
            f"{num(e.get('time_below_separation_s_mean'), '.1f')} |"
        )
    lines += ["", f"Confidence intervals: {metrics['ci_method']}."]
    return "\n".join(lines) + "\n"


@dataclass
class TargetsEvaluationResult:
    """What :func:`evaluate_targets` produced: the table, ``metrics.json``, the files."""

    table: pd.DataFrame
    metrics: dict
    paths: dict
    wall_s: float
    n_computed: int


def evaluate_targets(
    spec: TargetsEvaluationSpec,
    out_dir: str | os.PathLike,
    *,
    inputs: Inputs | None = None,
    argv: Sequence[str] | None = None,
    **options: Unpack[BatchOptions],
) -> TargetsEvaluationResult:
    """Run the several-target paired evaluation ``spec`` on Dask into ``out_dir``.

    Parameters
    ----------
    spec : TargetsEvaluationSpec
        What to compute.
    out_dir : path-like
        Output folder (``run.json``, ``parts/``, :data:`FILES`, ``manifest.json``).
    inputs, argv, **options
        As :func:`geotrack.experiments.evaluation.run.evaluate`.

    Returns
    -------
    TargetsEvaluationResult
    """
    t0 = time.perf_counter()
    with OutputFolder(
        out_dir, inputs=inputs, keep=is_checkpoint, scratch=is_scratch, argv=argv
    ) as folder:
        checkpoints = Checkpoints(folder.path, "run", {"part": TARGET_COLUMNS}, "evaluation")
        batch = Batch(
            spec, spec.n_runs, run_targets_part, lambda r: {"part": r}, checkpoints,
            unit="run", desc="evaluating",
        )  # fmt: skip
        options["chunk_size"] = max(1, int(options.get("chunk_size") or 1))
        run = run_batch(batch, folder, **options)
        order = {s: k for k, s in enumerate(spec.strategies)}
        table = final_table(
            checkpoints.read(), "run", spec.n_runs, TARGET_COLUMNS, ["run", "strategy"],
            {"strategy": order},
        )  # fmt: skip
        metrics = summarise_targets(table, spec)
        metrics["wall_s"] = time.perf_counter() - t0
        metrics["machine"] = run.machine
        writers: dict[str, Writer] = {
            FILES["runs"]: lambda p: table.to_parquet(p, index=False),
            FILES["metrics"]: lambda p: write_json(p, metrics),
            FILES["summary"]: lambda p: write_text(p, targets_summary_markdown(metrics)),
            RUN_JSON: lambda p: write_json(p, spec.to_dict()),
        }
        with output_folder(folder, keep=is_checkpoint, scratch=is_scratch) as inner:
            written = inner.write(writers)
    paths = {key: written[name] for key, name in FILES.items()}
    return TargetsEvaluationResult(table, metrics, paths, metrics["wall_s"], run.n_computed)
