"""Checkpoints of a run: ``parts/`` Parquet files, ``run.json``, resuming, the final table.

The closed loop's paired evaluation (:mod:`geotrack.experiments.evaluation.run`)
checkpoints the same way, with two kinds of parts (``part-*`` rows and
``tracks-*`` logged tracks): :func:`read_parts`, :func:`write_part`,
:func:`is_checkpoint` and :func:`is_scratch` serve both.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import pandas as pd

from geotrack.errors import InputError
from geotrack.experiments.montecarlo.spec import COLUMNS, SORT_COLUMNS, RunSpec
from geotrack.outputs.atomic import atomic_path, write_json

#: The run description and the checkpoint folder inside the output folder of a run.
RUN_JSON = "run.json"
PARTS = "parts"


def read_parts(
    out_dir: str | os.PathLike, kind: str = "part", columns: Sequence[str] = COLUMNS
) -> pd.DataFrame:
    """Every checkpointed row of one kind under ``out_dir/parts``.

    Parameters
    ----------
    out_dir : path
        A run's output folder.
    kind : str
        File name prefix of the parts (``<kind>-*.parquet``).
    columns : sequence of str
        Columns of the empty table returned when there is no part.

    Returns
    -------
    DataFrame
        The rows of all ``<kind>-*.parquet`` files (temporary, dot-named files
        of an interrupted write are ignored); empty with ``columns`` when none.
    """
    files = sorted((Path(out_dir) / PARTS).glob(f"{kind}-*.parquet"))
    if not files:
        return pd.DataFrame(columns=list(columns))
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)


def final_table(parts: pd.DataFrame, n_scenarios: int) -> pd.DataFrame:
    """The run's table: the rows of scenarios ``< n_scenarios``, in a fixed order.

    Parameters
    ----------
    parts : DataFrame
        Checkpointed rows (:func:`read_parts`).
    n_scenarios : int
        Scenarios of the run.

    Returns
    -------
    DataFrame
        Columns :data:`COLUMNS`, sorted by index, method, LOS mode, so an
        interrupted and resumed run gives the same table as an uninterrupted one.
    """
    t = parts[parts["index"] < n_scenarios]
    return t.sort_values(SORT_COLUMNS, kind="stable").reset_index(drop=True)[COLUMNS]


def is_scratch(name: str) -> bool:
    """Whether ``name`` is the temporary file of a checkpoint write cut short (never reused)."""
    return (name.startswith(".run-") and name.endswith(".json")) or (
        name.startswith(f"{PARTS}/.") and name.endswith(".parquet")
    )


def is_checkpoint(name: str) -> bool:
    """Whether ``name`` (relative to a run's folder) is a checkpoint: ``run.json`` or a part."""
    return name == RUN_JSON or (
        name.startswith(f"{PARTS}/")
        and not name.startswith(f"{PARTS}/.")
        and "/" not in name[len(PARTS) + 1 :]
        and name.endswith(".parquet")
    )


def check_resume(out: Path, spec: RunSpec, resume: bool) -> set[int]:
    """The scenario indices already checkpointed in ``out`` that this run may reuse.

    Checkpoints of another run are never mixed in or overwritten: without
    ``resume`` any checkpoint is an error, with it the recorded run must agree
    (:meth:`RunSpec.differences`). Nothing is written.
    """
    run_json = out / RUN_JSON
    parts = read_parts(out)
    if len(parts):
        if not resume:
            raise InputError(
                f"{out}: already holds Monte-Carlo results; pass resume to continue that run, "
                "or another out_dir",
                params=("resume", "out_dir"),
            )
        try:
            old = RunSpec(**json.loads(run_json.read_text()))
        except (OSError, ValueError, TypeError) as exc:
            raise InputError(f"{run_json}: not a Monte-Carlo run description ({exc})") from None
        changed = spec.differences(old)
        if changed:
            new, recorded = spec.to_dict(), old.to_dict()
            what = ", ".join(f"{k} ({new[k]!r} here, {recorded[k]!r} recorded)" for k in changed)
            raise InputError(
                f"{run_json}: the recorded run differs in {what}; resume with the same "
                "settings, or write to another out_dir",
                params=(*changed, "out_dir"),
            )
    return set(parts["index"].astype(int))


class Described(Protocol):
    """A run description: what ``run.json`` holds (:class:`RunSpec`, an evaluation's spec)."""

    def to_dict(self) -> dict:
        """JSON-ready form."""
        ...


def write_part(out: Path, spec: Described, part: pd.DataFrame, name: str | None = None) -> Path:
    """Checkpoint one finished chunk: ``parts/<name>.parquet`` and ``run.json``.

    The folder is created with its first checkpoint (a run that computes
    nothing creates nothing); both files are written atomically.

    Parameters
    ----------
    out : Path
        The run's folder.
    spec : RunSpec or any object with ``to_dict()``
        The run (``run.json``).
    part : DataFrame
        The chunk's rows (:func:`geotrack.experiments.montecarlo.worker.run_chunk`).
    name : str, optional
        File name without suffix (default ``part-<first index>``, 7 digits).

    Returns
    -------
    Path
        The part file.
    """
    stem = f"part-{int(part['index'].min()):07d}" if name is None else name
    path = out / PARTS / f"{stem}.parquet"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(out / RUN_JSON, spec.to_dict())
    with atomic_path(path) as tmp:
        part.to_parquet(tmp, index=False)
    return path
