"""The cost of knowing where the map is known: unknown lines of sight against the ray cast.

On paper-like random box cities (:func:`geotrack.experiments.scenarios.random_scenario`),
for the 72 waypoints x 1000 samples of the centred orbit (the planner's unit of
work), median times in this process of:

- ``World.visibility`` (the Embree ray cast of the 72,000 segments);
- ``World.unknown_pairs`` with a convex coverage (the scenario's square: two
  point-in-polygon tests, the end points decide);
- ``World.unknown_pairs`` with a non-convex coverage (the same square with a
  40 m wide notch cut into it from the east, 20 m inside the orbit, so that
  no disc test settles it: the walls scene is ray cast, one Embree call);
- ``ExactLos.evaluate`` with ``unknown="blocked"`` against ``"open"``.

Run: ``.venv/bin/python benchmarks/bench_coverage.py [--scenarios 10] [--repeats 15]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import shapely

from geotrack.experiments.scenarios import random_scenario
from geotrack.los.costs import ExactLos
from geotrack.los.samples import sample_target
from geotrack.world import World


def median_ms(fn, repeats: int) -> float:
    """Median wall time (ms) of ``fn()`` after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def one_scenario(index: int, repeats: int) -> dict[str, float]:
    sc = random_scenario(0, index)
    cfg = sc.config.replace(n_ground=1000, n_theta=72)
    convex = sc.world()
    tx, ty = (float(v) for v in sc.target_xy)
    notch = shapely.box(tx + cfg.radius_m - 20.0, ty - 20.0, tx + 10_000.0, ty + 20.0)
    notched = World.from_geodataframe(
        sc.buildings, sc.terrain, crs=sc.crs, coverage=sc.coverage.difference(notch)
    )
    samples = sample_target(convex, sc.target_xy, cfg, np.random.default_rng(0))
    theta = 2 * np.pi * np.arange(72) / 72
    uav = np.column_stack(
        [tx + cfg.radius_m * np.cos(theta), ty + cfg.radius_m * np.sin(theta),
         np.full(72, cfg.altitude_m)]
    )  # fmt: skip
    blocked = ExactLos(convex, samples, cfg.sensor, "blocked")
    open_ = ExactLos(convex, samples, cfg.sensor, "open")
    return {
        "visibility": median_ms(lambda: convex.visibility(samples.xyz, uav), repeats),
        "unknown_convex": median_ms(lambda: convex.unknown_pairs(uav, samples.xyz), repeats),
        "unknown_walls": median_ms(lambda: notched.unknown_pairs(uav, samples.xyz), repeats),
        "evaluate_blocked": median_ms(lambda: blocked.evaluate(uav), repeats),
        "evaluate_open": median_ms(lambda: open_.evaluate(uav), repeats),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    rows = [one_scenario(i, args.repeats) for i in range(args.scenarios)]
    med = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
    print(f"{args.scenarios} scenarios, 72 x 1000 segments; median ms")
    for k, v in med.items():
        print(f"  {k:<18} {v:8.3f}")
    for k in ("unknown_convex", "unknown_walls"):
        ratio = np.median([r[k] / r["visibility"] for r in rows])
        print(f"  {k} / visibility: {ratio:.3f}")
    ratio = np.median([r["evaluate_blocked"] / r["evaluate_open"] for r in rows])
    print(f"  evaluate blocked / open: {ratio:.3f}")


if __name__ == "__main__":
    main()
