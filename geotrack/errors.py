"""Exceptions raised by geotrack.

The CLI maps :class:`InputError` (and its subclasses) to exit status 2 with a
one-line message and no traceback; every other exception is an internal error
(exit status 1).
"""

from __future__ import annotations

from collections.abc import Sequence


class GeotrackError(Exception):
    """Base class of every error geotrack raises on purpose."""


class InputError(GeotrackError, ValueError):
    """Bad user input: a missing or unreadable file, a wrong CRS, a target
    outside the map, ...

    The message is one line that names the file (where there is one) and the
    problem, e.g. ``"buildings.geojson: file has no CRS; pass crs=..."``.
    Parameters are named as the library names them (``n_scenarios``,
    ``resume``); ``params`` lists the ones the message names, so that a front
    end can say them its own way (the CLI shows ``--scenarios``, ``--resume``).

    Parameters
    ----------
    message : str
        The one-line message.
    params : sequence of str
        Library parameter names that appear in ``message``.
    """

    def __init__(self, message: str, *, params: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.params = tuple(params)


class InfeasibleError(InputError):
    """No orbit satisfies the constraints (clearance, no-fly zones, range).

    The message says what would make the problem feasible, e.g. the lowest
    altitude at which an orbit clears the obstacles.
    """
