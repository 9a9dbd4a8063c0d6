"""Plans as KML: the document parses, the orbit sits at the plan's altitude and radius.

A hand-made plan in UTM 33N (EPSG:32633); every KML coordinate is mapped back
to the CRS with pyproj and compared with the circle the plan describes.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import shapely
from conftest import DEFAULT_ORIGIN, write_box_city
from pyproj import Transformer

from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.export import plan_json as planfile
from geotrack.export import plan_outputs as export
from geotrack.export.kml import plan_kml, write_plan_kml
from geotrack.export.plan_json import read_plan_json
from geotrack.planner.result import Plan
from geotrack.world import World

NS = {"k": "http://www.opengis.net/kml/2.2"}
E0, N0 = DEFAULT_ORIGIN
CENTRE = np.array([E0 + 30.0, N0 - 20.0])
RADIUS, ALTITUDE = 150.0, 135.5
PHASES_DEG = (0.0, 100.0, 230.0)
TO_XY = Transformer.from_crs("EPSG:4326", "EPSG:32633", always_xy=True)
TO_LONLAT = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True)
CM = 0.02  # 7 decimals of a degree are about 1 cm


@pytest.fixture(scope="module")
def a_plan() -> Plan:
    config = PlanConfig(n_uavs=3, radius_m=RADIUS, n_theta=36, t_opt_s=5.0, target_speed_mps=20.0)
    target = np.array([E0, N0])
    return Plan(
        config=config,
        crs="EPSG:32633",
        target_xy=target,
        target_lonlat=np.array(TO_LONLAT.transform(*target)),
        centre_xy=CENTRE,
        centre_lonlat=np.array(TO_LONLAT.transform(*CENTRE)),
        radius_m=RADIUS,
        altitude_m=ALTITUDE,
        phases_rad=np.radians(PHASES_DEG),
        theta=2 * np.pi * np.arange(36) / 36,
        samples_xyz=np.zeros((1, 3)),
        sample_weights=np.ones(1),
        profile_initial=np.zeros(36),
        profile_optimised=np.zeros(36),
        cost_eq11_initial=100.0,
        cost_eq11_optimised=90.0,
        cost_eq23_initial=100.0,
        cost_eq23_optimised=90.0,
        visibility_initial=0.8,
        visibility_optimised=0.9,
        clearance_m=40.0,
    )


def placemarks(text: str) -> dict[str, ET.Element]:
    root = ET.fromstring(text.encode())
    return {pm.findtext("k:name", namespaces=NS): pm for pm in root.iterfind(".//k:Placemark", NS)}


def coords(el: ET.Element, path: str) -> np.ndarray:
    text = el.find(path, NS).findtext("k:coordinates", namespaces=NS)
    return np.array([c.split(",") for c in text.split()], float)


def test_orbit_is_a_closed_circle_at_altitude(a_plan: Plan) -> None:
    marks = placemarks(plan_kml(a_plan))
    line = marks["orbit"].find("k:LineString", NS)
    assert line.findtext("k:altitudeMode", namespaces=NS) == "absolute"
    assert line.findtext("k:extrude", namespaces=NS) == "1"
    c = coords(marks["orbit"], "k:LineString")
    assert len(c) == 181
    np.testing.assert_array_equal(c[0], c[-1])
    np.testing.assert_array_equal(c[:, 2], ALTITUDE)
    x, y = TO_XY.transform(c[:, 0], c[:, 1])
    np.testing.assert_allclose(np.hypot(x - CENTRE[0], y - CENTRE[1]), RADIUS, atol=CM)
    # Counter-clockwise from east: the second vertex is 2 degrees north of east.
    second = np.degrees(np.arctan2(y[1] - CENTRE[1], x[1] - CENTRE[0]))
    assert second == pytest.approx(2.0, abs=np.degrees(CM / RADIUS))


def test_uavs_at_their_phases_and_ground_points(a_plan: Plan) -> None:
    marks = placemarks(plan_kml(a_plan))
    for k, phase in enumerate(PHASES_DEG):
        lon, lat, alt = coords(marks[f"UAV {k}"], "k:Point")[0]
        x, y = TO_XY.transform(lon, lat)
        phi = np.radians(phase)
        expected = CENTRE + RADIUS * np.array([np.cos(phi), np.sin(phi)])
        np.testing.assert_allclose([x, y], expected, atol=CM)
        assert alt == ALTITUDE
    for name, xy in (("orbit centre", CENTRE), ("target", (E0, N0))):
        point = marks[name].find("k:Point", NS)
        assert point.findtext("k:altitudeMode", namespaces=NS) == "clampToGround"
        lon, lat = coords(marks[name], "k:Point")[0, :2]
        np.testing.assert_allclose(TO_XY.transform(lon, lat), xy, atol=CM)
    ring = coords(marks["target region"], "k:Polygon/k:outerBoundaryIs/k:LinearRing")
    x, y = TO_XY.transform(ring[:, 0], ring[:, 1])
    np.testing.assert_allclose(np.hypot(x - E0, y - N0), 100.0, atol=CM)  # r_tgt = 5 s * 20 m/s


def test_plan_object_dict_and_file_give_the_same_kml(tmp_path: Path, a_plan: Plan) -> None:
    path = planfile.write_plan_json(a_plan, tmp_path / "plan.json")
    from_file = plan_kml(path)
    assert from_file == plan_kml(a_plan) == plan_kml(json.loads(path.read_text()))
    out = write_plan_kml(path, tmp_path / "plan.kml", altitude_mode="relativeToGround")
    assert "relativeToGround" in out.read_text() and "absolute" not in out.read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json", "plan.kml"]


def test_region_with_a_building_hole(tmp_path: Path, a_plan: Plan) -> None:
    world = World.from_files(write_box_city(tmp_path, [[40, -5, 60, 5, 20.0]]))
    region = export.target_region(a_plan, world)
    marks = placemarks(plan_kml(a_plan, region=region))
    hole = coords(marks["target region"], "k:Polygon/k:innerBoundaryIs/k:LinearRing")
    x, y = TO_XY.transform(hole[:, 0], hole[:, 1])
    assert (x.min() - E0, x.max() - E0, y.min() - N0, y.max() - N0) == pytest.approx(
        (40, 60, -5, 5), abs=CM
    )


@pytest.mark.parametrize(
    ("content", "message"),
    [(None, "plan file not found"), ("{oops", "not a JSON plan"), ('{"crs": 1}', "missing key")],
)
def test_bad_plan_files(tmp_path: Path, content: str | None, message: str) -> None:
    path = tmp_path / "plan.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(InputError, match=message) as err:
        read_plan_json(path)
    assert str(path) in str(err.value)
    with pytest.raises(InputError):
        write_plan_kml(path, tmp_path / "out.kml")
    assert not (tmp_path / "out.kml").exists()


def test_empty_region_polygon_is_allowed(a_plan: Plan) -> None:
    marks = placemarks(plan_kml(a_plan, region=shapely.Polygon()))
    assert marks["target region"].find(".//k:Polygon", NS) is None
