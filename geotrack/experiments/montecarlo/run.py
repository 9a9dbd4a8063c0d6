"""Running a Monte-Carlo on Dask: submit chunks, checkpoint them, write the results."""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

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
from geotrack.experiments.montecarlo.plots import plot_results, plot_targets
from geotrack.experiments.montecarlo.spec import COLUMNS, SORT_COLUMNS, RunSpec
from geotrack.experiments.montecarlo.summary import json_safe, summarise, summary_markdown
from geotrack.experiments.montecarlo.targets import (
    run_targets_chunk,
    summarise_targets,
    target_columns,
    targets_markdown,
)
from geotrack.experiments.montecarlo.worker import run_chunk
from geotrack.outputs import OutputFolder, Writer, output_folder
from geotrack.outputs.atomic import write_json, write_text

if TYPE_CHECKING:
    import os

    from typing_extensions import Unpack


@dataclass
class MonteCarloResult:
    """What :func:`run_montecarlo` produced.

    Attributes
    ----------
    table : DataFrame
        One row per scenario x method x LOS mode (columns :data:`COLUMNS`; with
        several targets, :func:`~geotrack.experiments.montecarlo.targets.target_columns`).
    summary : dict
        The content of ``summary.json``.
    paths : dict of str to Path
        Files written (``scenarios_parquet``, ``scenarios_csv``,
        ``summary_json``, ``summary_md``, ``improvement_png``, ``time_png``).
    wall_s : float
        Wall time of the run (s), cluster start-up included.
    n_computed : int
        Scenarios computed by this run (the others came from earlier parts).
    """

    table: pd.DataFrame
    summary: dict
    paths: dict
    wall_s: float
    n_computed: int


def run_montecarlo(
    spec: RunSpec,
    out_dir: str | os.PathLike,
    *,
    argv: Sequence[str] | None = None,
    **options: Unpack[BatchOptions],
) -> MonteCarloResult:
    """Run the Monte-Carlo ``spec`` on Dask, checkpointing to ``out_dir``.

    Parameters
    ----------
    spec : RunSpec
        What to compute: with ``n_targets > 1`` each scenario's targets are
        planned by the assignment planner against ``split``
        (:mod:`~geotrack.experiments.montecarlo.targets`).
    out_dir : path
        Output folder (``run.json``, ``parts/``, the tables, summaries, PNGs,
        ``manifest.json``). The checkpoints are written into it as chunks
        finish (the folder is created with the first one); the results then
        replace the folder's content as one set (:func:`write_results`).
        Concurrent runs into one folder are refused.
    argv : sequence of str, optional
        Command line recorded in the manifest (default ``sys.argv``).
    **options : BatchOptions
        Where and how to run (``client``, ``scheduler``, ``n_workers``,
        ``resume``, ``chunk_size``, ``retries``, ``progress``, ``on_part``,
        ``connect_timeout_s``; :class:`~geotrack.batch.runner.BatchOptions`):
        the items are scenarios; ``resume`` reuses the parts of an earlier run
        with the same spec other than ``n_scenarios``.

    Returns
    -------
    MonteCarloResult

    Raises
    ------
    InputError
        ``out_dir`` holds results of another run (or any results, without
        ``resume``), or the scheduler is unreachable.
    """
    t0 = time.perf_counter()
    several = spec.n_targets > 1
    columns = run_columns(spec)
    with OutputFolder(out_dir, keep=is_checkpoint, scratch=is_scratch, argv=argv) as folder:
        checkpoints = scenario_checkpoints(folder.path, columns)
        batch = Batch(
            spec, spec.n_scenarios, run_targets_chunk if several else run_chunk,
            lambda part: {"part": part}, checkpoints, unit="scenario",
            postfix=_running_mean("gain_mean", "mean planner - split {:+.3f}") if several
            else _running_mean("cost_change_pct", "mean cost change {:+.2f} %"),
        )  # fmt: skip
        run = run_batch(batch, folder, **options)
        table = final_table(checkpoints.read(), "index", spec.n_scenarios, columns, SORT_COLUMNS)
        wall = time.perf_counter() - t0
        summary = (summarise_targets if several else summarise)(table, spec)
        summary = cast("dict[str, Any]", json_safe(summary))
        summary["wall_s"] = wall
        summary["machine"] = run.machine
        paths = write_results(table, summary, spec, folder)
    return MonteCarloResult(table, summary, paths, wall, run.n_computed)


def run_columns(spec: RunSpec) -> list[str]:
    """The columns of ``spec``'s table: :data:`COLUMNS`, or with several targets
    :func:`~geotrack.experiments.montecarlo.targets.target_columns`."""
    return target_columns(spec.n_targets) if spec.n_targets > 1 else COLUMNS


def scenario_checkpoints(out: Path, columns: Sequence[str] = COLUMNS) -> Checkpoints:
    """The checkpoints of a Monte-Carlo in ``out``: ``parts/part-*`` rows of ``columns``
    (:func:`run_columns`)."""
    return Checkpoints(out, "index", {"part": list(columns)}, "Monte-Carlo run")


def _running_mean(column: str, fmt: str) -> Callable[[Mapping[str, pd.DataFrame]], str | None]:
    """The progress bar's text: the mean of ``column`` over the scenarios planned so far."""
    values: list[float] = []

    def text(tables: Mapping[str, pd.DataFrame]) -> str | None:
        part = tables["part"]
        values.extend(part.loc[part["status"] == "ok", column])
        return fmt.format(np.mean(values)) if values else None

    return text


def write_results(
    table: pd.DataFrame,
    summary: dict,
    spec: RunSpec,
    out_dir: str | os.PathLike | OutputFolder,
) -> dict[str, Path]:
    """Write the tables, the summaries and the figures of a run, as one set.

    The set replaces the folder's content as a whole, with a
    ``manifest.json`` (:class:`geotrack.outputs.OutputFolder`); the run's
    checkpoints (``run.json``, ``parts/``) are part of it, so a later run
    with ``resume`` can extend it.

    Parameters
    ----------
    table : DataFrame
        :func:`~geotrack.batch.checkpoints.final_table` output.
    summary : dict
        JSON-ready summary (no NaN).
    spec : RunSpec
        The run (``run.json``).
    out_dir : path-like or OutputFolder
        Output folder, or one already entered.

    Returns
    -------
    dict of str to Path
        ``scenarios_parquet``, ``scenarios_csv``, ``summary_json``,
        ``summary_md``, ``improvement_png``, ``time_png``.
    """
    several = spec.n_targets > 1
    markdown = targets_markdown if several else summary_markdown
    md = markdown(summary, wall_s=summary.get("wall_s"), machine=summary.get("machine", ""))
    writers: dict[str, Writer] = {
        "scenarios.parquet": lambda p: table.to_parquet(p, index=False),
        "scenarios.csv": lambda p: table.to_csv(p, index=False),
        "summary.json": lambda p: write_json(p, summary),
        "summary.md": lambda p: write_text(p, md),
        RUN_JSON: lambda p: write_json(p, spec.to_dict()),
    }
    for name, fig in (plot_targets if several else plot_results)(table).items():
        writers[name] = functools.partial(fig.savefig, dpi=110)
    with output_folder(out_dir, keep=is_checkpoint, scratch=is_scratch) as folder:
        paths = folder.write(writers)
    return {name.replace(".", "_"): paths[name] for name in writers if name != RUN_JSON}
