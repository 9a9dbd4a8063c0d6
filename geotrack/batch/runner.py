"""The one batch runner: tasks on Dask, results handled as they complete, checkpointed runs.

:func:`connect` gives the client (an existing one, a scheduler's address,
else a new local cluster); :func:`run_tasks` submits tasks and hands each
result to the caller as it completes (the one ``as_completed`` loop, with
a progress bar); :func:`run_batch` runs the items of a :class:`Batch`
(Monte-Carlo scenarios, evaluation runs) in chunks, checkpointing each
finished chunk (:class:`~geotrack.batch.checkpoints.Checkpoints`) so that a
rerun with ``resume`` computes only what is missing. The tiled maps
(:mod:`geotrack.maps.tiled`) run their tiles with :func:`run_tasks` and keep
their own tile files. The client is opened before anything is written, so a
scheduler that cannot be reached leaves the checkpoints as they were.
"""

from __future__ import annotations

import contextlib
import math
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

from geotrack.batch.checkpoints import Checkpoints, Resumable
from geotrack.batch.cluster import check_address, machine_label, open_client

if TYPE_CHECKING:
    import pandas as pd
    from distributed import Client

    from geotrack.outputs import OutputFolder


def chunk_indices(indices: Sequence[int], chunk_size: int) -> list[list[int]]:
    """Cut ``indices`` into consecutive chunks, in order.

    Parameters
    ----------
    indices : sequence of int
        Item indices.
    chunk_size : int
        Most indices per chunk (>= 1).

    Returns
    -------
    list of list of int
        The chunks; all but the last hold ``chunk_size`` indices.

    Examples
    --------
    >>> chunk_indices(range(5), 2)
    [[0, 1], [2, 3], [4]]
    """
    idx = list(indices)
    return [idx[i : i + chunk_size] for i in range(0, len(idx), chunk_size)]


def default_chunk_size(n_items: int, n_workers: int) -> int:
    """Items per task: about four tasks per worker, at most 25 a task.

    Parameters
    ----------
    n_items : int
        Items to compute.
    n_workers : int
        Dask workers.

    Returns
    -------
    int
        Chunk size (>= 1); at most 25 so that an interruption loses little.
    """
    return max(1, min(25, math.ceil(n_items / (4 * max(1, n_workers)))))


def connect(
    stack: contextlib.ExitStack,
    client: Client | None,
    scheduler: str | None,
    n_workers: int | None,
    timeout_s: float,
) -> tuple[Client, int]:
    """The client to run on and its worker count (at least 1).

    ``client`` when given; else one on ``scheduler``; else a new local
    cluster of ``n_workers`` (:func:`geotrack.batch.cluster.open_client`),
    closed with ``stack``.

    Raises
    ------
    InputError
        A scheduler address that is not one, or that cannot be reached.
    """
    client = client or open_client(stack, scheduler, n_workers, timeout_s)
    return client, len(client.scheduler_info(n_workers=-1)["workers"]) or 1


@dataclass(frozen=True)
class Task:
    """One Dask task: ``function(*args)``, worth ``size`` units of the progress bar."""

    function: Callable[..., Any]
    args: tuple
    size: int = 1


def run_tasks(
    client: Client,
    tasks: Iterable[Task],
    on_result: Callable[[Any], str | None],
    *,
    retries: int = 0,
    progress: bool | None = None,
    total: int | None = None,
    done: int = 0,
    unit: str = "task",
    desc: str | None = None,
) -> None:
    """Submit ``tasks`` and hand each result to ``on_result`` as it completes.

    Parameters
    ----------
    client : distributed.Client
        Where the tasks run.
    tasks : iterable of Task
        The tasks (impure: each runs once, even with equal arguments).
    on_result : callable
        Called in this process with each result, in completion order; may
        return a text shown beside the progress bar.
    retries : int
        Dask retries of a task that raised (a dead worker's tasks are re-run
        by the scheduler in any case).
    progress : bool, optional
        Show a tqdm bar on stderr; default: when stderr is a terminal.
    total, done : int, optional
        Units of the whole job and those already done (default: the tasks' sizes, 0).
    unit, desc : str
        The bar's unit and label.
    """
    from distributed import as_completed
    from tqdm import tqdm

    tasks = list(tasks)
    futures = {
        client.submit(t.function, *t.args, retries=retries, pure=False): t.size for t in tasks
    }
    shown = sys.stderr.isatty() if progress is None else progress
    with tqdm(
        total=sum(futures.values()) + done if total is None else total,
        initial=done,
        unit=unit,
        desc=desc,
        file=sys.stderr,
        disable=not shown,
    ) as bar:
        for future in as_completed(futures):
            text = on_result(future.result())
            bar.update(futures[future])
            if text:
                bar.set_postfix_str(text, refresh=False)


