"""The one seen rule (SeenRule): its pairs, segments and grid forms against independent
references (slab test of boxes, range and elevation by hand, shapely) and each other."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from conftest import DEFAULT_ORIGIN, box_world, in_range_by_numpy, known_by_shapely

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


# ---------------------------------------------------------------- the rule against references

BOXES = [(10, 10, 30, 40, 35.0), (-50, -20, -35, 25, 60.0), (-10, -60, 40, -48, 20.0)]
SENSORS = [
    Sensor(),
    Sensor(max_range_m=95.0),
    Sensor(min_elevation_deg=35.0, max_elevation_deg=75.0),
    Sensor(max_range_m=110.0, min_elevation_deg=20.0, max_elevation_deg=88.0),
]
SENSOR_IDS = ["unlimited", "range", "elevation", "both"]


def box_hits(a: np.ndarray, b: np.ndarray, grow_m: float) -> np.ndarray:
    """Whether the open segments ``a[i] -> b[i]`` ((N, 3)) meet a box of :data:`BOXES` (on
    the plane z = 0) grown by ``grow_m`` on every side (negative: shrunk): the slab test in
    numpy, an independent reference for the ray cast."""
    hit = np.zeros(len(a), dtype=bool)
    d = b - a
    for xmin, ymin, xmax, ymax, h in BOXES:
        lo = np.array([OX + xmin, OY + ymin, 0.0]) - grow_m
        hi = np.array([OX + xmax, OY + ymax, h]) + grow_m
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - a) / d, (hi - a) / d
        t_in = np.minimum(t1, t2).max(axis=1)
        t_out = np.maximum(t1, t2).min(axis=1)
        hit |= (t_in < t_out) & (t_out > 0.0) & (t_in < 1.0)
    return hit


def in_view_by_hand(sensor: Sensor, uav: np.ndarray, target: np.ndarray) -> tuple:
    """The sensor's limits written out (slant range, elevation in degrees), and whether a
    pair is within 1e-6 of a limit (not decided by the reference)."""
    d = uav - target
    h = np.hypot(d[..., 0], d[..., 1])
    slant = np.sqrt(h * h + d[..., 2] ** 2)
    elevation = np.degrees(np.arctan2(d[..., 2], h))
    limit = np.inf if sensor.max_range_m is None else sensor.max_range_m
    ok = (slant <= limit) & (elevation >= sensor.min_elevation_deg)
    ok &= elevation <= sensor.max_elevation_deg
    near = np.abs(slant - limit) < 1e-6
    for edge in (sensor.min_elevation_deg, sensor.max_elevation_deg):
        near |= np.abs(elevation - edge) < 1e-6
    return ok, near


def scene_points(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """20 UAV positions (inside and outside the coverages, 40-120 m up) and 150 targets
    1.5 m above open ground around the boxes."""
    rng = np.random.default_rng(seed)
    uav = np.column_stack(
        [OX + rng.uniform(-100, 100, 20), OY + rng.uniform(-100, 100, 20), rng.uniform(40, 120, 20)]
    )
    targets = np.column_stack(
        [OX + rng.uniform(-90, 90, 600), OY + rng.uniform(-90, 90, 600), np.full(600, 1.5)]
    )
    inside = box_hits(targets, targets + [0.0, 0.0, 1e-9], 0.5)  # targets in or near a box
    return uav, targets[~inside][:150]


@pytest.mark.parametrize("coverage", [local_box(-70, -70, 70, 70), ELL], ids=["box", "ell"])
@pytest.mark.parametrize("sensor", SENSORS, ids=SENSOR_IDS)
@pytest.mark.parametrize("unknown", ["blocked", "open"])
def test_the_rule_is_clear_and_in_view_and_known_by_brute_force(coverage, sensor, unknown):
    """Every form of the rule (pairs, segments, their probability) equals the slab test
    of the boxes, the range and elevation written out and shapely's coverage test, on
    every pair the references decide (none within 1 mm of a box or 1e-6 of a limit)."""
    world = box_world(BOXES, coverage=coverage)
    uav, targets = scene_points(3)
    a = np.repeat(uav, len(targets), axis=0)
    b = np.tile(targets, (len(uav), 1))
    surely = box_hits(b, a, -1e-3)
    maybe = box_hits(b, a, 1e-3)
    view, near = in_view_by_hand(sensor, a, b)
    known = known_by_shapely(coverage, a, b)
    want = ~maybe & view & (known | (unknown == "open"))
    decided = (surely == maybe) & ~near
    assert decided.mean() > 0.99
    assert want[decided].any() and not want[decided].all()
    rule = SeenRule(world, sensor, unknown)
    pairs = rule.pairs(uav, targets)
    assert pairs.seen.dtype == bool and pairs.seen.flags.c_contiguous
    np.testing.assert_array_equal(pairs.seen.ravel()[decided], want[decided])
    np.testing.assert_array_equal(pairs.unknown.ravel(), ~known)
    np.testing.assert_array_equal(pairs.not_seen, ~pairs.seen)
    segments = rule.seen(uav[:, None, :], targets[None])
    np.testing.assert_array_equal(segments.ravel()[decided], want[decided])
    np.testing.assert_array_equal(rule.probability(a, b)[decided], want[decided].astype(float))


@pytest.mark.parametrize("coverage", [local_box(-70, -70, 70, 70), ELL], ids=["box", "ell"])
@pytest.mark.parametrize("sensor", SENSORS, ids=SENSOR_IDS)
@pytest.mark.parametrize("unknown", ["blocked", "open"])
def test_pairs_segments_and_grid_forms_agree_on_every_pair(coverage, sensor, unknown):
    """The three forms give the same answer for every pair, bit for bit: pairs ==
    segments (broadcast) == probability > 0, and the grid form's limits (``known``, then
    ``at`` per UAV position) with the World's ray cast == pairs."""
    world = box_world(BOXES, coverage=coverage)
    uav, targets = scene_points(8)
    rule = SeenRule(world, sensor, unknown)
    pairs = rule.pairs(uav, targets).seen
    np.testing.assert_array_equal(rule.seen(uav[:, None, :], targets[None]), pairs)
    np.testing.assert_array_equal(rule.probability(uav[:, None, :], targets[None]) > 0, pairs)
    sight = rule.of(targets)
    assert not pairs[:, ~sight.known].any()  # a target outside the coverage is never seen
    clear = world.visibility(sight.targets, uav).T
    for k, u in enumerate(uav):
        limits = sight.at(u)
        grid = clear[k] if limits is None else clear[k] & limits
        np.testing.assert_array_equal(grid, pairs[k, sight.known])
    # the limits alone: every line clear
    limits_only = rule.pairs(uav, targets, np.ones(pairs.shape, dtype=bool)).seen
    for k, u in enumerate(uav):
        limits = sight.at(u)
        np.testing.assert_array_equal(
            True if limits is None else limits, limits_only[k, sight.known]
        )


