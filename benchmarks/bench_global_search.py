"""Benchmark: the global search of issue 27 against the one before it, paired, in one process.

The closed loop's ``global`` strategy flies the paired evaluation's mission (run ``i``:
seed ``i``, the free walk from the map's default start, 2 UAVs, sensor range 400 m,
``--duration`` s, a replan every 5 s; :func:`bench_replans.fly`) twice per run, in this
process, the two in alternating order: with the search now (pattern steps down to
:data:`geotrack.planner.search.MIN_STEP_M`) and with the search before (steps down to
2 m); both take the paper's step 1 on every sample as a start and a finalist. It prints per map
the fraction of time seen of both, their paired difference (now - before) with its 95 %
CI (:func:`geotrack.experiments.stats.paired_difference`), the CPU time of a replan
(median, p95; process CPU, every thread) and the ratio now / before of the medians and
of the missions' CPU (mission-seconds per CPU-second of both).

``--scenarios N`` compares the static plans instead, on ``bench_plan.py``'s scenarios
(``random_scenario(0, i)``, i < N, n_ground 1000, n_theta 72, exact lines of sight): the
global plans of 1 and 2 UAVs, now and before (alternating), their mean joint cost
optimised (m; eq. 11 for one UAV), its improvement on the centred orbit's as
``bench_plan.py`` reports it, the paired difference of the visibility (now - before, 95 %
CI), the ratio of the plans' CPU times, and in how many scenarios the global plan's joint
cost is above that of the ``paper`` method's plan (its step 1 on every sample).

Run: ``.venv/bin/python benchmarks/bench_global_search.py [--maps demo,canyon]
[--runs 10] [--duration 120] [--scenarios N]``
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from geotrack.experiments.scenarios import random_scenario
from geotrack.experiments.stats import paired_difference
from geotrack.planner import plan, search
from geotrack.world.horizons import height_grid

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_replans import fly, world_of  # noqa: E402

#: The pattern searches' last step before issue 27 (m).
MIN_STEP_BEFORE_M = 2.0


@contextlib.contextmanager
def search_before() -> Iterator[None]:
    """The global search before issue 27: the pattern searches down to 2 m steps."""
    saved = search.MIN_STEP_M
    search.MIN_STEP_M = MIN_STEP_BEFORE_M
    try:
        yield
    finally:
        search.MIN_STEP_M = saved


def static_plans(n_scenarios: int) -> None:
    """The global plans of ``bench_plan.py``'s first scenarios, now and before (docstring)."""
    got: dict[tuple[str, int], list[tuple[float, float, float, float]]] = {}
    for i in range(n_scenarios):
        sc = random_scenario(0, i)
        world = sc.world()
        cfg = sc.config.replace(n_ground=1000, n_theta=72, los="exact", method="global")
        for n in (1, 2):
            for label in ("now", "before") if i % 2 == 0 else ("before", "now"):
                ctx = search_before() if label == "before" else contextlib.nullcontext()
                with ctx:
                    c0 = time.process_time()
                    p = plan(world, sc.target_xy, cfg.replace(n_uavs=n))
                    cpu = time.process_time() - c0
                joint = p.extra["cost_joint"]
                row = (joint["initial"], joint["optimised"], p.visibility_optimised, cpu)
                got.setdefault((label, n), []).append(row)
            paper = plan(world, sc.target_xy, cfg.replace(n_uavs=n, method="paper"))
            got.setdefault(("paper", n), []).append((paper.extra["cost_joint"]["optimised"],))
    print(f"\n{n_scenarios} scenarios of bench_plan.py, load {os.getloadavg()}")
    print("| UAVs | search | joint cost optimised (mean, m) | improvement | CPU p50 (ms) |")
    print("|---|---|---|---|---|")
    for n in (1, 2):
        for label in ("now", "before"):
            a = np.array(got[(label, n)])
            better = 100 * (1 - a[:, 1].mean() / a[:, 0].mean())
            print(f"| {n} | {label} | {a[:, 1].mean():.2f} | {better:.2f} % | "
                  f"{1000 * np.median(a[:, 3]):.0f} |")  # fmt: skip
        now, before = np.array(got[("now", n)]), np.array(got[("before", n)])
        d = paired_difference(now[:, 2], before[:, 2])
        worse = int(np.sum(now[:, 1] > before[:, 1] + 1e-9))
        paper = np.array(got[("paper", n)])[:, 0]
        above = now[:, 1] - paper
        print(f"{n} UAV(s): joint cost above the paper method's plan in "
              f"{int(np.sum(above > 1e-9))} (now, by at most {max(above.max(), 0.0):.2f} m) and "
              f"{int(np.sum(before[:, 1] > paper + 1e-9))} (before) of {n_scenarios}")  # fmt: skip
        print(f"{n} UAV(s): visibility now - before {d.mean:+.5f}, 95 % CI [{d.low:+.5f}, "
              f"{d.high:+.5f}]; cost worse in {worse} of {n_scenarios}; CPU now / before "
              f"(medians) {np.median(now[:, 3]) / np.median(before[:, 3]):.3f}")  # fmt: skip


def main() -> None:
    """Run the benchmark and print one table per map (or the static plans')."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", default="demo,canyon")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--scenarios", type=int, default=0, help="static plans instead")
    args = ap.parse_args()
    print(f"load average at the start: {os.getloadavg()}", flush=True)
    if args.scenarios:
        static_plans(args.scenarios)
        print(f"load average at the end: {os.getloadavg()}")
        return
    for name in args.maps.split(","):
        world = world_of(name)
        fly(world, "centred", 1, 10.0)  # load the compiled kernels before timing
        height_grid(world)
        got: dict[str, list[dict]] = {"now": [], "before": []}
        for i in range(args.runs):
            for label in ("now", "before") if i % 2 == 0 else ("before", "now"):
                ctx = search_before() if label == "before" else contextlib.nullcontext()
                with ctx:
                    got[label].append(fly(world, "global", 1, args.duration, first=i))
            now, before = (float(got[k][-1]["seen"][0]) for k in ("now", "before"))
            print(f"{name} run {i}: seen now {now:.4f} before {before:.4f}", flush=True)
        seen = {k: np.array([r["seen"][0] for r in v]) for k, v in got.items()}
        cpu = {k: 1000 * np.concatenate([r["cpu"] for r in v]) for k, v in got.items()}
        per_cpu = {k: args.duration * args.runs / sum(args.duration / r["throughput"] for r in v)
                   for k, v in got.items()}  # fmt: skip
        d = paired_difference(seen["now"], seen["before"])
        print(f"\n{name}, {args.runs} runs x {args.duration:g} s, load {os.getloadavg()}")
        print("| search | seen (mean) | replan CPU p50 / p95 (ms) | mission s per CPU s |")
        print("|---|---|---|---|")
        for k in ("now", "before"):
            c = cpu[k]
            print(f"| {k} | {seen[k].mean():.4f} | {np.median(c):.0f} / "
                  f"{np.percentile(c, 95):.0f} | {per_cpu[k]:.1f} |")  # fmt: skip
        print(f"now - before: {d.mean:+.4f}, 95 % CI [{d.low:+.4f}, {d.high:+.4f}]; "
              f"CPU now / before: medians {np.median(cpu['now']) / np.median(cpu['before']):.3f}, "
              f"missions {per_cpu['before'] / per_cpu['now']:.3f}", flush=True)  # fmt: skip
    print(f"load average at the end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
