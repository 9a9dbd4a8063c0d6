"""UAV separation: two UAVs never share a phase, a minimum separation holds.

Step 2 keeps every pair of UAVs at least ``PlanConfig.min_gap_waypoints``
apart (``--min-separation``, default ``360 / (4 n)`` degrees) in both of its
searches; the result is checked against brute force over every separated
shift vector, and through :func:`geotrack.plan` and the mission files.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import shapely
from click.testing import CliRunner
from conftest import DEMO_CITY, DEMO_DEM, sha256_of
from geotrack_cli.main import cli

from geotrack import PlanConfig, World, plan
from geotrack.los.costs import Eq23Cost, JointCost
from geotrack.planner.phases import (
    best_phases,
    descent_phases,
    exhaustive_phases,
    min_gap,
    separated_count,
)

CRS = "EPSG:32633"
ORIGIN = np.array([500_000.0, 4_500_000.0])
K = 12


def circular_gaps_deg(phases_deg: list[float]) -> np.ndarray:
    """Every pairwise circular angle (degrees) between the phases."""
    p = np.asarray(phases_deg, dtype=float)
    d = np.abs(p[:, None] - p[None, :]) % 360.0
    d = np.minimum(d, 360.0 - d)
    return d[np.triu_indices(len(p), 1)]


def brute_force(obj, n: int, k: int, gap: int) -> float:
    """The cheapest cost over every shift vector (0, s1, ..., s_{n-1}) with circular gaps >= gap."""
    rows = np.array(
        [(0, *s) for s in itertools.product(range(k), repeat=n - 1)], dtype=int
    ).reshape(-1, n)
    rows = rows[min_gap(rows, k) >= gap]
    return float(obj.cost(rows).min())


def random_costs(rng: np.random.Generator, k: int) -> list:
    f = np.convolve(rng.random(3 * k), np.ones(3) / 3, "same")[k : 2 * k]
    blocked = rng.random((k, 15)) < rng.uniform(0.3, 0.8)
    return [Eq23Cost(f), JointCost(blocked, np.full(15, 1 / 15))]


def test_separated_count_is_the_number_of_separated_shift_vectors() -> None:
    for n, gap in [(2, 1), (3, 1), (3, 2), (4, 3), (2, 6)]:
        rows = np.array([(0, *s) for s in itertools.product(range(K), repeat=n - 1)])
        distinct_sorted = rows[np.all(np.diff(rows, axis=1) > 0, axis=1)]
        expected = int((min_gap(distinct_sorted, K) >= gap).sum())
        assert separated_count(n, K, gap) == expected


@pytest.mark.parametrize("n", range(1, K + 1))
def test_phases_are_distinct_and_at_least_the_minimum_apart_for_every_n(n: int) -> None:
    gap = PlanConfig(n_uavs=n, n_theta=K).min_gap_waypoints
    rng = np.random.default_rng(n)
    for obj in random_costs(rng, K):
        found = [best_phases(obj, n, rng, gap=gap)[0]]
        if n >= 2:
            found.append(descent_phases(obj, n, np.random.default_rng(0), gap=gap)[0])
        for s in found:
            assert len(set(s.tolist())) == n
            assert min_gap(s[None], K)[0] >= gap
        if 2 <= n <= 4:  # the exhaustive search is the constrained optimum
            _, cost = exhaustive_phases(obj, n, gap)
            assert cost == pytest.approx(brute_force(obj, n, K, gap), abs=1e-9)


def test_a_larger_separation_is_a_hard_constraint() -> None:
    rng = np.random.default_rng(0)
    bites = 0
    for _ in range(40):
        obj = JointCost(rng.random((K, 6)) < 0.5, np.full(6, 1 / 6))
        free, c_free = exhaustive_phases(obj, 3, 1)
        s, c = exhaustive_phases(obj, 3, 3)
        assert min_gap(s[None], K)[0] >= 3 and c >= c_free - 1e-12
        bites += int(min_gap(free[None], K)[0] < 3)
    assert bites > 0  # without it, some optima put two UAVs closer than 3 waypoints


def test_the_descent_never_leaves_the_separated_set() -> None:
    rng = np.random.default_rng(5)
    for n, gap in [(3, 4), (4, 3), (6, 2), (12, 1)]:
        for obj in random_costs(rng, K):
            s, c = descent_phases(obj, n, rng, restarts=4, gap=gap)
            assert min_gap(s[None], K)[0] >= gap
            assert c == pytest.approx(obj.cost(s[None])[0], abs=1e-9)


def test_an_impossible_separation_is_refused() -> None:
    with pytest.raises(ValueError, match="do not fit"):
        exhaustive_phases(Eq23Cost(np.zeros(K)), 5, 3)


@pytest.fixture(scope="module")
def street_world() -> World:
    # two blocks either side of the target: the phases matter
    boxes = [(20, -200, 80, 200), (-80, -200, -20, 200), (-300, -300, -290, -290)]
    geoms = [shapely.affinity.translate(shapely.box(*b), *ORIGIN) for b in boxes]
    gdf = gpd.GeoDataFrame({"height_m": [50.0, 50.0, 5.0]}, geometry=geoms, crs=CRS)
    return World.from_geodataframe(gdf)


@pytest.mark.parametrize("method", ["paper", "global"])
def test_plans_of_every_fleet_size_keep_the_separation(street_world: World, method: str) -> None:
    k = 8
    for n in range(1, k + 1):
        cfg = PlanConfig(n_uavs=n, n_theta=k, n_ground=60, method=method, altitude_m=100.0)
        p = plan(street_world, ORIGIN, cfg)
        phases = p.to_dict()["phases_deg"]
        assert len(phases) == n
        if n > 1:
            assert circular_gaps_deg(phases).min() >= cfg.min_separation - 1e-9
            starts = p.orbit.uav_positions(0.0)[:, :2]  # the mission entry points
            d = np.hypot(*(starts[:, None] - starts[None, :]).transpose(2, 0, 1))
            want = 2 * p.radius_m * math.sin(math.radians(cfg.min_separation) / 2)
            assert d[np.triu_indices(n, 1)].min() >= want - 1e-6


def test_a_user_separation_holds_in_the_plan(street_world: World) -> None:
    cfg = PlanConfig(n_uavs=3, n_theta=36, n_ground=80, min_separation_deg=100.0, altitude_m=100.0)
    phases = plan(street_world, ORIGIN, cfg).to_dict()["phases_deg"]
    assert circular_gaps_deg(phases).min() >= 100.0


def run(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.mark.skipif(not DEMO_CITY.is_file(), reason="no demo data")
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--uavs", "5", "--n-theta", "4"], "--uavs (5) must be <= --n-theta (4)"),
        (["--uavs", "1000"], "--uavs (1000) must be <= --n-theta (72)"),
        (["--uavs", "4", "--min-separation", "100"], "at most 90 degrees fits"),
    ],
)
def test_cli_refuses_fleets_that_do_not_fit(tmp_path: Path, args: list, message: str) -> None:
    before = sha256_of(DEMO_CITY, DEMO_DEM)
    r = run("plan", "--buildings", DEMO_CITY, "--dem", DEMO_DEM, "--target", "-119.05,40.85",
            "--out", tmp_path / "o", *args)  # fmt: skip
    assert r.exit_code == 2, r.output
    assert r.stderr.splitlines() == [f"geotrack: error: {r.stderr.split('error: ', 1)[1].strip()}"]
    assert message in r.stderr
    assert not (tmp_path / "o").exists()
    assert sha256_of(DEMO_CITY, DEMO_DEM) == before


@pytest.mark.skipif(not DEMO_CITY.is_file(), reason="no demo data")
def test_mission_files_of_a_fleet_never_share_an_entry_point(tmp_path: Path) -> None:
    r = run("demo", "--uavs", "6", "--n-theta", "12", "--n-ground", "100", "--loop", "0",
            "--out", tmp_path)  # fmt: skip
    assert r.exit_code == 0, r.output
    entries = []
    for name in ["mission.plan", *(f"mission-uav{i}.plan" for i in range(1, 6))]:
        items = json.loads((tmp_path / name).read_text())["mission"]["items"]
        waypoint = next(i for i in items if i["command"] == 16)  # MAV_CMD_NAV_WAYPOINT
        entries.append(tuple(waypoint["params"][4:6]))
    assert len(set(entries)) == 6
