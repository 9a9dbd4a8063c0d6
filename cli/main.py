"""The ``geotrack`` command: a click group and its error boundary.

Subcommands live in their own modules and are registered in
:data:`SUBCOMMANDS` (one line each, ``"name": "module:attribute"``); they are
imported only when used, so ``geotrack --help`` stays fast.

Exit status: 0 on success; 2 on bad input (:class:`geotrack.errors.InputError`
or a click usage error) with one line ``geotrack: error: <message>`` on
stderr; 2 also on an error of the machine (a full disk, memory or address space
exhausted: :func:`environment_error`); 1 on any other error, with a one-line
message (the traceback too with ``--debug`` or ``GEOTRACK_DEBUG=1``); 130
when interrupted, with the one line ``geotrack: interrupted``. The boundary
exits through :class:`SystemExit` even when the group is run with
``standalone_mode=False``.

While a subcommand runs, warnings and log records speak the same way
(:func:`quiet_libraries`): a :class:`~geotrack.errors.GeotrackWarning` is one
line ``geotrack: warning: <message>``; other libraries' warnings (rasterio's
NotGeoreferencedWarning, NumPy's RuntimeWarning, pyogrio's UserWarning, ...)
and their log records up to ERROR (Dask's, GDAL's) are not shown, unless
``--debug``.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.metadata
import logging
import os
import sys
import traceback
import warnings
from collections.abc import Iterator
from typing import Any, NoReturn

import click
from geotrack_cli.messages import cli_message

from geotrack.errors import GeotrackWarning, InputError, is_no_space
from geotrack.limits import budget_note, format_bytes, memory_budget

# click >= 8.2 signals "no arguments: show the help" with this UsageError subclass;
# it must keep click's own handling (print the help).
_NO_ARGS_IS_HELP: tuple[type[BaseException], ...] = tuple(
    e for e in [getattr(click.exceptions, "NoArgsIsHelpError", None)] if e is not None
)
#: Exceptions the error boundary leaves to click: a normal exit, the no-arguments help.
_PASS_THROUGH: tuple[type[BaseException], ...] = (click.exceptions.Exit, *_NO_ARGS_IS_HELP)

#: Subcommand name -> ``"module:attribute"`` of its click command.
SUBCOMMANDS: dict[str, str] = {
    "info": "geotrack_cli.info:info",
    "plan": "geotrack_cli.plan:plan",
    "replan": "geotrack_cli.replan:replan",
    "demo": "geotrack_cli.demo:demo",
    "montecarlo": "geotrack_cli.montecarlo:montecarlo",
    "simulate": "geotrack_cli.simulate:simulate_command",
    "track": "geotrack_cli.track:track",
    "sim-vehicle": "geotrack_cli.sim_vehicle:sim_vehicle",
    "sim-target": "geotrack_cli.sim_target:sim_target",
    "visibility": "geotrack_cli.visibility:visibility",
    "mesh": "geotrack_cli.mesh:mesh",
    "report": "geotrack_cli.report:report",
}


def _one_line(text: object) -> str:
    """``text`` with its whitespace (newlines included) collapsed to single spaces."""
    return " ".join(str(text).split())


@contextlib.contextmanager
def quiet_libraries(debug: bool) -> Iterator[None]:
    """Warnings as one ``geotrack: warning:`` line (geotrack's own) or nothing (others');
    log records up to ERROR not shown (geotrack logs nothing; Dask and GDAL do);
    everything as usual with ``debug``.

    Parameters
    ----------
    debug : bool
        Show other libraries' warnings and logs as they come.
    """

    def show(
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        file: Any = None,
        line: str | None = None,
    ) -> None:
        if issubclass(category, GeotrackWarning):
            text = cli_message(message) if isinstance(message, Warning) else message
            click.echo(f"geotrack: warning: {_one_line(text)}", err=True)
        elif debug:
            sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))

    with warnings.catch_warnings():
        warnings.showwarning = show
        if not debug:
            logging.disable(logging.ERROR)
        try:
            yield
        finally:
            logging.disable(logging.NOTSET)


def environment_error(exc: BaseException) -> str | None:
    """The one line of an error of the machine rather than of geotrack, else None: a full
    disk (``no space left on <path>``), memory or address space exhausted (an Embree
    ``Out of Memory`` under ``ulimit -v``)."""
    if is_no_space(exc):
        where = getattr(exc, "filename", None)
        return f"no space left on {where or 'the disk being written'}"
    if isinstance(exc, MemoryError) or "out of memory" in str(exc).lower():
        return (
            f"out of memory; the memory budget is {format_bytes(memory_budget())} "
            f"{budget_note()}: read a smaller area or at a coarser resolution"
        )
    return None


def _fail(message: str, code: int) -> NoReturn:
    """Print ``geotrack: <message>`` on stderr and exit with ``code``."""
    click.echo(f"geotrack: {message}", err=True)
    sys.exit(code)


def _usage_error(exc: click.UsageError) -> NoReturn:
    """Report a click usage error on one line, with a pointer to ``--help``; exit 2."""
    hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
    _fail(f"error: {_one_line(exc.format_message())}{hint}", exc.exit_code)


class GeotrackGroup(click.Group):
    """A click group with lazily imported subcommands and the CLI error boundary."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        """Names of the eager and the lazily registered subcommands, sorted."""
        return sorted({*super().list_commands(ctx), *SUBCOMMANDS})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        """The subcommand ``cmd_name``, importing its module on first use."""
        if cmd_name in self.commands or cmd_name not in SUBCOMMANDS:
            return super().get_command(ctx, cmd_name)
        module, _, attribute = SUBCOMMANDS[cmd_name].partition(":")
        command = getattr(importlib.import_module(module), attribute)
        self.add_command(command, cmd_name)
        return command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """List the subcommands in ``--help``; one whose module fails to import is shown so."""
        names = self.list_commands(ctx)
        limit = formatter.width - 6 - max(map(len, names), default=0)
        rows = []
        for name in names:
            try:
                command = self.get_command(ctx, name)
            except Exception as exc:
                rows.append((name, f"(unavailable: {type(exc).__name__}: {_one_line(exc)})"))
                continue
            if command is not None and not command.hidden:
                rows.append((name, command.get_short_help_str(limit)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)

    def make_context(
        self,
        info_name: str | None,
        args: list[str],
        parent: click.Context | None = None,
        **extra: Any,
    ) -> click.Context:
        """Parse the group's own options; a usage error becomes one line and exit 2."""
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except _NO_ARGS_IS_HELP:
            raise
        except click.UsageError as exc:
            _usage_error(exc)

    def invoke(self, ctx: click.Context) -> Any:
        """Run the subcommand; map its exceptions to one-line messages and exit codes."""
        debug = ctx.params.get("debug") or os.environ.get("GEOTRACK_DEBUG", "") not in ("", "0")
        try:
            with quiet_libraries(bool(debug)):
                return super().invoke(ctx)
        except _PASS_THROUGH:
            raise
        except click.UsageError as exc:
            _usage_error(exc)
        except click.ClickException as exc:  # e.g. click.FileError
            _fail(f"error: {_one_line(exc.format_message())}", exc.exit_code)
        except InputError as exc:
            if debug:
                traceback.print_exc()
            _fail(f"error: {_one_line(cli_message(exc))}", 2)
        except (KeyboardInterrupt, click.Abort):
            _fail("interrupted", 130)
        except BrokenPipeError:
            raise  # stdout closed early (| head): click exits quietly
        except Exception as exc:
            if _interrupted(exc):
                # Ctrl-C inside an extension's import (pybind11 raises ImportError from
                # it): the half-initialised Open3D's exit handlers would print its memory
                # statistics on stdout and make the status 1, so leave without them
                click.echo("geotrack: interrupted", err=True)
                sys.stdout.flush()
                os._exit(130)
            if debug:
                traceback.print_exc()
            said = environment_error(exc)
            if said is not None:
                _fail(f"error: {said}", 2)
            hint = "" if debug else " (run with --debug for the traceback)"
            _fail(f"internal error: {type(exc).__name__}: {_one_line(exc)}{hint}", 1)


