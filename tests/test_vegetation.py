"""Vegetation: crowns, tree rows and woods, opaque or Beer–Lambert foliage."""

from __future__ import annotations

import math

import geopandas as gpd
import numpy as np
import pytest
import shapely
from cityjson_fixtures import box, write_cityjson
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, write_dem

from geotrack.errors import InputError
from geotrack.io.report import LoadReport
from geotrack.io.vegetation import (
    CROWN_PER_TRUNK,
    DEFAULT_EXTINCTION_PER_M,
    TREE_CROWN_M,
    parse_foliage,
    read_vegetation,
)
from geotrack.world import World
from geotrack.world.canopy import Canopy, crown_chords, scene_chords

OX, OY = DEFAULT_ORIGIN
K = 0.4


def P(x, y, z):
    return [x + OX, y + OY, z]


@pytest.fixture
def flat(tmp_path):
    return write_dem(tmp_path, lambda x, y: 0.0 * x + 0.0 * y, (-100, -100, 100, 100), res=5.0)


def _trees(tmp_path, rows: list[dict], name="trees.geojson"):
    geoms = [shapely.Point(r.pop("x") + OX, r.pop("y") + OY) for r in rows]
    path = tmp_path / name
    gpd.GeoDataFrame(rows, geometry=geoms, crs=DEFAULT_CRS).to_file(path)
    return path


def test_a_tree_blocks_when_opaque_and_transmits_exp_minus_kl(tmp_path, flat):
    trees = _trees(tmp_path, [{"x": 0.0, "y": 0.0, "height": 10.0, "diameter_crown": 6.0}])
    # Crown: spheroid centred 6 m up (2 m trunk clearance), semi-axes 3 m across, 4 m up.
    a = np.array([P(-20, 0, 6), P(-20, 1.5, 6), P(0, 0, 0.5), P(1.5, 0, 0.5), P(-20, 3.2, 6)])
    b = np.array([P(20, 0, 6), P(20, 1.5, 6), P(0, 0, 30), P(1.5, 0, 30), P(20, 3.2, 6)])
    chord = np.array([6.0, 6.0 * math.sqrt(0.75), 8.0, 8.0 * math.sqrt(0.75), 0.0])  # by hand
    # A slanted chord: from (-10, 0, 2) to (10, 0, 10), x = -10 + 20 t, z = 2 + 8 t, meets
    # (x/3)^2 + ((z-6)/4)^2 = 1 where (2t - 1)^2 (100/9 + 1) = 1: dt = 3 / sqrt(109).
    slant = 3.0 / math.sqrt(109.0) * math.hypot(20.0, 8.0)
    a = np.vstack([a, P(-10, 0, 2)])
    b = np.vstack([b, P(10, 0, 10)])
    chord = np.append(chord, slant)

    opaque = World.from_files(dem=flat, vegetation=trees)
    assert "vegetation" in opaque.mesh_parts()
    assert opaque.blocked(a, b).tolist() == [True, True, True, True, False, True]
    np.testing.assert_array_equal(opaque.transmittance(a, b), 1.0)

    foliage = World.from_files(dem=flat, vegetation=trees, foliage=K)
    assert "vegetation" not in foliage.mesh_parts()
    assert not foliage.blocked(a, b).any()
    np.testing.assert_allclose(foliage.canopy_length(a, b), chord, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(foliage.transmittance(a, b), np.exp(-K * chord), rtol=1e-9)
    np.testing.assert_allclose(foliage.seen_probability(a, b), np.exp(-K * chord), rtol=1e-9)
    # visibility_probability is the same per pair, and 0 behind terrain.
    uav = np.array([P(20, 0, 6), P(0, 0, 30)])
    ground = np.array([P(-20, 0, 6), P(0, 0, 0.5), P(50, 50, -1.0)])
    prob = foliage.visibility_probability(uav, ground)
    pairs = foliage.seen_probability(np.repeat(uav, 3, axis=0), np.tile(ground, (2, 1)))
    np.testing.assert_allclose(prob.ravel(), pairs)
    assert prob[0, 0] == pytest.approx(math.exp(-K * 6.0)) and prob[0, 2] == 0.0


def test_crown_mesh_chords_approach_the_analytic_ones(tmp_path, flat):
    rng = np.random.default_rng(0)
    rows = [
        {"x": x, "y": y, "height": h, "diameter_crown": c}
        for x, y, h, c in zip(
            rng.uniform(-80, 80, 40),
            rng.uniform(-80, 80, 40),
            rng.uniform(6, 20, 40),
            rng.uniform(3, 9, 40),
            strict=True,
        )
    ]
    world = World.from_files(dem=flat, vegetation=_trees(tmp_path, rows), foliage=K)
    canopy = world.canopy
    import open3d as o3d

    v, t = canopy.crown_mesh()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor((v - world.origin).astype(np.float32)),
                        o3d.core.Tensor(t.astype(np.uint32)))  # fmt: skip
    n = 5000
    a = np.column_stack([rng.uniform(-90, 90, (n, 2)) + DEFAULT_ORIGIN, np.full(n, 1.5)])
    b = np.column_stack([rng.uniform(-90, 90, (n, 2)) + DEFAULT_ORIGIN, rng.uniform(5, 30, n)])
    exact = crown_chords(canopy, a, b)
    meshed = scene_chords(scene, world.origin, a, b)
    assert (exact > 0).sum() > 200
    # The icosphere is inscribed: its chords are a little shorter, never longer.
    assert np.all(meshed <= exact + 1e-3)
    hit = exact > 1.0
    assert np.median(meshed[hit] / exact[hit]) > 0.97


