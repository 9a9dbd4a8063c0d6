"""Missions of a plan (geotrack.export.missions): home, entry points, QGC .plan and .waypoints.

The plans are built by hand (:func:`test_export.hand_plan`: known centre,
radius, phases) on box cities in UTM 33N, so every expected coordinate is
computed here independently with pyproj. The ``.waypoints`` files are read
back by pymavlink's own mission loader (``MAVWPLoader``), the client
MAVProxy uses; the ``.plan`` files are validated against a JSON schema
written from QGroundControl's documented plan format
(``tests/data/qgc_plan.schema.json``), plus the rules the schema cannot say
(AltitudeMode agrees with the frame, clockwise fences).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import shapely
from conftest import DEFAULT_ORIGIN, DEMO_CITY, write_box_city, write_dem
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavwp
from pyproj import Transformer
from test_export import ALTITUDE, CENTRE_OFFSET, RADIUS, hand_plan

from geotrack.errors import InputError
from geotrack.export import missions as autopilot
from geotrack.export import plan_outputs as export
from geotrack.export.mission_files import qgc_plan, waypoints_text
from geotrack.export.missions import MissionConfig, plan_missions
from geotrack.world import World
from geotrack.world.open_ground import SEARCH_BANDS_M, open_ground, open_ground_near

E0, N0 = DEFAULT_ORIGIN
TO_LONLAT = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True)
SCHEMA = json.loads((Path(__file__).parent / "data" / "qgc_plan.schema.json").read_text())
# A 20 m x 10 m building near the target, one far away, and one over the orbit centre.
BOXES = np.array([[40, -5, 60, 5, 20.0], [-300, -300, -280, -280, 10.0], [10, -40, 50, 0, 15.0]])
CENTRE = (E0 + CENTRE_OFFSET[0], N0 + CENTRE_OFFSET[1])  # inside the third building
TAKEOFF, SPEED, WAYPOINT, LOITER = 22, 178, 16, 17


@pytest.fixture(scope="module")
def flat(tmp_path_factory: pytest.TempPathFactory) -> World:
    return World.from_files(write_box_city(tmp_path_factory.mktemp("city"), BOXES))


@pytest.fixture(scope="module")
def hilly(tmp_path_factory: pytest.TempPathFactory) -> World:
    d = tmp_path_factory.mktemp("hilly")
    dem = write_dem(d, lambda x, y: 300.0 + 0.1 * x + 0.05 * y, (-600, -600, 600, 600))
    return World.from_files(write_box_city(d, BOXES), dem)


def entry_lonlat(phase_deg: float) -> tuple[float, float]:
    """UAV entry point at ``phase_deg`` on the hand plan's orbit, by hand (degrees)."""
    a = math.radians(phase_deg)
    return TO_LONLAT.transform(CENTRE[0] + RADIUS * math.cos(a), CENTRE[1] + RADIUS * math.sin(a))


def check_qgc_plan(doc: dict, firmware: str) -> None:
    """``doc`` is a plan file of the documented format for ``firmware``."""
    jsonschema.validate(doc, SCHEMA)
    mission = doc["mission"]
    assert mission["firmwareType"] == {"px4": 12, "ardupilot": 3}[firmware]
    assert mission["vehicleType"] == 1  # MAV_TYPE_FIXED_WING
    for n, item in enumerate(mission["items"], start=1):
        assert item["doJumpId"] == n
        if item["frame"] in (0, 3):  # a position: QGC's AltitudeMode must say the same frame
            assert item["AltitudeMode"] == {0: 2, 3: 1}[item["frame"]]
            assert item["Altitude"] == item["params"][6]
        else:
            assert item["frame"] == 2 and "AltitudeMode" not in item
    frames = {i["frame"] for i in mission["items"]} - {2}
    assert mission["globalPlanAltitudeMode"] == {0: 2, 3: 1}[frames.pop()]
    assert not frames  # one altitude frame for the whole mission
    for fence in doc["geoFence"]["polygons"]:  # the format asks for clockwise vertices
        lat, lon = np.asarray(fence["polygon"]).T
        assert shapely.Polygon(np.column_stack([lon, lat])).exterior.is_ccw is False


def read_waypoints(path: Path) -> list:
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(path))
    return [loader.wp(i) for i in range(n)]


