"""``geotrack plan --roads``: the road network in plan.png, the sampled roads as the
exported target region, and the refusal of a target off the roads.

On the Finnish OSM town of ``../shared/data`` (skipped when absent) and on a
generated street (always): the target region exported in ``orbits.geojson``
must be the part of the network within network distance ``r_tgt`` — on the
roads, and covering every sample the plan was scored on.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import shapely
from conftest import shared_file
from matplotlib.collections import LineCollection
from test_cli_plan import CRS, ORIGIN, _one_line_error, city, lonlat, plan_args, run

import geotrack
from geotrack.config import PlanConfig
from geotrack.export.figures import plot_map
from geotrack.io.roads import RoadNetwork
from geotrack.io.vector import read_roads
from geotrack.world import World

__all__ = ["city"]  # the fixture, imported for these tests
FINLAND_ON_ROAD = (26.9468446, 60.5293452)  # a road node near the town centre
FINLAND_OFF_ROAD = (26.9485391, 60.5293459)  # 31 m from the nearest road, on open ground


def region_from_geojson(path: Path, crs: str) -> shapely.Geometry:
    orbits = gpd.read_file(path)
    (region,) = orbits[orbits["kind"] == "target_region"].to_crs(crs).geometry
    return region


@pytest.fixture
def street(city: dict[str, Path]) -> Path:
    """An east-west street 5 m south of the target, with a side street north from x = 60 m.

    The streets share the vertex (60, -5): OSM-like networks join only at shared vertices.
    """
    lines = [
        shapely.LineString(
            [
                (ORIGIN[0] - 400, ORIGIN[1] - 5),
                (ORIGIN[0] + 60, ORIGIN[1] - 5),
                (ORIGIN[0] + 400, ORIGIN[1] - 5),
            ]
        ),
        shapely.LineString([(ORIGIN[0] + 60, ORIGIN[1] - 5), (ORIGIN[0] + 60, ORIGIN[1] + 300)]),
    ]
    path = city["dir"] / "streets.geojson"
    gpd.GeoDataFrame(geometry=lines, crs=CRS).to_file(path)
    return path


def test_the_target_region_on_roads_is_the_reachable_network(
    city: dict[str, Path], street: Path
) -> None:
    out = city["dir"] / "o"
    assert run(*plan_args(city, out, "--roads", street)).exit_code == 0
    region = region_from_geojson(out / "orbits.geojson", CRS)
    assert region.geom_type == "MultiLineString"
    # by hand: from the foot point (0, -5) the main street 100 m each way, and the side
    # street from (60, -5) for the remaining 40 m
    expected = shapely.MultiLineString(
        [
            [(ORIGIN[0] - 100, ORIGIN[1] - 5), (ORIGIN[0] + 100, ORIGIN[1] - 5)],
            [(ORIGIN[0] + 60, ORIGIN[1] - 5), (ORIGIN[0] + 60, ORIGIN[1] + 35)],
        ]
    )
    assert region.length == pytest.approx(expected.length, abs=0.01)
    assert shapely.hausdorff_distance(region, expected) < 0.01
    doc = json.loads((out / "plan.json").read_text())
    assert doc["config"]["target_model"] == "roads"
    kml = ET.parse(out / "plan.kml").getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    (area,) = [
        p
        for p in kml.iter(f"{{{ns['k']}}}Placemark")
        if p.findtext("k:name", namespaces=ns) == "target region"
    ]
    lines = area.findall(".//k:LineString", ns)  # the reachable road pieces, drawn as lines
    assert len(lines) >= len(shapely.get_parts(region)) >= 2
    assert not area.findall(".//k:Polygon", ns)


def test_a_target_off_the_roads_is_exit_2_unless_off_road(
    city: dict[str, Path], street: Path
) -> None:
    target = lonlat(0.0, 26.0)  # 31 m north of the street
    args = plan_args(city, city["dir"] / "o", "--roads", street, target=target)
    line = _one_line_error(run(*args))
    assert str(street) in line and "31 m from the nearest road" in line
    assert "--road-tolerance = 15 m" in line and "--off-road" in line
    assert run(*args, "--road-tolerance", "40").exit_code == 0
    assert run(*args, "--off-road").exit_code == 0


@pytest.mark.shared_data
def test_finnish_town_roads_in_the_plot_and_the_export(tmp_path: Path) -> None:
    town = shared_file("finland_small_town.osm.pbf")
    lon, lat = FINLAND_ON_ROAD
    out = tmp_path / "fi"
    result = run(
        "plan", "--buildings", town, "--roads", town, "--target", f"{lon},{lat}",
        "--n-ground", "300", "--out", out,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    world = World.from_files(town)
    network = RoadNetwork.from_lines(read_roads(town, crs=world.crs))
    region = region_from_geojson(out / "orbits.geojson", world.crs.to_string())
    assert region.geom_type == "MultiLineString" and region.length > 100.0
    lines = shapely.multilinestrings(shapely.linestrings(network.node_xy[network.edges]))
    assert shapely.hausdorff_distance(region, region.intersection(lines.buffer(0.01))) < 0.05
    target = np.array(world.to_local(lon, lat))
    xy = shapely.get_coordinates(region)
    assert np.hypot(*(xy - target).T).max() <= 100.0 + 1e-6  # network distance >= straight line

    plan = geotrack.plan(
        world, target, PlanConfig(n_ground=300, target_model="roads", roads=network)
    )
    assert shapely.distance(region, shapely.points(plan.samples_xyz[:, :2])).max() < 1e-6
    ax = plot_map(plan, world)
    drawn = {c.get_label(): c for c in ax.collections if isinstance(c, LineCollection)}
    segments = np.asarray(drawn["roads"].get_segments())  # the network around the orbit (m)
    reach_m = max(np.hypot(*(plan.centre_xy - target)) + plan.radius_m, 150.0) + 40.0
    assert len(segments) >= 10 and (np.abs(segments).min(axis=1) <= reach_m).all()
    reach = drawn["roads within 100 m (network distance)"].get_segments()
    assert sum(np.hypot(*np.diff(s, axis=0).T).sum() for s in reach) == pytest.approx(
        region.length, rel=1e-6
    )

    line = _one_line_error(
        run("plan", "--buildings", town, "--roads", town, "--target",
            "{},{}".format(*FINLAND_OFF_ROAD), "--out", tmp_path / "off")
    )  # fmt: skip
    assert "31 m from the nearest road" in line
