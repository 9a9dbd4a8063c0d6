"""Issue 25: the defaults a newcomer meets and the messages that must be true.

- the default method is the global one and the default camera sees 400 m, the same for
  ``PlanConfig``, the maps, ``geotrack plan``, ``simulate``, ``demo`` and
  ``visibility``; the Monte-Carlo keeps the paper's unlimited sensor;
- the clearance note states its check margin, so that "passes X m from an obstacle
  (clearance Y m plus a Z m margin)" can be checked by hand;
- a feasible optimum far worse than the infeasible centred orbit is said, with the
  altitude from which the centred orbit clears (checked by planning there);
- the radii searched stay within the vehicle's turn radius;
- the demo's headline is in demo.json and in ``demo --json``;
- the simulate table names its sensor, and a UAV flying closer than the planned
  clearance is a warning;
- info's CRS and crop notes, the visibility nodata wording, and a mesh read back.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import rasterio
from click.testing import CliRunner
from conftest import DEFAULT_ORIGIN, box_world, write_box_city, write_dem
from geotrack_cli.main import cli

from geotrack import InputError, PlanConfig, World, plan
from geotrack.closedloop import SimConfig, simulate
from geotrack.closedloop.metrics import StrategyRun, clearance_warnings
from geotrack.closedloop.summary import simulation_summary_lines
from geotrack.closedloop.walks import free_walk
from geotrack.experiments.evaluation.report import clearance_summary
from geotrack.experiments.scenarios import random_scenario
from geotrack.export.world_mesh import write_world_mesh
from geotrack.maps.orbits import map_summary_lines
from geotrack.maps.raster import SeenOptions
from geotrack.orbit import altitude_amsl, ring_points
from geotrack.planner.checks import infeasibility_reasons
from geotrack.planner.problem import CIRCLE_SPACING_M, OrbitProblem
from geotrack.sensor import DEFAULT_SENSOR, Sensor

ROOT = Path(__file__).resolve().parent.parent
DEMO_CITY, DEMO_DEM = ROOT / "data" / "demo_city.geojson", ROOT / "data" / "demo_dem.tif"
#: The map centre of the demo city: the centred orbit passes just within its margin.
CENTRE = (-119.049955, 40.850016)
needs_demo = pytest.mark.skipif(not DEMO_CITY.is_file(), reason="no demo data")


def run(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def demo_world() -> World:
    return World.from_files(DEMO_CITY, DEMO_DEM)


def test_one_default_method_and_sensor() -> None:
    assert PlanConfig().method == "global"
    assert DEFAULT_SENSOR == Sensor(max_range_m=400.0) == PlanConfig().sensor
    assert SeenOptions().sensor == DEFAULT_SENSOR
    assert random_scenario(0, 0).config.sensor == Sensor()  # the paper's Monte-Carlo
    for command in ("plan", "simulate", "demo", "visibility"):
        text = " ".join(run(command, "--help").output.split())
        assert "Sensor range (m): a longer line of sight is not seen. [default: " in text
        assert "400 m]" in text and "NO RANGE LIMIT" not in text, command
    assert "[default: global]" in " ".join(run("plan", "--help").output.split())
    assert "NO RANGE LIMIT" in " ".join(run("montecarlo", "--help").output.split())


def test_the_radii_searched_respect_the_turn_radius() -> None:
    with pytest.raises(InputError, match=r"r_min \(80 m\) is below the UAVs' turn radius"):
        PlanConfig(radius_range_m=(80.0, 200.0))
    assert PlanConfig(radius_range_m=(80.0, 200.0), turn_radius_m=80.0).radius_range_m


@needs_demo
def test_the_clearance_note_states_its_margin(demo_world: World) -> None:
    cfg = PlanConfig()
    target = np.array(demo_world.to_local(*CENTRE), dtype=float)
    altitude = altitude_amsl(demo_world, target, cfg.altitude_m, cfg.altitude_ref)
    prob = OrbitProblem(demo_world, cfg, target, altitude, 0)
    (reason,) = infeasibility_reasons(prob, target, cfg.radius_m)
    m = re.fullmatch(
        r"passes ([0-9.]+) m from an obstacle \(clearance ([0-9.]+) m plus a ([0-9.]+) m "
        r"margin: its check points are ([0-9.]+) m apart\)",
        reason,
    )
    assert m is not None, reason
    passes, clearance, margin, apart = (float(v) for v in m.groups())
    # the check a user can make: under the clearance plus the margin, not under the clearance
    assert clearance <= passes < clearance + margin and apart == pytest.approx(2 * margin)
    points = ring_points(cfg.radius_m, CIRCLE_SPACING_M)
    assert margin == pytest.approx(math.pi * cfg.radius_m / points, abs=0.05)
    # the distance itself, on a circle sampled 100 times more finely
    th = np.linspace(0.0, 2.0 * np.pi, 100 * points, endpoint=False)
    ring = np.column_stack(
        [target[0] + cfg.radius_m * np.cos(th), target[1] + cfg.radius_m * np.sin(th)]
    )
    fine = demo_world.clearance(np.column_stack([ring, np.full(len(th), altitude)]))
    assert passes == pytest.approx(fine.min(), abs=0.06)


@needs_demo
def test_a_far_worse_feasible_optimum_is_said_with_the_altitude_that_clears(
    demo_world: World,
) -> None:
    target = demo_world.to_local(*CENTRE)
    cfg = PlanConfig(method="paper", n_ground=300, n_theta=36)
    p = plan(demo_world, target, cfg)
    assert not p.extra["initial_feasible"]
    assert p.visibility_initial - p.visibility_optimised >= 0.10
    (note,) = [n for n in p.notes if n.startswith("the optimised orbit sees far less")]
    assert f"({p.visibility_optimised:.1%} < {p.visibility_initial:.1%})" in note
    assert "the paper's line search (eq. 20) looks for a feasible centre along one line" in note
    need = float(re.search(r"the centred orbit clears from ([0-9.]+) m AMSL", note).group(1))
    assert need > p.initial_altitude_m
    # planned there, the centred orbit is feasible, and clears by 30 m along its length
    higher = plan(demo_world, target, cfg.replace(altitude_m=need + 0.05, altitude_ref="amsl"))
    assert higher.extra["initial_feasible"]
    ring = higher.initial_orbit.waypoints(2000)[:, 0, :]
    assert demo_world.clearance(ring).min() >= cfg.clearance_m
    # the default method sees more than the centred orbit here: no such note
    g = plan(demo_world, target, cfg.replace(method="global"))
    assert g.visibility_optimised > p.visibility_optimised
    assert not any("far less" in n for n in g.notes)


@needs_demo
def test_the_demo_headline_is_saved_and_in_json(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    args = ["demo", "--out", out, "--loop", "5", "--loop-runs", "2", "--n-ground", "100"]
    result = run(*args, "--n-theta", "24", "--json")
    assert result.exit_code == 0, result.output
    printed = json.loads(result.stdout)
    saved = json.loads((out / "demo.json").read_text())
    assert printed["demo"] == saved and printed["method"] == "global"  # plan.json + the demo
    head = saved["headline"]
    assert head["sensor"] == {"max_range_m": 400.0, "min_elevation_deg": 0.0,
                              "max_elevation_deg": 90.0}  # fmt: skip
    assert head["circling_seen"] == printed["visibility"]["initial"]
    assert head["plan_seen"] == printed["visibility"]["optimised"]
    t, m = head["tracking"], saved["tracking"]["strategies"]
    assert t["n_runs"] == 2 and t["duration_s"] == 5.0
    assert t["tracker_seen"] == m["horizon"]["fraction_seen"]["mean"]
    assert t["circling_seen"] == m["centred"]["fraction_seen"]["mean"]
    assert t["ci_low"] <= t["difference"] <= t["ci_high"]
    assert saved["story"][-1].endswith("; sensor range 400 m, elevation 0-90°")


def test_the_simulate_table_names_its_sensor() -> None:
    metrics = {"strategies": {}, "sensor": {"max_range_m": 250.0}}
    assert simulation_summary_lines(metrics)[-1].startswith("sensor   range 250 m, elevation 0-90°")


def _run(name: str, clearance: list[float], below: list[float]) -> StrategyRun:
    z = np.zeros(0)
    return StrategyRun(
        name, z, z, z, z, z, z, z, z, np.zeros(len(clearance)), np.asarray(clearance),
        np.asarray(below),
    )  # fmt: skip


def test_flying_closer_than_the_clearance_is_a_warning() -> None:
    runs = {
        "centred": _run("centred", [31.0, 28.96], [0.0, 2.5]),
        "horizon": _run("horizon", [30.0, 40.0], [0.0, 0.0]),
    }
    (line,) = clearance_warnings(runs, 30.0)
    assert line.startswith(
        "closed loop: strategy centred: UAV 1 came 28.96 m from an obstacle, under the planned "
        "clearance of 30 m for 2.5 s ("
    )
    # a mission: a 60 m tower whose wall stands 12 m outside the centred orbit's circle
    # (radius 120 m, 40 m above the ground): the centred UAV passes 12 m from it (the fleet
    # starts turned away from it, so 40 s: one lap of 30 s and more)
    world = box_world([(132.0, -5.0, 142.0, 5.0, 60.0), (-400, -400, -399, -399, 1.0)])
    cfg = PlanConfig(radius_m=120.0, altitude_m=40.0, n_ground=50, n_theta=12, clearance_m=30.0)
    start = np.array(DEFAULT_ORIGIN, dtype=float)
    track = free_walk(world, start, 40.0, 0.01, np.random.default_rng(0), margin_m=0.0)
    sim = simulate(world, track, cfg, SimConfig(duration_s=40.0), ("centred",))
    (said,) = sim.metrics()["warnings"]
    came = float(re.search(r"came ([0-9.]+) m", said).group(1))
    assert 11.0 <= came <= 12.0 + 0.1  # the wall, 12 m out; the target's drift moves the orbit
    # the time below the clearance, counted again from the logged track by hand: the
    # distance to the tower (x 132..142, y -5..5, 60 m tall) or to the flat ground
    run = sim.runs["centred"]
    rel = run.uav_xyz[:, 0] - [*DEFAULT_ORIGIN, 0.0]
    flat = np.linalg.norm(rel[:, :2] - np.clip(rel[:, :2], [132.0, -5.0], [142.0, 5.0]), axis=1)
    near = np.minimum(np.hypot(flat, np.maximum(rel[:, 2] - 60.0, 0.0)), rel[:, 2])
    want = sim.sim_config.dt_s * int((near < 30.0).sum())
    got = sim.metrics()["strategies"]["centred"]["time_below_clearance_s"][0]
    assert got == pytest.approx(want)
    assert 0 < want < 40.0


def test_the_visibility_nodata_wording() -> None:
    summary = {"shape": [2, 3], "resolution_m": 5.0, "crs": "EPSG:32611", "mode": "fraction",
               "mean": 0.5, "nodata_fraction": 0.25}  # fmt: skip
    (line, _) = map_summary_lines(summary, {})
    assert line.endswith("25.0% nodata (inside buildings or outside the DEM)")
    # the sensor, from the GeoTIFF's tags (text), or from the steps' own
    tags = {"min_elevation_deg": "5.0", "max_elevation_deg": "90.0"}
    assert map_summary_lines(summary, tags)[-1] == "sensor   unlimited range, elevation 5-90°"
    tags = {"max_range_m": 400.0, "min_elevation_deg": 0.0, "max_elevation_deg": 90.0}
    assert map_summary_lines(summary, tags)[-1] == "sensor   range 400 m, elevation 0-90°"


@needs_demo
def test_info_says_the_files_crs_and_crops_only_when_it_crops(tmp_path: Path) -> None:
    result = run("info", "--buildings", DEMO_CITY, "--dem", DEMO_DEM)
    assert result.exit_code == 0, result.output
    notes = [ln for ln in result.stdout.splitlines() if ln.startswith("note: ")]
    assert "note: demo_city.geojson: CRS EPSG:4326, reprojected to the World CRS EPSG:32611" in (
        notes
    )
    # the buildings' extent + 1000 m covers the whole DEM: nothing is cropped, nothing said
    with rasterio.open(DEMO_DEM) as src:
        shape = (src.width, src.height)
    assert f"{shape[0]} x {shape[1]} nodes at" in result.stdout
    assert not any("cropped" in n for n in notes)
    box = run("info", "--buildings", DEMO_CITY, "--dem", DEMO_DEM,
              "--bbox", "-119.052,40.849,-119.048,40.851")  # fmt: skip
    (cropped,) = [ln for ln in box.stdout.splitlines() if "cropped to the bbox" in ln]
    m = re.search(r"(\d+) x (\d+) of its (\d+) x (\d+) nodes", cropped)
    assert m is not None and int(m.group(1)) < int(m.group(3)), cropped


def test_a_mesh_read_back_keeps_the_coverage_and_says_what_it_read(tmp_path: Path) -> None:
    city = write_box_city(tmp_path, [[0, 0, 20, 20, 30.0], [40, 0, 60, 10, 12.0]])
    dem = write_dem(tmp_path, lambda x, y: 0.1 * x, (-300, -300, 300, 300))
    world = World.from_files(city, dem)
    path = write_world_mesh(world, tmp_path / "city.glb")
    back = World.from_files(meshes=[path])
    # the buildings' hull (60 m x 20 m less the 40 m x 10 m triangle over the low block),
    # not the mesh's terrain (600 m x 600 m)
    assert world.coverage_area_m2 == pytest.approx(60.0 * 20.0 - 200.0, rel=1e-6)
    assert back.coverage_area_m2 == pytest.approx(world.coverage_area_m2, rel=1e-6)
    said = [n for n in back.report.notes if "city.glb" in n and "triangles" in n]
    assert len(said) == 1, back.report.notes
    first = str(back.report).splitlines()[0]
    assert first.startswith("no vector features read; ") and "footprints from the 3-D" in first


def test_the_evaluation_sums_up_its_clearance_warnings() -> None:
    rows = pd.DataFrame(
        {
            "run": [0, 0, 1, 1, 2, 2],
            "strategy": ["centred", "horizon"] * 3,
            "min_clearance_m": [31.0, 30.0, 28.34, 29.5, 29.9, 40.0],
        }
    )
    (line,) = clearance_summary(rows, 30.0)
    assert line.startswith(
        "closed loop: in 2 of 3 runs a UAV came closer to an obstacle than the planned "
        "clearance of 30 m (closest 28.34 m, strategy centred, run 1)"
    )
    assert line.endswith("(orbits are checked when planned, the centred one is not, and the "
                         "flight onto and between them is not)")  # fmt: skip
    # the reason is the closest strategy's: horizon checks the flight it plans
    (line,) = clearance_summary(rows.assign(min_clearance_m=[31, 31, 31, 20.0, 31, 31]), 30.0)
    assert "strategy horizon, run 1) (its planned flight is checked at its samples" in line
    assert clearance_summary(rows, 28.0) == []
