"""``geotrack plan`` with several targets end to end: inputs, outputs, refusals, old plans.

The fixture city is ``test_cli_plan.py``'s street canyon (New York's UTM
zone, planar DEM).
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import shapely
from pymavlink import mavwp
from pyproj import Transformer
from test_autopilot import check_qgc_plan
from test_cli_plan import FAST, ORIGIN, _one_line_error, city, lonlat, run

from geotrack.errors import InputError
from geotrack.export.plan_json import is_fleet_document, plan_documents, read_plan_json

__all__ = ["city"]  # the fixture, imported for these tests

A, B = (0.0, 0.0), (140.0, 0.0)  # the canyon, and open ground east of it (both in its hull)
TO_UTM = Transformer.from_crs("EPSG:4326", "EPSG:32618", always_xy=True)
LOITER = 17  # MAV_CMD_NAV_LOITER_UNLIM


def args(city: dict[str, Path], out: Path, *extra: object) -> list:
    return [
        "plan", "--buildings", city["buildings"], "--dem", city["dem"], "--uavs", "3",
        "--radius", "120", "--altitude", "100", *FAST, "--out", out, *extra,
    ]  # fmt: skip


def targets_file(directory: Path, rows: list[dict], name: str = "targets.geojson") -> Path:
    """A GeoJSON of target points (local m) with the given properties."""
    xy = [(ORIGIN[0] + r.pop("x"), ORIGIN[1] + r.pop("y")) for r in rows]
    frame = gpd.GeoDataFrame(rows, geometry=shapely.points(xy), crs="EPSG:32618")
    path = directory / name
    frame.to_crs("EPSG:4326").to_file(path)
    return path


def test_two_targets_plan_json_missions_geojson_kml(city: dict[str, Path]) -> None:
    out = city["dir"] / "two"
    result = run(*args(city, out, "--target", lonlat(*A), "--target", lonlat(*B)))
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "plan.json").read_text())
    assert is_fleet_document(doc) and doc["n_targets"] == 2 and doc["n_uavs"] == 3
    assert [t["id"] for t in doc["targets"]] == [lonlat(*A), lonlat(*B)]
    uavs = sorted(u for t in doc["targets"] for u in t["uavs"] if t["group"] == 0)
    groups = {t["group"] for t in doc["targets"]}
    assert sorted(u for g in doc["groups"] for u in g["uavs"]) == [0, 1, 2] and uavs
    for t in doc["targets"]:
        assert 0.0 <= t["visibility"]["split"] <= 1.0 and 0.0 <= t["visibility"]["optimised"] <= 1.0
        assert t["uavs"] == doc["groups"][t["group"]]["uavs"]
    assert doc["objective"]["value"] >= doc["objective"]["split"]
    assert [v["uav"] for v in doc["vehicles"]] == [0, 1, 2]
    for v in doc["vehicles"]:
        assert (out / v["mission"]).is_file() and (out / v["waypoints"]).is_file()
    # each group's own plan is a single-target plan document
    assert len(plan_documents(doc)) == len(doc["groups"]) == len(groups)
    with pytest.raises(InputError, match="a plan for 2 targets"):
        read_plan_json(out / "plan.json")
    features = json.loads((out / "orbits.geojson").read_text())["features"]
    marks = [f["properties"] for f in features if f["properties"]["kind"] == "target"]
    assert sorted(m["target"] for m in marks) == sorted(t["id"] for t in doc["targets"])
    for m in marks:
        t = next(t for t in doc["targets"] if t["id"] == m["target"])
        assert m["group"] == t["group"] and m["colour"].startswith("#")
        assert m["visibility"] == pytest.approx(t["visibility"]["optimised"])
    orbits = [f["properties"] for f in features if f["properties"]["kind"] == "orbit"]
    assert sorted(o["uav"] for o in orbits) == [0, 1, 2]
    kml = ET.parse(out / "plan.kml").getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    assert len(kml.findall(".//k:Folder", ns)) == len(doc["groups"])
    names = [n.text for n in kml.findall(".//k:Placemark/k:name", ns)]
    assert {f"target {t['id']}" for t in doc["targets"]} <= set(names)
    assert (out / "plan.png").stat().st_size > 0
    # the one listing of outputs, as for one target: the folder once, then the names in it
    wrote = [line for line in result.stdout.splitlines() if line.startswith("wrote")]
    head, names = wrote[0].split("/: ")
    assert len(wrote) == 1 and head == f"wrote    {out.resolve().as_posix()}"
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(names.split(", ")) == sorted(f["name"] for f in manifest["files"])
    # the combination map: every group's orbit
    tif = city["dir"] / "map.tif"
    result = run("visibility", "--plan", out / "plan.json", "--out", tif, "--resolution", "20")
    assert result.exit_code == 0, result.output
    assert f"{doc['n_uavs']} UAV(s)" in result.output
    # one map per target: its group's orbit only
    first = doc["targets"][0]
    group = doc["groups"][first["group"]]
    one = city["dir"] / "one.tif"
    plan = out / "plan.json"
    result = run("visibility", "--plan", plan, "--plan-target", first["id"], "--out", one,
                 "--resolution", "20")  # fmt: skip
    assert result.exit_code == 0, result.output
    assert f"{len(group['uavs'])} UAV(s)" in result.output
    line = _one_line_error(run("visibility", "--plan", plan, "--plan-target", "nobody",
                               "--out", one, "--resolution", "20"))  # fmt: skip
    assert "no target 'nobody' in the plan" in line


@pytest.mark.parametrize("firmware", ["px4", "ardupilot"])
def test_every_uavs_mission_opens_in_qgc_and_pymavlink_on_its_groups_orbit(
    city: dict[str, Path], firmware: str
) -> None:
    # whatever the layout, every UAV's files must fly its own group's orbit
    out = city["dir"] / "qgc"
    extra = ["--firmware", firmware, "--target", lonlat(*A), "--target", lonlat(*B)]
    result = run(*args(city, out, *extra))
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "plan.json").read_text())
    centres = {}
    for g in doc["groups"]:
        centres[g["group"]] = np.array(TO_UTM.transform(g["centre"]["lon"], g["centre"]["lat"]))
    orbits = gpd.read_file(out / "orbits.geojson")  # GDAL, as QGIS opens it
    assert orbits.crs.to_epsg() == 4326
    lines = orbits[orbits["kind"] == "orbit"].to_crs("EPSG:32618")
    for v in doc["vehicles"]:
        g = doc["groups"][v["group"]]
        centre, radius = centres[v["group"]], g["radius_m"]
        check_qgc_plan(json.loads((out / v["mission"]).read_text()), firmware)
        loader = mavwp.MAVWPLoader()
        items = [loader.wp(i) for i in range(loader.load(str(out / v["waypoints"])))]
        entry, loiter = items[-2], items[-1]
        assert loiter.command == LOITER and abs(loiter.param3) == pytest.approx(radius)
        xy = np.array(TO_UTM.transform([entry.y, loiter.y], [entry.x, loiter.x])).T
        assert np.hypot(*(xy[0] - centre)) == pytest.approx(radius, abs=0.05)  # entry on it
        assert np.hypot(*(xy[1] - centre)) == pytest.approx(0.0, abs=0.05)  # loiter at centre
        line = lines[lines["uav"] == v["uav"]]
        assert list(line["group"]) == [v["group"]]
        ring = shapely.get_coordinates(line.geometry.iloc[0])
        assert np.hypot(*(ring - centre).T) == pytest.approx(radius, abs=0.05)
    assert sorted(v["uav"] for v in doc["vehicles"]) == [0, 1, 2]


def test_replan_of_a_two_target_plan_is_the_same_plan(city: dict[str, Path]) -> None:
    rows = [{"x": A[0], "y": A[1], "id": "car"}, {"x": B[0], "y": B[1], "id": "van", "weight": 2.0}]
    path = targets_file(city["dir"], rows)
    first, again = city["dir"] / "first", city["dir"] / "again"
    assert run(*args(city, first, "--targets", path, "--objective", "min")).exit_code == 0
    result = run("replan", first / "plan.json", "--out", again)
    assert result.exit_code == 0, result.output
    a, b = (json.loads((o / "plan.json").read_text()) for o in (first, again))
    assert b["objective"] == a["objective"] and b["objective"]["name"] == "min"
    for key in ("targets", "vehicles"):
        assert [
            {k: v for k, v in t.items() if k not in ("mission", "waypoints")} for t in b[key]
        ] == [{k: v for k, v in t.items() if k not in ("mission", "waypoints")} for t in a[key]]
    for g, h in zip(b["groups"], a["groups"], strict=True):
        assert (g["centre"]["x"], g["centre"]["y"]) == pytest.approx(
            (h["centre"]["x"], h["centre"]["y"])
        )
    assert b["inputs"]["files"]["targets"]["sha256"] == a["inputs"]["files"]["targets"]["sha256"]
    # a changed targets file is refused, naming it
    path.write_text(path.read_text().replace('"car"', '"bus"'))
    line = _one_line_error(run("replan", first / "plan.json", "--out", city["dir"] / "o"))
    assert str(path) in line or path.name in line


def test_targets_file_ids_weights_and_objective(city: dict[str, Path]) -> None:
    rows = [{"x": A[0], "y": A[1], "id": "car"}, {"x": B[0], "y": B[1], "id": "van", "weight": 3.0}]
    path = targets_file(city["dir"], rows)
    out = city["dir"] / "file"
    result = run(*args(city, out, "--targets", path, "--objective", "min"))
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "plan.json").read_text())
    assert [(t["id"], t["weight"]) for t in doc["targets"]] == [("car", 1.0), ("van", 3.0)]
    assert doc["objective"]["name"] == "min"
    low = min(t["visibility"]["optimised"] for t in doc["targets"])
    assert doc["objective"]["value"] == pytest.approx(low)
    assert doc["inputs"]["files"]["targets"]["given"] == str(path)
    assert doc["inputs"]["options"]["objective"] == "min"


def test_one_target_in_a_file_is_the_single_target_plan(city: dict[str, Path]) -> None:
    path = targets_file(city["dir"], [{"x": A[0], "y": A[1], "id": "car"}])
    one, typed = city["dir"] / "one", city["dir"] / "typed"
    assert run(*args(city, one, "--targets", path)).exit_code == 0
    assert run(*args(city, typed, "--target", lonlat(*A))).exit_code == 0
    a, b = (json.loads((o / "plan.json").read_text()) for o in (one, typed))
    assert "targets" not in a and "groups" not in a  # the single-target form
    for key in ("centre", "radius_m", "phases_deg", "visibility", "cost", "format_version"):
        assert a[key] == pytest.approx(b[key]) if key == "centre" else a[key] == b[key]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--target", lonlat(*A), "--target", lonlat(*A)], "are the same target given twice"),
        (["--target", lonlat(*A), "--target", lonlat(A[0] + 0.5, A[1])], "the same target"),
        ([], "give --target (repeat it for several targets) or --targets FILE"),
        (["--target", lonlat(*A), "--targets", "FILE"], "not both"),
        (["--targets", "FILE", "--target-crs", "EPSG:32618"], "--targets files carry their CRS"),
        (["--target", lonlat(*A), "--target", lonlat(-40.0, 0.0)], "is inside a building"),
    ],
)
def test_repeated_and_conflicting_targets_are_one_line(
    city: dict[str, Path], extra: list, message: str
) -> None:
    path = targets_file(city["dir"], [{"x": A[0], "y": A[1], "id": "a"},
                                      {"x": B[0], "y": B[1], "id": "b"}])  # fmt: skip
    extra = [path if e == "FILE" else e for e in extra]
    line = _one_line_error(run(*args(city, city["dir"] / "o", *extra)))
    assert message in line
    assert not (city["dir"] / "o").exists()


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        (
            [{"x": 0.0, "y": 0.0, "id": "a"}, {"x": 140.0, "y": 0.0, "id": "a"}],
            "id 'a' is given twice",
        ),
        ([{"x": 0.0, "y": 0.0}, {"x": 140.0, "y": 0.0}], "need an 'id'"),
        ([{"x": 0.0, "y": 0.0, "id": "a", "weight": -2.0}], "weights are positive"),
    ],
)
def test_bad_target_files_are_one_line(city: dict[str, Path], rows: list, message: str) -> None:
    path = targets_file(city["dir"], rows)
    line = _one_line_error(run(*args(city, city["dir"] / "o", "--targets", path)))
    assert str(path) in line and message in line


def test_a_loiter_shape_for_several_targets_is_one_line(city: dict[str, Path]) -> None:
    extra = ["--shape", "racetrack", "--target", lonlat(*A), "--target", lonlat(*B)]
    line = _one_line_error(run(*args(city, city["dir"] / "o", *extra)))
    assert "several targets are planned on circles" in line
    assert not (city["dir"] / "o").exists()


def test_a_target_file_of_lines_is_refused(city: dict[str, Path]) -> None:
    path = city["dir"] / "lines.geojson"
    gpd.GeoDataFrame(
        {"id": ["x"]}, geometry=[shapely.LineString([(0, 0), (1, 1)])], crs="EPSG:4326"
    ).to_file(path)
    line = _one_line_error(run(*args(city, city["dir"] / "o", "--targets", path)))
    assert "not a Point" in line


def test_old_single_target_plans_still_load(tmp_path: Path) -> None:
    # the smallest plan of format version 1 as geotrack wrote it before several targets
    # (no format_version key: version 1)
    old = {
        "crs": "EPSG:32618", "target": {"lon": -74.0, "lat": 40.7, "x": 583000.0, "y": 4507000.0},
        "centre": {"lon": -74.0, "lat": 40.7, "x": 583010.0, "y": 4507000.0}, "radius_m": 120.0,
        "altitude_m": 120.0, "phases_deg": [0.0, 180.0], "n_theta": 36, "r_tgt_m": 100.0,
        "target_height_m": 1.5,
    }  # fmt: skip
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(old))
    assert read_plan_json(path) == old
    assert plan_documents(old) == [old] and not is_fleet_document(old)
