"""SeenRule / TargetSight: the split sensor-and-coverage rule equals the direct tests."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from conftest import DEFAULT_ORIGIN, box_world, in_range_by_numpy

from geotrack.los.seen_rule import SeenRule
from geotrack.maps._shadows import cell_kernels as cells_k
from geotrack.maps._shadows import kernels as kern
from geotrack.maps._shadows.geometry import bit_rows, row_blocks
from geotrack.maps._shadows.wedge_kernels import ROW_BLOCK
from geotrack.sensor import Sensor

OX, OY = DEFAULT_ORIGIN


def local_box(xmin: float, ymin: float, xmax: float, ymax: float) -> shapely.Polygon:
    return shapely.box(OX + xmin, OY + ymin, OX + xmax, OY + ymax)


ELL = shapely.union_all([local_box(-80, -80, 80, 0), local_box(-80, 0, 0, 80)])


@pytest.mark.parametrize("coverage", [local_box(-70, -70, 70, 70), ELL], ids=["box", "ell"])
@pytest.mark.parametrize(
    "sensor",
    [Sensor(), Sensor(max_range_m=90.0), Sensor(min_elevation_deg=40.0, max_elevation_deg=80.0)],
    ids=["unlimited", "range", "elevation"],
)
@pytest.mark.parametrize("unknown", ["blocked", "open"])
def test_target_sight_equals_in_view_and_not_unknown(coverage, sensor, unknown) -> None:
    """For UAVs inside and outside the coverage, near and far from its boundary, ``at``
    gives exactly ``in_view & ~unknown_pairs`` (``open``: ``in_view``) on the known
    targets, and ``known`` is the coverage test of the targets."""
    world = box_world([(10, 10, 30, 40, 35.0)], coverage=coverage)
    rng = np.random.default_rng(5)
    targets = np.column_stack(
        [OX + rng.uniform(-90, 90, 400), OY + rng.uniform(-90, 90, 400), np.full(400, 1.5)]
    )
    theta = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    uavs = np.column_stack([OX + 60 * np.cos(theta), OY + 60 * np.sin(theta), np.full(24, 70.0)])
    uavs = np.vstack([uavs, [[OX - 5.0, OY - 5.0, 70.0]]])  # far from every boundary
    sight = SeenRule(world, sensor, unknown).of(targets)
    covered = world.covered(targets[:, 0], targets[:, 1])
    np.testing.assert_array_equal(sight.known, covered if unknown == "blocked" else True)
    known = targets[sight.known]
    settled = 0
    for uav in uavs:
        ref = sensor.in_view(uav[None, :], known)
        if unknown == "blocked":
            ref &= ~world.unknown_pairs(uav[None, :], known)[0]
        got = sight.at(uav)
        settled += got is None
        np.testing.assert_array_equal(np.ones(len(known), bool) if got is None else got, ref)
    if sensor == Sensor() and (unknown == "open" or coverage.equals(local_box(-70, -70, 70, 70))):
        assert settled > 0  # bounds settle some positions without per-target work


@pytest.mark.parametrize("max_range", [None, 60.0, 95.0, "exact"])
def test_out_of_range_cells_on_the_grid_are_the_sensors(max_range) -> None:
    """cell_kernels.mark_out_of_range marks exactly the cells whose target Sensor.in_view
    rejects: a hilly grid (some targets above the UAV), cells without a target, and (exact)
    a range equal to some cells' own squared distance (inclusive: in view)."""
    rows, cols = 37, 53  # not whole runs of ROW_BLOCK, nor words of 64
    rng = np.random.default_rng(11)
    x = 1000.0 + 2.0 * np.arange(cols) + 1.0
    y = 5000.0 - 2.0 * np.arange(rows) - 1.0
    zt = 30.0 + 25.0 * np.sin(np.arange(rows)[:, None] / 5.0) * np.cos(np.arange(cols) / 7.0)
    zt += rng.uniform(0, 3, zt.shape)
    kind = rng.choice(np.array([0, 1, 2], dtype=np.uint8), zt.shape, p=[0.15, 0.7, 0.15])
    zt[kind == 0] = np.nan
    uav = np.array([1040.3, 4968.1, 48.0])
    gx, gy = np.meshgrid(x, y)
    targets = np.column_stack([gx.ravel(), gy.ravel(), zt.ravel()])
    if max_range == "exact":  # the squared range of one target, as the test computes it
        k = np.flatnonzero(kind.ravel() > 0)[123]
        dx, dy, dz = uav - targets[k]
        r2 = float(dx * dx + dy * dy + dz * dz)
        want = in_range_by_numpy(uav, targets, r2)
        assert want[k]  # inclusive
        assert not in_range_by_numpy(uav, targets, np.nextafter(r2, 0))[k]  # the boundary
    else:
        sensor = Sensor(max_range_m=max_range)
        r2 = sensor.range_squared
        want = in_range_by_numpy(uav, targets, r2)
        np.testing.assert_array_equal(sensor.in_view(uav, targets), want)
    block_min, block_max = row_blocks(zt, ROW_BLOCK)
    bits = np.zeros(zt.shape, dtype=np.uint8)
    settled = bit_rows(kind == 0)
    lo, hi = np.full(rows, cols, dtype=np.int64), np.full(rows, -1, dtype=np.int64)
    n = cells_k.mark_out_of_range(
        bits, settled, lo, hi, kind, x, y, zt, block_min, block_max, *uav, r2
    )
    marked = bits == kern.UNSEEN
    expect = (kind > 0) & ~want.reshape(zt.shape)
    np.testing.assert_array_equal(marked, expect)
    assert n == expect.sum() and 0 < n < (kind > 0).sum()
    np.testing.assert_array_equal(settled, bit_rows((kind == 0) | expect))
    r, c = np.nonzero(expect)
    assert (lo[r] <= c).all() and (c <= hi[r]).all()
