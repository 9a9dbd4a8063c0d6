"""Shadow maps on flat ground: bit rows, 64 cells at a time, against independent references.

The flat-ground path (:func:`geotrack.maps._shadows.kernels.burn_flat`,
:func:`~geotrack.maps._shadows.cell_kernels.settle_words`) keeps one bit per
cell and UAV and counts the losses in bit-sliced counters. Here: its pieces
equal point-in-polygon tests (``hull_spans`` against shapely), its range test
equals the sensor's own (``out_of_range_flat`` against numpy), its settling
equals the per-cell :func:`~geotrack.maps._shadows.cell_kernels.settle`, and
on a dense generated city with towers taller than the UAV over narrow streets
its maps equal the rays cell for cell.
"""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
import shapely
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, in_range_by_numpy, orbit_map, whole_map

from geotrack.maps._shadows import cell_kernels as cells_k
from geotrack.maps._shadows import kernels as kern
from geotrack.maps._shadows.geometry import bit_rows
from geotrack.sensor import Sensor
from geotrack.world import World

E0, N0 = DEFAULT_ORIGIN


def unpack(words: np.ndarray, cols: int) -> np.ndarray:
    """Bit rows (rows, words) uint64 as a (rows, cols) bool mask (cell c: bit c % 64 of
    word c // 64)."""
    bits = np.unpackbits(words.view(np.uint8), axis=1, bitorder="little")
    return bits[:, :cols].astype(bool)


@pytest.mark.parametrize("seed", range(6))
def test_hull_spans_are_the_cells_inside_the_polygon(seed: int) -> None:
    """Random convex polygons (some with horizontal edges, some off the grid): the row
    intervals hold exactly the cell centres shapely finds in or on the polygon."""
    rng = np.random.default_rng(seed)
    rows, cols, res = 70, 90, 1.0
    x0, y0 = 1000.0, 2000.0
    wx, wy = 1040.3, 1968.7
    for _ in range(20):
        pts = rng.uniform(-45, 45, (rng.integers(3, 12), 2))
        if rng.random() < 0.3:  # a horizontal edge through cell centres
            pts[:2, 1] = np.round(pts[0, 1] + wy) - 0.5 - wy
        hull = shapely.convex_hull(shapely.MultiPoint(pts))
        if not isinstance(hull, shapely.Polygon):
            continue
        ring = np.asarray(shapely.orient_polygons(hull).exterior.coords)[:-1]
        if rng.random() < 0.5:
            ring = ring[::-1]  # either orientation
        lo = np.full(rows, 5, dtype=np.int64)
        hi = np.full(rows, -5, dtype=np.int64)
        r0, r1 = kern.hull_spans(ring[:, 0].copy(), ring[:, 1].copy(), len(ring), rows, cols,
                                 x0, y0, res, wx, wy, lo, hi)  # fmt: skip
        got = np.zeros((rows, cols), dtype=bool)
        for r in range(r0, r1 + 1):
            assert 0 <= lo[r] and hi[r] < cols
            if lo[r] <= hi[r]:
                got[r, lo[r] : hi[r] + 1] = True
        cx = x0 + (np.arange(cols) + 0.5) * res - wx
        cy = y0 - (np.arange(rows) + 0.5) * res - wy
        gx, gy = np.meshgrid(cx, cy)
        points = shapely.points(gx, gy)
        inside = shapely.intersects(hull, points)
        # centres within rounding of the boundary may go either way
        sure = shapely.distance(hull.exterior, points) > 1e-9
        np.testing.assert_array_equal(got[sure], inside[sure])


