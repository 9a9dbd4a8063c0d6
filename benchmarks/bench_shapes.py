"""Loiter shapes against the circle, and how closely a shape's waypoint loop is flown.

Three studies (issue 21, part 3):

``scenarios``
    The paper's Monte-Carlo maps (:func:`geotrack.experiments.scenarios.random_scenario`,
    default :class:`~geotrack.experiments.scenarios.ScenarioParams`: 800 m box cities,
    orbit radius 150 m at 40 m above the tallest roof, r_tgt = 100 m, no sensor range
    limit unless ``--max-range``). On each map the same planner configuration is run
    twice on the same samples (same seed): ``shape="circle"`` and ``shape="auto"``.
    It prints the mean visibility (the share of the target region seen by at least
    one UAV, ``plan.json`` ``visibility.optimised``) of both, the paired difference
    with its 95 % Student t interval (:func:`geotrack.experiments.stats.paired_difference`),
    which shape ``auto`` chose how often, and the median plan times.
``maps``
    The shared real maps (``../shared/data``): New York (Union Square, 67 OSM
    buildings), Berlin (Prenzlauer Berg, 635) and the Cape Town DEM (terrain
    only), ``--targets`` random targets on open ground in the middle half of each map
    (seeded), orbit radius 150 m at 120 m above the target's ground, a 400 m sensor,
    ``unknown="open"`` (the space beyond each map's data taken as empty, as in the
    issue's dense scenario), paired as above over the targets.
``missions``
    A shape's waypoint loop (:func:`geotrack.export.waypoint_loops.waypoint_loop`)
    flown by geotrack's kinematic fixed-wing model (constant airspeed 25 m/s, turn rate
    at most ``v / r_turn``, exact arcs every 0.1 s, no wind) under L1 guidance (Park,
    Deyst & How 2004; ArduPlane's ``AP_L1_Control``: L1 = damping x period x v / pi
    with its defaults 0.75 and 17 s, 101 m), the reference point on the waypoint
    polygon L1 ahead; the loop flown three times from its first waypoint, the
    distance of the track to the shape measured after the first lap. The same
    guidance on the shape itself (no waypoints) separates the autopilot's own lag
    from the waypoints. The loops turn at the vehicle's limit (``--turn-radius``),
    or at ``--loop-turn-radius`` (wider).

Run (from the repository root, one at a time)::

    .venv/bin/python benchmarks/bench_shapes.py scenarios --scenarios 100
    .venv/bin/python benchmarks/bench_shapes.py scenarios --scenarios 100 --uavs 2 --method global
    .venv/bin/python benchmarks/bench_shapes.py scenarios --scenarios 100 --turn-radius 150
    .venv/bin/python benchmarks/bench_shapes.py maps --targets 10
    .venv/bin/python benchmarks/bench_shapes.py missions
    .venv/bin/python benchmarks/bench_shapes.py missions --loop-turn-radius 125
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections import Counter
from pathlib import Path

import numpy as np
import shapely

import geotrack
from geotrack.config import PlanConfig
from geotrack.errors import InfeasibleError
from geotrack.experiments.scenarios import random_scenario
from geotrack.experiments.stats import mean_interval, paired_difference
from geotrack.export.waypoint_loops import waypoint_loop
from geotrack.orbit import Orbit
from geotrack.planner.shapes import Circle, Ellipse, FigureEight, Loop, Racetrack
from geotrack.world import World

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
#: The real maps: file arguments of World.from_files.
MAPS = {
    "NYC Union Square": {"buildings": SHARED / "nyc_union_square.geojson"},
    "Berlin Prenzlauer Berg": {"buildings": SHARED / "berlin_prenzlauer_berg.geojson"},
    "Cape Town DEM": {"dem": SHARED / "capetown_woodstock_dem_utm34s.tif"},
}
#: ArduPlane's L1 defaults (NAVL1_DAMPING, NAVL1_PERIOD s).
L1_DAMPING, L1_PERIOD_S = 0.75, 17.0


def paired_plans(world: World, target: np.ndarray, config: PlanConfig) -> dict | None:
    """The circle's and auto's plans of one target, on the same samples; None if infeasible."""
    try:
        t0 = time.perf_counter()
        circle = geotrack.plan(world, target, config)
        t1 = time.perf_counter()
        auto = geotrack.plan(world, target, config.replace(shape="auto"))
        t2 = time.perf_counter()
    except InfeasibleError:
        return None
    return {
        "circle": circle.visibility_optimised,
        "auto": auto.visibility_optimised,
        "chosen": auto.loop.kind,
        "per_shape": auto.extra["shape_search"]["visibility"],
        "time_circle_s": t1 - t0,
        "time_auto_s": t2 - t1,
    }


def report(rows: list[dict], label: str) -> dict:
    """Print and return the paired figures of ``rows``."""
    circle = np.array([r["circle"] for r in rows])
    auto = np.array([r["auto"] for r in rows])
    diff = paired_difference(auto, circle)
    chosen = Counter(r["chosen"] for r in rows)
    out = {
        "label": label,
        "n": len(rows),
        "circle": mean_interval(circle).to_dict(),
        "auto": mean_interval(auto).to_dict(),
        "auto_minus_circle": diff.to_dict(),
        "auto_below_circle": int(np.sum(auto < circle - 1e-12)),
        "chosen": dict(chosen),
        "median_time_circle_s": float(np.median([r["time_circle_s"] for r in rows])),
        "median_time_auto_s": float(np.median([r["time_auto_s"] for r in rows])),
        "load_average": os.getloadavg(),
    }
    print(
        f"{label}: n = {len(rows)}; circle {circle.mean():.4f}, auto {auto.mean():.4f}; "
        f"auto - circle {diff.mean:+.4f} [{diff.low:+.4f}, {diff.high:+.4f}] (95 %); "
        f"auto below circle {out['auto_below_circle']}; chosen {dict(chosen)}; median plan "
        f"{out['median_time_circle_s']:.2f} s circle, {out['median_time_auto_s']:.2f} s auto"
    )
    return out


def study_scenarios(args: argparse.Namespace) -> dict:
    rows, skipped = [], 0
    for i in range(args.scenarios):
        sc = random_scenario(args.seed, i)
        config = sc.config.replace(
            n_uavs=args.uavs, method=args.method, turn_radius_m=args.turn_radius,
            sensor=geotrack.Sensor(args.max_range),
        )  # fmt: skip
        row = paired_plans(sc.world(), sc.target_xy, config)
        if row is None:
            skipped += 1
            continue
        rows.append(row)
    label = (
        f"scenarios seed {args.seed}, {args.uavs} UAV(s), {args.method}, turn radius "
        f"{args.turn_radius:g} m, sensor {geotrack.Sensor(args.max_range).describe()}"
    )
    out = report(rows, label)
    out["infeasible"] = skipped
    return out


def open_targets(world: World, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``n`` random targets on open ground (outside footprints, on the DEM) in the middle
    half of the map."""
    xmin, ymin, xmax, ymax = world.bounds
    cx, cy, wx, wy = (xmin + xmax) / 2, (ymin + ymax) / 2, (xmax - xmin) / 4, (ymax - ymin) / 4
    found: list[np.ndarray] = []
    while len(found) < n:
        x, y = rng.uniform(cx - wx, cx + wx), rng.uniform(cy - wy, cy + wy)
        on_ground = np.isfinite(world.ground_z(np.array([x]), np.array([y])))[0]
        if on_ground and not world.inside_building(np.array([x]), np.array([y]))[0]:
            found.append(np.array([x, y]))
    return found


