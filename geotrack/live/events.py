"""The events of a live run: one JSON object per line in ``events.jsonl``, and to the console.

Every event has ``t`` (mission s), ``wall`` (UNIX s) and ``event`` (its kind:
``start``, ``shape``, ``vehicle``, ``link_lost``, ``link_restored``, ``fix``,
``malformed``, ``decision``, ``late``, ``skipped``, ``command``, ``ack``,
``refused``, ``safety``, ``control``, ``target_lost``, ``target_found``,
``source_silent``, ``source_back``, ``statustext``, ``stop``, ``metrics``); the
ones the operator must hear of carry ``"level": "warning"`` and a one-line
``message``. Listeners (the console: a status table, or ``--json`` lines)
receive each event as it is logged.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from geotrack.outputs.atomic import jsonable

#: A console or test listener: called with each event.
Listener = Callable[[dict], None]


class EventLog:
    """Log events to ``events.jsonl`` (optional) and hand them to listeners.

    Parameters
    ----------
    now : callable
        Mission time now (s), e.g. ``MissionClock.now``.
    path : path-like, optional
        The ``events.jsonl`` file (created or truncated).
    """

    def __init__(self, now: Callable[[], float], path: str | os.PathLike | None = None) -> None:
        self.now = now
        self.path = None if path is None else Path(path)
        self._file = None if self.path is None else self.path.open("w", encoding="utf-8")
        self.listeners: list[Listener] = []
        self.counts: dict[str, int] = {}

    def emit(self, kind: str, *, message: str | None = None, warning: bool = False,
             **fields: Any) -> dict:  # fmt: skip
        """Log one event; its dict (as written).

        Parameters
        ----------
        kind : str
            The event's kind.
        message : str, optional
            One line for the operator.
        warning : bool
            The operator must hear of it (``"level": "warning"``).
        **fields
            The event's data (JSON-ready after :func:`~geotrack.outputs.atomic.jsonable`).
        """
        event: dict[str, Any] = {"t": round(self.now(), 3), "wall": round(time.time(), 3),
                                 "event": kind}  # fmt: skip
        if warning:
            event["level"] = "warning"
        if message is not None:
            event["message"] = " ".join(str(message).split())
        event.update(jsonable(fields))
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if self._file is not None:
            self._file.write(json.dumps(event, allow_nan=False) + "\n")
            self._file.flush()
        for listen in self.listeners:
            listen(event)
        return event

    def warn(self, kind: str, message: str, **fields: Any) -> dict:
        """Log a warning event (one line ``message``)."""
        return self.emit(kind, message=message, warning=True, **fields)

    def close(self) -> None:
        """Close the file."""
        if self._file is not None and not self._file.closed:
            self._file.close()


def read_events(path: str | os.PathLike) -> list[dict]:
    """The events of an ``events.jsonl`` file, in order."""
    with Path(path).open(encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]
