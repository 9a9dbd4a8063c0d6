"""Target motion: TargetTrack interpolation, free and road walks, GeoJSON/GPX tracks."""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pytest
import shapely
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, box_polygons, shared_file
from pyproj import CRS, Transformer

from geotrack.closedloop.walks import free_walk, road_walk
from geotrack.errors import InputError
from geotrack.io.roads import RoadNetwork
from geotrack.io.tracks import TargetTrack, read_track
from geotrack.io.vector import read_roads
from geotrack.world import World
from geotrack.world.open_ground import open_ground_near

ORIGIN = np.array(DEFAULT_ORIGIN)
UTM = CRS.from_user_input(DEFAULT_CRS)


@pytest.fixture(scope="module")
def block_world() -> World:
    """A 5 x 5 grid of 40 m blocks with 20 m streets, 20 m tall, in a 280 m square."""
    lo = np.arange(-140.0, 140.0, 60.0)
    xs, ys = np.meshgrid(lo + 10, lo + 10)
    boxes = np.column_stack([xs.ravel(), ys.ravel(), xs.ravel() + 40, ys.ravel() + 40])
    gdf = gpd.GeoDataFrame(
        {"height_m": np.full(len(boxes), 20.0)}, geometry=box_polygons(boxes), crs=DEFAULT_CRS
    )
    return World.from_geodataframe(gdf)


def test_track_position_and_velocity_by_hand():
    tr = TargetTrack(
        np.array([0.0, 10.0, 20.0]), np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 50.0]])
    )
    np.testing.assert_allclose(
        tr.position([0.0, 2.5, 15.0, 99.0]), [[0, 0], [25, 0], [100, 25], [100, 50]]
    )
    np.testing.assert_allclose(
        tr.velocity([-1.0, 5.0, 12.0, 30.0]), [[0, 0], [10, 0], [0, 5], [0, 0]]
    )
    assert tr.length_m == 150.0 and tr.duration_s == 20.0 and tr.max_speed_mps == 10.0
    const = TargetTrack.at_speed(np.array([[0.0, 0.0], [0.0, 0.0], [30.0, 40.0], [30.0, 0.0]]), 5.0)
    np.testing.assert_allclose(const.times_s, [0.0, 10.0, 18.0])  # duplicate vertex dropped
    with pytest.raises(ValueError, match="increasing"):
        TargetTrack(np.array([0.0, 0.0]), np.zeros((2, 2)))


def test_free_walk_never_enters_a_building_and_respects_the_speed(block_world):
    start = open_ground_near(block_world, ORIGIN + [30.0, 30.0])
    tr = free_walk(block_world, start, 1800.0, 12.0, np.random.default_rng(3))
    assert tr.duration_s == 1800.0 and len(tr.xy) == 3601
    seg = shapely.linestrings(np.stack([tr.xy[:-1], tr.xy[1:]], axis=1))
    blocks = shapely.union_all(block_world.buildings.geometry.values)
    assert not shapely.intersects(seg, blocks).any()  # checked against the union, not the index
    speed = np.linalg.norm(np.diff(tr.xy, axis=0), axis=1) / 0.5
    assert speed.max() <= 12.0 + 1e-9 and speed.min() >= 0.2 * 12.0 - 1e-9
    xmin, ymin, xmax, ymax = block_world.bounds
    assert np.all((tr.xy >= [xmin, ymin]) & (tr.xy <= [xmax, ymax]))
    # it explores the streets rather than bouncing in place
    assert np.ptp(tr.xy[:, 0]) > 150 and np.ptp(tr.xy[:, 1]) > 150
    again = free_walk(block_world, start, 1800.0, 12.0, np.random.default_rng(3))
    np.testing.assert_array_equal(again.xy, tr.xy)
    other = free_walk(block_world, start, 1800.0, 12.0, np.random.default_rng(4))
    assert not np.allclose(other.xy[-1], tr.xy[-1])


def test_open_ground_near_and_bad_starts(block_world):
    # from the middle of the block [-10, 30]^2 the nearest open ground is 21 m away
    # (1 m rings; the footprint's edge counts as inside)
    p = open_ground_near(block_world, ORIGIN + [10.0, 10.0])
    assert np.hypot(*(p - ORIGIN - 10.0)) == pytest.approx(21.0)
    assert not block_world.inside_building(p[0], p[1])
    with pytest.raises(InputError, match="inside a building"):
        free_walk(block_world, ORIGIN + [10.0, 10.0], 10.0, 5.0, np.random.default_rng(0))
    with pytest.raises(InputError, match="no open ground"):
        open_ground_near(block_world, ORIGIN + [10.0, 10.0], max_search_m=15.0)


