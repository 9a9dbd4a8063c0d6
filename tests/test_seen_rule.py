"""SeenRule / TargetSight: the split sensor-and-coverage rule equals the direct tests."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from conftest import DEFAULT_ORIGIN, box_world

from geotrack.seen_rule import SeenRule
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
