"""Diagnostic: where ``oracle-path``'s flown time below the planned clearance comes from.

On the paired runs of ``bench_tracking.py`` (run ``i``: seed ``i``, 2 UAVs, the sensor
range ``--range``), flies ``oracle-path`` alone and splits every logged UAV sample closer
to an obstacle than ``clearance_m`` (:meth:`World.clearance`, as ``time_below_clearance_s``)
by its cause:

- ``cell``: the planned position is below the clearance and so is the centre of the
  lattice cell the programme scored for that time (a cell that is not free, taken
  because the start is too close to an obstacle, or the free rule itself);
- ``between``: the planned position is below the clearance, its lattice cell's centre is
  not (the flown arc passes closer to an obstacle than the centre that was checked);
- ``follow``: the planned position clears, the flown one does not (path following).

Per run it prints one JSON line (map, seed, fraction seen, wall time of the mission (s),
the shares of the UAVs' logged samples below the clearance: flown, planned, and the three
causes), then per map the means. ``--json FILE`` writes the lines to FILE as well, so that
two versions of the code are paired on the same seeds.

Run: ``.venv/bin/python benchmarks/diag_oracle_clearance.py [--maps dense,nyc] [--runs 4]
[--duration 120] [--range 400] [--seed0 0] [--json out.jsonl]``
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

from geotrack.closedloop import FixedWing, SimConfig, strategies  # noqa: E402
from geotrack.closedloop.loop import simulate  # noqa: E402
from geotrack.closedloop.setup import default_start, target_motion  # noqa: E402
from geotrack.closedloop.strategies.oracle_path import OraclePath  # noqa: E402
from geotrack.io.roads import RoadNetwork  # noqa: E402

#: The shares printed per run (of the UAVs' logged samples), in order.
SHARES = ("flown", "planned", "cell", "between", "follow")


def one_run(name: str, max_range: float | None, seed: int, duration: float) -> dict:
    """The figures of one oracle-path mission (module docstring)."""
    _, world, config = mission_setup(name, max_range)
    cfg = config.replace(seed=seed)
    sim = SimConfig(duration_s=duration, aircraft=FixedWing(cfg.airspeed_mps))
    roads = cfg.roads if isinstance(cfg.roads, RoadNetwork) else None
    track = target_motion(
        world, default_start(world), duration, cfg, np.random.default_rng(seed), roads=roads
    )
    made: list[OraclePath] = []

    def factory(w, c, s, t):  # noqa: ANN001, ANN202 - the registry's signature
        made.append(OraclePath(w, c, s, t))
        return made[-1]

    t0 = time.perf_counter()
    with mock.patch.dict(strategies.REGISTRY, {"oracle-path": factory}):
        run = simulate(world, track, cfg, sim, ("oracle-path",)).runs["oracle-path"]
    wall = time.perf_counter() - t0
    (oracle,) = made
    tables = oracle._tables
    assert tables is not None and oracle._last is not None and oracle.path is not None
    c = float(cfg.clearance_m)
    flown = world.clearance(run.uav_xyz.reshape(-1, 3)).reshape(run.uav_xyz.shape[:2]) < c
    planned_xyz = oracle.path.position(run.times_s)
    planned = world.clearance(planned_xyz.reshape(-1, 3)).reshape(flown.shape) < c
    # the lattice cell each UAV's plan scores at each logged time (the logged times are the
    # lattice times: the plan starts at the first replan, t = 0)
    k = np.clip(np.rint((run.times_s - tables.times[0]) / sim.dt_s).astype(int), 0, None)
    _, paths, _ = oracle._last
    centre_below = np.zeros_like(flown)
    for u, path in enumerate(paths):
        cells = np.concatenate([path.cells[:1], path.sub_cells(tables.prims)])
        ku = np.minimum(k, len(cells) - 1)
        xy = tables.origin + oracle.config.lattice.cell_m * cells[ku]
        xyz = np.column_stack([xy, np.full(len(xy), tables.altitude)])
        centre_below[:, u] = world.clearance(xyz) < c
    shares = {
        "flown": flown.mean(),
        "planned": planned.mean(),
        "cell": (flown & planned & centre_below).mean(),
        "between": (flown & planned & ~centre_below).mean(),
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
    ap.add_argument("--maps", default="dense,nyc")
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--range", default="400", help="sensor range (m), 'none' = unlimited")
    ap.add_argument("--seed0", type=int, default=0, help="run i flies seed seed0 + i")
    ap.add_argument("--json", type=Path, default=None, help="also write the lines here")
    args = ap.parse_args()
    max_range = None if args.range == "none" else float(args.range)
    print(f"load {os.getloadavg()[0]:.1f}")
    lines = []
    for name in args.maps.split(","):
        rows = []
        for i in range(args.runs):
            row = one_run(name, max_range, args.seed0 + i, args.duration)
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
    print(f"load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
