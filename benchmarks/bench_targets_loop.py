"""Several targets in the closed loop: every strategy against ``split``, paired runs, 95 % CIs.

Each run ``i`` (seed ``--seed + i``) draws a start on the open ground of the map's
coverage (shrunk by the orbit's margin, as ``bench_targets.py``), puts the second target
10 m from it (two vehicles together), and draws each target's free walk
(:func:`geotrack.closedloop.setup.target_motion`, seeds ``(seed, 0)`` and ``(seed, 1)``:
the walks leave in different directions, the targets split; a start no walk can leave, a
courtyard, is drawn again). Both strategies fly the same tracks from the same fleet
state (:func:`geotrack.closedloop.several_targets.run_targets`; ``--strategies``: ``split``,
``assign`` or any single-target strategy flown by groups): 3 UAVs by default,
``method="global"``, ``n_ground = --n-ground`` (300), ``n_theta = 36``, the defaults
otherwise (orbit radius 150 m at 120 m above the ground, target speed 20 m/s, ``t_opt =
5`` s, no sensor range limit, unknown map blocked, motion-aware regions). Figures per
run: the mean and the minimum over the targets of the fraction of time seen, the
fraction of time both are seen, the longest loss per target, the regroupings per minute;
the summary gives each strategy's paired difference against split of each
(:func:`geotrack.experiments.stats.paired_difference`, Student t 95 % CI).

Run: ``.venv/bin/python benchmarks/bench_targets_loop.py [--maps berlin nyc] [--runs 10]
[--duration 240] [--strategies split assign global horizon] [--rule MERGE SPLIT HOLD_S]
[--uavs 3] [--n-ground 300] [--json out.json]``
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

from bench_targets import EDGE_M, REAL, open_point  # noqa: E402

from geotrack.closedloop.config import SimConfig
from geotrack.closedloop.several_targets import TARGET_STRATEGIES, run_targets
from geotrack.closedloop.target_layout import LayoutRule
from geotrack.closedloop.targets_mission import target_walks
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.experiments.stats import paired_difference
from geotrack.world import World
from geotrack.world.open_ground import orbit_margin_m

FIGURES = ("mean", "min", "all_seen")


def tracks(world: World, config: PlanConfig, duration_s: float, seed: int) -> list:
    """Two walks from starts 10 m apart (:func:`~geotrack.closedloop.targets_mission.target_walks`;
    a start no walk can leave, a courtyard, is drawn again)."""
    rng = np.random.default_rng(seed)
    area = world.coverage.buffer(-(orbit_margin_m(world, config) + EDGE_M))
    for attempt in range(20):
        first = open_point(world, area, rng)
        if first is None:
            raise RuntimeError("no open ground in the map's coverage")
        try:
            return target_walks(world, first, 2, duration_s, config, seed, attempt=attempt)
        except InputError:
            continue
    raise RuntimeError(f"seed {seed}: no start from which both walks leave")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", nargs="+", default=["berlin", "nyc"], choices=("berlin", "nyc"))
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=240.0, help="mission length (s)")
    parser.add_argument(
        "--strategies", nargs="+", default=["split", "assign", "global", "horizon"],
        choices=TARGET_STRATEGIES, help="split is always flown (the baseline)",
    )  # fmt: skip
    parser.add_argument(
        "--rule", nargs=3, type=float, metavar=("MERGE", "SPLIT", "HOLD_S"),
        help="the assignment layer's LayoutRule (merge and split radii in orbit radii, hold "
        "time s) [default: LayoutRule()]",
    )  # fmt: skip
    parser.add_argument("--uavs", type=int, default=3)
    parser.add_argument("--n-ground", type=int, default=300, help="region samples per plan")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    names = ["split", *(s for s in args.strategies if s != "split")]
    rule = (
        None if args.rule is None else LayoutRule(args.rule[0], args.rule[1], hold_s=args.rule[2])
    )
    cfg0 = PlanConfig(method="global", n_uavs=args.uavs, n_ground=args.n_ground, n_theta=36)
    sim = SimConfig(duration_s=args.duration)
    print(f"# load average {os.getloadavg()[0]:.1f}; N = {args.uavs}, K = 2, "
          f"{args.duration:g} s, runs {args.runs}, strategies {' '.join(names)}, "
          f"rule {rule or LayoutRule()}")  # fmt: skip
    out: dict = {}
    for name in args.maps:
        files = REAL[name]
        if not all(p.is_file() for p in files.values()):
            print(f"# {name}: shared data absent, skipped")
            continue
        world = World.from_files(**{k: str(v) for k, v in files.items()})
        rows = []
        for i in range(args.runs):
            seed = args.seed + i
            cfg = cfg0.replace(seed=seed)
            pair = tracks(world, cfg, args.duration, seed)
            row = {"run": i, "seed": seed}
            for s in names:
                t0 = time.perf_counter()
                row[s] = run_targets(world, pair, s, cfg, sim, rule=rule).summary()
                row[s]["wall_s"] = time.perf_counter() - t0
                row[s]["regroupings_per_min"] = row[s]["reassignments"] / (args.duration / 60)
            apart = float(
                np.hypot(*(pair[0].position(args.duration) - pair[1].position(args.duration)))
            )
            row["apart_end_m"] = apart
            rows.append(row)
            b = row["split"]
            print(f"{name} {i:2d}  apart {apart:5.0f} m  split mean {b['mean']:.3f} "
                  f"min {b['min']:.3f}", flush=True)  # fmt: skip
            for s in names[1:]:
                a = row[s]
                print(
                    f"    {s:18s} mean {a['mean']:.3f}  min {a['min']:.3f}  all "
                    f"{a['all_seen']:.3f} (split {b['all_seen']:.3f})  loss "
                    f"{max(a['longest_loss_s']):5.1f} s (split {max(b['longest_loss_s']):5.1f})  "
                    f"regroup/min {a['regroupings_per_min']:.2f}  closest "
                    f"{a['closest_approach_m']:.1f} m (split {b['closest_approach_m']:.1f}), "
                    f"horizontal {a['closest_horizontal_m']:.1f} m "
                    f"(split {b['closest_horizontal_m']:.1f})  "
                    f"plan {a['plan_time_s']:.2f} s  "
                    f"wall {a['wall_s']:.0f} s",
                    flush=True,
                )
        summary: dict = {}
        for s in names[1:]:
            summary[s] = {}
            for fig in FIGURES:
                x = np.array([r[s][fig] for r in rows])
                y = np.array([r["split"][fig] for r in rows])
                d = paired_difference(x, y)
                summary[s][fig] = {s: x.mean(), "split": y.mean(), **d.to_dict()}
                print(
                    f"{name}: {s:18s} {fig:8s} {x.mean():.3f}, split {y.mean():.3f}, "
                    f"difference {d.mean:+.3f} (95 % CI {d.low:+.3f} .. {d.high:+.3f})"
                )
            for key in ("closest_approach_m", "closest_horizontal_m"):
                near = [min(r[s][key] for r in rows), min(r["split"][key] for r in rows)]
                print(f"{name}: {s:18s} {key} over the runs {near[0]:.1f}, split {near[1]:.1f}")
            rpm = np.mean([r[s]["regroupings_per_min"] for r in rows])
            print(f"{name}: {s:18s} regroupings per minute {rpm:.2f}")
        out[name] = {"rows": rows, "summary": summary}
    print(f"# load average now {os.getloadavg()[0]:.1f}")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
