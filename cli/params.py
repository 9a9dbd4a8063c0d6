"""Click parameter types of the ``geotrack`` command line: coordinates, boxes, origins, foliage,
finite numbers (:class:`FiniteFloat`: NaN and infinities refused).

:class:`LonLat` and :class:`BBox` take ``LON,LAT`` and ``W,S,E,N``. Negative
(western / southern) values are accepted as typed: ``--target -73.95,40.77``
works because click always takes the token after an option as its value.
Hemisphere letters are accepted too (``73.95W,40.77N``). Give coordinates
through *options*, not positional arguments: a positional ``-73.95,40.77``
would be read as an option.
"""

from __future__ import annotations

import math
import re
from typing import TYPE_CHECKING, Any

import click

if TYPE_CHECKING:
    pass

_HEMISPHERE_SIGN = {"E": 1.0, "N": 1.0, "W": -1.0, "S": -1.0}
_NUMBER = re.compile(r"^\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*°?\s*([NSEWnsew]?)\s*$")


def parse_coordinates(text: str, n: int, axes: str) -> tuple[float, ...]:
    """Parse ``n`` comma-separated numbers (degrees or metres) from ``text``.

    Parameters
    ----------
    text : str
        For example ``"-73.95,40.77"`` or ``"73.95W, 40.77N"``.
    n : int
        Number of values expected.
    axes : str
        One letter per value, ``"x"`` (easting/longitude: E/W allowed) or
        ``"y"`` (northing/latitude: N/S allowed), used to check hemisphere
        letters.

    Returns
    -------
    tuple of float
        The values; a ``W`` or ``S`` suffix makes a value negative.

    Raises
    ------
    ValueError
        With a message saying what was expected.
    """
    parts = text.split(",")
    if len(parts) != n:
        raise ValueError(f"expected {n} comma-separated numbers, got {text!r}")
    values = []
    for part, axis in zip(parts, axes, strict=True):
        m = _NUMBER.match(part)
        if m is None:
            raise ValueError(f"{part.strip()!r} is not a number in {text!r}")
        value, letter = float(m.group(1)), m.group(2).upper()
        if letter:
            if letter not in ("EW" if axis == "x" else "NS"):
                raise ValueError(f"hemisphere {letter!r} is misplaced in {text!r}")
            if value < 0:
                raise ValueError(f"{part.strip()!r} has both a sign and a hemisphere in {text!r}")
            value *= _HEMISPHERE_SIGN[letter]
        if not math.isfinite(value):
            raise ValueError(f"{part.strip()!r} is not finite in {text!r}")
        values.append(value)
    return tuple(values)


class LonLat(click.ParamType):
    """Click type for ``LON,LAT`` in degrees -> ``(lon, lat)`` floats.

    Longitudes in [-180, 180] and latitudes in [-90, 90]; negative values
    (west, south) as typed, or with hemisphere letters.
    """

    name = "LON,LAT"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> tuple[float, float]:
        """Parse ``value``; a tuple passes through (defaults, programmatic calls)."""
        if isinstance(value, tuple):
            return value
        try:
            lon, lat = parse_coordinates(str(value), 2, "xy")
        except ValueError as exc:
            self.fail(f"{exc} (expected LON,LAT in degrees)", param, ctx)
        if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
            self.fail(f"{value!r} is outside lon [-180, 180], lat [-90, 90]", param, ctx)
        return lon, lat


class Interval(click.ParamType):
    """Click type for ``MIN,MAX`` (metres) -> ``(low, high)`` floats, ``low <= high``."""

    name = "MIN,MAX"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> tuple[float, float]:
        """Parse ``value``; a tuple passes through (defaults, programmatic calls)."""
        if isinstance(value, tuple):
            return value
        parts = str(value).split(",")
        try:
            low, high = (float(p) for p in parts)
        except ValueError:
            self.fail(f"expected MIN,MAX (two numbers, metres), got {value!r}", param, ctx)
        if not (math.isfinite(low) and math.isfinite(high) and low <= high):
            self.fail(f"{value!r} needs finite MIN <= MAX", param, ctx)
        return low, high


class BBox(click.ParamType):
    """Click type for ``W,S,E,N`` -> ``(west, south, east, north)`` floats.

    The values are degrees or CRS units (see ``--bbox-crs``); west < east and
    south < north are required.
    """

    name = "W,S,E,N"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> tuple[float, float, float, float]:
        """Parse ``value``; a tuple passes through (defaults, programmatic calls)."""
        if isinstance(value, tuple):
            return value
        try:
            w, s, e, n = parse_coordinates(str(value), 4, "xyxy")
        except ValueError as exc:
            self.fail(f"{exc} (expected W,S,E,N)", param, ctx)
        if not (w < e and s < n):
            self.fail(f"{value!r} needs west < east and south < north", param, ctx)
        return w, s, e, n


class Origin(click.ParamType):
    """Click type for ``X,Y`` or ``X,Y,Z`` -> a tuple of 2 or 3 floats (a mesh origin)."""

    name = "X,Y[,Z]"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> tuple[float, ...]:
        """Parse ``value``; a tuple passes through."""
        if isinstance(value, tuple):
            return value
        text = str(value)
        n = text.count(",") + 1
        try:
            return parse_coordinates(text, n if n in (2, 3) else 3, "xy" + "x" * (n == 3))
        except ValueError as exc:
            self.fail(f"{exc} (expected X,Y or X,Y,Z)", param, ctx)


class Foliage(click.ParamType):
    """Click type for ``opaque``, ``beer-lambert`` (the default K) or a K (1/m, > 0)."""

    name = "opaque|beer-lambert|K"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> str | float:
        """``"opaque"`` or a finite K > 0 (``beer-lambert``: the library's default K); the
        names in any case (``--help`` shows them upper-case)."""
        if isinstance(value, float):
            return value
        name = str(value).strip().lower()
        if name == "opaque":
            return name
        if name == "beer-lambert":
            from geotrack.io.vegetation import DEFAULT_EXTINCTION_PER_M

            return DEFAULT_EXTINCTION_PER_M
        try:
            k = float(value)
        except ValueError:
            self.fail(f"{value!r} is neither 'opaque' nor a number (1/m)", param, ctx)
        if not (math.isfinite(k) and k > 0):
            self.fail(f"{value!r}: the extinction coefficient must be finite and > 0", param, ctx)
        return k


class FiniteFloat(click.FloatRange):
    """Click type of a finite number in a range: NaN and infinities are refused.

    Click's own ``FloatRange`` lets ``nan`` through (every comparison with NaN
    is false) and ``inf`` too when there is no upper bound; every float
    option of geotrack uses this type instead.
    """

    name = "number"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        """Parse ``value`` as a float; refuse NaN and infinities, then check the range."""
        number = click.FLOAT.convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return super().convert(number, param, ctx)


def finite(
    min: float | None = None,  # noqa: A002 - click's own parameter names
    max: float | None = None,  # noqa: A002
    *,
    min_open: bool = False,
) -> FiniteFloat:
    """A :class:`FiniteFloat` in ``[min, max]`` (``min_open``: ``min`` excluded)."""
    return FiniteFloat(min=min, max=max, min_open=min_open)


LONLAT = LonLat()
BBOX = BBox()
INTERVAL = Interval()
ORIGIN = Origin()
FOLIAGE = Foliage()
