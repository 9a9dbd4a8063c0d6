"""The click types and the small options every command shares.

- ``FINITE``, ``POSITIVE``, ``RADIUS`` (finite numbers: NaN and infinities
  are refused; built with :func:`geotrack_cli.params.finite`), ``SEED``,
  ``EXISTING_FILE``.
- :func:`target_option`: ``--target LON,LAT``, given at most once.
- :func:`out_option`: ``--out`` (a folder, or a file).
- :func:`json_option`: ``--json`` machine-readable stdout
  (:func:`geotrack_cli.console.echo_json` prints it).

The other shared options: :mod:`geotrack_cli.map_options` (the map files),
:mod:`geotrack_cli.planner_options` (planner, sensor, missions),
:mod:`geotrack_cli.console` (``--quiet``, progress bars, warnings, JSON).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import click
from geotrack_cli.params import finite

from geotrack.limits import MAX_RADIUS_M, MIN_RADIUS_M

#: Click type of an input file that must exist (a :class:`~pathlib.Path`).
EXISTING_FILE = click.Path(exists=True, dir_okay=False, path_type=Path)
#: Click type of any finite number.
FINITE = finite()
#: Click type of a finite, strictly positive number (metres, seconds, m/s).
POSITIVE = finite(0, min_open=True)
#: Click type of an orbit radius (m), within :mod:`geotrack.limits`.
RADIUS = finite(MIN_RADIUS_M, MAX_RADIUS_M)
#: Click type of a random seed: numpy's seeds are non-negative integers.
SEED = click.IntRange(min=0)


def _one_target(ctx: click.Context, param: click.Parameter, value: tuple[str, ...]) -> str | None:
    """The one ``--target`` given (None when absent); several are a usage error."""
    if len(value) > 1:
        raise click.BadParameter(
            f"given {len(value)} times: planning for several targets is not supported yet, "
            "give one",
            ctx,
            param,
        )
    return value[0] if value else None


def target_option(*, required: bool, help: str) -> Callable:
    """Decorator adding ``--target LON,LAT`` (parameter ``target``, a str or None).

    A repeated ``--target`` is a usage error (exit 2): one target per run
    until several can be planned for.
    """
    return click.option(
        "--target",
        "target",
        multiple=True,
        required=required,
        metavar="LON,LAT",
        callback=_one_target,
        help=help,
    )


def out_option(
    default: str | None = None, *, file: bool = False, help: str | None = None
) -> Callable:
    """Decorator adding ``--out`` (a :class:`~pathlib.Path`): an output folder, or a file.

    Parameters
    ----------
    default : str, optional
        Default folder; None makes ``--out`` required.
    file : bool
        ``--out`` names a file (``visibility``, ``mesh``), not a folder.
    help : str, optional
        Help text (default: the folder's).
    """
    return click.option(
        "--out",
        "out",
        type=click.Path(file_okay=file, dir_okay=not file, path_type=Path),
        default=default,
        required=default is None,
        show_default=default is not None,
        help=help or "Output folder (created if missing; its content is replaced as a whole).",
    )


def json_option(command: Callable) -> Callable:
    """Decorator adding the ``--json`` flag (parameter ``as_json``)."""
    return click.option(
        "--json", "as_json", is_flag=True, help="Print machine-readable JSON on stdout."
    )(command)


def html_option(command: Callable) -> Callable:
    """Decorator adding the ``--html`` flag (parameter ``html``): also write the report page."""
    return click.option(
        "--html",
        "html",
        is_flag=True,
        help="Also write report.html into the output set: one self-contained page (3-D map, "
        "layers, tables; nothing fetched), as 'geotrack report' writes it.",
    )(command)


__all__ = [
    "EXISTING_FILE",
    "FINITE",
    "POSITIVE",
    "RADIUS",
    "SEED",
    "html_option",
    "json_option",
    "out_option",
    "target_option",
]