def test_open_ground_near_keeps_to_the_coverage_unless_told_not_to():
    # two huts 300 m apart bound the map; it is known only west of x = -50
    huts = box_polygons(np.array([[-150.0, -150.0, -140.0, -140.0], [140.0, 140.0, 150.0, 150.0]]))
    gdf = gpd.GeoDataFrame({"height_m": [5.0, 5.0]}, geometry=huts, crs=DEFAULT_CRS)
    known = shapely.box(*(ORIGIN - 150.0), *(ORIGIN + [-50.0, 150.0]))
    world = World.from_geodataframe(gdf, coverage=known)
    p = open_ground_near(world, ORIGIN)  # the nearest known open ground: 50 m west
    assert world.covered(*p) and np.hypot(*(p - ORIGIN)) == pytest.approx(50.0)
    np.testing.assert_array_equal(open_ground_near(world, ORIGIN, in_coverage=False), ORIGIN)


def _grid_roads() -> gpd.GeoDataFrame:
    """A 3 x 3 road grid with 200 m spacing, a shared vertex at every junction."""
    c = np.array([-200.0, 0.0, 200.0])
    lines = [shapely.LineString(ORIGIN + np.column_stack([np.full(3, x), c])) for x in c]
    lines += [shapely.LineString(ORIGIN + np.column_stack([c, np.full(3, y)])) for y in c]
    return gpd.GeoDataFrame(geometry=lines, crs=DEFAULT_CRS)


def _check_road_walk(roads: gpd.GeoDataFrame, start: np.ndarray, seed: int) -> TargetTrack:
    """A 300 s drive at <= 15 m/s stays on the lines and keeps its speed bound."""
    tr = road_walk(RoadNetwork.from_lines(roads), start, 300.0, 15.0, np.random.default_rng(seed))
    assert tr.duration_s == pytest.approx(300.0)
    lines = shapely.union_all(roads.geometry.values)
    dense = tr.position(np.linspace(0, tr.duration_s, 3001))
    assert shapely.distance(shapely.points(dense), lines).max() < 0.5  # RoadNetwork snap_m
    assert tr.max_speed_mps <= 15.0 + 1e-6
    assert tr.length_m > 0.2 * 15.0 * 300.0
    return tr


def test_road_walk_stays_on_the_roads_and_turns_at_junctions(tmp_path):
    path = tmp_path / "roads.geojson"
    _grid_roads().to_crs("EPSG:4326").to_file(path)
    roads = read_roads(path, crs=DEFAULT_CRS)
    tr = _check_road_walk(roads, ORIGIN + [5.0, 3.0], 2)
    # junction vertices are track vertices (no corner is cut) ...
    at_node = np.all(np.isclose(np.abs(tr.xy - ORIGIN) % 200.0, 0.0, atol=1e-3), axis=1)
    assert at_node.sum() >= 3
    # ... and the direction changes by 90 degrees somewhere (it turned)
    d = np.diff(tr.xy, axis=0)
    d = d[np.linalg.norm(d, axis=1) > 1e-6]
    d /= np.linalg.norm(d, axis=1)[:, None]
    assert np.isclose(np.einsum("ij,ij->i", d[1:], d[:-1]), 0.0, atol=1e-4).any()


def test_road_walk_on_real_osm_highways():
    roads = read_roads(shared_file("finland_small_town.osm.pbf"), crs="EPSG:32635")
    _check_road_walk(roads, np.asarray(roads.union_all().centroid.coords[0]), 0)


def _lonlat(xy_local: np.ndarray) -> np.ndarray:
    tr = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True)
    return np.column_stack(tr.transform(*(xy_local + ORIGIN).T))


def _write(path, doc) -> str:
    path.write_text(json.dumps(doc))
    return str(path)


def test_read_geojson_track_with_times(tmp_path):
    local = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 60.0]])
    ll = _lonlat(local).tolist()
    iso = ["2024-05-01T10:00:00Z", "2024-05-01T10:00:20Z", "2024-05-01T10:00:50Z"]
    f = _write(
        tmp_path / "a.geojson",
        {
            "type": "Feature",
            "properties": {"coordTimes": iso},
            "geometry": {"type": "LineString", "coordinates": ll},
        },
    )
    tr = read_track(f, UTM)
    np.testing.assert_allclose(tr.times_s, [0.0, 20.0, 50.0])
    np.testing.assert_allclose(tr.xy - ORIGIN, local, atol=1e-6)
    # several lines: the one tagged vehicle=target, with times_s (as simulate writes them)
    feats = [
        {"type": "Feature", "properties": {"vehicle": "uav0", "times_s": [0, 1]},
         "geometry": {"type": "LineString", "coordinates": ll[:2]}},
        {"type": "Feature", "properties": {"vehicle": "target", "times_s": [5, 6, 9]},
         "geometry": {"type": "LineString", "coordinates": ll}},
    ]  # fmt: skip
    g = _write(tmp_path / "b.geojson", {"type": "FeatureCollection", "features": feats})
    np.testing.assert_allclose(read_track(g, UTM).times_s, [0.0, 1.0, 4.0])
    # a constant speed overrides the timestamps: 160 m at 8 m/s
    np.testing.assert_allclose(read_track(g, UTM, speed_mps=8.0).times_s, [0.0, 12.5, 20.0])


