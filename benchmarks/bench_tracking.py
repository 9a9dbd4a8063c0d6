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
tall, 20 m streets) and, not among the default five, ``dense``
(:func:`geotrack.experiments.street_canyon.dense_city`: 1,344 lots between 30 m avenues and
18 m streets, 92 towers taller than the orbit; ``--unknown open`` as issue 21's dense
scenario). Sensor settings: ``--ranges 400,none`` (m; ``none``: no range limit).
Beside horizon's, the script prints pursuit's paired difference to horizon, its share of
the horizon -> oracle-path gap and its replan times, and issue 21's targets.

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

from geotrack.batch.cluster import local_cluster
from geotrack.closedloop import STRATEGIES, FixedWing, SimConfig
from geotrack.closedloop.setup import default_start, map_road_network
from geotrack.config import PlanConfig
from geotrack.experiments import EvaluationSpec, GeneratedWorld, evaluate
from geotrack.experiments.evaluation.spec import load_world
from geotrack.experiments.stats import paired_difference
from geotrack.experiments.street_canyon import dense_city, street_canyon_city
from geotrack.sensor import Sensor
from geotrack.world import World
from geotrack.world.source import WorldSource

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
SHARED = ROOT.parent / "shared" / "data"
MAPS = ("demo", "nyc", "berlin", "finland", "canyon")
#: Every map the script knows (``--maps``): the five and issue 21's dense scenario.
ALL_MAPS = (*MAPS, "dense")


def source(name: str) -> tuple[WorldSource | GeneratedWorld, Path | None]:
    """The World of a benchmark map, and its road file (Finland only)."""
    if name == "demo":
        demo = {"buildings": DATA / "demo_city.geojson", "dem": DATA / "demo_dem.tif"}
        return WorldSource.of(**demo), None
    if name == "canyon":
        return GeneratedWorld(street_canyon_city(), "street canyon 12 x 12"), None
    if name == "dense":
        return GeneratedWorld(dense_city(), "dense city 12 x 7 blocks, towers"), None
    files = {
        "nyc": "nyc_union_square.geojson",
        "berlin": "berlin_prenzlauer_berg.geojson",
        "finland": "finland_small_town.osm.pbf",
    }
    path = SHARED / files[name]
    return WorldSource.of(buildings=path), path if name == "finland" else None


def mission_setup(
    name: str, max_range: float | None
) -> tuple[WorldSource | GeneratedWorld, World, PlanConfig]:
    """A map's source, its World and the benchmark's plan settings (2 UAVs, the sensor range
    ``max_range`` m; the target on the roads of the Finnish town; ``--unknown open`` on the
    dense city, as issue 21's dense scenario)."""
    src, roads_file = source(name)
    world = load_world(src)
    network = None if roads_file is None else map_road_network(roads_file, world)
    config = PlanConfig(
        n_uavs=2,
        sensor=Sensor(max_range_m=max_range),
        target_model="roads" if network is not None else "paper",
        roads=network,
        unknown="open" if name == "dense" else "blocked",
    )
    return src, world, config


def spec_for(name: str, max_range: float | None, args: argparse.Namespace) -> EvaluationSpec:
    """The evaluation of one map and sensor setting (the CLI's defaults otherwise)."""
    src, world, config = mission_setup(name, max_range)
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
        **pursuit_figures(r.table),
    }


def row(name: str, rng: str, result: dict) -> str:
    """One markdown row: means [CI] per strategy, the paired differences, gaps, replans, time."""
    m = result["metrics"]
    s = m["strategies"]

    def ci(d: dict) -> str:
        return f"{d['mean']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]"

    def mean(d: dict) -> str:
        return f"{d['mean']:.3f} [{d['ci_low']:.3f}, {d['ci_high']:.3f}]"

    def times(k: str) -> str:
        if k not in s:
            return "–"
        rt = s[k]["replan_time_s"]
        return f"{1000 * rt['p50']:.0f} / {1000 * rt['p95']:.0f} / {1000 * rt['max']:.0f}"

    cells = [name, rng]
    cells += [mean(s[k]["fraction_seen"]) if k in s else "–" for k in STRATEGIES]
    vs = s.get("horizon", {}).get("vs_centred")
    cells.append("–" if vs is None else ci(vs))
    pair = result.get("pursuit_vs_horizon")
    cells.append("–" if pair is None else ci(pair))
    gaps = m.get("gap_closed", {})
    for k, ref in (("horizon", "oracle"), ("pursuit", "oracle-path")):
        g = gaps.get(k, {}).get(ref)
        cells.append("–" if g is None else f"{100 * g:.0f} %")
    share = result.get("pursuit_share_of_horizon_to_oracle_path")
    cells.append("–" if share is None else f"{100 * share:.0f} %")
    cells += [times("horizon"), times("pursuit")]
    load = result["load"]
    cells.append(
        f"{result['wall_s']:.0f} s, worker CPU {result['worker_cpu_s']:.0f} s "
        f"(load {load[0]:.1f} -> {load[1]:.1f})"
    )
    return "| " + " | ".join(cells) + " |"


