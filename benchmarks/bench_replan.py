"""Benchmark: replan time of ``pursuit`` (and ``horizon``) for 2 UAVs, wall and CPU.

For ``--runs`` target motions of each map (run ``i``: seed ``i``, the maps and
settings of ``bench_tracking.py``: 2 UAVs, 400 m sensor), the loop flies each
strategy of ``--strategies`` over ``--duration`` seconds; every replan is
timed twice: the wall time (``time.perf_counter``, what the loop logs as
``plan_time_s``) and the CPU time of the process (all its threads)
(``time.process_time``: what the replan costs the machine, less disturbed by the
other jobs on a loaded one). The first replan of a mission (its fans, grids and
numba functions loaded from the cache) is reported apart from the others. The
script prints the median, p95 and max of both per map and strategy, and the load
average.

Run: ``.venv/bin/python benchmarks/bench_replan.py [--maps dense,nyc] [--runs 2]
[--duration 120] [--strategies horizon,pursuit]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_tracking import mission_setup  # noqa: E402

from geotrack.closedloop import FixedWing, SimConfig, simulate  # noqa: E402
from geotrack.closedloop import strategies as registry  # noqa: E402
from geotrack.closedloop.setup import default_start, target_motion  # noqa: E402


class Timed:
    """A strategy whose replans are timed (wall and process CPU, s)."""

    def __init__(self, inner: object, log: list) -> None:
        self.inner, self.log = inner, log

    def replan(self, now: object) -> object:
        """The inner strategy's replan, timed."""
        w0, c0 = time.perf_counter(), time.process_time()
        out = self.inner.replan(now)  # type: ignore[attr-defined]
        self.log.append((time.perf_counter() - w0, time.process_time() - c0))
        return out


def times(name: str, strategy: str, runs: int, duration: float) -> np.ndarray:
    """Replan times (replans, 2): wall and CPU (s), first replans of each mission first."""
    _, world, base = mission_setup(name, 400.0)
    network = base.roads
    sim = SimConfig(duration_s=duration, aircraft=FixedWing(base.airspeed_mps))
    factory = registry.REGISTRY[strategy]
    first, rest = [], []
    for i in range(runs):
        log: list = []
        registry.REGISTRY[strategy] = lambda w, c, s, t, log=log: Timed(factory(w, c, s, t), log)
        cfg = base.replace(seed=i)
        track = target_motion(
            world, default_start(world), duration, cfg, np.random.default_rng(i), roads=network
        )
        try:
            simulate(world, track, cfg, sim, (strategy,))
        finally:
            registry.REGISTRY[strategy] = factory
        first.append(log[0])
        rest += log[1:]
    return np.asarray(first), np.asarray(rest)


def main() -> None:
    """Time the replans per map and strategy and print them."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", default="dense,nyc")
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--strategies", default="horizon,pursuit")
    args = ap.parse_args()
    print(f"load {os.getloadavg()[0]:.1f} at the start")
    print("| map | strategy | replans | wall p50 / p95 / max (ms) | CPU p50 / p95 / max (ms) "
          "| first replan wall / CPU (ms, median) |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for name in args.maps.split(","):
        for strategy in args.strategies.split(","):
            first, rest = times(name, strategy, args.runs, args.duration)
            ms = 1000 * rest
            p = [np.percentile(ms[:, k], [50, 95, 100]) for k in (0, 1)]
            f = 1000 * np.median(first, axis=0)
            print(
                f"| {name} | {strategy} | {len(rest)} | "
                + " | ".join(f"{a:.0f} / {b:.0f} / {c:.0f}" for a, b, c in p)
                + f" | {f[0]:.0f} / {f[1]:.0f} |"
            )
    print(f"load {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