@dataclass(frozen=True)
class Batch:
    """Items computed in chunks on Dask and checkpointed: a Monte-Carlo, an evaluation.

    Attributes
    ----------
    spec : Resumable
        The run (``run.json``; passed to ``task``).
    n_items : int
        Items ``0 .. n_items - 1``.
    task : callable
        ``task(spec, indices)`` on a worker (module-level, picklable).
    tables : callable
        ``tables(result) -> {kind: DataFrame}``: a task's result as the
        chunk's checkpoint tables (every kind of ``checkpoints``).
    checkpoints : Checkpoints
        Where and how the chunks are checkpointed.
    unit : str
        What an item is, for the progress bar.
    desc : str or None
        The bar's label.
    postfix : callable, optional
        ``postfix(tables)`` called with each finished chunk's tables: a text
        beside the bar (a running mean).
    """

    spec: Resumable
    n_items: int
    task: Callable[..., Any]
    tables: Callable[[Any], Mapping[str, pd.DataFrame]]
    checkpoints: Checkpoints
    unit: str = "item"
    desc: str | None = None
    postfix: Callable[[Mapping[str, pd.DataFrame]], str | None] | None = None


class BatchOptions(TypedDict, total=False):
    """Where and how :func:`run_batch` runs: the keywords that the runs built on it
    (:func:`~geotrack.experiments.montecarlo.run.run_montecarlo`,
    :func:`~geotrack.experiments.evaluation.run.evaluate`) pass on unchanged.

    Attributes
    ----------
    client : distributed.Client or None
        An existing client to run on (then ``scheduler`` and ``n_workers`` are
        ignored).
    scheduler : str or None
        Address of a running scheduler (``tcp://host:8786``); default: a new
        :func:`~geotrack.batch.cluster.local_cluster` of ``n_workers``
        single-threaded worker processes.
    n_workers : int or None
        Workers of the local cluster (default: the CPU count).
    resume : bool
        Reuse the checkpoints of an earlier run of the same spec and compute only
        the missing items; without it, a folder holding results is an error.
    chunk_size : int or None
        Items per Dask task (default :func:`default_chunk_size`).
    retries : int
        Dask retries of a task that raised (a dead worker's tasks are re-run by
        the scheduler in any case).
    progress : bool or None
        Show a tqdm bar on stderr; default: when stderr is a terminal.
    on_part : callable or None
        Called with the path of each chunk's last part once it is written.
    connect_timeout_s : float
        How long to try to reach ``scheduler`` (s).
    """

    client: Client | None
    scheduler: str | None
    n_workers: int | None
    resume: bool
    chunk_size: int | None
    retries: int
    progress: bool | None
    on_part: Callable[[Path], None] | None
    connect_timeout_s: float


@dataclass(frozen=True)
class BatchResult:
    """What :func:`run_batch` did: ``n_computed`` items, on ``machine`` (a label)."""

    n_computed: int
    machine: str


def run_batch(
    batch: Batch,
    folder: OutputFolder,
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
) -> BatchResult:
    """Compute the items of ``batch`` not yet checkpointed in ``folder``, checkpointing each chunk.

    Parameters
    ----------
    batch : Batch
        What to compute and where it is checkpointed.
    folder : OutputFolder
        The run's output folder, entered (locked); its ``keep`` is set to the
        checkpoints worth carrying into the output set (bad parts are not).
    client, scheduler, n_workers, connect_timeout_s :
        Where to run (:class:`BatchOptions`, :func:`connect`).
    resume, chunk_size, retries, progress, on_part :
        How to run (:class:`BatchOptions`; ``resume``: :meth:`Checkpoints.check_resume`).

    Returns
    -------
    BatchResult

    Raises
    ------
    InputError
        Checkpoints of another run, or any without ``resume``; an unreachable
        scheduler (then nothing is written).
    """
    if client is None and scheduler:
        check_address(scheduler)  # before anything is read
    checkpoints = batch.checkpoints
    done = checkpoints.check_resume(batch.spec, resume)
    folder.keep = checkpoints.keeps
    todo = [i for i in range(batch.n_items) if i not in done]
    if not todo:
        return BatchResult(0, machine_label(None))
    with contextlib.ExitStack() as stack:
        client, workers = connect(stack, client, scheduler, n_workers, connect_timeout_s)
        checkpoints.warn_bad()  # once the run can go on: an unusable scheduler is the one line
        size = chunk_size or default_chunk_size(len(todo), workers)

        def save(result: Any) -> str | None:
            tables = batch.tables(result)
            path = checkpoints.write(batch.spec, tables)
            if on_part is not None:
                on_part(path)
            return None if batch.postfix is None else batch.postfix(tables)

        tasks = [
            Task(batch.task, (batch.spec, chunk), len(chunk)) for chunk in chunk_indices(todo, size)
        ]
        run_tasks(
            client, tasks, save, retries=retries, progress=progress, unit=batch.unit,
            desc=batch.desc,
        )  # fmt: skip
    return BatchResult(len(todo), machine_label(workers))