@pytest.mark.parametrize("firmware", ["px4", "ardupilot"])
@pytest.mark.parametrize("terrain", ["flat", "hilly"])
def test_waypoints_read_back_by_pymavlink_item_by_item(
    tmp_path: Path, request: pytest.FixtureRequest, firmware: str, terrain: str
) -> None:
    world = request.getfixturevalue(terrain)
    plan = hand_plan(phases_deg=(0.0, 100.0), radius_range_m=None)
    missions = plan_missions(plan, world, MissionConfig(firmware=firmware, altitude_step_m=20.0))
    paths = export.write_outputs(plan, world, tmp_path / "out", missions=missions)
    hx, hy = missions.home_xy
    home_lon, home_lat = TO_LONLAT.transform(hx, hy)
    home_ground = 300.0 + 0.1 * (hx - E0) + 0.05 * (hy - N0) if terrain == "hilly" else 0.0
    frame = 0 if terrain == "hilly" else 3  # AMSL with a DEM, above home without
    clon, clat = TO_LONLAT.transform(*CENTRE)
    for k, phase in enumerate((0.0, 100.0)):
        path = paths[f"waypoints-uav{k}"]
        assert path.name == f"mission-uav{k}.waypoints"
        assert path.read_text().splitlines()[0] == "QGC WPL 110"
        home, takeoff, speed, entry, loiter = read_waypoints(path)
        assert [w.seq for w in (home, takeoff, speed, entry, loiter)] == [0, 1, 2, 3, 4]
        assert [w.current for w in (home, takeoff)] == [1, 0]
        assert (home.command, home.frame) == (WAYPOINT, 0)  # home: ground height AMSL
        assert (home.x, home.y) == pytest.approx((home_lat, home_lon), abs=1e-9)
        assert home.z == pytest.approx(home_ground, abs=0.05)  # bilinear DEM on 1 m cells
        altitude = ALTITUDE + 20.0 * k  # UAV k flies k x 20 m higher
        lon, lat = entry_lonlat(phase)
        assert (takeoff.command, takeoff.frame, takeoff.param1) == (TAKEOFF, frame, 15.0)
        assert takeoff.z == altitude
        if firmware == "px4":  # PX4 climbs out towards the takeoff position: the entry
            assert (takeoff.x, takeoff.y) == pytest.approx((lat, lon), abs=1e-9)
        else:  # ArduPlane ignores it
            assert (takeoff.x, takeoff.y) == (0.0, 0.0)
        assert (speed.command, speed.frame) == (SPEED, 2)
        assert (speed.param1, speed.param2, speed.param3) == (0.0, 25.0, -1.0)  # airspeed m/s
        assert (entry.command, entry.frame, entry.z) == (WAYPOINT, frame, altitude)
        assert (entry.x, entry.y) == pytest.approx((lat, lon), abs=1e-9)
        assert (loiter.command, loiter.frame, loiter.z) == (LOITER, frame, altitude)
        assert (loiter.x, loiter.y) == pytest.approx((clat, clon), abs=1e-9)
        assert loiter.param3 == -RADIUS  # negative: counter-clockwise, for both families
        assert all(w.autocontinue == 1 for w in (home, takeoff, speed, entry, loiter))
        if firmware == "px4":  # yaw left to the autopilot
            assert math.isnan(loiter.param4) and math.isnan(entry.param4)
        else:
            assert loiter.param4 == 0.0
        check_qgc_plan(json.loads(paths[f"mission-uav{k}"].read_text()), firmware)


def test_qgc_plans_validate_for_both_firmwares_with_a_fence(hilly: World) -> None:
    zone = shapely.box(E0 - 400, N0 + 200, E0 - 300, N0 + 260)  # counter-clockwise as given
    plan = hand_plan(no_fly=(zone,))
    for firmware in autopilot.FIRMWARES:
        missions = plan_missions(plan, hilly, MissionConfig(firmware=firmware))
        for k in range(plan.n_uavs):
            doc = qgc_plan(missions, k)
            check_qgc_plan(doc, firmware)
            (fence,) = doc["geoFence"]["polygons"]
            assert fence["inclusion"] is False
            corners = shapely.get_coordinates(shapely.box(*zone.bounds, ccw=False))[:-1]
            lon, lat = TO_LONLAT.transform(corners[:, 0], corners[:, 1])
            ring = np.asarray(fence["polygon"])
            start = int(np.argmin(np.hypot(ring[:, 0] - lat[0], ring[:, 1] - lon[0])))
            np.testing.assert_allclose(np.roll(ring, -start, axis=0), np.column_stack([lat, lon]))
            items = doc["mission"]["items"]
            assert [i["command"] for i in items] == [TAKEOFF, SPEED, WAYPOINT, LOITER]
            home = doc["mission"]["plannedHomePosition"]
            assert home[:2] == pytest.approx(missions.home_lonlat[::-1].tolist(), abs=1e-12)
            assert doc["mission"]["cruiseSpeed"] == 25.0


