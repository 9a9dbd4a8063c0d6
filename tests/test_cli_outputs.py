"""Output folders: outputs never touch inputs, and ``--out`` holds one run's files.

Each case is an output aimed at an input: it must exit 2 with one line naming both
paths, and leave every input byte for byte as it was.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import DEMO_CITY, DEMO_DEM, write_box_city
from geotrack_cli.main import cli

import geotrack
from geotrack.export.plan_json import write_plan_json
from geotrack.outputs import OutputFolder, read_manifest, sha256_file

DEMO_TARGET = "-119.05,40.85"
FAST = ["--n-ground", "200", "--n-theta", "24"]
BOXES = [[-60, -80, -20, 80, 30.0], [40, -30, 70, 30, 25.0]]


def run(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


def digests(*paths: Path) -> dict[str, str]:
    return {str(p): sha256_file(p) for p in paths}


def one_error_line(result) -> str:
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("geotrack: error: ") and "Traceback" not in result.output
    return lines[0]


@pytest.fixture
def demo(tmp_path: Path) -> dict[str, Path]:
    """The demo city copied into X/, and a plan of it in P/plan.json."""
    x, p = tmp_path / "X", tmp_path / "P"
    x.mkdir()
    p.mkdir()
    buildings = shutil.copy(DEMO_CITY, x / "demo_city.geojson")
    dem = shutil.copy(DEMO_DEM, x / "dem.tif")
    world = geotrack.World.from_files(buildings, dem)
    config = geotrack.PlanConfig(n_ground=200, n_theta=24)
    plan = geotrack.plan(world, world.to_local(-119.05, 40.85), config)
    return {
        "buildings": Path(buildings),
        "dem": Path(dem),
        "plan": write_plan_json(plan, p / "plan.json"),
    }


def test_visibility_out_equal_to_the_dem_is_refused(demo: dict[str, Path]) -> None:
    before = digests(*demo.values())
    line = one_error_line(
        run("visibility", "--buildings", demo["buildings"], "--dem", demo["dem"],
            "--plan", demo["plan"], "--out", demo["dem"])
    )  # fmt: skip
    assert line == (
        f"geotrack: error: {demo['dem']}: this output would overwrite the input file "
        f"{demo['dem']} (--dem); choose another output name"
    )
    assert digests(*demo.values()) == before


def test_plan_into_the_folder_of_its_buildings_is_refused(tmp_path: Path) -> None:
    city = write_box_city(tmp_path, BOXES)
    lon, lat = geotrack.World.from_files(city).to_lonlat(500_000.0, 4_500_000.0)
    base = ["plan", "--target", f"{lon},{lat}", *FAST]
    assert run(*base, "--buildings", city, "--out", tmp_path / "in").exit_code == 0
    orbits = tmp_path / "in" / "orbits.geojson"
    before = digests(*(tmp_path / "in").iterdir())
    line = one_error_line(run(*base, "--buildings", orbits, "--out", tmp_path / "in"))
    assert line.startswith(f"geotrack: error: {tmp_path / 'in'}: this output folder holds")
    assert f"the input file {orbits} (--buildings)" in line
    assert digests(*(tmp_path / "in").iterdir()) == before


@pytest.fixture
def previous_mission(tmp_path: Path) -> Path:
    """prev/: a finished 10 s mission (tracks.geojson among its files), with --gif."""
    city = write_box_city(tmp_path, BOXES)
    args = ["simulate", "--buildings", city, "--duration", "10", "--strategies", "centred"]
    result = run(*args, *FAST, "--gif", "--out", tmp_path / "prev")
    assert result.exit_code == 0, result.output
    return tmp_path / "prev"


@pytest.mark.parametrize("option", ["--buildings", "--target-track"])
def test_simulate_into_the_folder_of_its_input_is_refused(
    previous_mission: Path, option: str
) -> None:
    tracks = previous_mission / "tracks.geojson"
    city = previous_mission.parent / "city.geojson"
    args = ["simulate", "--duration", "10", "--strategies", "centred", *FAST]
    args += (
        ["--buildings", tracks]
        if option == "--buildings"
        else ["--buildings", city, option, tracks]
    )
    before = digests(*previous_mission.iterdir())
    line = one_error_line(run(*args, "--out", previous_mission))
    assert f"the input file {tracks} ({option})" in line
    assert digests(*previous_mission.iterdir()) == before


def test_mesh_whose_sidecar_is_the_input_is_refused(tmp_path: Path) -> None:
    sidecar = write_box_city(tmp_path, BOXES, name="city.obj.json")
    before = digests(sidecar)
    line = one_error_line(run("mesh", "--buildings", sidecar, "--out", tmp_path / "city.obj"))
    assert line == (
        f"geotrack: error: {sidecar}: this output would overwrite the input file {sidecar} "
        "(--buildings); choose another output name"
    )
    assert digests(sidecar) == before and not (tmp_path / "city.obj").exists()


def test_a_rerun_leaves_no_stale_files(tmp_path: Path, previous_mission: Path) -> None:
    # plan: 2 UAVs, then 1 -> mission-uav1.plan (the old second UAV's) is gone
    city = write_box_city(tmp_path, BOXES)
    lon, lat = geotrack.World.from_files(city).to_lonlat(500_000.0, 4_500_000.0)
    base = ["plan", "--buildings", city, "--target", f"{lon},{lat}", *FAST, "--out", tmp_path / "o"]
    assert run(*base, "--uavs", "2").exit_code == 0
    assert (tmp_path / "o" / "mission-uav1.plan").is_file()
    assert run(*base, "--uavs", "1").exit_code == 0
    names = sorted(p.name for p in (tmp_path / "o").iterdir())
    assert "mission-uav1.plan" not in names
    assert names == sorted(
        [*(f["name"] for f in read_manifest(tmp_path / "o")["files"]), "manifest.json"]
    )
    # simulate: with --gif, then without -> animation.gif is gone
    assert (previous_mission / "animation.gif").is_file()
    args = ["simulate", "--buildings", city, "--duration", "10", "--strategies", "centred"]
    assert run(*args, *FAST, "--out", previous_mission).exit_code == 0
    assert not (previous_mission / "animation.gif").exists()


def test_a_run_into_a_folder_being_written_is_refused(tmp_path: Path) -> None:
    city = write_box_city(tmp_path, BOXES)
    lon, lat = geotrack.World.from_files(city).to_lonlat(500_000.0, 4_500_000.0)
    out = tmp_path / "o"
    with OutputFolder(out):  # another run holds the folder
        line = one_error_line(
            run("plan", "--buildings", city, "--target", f"{lon},{lat}", *FAST, "--out", out)
        )
    assert line.startswith(f"geotrack: error: {out}: another geotrack run is writing this output")
    assert not out.exists()


@pytest.mark.slow
def test_two_concurrent_runs_never_interleave(tmp_path: Path) -> None:
    """Two processes plan into one folder at once: each finishes or is refused (exit 2);
    the folder then holds exactly one run's files, as its manifest lists them."""
    city = write_box_city(tmp_path, BOXES)
    lon, lat = geotrack.World.from_files(city).to_lonlat(500_000.0, 4_500_000.0)
    out = tmp_path / "o"
    geotrack_bin = Path(sys.executable).with_name("geotrack")
    procs = [
        subprocess.Popen(
            [str(geotrack_bin), "plan", "--buildings", str(city), "--target", f"{lon},{lat}",
             *FAST, "--uavs", str(n), "--seed", str(n), "--out", str(out)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        for n in (1, 2)
    ]  # fmt: skip
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    codes = [code for code, _ in results]
    assert set(codes) <= {0, 2} and 0 in codes, results
    for code, err in results:
        if code == 2:
            assert err.strip().startswith(f"geotrack: error: {out}: another geotrack run")
    manifest = read_manifest(out)
    listed = {f["name"]: f for f in manifest["files"]}
    assert sorted(p.name for p in out.iterdir()) == sorted([*listed, "manifest.json"])
    for name, f in listed.items():
        data = (out / name).read_bytes()
        assert (len(data), hashlib.sha256(data).hexdigest()) == (f["size"], f["sha256"])
    doc = json.loads((out / "plan.json").read_text())
    missions = {n for n in listed if n.startswith("mission")}
    planned = {*doc["files"]["missions"], *doc["files"]["waypoints"]}
    assert missions == planned  # the missions of that one plan
    assert sorted(p.name for p in tmp_path.iterdir()) == ["city.geojson", "o"]
