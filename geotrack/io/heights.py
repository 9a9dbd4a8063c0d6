"""Building heights from attribute tables: parsing and the fallback rules.

Sources name their height attributes differently (OpenStreetMap keys such as
``building:levels``, exports with ``levels`` or ``roofLevels``, Shapefiles that
truncate names to 10 characters). :func:`find_column` matches a column against
the aliases of :data:`ALIASES` after :func:`normalise_key` (lower case, without
``:``, ``_``, ``-`` and spaces). The rules of :func:`resolve_heights`:

1. ``height`` / ``building:height`` (a length, see :func:`parse_length_m`);
2. else (``building:levels`` + ``roof:levels``) x storey height;
3. else the default height.

A value that is present but unparsable, <= 0 m or > 1000 m falls back to the
next rule and is counted in ``LoadReport.height_fallbacks``. ``min_height``
(else ``building:min_level`` x storey height) raises the bottom of the solid.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from geotrack.io.report import LoadReport

MAX_HEIGHT_M = 1000.0
"""Heights above this (m) are taken to be data errors."""

DEFAULT_HEIGHT_M = 10.0
"""Height (m above ground) of a building with no usable height or levels."""

STOREY_HEIGHT_M = 3.0
"""Height (m) of one storey (``building:levels``)."""

FOOT_M = 0.3048
INCH_M = 0.0254

ALIASES: dict[str, tuple[str, ...]] = {
    "height": ("height", "building:height", "height_m", "building_h"),
    "levels": ("building:levels", "levels", "building_l", "num_floors", "floors"),
    "roof_levels": ("roof:levels", "roof_levels", "roof_level"),
    "min_height": ("min_height", "building:min_height", "min_height_m"),
    "min_level": ("building:min_level", "min_level"),
}
"""Attribute names accepted for each quantity, in order of preference.

