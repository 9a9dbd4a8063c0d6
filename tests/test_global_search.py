"""The global search's pattern searches in lock step end where each would alone."""

from __future__ import annotations

import numpy as np
from test_horizons import _city, _ground_points

from geotrack.config import PlanConfig
from geotrack.los.costs import ExactLos
from geotrack.los.samples import TargetSamples
from geotrack.planner.problem import OrbitProblem
from geotrack.planner.search import pattern_searches
from geotrack.sensor import Sensor


def test_lock_step_equals_one_by_one() -> None:
    """Three starts (two UAVs, free radius): the lock-step searches stop at the same orbits,
    to the bit, as the same searches run one by one on fresh problems."""
    world = _city(True)
    target = np.array([500_200.0, 4_500_200.0])
    pts = _ground_points(world, 60, np.random.default_rng(4))
    samples = TargetSamples(pts, np.full(len(pts), 1.0 / len(pts)), "uniform")
    cfg = PlanConfig(
        n_uavs=2,
        radius_m=90.0,
        radius_range_m=(70.0, 110.0),
        turn_radius_m=60.0,
        altitude_m=80.0,
        sensor=Sensor(max_range_m=250.0),
        clearance_m=5.0,
    )
    altitude = float(world.ground_z(target[:1], target[1:])[0]) + cfg.altitude_m
    starts = [(target + d, 90.0, altitude) for d in ([0.0, 0.0], [30.0, -10.0], [-25.0, 20.0])]

    def problem() -> tuple[OrbitProblem, ExactLos]:
        los = ExactLos(world, samples, cfg.sensor, cfg.unknown, reach_m=300.0)
        return OrbitProblem(world, cfg, target, altitude, 0), los

    prob, los = problem()
    together = pattern_searches(prob, los, starts, 20.0, "joint", 2)
    alone = []
    for start in starts:
        p, m = problem()
        alone += pattern_searches(p, m, [start], 20.0, "joint", 2)
    for (c1, r1, h1), (c2, r2, h2) in zip(together, alone, strict=True):
        assert np.array_equal(c1, c2) and r1 == r2 and h1 == h2
    assert any(not np.array_equal(c, s[0]) for (c, _, _), s in zip(together, starts, strict=True))