def test_forest_polygon_and_a_segment_starting_inside(tmp_path, flat):
    square = shapely.box(OX, OY, OX + 40, OY + 40)
    path = tmp_path / "wood.gpkg"
    gpd.GeoDataFrame({"natural": ["wood"]}, geometry=[square], crs=DEFAULT_CRS).to_file(path)
    report_world = World.from_files(dem=flat, vegetation=path, foliage=K)
    a = np.array([P(-20, 20, 10), P(20, 20, 10), P(20, 20, 1.0), P(20, 20, 10)])
    b = np.array([P(60, 20, 10), P(80, 20, 10), P(20, 20, 50), P(20, 20, 30)])
    # Canopy of a wood: 2 .. 20 m (defaults). Through it: 40 m; from its middle: 20 m;
    # straight up from under it: 18 m; from inside up and out: 10 m.
    np.testing.assert_allclose(report_world.canopy_length(a, b), [40, 20, 18, 10], atol=1e-4)
    rep = report_world.report
    assert rep.vegetation == {"wood.gpkg: wood area": 1}
    assert rep.vegetation_heights == {"area height: default for wood": 1}
    opaque = World.from_files(dem=flat, vegetation=path)
    assert opaque.blocked(a, b).tolist() == [True, True, True, True]


OSM = """<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" lat="40.0000" lon="15.0000"><tag k="natural" v="tree"/>
    <tag k="height" v="12 m"/><tag k="diameter_crown" v="8"/></node>
  <node id="2" lat="40.0002" lon="15.0000"><tag k="natural" v="tree"/>
    <tag k="circumference" v="1.0"/></node>
  <node id="3" lat="40.0004" lon="15.0000"><tag k="natural" v="tree"/></node>
  <node id="10" lat="40.0010" lon="15.0000"/>
  <node id="11" lat="40.0010" lon="15.000352"/>
  <way id="100"><nd ref="10"/><nd ref="11"/><tag k="natural" v="tree_row"/></way>
  <node id="20" lat="40.0020" lon="15.0000"/><node id="21" lat="40.0020" lon="15.0010"/>
  <node id="22" lat="40.0030" lon="15.0010"/><node id="23" lat="40.0030" lon="15.0000"/>
  <way id="200"><nd ref="20"/><nd ref="21"/><nd ref="22"/><nd ref="23"/><nd ref="20"/>
    <tag k="natural" v="wood"/><tag k="height" v="15"/></way>
  <node id="30" lat="40.0040" lon="15.0000"/><node id="31" lat="40.0040" lon="15.0010"/>
  <node id="32" lat="40.0050" lon="15.0010"/>
  <way id="300"><nd ref="30"/><nd ref="31"/><nd ref="32"/><nd ref="30"/>
    <tag k="landuse" v="forest"/></way>
  <way id="301"><nd ref="30"/><nd ref="32"/><nd ref="23"/><nd ref="30"/>
    <tag k="natural" v="scrub"/></way>
  <node id="40" lat="40.0060" lon="15.0000"><tag k="natural" v="peak"/></node>
</osm>
"""


