"""Checkpoints of a batch run: ``run.json`` and ``parts/<kind>-<first item>.parquet``.

A run of items (Monte-Carlo scenarios, evaluation runs) checkpoints each
finished chunk of items as one Parquet file per kind of table (the rows; an
evaluation also its logged tracks), the last kind written last, so that a
chunk whose last part is there is complete. :class:`Checkpoints` reads them
back **validated**: a part that cannot be read (corrupted, truncated) or
whose columns are not the run's (wrong schema, item numbers that are not
whole numbers) is reported in one warning naming the file and its chunk is
computed again; it is left in place (a run that fails leaves the
checkpoints as they were) and dropped from the run's final output set.
:meth:`Checkpoints.check_resume` refuses to mix in another run's
checkpoints, :func:`final_table` gives the same table for an interrupted and
resumed run as for an uninterrupted one.
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import pandas as pd

from geotrack.errors import GeotrackWarning, InputError
from geotrack.outputs.atomic import atomic_path, write_json

#: The run description and the checkpoint folder inside the output folder of a run.
RUN_JSON = "run.json"
PARTS = "parts"
_PART = re.compile(r"(?P<kind>[a-z]+)-(?P<chunk>\d+)\.parquet")


class Resumable(Protocol):
    """A run description: what ``run.json`` holds and whether a recorded one may be resumed."""

    def to_dict(self) -> dict:
        """JSON-ready form (``run.json``)."""
        ...

    def resume_conflict(self, recorded: object, name: str) -> InputError | None:
        """None when the run recorded in ``recorded`` (``run.json``, parsed) may be
        continued by this one; else the error to raise (naming ``name``)."""
        ...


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


def final_table(
    parts: pd.DataFrame,
    key: str,
    n_items: int,
    columns: Sequence[str],
    order_by: Sequence[str],
    ranks: Mapping[str, Mapping[str, int]] | None = None,
) -> pd.DataFrame:
    """A run's table: the rows of items ``< n_items``, in a fixed order.

    Parameters
    ----------
    parts : DataFrame
        Checkpointed rows (:meth:`Checkpoints.read`).
    key : str
        Column numbering the items (``"index"``, ``"run"``).
    n_items : int
        Items of the run.
    columns : sequence of str
        Columns of the table, in order.
    order_by : sequence of str
        Sort columns (stable sort), e.g. ``["index", "method", "los"]``.
    ranks : mapping of column to (value -> rank), optional
        Columns sorted by a rank instead of their values (an evaluation's
        strategies, in the spec's order).

    Returns
    -------
    DataFrame
        The same for an interrupted and resumed run as for an uninterrupted one.

    Examples
    --------
    >>> rows = pd.DataFrame({"run": [1, 0, 0, 2], "s": ["b", "b", "a", "a"]})
    >>> final_table(rows, "run", 2, ["run", "s"], ["run", "s"], {"s": {"b": 0, "a": 1}})
       run  s
    0    0  b
    1    0  a
    2    1  b
    """
    t = parts[parts[key] < n_items]
    ranks = ranks or {}
    sort_keys = pd.DataFrame(
        {c: t[c].map(ranks[c]) if c in ranks else t[c] for c in order_by}, index=t.index
    )
    order = sort_keys.sort_values(list(order_by), kind="stable").index
    return t.loc[order].reset_index(drop=True)[list(columns)]


@dataclass
class Checkpoints:
    """The checkpointed chunks of one run's output folder, validated when read.

    Parameters
    ----------
    out : Path
        The run's output folder.
    key : str
        Column numbering the items (``"index"``, ``"run"``).
    kinds : mapping of kind to columns
        The tables of a chunk (file name prefix -> their columns), in the
        order they are written; a chunk is complete when all are there.
    what : str
        What the run is, for messages (``"Monte-Carlo run"``, ``"evaluation"``).
    """

    out: Path
    key: str
    kinds: Mapping[str, Sequence[str]]
    what: str
    bad: dict[str, str] = field(default_factory=dict, init=False)

    def _chunks(self) -> dict[str, dict[str, Path]]:
        """Part files by chunk number and kind (temporary, dot-named files ignored)."""
        chunks: dict[str, dict[str, Path]] = {}
        for path in sorted((self.out / PARTS).glob("*.parquet")):
            match = _PART.fullmatch(path.name)
            if match and match["kind"] in self.kinds:
                chunks.setdefault(match["chunk"], {})[match["kind"]] = path
        return chunks

    def _read_part(self, path: Path, kind: str) -> pd.DataFrame | str:
        """One part's rows, or why it is unusable."""
        try:
            table = pd.read_parquet(path)
        except Exception as exc:  # pyarrow's ArrowInvalid, OSError, ...: a damaged file
            return f"unreadable, corrupted or truncated ({type(exc).__name__})"
        columns = list(self.kinds[kind])
        if set(table.columns) != set(columns):
            missing = sorted(set(columns) - set(table.columns))
            extra = sorted(set(table.columns) - set(columns))
            what = "; ".join(
                s
                for s in (
                    f"missing {', '.join(missing)}" if missing else "",
                    f"unexpected {', '.join(extra)}" if extra else "",
                )
                if s
            )
            return f"wrong schema ({what})"
        numbers = table[self.key]
        if not pd.api.types.is_integer_dtype(numbers) or (len(numbers) and numbers.min() < 0):
            return f"wrong schema (column {self.key} is not whole numbers >= 0)"
        return table[columns]

    def read(self, kind: str | None = None) -> pd.DataFrame:
        """The rows of one kind (default the last) from the complete, valid chunks.

        Parameters
        ----------
        kind : str, optional
            Which table.

        Returns
        -------
        DataFrame
            Empty, with the kind's columns, when no chunk is usable. Unusable
            parts are recorded in :attr:`bad` (relative name -> reason).
        """
        kind = list(self.kinds)[-1] if kind is None else kind
        tables = []
        for number, files in self._chunks().items():
            read = {k: self._read_part(files[k], k) if k in files else "missing" for k in files}
            read |= {k: "missing" for k in self.kinds if k not in files}
            problems = {k: r for k, r in read.items() if isinstance(r, str)}
            if problems:
                for k, reason in problems.items():
                    if reason != "missing":
                        self.bad[f"{PARTS}/{k}-{number}.parquet"] = reason
                continue
            tables.append(read[kind])
        if not tables:
            return pd.DataFrame(columns=list(self.kinds[kind]))
        return pd.concat(tables, ignore_index=True)

    def warn_bad(self) -> None:
        """One :class:`~geotrack.errors.GeotrackWarning` per unusable part (:attr:`bad`)."""
        for name, reason in self.bad.items():
            warnings.warn(
                GeotrackWarning(
                    f"{self.out / name}: {reason}; its chunk of the {self.what} is computed again"
                ),
                stacklevel=3,
            )

    def keeps(self, name: str) -> bool:
        """Whether ``name`` is a checkpoint to carry into the run's output set (not a bad part)."""
        return is_checkpoint(name) and name not in self.bad

    def check_resume(self, spec: Resumable, resume: bool) -> set[int]:
        """The items already checkpointed that this run may reuse (nothing is written).

        Checkpoints of another run are never mixed in or overwritten: without
        ``resume`` any checkpoint is an error, with it the recorded run must
        agree (``spec.resume_conflict``). Unusable parts are recorded in
        :attr:`bad` (:meth:`warn_bad` says them).

        Raises
        ------
        InputError
            Checkpoints without ``resume``; an unreadable or different ``run.json``.
        """
        rows = self.read()
        if not (len(rows) or self.bad):
            return set()
        if not resume:
            kind, noun = self.what.rpartition(" ")[0] or self.what, self.what.split()[-1]
            raise InputError(
                f"{self.out}: already holds {kind} results; pass resume to continue that "
                f"{noun}, or another out_dir",
                params=("resume", "out_dir"),
            )
        run_json = self.out / RUN_JSON
        try:
            recorded = json.loads(run_json.read_text())
        except (OSError, ValueError) as exc:
            article = "an" if self.what[0] in "aeiou" else "a"
            raise InputError(f"{run_json}: not {article} {self.what} description ({exc})") from None
        conflict = spec.resume_conflict(recorded, str(run_json))
        if conflict is not None:
            raise conflict
        return set(rows[self.key].astype(int))

    def write(self, spec: Resumable, tables: Mapping[str, pd.DataFrame]) -> Path:
        """Checkpoint one finished chunk: ``run.json``, then its parts in kind order.

        The folder is created with its first checkpoint (a run that computes
        nothing creates nothing); every file is written atomically.

        Parameters
        ----------
        spec : Resumable
            The run (``run.json``).
        tables : mapping of kind to DataFrame
            The chunk's tables (every kind); the chunk is named after its first item.

        Returns
        -------
        Path
            The last part written.
        """
        last = list(self.kinds)[-1]
        first = int(tables[last][self.key].min())
        (self.out / PARTS).mkdir(parents=True, exist_ok=True)
        write_json(self.out / RUN_JSON, spec.to_dict())
        path = self.out
        for kind in self.kinds:
            path = self.out / PARTS / f"{kind}-{first:07d}.parquet"
            with atomic_path(path) as tmp:
                tables[kind].to_parquet(tmp, index=False)
            self.bad.pop(f"{PARTS}/{path.name}", None)
        return path