def pursuit_figures(table: object) -> dict:
    """Pursuit against horizon on the same runs: the paired difference with its 95 % CI and
    pursuit's share of the horizon -> oracle-path gap in mean fraction seen."""
    ok = table[table["status"] == "ok"]
    wide = ok.pivot(index="run", columns="strategy", values="fraction_seen").dropna()
    out: dict = {}
    if {"pursuit", "horizon"} <= set(wide):
        out["pursuit_vs_horizon"] = paired_difference(wide["pursuit"], wide["horizon"]).to_dict()
    if {"pursuit", "horizon", "oracle-path"} <= set(wide):
        h, p, o = (float(wide[k].mean()) for k in ("horizon", "pursuit", "oracle-path"))
        out["pursuit_share_of_horizon_to_oracle_path"] = (p - h) / (o - h) if o > h else None
    return out


def main() -> None:
    """Run the benchmark and print the tables and the targets."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--maps", default=",".join(MAPS), help=f"of {','.join(ALL_MAPS)}")
    ap.add_argument("--ranges", default="400,none", help="sensor ranges (m), 'none' = unlimited")
    ap.add_argument("--strategies", default=",".join(STRATEGIES))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="bench-tracking", help="folder of the evaluations")
    ap.add_argument("--resume", action="store_true", help="reuse finished evaluations' parts")
    args = ap.parse_args()
    unknown_maps = set(args.maps.split(",")) - set(ALL_MAPS)
    if unknown_maps:
        ap.error(f"unknown maps {sorted(unknown_maps)}; choose from {', '.join(ALL_MAPS)}")
    out = Path(args.out)
    head = ["map", "range"] + [f"{k}" for k in STRATEGIES]
    head += ["horizon - centred", "pursuit - horizon", "horizon: centred -> oracle closed"]
    head += ["pursuit: centred -> oracle-path closed", "pursuit: horizon -> oracle-path closed"]
    head += ["horizon replan p50/p95/max (ms)", "pursuit replan p50/p95/max (ms)", "time"]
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
    """Issue 21's targets (and horizon's of issue 12), met or missed, per sensor setting."""
    out = []
    by_range: dict[str, list] = {}
    for key, r in results.items():
        by_range.setdefault(key.rsplit("-", 1)[1], []).append((key, r))
    for rng, items in by_range.items():
        lines = [f"range {rng}:"]
        for key, r in items:
            s = r["metrics"]["strategies"]
            parts = []
            if "vs_centred" in s.get("horizon", {}):
                parts.append(
                    f"horizon - centred CI low {s['horizon']['vs_centred']['ci_low']:+.3f}"
                )
            d = r.get("pursuit_vs_horizon")
            if d is not None:
                met = d["mean"] >= 0.08 and d["ci_low"] > 0
                parts.append(
                    f"pursuit - horizon {d['mean']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]"
                    f" ({'met' if met else 'missed'}: >= +0.08, CI above 0; "
                    f"{'not ' if d['mean'] < -0.01 else ''}above horizon - 0.01)"
                )
            share = r.get("pursuit_share_of_horizon_to_oracle_path")
            if share is not None:
                parts.append(f"closes {100 * share:.0f} % of horizon -> oracle-path (target 50 %)")
            if "pursuit" in s:
                rt = s["pursuit"]["replan_time_s"]
                parts.append(
                    f"pursuit replan p50 {1000 * rt['p50']:.0f} ms (<= 100), "
                    f"p95 {1000 * rt['p95']:.0f} ms (<= 250)"
                )
                if key.startswith("dense"):
                    f = s["pursuit"]["fraction_seen"]["mean"]
                    parts.append(f"dense: pursuit {f:.3f} (target >= 0.80)")
            flyable = [k for k in s if not s[k]["reference"]]
            best = max(flyable, key=lambda k: s[k]["fraction_seen"]["mean"]) if flyable else None
            parts.append(f"best flyable: {best}")
            lines.append(f"  {key}: " + "; ".join(parts))
        out.append("\n".join(lines))
    return "\n".join(out)


if __name__ == "__main__":
    main()
