"""Diagnostic: pursuit-truth's plan against the lattice's, from the same fleet states.

The loop flies ``oracle-path`` re-planned every ``t_opt`` over the next 30 s of the true
future, committed to its previous paths (``OraclePathConfig(receding_s=30,
receding_commit=True)``, as ``diag_pursuit.py --receding 30c``); at each of its replans
``pursuit`` with the true future as its only particle (``Pursuit(truth=track)``) plans
from the same fleet state. For both plans the script measures the fleet's expected seen
time over pursuit's horizon (s, ``1 - prod_i (1 - p_i)`` summed over pursuit's score
steps) by pursuit's own fans and by exact rays (:func:`geotrack.los.sensing.seen_probability`),
the samples in cells pursuit's airspace grid calls not free, and pursuit's terminal value.
If the lattice's plans score higher by pursuit's own fans, pursuit's beam misses them; if
pursuit refuses them (blocked samples), its airspace rule does.

Run: ``.venv/bin/python benchmarks/diag_pursuit_plans.py [--map dense] [--runs 4]
[--duration 120] [--grid-margin 0]`` (2 UAVs, 400 m sensor; run ``i``: seed ``i``;
``--grid-margin``: the airspace grid's margin, m, as ``diag_pursuit.py --grid-margin``).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from unittest import mock

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_tracking import mission_setup  # noqa: E402
from diag_pursuit import fixed_margin  # noqa: E402

from geotrack.closedloop import FixedWing, SimConfig, airspace, strategies  # noqa: E402
from geotrack.closedloop.loop import simulate  # noqa: E402
from geotrack.closedloop.setup import default_start, target_motion  # noqa: E402
from geotrack.closedloop.strategies.oracle_path import OraclePath, OraclePathConfig  # noqa: E402
from geotrack.closedloop.strategies.planner_orbits import centred_orbit  # noqa: E402
from geotrack.closedloop.strategies.pursuit import Pursuit, flight_altitude  # noqa: E402
from geotrack.io.roads import RoadNetwork  # noqa: E402
from geotrack.los.sensing import seen_probability  # noqa: E402

#: Per replan and plan (pursuit's, the lattice's): fan seen time (s), exact seen time (s),
#: blocked chords (:meth:`Pursuit._blocked`), terminal value (fleet sum).
COLUMNS = ("fans (s)", "rays (s)", "blocked chords", "terminal value")


class BothPlans:
    """Flies the committed 30 s lattice; logs both plans' :data:`COLUMNS` at each replan."""

    def __init__(self, world, plan_config, sim, truth, log: list) -> None:  # type: ignore[no-untyped-def]
        cfg = OraclePathConfig(receding_s=30.0, receding_commit=True)
        self.lattice = OraclePath(world, plan_config, sim, truth, cfg)
        self.pursuit = Pursuit(world, plan_config, sim, truth=truth)
        self.world, self.plan_config, self.truth, self.log = world, plan_config, truth, log

    def replan(self, now):  # type: ignore[no-untyped-def]
        """The lattice's plan (flown); pursuit's planned from the same state."""
        ours, theirs = self.pursuit.replan(now), self.lattice.replan(now)
        p, pc = self.pursuit, self.plan_config
        alt = flight_altitude(centred_orbit(self.world, now.estimate.last_xy, pc).altitude_m)
        sight = p._sight(now, alt)
        times = now.t_s + p.dt_s * np.arange(1, p.n_steps + 1)
        txy = self.truth.position(times)
        target = np.column_stack([txy, self.world.ground_z(*txy.T) + pc.target_height_m])
        row = []
        for plan in (ours, theirs):
            pos = plan.position(times)  # (T, n, 3)
            xy = np.ascontiguousarray(np.swapaxes(pos[..., :2], 0, 1))  # (n, T, 2)
            fans = sight.seen(xy, 0)[..., 0]  # (n, T)
            rays = seen_probability(self.world, pos, target[:, None], pc.sensor, pc.unknown)
            d = xy[:, -1] - xy[:, -2]
            end = p._terminal(xy[:, -1], np.arctan2(d[:, 1], d[:, 0]), sight, sight.weights)
            row += [
                float((1 - np.prod(1 - fans, axis=0)).sum() * p.dt_s),
                float((1 - np.prod(1 - rays, axis=1)).sum() * p.dt_s),
                float(p._blocked(plan.position(now.t_s)[:, :2], xy, alt).sum()),
                float(end.sum()),
            ]
        self.log.append(row)
        return theirs


def main() -> None:
    """Fly the runs and print the means over the replans."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default="dense")
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--grid-margin", type=float, default=None)
    args = ap.parse_args()
    print(f"load {os.getloadavg()[0]:.1f}")
    log: list = []
    factory = {"oracle-path": lambda w, c, s, t: BothPlans(w, c, s, t, log)}
    margin = airspace.grid_margin if args.grid_margin is None else fixed_margin(args.grid_margin)
    with (
        mock.patch.dict(strategies.REGISTRY, factory),
        mock.patch.object(airspace, "grid_margin", margin),
    ):
        for i in range(args.runs):
            _, world, config = mission_setup(args.map, 400.0)
            cfg = config.replace(seed=i)
            sim = SimConfig(duration_s=args.duration, aircraft=FixedWing(cfg.airspeed_mps))
            roads = cfg.roads if isinstance(cfg.roads, RoadNetwork) else None
            start = default_start(world)
            track = target_motion(
                world, start, args.duration, cfg, np.random.default_rng(i), roads=roads
            )
            simulate(world, track, cfg, sim, ("oracle-path",))
    a = np.asarray(log).reshape(len(log), 2, len(COLUMNS))
    print(f"{len(a)} replans; mean per replan over pursuit's horizon")
    print("| plan | " + " | ".join(COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 1) + "|")
    for k, name in enumerate(("pursuit-truth", "lattice 30 s committed")):
        print(f"| {name} | " + " | ".join(f"{v:.2f}" for v in a[:, k].mean(axis=0)) + " |")
    better = (a[:, 1, 0] > a[:, 0, 0] + 0.1).mean()
    print(f"replans where the lattice's plan scores more by pursuit's fans: {better:.2f}")
    print(f"load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