def test_ardupilot_keeps_the_radius_in_whole_metres_rounded_up(flat: World) -> None:
    plan = hand_plan()
    plan.radius_m = 150.4
    px4 = plan_missions(plan, flat, MissionConfig(firmware="px4")).items(0)[-1]
    apm = plan_missions(plan, flat, MissionConfig(firmware="ardupilot")).items(0)[-1]
    assert px4.params[2] == -150.4
    assert apm.params[2] == -151.0  # AP_Mission stores |param3| as an integer


def test_default_home_is_open_ground_nearest_the_centre(flat: World) -> None:
    # the orbit centre lies inside the third building (x 10..50, y -40..0 from the target):
    # the nearest point 5 m from it is 5 m beyond its nearest side (centre at x 30, y -20)
    missions = plan_missions(hand_plan(), flat)
    hx, hy = missions.home_xy - np.array([E0, N0])
    footprint = shapely.box(10, -40, 50, 0)
    assert footprint.distance(shapely.Point(hx, hy)) >= autopilot.HOME_STANDOFF_M - 1e-6
    assert np.hypot(hx - 30, hy + 20) == pytest.approx(25.0, abs=1.0)  # 20 m to a side + 5 m
    assert not flat.inside_building([missions.home_xy[0]], [missions.home_xy[1]]).any()


def test_home_avoids_a_no_fly_zone_and_a_given_home_is_checked(flat: World) -> None:
    zone = shapely.Point(*CENTRE).buffer(60.0)
    missions = plan_missions(hand_plan(no_fly=(zone,)), flat)
    assert zone.distance(shapely.Point(*missions.home_xy)) >= autopilot.HOME_STANDOFF_M - 0.1
    inside = TO_LONLAT.transform(E0 + 50, N0)  # in the first building
    with pytest.raises(InputError, match="inside a building") as err:
        plan_missions(hand_plan(), flat, MissionConfig(home_lonlat=inside))
    assert err.value.params == ("home_lonlat",)
    with pytest.raises(InputError, match="inside a no-fly zone"):
        plan_missions(
            hand_plan(no_fly=(zone,)),
            flat,
            MissionConfig(home_lonlat=TO_LONLAT.transform(CENTRE[0], CENTRE[1] - 30)),
        )
    with pytest.raises(InputError, match="outside the map"):
        plan_missions(hand_plan(), flat, MissionConfig(home_lonlat=(15.5, 40.0)))
    given = TO_LONLAT.transform(E0 - 100, N0 - 100)
    missions = plan_missions(hand_plan(), flat, MissionConfig(home_lonlat=given))
    np.testing.assert_allclose(missions.home_xy, [E0 - 100, N0 - 100], atol=1e-6)


def test_shared_altitude_and_entry_point_is_warned_and_a_step_separates(flat: World) -> None:
    close = hand_plan(phases_deg=(0.0, 10.0, 180.0))  # 0 and 10 deg: 26 m apart on r = 150 m
    warnings = plan_missions(close, flat).warnings
    assert len(warnings) == 1 and warnings[0].startswith("UAVs 0 and 1 share one altitude")
    assert "26 m apart" in warnings[0]
    stepped = plan_missions(close, flat, MissionConfig(altitude_step_m=15.0))
    assert stepped.warnings == ()
    assert [u.altitude_m for u in stepped.uavs] == [ALTITUDE, ALTITUDE + 15.0, ALTITUDE + 30.0]
    assert plan_missions(hand_plan(phases_deg=(0.0, 100.0)), flat).warnings == ()


def test_a_transit_below_the_clearance_is_warned(tmp_path: Path) -> None:
    # a 130 m tower between the centre and UAV 0's entry point (east), orbit at 120 m
    boxes = [[80, -30, 110, -10, 130.0], [-300, -300, -290, -290, 5.0], [300, 300, 310, 310, 5.0]]
    world = World.from_files(write_box_city(tmp_path, np.array(boxes)))
    warnings = plan_missions(hand_plan(phases_deg=(0.0,)), world).warnings
    assert len(warnings) == 1 and warnings[0].startswith("UAV 0: the straight transit")


