"""Benchmark: replan times of the closed loop's strategies, against the reference computation.

For every map and strategy, flies ``--runs`` missions (run ``i``: seed ``i``, the paired
evaluation's free walk from the map's default start) of ``--duration`` seconds with 2
UAVs (sensor range 400 m, the CLI's defaults otherwise) in this process, and prints per
strategy the wall time of each replan (median, p95, max) and the CPU time of the process
per replan (user + system of every thread: Embree's too), which other jobs on a shared
machine disturb less than the wall time, and the throughput of the whole mission (flight,
lines of sight, bookkeeping included) in mission-seconds per CPU-second.

``--reference`` flies the same missions a second time, in the same process, on the
computation the faster paths replaced: every clearance distance
(:meth:`World.clearance`, then the minimum) instead of :meth:`World.paths_clear`, the
flight integrated sub-step by sub-step in numpy (``closedloop.flight._advance``) instead
of the compiled kernel, every line of sight of the global search ray cast
(:class:`~geotrack.los.costs.ExactLos` without ``reach_m``) instead of the clear ones
the samples' horizons settle (:mod:`geotrack.world.horizons`), and its pattern searches
run one after the other instead of in lock step. It prints the ratio of the medians and
checks that every replan chose the same orbit (centres to the bit) and that the fraction
of time seen is the same. ``--planner-only`` makes the reference differ in the global
search only (every ray cast, the searches one by one; the other faster paths kept): the
gain of those two alone.

Maps: ``dense`` (``benchmarks/dense_city.py``: 1,228 buildings on 1 km², 134 taller than
the orbit), ``canyon`` (:func:`geotrack.experiments.street_canyon.street_canyon_city`),
``demo`` (``data/demo_city.geojson`` + ``data/demo_dem.tif``).

Run: ``.venv/bin/python benchmarks/bench_replans.py [--maps dense,demo]
[--strategies horizon,global] [--runs 2] [--duration 300] [--reference [--planner-only]]``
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

import geotrack.closedloop.flight as flight
from geotrack.closedloop import FixedWing, SimConfig
from geotrack.closedloop import loop as closed_loop
from geotrack.closedloop.loop import run_strategy
from geotrack.closedloop.setup import default_start, target_motion
from geotrack.config import PlanConfig
from geotrack.experiments.street_canyon import street_canyon_city
from geotrack.los.costs import ExactLos
from geotrack.planner import search
from geotrack.sensor import Sensor
from geotrack.world import World
from geotrack.world.horizons import height_grid
from geotrack.world.source import WorldSource

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from dense_city import dense_city  # noqa: E402


def world_of(name: str) -> World:
    """The World of a benchmark map."""
    if name == "dense":
        return World.from_geodataframe(dense_city())
    if name == "canyon":
        return World.from_geodataframe(street_canyon_city())
    if name == "demo":
        demo = {"buildings": ROOT / "data/demo_city.geojson", "dem": ROOT / "data/demo_dem.tif"}
        return World.from_source(WorldSource.of(**demo))
    raise SystemExit(f"unknown map {name!r}")


class Timed:
    """A strategy whose replans are timed: wall (``perf_counter``) and process CPU time."""

    def __init__(self, inner: object, wall: list, cpu: list) -> None:
        self.inner, self.wall, self.cpu = inner, wall, cpu

    def replan(self, now: object) -> object:
        """The inner strategy's replan, timed."""
        w0, c0 = time.perf_counter(), time.process_time()
        try:
            return self.inner.replan(now)  # type: ignore[attr-defined]
        finally:
            self.cpu.append(time.process_time() - c0)
            self.wall.append(time.perf_counter() - w0)


@contextlib.contextmanager
def reference_paths(planner_only: bool = False) -> Iterator[None]:
    """The computation the faster paths replaced: every clearance distance, numpy flight,
    every line of sight of the global search cast and its pattern searches one by one
    (``planner_only``: only the last two)."""

    def every_distance(world: World, paths: np.ndarray, clearance_m: float, margin_m) -> np.ndarray:
        pts = np.asarray(paths, float)
        clear = world.clearance(pts.reshape(-1, 3)).reshape(pts.shape[:2]).min(axis=1)
        return clear - np.asarray(margin_m, float) >= clearance_m

    def every_ray(self: ExactLos, *args: object, reach_m: object = None, **kw: object) -> None:
        init(self, *args, **kw)  # type: ignore[arg-type]

    def one_by_one(prob: object, los: object, starts: list, *args: object) -> list:
        return [lock_step(prob, los, [start], *args)[0] for start in starts]  # type: ignore[arg-type]

    saved = World.paths_clear, flight._KERNEL_MAX_UAVS
    init, lock_step = ExactLos.__init__, search.pattern_searches
    search.pattern_searches = one_by_one  # type: ignore[assignment]
    if not planner_only:
        World.paths_clear, flight._KERNEL_MAX_UAVS = every_distance, 0  # type: ignore[method-assign]
    ExactLos.__init__ = every_ray  # type: ignore[method-assign]
    try:
        yield
    finally:
        World.paths_clear, flight._KERNEL_MAX_UAVS = saved  # type: ignore[method-assign]
        ExactLos.__init__ = init  # type: ignore[method-assign]
        search.pattern_searches = lock_step


