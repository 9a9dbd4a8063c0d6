"""report.html after several targets: a mission's page (`simulate --n-targets --html`, `report`),
a several-target plan's page (`plan --target A --target B --html`), an evaluation's tables.

What the page carries is checked against the files the commands wrote (``tracks.geojson``,
``metrics.json``, ``plan.json``, ``orbits.geojson``), never against the page itself; in a
real browser (headless Chromium, the fixtures of tests/test_report_browser.py) the time
slider puts every target where ``tracks.geojson`` has it, in its group's colour.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import DEMO_CITY, DEMO_DEM
from geotrack_cli.main import cli
from test_report import page_data
from test_report_browser import _idle, browser, opened  # noqa: F401 (browser: a fixture)

from geotrack.export.group_colours import GROUP_COLOURS
from geotrack.outputs import read_manifest
from geotrack.report.data import report_data
from geotrack.report.folder import read_output_set

MAP = ["--buildings", DEMO_CITY, "--dem", DEMO_DEM]
FAST = ["--n-ground", "60", "--n-theta", "24", "--max-range", "400"]


def run(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def mission(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two generated targets that start together and split, 3 UAVs, 20 s (41 logged times)."""
    out = tmp_path_factory.mktemp("targets") / "sim"
    r = run("simulate", *MAP, "--n-targets", "2", "--uavs", "3", "--duration", "20",
            "--strategies", "split,horizon", *FAST, "--out", out, "--html")  # fmt: skip
    assert r.exit_code == 0, r.output
    assert r.output.strip().splitlines()[-1].endswith("tracks.geojson, report.html")
    return out


def _file_tracks(path: Path) -> dict:
    """``(strategy, vehicle, target) -> (times, coordinates)`` of a tracks.geojson."""
    out = {}
    for f in json.loads(path.read_text())["features"]:
        p = f["properties"]
        out[(p["strategy"], p["vehicle"], p.get("target"))] = (
            p["times_s"],
            np.asarray(f["geometry"]["coordinates"], float),
        )
    return out


def _groups_at(assignment: list[dict], t: float) -> list[dict]:
    """The groups of the replan in effect at ``t`` (the last one at or before it)."""
    return [step for step in assignment if step["t_s"] <= t + 1e-9][-1]["groups"]


def _colour_of(groups: list[dict], ids: list[str], member: str, key: str) -> str:
    """The plan's colour rule by hand: the g-th group by its smallest target gets tab10[g]."""
    ranked = sorted(groups, key=lambda g: min(ids.index(t) for t in g["targets"]))
    return next(GROUP_COLOURS[g] for g, grp in enumerate(ranked) if member in grp[key])


def test_each_targets_track_and_estimate_are_the_files(mission: Path):
    data = page_data(mission / "report.html")
    metrics = json.loads((mission / "metrics.json").read_text())
    ids = [t["id"] for t in metrics["targets"]]
    file = _file_tracks(mission / "tracks.geojson")
    datum = data["map"]["datum_m"]
    assert [f["strategy"] for f in data["tracks"]["flights"]] == list(metrics["strategies"])
    for flight in data["tracks"]["flights"]:
        assert flight["step"] == 1 and flight["target_ids"] == ids
        for k, target in enumerate(ids):
            for vehicle, drawn in (
                ("target", flight["targets"][k]),
                ("estimate", flight["estimates"][k]),
            ):
                times, coords = file[(flight["strategy"], vehicle, target)]
                assert flight["times"] == times
                got = np.asarray(drawn)
                np.testing.assert_allclose(got[:, :2], coords[:, :2], atol=6e-7)  # 6 decimals
                np.testing.assert_allclose(got[:, 2], coords[:, 2] - datum, atol=0.051)
        for u, uav in enumerate(flight["uavs"]):
            _, coords = file[(flight["strategy"], f"uav{u}", None)]
            np.testing.assert_allclose(np.asarray(uav)[:, :2], coords[:, :2], atol=6e-7)


def test_per_target_figures_are_the_metrics_file(mission: Path):
    data = page_data(mission / "report.html")
    metrics = json.loads((mission / "metrics.json").read_text())
    ids = [t["id"] for t in metrics["targets"]]
    (table,) = [b for b in data["blocks"] if "columns" in b]
    assert table["columns"][:4] == ["strategy", "mean seen", "min seen", "all seen"]
    for row in table["rows"]:
        m = metrics["strategies"][row[0]]
        assert float(row[1]) == pytest.approx(m["mean_fraction_seen"], abs=5e-4)
        assert float(row[2]) == pytest.approx(m["min_fraction_seen"], abs=5e-4)
        assert float(row[3]) == pytest.approx(m["all_seen_fraction"], abs=5e-4)
        for target in ids:
            seen, loss = row[table["columns"].index(f"{target}: seen / longest loss")].split(" / ")
            assert float(seen) == pytest.approx(m["fraction_seen"][target], abs=5e-4)
            assert float(loss.removesuffix(" s")) == pytest.approx(
                m["longest_loss_s"][target], abs=0.05
            )
    assert [r[0] for r in table["rows"]] == list(metrics["strategies"])


