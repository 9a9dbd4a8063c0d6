"""``geotrack plan``'s mission options end to end: --firmware, --home, --altitude-step, --airspeed.

Also the refusal of a repeated ``--target`` by ``simulate`` (one target per run for now).
The fixture city and helpers are those of ``test_cli_plan.py`` (a street
canyon in New York's UTM zone on a planar DEM).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import shared_file
from pymavlink import mavwp
from test_cli_plan import GROUND, TO_LONLAT, _one_line_error, city, lonlat, plan_args, run

from geotrack.export import missions as autopilot
from geotrack.world import World

__all__ = ["city"]  # the fixture, imported for these tests


def test_firmware_home_step_and_airspeed_reach_every_mission_file(
    city: dict[str, Path],
) -> None:
    out = city["dir"] / "out"
    args = ["--firmware", "ardupilot", "--altitude-step", "20", "--airspeed", "22"]
    result = run(*plan_args(city, out, *args, "--home", lonlat(150.0, -150.0)))
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "plan.json").read_text())
    assert doc["mission"]["home"]["x"] == pytest.approx(583_150.0, abs=1e-6)
    assert doc["mission"]["airspeed_mps"] == 22.0 == doc["config"]["airspeed_mps"]
    for k, name in enumerate(("mission.plan", "mission-uav1.plan")):
        plan = json.loads((out / name).read_text())["mission"]
        assert plan["firmwareType"] == 3 and plan["cruiseSpeed"] == 22.0
        loiter = plan["items"][-1]
        assert loiter["params"][6] == pytest.approx(doc["altitude_m"] + 20.0 * k)
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(out / f"mission-uav{k}.waypoints")) == 5
        home = loader.wp(0)
        assert home.z == pytest.approx(GROUND(150.0, -150.0), abs=1e-3)  # ground AMSL at home
        assert (home.y, home.x) == pytest.approx(TO_LONLAT.transform(583_150.0, 4_506_850.0))
        assert loader.wp(2).param2 == 22.0  # DO_CHANGE_SPEED to the plan's airspeed


def test_a_home_inside_a_building_is_exit_2(city: dict[str, Path]) -> None:
    line = _one_line_error(run(*plan_args(city, city["dir"] / "o", "--home", lonlat(-40, 0))))
    assert "home" in line and "is inside a building" in line
    assert not (city["dir"] / "o").exists()


def test_shared_altitude_warning_on_stderr(
    city: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(autopilot, "MIN_SEPARATION_M", 1e6)  # any two UAVs are "close"
    out = city["dir"] / "o"
    result = run(*plan_args(city, out))
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "plan.json").read_text())
    warned = [line for line in result.stderr.splitlines() if line.startswith("geotrack: warning:")]
    # the street canyon's orbit also leaves the buildings' hull (the coverage): its own warning
    shared = [w for w in warned if "UAVs 0 and 1 share one altitude" in w]
    assert len(shared) == 1 and len(warned) == len(result.stderr.splitlines())
    assert [w.removeprefix("geotrack: warning: ") for w in warned] == doc["warnings"]
    result = run(*plan_args(city, out, "--altitude-step", "10"))
    assert result.exit_code == 0 and "share one altitude" not in result.stderr


def test_a_repeated_target_of_simulate_is_a_usage_error(city: dict[str, Path]) -> None:
    # plan takes several targets (test_cli_targets.py); the closed loop one, for now
    args = ["simulate", "--buildings", city["buildings"], "--dem", city["dem"]]
    line = _one_line_error(run(*args, "--target", lonlat(0.0, 0.0), "--target", lonlat(10.0, 0.0)))
    assert "--target" in line and "given 2 times" in line and "several targets" in line


@pytest.mark.shared_data
def test_berlin_home_is_not_inside_a_building(tmp_path: Path) -> None:
    # the example: the orbit centre there falls inside a building
    berlin = shared_file("berlin_prenzlauer_berg.geojson")
    out = tmp_path / "berlin"
    result = run(
        "plan", "--buildings", berlin, "--target", "13.41993,52.53969", "--uavs", "2",
        "--n-ground", "300", "--out", out,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "plan.json").read_text())
    world = World.from_files(berlin)
    home = doc["mission"]["home"]
    assert not world.inside_building([home["x"]], [home["y"]]).any()
    entries = [(v["entry"]["x"], v["entry"]["y"]) for v in doc["vehicles"]]
    assert entries[0] != entries[1]  # each UAV enters at its own phase
