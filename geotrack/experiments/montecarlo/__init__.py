"""The paper's Monte-Carlo on Dask: random scenarios, planned on workers, checkpointed.

A run is a :class:`RunSpec`. :func:`run_montecarlo` cuts its scenario indices
into chunks, submits one Dask task per chunk (:func:`run_chunk`), and writes
each finished chunk as ``DIR/parts/part-<first index>.parquet`` (atomically)
as it arrives. Every task draws its scenarios from ``(seed, index)`` and builds
the World on the worker: only the spec and the indices go to the worker and
only a small table comes back (Open3D scenes are not picklable). A rerun with
``resume=True`` skips the indices already in the parts, so an interrupted run
loses at most its unfinished chunks and ends with the same table as an
uninterrupted one. Tasks are submitted with ``retries``, and the scheduler
re-runs the tasks of a worker that dies, so no scenario is lost.

When all chunks are in, the run writes ``scenarios.parquet`` / ``.csv`` (one
row per scenario x method x LOS mode, sorted by index, method, LOS),
``summary.json`` / ``summary.md`` (the paper's table, geotrack's numbers beside
the paper's) and ``improvement.png`` / ``time.png``.

Modules: :mod:`~geotrack.experiments.montecarlo.spec` (:class:`RunSpec`, columns, the
paper's figures), :mod:`~geotrack.experiments.montecarlo.worker` (one Dask task),
:mod:`~geotrack.experiments.montecarlo.summary` (``summary.json`` / ``.md``),
:mod:`~geotrack.experiments.montecarlo.targets` (``RunSpec.n_targets > 1``: ``K``
targets per scenario, the assignment planner against ``split``, its rows and summary),
:mod:`~geotrack.experiments.montecarlo.plots` and
:mod:`~geotrack.experiments.montecarlo.run` (:func:`run_montecarlo`: the batch runner
:func:`geotrack.batch.runner.run_batch`, checkpoints validated when read by
:class:`geotrack.batch.checkpoints.Checkpoints`).
"""

from geotrack.batch.cluster import local_cluster
from geotrack.batch.runner import chunk_indices, default_chunk_size
from geotrack.experiments.montecarlo.run import (
    MonteCarloResult,
    run_montecarlo,
    scenario_checkpoints,
    write_results,
)
from geotrack.experiments.montecarlo.spec import (
    COLUMNS,
    LOS_MODES,
    METHODS,
    PAPER,
    TIMING_COLUMNS,
    RunSpec,
)
from geotrack.experiments.montecarlo.summary import summarise, summary_markdown
from geotrack.experiments.montecarlo.worker import run_chunk

__all__ = [
    "COLUMNS",
    "LOS_MODES",
    "METHODS",
    "PAPER",
    "TIMING_COLUMNS",
    "MonteCarloResult",
    "RunSpec",
    "chunk_indices",
    "default_chunk_size",
    "local_cluster",
    "run_chunk",
    "run_montecarlo",
    "scenario_checkpoints",
    "summarise",
    "summary_markdown",
    "write_results",
]
