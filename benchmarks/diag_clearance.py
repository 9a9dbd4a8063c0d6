"""Diagnostic: where does pursuit's flown time below the clearance come from?

Flies ``pursuit`` (2 UAVs, the sensor range ``--range``, default 400 m; run ``i``: seed
``seed0 + i``, the missions of ``diag_pursuit.py``), records every replan's reference (the
:class:`FlightPath` or the orbit rollout it chose, and whether that choice had samples in
cells the airspace grid calls not free), and classifies every logged UAV sample closer to
an obstacle than the planned clearance (``World.clearance`` < ``clearance_m``, as
``time_below_clearance_s``):

- ``start``: the UAV started below the clearance and has not been above it since;
- ``forced``: the planned position at that time is below the clearance on a chord of the
  plan that pursuit's own check (:meth:`Pursuit._blocked`: by default a sample in a cell
  that is not free; with ``check_spacing_m`` the whole chord) calls blocked, or that
  follows one it calls blocked: no free candidate was left, the penalty makes it the
  least bad;
- ``between samples (path)`` / ``between samples (orbit)``: the planned position at that
  time (the reference, linear between score steps) is below the clearance on a chord
  between two free samples that the check passed (and the chord before it): the chord cut
  a corner, for a beam path or an orbit candidate's rollout;
- ``follower``: the planned position clears but the flown one does not (path following
  deviates; the vertical part included: ``climb`` when the flown altitude is below the
  planned one by more than 1 m).

Prints the seconds of UAV time of each class and the share of all UAV time, per map.
``--variants`` takes :class:`PursuitConfig` field overrides as ``diag_pursuit.py``.

Run: ``.venv/bin/python benchmarks/diag_clearance.py [--maps dense,nyc] [--runs 4]
[--duration 120] [--seed0 0] [--variant '{"airspace_cell_m": 2.5}']``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import Counter
from pathlib import Path
from unittest import mock

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_tracking import mission_setup  # noqa: E402
from diag_pursuit import mission_arguments, variant_config  # noqa: E402

from geotrack.closedloop import FixedWing, SimConfig, strategies  # noqa: E402
from geotrack.closedloop.loop import simulate  # noqa: E402
from geotrack.closedloop.setup import default_start, target_motion  # noqa: E402
from geotrack.closedloop.strategies.pursuit import Pursuit  # noqa: E402
from geotrack.io.roads import RoadNetwork  # noqa: E402

CLASSES = (
    "start",
    "forced",
    "between samples (path)",
    "between samples (orbit)",
    "follower",
    "climb",
)


class Recording(Pursuit):
    """Pursuit that logs each replan: (time, reference, kinds chosen, whether pursuit's own
    check (:meth:`Pursuit._blocked`) passes the chord ending at each sample (T + 1, n), the
    fleet's positions)."""

    log: list

    def replan(self, now):  # type: ignore[no-untyped-def]
        """Pursuit's replan, logged with what each UAV chose and which chords are free."""
        path = super().replan(now)
        alt = float(path.xyz[0, 0, 2])
        xy = np.ascontiguousarray(np.swapaxes(path.xyz[:, :, :2], 0, 1))  # (n, T + 1, 2)
        free = np.ones(path.xyz.shape[:2], bool)  # the fleet's own positions: free
        free[1:] = ~self._blocked(xy[:, 0], xy[:, 1:], alt).T  # the chord ending there
        kinds = [kind for kind, _ in self.previous]
        self.log.append((now.t_s, path, kinds, free, now.state.xyz.copy()))
        return path


def classify(world, run, log, clearance_m: float) -> Counter:  # type: ignore[no-untyped-def]
    """Seconds (per class, module docstring) of the logged samples below ``clearance_m``."""
    t, xyz = run.times_s, run.uav_xyz
    dt = float(t[1] - t[0])
    each = world.clearance(xyz.reshape(-1, 3)).reshape(xyz.shape[:2])
    out: Counter = Counter()
    starts = np.array([entry[0] for entry in log])
    start_low = world.clearance(log[0][4]) < clearance_m
    escaped = ~start_low
    for k in range(len(t)):
        escaped |= each[k] >= clearance_m
        for u in np.nonzero(each[k] < clearance_m)[0]:
            # the reference flown up to t: at a replan's own time, the one before it
            r = max(int(np.searchsorted(starts, t[k] - 1e-9, side="right")) - 1, 0)
            _, path, kinds, free, _ = log[r]
            planned = path.position(t[k])[u]
            j = min(int(np.searchsorted(path.times_s, t[k] - 1e-9)), len(path.times_s) - 1)
            if not escaped[u]:
                out["start"] += dt
            elif world.clearance(planned[None])[0] < clearance_m:
                ends_free = bool(free[j, u] and free[max(j - 1, 0), u])
                out[f"between samples ({kinds[u]})" if ends_free else "forced"] += dt
            elif xyz[k, u, 2] < planned[2] - 1.0:
                out["climb"] += dt
            else:
                out["follower"] += dt
    return out


def main() -> None:
    """Fly the runs and print the classes."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mission_arguments(ap)
    ap.add_argument("--variant", default="{}", help="JSON PursuitConfig fields")
    args = ap.parse_args()
    max_range = None if args.range == "none" else float(args.range)
    pc = variant_config(json.loads(args.variant))
    print(f"load {os.getloadavg()[0]:.1f}")
    print("| map | UAV time (s) | below (s) | " + " | ".join(CLASSES) + " |")
    print("|---" * (len(CLASSES) + 3) + "|")
    for name in args.maps.split(","):
        total, below = 0.0, Counter()
        for i in range(args.seed0, args.seed0 + args.runs):
            _, world, config = mission_setup(name, max_range)
            cfg = config.replace(seed=i)
            sim = SimConfig(duration_s=args.duration, aircraft=FixedWing(cfg.airspeed_mps))
            roads = cfg.roads if isinstance(cfg.roads, RoadNetwork) else None
            track = target_motion(
                world, default_start(world), args.duration, cfg, np.random.default_rng(i),
                roads=roads,
            )  # fmt: skip
            log: list = []

            def make(w, c, s, t, log=log):  # type: ignore[no-untyped-def]
                p = Recording(w, c, s, config=pc)
                p.log = log
                return p

            with mock.patch.dict(strategies.REGISTRY, {"pursuit": make}):
                run = simulate(world, track, cfg, sim, ("pursuit",)).runs["pursuit"]
            total += run.uav_xyz.shape[0] * run.uav_xyz.shape[1] * sim.dt_s
            below += classify(world, run, log, cfg.clearance_m)
        cells = " | ".join(f"{below[c]:.1f} ({100 * below[c] / total:.2f} %)" for c in CLASSES)
        print(f"| {name} | {total:.0f} | {sum(below.values()):.1f} | {cells} |", flush=True)
    print(f"load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