def test_osm_vegetation_tags_and_defaults(tmp_path):
    path = tmp_path / "park.osm"
    path.write_text(OSM)
    report = LoadReport()
    veg = read_vegetation(path, crs="EPSG:32633", report=report)
    trees = veg.trees.sort_values("height_m", ascending=False).reset_index(drop=True)
    assert len(trees) == 3 + 5  # three trees, and a 30 m row at one 6 m crown apart
    first = trees.iloc[0]
    assert (first.height_m, first.crown_m, first.clearance_m) == (12.0, 8.0, 2.0)
    rules = veg.trees.set_index("crown_rule")
    assert rules.loc["circumference", "crown_m"] == pytest.approx(CROWN_PER_TRUNK / math.pi)
    assert (veg.trees["crown_rule"] == "default").sum() == 6  # the bare tree and the row
    assert np.allclose(veg.trees.loc[veg.trees["crown_rule"] == "default", "crown_m"], TREE_CROWN_M)
    areas = veg.areas.set_index("kind")
    assert areas.loc["wood", ["height_m", "base_m"]].tolist() == [15.0, 2.0]
    assert areas.loc["forest", ["height_m", "base_m"]].tolist() == [20.0, 2.0]
    assert areas.loc["scrub", ["height_m", "base_m"]].tolist() == [3.0, 0.0]
    assert report.vegetation == {
        "park.osm: tree": 3,
        "park.osm: tree_row": 5,
        "park.osm: wood area": 1,
        "park.osm: forest area": 1,
        "park.osm: scrub area": 1,
    }
    assert report.vegetation_heights["tree height: height"] == 1
    assert report.vegetation_heights["tree height: default"] == 7
    assert report.vegetation_heights["tree crown: circumference"] == 1
    assert report.vegetation_heights["area height: height"] == 1
    # Row trees lie on the way, evenly spaced.
    y = veg.trees.geometry.y.to_numpy()
    row = veg.trees.geometry[np.abs(y - y.max()) < 1.0]  # the row is the northernmost
    xs = np.sort(row.x.to_numpy())
    assert len(xs) == 5 and np.allclose(np.diff(xs), np.diff(xs).mean(), atol=0.01)


def test_cityjson_plant_cover_is_foliage(tmp_path):
    objects = [
        ("house", "Building", [("2", box(0, 0, 10, 10, 0, 10))], {}),
        ("hedge", "PlantCover", [("2", box(20, 0, 24, 30, 0, 3))], {}),
        ("oak", "SolitaryVegetationObject", [("2", box(30, 0, 36, 6, 2, 12))], {}),
    ]
    path = write_cityjson(tmp_path, objects)
    opaque = World.from_files(path)
    a, b = [P(10, 15, 1.5), P(33, -10, 5)], [P(40, 15, 1.5), P(33, 20, 5)]
    assert opaque.blocked(a, b).tolist() == [True, True]
    assert opaque.report.vegetation == {f"{path.name}: 3-D plant covers": 2}
    foliage = World.from_files(path, foliage=K)
    assert foliage.blocked(a, b).tolist() == [False, False]
    np.testing.assert_allclose(foliage.canopy_length(a, b), [4.0, 6.0], atol=1e-4)
    assert set(foliage.extents) >= {"cityjson", "vegetation", "terrain"}


def test_foliage_values_and_errors(tmp_path, flat):
    assert parse_foliage("opaque") == "opaque" and parse_foliage("0.7") == 0.7
    assert parse_foliage("beer-lambert") == DEFAULT_EXTINCTION_PER_M
    for bad in ("thick", "nan", "-1", 0, "inf"):
        with pytest.raises(InputError, match="foliage"):
            parse_foliage(bad)
    assert DEFAULT_EXTINCTION_PER_M == 0.5
    trees = _trees(tmp_path, [{"x": 0.0, "y": 0.0}])
    with pytest.raises(InputError, match="vegetation alone is no map"):
        World.from_files(vegetation=trees)
    world = World.from_files(dem=flat, vegetation=trees)
    assert world.report.vegetation_heights == {"tree height: default": 1, "tree crown: default": 1}
    assert isinstance(world.canopy, Canopy) and len(world.canopy.centre) == 1
