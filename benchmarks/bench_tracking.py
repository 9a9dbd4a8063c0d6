"""Benchmark: which strategy keeps a moving target in sight longest, with paired 95 % CIs.

For every map and sensor setting, :func:`geotrack.experiments.evaluate` flies
``--runs`` paired missions (run ``i``: seed ``i``; every strategy on the same
target motion) of ``--duration`` seconds with 2 UAVs on one shared Dask
``LocalCluster`` of ``--workers`` processes, and the script prints per map the
mean fraction of time seen with its 95 % CI for each strategy, the paired
difference horizon - centred with its CI, the share of the centred -> oracle
gap that horizon closes and the replan times; then the targets of issue 12.
Beside each evaluation's wall time it reports the CPU time (user + system)
its worker processes used (``getrusage`` in each worker, before and after),
which the other jobs on a shared machine disturb far less than the wall time.

Maps: ``demo`` (data/demo_city.geojson + demo_dem.tif), ``nyc``
(../shared/data/nyc_union_square.geojson), ``berlin``
(berlin_prenzlauer_berg.geojson), ``finland`` (finland_small_town.osm.pbf, the
target driving on its roads: ``--roads``), ``canyon``
(:func:`geotrack.experiments.street_canyon.street_canyon_city`: 12 x 12 blocks of 80 m, 40-70 m
tall, 20 m streets). Sensor settings: ``--ranges 400,none`` (m; ``none``: no
range limit).

Run: ``.venv/bin/python benchmarks/bench_tracking.py [--runs 20] [--duration 300]
[--maps demo,nyc,berlin,finland,canyon] [--ranges 400,none] [--out bench-tracking]``
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from pathlib import Path

import numpy as np

from geotrack.batch.cluster import local_cluster
from geotrack.closedloop import STRATEGIES, FixedWing, SimConfig
from geotrack.closedloop.setup import default_start, map_road_network
from geotrack.config import PlanConfig
from geotrack.experiments import EvaluationSpec, GeneratedWorld, evaluate
from geotrack.experiments.street_canyon import street_canyon_city
from geotrack.sensor import Sensor
from geotrack.world.source import WorldSource

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
SHARED = ROOT.parent / "shared" / "data"
MAPS = ("demo", "nyc", "berlin", "finland", "canyon")


def source(name: str) -> tuple[WorldSource | GeneratedWorld, Path | None]:
    """The World of a benchmark map, and its road file (Finland only)."""
    if name == "demo":
        demo = {"buildings": DATA / "demo_city.geojson", "dem": DATA / "demo_dem.tif"}
        return WorldSource.of(**demo), None
    if name == "canyon":
        return GeneratedWorld(street_canyon_city(), "street canyon 12 x 12"), None
    files = {
        "nyc": "nyc_union_square.geojson",
        "berlin": "berlin_prenzlauer_berg.geojson",
        "finland": "finland_small_town.osm.pbf",
    }
    path = SHARED / files[name]
    return WorldSource.of(buildings=path), path if name == "finland" else None


def spec_for(name: str, max_range: float | None, args: argparse.Namespace) -> EvaluationSpec:
    """The evaluation of one map and sensor setting (the CLI's defaults otherwise)."""
    src, roads_file = source(name)
    world = src.load()
    network = None if roads_file is None else map_road_network(roads_file, world)
    config = PlanConfig(
        n_uavs=2,
        sensor=Sensor(max_range_m=max_range),
        target_model="roads" if network is not None else "paper",
        roads=network,
    )
    return EvaluationSpec(
        src,
        tuple(default_start(world)),
        args.runs,
        seed=0,
        strategies=tuple(args.strategies.split(",")),
        plan_config=config,
        sim_config=SimConfig(duration_s=args.duration, aircraft=FixedWing(config.airspeed_mps)),
    )


def _cpu_s() -> float:
    """CPU time (s, user + system) of this process so far (run on each worker)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def measure(client: object, spec: EvaluationSpec, out: Path, resume: bool) -> dict:
    """One evaluation on ``client``: its metrics, wall time, worker CPU time, load before/after."""
    load0 = os.getloadavg()[0]
    cpu0 = sum(client.run(_cpu_s).values())
    t0 = time.perf_counter()
    r = evaluate(spec, out, client=client, resume=resume)
    wall = time.perf_counter() - t0
    cpu = sum(client.run(_cpu_s).values()) - cpu0
    return {
        "metrics": r.metrics,
        "wall_s": wall,
        "worker_cpu_s": cpu,
        "load": (load0, os.getloadavg()[0]),
    }


def row(name: str, rng: str, result: dict) -> str:
    """One markdown row: means [CI] per strategy, horizon - centred, gap closed, replan, time."""
    m = result["metrics"]
    s = m["strategies"]

    def ci(d: dict) -> str:
        return f"{d['mean']:.3f} [{d['ci_low']:.3f}, {d['ci_high']:.3f}]"

    cells = [name, rng]
    cells += [ci(s[k]["fraction_seen"]) if k in s else "–" for k in STRATEGIES]
    cells.append(ci(s["horizon"]["vs_centred"]) if "horizon" in s else "–")
    gap = m.get("horizon_gap_closed")
    cells.append("–" if gap is None else f"{100 * gap:.0f} %")
    if "horizon" in s:
        rt = s["horizon"]["replan_time_s"]
        cells.append(f"{1000 * rt['p50']:.0f} / {1000 * rt['p95']:.0f} / {1000 * rt['max']:.0f}")
    else:
        cells.append("–")
    load = result["load"]
    cells.append(
        f"{result['wall_s']:.0f} s, worker CPU {result['worker_cpu_s']:.0f} s "
        f"(load {load[0]:.1f} -> {load[1]:.1f})"
    )
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    """Run the benchmark and print the tables and the targets."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--maps", default=",".join(MAPS))
    ap.add_argument("--ranges", default="400,none", help="sensor ranges (m), 'none' = unlimited")
    ap.add_argument("--strategies", default=",".join(STRATEGIES))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="bench-tracking", help="folder of the evaluations")
    ap.add_argument("--resume", action="store_true", help="reuse finished evaluations' parts")
    args = ap.parse_args()
    out = Path(args.out)
    head = ["map", "range"] + [f"{k}" for k in STRATEGIES]
    head += ["horizon - centred", "gap closed", "horizon replan p50/p95/max (ms)", "time"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    results = {}
    with local_cluster(args.workers) as cluster:
        from distributed import Client

        with Client(cluster) as client:
            for name in args.maps.split(","):
                for text in args.ranges.split(","):
                    max_range = None if text == "none" else float(text)
                    spec = spec_for(name, max_range, args)
                    result = measure(client, spec, out / f"{name}-{text}", args.resume)
                    results[f"{name}-{text}"] = result
                    lines.append(row(name, text, result))
                    print(lines[-1], flush=True)
    print("\n".join(lines))
    (out / "bench.json").write_text(json.dumps(results, indent=1))
    print(targets(results))


def targets(results: dict) -> str:
    """The issue's targets, met or missed, per sensor setting."""
    out = []
    by_range: dict[str, list] = {}
    for key, r in results.items():
        by_range.setdefault(key.rsplit("-", 1)[1], []).append((key, r["metrics"]))
    for rng, items in by_range.items():
        above, gaps, beats = 0, [], []
        for key, m in items:
            s = m["strategies"]
            if "horizon" not in s:
                continue
            above += bool(s["horizon"]["vs_centred"]["ci_low"] > 0)
            if m.get("horizon_gap_closed") is not None:
                gaps.append(m["horizon_gap_closed"])
            h = s["horizon"]["fraction_seen"]["mean"]
            worse = [
                k
                for k in ("centred", "paper", "global", "visibility-volume")
                if k in s and s[k]["fraction_seen"]["mean"] > h
            ]
            beats.append(f"{key}: " + ("best of the flyable" if not worse else f"below {worse}"))
        out.append(
            f"range {rng}: horizon - centred CI above zero on {above} of {len(items)} maps; "
            f"mean gap closed {100 * np.mean(gaps):.0f} % ({', '.join(f'{g:.2f}' for g in gaps)}); "
            + "; ".join(beats)
        )
    return "\n".join(out)


if __name__ == "__main__":
    main()