@pytest.mark.parametrize(
    ("uav", "max_range"),
    [((1040.3, 1968.1, 48.0), 60.0), ((1040.3, 1968.1, 48.0), 95.0), ((900.0, 1900.0, 30.0),
     150.0), ((1040.0, 1968.0, 1.0), 60.0), ((1040.0, 1968.0, 20.0), "exact")],
)  # fmt: skip
def test_out_of_range_on_flat_ground_is_the_sensors(uav, max_range) -> None:
    """out_of_range_flat marks exactly the cells whose target Sensor.in_view rejects: a UAV
    over the grid, one beyond its corner, one below the targets (all out), and a range
    equal to one cell's own squared distance (inclusive: in view)."""
    rows, cols, zt = 41, 133, 1.5  # not whole words of 64
    x = 1000.0 + 0.7 * np.arange(cols) + 0.35
    y = 2000.0 - 0.7 * np.arange(rows) - 0.35
    uav = np.asarray(uav)
    gx, gy = np.meshgrid(x, y)
    targets = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, zt)])
    if max_range == "exact":
        dx, dy, dz = uav - targets[1234]
        r2 = float(dx * dx + dy * dy + dz * dz)
    else:
        r2 = Sensor(max_range_m=max_range).range_squared
        want = Sensor(max_range_m=max_range).in_view(uav, targets)
        np.testing.assert_array_equal(want, in_range_by_numpy(uav, targets, r2))
    want = in_range_by_numpy(uav, targets, r2).reshape(rows, cols)
    words = -(-cols // 64)
    unseen = np.zeros((rows, words), dtype=np.uint64)
    settled = bit_rows(np.zeros((rows, cols), bool))
    cells_k.out_of_range_flat(unseen, settled, x, y, zt, *uav, r2)
    np.testing.assert_array_equal(unpack(unseen, cols), ~want)
    np.testing.assert_array_equal(settled, unseen)
    assert unseen[:, -1].max() >> np.uint64(cols % 64) == 0  # nothing beyond the last column
    if max_range == "exact":
        assert want.ravel()[1234]  # the boundary itself is in range


@pytest.mark.parametrize("n_uavs", [1, 2, 3])
@pytest.mark.parametrize("fraction", [True, False])
def test_settle_words_settles_as_settle(n_uavs: int, fraction: bool) -> None:
    """Random shadow bits over several waypoints: the same losses (bit-sliced counters read
    back by add_counts) and the same rays as the per-cell settle, untrusted positions too."""
    rng = np.random.default_rng(10 * n_uavs + fraction)
    rows, cols = 11, 150
    words = -(-cols // 64)
    kind = rng.choice(np.array([0, 1, 2], dtype=np.uint8), (rows, cols), p=[0.2, 0.65, 0.15])
    valid, near = kind > 0, kind == 2
    n_steps = 13
    planes = np.zeros((int(n_steps * n_uavs).bit_length(), rows, words), dtype=np.uint64)
    lost_ref = np.zeros(rows * cols, dtype=np.int64)
    lo, hi = np.zeros(rows, dtype=np.int64), np.full(rows, cols - 1, dtype=np.int64)
    cap = n_uavs * rows * cols
    for step in range(n_steps):
        maybe = rng.random((n_uavs, rows, cols)) < 0.5
        sure = maybe & (rng.random((n_uavs, rows, cols)) < 0.6)  # P- within P+
        unseen = rng.random((n_uavs, rows, cols)) < 0.15
        trusted = rng.random(n_uavs) < 0.85 if step % 4 else np.ones(n_uavs, bool)
        bits = (maybe * kern.MAYBE | sure * kern.SURE | unseen * kern.UNSEEN).astype(np.uint8)
        cell_r, uav_r = np.empty(cap, np.int64), np.empty(cap, np.int64)
        n_r = cells_k.settle(bits, lo, hi, valid, near, trusted, fraction, lost_ref, cell_r, uav_r)
        settled = np.stack([bit_rows(sure[i] | unseen[i] | ~valid) for i in range(n_uavs)])
        m_words = np.stack([bit_rows(maybe[i]) for i in range(n_uavs)])
        u_words = np.stack([bit_rows(unseen[i]) for i in range(n_uavs)])
        cell_w, uav_w = np.empty(cap, np.int64), np.empty(cap, np.int64)
        n_w = cells_k.settle_words(m_words, settled, u_words, bit_rows(valid), bit_rows(near),
                                   trusted, fraction, planes, cell_w, uav_w, cols)  # fmt: skip
        assert not (m_words.any() or u_words.any())  # cleared for the next waypoint
        np.testing.assert_array_equal(settled, np.broadcast_to(~bit_rows(valid), settled.shape))
        got = sorted(zip(cell_w[:n_w].tolist(), uav_w[:n_w].tolist(), strict=True))
        assert got == sorted(zip(cell_r[:n_r].tolist(), uav_r[:n_r].tolist(), strict=True))
    lost = np.zeros(rows * cols, dtype=np.int64)
    cells_k.add_counts(planes, cols, lost)
    np.testing.assert_array_equal(lost, lost_ref)
    assert lost.max() > 1


def dense_tall_city(seed: int = 0) -> World:
    """A generated dense city around the local origin: a street grid rotated by 17 degrees,
    blocks 20-34 m on a side between streets 5-9 m wide, each block two lots 0.8 m apart
    (one in four an L-shape, one in twenty with a courtyard), 10-40 m tall, one lot in five
    a tower of 90-160 m (taller than the 80 m orbit)."""
    rng = np.random.default_rng(seed)
    polys, heights = [], []
    y = -150.0
    while y < 150.0:
        depth = rng.uniform(20, 34)
        x = -150.0
        while x < 150.0:
            width = rng.uniform(20, 34)
            for left in (x, x + width / 2):
                x1, y1 = left + width / 2 - 0.8, y + depth - 0.8
                lot = shapely.box(left, y, x1, y1)
                u = rng.random()
                if u < 0.25:  # L-shape: the upper right quarter cut away
                    lot = lot.difference(shapely.box((left + x1) / 2, (y + y1) / 2, x1, y1))
                elif u < 0.3:  # courtyard
                    lot = lot.difference(shapely.box(left + 3, y + 3, x1 - 3, y1 - 3))
                polys.append(lot)
                heights.append(rng.uniform(90, 160) if rng.random() < 0.2 else rng.uniform(10, 40))
            x += width + rng.uniform(5, 9)
        y += depth + rng.uniform(5, 9)
    geoms = [shapely.affinity.translate(shapely.affinity.rotate(p, 17, origin=(0, 0)), E0, N0)
             for p in polys]  # fmt: skip
    gdf = gpd.GeoDataFrame({"height_m": heights}, geometry=geoms, crs=DEFAULT_CRS)
    return World.from_geodataframe(gdf, coverage=whole_map())


@pytest.fixture(scope="module")
def dense_world() -> World:
    return dense_tall_city()


@pytest.mark.parametrize(
    ("n_uavs", "max_range", "mode"),
    [(1, None, "fraction"), (2, None, "fraction"), (2, 140.0, "fraction"), (3, 120.0, "count")],
)
def test_dense_tall_city_equals_the_rays(dense_world, n_uavs, max_range, mode) -> None:
    """Towers taller than the UAV (their shadows reach the map edge) over 5-9 m streets,
    L-shapes and courtyards; one to three UAVs, sensor ranges that cut the map."""
    world = dense_world
    tall = world.buildings["top_m"] > 80.0
    assert tall.sum() >= 10 and len(world.buildings) > 150
    orbit = dict(
        centre_xy=(E0 + 3.0, N0 - 4.0), radius_m=75.0, altitude_m=80.0, n_theta=6,
        area=(E0 - 120.3, N0 - 120.3, E0 + 120.3, N0 + 120.3), resolution_m=1.0,
        phases_rad=tuple(np.arange(n_uavs) * 2 * np.pi / n_uavs), mode=mode,
        sensor=Sensor(max_range_m=max_range),
    )  # fmt: skip
    info = {}
    fast, _ = orbit_map(world, info=info, **orbit)
    slow, _ = orbit_map(world, method="rays", **orbit)
    assert info["method"] == "shadows"
    np.testing.assert_array_equal(np.isnan(fast), np.isnan(slow))
    differ = int((~((fast == slow) | np.isnan(slow))).sum())
    assert differ == 0, f"{differ} cells differ from the rays"
    trusted = n_uavs * 6 - info["fallback_positions"]
    assert trusted >= n_uavs * 3  # the shadows decided most positions, not the fallback
    assert info["rays"] < 0.2 * info["pairs"]
    if n_uavs == 1:  # the towers above the UAV hide whole streets at some waypoints
        assert 0.0 < np.nanmean(fast) < 0.8