def fly(world: World, strategy: str, runs: int, duration: float, first: int = 0) -> dict:
    """Fly ``runs`` missions of ``strategy`` (seeds ``first``, ``first + 1``...): replan
    times, orbits chosen, fraction seen."""
    wall: list[float] = []
    cpu: list[float] = []
    made = closed_loop.strategies.make

    def timed_make(*args: object) -> Timed:
        return Timed(made(*args), wall, cpu)  # type: ignore[arg-type]

    centres, seen, mission_cpu = [], [], []
    closed_loop.strategies.make = timed_make  # type: ignore[assignment]
    try:
        for i in range(first, first + runs):
            cfg = PlanConfig(n_uavs=2, sensor=Sensor(max_range_m=400.0), seed=i)
            sim = SimConfig(duration_s=duration, aircraft=FixedWing(cfg.airspeed_mps))
            rng = np.random.default_rng(i)
            track = target_motion(world, default_start(world), duration, cfg, rng)
            c0 = time.process_time()
            run = run_strategy(world, track, strategy, cfg, sim)
            mission_cpu.append(time.process_time() - c0)
            centres.append(run.centres_xy)
            seen.append(float(run.seen.any(axis=1).mean()))
    finally:
        closed_loop.strategies.make = made  # type: ignore[assignment]
    return {
        "wall": np.array(wall),
        "cpu": np.array(cpu),
        "centres": centres,
        "seen": seen,
        "throughput": runs * duration / sum(mission_cpu),
    }


def line(name: str, strategy: str, label: str, r: dict) -> str:
    """One markdown row of replan times (ms)."""
    w, c = 1000 * r["wall"], 1000 * r["cpu"]
    return (
        f"| {name} | {strategy} | {label} | {len(w)} | {np.median(w):.0f} | "
        f"{np.percentile(w, 95):.0f} | {w.max():.0f} | {np.median(c):.0f} | "
        f"{np.percentile(c, 95):.0f} | {np.mean(r['seen']):.4f} | {r['throughput']:.1f} |"
    )


def main() -> None:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", default="dense,demo")
    ap.add_argument("--strategies", default="horizon,global")
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--reference", action="store_true", help="also the replaced computation")
    ap.add_argument("--planner-only", action="store_true", help="the reference: global search's")
    args = ap.parse_args()
    print(f"load average at the start: {os.getloadavg()}", flush=True)
    head = "| map | strategy | path | replans | wall p50 | p95 | max | CPU p50 | CPU p95 | seen "
    head += "| mission s per CPU s |"
    print(head + "\n|" + "---|" * 11, flush=True)
    for name in args.maps.split(","):
        world = world_of(name)
        fly(world, "centred", 1, 10.0)  # load the compiled kernels before timing
        c0 = time.process_time()
        height_grid(world)  # once per World (the global search's horizons read it)
        print(f"{name}: height grid {1000 * (time.process_time() - c0):.0f} ms CPU", flush=True)
        for strategy in args.strategies.split(","):
            fast = fly(world, strategy, args.runs, args.duration)
            print(line(name, strategy, "now", fast), flush=True)
            if not args.reference:
                continue
            with reference_paths(args.planner_only):
                ref = fly(world, strategy, args.runs, args.duration)
            print(line(name, strategy, "reference", ref), flush=True)
            pairs = zip(fast["centres"], ref["centres"], strict=True)
            same = all(np.array_equal(a, b) for a, b in pairs)
            ratio = np.median(ref["cpu"]) / np.median(fast["cpu"])
            print(
                f"|  |  | reference / now (CPU medians) {ratio:.2f}; same orbits: {same}; "
                f"same fraction seen: {fast['seen'] == ref['seen']} |",
                flush=True,
            )
    print(f"load average at the end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
