"""Benchmark: simulated seconds per wall second of the closed loop on the demo city.

One hour (``--duration``) of free target motion (<= 20 m/s) on
``data/demo_city.geojson`` + ``data/demo_dem.tif``, 2 UAVs, the ``paper``
strategy replanning every ``t_opt`` = 5 s (720 replans), LOS every 0.5 s.
Reports the real-time factor and where the wall time goes, with two baselines
run in the same process:

- *planner only*: :func:`geotrack.planner.plan` called on the same observed
  target positions the loop replanned from, with the base ``t_opt`` (the loop
  enlarges the region while the target is lost), i.e. the loop's irreducible
  cost;
- *no planning*: the ``centred`` strategy on the same track (flight dynamics +
  LOS + bookkeeping).

``--motion-study N`` instead measures whether the motion-aware target region
helps: N seeded free walks of ``--duration`` seconds on ``--buildings`` (and
``--dem``), every strategy with and without it, mean fraction of time seen.

``--sensor-study N --max-range M`` (issue 11) runs every strategy on N
seeded free walks without a range limit and with a ``M`` m range (the same
tracks, the planners planning with the sensor they are scored with): mean
fraction of time seen with the standard deviation and a 95 % interval of
the mean.

Run: ``.venv/bin/python benchmarks/bench_simulate.py [--duration 3600] [--n-ground 1000]``
or ``.venv/bin/python benchmarks/bench_simulate.py --motion-study 3 --duration 300
--buildings ../shared/data/nyc_union_square.geojson --dem "" --target-speed 10
--altitude 150 --n-ground 300``, or ``... --sensor-study 10 --max-range 400
--duration 300 --n-ground 300``
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from geotrack.closedloop import SimConfig, simulate
from geotrack.closedloop.walks import free_walk
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.planner import plan
from geotrack.sensor import Sensor
from geotrack.world import World
from geotrack.world.open_ground import open_ground_near, orbit_margin_m

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan import mean_spread  # noqa: E402  (the same summary in both benchmarks)

DATA = Path(__file__).resolve().parents[1] / "data"


def motion_study(world: World, args: argparse.Namespace, start: np.ndarray) -> None:
    """Mean fraction seen per strategy, with and without the motion-aware region."""
    seen: dict[tuple[str, bool], list[float]] = {}
    for seed in range(args.motion_study):
        cfg = _config(args, seed)
        track = _walk(world, args, start, cfg)
        for aware in (False, True):
            names = ("paper", "global") if aware else ("centred", "paper", "global")
            sim_cfg = SimConfig(duration_s=args.duration, motion_aware=aware)
            for name, m in (
                simulate(world, track, cfg, sim_cfg, names).metrics()["strategies"].items()
            ):
                seen.setdefault((name, aware), []).append(m["fraction_seen"])
    for (name, aware), v in seen.items():
        runs = " ".join(f"{x:.3f}" for x in v)
        print(f"{name:<8} motion-aware {aware!s:<5}  mean seen {np.mean(v):.3f}  ({runs})")


def sensor_study(world: World, args: argparse.Namespace, start: np.ndarray) -> None:
    """Mean fraction seen per strategy, without a range limit and with ``--max-range``."""
    seen: dict[tuple[str, str], list[float]] = {}
    sensors = {"none": Sensor(), f"{args.max_range:g} m": Sensor(max_range_m=args.max_range)}
    for seed in range(args.sensor_study):
        base = _config(args, seed)
        track = _walk(world, args, start, base)
        sim_cfg = SimConfig(duration_s=args.duration)
        for label, sensor in sensors.items():
            cfg = base.replace(sensor=sensor)
            runs = simulate(world, track, cfg, sim_cfg, ("centred", "paper", "global"))
            for name, m in runs.metrics()["strategies"].items():
                seen.setdefault((name, label), []).append(m["fraction_seen"])
    for (name, label), v in seen.items():
        print(f"range {label:<6} {name:<8} seen {mean_spread(v)}  ({len(v)} seeds)")


def _walk(world: World, args: argparse.Namespace, start: np.ndarray, cfg: PlanConfig):
    """The free walk of ``--duration`` s from ``start`` seeded by ``cfg.seed``."""
    rng = np.random.default_rng(cfg.seed)
    margin = orbit_margin_m(world, cfg)
    return free_walk(world, start, args.duration, args.target_speed, rng, margin_m=margin)


def _config(args: argparse.Namespace, seed: int) -> PlanConfig:
    return PlanConfig(
        n_uavs=2,
        n_ground=args.n_ground,
        n_theta=args.n_theta,
        target_speed_mps=args.target_speed,
        altitude_m=args.altitude,
        seed=seed,
    )


def main() -> None:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated seconds")
    ap.add_argument("--n-ground", type=int, default=PlanConfig.n_ground, help="planner samples")
    ap.add_argument("--n-theta", type=int, default=PlanConfig.n_theta, help="orbit waypoints")
    ap.add_argument("--motion-aware", action="store_true", help="motion-aware target region")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--buildings", default=str(DATA / "demo_city.geojson"), help="buildings file")
    ap.add_argument("--dem", default=str(DATA / "demo_dem.tif"), help='DEM ("" for none)')
    ap.add_argument("--target-speed", type=float, default=20.0, help="v_tgt (m/s)")
    ap.add_argument("--altitude", type=float, default=PlanConfig.altitude_m, help="AGL (m)")
    ap.add_argument("--motion-study", type=int, default=0, metavar="N", help="seeds to compare")
    ap.add_argument("--sensor-study", type=int, default=0, metavar="N", help="seeds to compare")
    ap.add_argument("--max-range", type=float, default=400.0, help="sensor range (m) of the study")
    args = ap.parse_args()

    world = World.from_files(args.buildings, args.dem or None)
    b = world.bounds
    start = open_ground_near(world, np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2]))
    if args.motion_study:
        motion_study(world, args, start)
        return
    if args.sensor_study:
        sensor_study(world, args, start)
        return
    cfg = _config(args, args.seed)
    t0 = time.perf_counter()
    track = _walk(world, args, start, cfg)
    t_track = time.perf_counter() - t0
    sim_cfg = SimConfig(duration_s=args.duration, motion_aware=args.motion_aware)

    t0 = time.perf_counter()
    run = simulate(world, track, cfg, sim_cfg, ("paper",)).runs["paper"]
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    centred = simulate(world, track, cfg, sim_cfg, ("centred",)).runs["centred"]
    wall_centred = time.perf_counter() - t0
    t0 = time.perf_counter()
    refused = 0
    for xy in run.observed_xy:
        try:
            plan(world, xy, cfg.replace(method="paper"))
        except InputError:  # e.g. an orbit off the DEM: the loop kept its previous orbit
            refused += 1
    wall_plan = time.perf_counter() - t0

    m = run.metrics(sim_cfg.dt_s)
    print(f"{Path(args.buildings).name}: {len(world.buildings)} buildings, "
          f"{world.n_triangles} triangles")  # fmt: skip
    print(f"target track: {args.duration:.0f} s, {track.length_m / 1000:.1f} km "
          f"(generated in {t_track:.2f} s)")  # fmt: skip
    print(f"config: 2 UAVs, paper, t_opt 5 s, v_tgt {args.target_speed:g} m/s, "
          f"n_ground {args.n_ground}, n_theta {args.n_theta}, "
          f"motion-aware {args.motion_aware}")  # fmt: skip
    print(f"replans: {m['n_replans']}, mean {m['replan_time_s'] * 1000:.0f} ms, "
          f"max {m['replan_time_max_s'] * 1000:.0f} ms")  # fmt: skip
    print(
        f"closed loop (paper):  wall {wall:7.1f} s   real-time factor {args.duration / wall:6.1f}x"
    )
    print(f"  time in the planner {run.plan_time_s.sum():7.1f} s "
          f"({run.plan_time_s.sum() / wall:.0%} of the loop)")  # fmt: skip
    print(
        f"baseline planner only:     {wall_plan:7.1f} s   loop / planner = {wall / wall_plan:.2f}"
        f"   ({refused} of {len(run.observed_xy)} replans refused, loop: "
        f"{m['replan_failures']})"
    )
    print(f"baseline centred (no plan): {wall_centred:6.1f} s   "
          f"real-time factor {args.duration / wall_centred:6.0f}x")  # fmt: skip
    print(f"seen: paper {m['fraction_seen']:.1%}, "
          f"centred {centred.metrics(sim_cfg.dt_s)['fraction_seen']:.1%}")  # fmt: skip


if __name__ == "__main__":
    main()
