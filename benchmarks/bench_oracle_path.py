"""Benchmark: how much the ``oracle-path`` reference moves with a finer lattice, and what it costs.

For ``--runs`` target motions of one map (run ``i``: seed ``i``, as in
``bench_tracking.py``), the fleet flies ``oracle-path`` planned over the
default lattice (10 m cells, 32 headings, 2 s steps, 3 airspeeds) and over a
finer one (``--cell``, ``--headings``; 7 m and 48 by default), each through
the closed loop (path following, the one seen rule). The script prints both
mean fractions of time seen with 95 % CIs, their paired difference (finer -
default) with its CI, the programme's wall time per mission and its memory
(the back pointers, :func:`geotrack.closedloop.lattice.lattice_bytes`).

The finer lattice is flown by giving the strategy registry an ``oracle-path``
factory with that lattice for the second pass (this process only).

Run: ``.venv/bin/python benchmarks/bench_oracle_path.py [--maps dense,canyon] [--runs 6]
[--duration 240] [--cell 7] [--headings 48]``
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_tracking import mission_setup  # noqa: E402

from geotrack.closedloop import FixedWing, SimConfig, simulate  # noqa: E402
from geotrack.closedloop import strategies as registry  # noqa: E402
from geotrack.closedloop.lattice import LatticeConfig, lattice_bytes  # noqa: E402
from geotrack.closedloop.setup import default_start, target_motion  # noqa: E402
from geotrack.closedloop.strategies.oracle_path import OraclePath, OraclePathConfig  # noqa: E402
from geotrack.experiments.stats import mean_interval, paired_difference  # noqa: E402
from geotrack.limits import format_bytes  # noqa: E402


def fly(name: str, lattice: LatticeConfig, runs: int, duration: float) -> tuple[list, list]:
    """Fractions seen and wall times (s) of oracle-path over ``lattice`` on ``runs`` motions."""
    _, world, base = mission_setup(name, 400.0)
    network = base.roads
    sim = SimConfig(duration_s=duration, aircraft=FixedWing(base.airspeed_mps))
    config = OraclePathConfig(lattice)
    registry.REGISTRY["oracle-path"] = lambda w, c, s, t: OraclePath(w, c, s, t, config)
    seen, walls = [], []
    for i in range(runs):
        cfg = base.replace(seed=i)
        track = target_motion(
            world, default_start(world), duration, cfg, np.random.default_rng(i), roads=network
        )
        t0 = time.perf_counter()
        run = simulate(world, track, cfg, sim, ("oracle-path",)).runs["oracle-path"]
        walls.append(time.perf_counter() - t0)
        seen.append(float(run.seen_any.mean()))
    return seen, walls


def main() -> None:
    """Run the comparison per map and print it."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", default="dense,canyon")
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--duration", type=float, default=240.0)
    ap.add_argument("--cell", type=float, default=7.0, help="finer lattice's cell (m)")
    ap.add_argument("--headings", type=int, default=48, help="finer lattice's headings")
    args = ap.parse_args()
    coarse, fine = LatticeConfig(), LatticeConfig(cell_m=args.cell, n_headings=args.headings)
    print(f"load {os.getloadavg()[0]:.1f} at the start")
    for name in args.maps.split(","):
        a, ta = fly(name, coarse, args.runs, args.duration)
        b, tb = fly(name, fine, args.runs, args.duration)
        d = paired_difference(np.asarray(b), np.asarray(a))
        for label, lat, v, t in (("default", coarse, a, ta), ("finer", fine, b, tb)):
            m = mean_interval(np.asarray(v))
            w = 2 * math.ceil(400.0 / lat.cell_m) + 1
            steps = math.ceil(args.duration / lat.step_s)
            mem = lattice_bytes(steps, w, lat.n_headings, round(lat.step_s / 0.5))
            print(
                f"{name} {label} ({lat.cell_m:g} m, {lat.n_headings} headings): "
                f"{m.mean:.3f} [{m.low:.3f}, {m.high:.3f}], "
                f"{np.median(t):.1f} s per mission (median), {format_bytes(mem)} per UAV"
            )
        print(f"{name} finer - default: {d.mean:+.4f} [{d.low:+.4f}, {d.high:+.4f}]")
    print(f"load {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