def test_lines_of_sight_and_groups_are_the_loops(mission: Path):
    data = page_data(mission / "report.html")
    metrics = json.loads((mission / "metrics.json").read_text())
    ids = [t["id"] for t in metrics["targets"]]
    n_regroupings = 0
    for flight in data["tracks"]["flights"]:
        m = metrics["strategies"][flight["strategy"]]
        seen = np.asarray(flight["seen"])  # [uav][target][frame], every logged time
        assert seen.shape == (3, len(ids), len(flight["times"]))
        # seen by any UAV at every logged time: the loop's own per-target fraction
        for k, target in enumerate(ids):
            assert seen[:, k].any(axis=0).mean() == pytest.approx(m["fraction_seen"][target])
        replans = flight["replans"]
        assert [r["t"] for r in replans] == [s["t_s"] for s in m["assignment"]]
        for r, step in zip(replans, m["assignment"], strict=True):
            drawn = {(tuple(ids[t] for t in g["targets"]), tuple(g["uavs"])) for g in r["groups"]}
            logged = {(tuple(g["targets"]), tuple(g["uavs"])) for g in step["groups"]}
            assert drawn == logged
            for g in r["groups"]:
                assert g["colour"] == _colour_of(step["groups"], ids, ids[g["targets"][0]],
                                                 "targets")  # fmt: skip
        assert sum(r["regrouped"] for r in replans) == m["regroupings"]
        n_regroupings += m["regroupings"]
    assert n_regroupings > 0  # the timeline has something to mark


def test_report_of_the_folder_again_and_its_manifest(mission: Path, tmp_path: Path):
    before = page_data(mission / "report.html")
    mission = Path(shutil.copytree(mission, tmp_path / "copy"))  # the others read the original
    r = run("report", mission, *MAP)  # the same page from the folder and the map
    assert r.exit_code == 0, r.output
    again = page_data(mission / "report.html")
    assert again["tracks"] == before["tracks"] and again["blocks"] == before["blocks"]
    assert "report.html" in {f["name"] for f in read_manifest(mission)["files"]}
    r = run("report", mission)  # without the map: no buildings, no lines of sight
    assert r.exit_code == 0, r.output
    bare = page_data(mission / "report.html")
    assert "map" not in bare and bare["tracks"]["flights"][0]["seen"] is None
    assert len(bare["tracks"]["flights"][0]["targets"]) == 2


def test_gif_is_still_refused_with_several_targets(tmp_path: Path):
    r = run("simulate", *MAP, "--n-targets", "2", "--gif", *FAST, "--out", tmp_path / "o")
    assert r.exit_code == 2
    assert "--gif animates one target; with several targets --html" in r.output
    assert not (tmp_path / "o").exists()


def test_plan_for_several_targets_html(tmp_path: Path):
    out = tmp_path / "plan"
    r = run("plan", *MAP, "--target", "-119.052,40.849", "--target", "-119.047,40.852",
            "--uavs", "3", *FAST, "--out", out, "--html")  # fmt: skip
    assert r.exit_code == 0, r.output
    printed = r.output.strip().splitlines()
    assert printed[-1].startswith("wrote") and printed[-1].endswith("report.html")
    data = page_data(out / "report.html")
    assert data["headline"] == printed[:-1]  # the console's lines
    doc = json.loads((out / "plan.json").read_text())
    # each target's samples, scored on its group's orbit: the planner's fraction seen
    for drawn, t in zip(data["plan"]["targets"], doc["targets"], strict=True):
        assert drawn["id"] == t["id"] and drawn["group"] == t["group"]
        assert drawn["mean"] == pytest.approx(t["visibility"]["optimised"], abs=1e-9)
    assert data["plan"]["samples_mean"] == pytest.approx(doc["objective"]["value"], abs=1e-9)
    assert len(data["plan"]["samples"]) == sum(t["region"]["n_samples"] for t in doc["targets"])
    # every orbit and point in its group's colour, as orbits.geojson has it
    colours = {
        (f["properties"]["kind"], f["properties"]["uav"]): f["properties"]["colour"]
        for f in json.loads((out / "orbits.geojson").read_text())["features"]
        if f["properties"]["kind"] in ("orbit", "start")
    }
    drawn_colours = {(o["kind"], o["uav"]): o["colour"] for o in data["plan"]["orbits"]}
    drawn_colours |= {(p["kind"], p["uav"]): p["colour"] for p in data["plan"]["points"]}
    assert {k: drawn_colours[k] for k in colours} == colours
    assert len(set(colours.values())) == len(doc["groups"])
    assert data["plan"]["visibility"]["legend"]["max"] == 1.0
    bare = report_data(read_output_set(out))  # without the map: the orbits and points only
    assert bare["headline"] == data["headline"] and "samples" not in bare["plan"]
    assert {(o["kind"], o["uav"]): o["colour"] for o in bare["plan"]["orbits"]}.items() >= {
        k: v for k, v in colours.items() if k[0] == "orbit"
    }.items()


