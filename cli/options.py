"""The click types and the small options every command shares.

- ``FINITE``, ``POSITIVE``, ``RADIUS`` (finite numbers: NaN and infinities
  are refused; built with :func:`geotrack_cli.params.finite`), ``SEED``,
  ``EXISTING_FILE``.
- :func:`target_option`: ``--target LON,LAT``, given at most once (or repeated,
  for ``plan``).
- :func:`out_option`: ``--out`` (a folder, or a file).
- :func:`json_option`: ``--json`` machine-readable stdout
  (:func:`geotrack_cli.console.echo_json` prints it).
- :func:`clock_options` / :func:`mission_clock`: the live commands' ``--speedup`` and
  ``--clock-start``.
- :func:`flight_options`: the UAVs' flight model (``--wind``, ``--turn-radius``,
  ``--climb-rate`` and ``--dt``) of ``simulate``, ``track`` and ``sim-vehicle``.

The other shared options: :mod:`geotrack_cli.map_options` (the map files),
:mod:`geotrack_cli.planner_options` (planner, sensor, missions),
:mod:`geotrack_cli.console` (``--quiet``, progress bars, warnings, JSON).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
from geotrack_cli.params import finite, parse_coordinates

from geotrack.limits import MAX_AIRSPEED_MPS, MAX_DT_S, MAX_RADIUS_M, MIN_RADIUS_M

if TYPE_CHECKING:
    from geotrack.live.clock import MissionClock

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
            f"given {len(value)} times: several targets are not supported by this command "
            "yet, give one",
            ctx,
            param,
        )
    return value[0] if value else None


def target_option(*, required: bool, help: str, several: bool = False) -> Callable:
    """Decorator adding ``--target LON,LAT`` (parameter ``target``).

    With ``several`` it may be repeated (parameter ``target``: a tuple of
    str, the texts as typed); otherwise ``target`` is a str or None and a
    repeated ``--target`` is a usage error (exit 2): one target per run of
    that command.
    """
    return click.option(
        "--target",
        "target",
        multiple=True,
        required=required,
        metavar="LON,LAT",
        callback=None if several else _one_target,
        help=help,
    )


def out_option(
    default: str | None = None,
    *,
    file: bool = False,
    help: str | None = None,
    optional: bool = False,
) -> Callable:
    """Decorator adding ``--out`` (a :class:`~pathlib.Path`): an output folder, or a file.

    Parameters
    ----------
    default : str, optional
        Default folder; None makes ``--out`` required (unless ``optional``).
    file : bool
        ``--out`` names a file (``visibility``, ``mesh``), not a folder.
    help : str, optional
        Help text (default: the folder's).
    optional : bool
        Without a default, ``--out`` may be left out (``out`` is then None).
    """
    # no ``default=None``: click 8.3+ takes an explicit None as a default, and a required
    # option with a default is never missing
    defaults: dict[str, Any] = {} if default is None else {"default": default, "show_default": True}
    return click.option(
        "--out",
        "out",
        type=click.Path(file_okay=file, dir_okay=not file, path_type=Path),
        required=default is None and not optional,
        help=help or "Output folder (created if missing; its content is replaced as a whole).",
        **defaults,
    )


def json_option(command: Callable) -> Callable:
    """Decorator adding the ``--json`` flag (parameter ``as_json``)."""
    return click.option(
        "--json", "as_json", is_flag=True, help="Print machine-readable JSON on stdout."
    )(command)


def parse_wind(text: str) -> tuple[float, float]:
    """``"E,N"`` (m/s) -> ``(east, north)``; :class:`click.BadParameter` when malformed."""
    try:
        east, north = parse_coordinates(text, 2, "xy")
    except ValueError as exc:
        raise click.BadParameter(f"{exc} (expected E,N in m/s)", param_hint="'--wind'") from None
    return east, north


def clock_options(start_help: str) -> Callable:
    """Decorator adding the live commands' mission clock: ``--speedup F`` (parameter
    ``speedup``) and ``--clock-start UNIX_S`` (``clock_start``, None: now);
    :func:`mission_clock` makes the clock."""
    from geotrack.live.clock import MAX_SPEEDUP

    def decorate(command: Callable) -> Callable:
        command = click.option("--clock-start", type=finite(0), metavar="UNIX_S",
                               help=f"UNIX time of mission time 0 ({start_help}) "
                                    "[default: now].")(command)  # fmt: skip
        return click.option("--speedup", type=finite(0, MAX_SPEEDUP, min_open=True),
                            default=1.0, show_default=True, metavar="F",
                            help="Mission seconds per wall second (a SITL or sim-vehicle run "
                                 "faster).")(command)  # fmt: skip

    return decorate


def mission_clock(speedup: float, clock_start: float | None) -> MissionClock:
    """The mission clock of :func:`clock_options` (started now when no start is given)."""
    from geotrack.live.clock import MissionClock

    return MissionClock(speedup, time.time() if clock_start is None else clock_start)


def flight_options(*, dt: bool = True) -> Callable:
    """Decorator adding the UAVs' flight model: ``--wind E,N`` (parameter ``wind``, a tuple of
    m/s), ``--turn-radius`` (``turn_radius``, m), ``--climb-rate`` (``climb_rate``, m/s) and,
    with ``dt``, ``--dt`` (``dt_s``, s)."""
    from geotrack.closedloop import SimConfig
    from geotrack.closedloop.flight import FixedWing

    decorators = [
        click.option("--wind", default="0,0", show_default=True, metavar="E,N",
                     callback=lambda ctx, param, value: parse_wind(value),
                     help="Steady wind (m/s) blowing towards east, north."),
        click.option("--turn-radius", type=finite(0, MAX_RADIUS_M, min_open=True),
                     default=FixedWing.min_turn_radius_m, show_default=True, metavar="M",
                     help="UAV minimum turn radius (m)."),
        click.option("--climb-rate", type=finite(0, MAX_AIRSPEED_MPS, min_open=True),
                     default=FixedWing.climb_rate_mps, show_default=True, metavar="MPS",
                     help="UAV maximum climb rate (m/s)."),
    ]  # fmt: skip
    if dt:
        decorators.append(
            click.option(
                "--dt",
                "dt_s",
                type=finite(0, MAX_DT_S, min_open=True),
                default=SimConfig.dt_s,
                show_default=True,
                metavar="S",
                help="Line-of-sight and logging step (s).",
            )  # fmt: skip
        )

    def decorate(command: Callable) -> Callable:
        for add in reversed(decorators):
            command = add(command)
        return command

    return decorate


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
    "clock_options",
    "flight_options",
    "html_option",
    "json_option",
    "mission_clock",
    "out_option",
    "parse_wind",
    "target_option",
]
