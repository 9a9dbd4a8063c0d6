"""report.html: the data it shows (checked against hand geometry and the plan's own figures),
its place in the output set, and the commands that write it. The page in a real browser:
tests/test_report_browser.py."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import DEFAULT_ORIGIN, DEMO_CITY, DEMO_DEM, box_world
from geotrack_cli.main import cli

import geotrack
from geotrack.closedloop.tracks_file import read_tracks_file
from geotrack.export.plan_outputs import write_outputs
from geotrack.export.plan_summary import plan_summary_lines
from geotrack.outputs import read_manifest, sha256_file
from geotrack.report import page as page_module
from geotrack.report.data import report_data
from geotrack.report.folder import read_output_set
from geotrack.report.page import SIZE_BUDGET_BYTES, render_page, write_report
from geotrack.report.tracks import animation

DEMO_TARGET = "-119.05,40.85"


def page_data(path: Path) -> dict:
    """The JSON data a written page carries."""
    text = path.read_text(encoding="utf-8")
    m = re.search(r'<script id="report-data" type="application/json">(.*?)</script>', text, re.S)
    assert m is not None
    return json.loads(m.group(1))


def run(*args: object) -> object:
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def demo_world() -> geotrack.World:
    return geotrack.World.from_files(DEMO_CITY, DEMO_DEM)


@pytest.fixture(scope="module")
def demo_plan(demo_world: geotrack.World, tmp_path_factory: pytest.TempPathFactory) -> tuple:
    config = geotrack.PlanConfig(n_uavs=2, n_ground=300, sensor=geotrack.Sensor(400.0))
    plan = geotrack.plan(demo_world, demo_world.to_local(-119.05, 40.85), config)
    out = tmp_path_factory.mktemp("plan")
    write_outputs(plan, demo_world, out)
    return plan, out


def test_samples_are_the_plans_and_their_weighted_share_is_its_visibility(demo_world, demo_plan):
    plan, out = demo_plan
    data = report_data(read_output_set(out), demo_world)  # samples drawn again from plan.json
    doc = json.loads((out / "plan.json").read_text())
    samples = np.asarray(data["plan"]["samples"])
    lon, lat = demo_world.to_lonlat(plan.samples_xyz[:, 0], plan.samples_xyz[:, 1])
    np.testing.assert_allclose(samples[:, 0], lon, atol=1e-6)
    np.testing.assert_allclose(samples[:, 1], lat, atol=1e-6)
    assert data["plan"]["samples_mean"] == pytest.approx(doc["visibility"]["optimised"], abs=1e-12)
    assert data["headline"] == plan_summary_lines(doc)
    assert data["plan"]["visibility"]["legend"]["max"] == 1.0
    # every building of the map's extent is drawn, base and top over the datum
    heights = [
        f["properties"]["top"] - f["properties"]["base"]
        for f in data["map"]["buildings"]["features"]
    ]
    assert min(heights) > 0 and len(heights) > 10


def test_report_joins_the_set_and_keeps_the_rest(demo_world, demo_plan):
    _, out = demo_plan
    before = read_manifest(out)
    page = write_report(out, demo_world)
    after = read_manifest(out)
    assert page == out / "report.html"
    listed = {f["name"]: f for f in after["files"]}
    assert listed["report.html"]["sha256"] == sha256_file(page)
    for f in before["files"]:  # the rest of the set as it was, with the command that made it
        assert listed[f["name"]]["sha256"] == f["sha256"] == sha256_file(out / f["name"])
    assert after["argv"] == before["argv"]
    assert page.stat().st_size < SIZE_BUDGET_BYTES
    text = page.read_text(encoding="utf-8")
    assert "sourceMappingURL" not in text
    assert text.count("<script") == text.count("</script>") == 3  # data, MapLibre, geotrack
    assert "BSD" in text and "MapLibre" in text  # the bundled library's license travels with it


def test_page_data_cannot_close_its_script():
    data = {"title": "t", "version": "v", "headline": ["</script><b>x</b>"], "kind": "plan"}
    page = render_page(data)
    payload = page.split('type="application/json">', 1)[1].split("</script>", 1)[0]
    assert json.loads(payload)["headline"] == ["</script><b>x</b>"]


def _write_tracks(path: Path, world: geotrack.World, target: np.ndarray, uavs: np.ndarray) -> None:
    times = [float(t) for t in range(len(target))]
    feats = []
    for name, xyz in [("target", target), *((f"uav{i}", uavs[:, i]) for i in range(uavs.shape[1]))]:
        lon, lat = world.to_lonlat(xyz[:, 0], xyz[:, 1])
        coords = np.column_stack([lon, lat, xyz[:, 2]]).tolist()
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": coords},
                "properties": {"strategy": "centred", "vehicle": name, "times_s": times},
            }
        )
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))


def test_lines_of_sight_against_hand_geometry(tmp_path: Path):
    # one 20 x 20 m block, 30 m tall, at the origin; the target 30 m west of its centre
    world = box_world([[-10, -10, 10, 10, 30]])
    x0, y0 = DEFAULT_ORIGIN
    target = np.tile([x0 - 30, y0, 1.5], (3, 1))
    # frame 0: above the target; 1: low behind the block (the line crosses it at ~5 m);
    # 2: high behind it (the line passes x = -10 at 58 m, over the roof)
    uavs = np.array([[[x0 - 30, y0, 100.0]], [[x0 + 40, y0, 10.0]], [[x0 + 40, y0, 200.0]]])
    _write_tracks(tmp_path / "tracks.geojson", world, target, uavs)
    flights = read_tracks_file(tmp_path / "tracks.geojson").flights
    anim = animation(flights, 0.0, world=world)
    assert anim["flights"][0]["seen"] == [[1, 0, 1]]
    assert anim["flights"][0]["uavs"][0][2][2] == 200.0
    # decimated to at most 2 frames: every 2nd logged time, the first one kept
    few = animation(flights, 0.0, world=world, max_frames=2)["flights"][0]
    assert few["times"] == [0.0, 2.0] and few["seen"] == [[1, 1]]


def test_plan_html_headline_is_the_consoles(tmp_path: Path):
    out = tmp_path / "plan"
    r = run(
        "plan", "--buildings", DEMO_CITY, "--dem", DEMO_DEM, "--target", DEMO_TARGET,
        "--uavs", "2", "--n-ground", "200", "--max-range", "400", "--out", out, "--html",
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    printed = r.output.strip().splitlines()
    assert printed[-1].startswith(f"wrote    {out.resolve().as_posix()}/: plan.json, ")
    assert printed[-1].endswith(", plan.kml, report.html")  # the page listed like the rest
    assert page_data(out / "report.html")["headline"] == printed[:-1]
    assert "report.html" in {f["name"] for f in read_manifest(out)["files"]}
    # again from the folder alone: the recorded map is reloaded
    (out / "report.html").unlink()
    manifest = read_manifest(out)
    manifest["files"] = [f for f in manifest["files"] if f["name"] != "report.html"]
    (out / "manifest.json").write_text(json.dumps(manifest))
    r = run("report", out)
    assert r.exit_code == 0, r.output
    again = page_data(out / "report.html")
    assert again["headline"] == printed[:-1] and again["map"]["buildings"]["features"]


def test_simulate_html_shows_the_missions_table_and_its_seen_flags(tmp_path: Path, monkeypatch):
    out = tmp_path / "sim"
    r = run(
        "simulate", "--buildings", DEMO_CITY, "--dem", DEMO_DEM, "--target", DEMO_TARGET,
        "--strategies", "centred", "--duration", "30", "--n-ground", "100", "--uavs", "2",
        "--max-range", "400", "--out", out, "--html",
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    printed = r.output.strip().splitlines()
    data = page_data(out / "report.html")
    assert data["headline"] == printed[:-1]
    flight = data["tracks"]["flights"][0]
    assert flight["step"] == 1  # every logged step kept: the flags are the loop's own
    metrics = json.loads((out / "metrics.json").read_text())["strategies"]["centred"]
    seen_any = np.asarray(flight["seen"]).any(axis=0)
    assert seen_any.mean() == pytest.approx(metrics["fraction_seen"], abs=1e-12)
    per_uav = np.asarray(flight["seen"]).mean(axis=1)
    np.testing.assert_allclose(per_uav, metrics["per_uav_fraction_seen"], atol=1e-12)
    # over the size budget, the page is made again with fewer frames (61 logged: every 2nd)
    size = (out / "report.html").stat().st_size
    monkeypatch.setattr(page_module, "SIZE_BUDGET_BYTES", size - 1)
    smaller = page_module.build_report(out, geotrack.World.from_files(DEMO_CITY, DEMO_DEM))
    assert len(smaller.encode()) < size
    m = re.search(r'application/json">(.*?)</script>', smaller, re.S)
    assert m is not None and json.loads(m.group(1))["tracks"]["flights"][0]["step"] == 2


def test_visibility_html_beside_the_map(tmp_path: Path):
    out = tmp_path / "map.tif"
    r = run(
        "visibility", "--buildings", DEMO_CITY, "--dem", DEMO_DEM, "--centre", DEMO_TARGET,
        "--radius", "120", "--altitude", "120", "--uavs", "2", "--around", "80",
        "--resolution", "8", "--n-theta", "12", "--out", out, "--html",
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    printed = r.output.strip().splitlines()
    data = page_data(tmp_path / "map.html")
    assert data["headline"] == printed[:3]  # map, seen and sensor lines
    assert printed[2] == "sensor   range 400 m, elevation 0-90°"  # the default camera
    assert data["raster"]["legend"]["label"].startswith("share of the steps")
    assert data["map"]["buildings"]["features"]


def test_report_refuses_what_is_not_an_output_set(tmp_path: Path):
    (tmp_path / "notes.txt").write_text("x")
    r = run("report", tmp_path)
    assert r.exit_code == 2
    assert r.output.count("\n") == 1 and "not an output folder" in r.output


def test_montecarlo_folder_shows_its_summary_and_plots(tmp_path: Path):
    from PIL import Image

    summary = "# Monte-Carlo\n\n| method | cost change |\n|---|---|\n| paper | -3.7 % |\n"
    (tmp_path / "summary.md").write_text(summary)
    (tmp_path / "summary.json").write_text("{}")
    (tmp_path / "scenarios.parquet").write_bytes(b"")
    Image.new("RGB", (4, 3), "red").save(tmp_path / "improvement.png")
    (tmp_path / "manifest.json").write_text(json.dumps({"argv": ["x"], "files": []}))
    data = report_data(read_output_set(tmp_path))
    assert data["kind"] == "montecarlo" and data["notes"] == []
    assert data["blocks"][1] == {
        "columns": ["method", "cost change"],
        "rows": [["paper", "-3.7 %"]],
    }
    assert [im["title"] for im in data["images"]] == ["improvement.png"]
    assert "map" not in data and "tracks" not in data