def test_read_gpx_track(tmp_path):
    local = np.array([[0.0, 0.0], [0.0, 90.0], [40.0, 90.0]])
    ll = _lonlat(local)
    pts = "".join(
        f'<trkpt lat="{lat:.9f}" lon="{lon:.9f}"><time>2024-05-01T10:00:{s:02d}Z</time></trkpt>'
        for (lon, lat), s in zip(ll, [0, 30, 40], strict=True)
    )
    gpx = tmp_path / "t.gpx"
    gpx.write_text(
        '<?xml version="1.0"?><gpx version="1.1" xmlns="http://www.topografix.com/GPX/1/1">'
        f"<trk><trkseg>{pts}</trkseg></trk></gpx>"
    )
    tr = read_track(gpx, UTM)
    np.testing.assert_allclose(tr.times_s, [0.0, 30.0, 40.0])
    np.testing.assert_allclose(tr.xy - ORIGIN, local, atol=1e-4)
    untimed = tmp_path / "u.gpx"
    untimed.write_text(gpx.read_text().replace("<time>", "<!--").replace("</time>", "-->"))
    with pytest.raises(InputError, match="u.gpx: the track has no timestamps"):
        read_track(untimed, UTM)
    np.testing.assert_allclose(
        read_track(untimed, UTM, speed_mps=10.0).times_s, [0, 9, 13], atol=1e-4
    )


def test_bad_track_files(tmp_path):
    ll = _lonlat(np.array([[0.0, 0.0], [50.0, 0.0]])).tolist()
    line = {"type": "LineString", "coordinates": ll}
    with pytest.raises(InputError, match="nope.geojson: no such file"):
        read_track(tmp_path / "nope.geojson", UTM)
    (tmp_path / "bad.geojson").write_text("{not json")
    with pytest.raises(InputError, match="bad.geojson: not a GeoJSON file: invalid JSON"):
        read_track(tmp_path / "bad.geojson", UTM)
    pt = _write(tmp_path / "pt.geojson", {"type": "Point", "coordinates": ll[0]})
    with pytest.raises(
        InputError,
        match=r"pt.geojson: type: expected one of .*'LineString', got a string \('Point'\)",
    ):
        read_track(pt, UTM)
    one = _write(tmp_path / "one.geojson", {"type": "LineString", "coordinates": ll[:1]})
    with pytest.raises(
        InputError, match="one.geojson: coordinates: expected at least 2 items, got 1"
    ):
        read_track(one, UTM)
    back = _write(tmp_path / "back.geojson", {"type": "Feature", "properties": {"times_s": [5, 5]},
                                               "geometry": line})  # fmt: skip
    with pytest.raises(InputError, match="back.geojson: track timestamps do not strictly increase"):
        read_track(back, UTM)
    short = _write(tmp_path / "short.geojson", {"type": "Feature", "properties": {"times_s": [1]},
                                                 "geometry": line})  # fmt: skip
    with pytest.raises(InputError, match="1 timestamps for 2 vertices"):
        read_track(short, UTM)
    (tmp_path / "bad.gpx").write_text("<gpx><trk>")
    with pytest.raises(InputError, match="bad.gpx: not a readable GPX"):
        read_track(tmp_path / "bad.gpx", UTM)
    with pytest.raises(InputError, match="must be positive"):
        read_track(_write(tmp_path / "ok.geojson", line), UTM, speed_mps=-1.0)
    words = {"type": "Feature", "geometry": line, "properties": {"times_s": ["a", "b"]}}
    words = _write(tmp_path / "words.geojson", words)
    with pytest.raises(
        InputError, match=r"words.geojson: properties.times_s\[0\]: expected a number, got a string"
    ):
        read_track(words, UTM)
    still = _write(tmp_path / "still.geojson", {"type": "LineString", "coordinates": [ll[0]] * 3})
    with pytest.raises(InputError, match="still.geojson: every track point is the same"):
        read_track(still, UTM, speed_mps=5.0)


def test_free_walk_keeps_its_margin_from_the_map_edge(block_world):
    """The walk stays ``margin_m`` inside the bounds; a start closer to the edge is refused."""
    start = open_ground_near(block_world, ORIGIN + [0.0, 0.0])
    margin = 60.0
    tr = free_walk(block_world, start, 900.0, 12.0, np.random.default_rng(3), margin_m=margin)
    xmin, ymin, xmax, ymax = block_world.bounds
    assert np.all(
        (tr.xy >= [xmin + margin, ymin + margin]) & (tr.xy <= [xmax - margin, ymax - margin])
    )
    # without the margin the same walk reaches closer to the edge than the margin
    free = free_walk(block_world, start, 900.0, 12.0, np.random.default_rng(3))
    edge = np.minimum(free.xy - [xmin, ymin], [xmax, ymax] - free.xy).min()
    assert edge < margin
    with pytest.raises(InputError, match="of the map edge"):
        free_walk(
            block_world,
            [xmin + 50.0, ymin + 50.0],
            10.0,
            5.0,
            np.random.default_rng(0),
            margin_m=margin,
        )
