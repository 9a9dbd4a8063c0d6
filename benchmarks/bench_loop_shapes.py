"""Benchmark: does the closed loop see more when ``global`` flies loiter shapes than circles?

For every map, two paired evaluations (:func:`geotrack.experiments.evaluate`) of the same
strategy (``--strategy``, default ``global``) on the same ``--runs`` target motions (run
``i``: seed ``i``; the target's motion depends on the seed and the map only, and the script
checks that both evaluations flew the same tracks by their digests): one with the circle,
one with ``--shape`` (default ``auto``: the best of the circle, ellipse, racetrack and
figure eight at every replan; docs/shapes.md). 2 UAVs, the sensor range ``--range`` (m),
``--duration`` seconds, no wind, the settings of ``bench_tracking.py``
(:func:`bench_tracking.mission_setup`), on one shared Dask ``LocalCluster`` of ``--workers``
processes; ``--turn-radius 150`` plans the loops no tighter than the 150 m circle (the
aircraft still turns at 100 m), to tell the shape from its size. Printed per map: the mean
fraction of time seen of each with its 95 % CI, the paired difference shape - circle with
its 95 % CI, the replan times (median / p95 / max over every replan of every run) and the
wall time with the load average before and after.

Run: ``.venv/bin/python benchmarks/bench_loop_shapes.py [--runs 6] [--duration 120]
[--maps demo,nyc,berlin] [--shape auto] [--turn-radius M] [--out bench-loop-shapes]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_tracking import ALL_MAPS, mission_setup  # noqa: E402

from geotrack.batch.cluster import local_cluster  # noqa: E402
from geotrack.closedloop import FixedWing, SimConfig  # noqa: E402
from geotrack.closedloop.setup import default_start  # noqa: E402
from geotrack.config import SHAPE_CHOICES  # noqa: E402
from geotrack.experiments import EvaluationSpec, evaluate  # noqa: E402
from geotrack.experiments.stats import mean_interval, paired_difference  # noqa: E402


def specs(name: str, args: argparse.Namespace) -> dict[str, EvaluationSpec]:
    """The circle's and the shape's evaluation of one map: the same runs, strategy, sensor."""
    src, world, config = mission_setup(name, None if args.range == "none" else float(args.range))
    sim = SimConfig(duration_s=args.duration, aircraft=FixedWing(config.airspeed_mps))
    shaped = config.replace(shape=args.shape)
    if args.turn_radius is not None:  # the loops no tighter than this; the aircraft's stays
        shaped = shaped.replace(turn_radius_m=args.turn_radius)
    return {
        shape: EvaluationSpec(
            src,
            tuple(default_start(world)),
            args.runs,
            seed=0,
            strategies=(args.strategy,),
            plan_config=cfg,
            sim_config=sim,
        )
        for shape, cfg in (("circle", config), (args.shape, shaped))
    }


def measure(client: object, name: str, args: argparse.Namespace) -> dict:
    """Both evaluations of one map, paired by run: means, the difference, replan times."""
    out: dict = {"load_before": os.getloadavg()[0]}
    t0 = time.perf_counter()
    tables = {}
    for shape, spec in specs(name, args).items():
        folder = (
            f"{name}-{shape}"
            if shape == "circle" or args.turn_radius is None
            else (f"{name}-{shape}-turn{args.turn_radius:g}")
        )
        r = evaluate(spec, Path(args.out) / folder, client=client, resume=args.resume)
        ok = r.table[r.table["status"] == "ok"].set_index("run").sort_index()
        tables[shape] = ok
        times = np.concatenate([np.asarray(t, float) for t in ok["replan_times_s"]])
        out[shape] = {
            "fraction_seen": mean_interval(ok["fraction_seen"].to_numpy()).to_dict(),
            "replan_ms": [float(1000 * np.quantile(times, q)) for q in (0.5, 0.95, 1.0)],
            "failed_runs": int((r.table["status"] != "ok").sum()),
            "replan_failures": int(ok["replan_failures"].sum()),
        }
    circle, shaped = tables["circle"], tables[args.shape]
    runs = circle.index.intersection(shaped.index)
    same = bool((circle.loc[runs, "track_digest"] == shaped.loc[runs, "track_digest"]).all())
    if not same:
        raise SystemExit(f"{name}: the two evaluations flew different target tracks")
    out["paired_runs"] = len(runs)
    out["difference"] = paired_difference(
        shaped.loc[runs, "fraction_seen"].to_numpy(), circle.loc[runs, "fraction_seen"].to_numpy()
    ).to_dict()
    out["wall_s"] = time.perf_counter() - t0
    out["load_after"] = os.getloadavg()[0]
    return out


def row(name: str, shape: str, r: dict) -> str:
    """One markdown row of a map's figures."""

    def mean(d: dict) -> str:
        return f"{d['mean']:.3f} [{d['ci_low']:.3f}, {d['ci_high']:.3f}]"

    d = r["difference"]
    cells = [
        name,
        str(r["paired_runs"]),
        mean(r["circle"]["fraction_seen"]),
        mean(r[shape]["fraction_seen"]),
        f"{d['mean']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]",
        " / ".join(f"{v:.0f}" for v in r["circle"]["replan_ms"]),
        " / ".join(f"{v:.0f}" for v in r[shape]["replan_ms"]),
        f"{r['wall_s']:.0f} s (load {r['load_before']:.1f} -> {r['load_after']:.1f})",
    ]
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--maps", default="demo,nyc,berlin", help=f"of {','.join(ALL_MAPS)}")
    ap.add_argument("--shape", default="auto", choices=[s for s in SHAPE_CHOICES if s != "circle"])
    ap.add_argument("--strategy", default="global", choices=["centred", "paper", "global"])
    ap.add_argument("--range", default="400", help="sensor range (m), 'none' = unlimited")
    ap.add_argument(
        "--turn-radius",
        type=float,
        help="plan the loops no tighter than this (m; the aircraft's stays 100 m) [default: 100]",
    )
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="bench-loop-shapes", help="folder of the evaluations")
    ap.add_argument("--resume", action="store_true", help="reuse finished evaluations' parts")
    args = ap.parse_args()
    head = ["map", "runs", f"{args.strategy} circle", f"{args.strategy} {args.shape}"]
    head += [f"{args.shape} - circle (paired)", "circle replan p50/p95/max (ms)"]
    head += [f"{args.shape} replan p50/p95/max (ms)", "time"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    results = {}
    with local_cluster(args.workers) as cluster:
        from distributed import Client

        with Client(cluster) as client:
            for name in args.maps.split(","):
                results[name] = measure(client, name, args)
                lines.append(row(name, args.shape, results[name]))
                print(lines[-1], flush=True)
    print("\n".join(lines))
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "bench.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
