"""Shadow maps over terrain: the conservative tests they rely on, checked against Embree.

The ray map (``method="rays"``) is the referee; here also the individual
shortcuts: the terrain test by blocks (never calls a segment clear that
Embree finds blocked), the ground under a building counted as solid (a
target below the base is surely shadowed only when the DEM really fills the
column), the table lookup of two UAVs (the same decisions as
:func:`~geotrack.maps._shadows.cell_kernels.settle`), and the settled-cell bit rows.
"""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
import shapely
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, orbit_map, whole_map
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from geotrack.io.terrain import Terrain
from geotrack.maps._shadows import cell_kernels as cells_k
from geotrack.maps._shadows import kernels as kern
from geotrack.maps._shadows.geometry import bit_rows, terrain_fills_columns
from geotrack.maps._shadows.prisms import PRISM_VERTICES, building_prisms, convex_pieces
from geotrack.maps._shadows.terrain import TerrainBounds
from geotrack.world import World

E0, N0 = DEFAULT_ORIGIN


def hill(size_m: float = 400.0, step: float = 5.0, seed: int = 0, hole: bool = False) -> Terrain:
    """A tilted, bumpy DEM around the local origin (relief of tens of metres)."""
    x = E0 + np.arange(-size_m, size_m + step, step)
    y = N0 + np.arange(-size_m, size_m + step, step)
    gx, gy = np.meshgrid(x - E0, y - N0)
    rng = np.random.default_rng(seed)
    z = 100.0 + 0.08 * gx - 0.05 * gy + 6.0 * np.sin(gx / 37.0) * np.cos(gy / 23.0)
    z += rng.normal(0.0, 0.3, z.shape)
    if hole:
        z[len(y) // 2 + 3, len(x) // 2 - 4] = np.nan  # one no-data node under the map
    return Terrain(x, y, z, DEFAULT_CRS)


def world_on(terrain: Terrain, polygons, heights, **columns) -> World:
    """The buildings on the terrain, in surroundings known to be empty (the whole map)."""
    geoms = [shapely.affinity.translate(p, E0, N0) for p in polygons]
    gdf = gpd.GeoDataFrame({"height_m": heights, **columns}, geometry=geoms, crs=DEFAULT_CRS)
    return World.from_geodataframe(gdf, terrain, coverage=whole_map())


def both(world: World, **kwargs):
    info = {}
    fast, _ = orbit_map(world, info=info, **kwargs)
    slow, _ = orbit_map(world, method="rays", **kwargs)
    assert info["method"] == "shadows"
    np.testing.assert_array_equal(np.isnan(fast), np.isnan(slow))
    differ = int((~((fast == slow) | np.isnan(slow))).sum())
    assert differ == 0, f"{differ} cells differ from the rays"
    return fast, info


# An L-shape and a courtyard block (concave: wedges), boxes (convex: prisms).
L_SHAPE = shapely.Polygon([(-60, -10), (-30, -10), (-30, 0), (-45, 0), (-45, 25), (-60, 25)])
COURTYARD = shapely.box(20, 20, 60, 60).difference(shapely.box(32, 32, 48, 48))
BOXES = [shapely.box(-20, -60, 5, -40), shapely.box(40, -50, 52, -20), shapely.box(-5, 30, 8, 44)]


def test_columns_are_filled_only_under_buildings_standing_on_the_ground() -> None:
    terrain = hill()
    world = world_on(terrain, [BOXES[0], BOXES[1], BOXES[2]], [20.0, 20.0, 20.0],
                     min_height_m=[0.0, 4.0, 0.0])  # fmt: skip
    world.buildings.loc[2, "base_m"] += 0.5  # a base above the lowest ground under it
    assert terrain_fills_columns(world).tolist() == [True, False, False]
    flat = World.from_geodataframe(world.buildings[["height_m", "geometry"]].copy())
    assert not terrain_fills_columns(flat).any()


def test_targets_below_a_base_on_a_slope_are_surely_shadowed() -> None:
    """A tall box on a slope facing away from a low UAV: its shadow runs downhill, below its
    base. With the DEM complete the shadow settles those cells (few rays); with one
    no-data node under the map it may not, and every one of them is a ray. Both maps are
    the ray map."""
    polys = [shapely.box(-10, -10, 10, 10)]
    kwargs = dict(
        centre_xy=(E0 - 120.0, N0 + 80.0), radius_m=0.0, n_theta=1, altitude_m=125.0,
        area=(E0 - 150, N0 - 150, E0 + 150, N0 + 150), resolution_m=2.0,
    )  # fmt: skip
    _, solid = both(world_on(hill(), polys, [40.0]), **kwargs)
    _, holed = both(world_on(hill(hole=True), polys, [40.0]), **kwargs)
    assert holed["rays"] > solid["rays"] + 100


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    agl=st.sampled_from([45.0, 70.0, 110.0]),
    radius=st.floats(0.0, 90.0),
    n_uavs=st.sampled_from([1, 2]),
    res=st.sampled_from([2.0, 3.3]),
)
def test_property_buildings_on_hills_equal_the_rays(seed, agl, radius, n_uavs, res) -> None:
    """Boxes, an L-shape and a courtyard on a bumpy slope, UAVs low over them."""
    rng = np.random.default_rng(seed)
    polys = [shapely.affinity.rotate(p, rng.uniform(0, 90), origin="centroid")
             for p in [L_SHAPE, COURTYARD, *BOXES]]  # fmt: skip
    heights = rng.choice([8.0, 15.0, 30.0, 45.0], len(polys))
    world = world_on(hill(seed=seed), polys, heights)
    ground = float(world.ground_z(E0, N0))
    both(
        world, centre_xy=(E0 + 10.0, N0 - 5.0), radius_m=radius, n_theta=4,
        altitude_m=ground + agl, phases_rad=tuple(np.arange(n_uavs) * np.pi),
        area=(E0 - 120.3, N0 - 120.3, E0 + 120.3, N0 + 120.3), resolution_m=res,
    )  # fmt: skip


