"""Several targets: the assignment planner against the ``split`` baseline, and its plan time.

Cases (each a map, ``K`` targets and ``N`` UAVs):

- the shared real maps (``../shared/data``): ``nyc`` (nyc_union_square.geojson),
  ``berlin`` (berlin_prenzlauer_berg.geojson) and ``capetown`` (the Woodstock DEM,
  terrain only), ``--real`` target sets each: the first target uniform on the
  open ground of the map's coverage shrunk by the orbit's margin
  (:func:`geotrack.world.open_ground.orbit_margin_m` plus 50 m), the others at
  ``U(30, 400)`` m from it in a uniform direction, drawn from seed ``i``;
- ``--scenarios`` random paper-like maps (:func:`geotrack.experiments.scenarios.random_scenario`,
  seed 0) with their own target and ``K - 1`` more
  (:func:`geotrack.experiments.scenarios.scenario_targets`, ``U(30, 400)`` m).

Every case is planned with ``method="global"`` (exact lines of sight, the
joint cost), ``n_ground = 1000``, ``n_theta = 72``, no sensor range limit,
the map's defaults otherwise (orbit radius 150 m at 120 m above the ground on
the real maps; the scenarios' own altitude), ``K = --targets`` targets and
``N = --uavs`` UAVs; the planner's objective is the mean per-target fraction
seen (``--objective``). For each case it prints the planner's and the split
baseline's per-target fractions and objective, the layout chosen, and the
time of :func:`geotrack.planner.fleet.plan_fleet` against the time of the
single-target plan of the same ``N`` UAVs around the first target
(:func:`geotrack.plan`, same config, interleaved in this process), in wall
time and in this process's CPU time (``time.process_time``: all its threads,
not the time other processes took from it, so a ratio that holds on a loaded
machine; the first plan in a World is run once before, untimed, so neither
timed call pays the JIT caches and imports). The summary
gives the paired difference planner - split (mean, Student t 95 % CI,
:func:`geotrack.experiments.stats.paired_difference`), the number of cases where the
planner is below split, and the median and largest time ratios (wall and CPU).

Run: ``.venv/bin/python benchmarks/bench_targets.py [--real 5] [--scenarios 20]
[--targets 2] [--uavs 3] [--objective mean] [--json out.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import shapely

from geotrack import plan
from geotrack.config import PlanConfig
from geotrack.experiments.scenarios import random_scenario, scenario_targets
from geotrack.experiments.stats import paired_difference
from geotrack.planner.fleet import plan_fleet
from geotrack.world import World
from geotrack.world.open_ground import orbit_margin_m

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
REAL = {
    "nyc": {"buildings": SHARED / "nyc_union_square.geojson"},
    "berlin": {"buildings": SHARED / "berlin_prenzlauer_berg.geojson"},
    "capetown": {"dem": SHARED / "capetown_woodstock_dem_utm34s.tif"},
}
DISTANCE_M = (30.0, 400.0)
#: Further margin (m) of the first target from the edge of the map's known area.
EDGE_M = 50.0


def open_point(world: World, area: shapely.Geometry, rng: np.random.Generator) -> np.ndarray | None:
    """A uniform point of ``area`` outside every building and on the DEM, or None."""
    xmin, ymin, xmax, ymax = area.bounds
    for _ in range(2000):
        xy = rng.uniform((xmin, ymin), (xmax, ymax))
        if not area.contains(shapely.Point(*xy)):
            continue
        x, y = xy[:1], xy[1:]
        if world.inside_building(x, y)[0] or not np.isfinite(world.ground_z(x, y)[0]):
            continue
        return xy
    return None


def real_targets(world: World, config: PlanConfig, k: int, seed: int) -> np.ndarray:
    """``k`` targets on a real map (see the module docstring)."""
    rng = np.random.default_rng(seed)
    area = world.coverage.buffer(-(orbit_margin_m(world, config) + EDGE_M))
    first = open_point(world, area, rng)
    if first is None:
        raise RuntimeError("no open ground in the map's coverage")
    out = [first]
    while len(out) < k:
        d, a = rng.uniform(*DISTANCE_M), rng.uniform(0.0, 2.0 * np.pi)
        xy = out[0] + d * np.array([np.cos(a), np.sin(a)])
        x, y = xy[:1], xy[1:]
        on_map = world.covered(*xy) and np.isfinite(world.ground_z(x, y)[0])
        if on_map and not world.inside_building(x, y)[0]:
            if min(np.hypot(*(xy - p)) for p in out) >= DISTANCE_M[0]:
                out.append(xy)
    return np.array(out)


def cases(args: argparse.Namespace):
    """(name, world, targets (K, 2), config) of every case."""
    base = PlanConfig(method="global", n_uavs=args.uavs)
    for name, files in REAL.items():
        if not all(p.is_file() for p in files.values()):
            print(f"# {name}: shared data absent, skipped")
            continue
        world = World.from_files(**{k: str(v) for k, v in files.items()})
        for i in range(args.real):
            yield f"{name}-{i}", world, real_targets(world, base, args.targets, i), base
    for i in range(args.scenarios):
        sc = random_scenario(0, i)
        cfg = sc.config.replace(method="global", n_uavs=args.uavs)
        yield f"scenario-{i}", sc.world(), scenario_targets(sc, args.targets, DISTANCE_M), cfg


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real", type=int, default=5, help="target sets per real map")
    parser.add_argument("--scenarios", type=int, default=20, help="random scenarios")
    parser.add_argument("--targets", type=int, default=2, help="targets K")
    parser.add_argument("--uavs", type=int, default=3, help="UAVs N")
    parser.add_argument("--objective", choices=("mean", "min"), default="mean")
    parser.add_argument("--json", type=Path, help="write every case's figures here")
    args = parser.parse_args()
    print(f"# load average {os.getloadavg()[0]:.1f}; K = {args.targets}, N = {args.uavs}, "
          f"objective {args.objective}")  # fmt: skip
    rows = []
    header = (
        "case         d(m)  planner  split   gain  layout                    fleet s  one s  ratio"
        "  cpu ratio"
    )
    print(header)
    warm = random_scenario(0, 10_000)  # the JIT caches and imports, before any timed call
    plan(warm.world(), warm.target_xy, warm.config.replace(method="global", n_ground=100))
    for name, world, targets, cfg in cases(args):
        t0, c0 = time.perf_counter(), time.process_time()
        single = plan(world, targets[0], cfg)
        t1, c1 = time.perf_counter(), time.process_time()
        fleet = plan_fleet(world, targets, cfg, objective=args.objective)
        t2, c2 = time.perf_counter(), time.process_time()
        spread = float(np.hypot(*(targets[1:] - targets[0]).T).max()) if len(targets) > 1 else 0.0
        row = {
            "case": name,
            "spread_m": spread,
            "planner": fleet.value,
            "split": fleet.split_value,
            "planner_targets": fleet.fractions.tolist(),
            "split_targets": fleet.split_fractions.tolist(),
            "layout": fleet.layout,
            "search": fleet.search,
            "fleet_s": t2 - t1,
            "single_s": t1 - t0,
            "fleet_cpu_s": c2 - c1,
            "single_cpu_s": c1 - c0,
            "single_visibility": single.visibility_optimised,
            "notes": fleet.notes,
        }
        rows.append(row)
        print(
            f"{name:<12} {spread:5.0f}  {row['planner']:.3f}   {row['split']:.3f}  "
            f"{row['planner'] - row['split']:+.3f}  {fleet.layout:<24} {row['fleet_s']:7.2f} "
            f"{row['single_s']:6.2f}  {row['fleet_s'] / row['single_s']:5.2f}"
            f"  {row['fleet_cpu_s'] / row['single_cpu_s']:9.2f}",
            flush=True,
        )
    planner = np.array([r["planner"] for r in rows])
    split = np.array([r["split"] for r in rows])
    ratio = np.array([r["fleet_s"] / r["single_s"] for r in rows])
    cpu = np.array([r["fleet_cpu_s"] / r["single_cpu_s"] for r in rows])
    diff = paired_difference(planner, split)
    below = int((planner < split - 1e-12).sum())
    print(
        f"\n{len(rows)} cases: planner {planner.mean():.3f}, split {split.mean():.3f}; "
        f"planner - split {diff.mean:+.3f} (95 % CI {diff.low:+.3f} .. {diff.high:+.3f}); "
        f"smallest gain {(planner - split).min():+.3f}; below split in {below} case(s)\n"
        f"time fleet / single-target plan: median {np.median(ratio):.2f}, "
        f"largest {ratio.max():.2f} (cases above 3: {int((ratio > 3).sum())}); CPU time: median "
        f"{np.median(cpu):.2f}, largest {cpu.max():.2f} (above 3: {int((cpu > 3).sum())}); "
        f"load average now {os.getloadavg()[0]:.1f}"
    )
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": rows, "difference": diff.to_dict()}, indent=1))


if __name__ == "__main__":
    main()
