"""Paired closed-loop evaluation on Dask: N target motions x every strategy, with CIs.

An :class:`~geotrack.experiments.evaluation.spec.EvaluationSpec` fixes
everything a result depends on: the map (a
:class:`geotrack.maps.tiled.WorldSource` of files, or a
:class:`~geotrack.experiments.evaluation.spec.GeneratedWorld`; rebuilt once per
worker — Open3D scenes do not pickle), the target's start, the planner and
loop parameters, the strategies and the run seed. Run ``i`` draws one target
motion from seed ``seed + i`` (free walk, road drive or the given track,
:func:`geotrack.closedloop.setup.target_motion`) and flies **every**
strategy on it (:mod:`geotrack.experiments.evaluation.runs`; the planners' seed
is ``seed + i`` too), so the strategies are compared run by run: paired.

:func:`evaluate` submits one Dask task per chunk of runs
(:func:`geotrack.experiments.evaluation.runs.run_part`)
— on a new :func:`geotrack.batch.cluster.local_cluster` by default, or
on an existing scheduler — and checkpoints each finished chunk with the
Monte-Carlo's store (:mod:`geotrack.experiments.montecarlo.store`) as
``parts/tracks-<first run>.parquet`` (the logged tracks) then
``parts/part-<first run>.parquet`` (the rows), atomically; ``resume=True``
skips the runs already there, so an interrupted evaluation ends with the same
table as an uninterrupted one. When every run is in,
:func:`geotrack.experiments.evaluation.report.write_results` writes the
results as one set with a manifest (:class:`geotrack.outputs.OutputFolder`,
the checkpoints carried into it): ``runs.parquet``, ``metrics.json``,
``summary.md``, ``comparison.png`` and ``tracks.geojson``.

The ``oracle`` is labelled as an upper reference everywhere: it knows the
target's future.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from geotrack.batch.cluster import machine_label, open_client
from geotrack.errors import InputError
from geotrack.experiments.evaluation.runs import run_part
from geotrack.experiments.evaluation.spec import COLUMNS, TRACK_COLUMNS, EvaluationSpec
from geotrack.experiments.montecarlo.run import chunk_indices
from geotrack.experiments.montecarlo.store import (
    RUN_JSON,
    is_checkpoint,
    is_scratch,
    read_parts,
    write_part,
)
from geotrack.outputs import Inputs, OutputFolder

if TYPE_CHECKING:
    import os

    from distributed import Client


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
        :func:`geotrack.batch.cluster.local_cluster` of ``n_workers`` processes.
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

    from geotrack.experiments.evaluation.report import summarise, write_results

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