@pytest.mark.parametrize("seed", range(3))
def test_terrain_marks_are_the_cell_tests_and_never_miss_a_blocked_segment(seed: int) -> None:
    """Blocks decide their cells only when every cell passes; every unmarked segment is clear
    of the terrain for Embree (a World of the terrain alone)."""
    rng = np.random.default_rng(seed)
    terrain = hill(seed=seed)
    world = World.from_geodataframe(None, terrain)
    rows = cols = 60
    res = 3.0
    x = E0 - 90.0 + res * (np.arange(cols) + 0.5)
    y = N0 + 90.0 - res * (np.arange(rows) + 0.5)
    gx, gy = np.meshgrid(x, y)
    cells = np.flatnonzero(rng.random(rows * cols) < 0.9)
    ground = world.ground_z(gx.ravel()[cells], gy.ravel()[cells])
    zt = ground + rng.choice([0.5, 1.5, 4.0], cells.size)
    xy = np.column_stack([gx.ravel()[cells], gy.ravel()[cells]])
    # UAVs above every target (the test's precondition: trusted positions)
    pos = np.column_stack([E0 + rng.uniform(-80, 80, 6), N0 + rng.uniform(-80, 80, 6),
                           rng.uniform(135.0, 170.0, 6)])  # fmt: skip
    box = np.array([[x[0] - res / 2, y[-1] - res / 2], [x[-1] + res / 2, y[0] + res / 2]])
    bounds = TerrainBounds(world, box, pos, cells, cols, xy, zt, ground, 1e-3, res)
    scratch = bounds.scratch()
    decided = []
    for uav in pos:
        bits = np.zeros((rows, cols), dtype=np.uint8)
        lo, hi = np.full(rows, cols, dtype=np.int64), np.full(rows, -1, dtype=np.int64)
        bounds.mark(uav, bits, kern.TERRAIN, lo, hi, scratch)
        # the same test cell by cell, from the same rectangle maxima
        top, slope = scratch
        i, j = bounds.cell_dem[:, 0], bounds.cell_dem[:, 1]
        z, lift = bounds.cell_val[:, 2], bounds.cell_val[:, 3] - bounds.margin
        r = np.hypot(bounds.cell_val[:, 0] - uav[0], bounds.cell_val[:, 1] - uav[1])
        clear = (top[i, j] + bounds.margin < z) | (
            (lift > 0) & (lift > slope[i, j] * r - (uav[2] - z))
        )
        marked = bits.ravel()[bounds.cell] == kern.TERRAIN
        np.testing.assert_array_equal(marked, ~clear)
        rr, cc = np.divmod(bounds.cell[marked], cols)
        assert (lo[rr] <= cc).all() and (cc <= hi[rr]).all()
        targets = np.column_stack([bounds.cell_val[:, :2], z])
        blocked = world.blocked(targets, np.broadcast_to(uav, targets.shape))
        assert not (blocked & ~marked).any()
        decided.append(clear.mean())
    assert 0.1 < np.mean(decided) < 1.0  # it decides cells, and it is not trivially true


