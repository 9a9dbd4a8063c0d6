"""Road network: snapping, network distances, samples within a distance, routes —
checked against distances worked out by hand on a cross of two roads."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from shapely import LineString, Point

from geotrack.errors import InputError
from geotrack.io.roads import RoadNetwork

# A "+" of two 200 m roads sharing the vertex (0, 0).
CROSS = [
    LineString([(-100, 0), (0, 0), (100, 0)]),
    LineString([(0, -100), (0, 0), (0, 100)]),
]


def hand_distance(xy: np.ndarray, start_x: float = -50.0) -> np.ndarray:
    """Network distance from (start_x, 0) on the cross, by hand."""
    on_x = np.abs(xy[:, 1]) < 1e-9
    return np.where(on_x, np.abs(xy[:, 0] - start_x), abs(start_x) + np.abs(xy[:, 1]))


def test_cross_distances_by_hand():
    net = RoadNetwork.from_lines(CROSS)
    assert net.n_nodes == 5
    d = net.distances_from(-50.0, 0.0)
    np.testing.assert_allclose(d, hand_distance(net.node_xy))


def test_start_off_the_road_is_snapped():
    net = RoadNetwork.from_lines(CROSS)
    edge, s, gap = net.snap(-50.0, 7.0)
    assert gap == pytest.approx(7.0)
    np.testing.assert_allclose(net.distances_from(-50.0, 7.0), hand_distance(net.node_xy))
    assert 0 <= edge < len(net.edges) and 0 <= s <= net.length[edge]


def test_snapping_merges_close_vertices_only():
    near = [LineString([(0, 0), (10, 0)]), LineString([(10.3, 0), (20, 0)])]
    far = [LineString([(0, 0), (10, 0)]), LineString([(12, 0), (20, 0)])]
    d_near = RoadNetwork.from_lines(near).distances_from(0.0, 0.0)
    d_far = RoadNetwork.from_lines(far).distances_from(0.0, 0.0)
    assert np.isfinite(d_near).all() and d_near.max() == pytest.approx(20.0, abs=0.2)
    assert np.isinf(d_far).sum() == 2


def test_no_segments_is_input_error():
    with pytest.raises(InputError, match="roads"):
        RoadNetwork.from_lines([Point(0, 0)])


def test_sample_within_is_uniform_on_the_reachable_set():
    # From (-50, 0) within 80 m: x in [-100, 30] on the x road (130 m) and
    # y in [-30, 30] on the y road (60 m).
    net = RoadNetwork.from_lines(CROSS)
    rng = np.random.default_rng(1)
    n = 4000
    p = net.sample_within(-50.0, 0.0, 80.0, n, rng)
    assert np.all(hand_distance(p) <= 80.0 + 1e-9)
    on_y = np.abs(p[:, 0]) < 1e-9
    on_x = ~on_y
    frac = on_y.mean()
    sd = np.sqrt(60 / 190 * 130 / 190 / n)
    assert abs(frac - 60 / 190) < 4 * sd
    assert stats.kstest(p[on_x, 0], stats.uniform(-100, 130).cdf).pvalue > 1e-3
    assert (
        stats.kstest(p[on_y & (np.abs(p[:, 1]) > 0), 1], stats.uniform(-30, 60).cdf).pvalue > 1e-3
    )


def test_sample_within_two_sided_edge():
    # One 100 m road, start at 10 m, D = 30: reachable [0, 40] (one side clipped at the end).
    net = RoadNetwork.from_lines([LineString([(0, 0), (100, 0)])])
    p = net.sample_within(10.0, 0.0, 30.0, 3000, np.random.default_rng(2))
    assert p[:, 0].min() >= 0.0 and p[:, 0].max() <= 40.0
    assert stats.kstest(p[:, 0], stats.uniform(0, 40).cdf).pvalue > 1e-3


def test_random_route_length_and_on_network():
    net = RoadNetwork.from_lines(CROSS)
    rng = np.random.default_rng(3)
    route = net.random_route(np.array([-50.0, 2.0]), 500.0, rng)
    np.testing.assert_allclose(route[0], [-50.0, 0.0])
    seg = np.diff(route, axis=0)
    assert np.hypot(seg[:, 0], seg[:, 1]).sum() == pytest.approx(500.0)
    # every vertex lies on one of the two roads
    assert np.all((np.abs(route[:, 0]) < 1e-9) | (np.abs(route[:, 1]) < 1e-9))
    again = net.random_route(np.array([-50.0, 2.0]), 500.0, np.random.default_rng(3))
    np.testing.assert_array_equal(route, again)


def test_random_route_turns_back_at_dead_ends():
    net = RoadNetwork.from_lines([LineString([(0, 0), (100, 0)])])
    route = net.random_route(np.array([50.0, 0.0]), 250.0, np.random.default_rng(0))
    seg = np.diff(route, axis=0)
    assert np.abs(seg).sum() == pytest.approx(250.0)
    assert route[:, 0].min() >= 0.0 and route[:, 0].max() <= 100.0


def write_grid_roads(tmp_path):
    """A 5 x 5 street grid (100 m blocks) as a lon/lat GeoJSON, like an OSM export."""
    import geopandas as gpd

    xs = np.arange(0, 401, 100.0)
    lines = [LineString([(x, 0), (x, 400)]) for x in xs] + [
        LineString([(0, y), (400, y)]) for y in xs
    ]
    # split every street at the crossings so the grid shares its vertices
    lines = [LineString(np.linspace(ln.coords[0], ln.coords[-1], 5)) for ln in lines]
    g = gpd.GeoSeries(lines, crs="EPSG:32633").translate(500_000, 4_500_000)
    path = tmp_path / "roads.geojson"
    gpd.GeoDataFrame(geometry=g.to_crs("EPSG:4326")).to_file(path)
    return path


@pytest.mark.parametrize("source", ["generated", "finland_small_town.osm.pbf"])
def test_samples_lie_on_real_road_files(source, tmp_path):
    import shapely
    from conftest import SHARED_DATA

    from geotrack.crs import estimate_utm_crs
    from geotrack.io.vector import read_roads

    if source == "generated":
        path, crs = write_grid_roads(tmp_path), "EPSG:32633"
    else:
        path = SHARED_DATA / source
        if not path.is_file():
            pytest.skip(f"{path} not available")
        crs = estimate_utm_crs(26.9, 60.5, 27.0, 60.55)
    roads = read_roads(path, crs=crs)
    net = RoadNetwork.from_lines(roads)
    # start at the middle vertex of the road network
    start = net.node_xy[np.argsort(np.hypot(*(net.node_xy - net.node_xy.mean(0)).T))[0]]
    p = net.sample_within(*start, 150.0, 500, np.random.default_rng(0))
    union = shapely.union_all(roads.geometry.values)
    assert shapely.distance(shapely.points(p), union).max() < 0.6  # snapping tolerance
    assert np.hypot(*(p - start).T).max() <= 150.0 + 1e-6
    if source == "generated":
        # on a complete street grid the network distance from a crossing is the L1 distance
        l1 = np.abs(p - start).sum(axis=1)
        assert l1.max() <= 150.0 + 1e-6 and l1.max() > 140.0
