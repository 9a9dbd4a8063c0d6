"""Bad CLI inputs, each refused with exit 2 and one line, inputs unchanged.

Every case is a bad command line a user could type: it must exit 2
with exactly one ``geotrack: error: ...`` line naming the option, leave no
output folder behind (and no lock or staging folder), and leave every input
byte for byte as it was (SHA-256 before and after).
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
import warnings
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
    sha256_of,
    write_box_city,
    write_dem,
)
from geotrack_cli.main import cli
from pyproj import Transformer

from geotrack.batch.cluster import worker_count
from geotrack.errors import GeotrackWarning

FAST = ["--n-ground", "100", "--n-theta", "24"]
#: Boxes (local metres, height): three in a row east of the target, huts bounding the map.
BOXES = [
    [40, -30, 50, 30, 25.0],
    [60, -30, 70, 30, 25.0],
    [80, -30, 90, 30, 25.0],
    [-200, -200, -190, -190, 5.0],
    [190, 190, 200, 200, 5.0],
]
TO_LONLAT = Transformer.from_crs(DEFAULT_CRS, "EPSG:4326", always_xy=True)


def lonlat(x: float, y: float) -> tuple[float, float]:
    """Local metres -> lon/lat degrees."""
    return TO_LONLAT.transform(DEFAULT_ORIGIN[0] + x, DEFAULT_ORIGIN[1] + y)


def run(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture
def city(tmp_path: Path) -> dict[str, Path]:
    """A box city with a gentle DEM, in ``tmp_path/in``; outputs go to ``tmp_path``."""
    folder = tmp_path / "in"
    folder.mkdir()
    buildings = write_box_city(folder, np.array(BOXES))
    dem = write_dem(folder, lambda x, y: 10.0 + 0.01 * x, (-260, -260, 260, 260))
    lon, lat = lonlat(0.0, 0.0)
    return {"buildings": buildings, "dem": dem, "target": Path(f"{lon:.7f},{lat:.7f}")}


def refused(city: dict[str, Path], out: Path, *args: object) -> str:
    """Run a command that must be refused; check inputs, folder and the one line; the line."""
    inputs = [city["buildings"], city["dem"]]
    before = sha256_of(*inputs)
    line = one_error_line(run(*args))
    assert sha256_of(*inputs) == before
    assert not out.exists(), sorted(p.name for p in out.parent.iterdir())
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]
    return line


def map_args(city: dict[str, Path]) -> list[object]:
    return ["--buildings", city["buildings"], "--dem", city["dem"]]


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--duration", "inf"], "--duration"),
        (["--duration", "nan"], "--duration"),
        (["--duration", "1e9"], "--duration"),
        (["--dt", "nan"], "--dt"),
        (["--radius", "nan"], "--radius"),
        (["--climb-rate", "nan"], "--climb-rate"),
        (["--seed", "-1"], "--seed"),
        (["--wind", "nan,0"], "--wind"),
        (["--duration", "86400", "--dt", "0.01"], "--duration / --dt"),
    ],
)
def test_simulate_refuses_non_finite_and_huge_values(
    city: dict[str, Path], tmp_path: Path, args: list[str], option: str
) -> None:
    out = tmp_path / "sim"
    line = refused(city, out, "simulate", *map_args(city), "--strategies", "centred",
                   *FAST, *args, "--out", out)  # fmt: skip
    assert option in line


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--seed", "-1"], "'--seed': -1 is not in the range x>=0"),
        (["--storey-height", "nan"], "'--storey-height': 'nan' is not a finite number"),
        (["--default-height", "inf"], "'--default-height'"),
        (["--altitude", "nan"], "'--altitude': 'nan' is not a finite number"),
        (["--max-range", "inf"], "'--max-range': 'inf' is not a finite number"),
        (
            ["--max-range", "1.3407807929942597e+154"],
            "'--max-range': 1.3407807929942597e+154 is not in the range 0<x<=100000.0",
        ),
        (["--target-speed", "nan"], "'--target-speed'"),
        (["--clearance", "1e9"], "'--clearance': 1000000000.0 is not in the range 0<=x<=2000.0"),
        (["--n-theta", "10000000"], "'--n-theta': 10000000 is not in the range 4<=x<=3600"),
        (["--n-ground", "1e8"], "'--n-ground': '1e8' is not a valid integer"),
        (["--radius", "1e7"], "'--radius': 10000000.0 is not in the range 10.0<=x<=10000.0"),
        (["--radius", "1e-9"], "'--radius': 1e-09 is not in the range 10.0<=x<=10000.0"),
        (
            ["--n-theta", "3600", "--n-ground", "1000000"],
            "more than the budget of 4 GiB (set GEOTRACK_MEMORY_BUDGET to change it); "
            "with --n-theta = 3600 at most --n-ground = ",
        ),
    ],
)
def test_plan_refuses_bad_values_before_reading_anything(
    city: dict[str, Path], tmp_path: Path, monkeypatch, args: list[str], message: str
) -> None:
    monkeypatch.delenv("GEOTRACK_MEMORY_BUDGET", raising=False)
    out = tmp_path / "plan"
    line = refused(city, out, "plan", *map_args(city), "--target", city["target"],
                   *args, "--out", out)  # fmt: skip
    assert message in line


@pytest.mark.skipif(not DEMO_CITY.is_file(), reason="no demo data")
@pytest.mark.parametrize(
    "args",
    [
        ["--radius", "1e-9"],
        ["--seed", "-1"],
        ["--clearance", "nan"],
        ["--uavs", "0"],
        ["--loop", "nan"],
        ["--loop", "inf"],
        ["--loop-runs", "0"],
        ["--loop-runs", "1001"],
        ["--airspeed", "nan"],
    ],
)
def test_demo_refuses_what_it_used_to_write(tmp_path: Path, args: list[str]) -> None:
    out = tmp_path / "demo"
    before = sha256_of(DEMO_CITY, DEMO_DEM)
    line = one_error_line(run("demo", *args, "--out", out))
    assert args[0] in line
    assert not out.exists() and sha256_of(DEMO_CITY, DEMO_DEM) == before


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "radius_m=nan"], "--set: radius_m must be finite and >= 10"),
        (["--set", "radius_m=inf"], "--set: radius_m must be finite and >= 10"),
        (["--set", "radius_m=-5"], "--set: radius_m must be finite and >= 10 and <= 10000, got -5"),
        (["--set", "n_ground=0"], "--set: n_ground must be an integer >= 1"),
        (["--set", "n_theta=4", "--uavs", "5"], "--set: --uavs (5) must be <= n_theta (4)"),
        (["--set", "clearance_m=1e9"], "--set: clearance_m must be finite and >= 0 and <= 2000"),
        (["--seed", "-1"], "'--seed': -1 is not in the range x>=0"),
        (["--scheduler", "not a url"], "--scheduler 'not a url': not an address such as"),
        (["--scheduler", "foo://host:1"], "unknown address scheme 'foo'"),
    ],
)
def test_montecarlo_refuses_bad_settings_before_any_work(
    tmp_path: Path, args: list[str], message: str
) -> None:
    out = tmp_path / "mc"
    line = one_error_line(run("montecarlo", "--scenarios", "3", *args, "--out", out))
    assert message in line
    assert sorted(tmp_path.iterdir()) == []  # no folder, no run.json, no lock


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--altitude", "nan"], "--altitude"),
        (["--altitude", "1e308"], "--altitude"),  # finite, but the shadows' offsets would not be
        (["--radius", "nan"], "--radius"),
        (["--phases", "0,nan", "--uavs", "2"], "--phases"),
        (["--phases", "inf"], "--phases"),
        (["--resolution", "1e-300"], "resolution"),
        (["--target-height", "inf"], "--target-height"),
    ],
)
def test_visibility_refuses_non_finite_orbits(
    city: dict[str, Path], tmp_path: Path, args: list[str], option: str
) -> None:
    out = tmp_path / "v.tif"
    base = ["--centre", city["target"], "--radius", "100", "--altitude", "60"]
    for i in range(0, len(base), 2):
        if base[i] in args:
            base[i : i + 2] = [None, None]
    line = refused(city, out, "visibility", *map_args(city),
                   *[b for b in base if b is not None], *args, "--out", out)  # fmt: skip
    assert option in line


def test_an_unwritable_out_is_an_input_error(city: dict[str, Path], tmp_path: Path) -> None:
    # /proc and /sys take no new files, even from root
    before = sha256_of(city["buildings"], city["dem"])
    for out in ("/proc/geotrack-test-out", "/sys/geotrack-test-out", "/proc/sys/x/y"):
        line = one_error_line(
            run("plan", *map_args(city), "--target", city["target"], *FAST, "--out", out)
        )
        assert line.startswith(f"geotrack: error: {out}: cannot ")
        assert not Path(out).exists()
    assert sha256_of(city["buildings"], city["dem"]) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_out_is_an_input_error(city: dict[str, Path], tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        line = one_error_line(
            run("plan", *map_args(city), "--target", city["target"], *FAST, "--out", ro / "o")
        )
        assert "Permission denied" in line and not (ro / "o").exists()
    finally:
        ro.chmod(0o755)


def write_track(path: Path, xy: list[tuple[float, float]]) -> Path:
    """A GeoJSON LineString in the test CRS from local metres."""
    coords = [[DEFAULT_ORIGIN[0] + x, DEFAULT_ORIGIN[1] + y] for x, y in xy]
    doc = {
        "type": "Feature",
        "crs": {"type": "name", "properties": {"name": DEFAULT_CRS}},
        "geometry": {"type": "LineString", "coordinates": coords},
        "properties": {},
    }
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    ("end", "count"),
    [((45.0, 0.0), 1), ((150.0, 0.0), 3)],  # ends inside the first box; crosses all three
)
def test_a_target_track_through_buildings_is_refused_where_it_enters(
    city: dict[str, Path], tmp_path: Path, end: tuple[float, float], count: int
) -> None:
    track = write_track(tmp_path / "track.geojson", [(-150.0, 0.0), end])
    before = sha256_of(track)
    out = tmp_path / "sim"
    args = ["--target-track", track, "--track-speed", "10", "--strategies", "centred"]
    line = refused(city, out, "simulate", *map_args(city), *args, *FAST, "--out", out)
    # enters the box x = 40..50 at x = 40: 190 m from the start at 10 m/s
    lon, lat = lonlat(40.0, 0.0)
    m = re.search(r"at t = ([0-9.]+) s \(([-0-9.]+),([-0-9.]+) \(lon,lat\)\)", line)
    assert m is not None, line
    assert float(m.group(1)) == pytest.approx(19.0, abs=0.05)
    assert (float(m.group(2)), float(m.group(3))) == pytest.approx((lon, lat), abs=1e-6)
    assert f"touches {count} footprint(s)" in line and "track.geojson" in line
    assert sha256_of(track) == before


def test_a_track_beside_the_buildings_is_accepted(city: dict[str, Path], tmp_path: Path) -> None:
    track = write_track(tmp_path / "track.geojson", [(-150.0, -60.0), (150.0, -60.0)])
    r = run("simulate", *map_args(city), "--target-track", track, "--track-speed", "10",
            "--strategies", "centred", "--duration", "4", "--radius", "60", "--turn-radius", "50",
            *FAST, "--out", tmp_path / "sim")  # fmt: skip
    assert r.exit_code == 0, r.output
    assert r.stderr == ""


def test_target_errors_echo_the_lon_lat_as_typed(city: dict[str, Path], tmp_path: Path) -> None:
    lon, lat = lonlat(45.0, 0.0)  # inside the first box
    typed = f"{lon:.6f},{lat:.6f}"
    out = tmp_path / "o"
    line = refused(city, out, "plan", *map_args(city), "--target", typed, *FAST, "--out", out)
    assert f"--target {typed} (lon,lat) is inside a building footprint" in line
    far = f"{lon + 1:.4f},{lat:.4f}"
    line = refused(city, out, "plan", *map_args(city), "--target", far, *FAST, "--out", out)
    assert f"--target {far} (lon,lat) is outside the map (lon " in line
    assert str(DEFAULT_ORIGIN[0] + 45) not in line  # no UTM metres
    x, y = DEFAULT_ORIGIN[0] + 45.0, DEFAULT_ORIGIN[1]
    typed_xy = f"{x:.1f},{y:.1f}"
    line = refused(city, out, "plan", *map_args(city), "--target", typed_xy,
                   "--target-crs", DEFAULT_CRS, *FAST, "--out", out)  # fmt: skip
    assert f"--target {typed_xy} (in {DEFAULT_CRS}) is inside a building footprint" in line


def test_a_huge_coordinate_is_rounded_in_the_message(tmp_path: Path) -> None:
    doc = {
        "type": "FeatureCollection",
        "crs": {"type": "name", "properties": {"name": DEFAULT_CRS}},
        "features": [
            {
                "type": "Feature",
                "properties": {"height": 12},
                "geometry": {
                    "type": "Polygon",
                    "coordinates": [[[1e300, 0], [1e300 + 1, 0], [1e300, 1], [1e300, 0]]],
                },
            }
        ],
    }
    path = tmp_path / "huge.geojson"
    path.write_text(json.dumps(doc))
    for args in ([], ["--crs", DEFAULT_CRS]):
        line = one_error_line(run("info", "--buildings", path, *args))
        assert "coordinates reach 1e+300" in line and len(line) < 300


def mixed_heights(tmp_path: Path) -> Path:
    """Buildings whose 'height' mixes text and numbers: pyogrio warns while reading them."""
    ring = [[0, 0], [20, 0], [20, 20], [0, 20], [0, 0]]
    features = [
        {
            "type": "Feature",
            "properties": {"height": h},
            "geometry": {
                "type": "Polygon",
                "coordinates": [[[DEFAULT_ORIGIN[0] + x + 50 * i, DEFAULT_ORIGIN[1] + y]
                                 for x, y in ring]],
            },
        }
        for i, h in enumerate(["nan", 12, "inf"])
    ]  # fmt: skip
    doc = {
        "type": "FeatureCollection",
        "crs": {"type": "name", "properties": {"name": DEFAULT_CRS}},
        "features": features,
    }
    path = tmp_path / "mixed.geojson"
    path.write_text(json.dumps(doc))
    return path


def test_library_warnings_never_reach_stderr(tmp_path: Path) -> None:
    path = mixed_heights(tmp_path)
    debug = run("--debug", "info", "--buildings", path)
    assert debug.exit_code == 0 and "UserWarning" in debug.stderr  # the warning is real
    quiet = run("info", "--buildings", path)
    assert quiet.exit_code == 0 and quiet.stderr == ""
    line = one_error_line(run("info", "--buildings", path, "--crs", "EPSG:999999"))
    assert "EPSG:999999" in line  # the warning came first; only the error line is shown


def test_geotrack_warnings_are_one_line_with_option_names(monkeypatch) -> None:
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    with pytest.warns(GeotrackWarning, match="n_workers 64 capped at 2") as record:
        assert worker_count(64) == 2
    assert record[0].message.params == ("n_workers",)  # type: ignore[union-attr]
    assert worker_count(None) == 2 and worker_count(1) == 1
    from geotrack_cli.main import quiet_libraries

    with quiet_libraries(debug=False):
        from click.testing import CliRunner as Runner

        runner = Runner()
        with runner.isolation() as (_, _, err):
            warnings.warn(record[0].message, stacklevel=1)
            warnings.warn("numpy noise", RuntimeWarning, stacklevel=1)
            text = err.getvalue().decode()
    assert text == "geotrack: warning: --workers 64 capped at 2, the CPU count of this machine\n"


@pytest.mark.slow
def test_montecarlo_with_too_many_workers_prints_one_line(tmp_path: Path) -> None:
    import subprocess

    r = subprocess.run(
        [sys.executable, "-m", "geotrack_cli", "montecarlo", "--scenarios", "2", "--workers",
         "64", "--out", str(tmp_path / "mc")],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    cpus = os.cpu_count() or 1
    assert r.stderr.splitlines() == [
        f"geotrack: warning: --workers 64 capped at {cpus}, the CPU count of this machine"
    ] or (cpus >= 64 and r.stderr == "")
    assert json.loads((tmp_path / "mc" / "summary.json").read_text())["run"]["n_scenarios"] == 2


@pytest.mark.parametrize(
    "command",
    [
        ["plan", "--target", "TARGET", *FAST],
        ["simulate", "--strategies", "centred", "--duration", "nan"],
        ["visibility", "--centre", "TARGET", "--radius", "100", "--altitude", "nan"],
        ["mesh"],
    ],
)
def test_no_command_leaves_an_empty_out_after_a_failure(
    city: dict[str, Path], tmp_path: Path, command: list[str]
) -> None:
    broken = tmp_path / "broken.geojson"
    broken.write_text("not GeoJSON")
    out = tmp_path / "nested" / ("o.glb" if command[0] == "mesh" else "o")
    if command[0] == "visibility":
        out = out.with_suffix(".tif")
    args = [str(city["target"]) if a == "TARGET" else a for a in command]
    r = run(*args, "--buildings", broken, "--out", out)
    one_error_line(r)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.geojson", "in"]


def test_a_track_with_a_nan_time_is_refused(city: dict[str, Path], tmp_path: Path) -> None:
    # refused, not simulated into a NaN-filled metrics.json
    track = tmp_path / "t.geojson"
    doc = json.loads(write_track(track, [(-150.0, -60.0), (0.0, -60.0)]).read_text())
    doc["properties"]["times_s"] = [0.0, math.nan]
    track.write_text(json.dumps(doc).replace("NaN", '"nan"'))
    out = tmp_path / "sim"
    line = refused(city, out, "simulate", *map_args(city), "--target-track", track,
                   "--strategies", "centred", *FAST, "--out", out)  # fmt: skip
    assert "t.geojson" in line


def test_a_dem_without_a_crs_is_refused_unless_the_user_says_which(
    city: dict[str, Path], tmp_path: Path
) -> None:
    # the same DEM without a CRS: never silently taken to be in the buildings' CRS
    nocrs = write_dem(tmp_path, lambda x, y: 10.0 + 0.01 * x, (-260, -260, 260, 260),
                      name="nocrs.tif", crs=None)  # fmt: skip
    before = sha256_of(city["buildings"], nocrs)
    line = one_error_line(run("info", "--buildings", city["buildings"], "--dem", nocrs))
    assert (
        line
        == f"geotrack: error: {nocrs}: DEM has no CRS; say which it is in with --dem-crs or --crs"
    )
    for option in ("--dem-crs", "--crs"):
        ok = run("info", "--buildings", city["buildings"], "--dem", nocrs, option, DEFAULT_CRS)
        assert ok.exit_code == 0 and ok.stderr == "", ok.output
    assert sha256_of(city["buildings"], nocrs) == before


def test_a_dem_without_georeferencing_is_refused_without_rasterio_warnings(
    tmp_path: Path,
) -> None:
    import rasterio

    path = tmp_path / "plain.tif"
    with warnings.catch_warnings():  # rasterio says so while writing it
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(path, "w", driver="GTiff", width=8, height=8, count=1,
                           dtype="float32") as dst:  # fmt: skip
            dst.write(np.zeros((1, 8, 8), dtype="float32"))
    line = one_error_line(run("info", "--dem", path, "--dem-crs", DEFAULT_CRS))
    assert line == f"geotrack: error: {path}: DEM is not georeferenced (no CRS, no geotransform)"


def test_a_buildings_file_without_a_crs_names_the_option(tmp_path: Path) -> None:
    shp = write_box_city(tmp_path, np.array(BOXES), name="nocrs.shp")
    for sidecar in tmp_path.glob("nocrs.prj"):
        sidecar.unlink()
    line = one_error_line(run("info", "--buildings", shp))
    assert line == f"geotrack: error: {shp}: file has no CRS; say which it is in with --crs"
    assert run("info", "--buildings", shp, "--crs", DEFAULT_CRS).exit_code == 0


@pytest.mark.parametrize(
    ("key", "value"),
    [("radius_m", math.nan), ("altitude_m", math.inf), ("phases_deg", [0, math.nan])],
)
def test_a_plan_file_with_non_finite_values_is_refused_by_visibility(
    city: dict[str, Path], tmp_path: Path, key: str, value: object
) -> None:
    good = tmp_path / "p"
    r = run("plan", *map_args(city), "--target", city["target"], "--radius", "60",
            "--altitude", "80", *FAST, "--out", good)  # fmt: skip
    assert r.exit_code == 0, r.output
    doc = json.loads((good / "plan.json").read_text())
    doc[key] = value
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))  # NaN / Infinity tokens, as Python writes them
    out = tmp_path / "v.tif"
    line = refused(city, out, "visibility", *map_args(city), "--plan", bad, "--around", "50",
                   "--resolution", "10", "--out", out)  # fmt: skip
    assert "bad.json" in line or "orbit" in line


@pytest.mark.parametrize("command", [["visibility", "--centre", "0,0"], ["mesh"]])
def test_a_single_file_command_without_out_is_a_usage_error(command: list[str], city) -> None:
    # click takes an explicit default of None as a default: --out was never "missing"
    # and the command failed later with an internal error (exit 1)
    result = run(*command, "--buildings", city["buildings"])
    assert result.exit_code == 2
    assert "Missing option '--out'" in result.output
