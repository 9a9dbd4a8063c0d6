"""Benchmark: the live loop against ``simulate`` — command rate, latency, fraction seen.

The test scenario of ``tests/test_live_whole_loop.py``: the demo city, two UAVs
(150 m, 120 m above the target's ground, 400 m sensor), the target's free walk of
seed ``--seed`` (run ``i``: seed + i), ``--duration`` mission seconds at
``--speedup``, the best flyable strategy (or ``--strategy``, with the loiter shape
``--shape``); the vehicles start where ``simulate``
starts its fleet and the target stream flags unseen fixes
(:class:`geotrack.live.rehearsal.Rehearsal`, every socket on loopback). Per run it
prints the fraction of time seen live and simulated, the decisions (of those due: one
every ``t_opt`` of mission time; fewer when the machine cannot keep the pace; of them
late, and the decision times skipped, when a decision takes longer than ``t_opt``), the
link losses, the longest wall gap between two turns of the loop, the commands
per mission second and per wall second, and the loop's latency (the last fix in ->
the decision's first command out, wall ms: median and p95), then the same over all
runs (live - simulated: the paired mean and its 95 % interval, Student t), and the load
average.

Run: ``.venv/bin/python benchmarks/bench_live.py [--runs 5] [--duration 60] [--speedup 10]
[--strategy global --shape auto]``
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from geotrack.closedloop import SimConfig, simulate
from geotrack.closedloop.config import BEST_FLYABLE
from geotrack.closedloop.setup import default_start, target_motion
from geotrack.config import PlanConfig
from geotrack.experiments.stats import paired_difference
from geotrack.live.companion import TrackConfig
from geotrack.live.rehearsal import Rehearsal, vehicles_on_orbit
from geotrack.sensor import Sensor
from geotrack.world import World

DATA = Path(__file__).resolve().parents[1] / "data"


def main() -> None:
    """Fly ``--runs`` rehearsals and print their figures."""
    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("--runs", type=int, default=5)
    args.add_argument("--duration", type=float, default=60.0)
    args.add_argument("--speedup", type=float, default=10.0)
    args.add_argument("--seed", type=int, default=0)
    args.add_argument("--strategy", default=BEST_FLYABLE)
    args.add_argument("--shape", default="circle")
    opts = args.parse_args()
    print(f"load average at the start {os.getloadavg()[0]:.2f} (1 min), cpus {os.cpu_count()}")
    world = World.from_files(DATA / "demo_city.geojson", DATA / "demo_dem.tif")
    sim = SimConfig(duration_s=opts.duration)
    rows = []
    print(f"{'run':>3} {'live':>6} {'sim':>6} {'diff':>7} {'decisions':>9} {'cmd/ms':>7} "
          f"{'cmd/ws':>7} {'lat p50':>8} {'lat p95':>8} {'decide p50':>10} "
          f"{'late/skipped':>12} {'link lost':>9} {'turn max':>8}")  # fmt: skip
    for i in range(opts.runs):
        config = PlanConfig(n_uavs=2, radius_m=150.0, altitude_m=120.0, sensor=Sensor(400.0),
                            seed=opts.seed + i, shape=opts.shape)  # fmt: skip
        track = target_motion(world, default_start(world), opts.duration + 30.0, config)
        ref = simulate(world, track, config, sim, (opts.strategy,)).metrics()
        rehearsal = Rehearsal(world, config, sim, vehicles_on_orbit(world, track, config, sim),
                              track, speedup=opts.speedup, unseen="flag")  # fmt: skip
        result = rehearsal.run(TrackConfig(strategy=opts.strategy, duration_s=opts.duration))
        due = int(opts.duration / config.t_opt_s)
        assert result.metrics is not None
        live = result.metrics["strategies"][opts.strategy]["fraction_seen"]
        simulated = ref["strategies"][opts.strategy]["fraction_seen"]
        fig = result.run.figures
        lat = fig["latency_s"]
        row = (live, simulated, fig["decisions"], fig["command_rate_per_mission_s"],
               fig["command_rate_per_wall_s"], lat["median"], lat["p95"],
               fig["decision_time_s"]["median"])  # fmt: skip
        rows.append(row)
        decided, counts = f"{row[2]}/{due}", fig["counts"]
        late = f"{counts['late_decisions']}/{counts['skipped_decisions']}"
        print(f"{i:>3} {live:>6.3f} {simulated:>6.3f} {live - simulated:>+7.3f} {decided:>9} "
              f"{row[3]:>7.3f} {row[4]:>7.2f} {row[5] * 1e3:>6.0f}ms {row[6] * 1e3:>6.0f}ms "
              f"{row[7] * 1e3:>8.0f}ms {late:>12} {counts['link_losses']:>9} "
              f"{counts['longest_turn_s'] * 1e3:>6.0f}ms")  # fmt: skip
    a = np.asarray(rows, dtype=float)
    diff = a[:, 0] - a[:, 1]
    ci = paired_difference(a[:, 0], a[:, 1])
    print(f"all: live - simulated mean {ci.mean:+.3f} [95 % CI {ci.low:+.3f}, {ci.high:+.3f}] "
          f"(min {diff.min():+.3f}, max {diff.max():+.3f}); commands {a[:, 3].mean():.3f} per "
          f"mission s, {a[:, 4].mean():.2f} per wall s; latency median of medians "
          f"{np.median(a[:, 5]) * 1e3:.0f} ms, worst p95 {a[:, 6].max() * 1e3:.0f} ms")  # fmt: skip
    print(f"load average at the end {os.getloadavg()[0]:.2f} (1 min)")


if __name__ == "__main__":
    main()
