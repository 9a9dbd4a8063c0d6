"""The bad-input rules on missions, replan, roads and basemap options.

``replan``, ``--home``, ``--airspeed``, ``--altitude-step``, ``--road-tolerance``
and ``--basemap``: a bad value is exit 2 with one line naming the option and
leaves no folder; an output never replaces an input (``replan`` into the
folder of its own plan.json, a ``--basemap`` inside ``--out``); the library's
config objects refuse the same values with the same words.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import geopandas as gpd
import pytest
import shapely
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, one_error_line, sha256_of
from test_basemap import write_rgb
from test_cli_bad_input import FAST, city, lonlat, map_args, refused, run

from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.export.missions import MissionConfig
from geotrack.io.roads import RoadNetwork

__all__ = ["city"]  # the fixture, imported for these tests


def folder_digests(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder`` (relative names)."""
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    digests = sha256_of(*files)
    return {str(p.relative_to(folder)): digests[str(p)] for p in files}


@pytest.fixture
def planned(city: dict[str, Path], tmp_path: Path) -> Path:
    """A plan of the box city in ``tmp_path/first``: its plan.json."""
    out = tmp_path / "first"
    result = run("plan", *map_args(city), "--target", city["target"], *FAST, "--out", out)
    assert result.exit_code == 0, result.output
    return out / "plan.json"


@pytest.fixture
def roads(city: dict[str, Path]) -> Path:
    """An east-west road 5 m south of the target, beside the box city."""
    e, n = DEFAULT_ORIGIN
    line = shapely.LineString([(e - 240, n - 5), (e + 240, n - 5)])
    path = city["buildings"].parent / "roads.geojson"
    gpd.GeoDataFrame(geometry=[line], crs=DEFAULT_CRS).to_file(path)
    return path


@pytest.mark.parametrize("into", [".", "plan.json"])
def test_replan_never_replaces_its_own_plan_json(planned: Path, into: str) -> None:
    folder = planned.parent
    before = folder_digests(folder)
    line = one_error_line(run("replan", planned, "--out", folder / into))
    assert str(planned) in line  # named as the input (PLAN_JSON), or as the file --out names
    assert ("(PLAN_JSON)" in line) == (into == ".")
    assert folder_digests(folder) == before


def test_replan_refuses_a_negative_seed(planned: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    line = one_error_line(run("replan", planned, "--seed", "-1", "--out", out))
    assert "'--seed': -1 is not in the range x>=0" in line
    assert not out.exists()


def test_replan_refuses_an_edited_plan_json_with_an_impossible_option(
    planned: Path, tmp_path: Path
) -> None:
    doc = json.loads(planned.read_text())
    doc["inputs"]["plan_config"]["airspeed_mps"] = 1e6
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(doc))
    out = tmp_path / "again"
    line = one_error_line(run("replan", edited, "--out", out))
    # the edited file and its key are named: the value came from the file, not an option
    assert line.startswith(f"geotrack: error: {edited}: inputs.plan_config: ")
    assert "airspeed_mps must be finite and > 0 and <= 200, got 1000000" in line
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--airspeed", "nan"], "'--airspeed': 'nan' is not a finite number"),
        (["--airspeed", "inf"], "'--airspeed': 'inf' is not a finite number"),
        (["--airspeed", "0"], "'--airspeed': 0.0 is not in the range 0<x<=200.0"),
        (["--airspeed", "1e6"], "'--airspeed': 1000000.0 is not in the range 0<x<=200.0"),
        (["--altitude-step", "nan"], "'--altitude-step': 'nan' is not a finite number"),
        (["--altitude-step", "-1"], "'--altitude-step': -1.0 is not in the range 0<=x<=20000.0"),
        (["--altitude-step", "1e9"], "'--altitude-step'"),
        (["--home", "nan,40"], "'--home'"),
        (["--home", "200,40"], "'--home': '200,40' is outside lon [-180, 180], lat [-90, 90]"),
    ],
)
def test_plan_refuses_bad_mission_values_before_reading_anything(
    city: dict[str, Path], tmp_path: Path, args: list[str], message: str
) -> None:
    out = tmp_path / "plan"
    line = refused(city, out, "plan", *map_args(city), "--target", city["target"],
                   *args, "--out", out)  # fmt: skip
    assert message in line


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "1e7"])
def test_plan_refuses_a_bad_road_tolerance(
    city: dict[str, Path], roads: Path, tmp_path: Path, value: str
) -> None:
    out = tmp_path / "plan"
    before = sha256_of(roads)
    line = refused(city, out, "plan", *map_args(city), "--roads", roads, "--target",
                   city["target"], "--road-tolerance", value, "--out", out)  # fmt: skip
    assert "'--road-tolerance'" in line
    assert sha256_of(roads) == before


