"""Paired closed-loop evaluation on Dask: N target motions x every strategy, with CIs.

An :class:`~geotrack.experiments.evaluation.spec.EvaluationSpec` fixes
everything a result depends on: the map (a
:class:`geotrack.world.source.WorldSource` of files (:attr:`World.source`), or a
:class:`~geotrack.experiments.evaluation.spec.GeneratedWorld`; rebuilt once per
worker — Open3D scenes do not pickle), the target's start, the planner and
loop parameters, the strategies and the run seed. Run ``i`` draws one target
motion from seed ``seed + i`` (free walk, road drive or the given track,
:func:`geotrack.closedloop.setup.target_motion`) and flies **every**
strategy on it (:mod:`geotrack.experiments.evaluation.runs`; the planners' seed
is ``seed + i`` too), so the strategies are compared run by run: paired.

:func:`evaluate` runs the chunks of runs with the batch runner
(:func:`geotrack.batch.runner.run_batch`: one Dask task per chunk,
:func:`geotrack.experiments.evaluation.runs.run_part`, on a new
:func:`geotrack.batch.cluster.local_cluster` by default or on an existing
scheduler) and checkpoints each finished chunk
(:class:`geotrack.batch.checkpoints.Checkpoints`) as
``parts/tracks-<first run>.parquet`` (the logged tracks) then
``parts/part-<first run>.parquet`` (the rows), atomically; ``resume=True``
skips the runs already there (a damaged part is said and its runs flown
again), so an interrupted evaluation ends with the same table as an
uninterrupted one. When every run is in,
:func:`geotrack.experiments.evaluation.report.write_results` writes the
results as one set with a manifest (:class:`geotrack.outputs.OutputFolder`,
the checkpoints carried into it): ``runs.parquet``, ``metrics.json``,
``summary.md``, ``comparison.png`` and ``tracks.geojson``.

The ``oracle`` is labelled as an upper reference everywhere: it knows the
target's future.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from geotrack.batch.checkpoints import Checkpoints, final_table, is_checkpoint, is_scratch
from geotrack.batch.runner import Batch, BatchOptions, run_batch
from geotrack.experiments.evaluation.runs import run_part
from geotrack.experiments.evaluation.spec import COLUMNS, TRACK_COLUMNS, EvaluationSpec
from geotrack.outputs import Inputs, OutputFolder

if TYPE_CHECKING:
    import os

    from typing_extensions import Unpack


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


def run_checkpoints(out: Path) -> Checkpoints:
    """The checkpoints of an evaluation in ``out``: ``parts/tracks-*`` then ``parts/part-*``."""
    return Checkpoints(out, "run", {"tracks": TRACK_COLUMNS, "part": COLUMNS}, "evaluation")


def runs_table(parts: pd.DataFrame, spec: EvaluationSpec) -> pd.DataFrame:
    """``runs.parquet``: the rows of runs ``< n_runs``, by run then in the spec's strategy order."""
    order = {s: k for k, s in enumerate(spec.strategies)}
    return final_table(parts, "run", spec.n_runs, COLUMNS, ["run", "strategy"], {"strategy": order})


def _mean_seen() -> Callable[[Mapping[str, pd.DataFrame]], str | None]:
    """The progress bar's text: each strategy's mean fraction of time seen so far."""
    seen: dict[str, list[float]] = {}

    def text(tables: Mapping[str, pd.DataFrame]) -> str | None:
        rows = tables["part"]
        for s, v in zip(rows["strategy"], rows["fraction_seen"], strict=True):
            seen.setdefault(s, []).append(v)
        return " ".join(f"{s} {np.nanmean(v):.2f}" for s, v in seen.items())

    return text


# ---------------------------------------------------------------------- run
def evaluate(
    spec: EvaluationSpec,
    out_dir: str | os.PathLike,
    *,
    inputs: Inputs | None = None,
    argv: Sequence[str] | None = None,
    **options: Unpack[BatchOptions],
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
    inputs : mapping of parameter name to path(s), optional
        The input files, which the output folder may never replace.
    argv : sequence of str, optional
        Command line recorded in the manifest (default ``sys.argv``).
    **options : BatchOptions
        Where and how to run (``client``, ``scheduler``, ``n_workers``,
        ``resume``, ``chunk_size``, ``retries``, ``progress``, ``on_part``,
        ``connect_timeout_s``; :class:`~geotrack.batch.runner.BatchOptions`):
        the items are runs, ``chunk_size`` of them per task (default 1);
        ``resume`` reuses the checkpoints of an earlier evaluation of the same
        spec but ``n_runs``.

    Returns
    -------
    EvaluationResult

    Raises
    ------
    InputError
        ``out_dir`` holds results of another evaluation (or any, without
        ``resume``), or the scheduler is unreachable.
    """
    from geotrack.experiments.evaluation.report import summarise, write_results

    t0 = time.perf_counter()
    with OutputFolder(
        out_dir, inputs=inputs, keep=is_checkpoint, scratch=is_scratch, argv=argv
    ) as folder:
        checkpoints = run_checkpoints(folder.path)
        batch = Batch(
            spec, spec.n_runs, run_part, lambda r: {"tracks": r[1], "part": r[0]}, checkpoints,
            unit="run", desc="evaluating", postfix=_mean_seen(),
        )  # fmt: skip
        options["chunk_size"] = max(1, int(options.get("chunk_size") or 1))  # runs per task
        run = run_batch(batch, folder, **options)
        table = runs_table(checkpoints.read(), spec)
        metrics = summarise(table, spec)
        metrics["wall_s"] = time.perf_counter() - t0
        metrics["machine"] = run.machine
        tracks = checkpoints.read("tracks")
        paths = write_results(table, tracks, metrics, spec, folder)
    return EvaluationResult(table, metrics, paths, metrics["wall_s"], run.n_computed)
