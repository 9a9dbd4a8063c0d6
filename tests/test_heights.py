"""Height parsing and the height fallback rules (geotrack.io.heights)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from geotrack.io.heights import find_column, parse_length_m, parse_levels, resolve_heights
from geotrack.io.report import LoadReport

FT = 0.3048  # international foot (m)
IN = 0.0254  # inch (m)

LENGTHS = [
    (12, 12.0),
    (12.5, 12.5),
    ("12", 12.0),
    ("12 m", 12.0),
    ("12.5m", 12.5),
    (" 12.5 M ", 12.5),
    ("12 metres", 12.0),
    ("12 meters", 12.0),
    ("12,5", 12.5),
    ("40 ft", 40 * FT),
    ("40ft", 40 * FT),
    ("40 feet", 40 * FT),
    ("40'", 40 * FT),
    ("40'6\"", 40 * FT + 6 * IN),
    ("12;15", 15.0),
    ("15;12", 15.0),
    ("12 m;40 ft", 40 * FT),
    ("12;abc", 12.0),
    ("-3", -3.0),
    ("0", 0.0),
    ("2000 m", 2000.0),
    (None, np.nan),
    (np.nan, np.nan),
    ("", np.nan),
    ("abc", np.nan),
    ("12 6", np.nan),
    ("about 12", np.nan),
    ("12 km", np.nan),
]


@pytest.mark.parametrize(("value", "metres"), LENGTHS)
def test_parse_length_single(value, metres):
    out = parse_length_m([value])
    assert out.shape == (1,)
    np.testing.assert_allclose(out, [metres], rtol=1e-12, equal_nan=True)


def test_parse_length_vectorised_keeps_order_and_length():
    values = [v for v, _ in LENGTHS]
    expected = np.array([m for _, m in LENGTHS])
    np.testing.assert_allclose(parse_length_m(values), expected, rtol=1e-12, equal_nan=True)
    # a pandas Series with a non-default index gives the same positional result
    s = pd.Series(values, index=np.arange(len(values)) * 7 + 3)
    np.testing.assert_allclose(parse_length_m(s), expected, rtol=1e-12, equal_nan=True)


def test_parse_length_numeric_arrays_pass_through():
    np.testing.assert_array_equal(parse_length_m(np.array([3.0, np.nan, -1.0])), [3, np.nan, -1])
    assert parse_length_m([]).shape == (0,)


@pytest.mark.parametrize(
    ("value", "levels"),
    [(3, 3.0), ("3", 3.0), ("3.0", 3.0), ("2;4", 4.0), (" 5 ", 5.0), ("3 m", np.nan),
     ("three", np.nan), (None, np.nan), ("-1", -1.0)],
)  # fmt: skip
def test_parse_levels(value, levels):
    np.testing.assert_allclose(parse_levels([value]), [levels], equal_nan=True)


def test_find_column_variants_in_preference_order():
    cols = ["levels", "roofLevels", "building:height", "Height", "other"]
    assert find_column(cols, "height") == ["Height", "building:height"]
    assert find_column(cols, "levels") == ["levels"]
    assert find_column(cols, "roof_levels") == ["roofLevels"]
    assert find_column(["building_levels", "building:min_level"], "levels") == ["building_levels"]
    assert find_column(["building:min_level"], "min_level") == ["building:min_level"]
    assert find_column(["name"], "height") == []


def _resolve(columns: dict, **kw):
    report = LoadReport()
    out = resolve_heights(pd.DataFrame(columns), report=report, **kw)
    return out, report


def test_fallback_order_height_then_levels_then_default():
    out, report = _resolve(
        {
            "height": ["12 m", None, None, "40 ft", "0", "-5", "1500", "abc", None],
            "building:levels": ["9", "4", None, "2", "3", None, "5", "0", "x"],
            "roof:levels": [None, "1", None, None, None, None, None, None, None],
        },
        default_height=7.0,
        storey_height=3.0,
    )
    expected = [12.0, (4 + 1) * 3.0, 7.0, 40 * FT, 9.0, 7.0, 15.0, 7.0, 7.0]
    np.testing.assert_allclose(out["height_m"], expected)
    assert list(out["height_source"]) == [
        "height", "levels", "default", "height", "levels", "default", "levels", "default",
        "default",
    ]  # fmt: skip
    np.testing.assert_array_equal(out["min_height_m"], 0.0)
    assert report.height_sources == {"height": 2, "levels": 3, "default": 4}
    assert report.height_fallbacks == {
        "height <= 0": 2,
        "height > 1000 m": 1,
        "height unparsable": 1,
        "levels <= 0": 1,
        "levels unparsable": 1,
    }


def test_levels_above_limit_fall_back_and_storey_height_is_used():
    out, report = _resolve({"levels": [401, 10]}, storey_height=2.5, default_height=4.0)
    np.testing.assert_allclose(out["height_m"], [4.0, 25.0])
    assert report.height_fallbacks == {"levels > 1000 m": 1}


def test_building_height_used_when_height_missing():
    out, _ = _resolve({"height": [None, "8"], "building:height": ["20", "30"]})
    np.testing.assert_allclose(out["height_m"], [20.0, 8.0])


def test_min_height_and_min_level_raise_the_base():
    out, report = _resolve(
        {
            "height": ["20", "20", "20", "20", "20", "20"],
            "min_height": ["5 m", None, "25", "-2", "junk", None],
            "building:min_level": ["9", "2", None, None, None, "7"],
        },
        storey_height=3.0,
    )
    # row 0: min_height wins over min_level; row 1: 2 levels x 3 m; row 5: 21 m >= 20 m
    np.testing.assert_allclose(out["min_height_m"], [5.0, 6.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(out["height_m"], 20.0)
    assert report.height_fallbacks == {
        "min_height >= height": 2,
        "min_height < 0": 1,
        "min_height unparsable": 1,
    }


def test_no_height_columns_gives_default_everywhere():
    out, report = _resolve({"name": ["a", "b", "c"]}, default_height=11.0)
    np.testing.assert_allclose(out["height_m"], 11.0)
    assert report.height_sources == {"default": 3}
    assert not report.height_fallbacks


def test_numeric_columns_with_nan():
    # numeric columns as written by GeoPackage/Parquet: NaN means missing, not a fallback
    out, report = _resolve({"height": [np.nan, 15.0], "levels": [2.0, np.nan]})
    np.testing.assert_allclose(out["height_m"], [6.0, 15.0])
    assert not report.height_fallbacks


def test_index_is_kept():
    frame = pd.DataFrame({"height": ["3", "4"]}, index=[10, 20])
    out = resolve_heights(frame)
    assert list(out.index) == [10, 20]


def test_an_unusable_height_column_gives_way_to_the_next_alias():
    out, report = _resolve(
        {"height": ["0", "abc", "7", None], "building:height": ["20", "30", "9", "-1"]}
    )
    # row 0/1: height unusable, building:height used; row 2: height preferred;
    # row 3: only a bad building:height, counted, then the default
    np.testing.assert_allclose(out["height_m"], [20.0, 30.0, 7.0, 10.0])
    assert report.height_fallbacks == {"height <= 0": 1}
