"""Hostile inputs for the bad-input tests (issue 26): JSON documents mutated by Hypothesis,
a watch on memory and child processes, and the check of one CLI run's answer.

:func:`mutations` draws edits of a valid JSON document (a CityJSON model, a GeoJSON
track, a mesh sidecar): a value replaced by any JSON value (other types, ``null``,
nested structures, huge, negative or fractional numbers, non-finite ones written as
``NaN`` / ``Infinity`` / ``1e400``), a key or an item removed, an item repeated or a
list emptied. :func:`apply` makes the edited text. :class:`Watch` samples the resident
memory of this process while a command runs (psutil) and lists the child processes it
leaves.
"""

from __future__ import annotations

import copy
import json
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import psutil
from hypothesis import strategies as st

#: Largest growth (bytes) of this process's resident memory while one hostile input is
#: read: tiny inputs need tens of MB; a reader that trusts a count in the file would not
#: stop there.
MEMORY_BOUND = 1 << 30

leaf = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**40), 2**40),
    st.sampled_from([0, -1, 1, 2**31, 10**6]),
    st.floats(allow_nan=False, allow_infinity=False, width=64),
    st.sampled_from([0.5, -0.0, 1e-300, 1e300]),
    st.text(max_size=6),
)
#: Any JSON value (a few levels deep).
json_value = st.recursive(
    leaf,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=8,
)
#: Numbers that are not JSON numbers, written into the text as they come.
NON_FINITE_TOKENS = ["NaN", "Infinity", "-Infinity", "1e400", "-1e400"]


def paths(doc: object, prefix: tuple = ()) -> list[tuple]:
    """Every path (keys and positions) of a JSON document, the root excluded."""
    out = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.append((*prefix, k))
            out += paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out.append((*prefix, i))
            out += paths(v, (*prefix, i))
    return out


@dataclass(frozen=True)
class Edit:
    """One edit at ``path``: ``op`` is replace, delete, repeat, empty or token."""

    path: tuple
    op: str
    value: object = None


def mutations(doc: object, max_edits: int = 3) -> st.SearchStrategy[list[Edit]]:
    """Lists of 1 to ``max_edits`` edits of ``doc`` (paths taken from the document itself)."""
    where = paths(doc)
    edit = st.one_of(
        st.builds(Edit, st.sampled_from(where), st.just("replace"), json_value),
        st.builds(Edit, st.sampled_from(where), st.sampled_from(["delete", "repeat", "empty"])),
        st.builds(
            Edit, st.sampled_from(where), st.just("token"), st.sampled_from(NON_FINITE_TOKENS)
        ),
    )
    return st.lists(edit, min_size=1, max_size=max_edits)


_TOKEN = "__geotrack_token_{}__"


def apply(doc: object, edits: list[Edit]) -> str:
    """The JSON text of ``doc`` with ``edits`` made (an edit whose path no longer exists is
    skipped); ``token`` edits put a bare non-JSON number in place of the value."""
    d = copy.deepcopy(doc)
    tokens: dict[str, str] = {}
    for n, e in enumerate(edits):
        parent, key = _parent(d, e.path)
        if parent is None:
            continue
        if e.op == "replace":
            parent[key] = copy.deepcopy(e.value)
        elif e.op == "delete":
            del parent[key]
        elif e.op == "repeat" and isinstance(parent, list):
            parent.insert(key, copy.deepcopy(parent[key]))
        elif e.op == "empty" and isinstance(parent[key], list | dict):
            parent[key] = type(parent[key])()
        elif e.op == "token":
            marker = _TOKEN.format(n)
            tokens[json.dumps(marker)] = str(e.value)
            parent[key] = marker
    text = json.dumps(d)
    for quoted, token in tokens.items():
        text = text.replace(quoted, token)
    return text


def _parent(doc: object, path: tuple) -> tuple[object, object]:
    node = doc
    for key in path[:-1]:
        try:
            node = node[key]  # type: ignore[index]
        except (KeyError, IndexError, TypeError):
            return None, None
    key = path[-1]
    if isinstance(node, dict) and key in node:
        return node, key
    if isinstance(node, list) and isinstance(key, int) and key < len(node):
        return node, key
    return None, None


@dataclass
class Watch:
    """The peak growth of this process's resident memory over a block, and the child
    processes alive at its end that were not before it."""

    baseline: int = 0
    peak: int = 0
    children_before: set[int] = field(default_factory=set)
    left: list[str] = field(default_factory=list)

    @property
    def growth(self) -> int:
        """Peak resident memory above the baseline (bytes)."""
        return max(self.peak - self.baseline, 0)


class watching:  # noqa: N801 - used as a context manager, like contextlib's
    """``with watching() as w: ...`` fills a :class:`Watch` (RSS sampled every 10 ms)."""

    def __enter__(self) -> Watch:
        self.proc = psutil.Process()
        self.watch = Watch(self.proc.memory_info().rss)
        self.watch.peak = self.watch.baseline
        self.watch.children_before = {c.pid for c in self.proc.children(recursive=True)}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._sample, daemon=True)
        self.thread.start()
        return self.watch

    def _sample(self) -> None:
        while not self.stop.wait(0.01):
            self.watch.peak = max(self.watch.peak, self.proc.memory_info().rss)

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()
        self.watch.peak = max(self.watch.peak, self.proc.memory_info().rss)
        now = self.proc.children(recursive=True)
        self.watch.left = [
            " ".join(c.cmdline()[-2:])
            for c in now
            if c.pid not in self.watch.children_before and not _is_resource_tracker(c)
        ]


def _is_resource_tracker(proc: psutil.Process) -> bool:
    """Whether ``proc`` is multiprocessing's resource tracker: one helper per interpreter,
    started with its first worker process and alive as long as the interpreter (not a
    worker left behind)."""
    try:
        return any("multiprocessing.resource_tracker" in part for part in proc.cmdline())
    except psutil.NoSuchProcess:
        return False


def one_line_or_success(result: object) -> str | None:
    """The error line of a refused CliRunner run (checked: exit 2, exactly one
    ``geotrack: error:`` line on stderr, no traceback), or None for a success (exit 0,
    nothing on stderr but ``geotrack: warning:`` lines)."""
    code = result.exit_code  # type: ignore[attr-defined]
    err = result.stderr  # type: ignore[attr-defined]
    assert code in (0, 2), (code, result.output)  # type: ignore[attr-defined]
    assert "Traceback" not in result.output  # type: ignore[attr-defined]
    lines = err.splitlines()
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("geotrack: error: "), err
        return lines[0]
    assert all(line.startswith("geotrack: warning: ") for line in lines), err
    return None


def files_of(folder: Path) -> Iterator[Path]:
    """Every file below ``folder``."""
    return (p for p in sorted(folder.rglob("*")) if p.is_file())