def test_a_home_inside_a_building_is_one_line(city: dict[str, Path], tmp_path: Path) -> None:
    lon, lat = lonlat(45.0, 0.0)  # inside the first box (x 40..50, y -30..30)
    out = tmp_path / "plan"
    line = refused(city, out, "plan", *map_args(city), "--target", city["target"], *FAST,
                   "--home", f"{lon:.7f},{lat:.7f}", "--out", out)  # fmt: skip
    assert line.endswith("is inside a building") and "--home" not in line


def test_simulate_refuses_a_non_finite_airspeed(city: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "sim"
    line = refused(city, out, "simulate", *map_args(city), "--strategies", "centred",
                   *FAST, "--airspeed", "nan", "--out", out)  # fmt: skip
    assert "'--airspeed': 'nan' is not a finite number" in line


def basemap_in(folder: Path) -> Path:
    """A small grey-green GeoTIFF over the box city, in ``folder``."""
    w, s = lonlat(-260.0, -260.0)
    e, n = lonlat(260.0, 260.0)
    return write_rgb(folder / "ortho.tif", (w, s, e, n), (90, 140, 90))


def test_plan_into_the_folder_of_its_basemap_is_refused(
    city: dict[str, Path], tmp_path: Path
) -> None:
    maps = tmp_path / "maps"
    maps.mkdir()
    base = basemap_in(maps)
    before = folder_digests(maps)
    line = one_error_line(run("plan", *map_args(city), "--target", city["target"], *FAST,
                              "--basemap", base, "--out", maps))  # fmt: skip
    assert f"holds the input file {base} (--basemap)" in line
    assert folder_digests(maps) == before


def test_a_visibility_map_never_replaces_its_basemap(
    city: dict[str, Path], planned: Path, tmp_path: Path
) -> None:
    base = basemap_in(tmp_path)
    before = sha256_of(base, planned)
    line = one_error_line(run("visibility", "--plan", planned, "--basemap", base, "--out", base))
    assert f"would overwrite the input file {base} (--basemap)" in line
    assert sha256_of(base, planned) == before


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"altitude_step_m": math.nan}, "altitude_step_m must be finite and >= 0"),
        ({"altitude_step_m": 1e9}, "altitude_step_m must be finite and >= 0 and <= 20000"),
        ({"home_lonlat": (math.inf, 40.0)}, "longitude of home_lonlat must be finite"),
        ({"home_lonlat": (10.0, 91.0)}, "latitude of home_lonlat must be finite and >= -90"),
        ({"home_lonlat": (10.0,)}, "home_lonlat must be (lon, lat) in degrees"),
        ({"firmware": "inav"}, "firmware must be one of px4, ardupilot"),
    ],
)
def test_mission_config_checks_its_fields(change: dict, message: str) -> None:
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        MissionConfig(**change)


def test_plan_config_airspeed_is_bounded() -> None:
    assert PlanConfig(airspeed_mps=200.0).airspeed_mps == 200.0
    for bad in (0.0, -3.0, 200.5, math.nan):
        with pytest.raises(InputError, match="airspeed_mps must be finite and > 0 and <= 200"):
            PlanConfig(airspeed_mps=bad)


@pytest.mark.parametrize("tolerance", [math.nan, math.inf, -1.0])
def test_a_road_tolerance_that_is_not_a_distance_is_refused(tolerance: float) -> None:
    network = RoadNetwork.from_lines(
        gpd.GeoDataFrame(geometry=[shapely.LineString([(0, 0), (100, 0)])], crs=DEFAULT_CRS)
    )
    assert network.check_near(50.0, 3.0, 5.0) == pytest.approx(3.0)  # within the tolerance
    with pytest.raises(InputError, match="road_tolerance_m must be finite"):
        network.check_near(50.0, 3.0, tolerance)