@pytest.mark.slow
def test_evaluation_after_several_targets_has_its_per_target_table(tmp_path: Path):
    out = tmp_path / "ev"
    r = run("simulate", *MAP, "--n-targets", "2", "--uavs", "3", "--duration", "6",
            "--strategies", "split,centred", *FAST, "--runs", "2", "--workers", "1",
            "--out", out, "--html")  # fmt: skip
    assert r.exit_code == 0, r.output
    data = page_data(out / "report.html")
    metrics = json.loads((out / "metrics.json").read_text())
    tables = [b for b in data["blocks"] if "columns" in b]
    assert len(tables) == 2 and "tracks" not in data  # the summary.md's, then per target
    assert tables[1]["columns"] == ["strategy", "target 0: seen", "target 0: longest loss",
                                    "target 1: seen", "target 1: longest loss"]  # fmt: skip
    for row in tables[1]["rows"]:
        e = metrics["strategies"][row[0]]
        for k in range(2):
            assert float(row[1 + 2 * k]) == pytest.approx(
                e["per_target_fraction_seen"][k], abs=5e-4
            )
            assert float(row[2 + 2 * k].removesuffix(" s")) == pytest.approx(
                e["per_target_longest_loss_s"][k], abs=0.05
            )


@pytest.fixture(scope="module")
def mission_page(browser: object, mission: Path) -> Iterator[tuple[object, dict]]:  # noqa: F811
    yield from opened(browser, mission / "report.html")


def test_in_the_browser_every_target_is_where_the_file_puts_it(
    mission_page: tuple, mission: Path
) -> None:
    pg, log = mission_page
    assert log["refused"] == [] and log["errors"] == []
    assert [m for m in log["console"] if m[0] == "error"] == []
    metrics = json.loads((mission / "metrics.json").read_text())
    ids = [t["id"] for t in metrics["targets"]]
    file = _file_tracks(mission / "tracks.geojson")
    strategy = pg.evaluate("window.geotrackReport.flight.strategy")
    assignment = metrics["strategies"][strategy]["assignment"]
    ticks = pg.locator("#regroupings .tick").count()
    assert ticks == metrics["strategies"][strategy]["regroupings"]
    n = pg.evaluate("window.geotrackReport.flight.times.length")
    for frame in (0, n // 2, n - 1):
        pg.locator("#time").fill(str(frame))
        _idle(pg)
        t = pg.evaluate(f"window.geotrackReport.times()[{frame}]")
        groups = _groups_at(assignment, t)
        drawn = pg.evaluate(
            "window.geotrackReport.map.queryRenderedFeatures({layers: ['target-marker']})"
            ".map(f => ({id: f.properties.target, xy: f.geometry.coordinates,"
            " colour: f.properties.colour}))"
        )
        by_id = {d["id"]: d for d in drawn}
        assert sorted(by_id) == sorted(ids)
        for target in ids:
            times, coords = file[(strategy, "target", target)]
            lon, lat = coords[times.index(t), :2]
            assert by_id[target]["xy"][0] == pytest.approx(lon, abs=2e-6)
            assert by_id[target]["xy"][1] == pytest.approx(lat, abs=2e-6)
            assert by_id[target]["colour"] == _colour_of(groups, ids, target, "targets")
        uavs = pg.evaluate(
            "window.geotrackReport.map.queryRenderedFeatures({layers: ['uav-markers']})"
            ".map(f => ({uav: f.properties.uav, colour: f.properties.colour}))"
        )
        assert {u["uav"]: u["colour"] for u in uavs} == {
            k: _colour_of(groups, ids, k, "uavs") for k in range(3)
        }


def test_a_mission_map_of_several_targets_draws_every_targets_track(mission: Path):
    """`visibility --tracks` after several targets: the preview draws each target's track
    (read from tracks.geojson by hand), not only the first one's."""
    import rasterio.transform

    from geotrack.maps.preview import visibility_figure
    from geotrack.maps.steps import MapSteps
    from geotrack.world import World

    world = World.from_files(DEMO_CITY, dem=DEMO_DEM)
    steps = MapSteps.of_tracks(mission / "tracks.geojson", world, "horizon")
    ids = [t["id"] for t in json.loads((mission / "metrics.json").read_text())["targets"]]
    file = _file_tracks(mission / "tracks.geojson")
    for k, tid in enumerate(ids):
        lonlat = file[("horizon", "target", tid)][1]
        x, y = world.to_local(lonlat[:, 0], lonlat[:, 1])
        np.testing.assert_allclose(steps.target_track_xy[:, k], np.column_stack([x, y]), atol=1e-6)
    x0, y0 = steps.target_track_xy[0, 0]
    transform = rasterio.transform.from_origin(x0 - 200, y0 + 200, 20.0, 20.0)
    marks = steps.preview_marks(world, (20, 20), transform)
    assert marks is not None
    np.testing.assert_allclose(marks.target_xy, [x0, y0], atol=1e-9)
    ax = visibility_figure(np.zeros((20, 20)), transform, marks=marks).axes[0]
    drawn = [ln for ln in ax.get_lines() if ln.get_color() == "k"]
    assert len(drawn) == len(ids) == 2
    assert drawn[0].get_label() == "target tracks"