def test_a_rule_without_a_world_applies_the_sensor_to_the_callers_lines():
    """ApproxLos' case: the caller's clear lines (bool or probabilities), the sensor's
    limits by hand, every line known; the segment forms need a World."""
    sensor = Sensor(max_range_m=100.0, max_elevation_deg=80.0)
    uav, targets = scene_points(4)
    rng = np.random.default_rng(9)
    clear = rng.random((len(uav), len(targets))) < 0.7
    given = clear.copy()
    view, near = in_view_by_hand(sensor, uav[:, None], targets[None])
    assert not near.any() and 0 < view.mean() < 1
    sight = SeenRule(None, sensor).pairs(uav, targets, clear)
    assert sight.unknown is None
    np.testing.assert_array_equal(sight.seen, given & view)
    np.testing.assert_array_equal(clear, given)  # the caller's array is left as it was
    p = np.where(given, 0.25, 0.0)
    sight = SeenRule(None, sensor).pairs(uav, targets, p)
    np.testing.assert_array_equal(sight.seen, np.where(view, p, 0.0))
    np.testing.assert_array_equal(sight.not_seen, 1.0 - np.where(view, p, 0.0))
    with pytest.raises(ValueError, match="no World"):
        SeenRule(None, sensor).seen(uav, targets[: len(uav)])


def test_a_wall_hides_a_target_by_hand_geometry():
    """A 60 m wall at x = 40..42 m, y = -50..50 m, the target at the origin 1.5 m up: the
    line to a UAV 100 m east and 100 m higher crosses x = 40 m at 41.5 m, below the top
    (hidden); the line to one 150 m further north crosses it at y = 60 m, beyond the
    wall's end (seen); the UAV straight above is seen. With a 130 m range the second
    (sqrt(100² + 150² + 100²) = 206 m away) is out of view."""
    world = box_world([(40, -50, 42, 50, 60.0)])
    target = np.array([OX, OY, 1.5])
    uavs = target + np.array([[100.0, 0.0, 100.0], [100.0, 150.0, 100.0], [0.0, 0.0, 100.0]])
    rule = SeenRule(world)
    assert rule.seen(uavs, target).tolist() == [False, True, True]
    assert rule.pairs(uavs, target[None]).seen[:, 0].tolist() == [False, True, True]
    far = SeenRule(world, Sensor(max_range_m=130.0))
    assert far.seen(uavs, target).tolist() == [False, False, True]
    assert far.probability(uavs, target).tolist() == [0.0, 0.0, 1.0]