def test_missions_in_plan_json(tmp_path: Path, flat: World) -> None:
    plan = hand_plan(phases_deg=(0.0, 100.0))
    missions = plan_missions(plan, flat, MissionConfig(firmware="ardupilot", altitude_step_m=10))
    doc = json.loads(
        export.write_outputs(plan, flat, tmp_path / "o", missions=missions)["plan_json"].read_text()
    )
    assert doc["mission"]["firmware"] == "ardupilot"
    assert doc["mission"]["home"]["x"] == missions.home_xy[0]
    assert doc["mission"]["altitude_frame"] == "above_home"
    for k, phase in enumerate((0.0, 100.0)):
        vehicle = doc["vehicles"][k]
        assert vehicle["waypoints"] == f"mission-uav{k}.waypoints"
        assert vehicle["altitude_m"] == ALTITUDE + 10.0 * k
        assert (vehicle["entry"]["lon"], vehicle["entry"]["lat"]) == pytest.approx(
            entry_lonlat(phase), abs=1e-9
        )
    assert doc["files"]["waypoints"] == ["mission-uav0.waypoints", "mission-uav1.waypoints"]
    assert doc["warnings"] == []


def test_waypoints_text_is_tab_separated_with_twelve_fields(flat: World) -> None:
    text = waypoints_text(plan_missions(hand_plan(), flat), 1)
    header, *rows = text.splitlines()
    assert header == "QGC WPL 110" and text.endswith("\n")
    assert all(len(row.split("\t")) == 12 for row in rows)
    with pytest.raises(ValueError, match="vehicle 2"):
        waypoints_text(plan_missions(hand_plan(), flat), 2)


@pytest.fixture(scope="module")
def dense(tmp_path_factory: pytest.TempPathFactory) -> World:
    """A dense random box city (blocks 12-40 m, streets 4-10 m) of 600 m x 600 m."""
    rng = np.random.default_rng(7)
    boxes = []
    for x in np.arange(-300, 300, 45.0):
        for y in np.arange(-300, 300, 45.0):
            w, h = rng.uniform(12, 40, 2)
            boxes.append([x, y, x + w, y + h, rng.uniform(5, 60)])
    return World.from_files(write_box_city(tmp_path_factory.mktemp("dense"), np.array(boxes)))


@pytest.fixture(scope="module")
def demo_city() -> World:
    return World.from_files(DEMO_CITY)


@pytest.mark.parametrize("zone_m", [0.0, 30.0, 120.0, 350.0])
def test_open_ground_near_is_the_nearest_open_point_of_the_whole_grid(
    dense: World, zone_m: float
) -> None:
    # brute force: every candidate of the polar grid tested at once, the nearest open one
    # taken (ties: the first in angle order); zones push the answer into the later bands
    for xy in [(5.0, 5.0), (-150.0, 130.0), (100.0, -220.0)]:
        centre = np.array([E0, N0]) + xy
        avoid = shapely.Point(*centre).buffer(zone_m) if zone_m else None
        r, a = np.meshgrid(np.arange(0.0, 400.0, 1.0), np.radians(np.arange(0, 360, 5)))
        cand = centre + np.column_stack([(r * np.cos(a)).ravel(), (r * np.sin(a)).ravel()])
        ok = open_ground(dense, cand)
        if avoid is not None:
            ok &= ~shapely.intersects_xy(avoid, cand[:, 0], cand[:, 1])
        want = cand[np.flatnonzero(ok)[np.argmin(r.ravel()[ok])]]
        got = open_ground_near(dense, centre, 400.0, avoid=avoid)
        np.testing.assert_array_equal(got, want)
        if zone_m > SEARCH_BANDS_M[-1]:
            assert np.hypot(*(got - centre)) > SEARCH_BANDS_M[-1]  # the last band was reached


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(u=st.floats(0.1, 0.9), v=st.floats(0.1, 0.9), zone=st.booleans())
def test_home_is_never_inside_a_building_property(
    dense: World, demo_city: World, u: float, v: float, zone: bool
) -> None:
    for world in (dense, demo_city):
        b = world.bounds
        centre = (b[0] + u * (b[2] - b[0]), b[1] + v * (b[3] - b[1]))
        no_fly = (shapely.Point(*centre).buffer(30.0),) if zone else None
        plan = hand_plan(target_xy=centre, centre_xy=centre, no_fly=no_fly)
        home = plan_missions(plan, world).home_xy
        assert not world.inside_building([home[0]], [home[1]]).any()
        point = shapely.Point(*home)
        hits = world.buildings.sindex.query(
            point.buffer(autopilot.HOME_STANDOFF_M - 1e-6), predicate="intersects"
        )
        assert len(hits) == 0  # at least the standoff from every footprint
        if no_fly:
            assert no_fly[0].distance(point) >= autopilot.HOME_STANDOFF_M - 1e-6
        assert b[0] <= home[0] <= b[2] and b[1] <= home[1] <= b[3]
