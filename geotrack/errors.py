"""Exceptions raised by geotrack.

The CLI maps :class:`InputError` (and its subclasses) to exit status 2 with a
one-line message and no traceback; every other exception is an internal error
(exit status 1). :class:`GeotrackWarning` is the one warning category meant for
the user.
"""

from __future__ import annotations

from collections.abc import Sequence


class GeotrackError(Exception):
    """Base class of every error geotrack raises on purpose."""


class InputError(GeotrackError, ValueError):
    """Bad user input: a missing or unreadable file, a wrong CRS, a target
    outside the map, ...

    The message is one line that names the file (where there is one) and the
    problem, e.g. ``"buildings.geojson: file has no CRS; say which it is in with crs"``.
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


class GeotrackWarning(UserWarning):
    """Something the user should know that does not stop the work (a capped
    option, a repaired input); the CLI prints it as one ``geotrack: warning:``
    line. Other libraries' warnings are not the user's business: the CLI hides
    them unless ``--debug``.

    Parameters
    ----------
    message : str
        The one-line message.
    params : sequence of str
        Library parameter names that appear in ``message`` (as for
        :class:`InputError`).
    """

    def __init__(self, message: str, *, params: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.params = tuple(params)


def fmt_number(value: float, decimals: int = 6) -> str:
    """A number for a message: at most ``decimals`` decimals, trailing zeros dropped,
    and powers of ten beyond ±1e9 (never a 300-digit number).

    Parameters
    ----------
    value : float
        The number (NaN and infinities are shown as ``nan``, ``inf``, ``-inf``).
    decimals : int
        Decimals kept for moderate magnitudes.

    Returns
    -------
    str
        E.g. ``"150"``, ``"-119.05"``, ``"0.000001"``, ``"1e+300"``.
    """
    x = float(value)
    if x != x or x in (float("inf"), float("-inf")):
        return str(x)
    if abs(x) >= 1e9 or (x != 0 and abs(x) < 10.0**-decimals):
        return f"{x:.4g}"
    text = f"{x:.{decimals}f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


class InfeasibleError(InputError):
    """No orbit satisfies the constraints (clearance, no-fly zones, range).

    The message says what would make the problem feasible, e.g. the lowest
    altitude at which an orbit clears the obstacles.
    """


class NoSpaceError(InputError):
    """The disk (or the user's quota) is full: one line ``no space left on <path>``.

    Raised by the output writers (:mod:`geotrack.outputs`) in place of the
    ``OSError`` (``ENOSPC``, ``EDQUOT``) or the library message (GDAL's
    ``_tiffWriteProc: No space left on device``) of a write that did not fit;
    the outputs are then left as they were.
    """


_NO_SPACE_TEXT = ("no space left on device", "disk quota exceeded")


def is_no_space(exc: BaseException | None) -> bool:
    """Whether ``exc`` (or an exception it was raised from) says the disk is full.

    >>> import errno
    >>> is_no_space(OSError(errno.ENOSPC, "No space left on device"))
    True
    >>> is_no_space(RuntimeError("_tiffWriteProc: No space left on device"))
    True
    >>> is_no_space(OSError(errno.EACCES, "Permission denied"))
    False
    """
    import errno

    seen = 0
    while exc is not None and seen < 10:
        if isinstance(exc, NoSpaceError):
            return True
        if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if any(text in str(exc).lower() for text in _NO_SPACE_TEXT):
            return True
        exc = exc.__cause__ or exc.__context__
        seen += 1
    return False


def no_space_error(exc: BaseException, path: object) -> NoSpaceError:
    """The :class:`NoSpaceError` of a write to ``path`` that ``exc`` (:func:`is_no_space`) cut."""
    if isinstance(exc, NoSpaceError):
        return exc
    return NoSpaceError(f"no space left on {path}")
