"""``geotrack replan``: a plan made again from its plan.json alone, and refused on changed inputs.

The fixture is ``test_cli_plan.py``'s street canyon with a DEM, plus a
no-fly zone and a road file, so that every kind of input is recorded.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import rasterio
import shapely
from test_cli_plan import CRS, ORIGIN, _one_line_error, city, plan_args, run

__all__ = ["city"]  # the fixture, imported for these tests


def comparable(doc: dict) -> dict:
    """plan.json without what may differ between two runs of one plan: times, paths as typed."""
    doc = json.loads(json.dumps(doc))
    doc.pop("timing_s")
    for record in doc["inputs"]["files"].values():
        record.pop("given")
    return doc


@pytest.fixture
def planned(city: dict[str, Path]) -> Path:
    """A plan with every input kind: buildings, DEM, no-fly zone, roads (off-road target)."""
    d = city["dir"]
    zone = shapely.box(ORIGIN[0] + 300, ORIGIN[1] + 300, ORIGIN[0] + 350, ORIGIN[1] + 350)
    gpd.GeoDataFrame(geometry=[zone], crs=CRS).to_file(d / "zones.geojson")
    road = shapely.LineString([(ORIGIN[0] - 400, ORIGIN[1] - 5), (ORIGIN[0] + 400, ORIGIN[1] - 5)])
    gpd.GeoDataFrame(geometry=[road], crs=CRS).to_file(d / "roads.geojson")
    extra = ["--no-fly", d / "zones.geojson", "--roads", d / "roads.geojson"]
    extra += ["--firmware", "ardupilot", "--altitude-step", "12", "--method", "global"]
    result = run(*plan_args(city, d / "first", *extra))
    assert result.exit_code == 0, result.output
    return d / "first" / "plan.json"


def test_plan_json_records_every_input_and_option(planned: Path, city: dict[str, Path]) -> None:
    inputs = json.loads(planned.read_text())["inputs"]
    assert set(inputs["files"]) == {"buildings", "dem", "no_fly", "roads"}
    for name, record in inputs["files"].items():
        path = Path(record["resolved"])
        assert path.is_absolute() and path == Path(record["given"]).resolve()
        data = path.read_bytes()
        assert record["size"] == len(data), name
        assert record["sha256"] == hashlib.sha256(data).hexdigest(), name
    assert inputs["world"]["default_height"] == 10.0 and inputs["world"]["bbox"] is None
    config = inputs["plan_config"]
    assert (config["method"], config["seed"], config["n_uavs"]) == ("global", 3, 2)
    assert config["target_model"] == "roads"
    assert inputs["mission"] == {
        "firmware": "ardupilot",
        "altitude_step_m": 12.0,
        "home_lonlat": None,
    }
    assert inputs["options"] == {"off_road": False, "road_tolerance_m": 15.0}
    assert inputs["geotrack_version"]


def test_replan_reproduces_the_plan_from_plan_json_alone(
    planned: Path, city: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    elsewhere = city["dir"] / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # run from another folder
    result = run("replan", planned, "--out", "again")
    assert result.exit_code == 0, result.output
    again = elsewhere / "again"
    assert comparable(json.loads((again / "plan.json").read_text())) == comparable(
        json.loads(planned.read_text())
    )
    for name in (
        "mission-uav0.plan",
        "mission-uav1.plan",
        "mission-uav1.waypoints",
        "orbits.geojson",
    ):
        assert (again / name).read_bytes() == (planned.parent / name).read_bytes(), name


def test_replan_with_another_seed(planned: Path, city: dict[str, Path]) -> None:
    result = run("replan", planned, "--seed", "11", "--out", city["dir"] / "s11", "--json")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["seed"] == 11 and doc["inputs"]["plan_config"]["seed"] == 11
    assert doc["inputs"]["plan_config"]["method"] == "global"


def test_replan_refuses_a_changed_or_missing_input(planned: Path, city: dict[str, Path]) -> None:
    dem = city["dem"]
    original = dem.read_bytes()
    dem.write_bytes(original + b"\0")
    line = _one_line_error(run("replan", planned, "--out", city["dir"] / "x"))
    assert str(dem) in line and "has changed since it was recorded there" in line
    dem.write_bytes(original)
    zones = city["dir"] / "zones.geojson"
    zones.rename(city["dir"] / "gone.geojson")
    line = _one_line_error(run("replan", planned, "--out", city["dir"] / "x"))
    assert str(zones) in line and "not found" in line
    assert not (city["dir"] / "x").exists()


def test_replan_of_a_plan_without_inputs_is_exit_2(planned: Path, city: dict[str, Path]) -> None:
    doc = json.loads(planned.read_text())
    del doc["inputs"]
    old = city["dir"] / "old.json"
    old.write_text(json.dumps(doc))
    line = _one_line_error(run("replan", old, "--out", city["dir"] / "x"))
    assert str(old) in line and "does not record its inputs" in line


@pytest.mark.parametrize(
    ("key", "value"),
    [("road_tolerance_m", "fifteen"), ("road_tolerance_m", -1.0), ("off_road", "no")],
)
def test_replan_of_hand_edited_road_options_is_exit_2(
    planned: Path, city: dict[str, Path], key: str, value: object
) -> None:
    doc = json.loads(planned.read_text())
    doc["inputs"]["options"][key] = value
    edited = city["dir"] / "edited.json"
    edited.write_text(json.dumps(doc))
    line = _one_line_error(run("replan", edited, "--out", city["dir"] / "x"))
    assert str(edited) in line and f"inputs.options.{key} must be" in line
    assert not (city["dir"] / "x").exists()


def test_visibility_of_a_plan_from_plan_json_alone(planned: Path, city: dict[str, Path]) -> None:
    alone = city["dir"] / "alone.tif"
    result = run("visibility", "--plan", planned, "--around", "60", "--resolution", "10",
                 "--n-theta", "12", "--out", alone, "--json")  # fmt: skip
    assert result.exit_code == 0, result.output
    given = city["dir"] / "given.tif"
    result = run("visibility", "--plan", planned, "--buildings", city["buildings"],
                 "--dem", city["dem"], "--around", "60", "--resolution", "10",
                 "--n-theta", "12", "--out", given)  # fmt: skip
    assert result.exit_code == 0, result.output
    with rasterio.open(alone) as a, rasterio.open(given) as b:
        np.testing.assert_array_equal(a.read(1), b.read(1))  # the plan's own inputs
    dem = city["dem"]
    dem.write_bytes(dem.read_bytes() + b"\0")
    line = _one_line_error(run("visibility", "--plan", planned, "--out", city["dir"] / "x.tif"))
    assert str(dem) in line and "has changed" in line


def test_replan_and_visibility_keep_the_sensor_and_the_coverage(city: dict[str, Path]) -> None:
    d = city["dir"]
    known = shapely.box(ORIGIN[0] - 500, ORIGIN[1] - 500, ORIGIN[0] + 60, ORIGIN[1] + 500)
    gpd.GeoDataFrame(geometry=[known], crs=CRS).to_file(d / "known.geojson")
    limits = ["--max-range", "150", "--min-elevation", "10", "--max-elevation", "85"]
    extra = [*limits, "--coverage", d / "known.geojson", "--unknown", "blocked"]
    # the paper's orbit stays by the target, half over the unknown east; the global method
    # would move it off the unknown side, where the policy changes nothing on the map
    result = run(*plan_args(city, d / "first", *extra, "--method", "paper"))
    assert result.exit_code == 0, result.output
    planned = d / "first" / "plan.json"
    doc = json.loads(planned.read_text())
    assert set(doc["inputs"]["files"]) == {"buildings", "dem", "coverage"}
    recorded = doc["inputs"]["plan_config"]
    assert recorded["sensor"] == {
        "max_range_m": 150.0,
        "min_elevation_deg": 10.0,
        "max_elevation_deg": 85.0,
    }
    assert recorded["unknown"] == "blocked" and doc["coverage"]["given"]
    assert doc["visibility"]["unknown"]["initial"] > 0  # the orbit's east side is not known
    result = run("replan", planned, "--out", d / "again")
    assert result.exit_code == 0, result.output
    again = json.loads((d / "again" / "plan.json").read_text())
    assert comparable(again) == comparable(doc)
    # the plan's map from plan.json alone is the map with every option given again
    common = ["--around", "60", "--resolution", "10", "--n-theta", "12"]
    maps = {
        "alone": ["--plan", planned],
        "given": ["--plan", planned, "--buildings", city["buildings"], "--dem", city["dem"],
                  "--coverage", d / "known.geojson", *limits, "--unknown", "blocked"],
        "open": ["--plan", planned, "--unknown", "open"],
    }  # fmt: skip
    values = {}
    for key, args in maps.items():
        result = run("visibility", *args, *common, "--out", d / f"{key}.tif")
        assert result.exit_code == 0, result.output
        with rasterio.open(d / f"{key}.tif") as src:
            values[key] = src.read(1)
    np.testing.assert_array_equal(values["alone"], values["given"])
    assert (values["open"] > values["alone"]).any()  # the plan's policy was applied
