"""Running a Monte-Carlo on Dask: submit chunks, checkpoint them, write the results."""

from __future__ import annotations

import contextlib
import functools
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import pandas as pd

from geotrack.batch.cluster import machine_label, open_client
from geotrack.experiments.montecarlo.plots import plot_results
from geotrack.experiments.montecarlo.spec import RunSpec
from geotrack.experiments.montecarlo.store import (
    RUN_JSON,
    check_resume,
    final_table,
    is_checkpoint,
    is_scratch,
    read_parts,
    write_part,
)
from geotrack.experiments.montecarlo.summary import json_safe, summarise, summary_markdown
from geotrack.experiments.montecarlo.worker import run_chunk
from geotrack.outputs import OutputFolder, Writer, output_folder
from geotrack.outputs.atomic import write_json, write_text

if TYPE_CHECKING:
    import os

    from distributed import Client


@dataclass
class MonteCarloResult:
    """What :func:`run_montecarlo` produced.

    Attributes
    ----------
    table : DataFrame
        One row per scenario x method x LOS mode (columns :data:`COLUMNS`).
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


def chunk_indices(indices: Sequence[int], chunk_size: int) -> list[list[int]]:
    """Cut ``indices`` into consecutive chunks, in order.

    Parameters
    ----------
    indices : sequence of int
        Scenario indices.
    chunk_size : int
        Most indices per chunk (>= 1).

    Returns
    -------
    list of list of int
        The chunks; all but the last hold ``chunk_size`` indices.
    """
    idx = list(indices)
    return [idx[i : i + chunk_size] for i in range(0, len(idx), chunk_size)]


def default_chunk_size(n_scenarios: int, n_workers: int) -> int:
    """Scenarios per task: about four tasks per worker, at most 25 a task.

    Parameters
    ----------
    n_scenarios : int
        Scenarios to compute.
    n_workers : int
        Dask workers.

    Returns
    -------
    int
        Chunk size (>= 1); at most 25 so that an interruption loses little.
    """
    return max(1, min(25, math.ceil(n_scenarios / (4 * max(1, n_workers)))))


def run_montecarlo(
    spec: RunSpec,
    out_dir: str | os.PathLike,
    *,
    client: Client | None = None,
    scheduler: str | None = None,
    n_workers: int | None = None,
    resume: bool = False,
    chunk_size: int | None = None,
    retries: int = 2,
    progress: bool | None = None,
    on_part: Callable[[Path], None] | None = None,
    connect_timeout_s: float = 10.0,
    argv: Sequence[str] | None = None,
) -> MonteCarloResult:
    """Run the Monte-Carlo ``spec`` on Dask, checkpointing to ``out_dir``.

    Parameters
    ----------
    spec : RunSpec
        What to compute.
    out_dir : path
        Output folder (``run.json``, ``parts/``, the tables, summaries, PNGs,
        ``manifest.json``). The checkpoints are written into it as chunks
        finish (the folder is created with the first one); the results then
        replace the folder's content as one set (:func:`write_results`).
        Concurrent runs into one folder are refused.
    client : distributed.Client, optional
        An existing client to run on (then ``scheduler`` and ``n_workers`` are
        ignored).
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``); default: a new
        :func:`local_cluster` of ``n_workers`` single-threaded worker processes.
    n_workers : int, optional
        Workers of the local cluster (default: the CPU count).
    resume : bool
        Reuse the parts of an earlier run with the same spec (other than
        ``n_scenarios``) and compute only the missing scenarios; without it,
        an ``out_dir`` holding results is an error.
    chunk_size : int, optional
        Scenarios per task (default :func:`default_chunk_size`).
    retries : int
        Dask retries of a task that raised (a dead worker's tasks are re-run
        by the scheduler in any case).
    progress : bool, optional
        Show a tqdm bar on stderr; default: when stderr is a terminal.
    on_part : callable, optional
        Called with the path of each part file once it is written.
    connect_timeout_s : float
        How long to try to reach ``scheduler`` (s).
    argv : sequence of str, optional
        Command line recorded in the manifest (default ``sys.argv``).

    Returns
    -------
    MonteCarloResult

    Raises
    ------
    InputError
        ``out_dir`` holds results of another run (or any results, without
        ``resume``), or the scheduler is unreachable.
    """
    from distributed import as_completed
    from tqdm import tqdm

    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        folder = stack.enter_context(
            OutputFolder(out_dir, keep=is_checkpoint, scratch=is_scratch, argv=argv)
        )
        out = folder.path
        done = check_resume(out, spec, resume)
        todo = [i for i in range(spec.n_scenarios) if i not in done]
        machine = machine_label(None)
        if todo:
            client = client or open_client(stack, scheduler, n_workers, connect_timeout_s)
            workers = len(client.scheduler_info(n_workers=-1)["workers"]) or 1
            machine = machine_label(workers)
            size = chunk_size or default_chunk_size(len(todo), workers)
            futures = [
                client.submit(run_chunk, spec, chunk, retries=retries, pure=False)
                for chunk in chunk_indices(todo, size)
            ]
            bar = stack.enter_context(
                tqdm(
                    total=len(todo),
                    unit="scenario",
                    file=sys.stderr,
                    disable=not (sys.stderr.isatty() if progress is None else progress),
                )
            )
            changes: list[float] = []
            for future in as_completed(futures):
                part = future.result()
                path = write_part(out, spec, part)
                if on_part is not None:
                    on_part(path)
                changes.extend(part.loc[part["status"] == "ok", "cost_change_pct"])
                bar.update(int(part["index"].nunique()))
                if changes:
                    bar.set_postfix_str(f"mean cost change {np.mean(changes):+.2f} %")
        table = final_table(read_parts(out), spec.n_scenarios)
        wall = time.perf_counter() - t0
        summary = cast("dict[str, Any]", json_safe(summarise(table, spec)))
        summary["wall_s"] = wall
        summary["machine"] = machine
        paths = write_results(table, summary, spec, folder)
    return MonteCarloResult(table, summary, paths, wall, len(todo))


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
        :func:`~geotrack.experiments.montecarlo.store.final_table` output.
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
    md = summary_markdown(summary, wall_s=summary.get("wall_s"), machine=summary.get("machine", ""))
    writers: dict[str, Writer] = {
        "scenarios.parquet": lambda p: table.to_parquet(p, index=False),
        "scenarios.csv": lambda p: table.to_csv(p, index=False),
        "summary.json": lambda p: write_json(p, summary),
        "summary.md": lambda p: write_text(p, md),
        RUN_JSON: lambda p: write_json(p, spec.to_dict()),
    }
    for name, fig in plot_results(table).items():
        writers[name] = functools.partial(fig.savefig, dpi=110)
    with output_folder(out_dir, keep=is_checkpoint, scratch=is_scratch) as folder:
        paths = folder.write(writers)
    return {name.replace(".", "_"): paths[name] for name in writers if name != RUN_JSON}
