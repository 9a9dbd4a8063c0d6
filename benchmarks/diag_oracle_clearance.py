"""Diagnostic: where ``oracle-path``'s flown time below the planned clearance comes from.

On the paired runs of ``bench_tracking.py`` (run ``i``: seed ``i``, 2 UAVs, the sensor
range ``--range``), flies ``oracle-path`` alone and splits every logged UAV sample closer
to an obstacle than ``clearance_m`` (:meth:`World.clearance`, as ``time_below_clearance_s``)
by its cause:

- ``start``: the planned position is below the clearance, in the first replanning period
  (``t_opt_s``: a UAV starting too close to an obstacle, or heading at one faster than
  it can turn away, leaves it by the fewest sub-samples that are not free);
- ``planned``: the planned position is below the clearance, later (the path passes
  closer to an obstacle than the air its free rule checked: with the cell-centre rule,
  the flown arcs between the centres);
- ``follow``: the planned position clears, the flown one does not (path following).

Per run it prints one JSON line (map, seed, fraction seen, wall time of the mission (s),
the shares of the UAVs' logged samples below the clearance: flown, and the three
causes), then per map the means. ``--json FILE`` writes the lines to FILE as well, so that
two versions of the code are paired on the same seeds; ``--against FILE`` (lines of
another version) prints per map the paired difference in fraction seen (this version −
that one) with its 95 % CI, and that version's means.

``--divisions D`` flies the lattice with ``D`` sub-cells per cell side in its free check
(``LatticeConfig.free_divisions``; 1: each 10 m cell checked at its centre with half its
diagonal, 7.07 m, as margin).

Run: ``.venv/bin/python benchmarks/diag_oracle_clearance.py [--maps dense,nyc] [--runs 4]
[--duration 120] [--range 400] [--seed0 0] [--json out.jsonl] [--against old.jsonl]
[--divisions 3]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from unittest import mock

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_tracking import mission_setup  # noqa: E402
from diag_pursuit import mission_arguments  # noqa: E402

from geotrack.closedloop import FixedWing, SimConfig, strategies  # noqa: E402
from geotrack.closedloop.lattice import LatticeConfig  # noqa: E402
from geotrack.closedloop.loop import simulate  # noqa: E402
from geotrack.closedloop.setup import default_start, target_motion  # noqa: E402
from geotrack.closedloop.strategies.oracle_path import OraclePath, OraclePathConfig  # noqa: E402
from geotrack.experiments.stats import paired_difference  # noqa: E402
from geotrack.io.roads import RoadNetwork  # noqa: E402

#: The shares printed per run (of the UAVs' logged samples), in order.
SHARES = ("flown", "start", "planned", "follow")


def one_run(
    name: str, max_range: float | None, seed: int, duration: float, config: OraclePathConfig
) -> dict:
    """The figures of one oracle-path mission with ``config`` (module docstring)."""
    _, world, base = mission_setup(name, max_range)
    cfg = base.replace(seed=seed)
    sim = SimConfig(duration_s=duration, aircraft=FixedWing(cfg.airspeed_mps))
    roads = cfg.roads if isinstance(cfg.roads, RoadNetwork) else None
    track = target_motion(
        world, default_start(world), duration, cfg, np.random.default_rng(seed), roads=roads
    )
    made: list[OraclePath] = []

    def factory(w, c, s, t):  # noqa: ANN001, ANN202 - the registry's signature
        made.append(OraclePath(w, c, s, t, config))
        return made[-1]

    t0 = time.perf_counter()
    with mock.patch.dict(strategies.REGISTRY, {"oracle-path": factory}):
        run = simulate(world, track, cfg, sim, ("oracle-path",)).runs["oracle-path"]
    wall = time.perf_counter() - t0
    (oracle,) = made
    assert oracle.path is not None
    c = float(cfg.clearance_m)
    flown = world.clearance(run.uav_xyz.reshape(-1, 3)).reshape(run.uav_xyz.shape[:2]) < c
    planned_xyz = oracle.path.position(run.times_s)
    planned = world.clearance(planned_xyz.reshape(-1, 3)).reshape(flown.shape) < c
    start = (run.times_s < cfg.t_opt_s)[:, None]
    shares = {
        "flown": flown.mean(),
        "start": (flown & start).mean(),
        "planned": (flown & planned & ~start).mean(),
        "follow": (flown & ~planned).mean(),
    }
    return {
        "map": name,
        "seed": seed,
        "seen": float(run.seen_any.mean()),
        "wall_s": wall,
        **{key: float(v) for key, v in shares.items()},
        "load": os.getloadavg()[0],
    }


def main() -> None:
    """Fly the runs, print one JSON line each and the means per map."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mission_arguments(ap)
    ap.add_argument("--json", type=Path, default=None, help="also write the lines here")
    ap.add_argument("--against", type=Path, default=None, help="lines of another version")
    ap.add_argument("--divisions", type=int, default=None, help="free-check sub-cells per cell")
    args = ap.parse_args()
    config = OraclePathConfig()
    if args.divisions is not None:
        config = OraclePathConfig(LatticeConfig(free_divisions=args.divisions))
    max_range = None if args.range == "none" else float(args.range)
    other = {}
    if args.against is not None:
        for line in args.against.read_text().splitlines():
            row = json.loads(line)
            other[(row["map"], row["seed"])] = row
    print(f"load {os.getloadavg()[0]:.1f}")
    lines = []
    for name in args.maps.split(","):
        rows = []
        for i in range(args.runs):
            row = one_run(name, max_range, args.seed0 + i, args.duration, config)
            rows.append(row)
            lines.append(json.dumps(row))
            print(lines[-1], flush=True)
            if args.json is not None:
                args.json.write_text("\n".join(lines) + "\n")
        means = {key: 100 * np.mean([r[key] for r in rows]) for key in SHARES}
        print(
            f"{name}: seen {np.mean([r['seen'] for r in rows]):.3f}, wall "
            f"{np.median([r['wall_s'] for r in rows]):.1f} s (median); below clearance, "
            "% of UAV samples: " + ", ".join(f"{key} {v:.2f}" for key, v in means.items())
        )
        if other:
            print(against(rows, [other[(name, r["seed"])] for r in rows]))
    print(f"load {os.getloadavg()[0]:.1f}")


def against(rows: list[dict], base: list[dict]) -> str:
    """The paired difference in fraction seen of ``rows`` − ``base`` (the same map and seeds)
    with its 95 % CI, and ``base``'s means."""
    d = paired_difference(np.array([r["seen"] for r in rows]), np.array([b["seen"] for b in base]))
    means = {key: 100 * np.mean([b[key] for b in base]) for key in SHARES}
    return (
        f"  against: seen {np.mean([b['seen'] for b in base]):.3f}, wall "
        f"{np.median([b['wall_s'] for b in base]):.1f} s (median); below clearance, % of UAV "
        "samples: "
        + ", ".join(f"{key} {v:.2f}" for key, v in means.items())
        + f"; this − against: {d.mean:+.4f} [{d.low:+.4f}, {d.high:+.4f}] (paired, 95 % CI)"
    )


if __name__ == "__main__":
    main()