@pytest.mark.parametrize("fraction", [True, False])
def test_pair_table_settles_as_settle(fraction: bool) -> None:
    rng = np.random.default_rng(int(fraction))
    rows, cols = 9, 13
    kind = rng.choice(np.array([0, 1, 2], dtype=np.uint8), (rows, cols), p=[0.2, 0.6, 0.2])
    bits = rng.integers(0, 16, (2, rows, cols)).astype(np.uint8)  # UNSEEN included
    lo, hi = np.zeros(rows, dtype=np.int64), np.full(rows, cols - 1, dtype=np.int64)
    out = []
    for use_table in (True, False):
        b = bits.copy()
        lost = np.zeros(rows * cols, dtype=np.int64)
        cell = np.empty(2 * rows * cols, dtype=np.int64)
        uav = np.empty(2 * rows * cols, dtype=np.int64)
        if use_table:
            n = cells_k.settle_pair(b, lo, hi, kind, cells_k.pair_table(fraction), lost, cell, uav)
        else:
            n = cells_k.settle(
                b, lo, hi, kind > 0, kind == 2, np.ones(2, bool), fraction, lost, cell, uav,
            )  # fmt: skip
        assert not b.any()
        out.append((lost, sorted(zip(cell[:n], uav[:n], strict=True))))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    assert out[0][1] == out[1][1]
    assert out[0][0].any() and out[0][1]


def test_settled_bit_rows_match_the_cells() -> None:
    rng = np.random.default_rng(5)
    mask = rng.random((4, 150)) < 0.3
    settled = bit_rows(mask)
    for r in range(4):
        for c0, c1 in [(0, 149), (3, 3), (60, 70), (63, 64), (0, 63), (100, 149)]:
            want = mask[r, c0 : c1 + 1].all()
            assert kern.all_settled(settled, r, c0, c1) == want
    kern.settle_cells(settled, 2, 10, 130)
    mask[2, 10:131] = True
    np.testing.assert_array_equal(settled, bit_rows(mask))


@pytest.mark.parametrize(
    ("polygon", "handled"),
    [(L_SHAPE, True), (COURTYARD, True), (BOXES[0], True),
     (shapely.Polygon([(0, 0), (30, 0), (30, 30), (20, 30), (20, 10), (10, 10), (10, 30),
                       (0, 30)]), True),
     # a 16-gon: thin triangles whose grown corners would be bevelled (left to the wedges)
     (shapely.Point(0, 0).buffer(10.0, quad_segs=4), False)],
)  # fmt: skip
def test_convex_pieces_tile_the_footprint_and_grow_and_shrink_around_it(polygon, handled):
    pieces = convex_pieces(polygon)
    union = shapely.union_all(pieces)
    assert shapely.symmetric_difference(union, polygon).area < 1e-9 * polygon.area
    assert abs(sum(p.area for p in pieces) - polygon.area) < 1e-9 * polygon.area  # no overlaps
    for p in pieces:
        assert len(p.exterior.coords) - 1 <= PRISM_VERTICES
        assert shapely.convex_hull(p).area - p.area < 1e-9 * p.area
    eta = 0.01
    prisms = building_prisms(np.array([polygon]), np.array([20.0]), np.array([0.0]), eta, eta)
    if not handled:
        assert len(prisms.building) == 0
        return
    assert len(prisms.building) == len(pieces) > 0

    def polys(x, y, start):
        return [shapely.Polygon(np.column_stack([x[a:b], y[a:b]]))
                for a, b in zip(start[:-1], start[1:], strict=True) if b - a >= 3]  # fmt: skip

    grown = shapely.union_all(polys(prisms.plus_x, prisms.plus_y, prisms.plus_start))
    shrunk = shapely.union_all(polys(prisms.minus_x, prisms.minus_y, prisms.minus_start))
    assert grown.contains(polygon.buffer(eta * 0.999, quad_segs=16))
    assert polygon.buffer(-eta * 0.999, quad_segs=16).contains(shrunk)
    assert shrunk.area > polygon.area - eta * 2.5 * (polygon.length + 4 * len(pieces) * 30)
    assert (prisms.plus_top == 20.0 + eta).all() and (prisms.minus_base == eta).all()