``building_h``, ``building_l`` and ``roof_level`` are what GDAL's Shapefile
driver makes of ``building:height``, ``building:levels`` and ``roof:levels``.
"""

OSM_TAGS: tuple[str, ...] = (
    "height",
    "building:height",
    "building:levels",
    "roof:levels",
    "min_height",
    "building:min_level",
    "min_level",
)
"""The OpenStreetMap keys among :data:`ALIASES` (the ones an OSM reader keeps)."""

_LENGTH = re.compile(
    r"^(?P<num>[+-]?(?:\d+(?:\.\d*)?|\.\d+))\s*"
    r"(?P<unit>m|metres?|meters?|ft|feet|foot|')?\s*"
    r"(?:(?P<inch>\d+(?:\.\d*)?)\s*(?:\"|in|inch|inches|'')?)?$"
)
_NUMBER = re.compile(r"^(?P<num>[+-]?(?:\d+(?:\.\d*)?|\.\d+))$")
_FEET_UNITS = ("ft", "feet", "foot", "'")


def normalise_key(name: str) -> str:
    """``name`` in lower case without ``:``, ``_``, ``-`` and spaces (``"roof:levels"`` ->
    ``"rooflevels"``, also the form of ``"roofLevels"``)."""
    return re.sub(r"[:_\-\s]", "", str(name)).lower()


def find_column(columns: Iterable[str], quantity: str) -> list[str]:
    """Columns of ``columns`` that hold ``quantity`` (a key of :data:`ALIASES`), best first.

    Parameters
    ----------
    columns : iterable of str
        Column names of a table.
    quantity : str
        ``"height"``, ``"levels"``, ``"roof_levels"``, ``"min_height"`` or ``"min_level"``.

    Returns
    -------
    list of str
        The matching column names, in the preference order of :data:`ALIASES`.
    """
    by_key: dict[str, str] = {}
    for col in columns:
        by_key.setdefault(normalise_key(col), col)
    wanted = dict.fromkeys(normalise_key(a) for a in ALIASES[quantity])
    return [by_key[k] for k in wanted if k in by_key]


def _as_text(values: ArrayLike) -> pd.Series:
    """Values as a pandas Series of stripped, lower-case strings ("" where missing)."""
    s = pd.Series(values, dtype=object).reset_index(drop=True)
    text = s.astype(str).str.strip().str.lower().str.replace(",", ".", regex=False)
    return text.where(s.notna(), "")


def _parse(values: ArrayLike, pattern: re.Pattern, with_units: bool) -> np.ndarray:
    """Largest number per value; each distinct string is parsed once (heights repeat)."""
    s = pd.Series(values).reset_index(drop=True)
    if pd.api.types.is_numeric_dtype(s.dtype) and not pd.api.types.is_bool_dtype(s.dtype):
        return s.to_numpy(dtype=float, na_value=np.nan)
    codes, uniques = pd.factorize(s.astype(object))
    pieces = _as_text(uniques).str.split(";").explode().str.strip()
    parts = pieces.str.extract(pattern)
    value = pd.to_numeric(parts["num"], errors="coerce")
    if with_units:
        feet = parts["unit"].isin(_FEET_UNITS)
        inches = pd.to_numeric(parts["inch"], errors="coerce")
        # Inches only make sense after feet (40'6"); a bare "12 6" is unparsable.
        value = value.where(~(inches.notna() & ~feet))
        value = value.where(~feet, value * FOOT_M + inches.fillna(0.0) * INCH_M)
    largest = value.groupby(level=0).max().reindex(range(len(uniques))).to_numpy(dtype=float)
    return np.append(largest, np.nan)[codes]  # code -1 (missing) picks the trailing NaN


def parse_length_m(values: ArrayLike) -> np.ndarray:
    """Lengths in metres from numbers or strings.

    Accepted forms: numbers; ``"12"``, ``"12 m"``, ``"12.5m"``, ``"12,5"``
    (decimal comma), ``"12 metres"``; feet as ``"40 ft"``, ``"40'"`` and
    ``"40'6\\""`` (feet and inches); a ``;``-separated list (``"12;15"``)
    gives its largest value.

    Parameters
    ----------
    values : array-like
        One value per feature (numbers, strings, None or NaN).

    Returns
    -------
    ndarray of float
        Metres; NaN where the value is missing or unparsable.
    """
    return _parse(values, _LENGTH, with_units=True)


def parse_levels(values: ArrayLike) -> np.ndarray:
    """Storey counts from numbers or strings (``"3"``, ``"3.0"``, ``"2;4"`` -> 4).

    Parameters
    ----------
    values : array-like
        As :func:`parse_length_m`.

    Returns
    -------
    ndarray of float
        Number of storeys (dimensionless); NaN where missing or unparsable
        (including values with units, which are not storey counts).
    """
    return _parse(values, _NUMBER, with_units=False)


def _present(values: ArrayLike) -> np.ndarray:
    """True where a value is given (not missing and not an empty string)."""
    s = pd.Series(values).reset_index(drop=True)
    return (s.notna() & (s.astype(str).str.strip() != "")).to_numpy()


def _usable_height(value: np.ndarray) -> np.ndarray:
    """True where ``value`` (m) is a plausible height: 0 < value <= MAX_HEIGHT_M."""
    return (value > 0.0) & (value <= MAX_HEIGHT_M)


def _non_negative(value: np.ndarray) -> np.ndarray:
    """True where ``value`` >= 0 (NaN is not)."""
    return value >= 0.0


def _candidates(
    frame: pd.DataFrame, quantity: str, parse, usable=_usable_height
) -> tuple[np.ndarray, np.ndarray]:
    """Value per row over the columns of ``quantity``: ``(parsed, present)``.

    A row takes the first usable value in the preference order of the
    columns, else the first present one (so that its fault can be counted).
    """
    n = len(frame)
    value = np.full(n, np.nan)
    present = np.zeros(n, bool)
    for col in find_column(frame.columns, quantity):
        here = _present(frame[col])
        parsed = parse(frame[col].to_numpy())
        take = here & ~(present & usable(value)) & (~present | usable(parsed))
        value[take] = parsed[take]
        present |= here
    return value, present


def _screen(
    value: np.ndarray, present: np.ndarray, todo: np.ndarray, rule: str, report: LoadReport
) -> np.ndarray:
    """Rows of ``todo`` where ``value`` (m) is usable; count the unusable present ones."""
    ok = todo & present & _usable_height(value)
    bad = todo & present & ~ok
    report.fallback(f"{rule} unparsable", int(np.sum(bad & np.isnan(value))))
    report.fallback(f"{rule} <= 0", int(np.sum(bad & (value <= 0.0))))
    report.fallback(f"{rule} > {MAX_HEIGHT_M:g} m", int(np.sum(bad & (value > MAX_HEIGHT_M))))
    return ok


def resolve_heights(
    frame: pd.DataFrame,
    *,
    default_height: float = DEFAULT_HEIGHT_M,
    storey_height: float = STOREY_HEIGHT_M,
    report: LoadReport | None = None,
) -> pd.DataFrame:
    """Roof height, base height and the rule used, for every row of ``frame``.

    Parameters
    ----------
    frame : DataFrame
        Attribute table; the columns of :data:`ALIASES` are used where present.
    default_height : float
        Height (m above ground) of a building with no usable height or levels.
    storey_height : float
        Height of one storey (m), for ``building:levels`` and ``building:min_level``.
    report : LoadReport, optional
        Receives ``height_sources`` (rows by rule) and ``height_fallbacks``
        (unusable values by reason).

    Returns
    -------
    DataFrame
        Same index as ``frame``; ``height_m`` (m above ground, roof top),
        ``min_height_m`` (m above ground, bottom of the solid; 0 unless
        ``min_height`` / ``building:min_level`` raise it) and ``height_source``
        (``"height"``, ``"levels"`` or ``"default"``).
    """
    report = report if report is not None else LoadReport()
    n = len(frame)
    todo = np.ones(n, bool)
    height_m = np.full(n, float(default_height))
    source = np.full(n, "default", dtype=object)

    h, h_present = _candidates(frame, "height", parse_length_m)
    use = _screen(h, h_present, todo, "height", report)
    height_m[use], source[use], todo[use] = h[use], "height", False

    levels, lv_present = _candidates(frame, "levels", parse_levels)
    roof, _ = _candidates(frame, "roof_levels", parse_levels, usable=_non_negative)
    roof = np.where(np.isnan(roof) | (roof < 0.0), 0.0, roof)
    lv_m = (levels + roof) * storey_height
    use = _screen(np.where(levels > 0.0, lv_m, levels), lv_present, todo, "levels", report)
    height_m[use], source[use], todo[use] = lv_m[use], "levels", False

    base, base_present = _candidates(frame, "min_height", parse_length_m, usable=_non_negative)
    min_level, ml_present = _candidates(frame, "min_level", parse_levels, usable=_non_negative)
    from_level = ~base_present & ml_present
    base[from_level] = min_level[from_level] * storey_height
    base_present |= from_level
    bad_base = base_present & ~(base >= 0.0)
    report.fallback("min_height unparsable", int(np.sum(bad_base & np.isnan(base))))
    report.fallback("min_height < 0", int(np.sum(bad_base & (base < 0.0))))
    above = base_present & ~bad_base & (base >= height_m)
    report.fallback("min_height >= height", int(np.sum(above)))
    min_height_m = np.where(base_present & ~bad_base & ~above, base, 0.0)

    for name in ("height", "levels", "default"):
        count = int(np.sum(source == name))
        if count:
            report.height_sources[name] += count
    return pd.DataFrame(
        {"height_m": height_m, "min_height_m": min_height_m, "height_source": source},
        index=frame.index,
    )
