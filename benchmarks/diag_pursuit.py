"""Diagnostic: is pursuit's gap to ``oracle-path`` the prediction's or the search's?

On the same paired runs as ``bench_tracking.py`` (run ``i``: seed ``i``, the same target
track for every strategy; 2 UAVs, the sensor range ``--range``), flies ``horizon``,
``pursuit``, ``pursuit-truth`` — pursuit's own search with the target's true future
positions as its only particle (``Pursuit(truth=track)``: not a strategy a user can fly)
— and ``oracle-path``. If pursuit-truth is close to oracle-path, prediction is what
pursuit lacks; if not, the search and its scoring are.

Per strategy it prints the mean fraction of time seen, the losses per minute *seen*
(how often a seen target is lost: "keeping") and the mean loss length (s: how long
re-acquiring takes), and per map the paired differences to pursuit with 95 % CIs.
The runs are spread over ``--workers`` processes.

Run: ``.venv/bin/python benchmarks/diag_pursuit.py [--maps dense,nyc] [--runs 4]
[--duration 120] [--range 400] [--workers 2]``
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor
from unittest import mock

import numpy as np
from bench_tracking import mission_setup

from geotrack.closedloop import FixedWing, SimConfig, strategies
from geotrack.closedloop.loop import simulate
from geotrack.closedloop.metrics import loss_durations
from geotrack.closedloop.setup import default_start, target_motion
from geotrack.closedloop.strategies.pursuit import Pursuit
from geotrack.experiments.stats import paired_difference
from geotrack.io.roads import RoadNetwork

#: The strategies flown, with pursuit-truth flown as ``pursuit`` with the true track.
FLOWN = ("horizon", "pursuit", "pursuit-truth", "oracle-path")


def one_run(job: tuple[str, float | None, int, float]) -> dict[str, tuple[float, float, float]]:
    """Fraction seen, losses per seen minute and mean loss (s) of every strategy in one run."""
    name, max_range, i, duration = job
    _, world, config = mission_setup(name, max_range)
    cfg = config.replace(seed=i)
    sim = SimConfig(duration_s=duration, aircraft=FixedWing(cfg.airspeed_mps))
    track = target_motion(
        world,
        default_start(world),
        duration,
        cfg,
        np.random.default_rng(i),
        roads=cfg.roads if isinstance(cfg.roads, RoadNetwork) else None,
    )
    out = {}
    for label in FLOWN:
        strategy = "pursuit" if label == "pursuit-truth" else label
        truth = {"pursuit": lambda w, c, s, t: Pursuit(w, c, s, truth=t)}
        with mock.patch.dict(strategies.REGISTRY, truth if label == "pursuit-truth" else {}):
            run = simulate(world, track, cfg, sim, (strategy,)).runs[strategy]
        seen = run.seen_any
        losses = loss_durations(seen, sim.dt_s)
        seen_min = max(float(seen.mean()) * duration / 60.0, 1e-9)
        out[label] = (
            float(seen.mean()),
            len(losses) / seen_min,
            float(np.mean(losses)) if len(losses) else 0.0,
        )
    return out


def main() -> None:
    """Fly the runs and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", default="dense,nyc")
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--range", default="400", help="sensor range (m), 'none' = unlimited")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    max_range = None if args.range == "none" else float(args.range)
    print(f"load {os.getloadavg()[0]:.1f}")
    print("| map | strategy | fraction seen | losses / seen min | mean loss (s) | − pursuit |")
    print("|---|---|---|---|---|---|")
    with ProcessPoolExecutor(args.workers) as pool:
        for name in args.maps.split(","):
            jobs = [(name, max_range, i, args.duration) for i in range(args.runs)]
            runs = list(pool.map(one_run, jobs))
            base = np.array([r["pursuit"][0] for r in runs])
            for label in FLOWN:
                v = np.array([r[label] for r in runs])
                d = paired_difference(v[:, 0], base).to_dict() if label != "pursuit" else None
                diff = (
                    "–"
                    if d is None
                    else f"{d['mean']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]"
                )
                print(
                    f"| {name} | {label} | {v[:, 0].mean():.3f} | {v[:, 1].mean():.2f} "
                    f"| {v[:, 2].mean():.1f} | {diff} |",
                    flush=True,
                )
    print(f"load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