def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` was caused by a Ctrl-C: a KeyboardInterrupt in its chain of causes.

    A Ctrl-C while a pybind11 extension initialises (``import open3d``) comes out as
    ``ImportError: initialization failed`` raised *from* the KeyboardInterrupt.

    Examples
    --------
    >>> try:
    ...     try:
    ...         raise KeyboardInterrupt
    ...     except KeyboardInterrupt as stop:
    ...         raise ImportError("initialization failed") from stop
    ... except ImportError as exc:
    ...     _interrupted(exc), _interrupted(ImportError("no module"))
    (True, False)
    """
    seen: set[int] = set()
    link: BaseException | None = exc
    while link is not None and id(link) not in seen:
        if isinstance(link, KeyboardInterrupt):
            return True
        seen.add(id(link))
        link = link.__cause__ or link.__context__
    return False


@click.group(cls=GeotrackGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(importlib.metadata.version("geotrack"), prog_name="geotrack")
@click.option(
    "--debug",
    is_flag=True,
    help="Show the traceback of internal errors (or set GEOTRACK_DEBUG=1).",
)
def cli(debug: bool) -> None:
    """geotrack: UAV orbits that keep a moving ground target in line of sight.

    Plans orbits (circles or loiter shapes) over real cities and terrain with
    Kim & Kim's method and exact ray-cast line of sight, and flies them, or
    free-form paths, against a moving target in a closed loop. Run 'geotrack
    COMMAND --help' for a command's options.
    """
    # ``--debug`` is read from the context by GeotrackGroup.invoke.
