"""What the command line prints besides its results' files.

- :func:`warn`: one ``geotrack: warning:`` line on stderr.
- :func:`to_json` / :func:`echo_json`: the ``--json`` output on stdout.
- :func:`progress`: a tqdm progress bar on stderr, off when stderr is not a
  terminal (pipes, CI) or with ``--quiet`` (:func:`quiet_option`);
  :func:`activity`: a bar whose clock ticks through one long step;
  :func:`frame_counter`: a bar advanced by matplotlib's animation writers.
"""

from __future__ import annotations

import json
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import click
from tqdm import tqdm


def warn(message: str) -> None:
    """Print ``geotrack: warning: <message>`` (one line) on stderr."""
    click.echo(f"geotrack: warning: {message}", err=True)


def _jsonable(obj: Any) -> Any:
    """``json.dumps`` fallback for NumPy scalars/arrays (``tolist``), paths, sets and counters."""
    if callable(getattr(obj, "tolist", None)):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, set | frozenset):
        return sorted(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def to_json(obj: Any) -> str:
    """Indented JSON text of ``obj`` (NumPy values converted; NaN/inf rejected)."""
    return json.dumps(obj, indent=2, allow_nan=False, default=_jsonable)


def echo_json(obj: Any) -> None:
    """Print ``obj`` as indented JSON on stdout."""
    click.echo(to_json(obj))


#: Key of the ``--quiet`` flag in the click context's ``meta``.
QUIET = "geotrack.quiet"
#: Seconds between two redraws of an :func:`activity` bar.
ACTIVITY_REFRESH_S = 0.5


def _set_quiet(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    if value:
        ctx.meta[QUIET] = True


def quiet_option(command: Callable) -> Callable:
    """Decorator adding ``--quiet`` / ``-q``: no progress bars (kept in the click context)."""
    return click.option(
        "--quiet",
        "-q",
        is_flag=True,
        expose_value=False,
        callback=_set_quiet,
        help="No progress bars (they are shown only on a terminal anyway).",
    )(command)


def progress_enabled() -> bool:
    """Whether progress bars are shown: stderr is a terminal and ``--quiet`` was not given."""
    ctx = click.get_current_context(silent=True)
    quiet = ctx is not None and bool(ctx.meta.get(QUIET))
    return sys.stderr.isatty() and not quiet


def progress(iterable: Iterable | None = None, *, total: int | None = None, desc: str = "") -> tqdm:
    """A tqdm progress bar on stderr, shown only when :func:`progress_enabled`.

    Parameters
    ----------
    iterable : iterable, optional
        Items to iterate over; or use the bar manually with ``update(n)``.
    total : int, optional
        Number of steps (default ``len(iterable)`` when available).
    desc : str
        Label shown before the bar.

    Returns
    -------
    tqdm
        Iterate over it, or use it as a context manager and call ``update``.
    """
    return tqdm(
        iterable,
        total=total,
        desc=desc,
        file=sys.stderr,
        disable=not progress_enabled(),
        dynamic_ncols=True,
        leave=False,
    )


@contextmanager
def activity(desc: str) -> Iterator[tqdm]:
    """A bar for one long step of unknown length: its label and a clock that ticks.

    The bar is redrawn every :data:`ACTIVITY_REFRESH_S` seconds by a helper
    thread (the step itself reports nothing) and removed when the step ends.
    """
    with progress(total=1, desc=desc) as bar:
        done = threading.Event()

        def tick() -> None:
            while not done.wait(ACTIVITY_REFRESH_S):
                bar.refresh()

        clock = threading.Thread(target=tick, daemon=True)
        if not bar.disable:
            clock.start()
        try:
            yield bar
        finally:
            done.set()
            if clock.is_alive():
                clock.join()
        bar.update(1)


def frame_counter(bar: tqdm) -> Callable[[int, int], None]:
    """A ``progress_callback(i, n)`` (matplotlib's animation writers) advancing ``bar``."""

    def advance(i: int, n: int) -> None:
        bar.total = n
        bar.update(1)

    return advance


__all__ = [
    "activity",
    "echo_json",
    "frame_counter",
    "progress",
    "progress_enabled",
    "quiet_option",
    "to_json",
    "warn",
]
