"""Benchmark: the paper's 1,000-scenario Monte-Carlo on a local Dask cluster.

Runs ``RunSpec(n_scenarios=N, methods=("paper",), los=("exact",))`` on a
:func:`geotrack.experiments.montecarlo.local_cluster` of W single-threaded worker
processes (target on 2 cores: 1,000 scenarios in <= 60 s wall) and, as the
baseline in the same process, B scenarios evenly spread over the run,
serially through :func:`geotrack.experiments.montecarlo.run_chunk` (no Dask). Reports the wall
time, the
throughput, and the ratios

- speedup = Dask throughput (cluster start-up excluded, reported apart)
  / serial throughput (ideal: W). The serial baseline is itself partly
  multi-threaded (Embree and the World's ray preparation), so on one machine
  the speedup comes from the single-threaded Python parts of planning and
  scene building; Dask's main gain is more machines;
- Dask overhead = 1 - (time the workers spent in run_chunk) / (W x wall).

It also reports the CPU time the worker processes used per scenario
(``getrusage`` in each worker, before and after the run), which other
processes on the machine disturb much less than the wall time, and the wall
time that CPU time gives on W otherwise idle cores.

Other processes on the machine contaminate every number: note the load
average printed with them.

Usage::

    .venv/bin/python benchmarks/bench_montecarlo.py [--scenarios 1000] [--workers 2]
        [--baseline 20] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time

import numpy as np
from distributed import Client

from geotrack.experiments.montecarlo import RunSpec, local_cluster, run_chunk, run_montecarlo


def _cpu_s() -> float:
    """CPU time (s, user + system) of this process so far."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def main() -> None:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--baseline", type=int, default=20, help="scenarios run serially")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="output folder (default: a temporary one)")
    args = ap.parse_args()

    spec = RunSpec(n_scenarios=args.scenarios, seed=args.seed)
    load0 = os.getloadavg()[0]

    t0 = time.perf_counter()
    # an even sample of the run's scenarios, so both sides see the same mix of maps
    run_chunk(spec, np.linspace(0, args.scenarios - 1, args.baseline).round().astype(int))
    serial_s = time.perf_counter() - t0
    serial_rate = args.baseline / serial_s

    t1 = time.perf_counter()
    with (
        tempfile.TemporaryDirectory() as tmp,
        local_cluster(args.workers) as cluster,
        Client(cluster) as client,
    ):
        startup_s = time.perf_counter() - t1
        cpu0 = sum(client.run(_cpu_s).values())
        r = run_montecarlo(spec, args.out or tmp, client=client)
        cpu_s = sum(client.run(_cpu_s).values()) - cpu0
        t = r.table
        busy_s = float(t["plan_time_s"].sum() + t.groupby("index")["world_time_s"].first().sum())
        g = r.summary["groups"][0]
    wall_s = startup_s + r.wall_s
    rate = args.scenarios / r.wall_s
    speedup = rate / serial_rate
    print(f"load average before: {load0:.2f} (1 min), after: {os.getloadavg()[0]:.2f}")
    print(f"serial baseline: {args.baseline} scenarios in {serial_s:.2f} s = {serial_rate:.2f}/s")
    print(
        f"dask: {args.scenarios} scenarios on {args.workers} workers in {wall_s:.2f} s wall "
        f"= cluster start {startup_s:.2f} s + run {r.wall_s:.2f} s ({rate:.2f}/s)"
    )
    print(f"speedup vs serial (multi-threaded) run_chunk: {speedup:.2f}x")
    print(f"plan + world time inside tasks: {busy_s:.1f} s of {args.workers * r.wall_s:.1f} s")
    print(f"Dask overhead (idle worker time): {1 - busy_s / (args.workers * r.wall_s):.0%}")
    print(
        f"worker CPU: {1e3 * cpu_s / args.scenarios:.1f} ms per scenario; on {args.workers} "
        f"idle cores the run would take {cpu_s / args.workers:.1f} s + cluster start"
    )
    print(
        f"plan time mean {g['time_mean_s']:.3f} s, sd {g['time_sd_s']:.3f}, "
        f"min {g['time_min_s']:.3f}, max {g['time_max_s']:.3f}, "
        f"p95 {np.percentile(t['plan_time_s'], 95):.3f}"
    )
    print(
        f"mean cost {g['cost_eq23_initial_mean']:.1f} -> {g['cost_eq23_optimised_mean']:.1f} m "
        f"({g['cost_change_pct']:+.2f} %); failed {g['n_failed']}"
    )


if __name__ == "__main__":
    main()