def study_maps(args: argparse.Namespace) -> list[dict]:
    results = []
    for name, files in MAPS.items():
        if not all(Path(p).is_file() for p in files.values()):
            print(f"{name}: not available, skipped")
            continue
        world = World.from_files(**files)
        config = PlanConfig(
            n_uavs=args.uavs, method=args.method, radius_m=150.0, altitude_m=120.0,
            sensor=geotrack.Sensor(400.0), unknown="open", seed=args.seed,
            turn_radius_m=args.turn_radius,
        )  # fmt: skip
        rows, skipped = [], 0
        for k, target in enumerate(open_targets(world, args.targets, np.random.default_rng(7))):
            row = paired_plans(world, target, config.replace(seed=args.seed + k))
            if row is None:
                skipped += 1
            else:
                rows.append(row)
        out = report(
            rows, f"{name}, {args.uavs} UAV(s), {args.method}, turn radius {args.turn_radius:g} m"
        )
        out["infeasible"] = skipped
        results.append(out)
    return results


def fly_l1(
    route: np.ndarray, airspeed: float, turn_radius: float, laps: float, dt: float = 0.1
) -> np.ndarray:
    """Track (T, 2) flown along the closed polyline ``route`` (N, 2) by the kinematic fixed wing
    under L1 guidance, from its first point along its first leg."""
    closed = np.vstack([route, route[:1]])
    legs = np.diff(closed, axis=0)
    n_sub = np.maximum(1, np.ceil(np.hypot(*legs.T) / 0.5)).astype(int)
    pts = np.concatenate(
        [closed[i] + legs[i] * (np.arange(m) / m)[:, None] for i, m in enumerate(n_sub)]
    )
    n = len(pts)
    total = float(np.hypot(*legs.T).sum())
    l1 = L1_DAMPING * L1_PERIOD_S * airspeed / math.pi
    pos, psi = pts[0].copy(), math.atan2(legs[0, 1], legs[0, 0])
    idx = 0
    w_max = airspeed / turn_radius
    track = np.empty((int(laps * total / (airspeed * dt)), 2))
    for step in range(len(track)):
        near = (idx + np.arange(200)) % n  # the projection moves forward only
        idx = int(near[np.argmin(np.hypot(*(pts[near] - pos).T))])
        ahead = (idx + np.arange(1, 2 * int(l1 / 0.5) + 400)) % n
        dist = np.hypot(*(pts[ahead] - pos).T)
        far = np.flatnonzero(dist >= l1)
        ref = pts[ahead[far[0] if len(far) else -1]]
        to_ref = ref - pos
        eta = math.atan2(to_ref[1], to_ref[0]) - psi
        eta = math.atan2(math.sin(eta), math.cos(eta))
        omega = 2.0 * airspeed * math.sin(eta) / max(float(np.hypot(*to_ref)), 1e-9)
        omega = min(max(omega, -w_max), w_max)
        chord = airspeed * dt * np.sinc(omega * dt / (2.0 * math.pi))
        mid = psi + 0.5 * omega * dt
        pos = pos + chord * np.array([math.cos(mid), math.sin(mid)])
        psi += omega * dt
        track[step] = pos
    return track


