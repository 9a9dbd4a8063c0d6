"""`simulate --targets FILE` and `--n-targets K`: the track files, the outputs, bad input.

Track files are written here in the test CRS (local metres on the box city of
``conftest``); what the outputs say of the targets is checked against those files.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import (
    DEFAULT_CRS,
    DEFAULT_ORIGIN,
    DEMO_CITY,
    DEMO_DEM,
    one_error_line,
    write_box_city,
    write_dem,
)
from geotrack_cli.main import cli
from pyproj import CRS, Transformer

from geotrack.errors import InputError
from geotrack.io.tracks import read_tracks

FAST = ["--n-ground", "60", "--n-theta", "24", "--radius", "60", "--turn-radius", "50"]
TO_LONLAT = Transformer.from_crs(DEFAULT_CRS, "EPSG:4326", always_xy=True)
#: Two boxes east of the centre, huts bounding the map (local metres, height).
BOXES = [[40, -30, 50, 30, 25.0], [60, -30, 70, 30, 25.0], [-200, -200, -190, -190, 5.0],
         [190, 190, 200, 200, 5.0]]  # fmt: skip


def run(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture
def city(tmp_path: Path) -> list[object]:
    folder = tmp_path / "in"
    folder.mkdir()
    buildings = write_box_city(folder, np.array(BOXES))
    dem = write_dem(folder, lambda x, y: 10.0 + 0.01 * x, (-260, -260, 260, 260))
    return ["--buildings", buildings, "--dem", dem]


def feature(name: object, xy: list, times: list | None = None) -> dict:
    coords = [[DEFAULT_ORIGIN[0] + x, DEFAULT_ORIGIN[1] + y] for x, y in xy]
    props: dict = {} if name is None else {"id": name}
    if times is not None:
        props["times_s"] = times
    return {"type": "Feature", "properties": props,
            "geometry": {"type": "LineString", "coordinates": coords}}  # fmt: skip


def write_tracks(path: Path, feats: list[dict]) -> Path:
    doc = {"type": "FeatureCollection", "features": feats,
           "crs": {"type": "name", "properties": {"name": DEFAULT_CRS}}}  # fmt: skip
    path.write_text(json.dumps(doc))
    return path


def test_read_tracks_geojson_and_gpx(tmp_path: Path) -> None:
    gj = write_tracks(tmp_path / "t.geojson", [
        feature("a", [(0, 0), (100, 0)], [0, 10]),
        feature(7, [(0, 50), (0, 150), (30, 150)], [0, 5, 8]),
    ])  # fmt: skip
    (a, ta), (b, tb) = read_tracks(gj, CRS(DEFAULT_CRS))
    assert (a, b) == ("a", "7")
    np.testing.assert_allclose(ta.position(5.0), np.array(DEFAULT_ORIGIN) + (50.0, 0.0))
    np.testing.assert_allclose(tb.times_s, [0, 5, 8])
    gpx = tmp_path / "t.gpx"
    pts = "".join(f'<trkpt lat="{52 + k * 1e-4}" lon="13.4"><time>2024-01-01T00:00:0{k}Z</time>'
                  "</trkpt>" for k in range(3))  # fmt: skip
    gpx.write_text(
        f'<gpx xmlns="http://www.topografix.com/GPX/1/1"><trk><name>car</name><trkseg>'
        f"{pts}</trkseg></trk><trk><name>van</name><trkseg>{pts}</trkseg></trk></gpx>"
    )
    named = read_tracks(gpx, CRS("EPSG:25833"))
    assert [n for n, _ in named] == ["car", "van"]
    # 1e-4 degrees of latitude per second: about 11.1 m/s
    assert named[0][1].max_speed_mps == pytest.approx(11.1, abs=0.1)
    np.testing.assert_allclose(named[1][1].times_s, [0, 1, 2])


@pytest.mark.parametrize(
    ("feats", "message"),
    [
        (
            [feature("a", [(0, 0), (9, 0)]), feature("a", [(0, 9), (9, 9)])],
            "target id 'a' given twice",
        ),
        ([feature("a", [(0, 0), (9, 0)]), feature("b", [])], "track 'b' is empty"),
        ([feature("a", [(0, 0), (9, 0)]), feature("b", [(5, 5)])], "track 'b' is empty"),
        ([feature(None, [(0, 0), (9, 0)])], "LineString 0 has no id"),
        ([feature("a", [(-150, 0), (45, 0)])], "track 'a'.*footprint"),
    ],
)
def test_bad_targets_files_are_one_line(city, tmp_path: Path, feats, message) -> None:
    path = write_tracks(tmp_path / "bad.geojson", feats)
    out = tmp_path / "sim"
    r = run("simulate", *city, "--targets", path, "--track-speed", "10", *FAST, "--out", out)
    line = one_error_line(r)
    assert "bad.geojson" in line
    assert re.search(message, line), line
    assert not out.exists()


def test_conflicting_options(city, tmp_path: Path) -> None:
    path = write_tracks(tmp_path / "t.geojson", [feature("a", [(-150, -60), (150, -60)])])
    for extra in (["--n-targets", "2"], ["--target-track", path], ["--gif"], ["--runs", "2"]):
        r = run("simulate", *city, "--targets", path, *extra, *FAST, "--out", tmp_path / "o")
        one_error_line(r)
    r = run("simulate", *city, "--targets", path, "--strategies", "split,nope", *FAST,
            "--out", tmp_path / "o")  # fmt: skip
    assert "unknown strategy 'nope' for several targets" in one_error_line(r)
    r = run("simulate", *city, "--n-targets", "2", "--shape", "racetrack", *FAST,
            "--out", tmp_path / "o")  # fmt: skip
    line = one_error_line(r)  # refused before any warning about the strategies it ignores
    assert "--shape racetrack: loiter shapes are flown for one target" in line, line


def test_two_tracks_fly_and_the_outputs_name_each_target(city, tmp_path: Path) -> None:
    west = [(-150.0, -60.0), (-150.0, 60.0)]
    south = [(-100.0, -150.0), (100.0, -150.0)]
    path = write_tracks(tmp_path / "t.geojson", [feature("west", west), feature("south", south)])
    out = tmp_path / "sim"
    r = run("simulate", *city, "--targets", path, "--track-speed", "10", "--duration", "10",
            "--uavs", "3", "--strategies", "centred", *FAST, "--out", out)  # fmt: skip
    assert r.exit_code == 0, r.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert [t["id"] for t in metrics["targets"]] == ["west", "south"]
    assert list(metrics["strategies"]) == ["split", "centred"]  # the baseline always flown
    for m in metrics["strategies"].values():
        assert set(m["fraction_seen"]) == {"west", "south"}
        assert m["mean_fraction_seen"] == pytest.approx(np.mean(list(m["fraction_seen"].values())))
        for step in m["assignment"]:  # every UAV in exactly one group
            assert sorted(u for g in step["groups"] for u in g["uavs"]) == [0, 1, 2]
    d = metrics["difference_vs_split"]["centred"]["mean"]
    s = metrics["strategies"]
    assert d == pytest.approx(s["centred"]["mean_fraction_seen"] - s["split"]["mean_fraction_seen"])
    tracks = json.loads((out / "tracks.geojson").read_text())["features"]
    west_f = next(f for f in tracks if f["properties"]["target"] == "west"
                  and f["properties"]["vehicle"] == "target")  # fmt: skip
    # the true track as the file gave it: 10 m/s north from (-150, -60)
    i = west_f["properties"]["times_s"].index(5.0)
    lon, lat = TO_LONLAT.transform(DEFAULT_ORIGIN[0] - 150.0, DEFAULT_ORIGIN[1] - 10.0)
    assert west_f["geometry"]["coordinates"][i][:2] == pytest.approx([lon, lat], abs=1e-7)
    uavs = [f for f in tracks if f["properties"]["vehicle"].startswith("uav")]
    assert len(uavs) == 6 and all(set(sum(f["properties"]["targets"], [])) <= {"west", "south"}
                                  for f in uavs)  # fmt: skip
    assert (out / "summary.md").read_text().count("| split |") == 1
    r = run("report", out)  # the page of several targets (tests/test_report_targets.py)
    assert r.exit_code == 0, r.output


def test_generated_walks_on_the_bundled_data(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    r = run("simulate", "--buildings", DEMO_CITY, "--dem", DEMO_DEM, "--n-targets", "2",
            "--uavs", "3", "--duration", "10", "--strategies", "split,horizon",
            "--n-ground", "60", "--n-theta", "24", "--out", out)  # fmt: skip
    assert r.exit_code == 0, r.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert [t["id"] for t in metrics["targets"]] == ["t0", "t1"]
    assert "horizon" in r.output and "t1: seen" in r.output
    with pytest.raises(InputError, match="no such file"):
        read_tracks(tmp_path / "nope.geojson", CRS(DEFAULT_CRS))