def loop_deviation(loop: Loop, turn_radius: float, airspeed: float = 25.0) -> dict:
    """Distance (m) of the L1-flown tracks to the shape, after the first of three laps: of the
    waypoint loop, and of the shape itself."""
    line = shapely.LineString(loop.along(np.linspace(0.0, loop.length_m, 20001))[0])
    w = waypoint_loop(loop, 0.0)
    lap = int(loop.length_m / (airspeed * 0.1))
    out = {"waypoints": len(w.xy), "spacing_m": w.spacing_m, "chord_m": w.chord_deviation_m}
    dense = loop.along(np.linspace(0.0, loop.length_m, int(loop.length_m / 0.5), endpoint=False))[0]
    for key, route in (("flown_waypoints", w.xy), ("flown_shape", dense)):
        d = shapely.distance(line, shapely.points(fly_l1(route, airspeed, turn_radius, 3.0)[lap:]))
        out[f"{key}_max_m"] = float(d.max())
        out[f"{key}_p99_m"] = float(np.percentile(d, 99))
    return out


def study_missions(args: argparse.Namespace) -> dict:
    r = args.turn_radius if args.loop_turn_radius is None else args.loop_turn_radius
    c = np.zeros(2)
    loops = {  # every one at the turn limit somewhere (b^2 / a = r): the hardest to follow
        "circle (as waypoints)": Circle(Orbit(c, r, 0.0)),
        "ellipse 2:1.41": Ellipse(c, 0.0, semi_major_m=2 * r, semi_minor_m=math.sqrt(2) * r),
        "ellipse 3:1.73": Ellipse(c, 0.0, semi_major_m=3 * r, semi_minor_m=math.sqrt(3) * r),
        "racetrack l = 2 r": Racetrack(c, 0.0, arc_radius_m=r, straight_m=2 * r),
        "racetrack l = 4 r": Racetrack(c, 0.0, arc_radius_m=r, straight_m=4 * r),
        "figure eight R = 2 r": FigureEight(c, 0.0, lobe_radius_m=r, major_radius_m=2 * r),
        "figure eight R = 3 r": FigureEight(c, 0.0, lobe_radius_m=r, major_radius_m=3 * r),
    }  # fmt: skip
    results = {}
    for name, loop in loops.items():
        results[name] = loop_deviation(loop, args.turn_radius)
        d = results[name]
        print(
            f"{name}: {d['waypoints']} waypoints {d['spacing_m']:.1f} m apart (legs within "
            f"{d['chord_m']:.2f} m); flown from the waypoints: max {d['flown_waypoints_max_m']:.2f}"
            f" m (p99 {d['flown_waypoints_p99_m']:.2f}); the shape itself: max "
            f"{d['flown_shape_max_m']:.2f} m (p99 {d['flown_shape_p99_m']:.2f})"
        )
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("study", choices=("scenarios", "maps", "missions"))
    parser.add_argument("--scenarios", type=int, default=100)
    parser.add_argument("--targets", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--uavs", type=int, default=1)
    parser.add_argument("--method", choices=("paper", "global"), default="paper")
    parser.add_argument("--turn-radius", type=float, default=PlanConfig().turn_radius_m)
    parser.add_argument("--max-range", type=float, default=None)
    parser.add_argument(
        "--loop-turn-radius", type=float, help="missions: the loops' tightest turn (m) "
        "[default: --turn-radius, the vehicle's limit]",
    )  # fmt: skip
    parser.add_argument("--json", type=Path, help="Also write the figures to this JSON file.")
    args = parser.parse_args()
    study = {"scenarios": study_scenarios, "maps": study_maps, "missions": study_missions}
    out = study[args.study](args)
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
