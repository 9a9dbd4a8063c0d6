"""Plan time and plan quality on paper-like random box cities.

Scenarios come from :func:`geotrack.experiments.scenarios.random_scenario` with its default
:class:`~geotrack.experiments.scenarios.ScenarioParams` (800 m square map of 50 m cells,
occupancy U(0.4, 0.9), box sides U(12, 35) m, heights U(10, 80) m, street
grid rotated U(0, 90°), target within 50 m of the map centre, orbit radius
150 m at 40 m above the tallest roof, r_tgt = 5 s x 20 m/s = 100 m), planned
with n_ground = 1000, n_theta = 72, exact lines of sight unless stated.

For every scenario it times, in this process:

- the baseline: one raw ``RaycastingScene.test_occlusions`` call on the
  72,000 segments of the centred orbit (the unit every plan is measured in);
- ``paper`` with 1 and 2 UAVs, ``global`` with 1 and 2 UAVs (exact LOS);
- ``paper`` with 1 UAV and the approximate LOS (``los="approx"``).

It prints median times (ms) and their ratio to the baseline, the mean cost
improvement over the centred orbit (eq. 11 for one UAV, the joint cost for
two), and how the approximation agrees with the exact cost.

``--check-global N`` also measures the global search against a dense
reference on the first N scenarios: the same planner with a 10 m grid of
centres over the whole search disc (:data:`geotrack.planner.search.GRID_CELLS` =
15) scored on all samples (:data:`geotrack.planner.search.COARSE_SAMPLES`
= n_ground),
1 UAV — a near-exhaustive search about 20x slower.

``--max-range M [M ...]`` instead runs the sensor study (issue 11): on each
scenario, 2 UAVs, ``paper`` and ``global``, without a range limit and with
each range, interleaved in this process; it prints the fraction of the
target region seen by the initial (centred) orbit and by each method's
orbit (mean over the scenarios with the standard deviation and a 95 %
interval of the mean), the plan time with the range limit against
without it (median of the per-scenario ratios), and the time of one
``ExactLos.evaluate`` of the centred orbit (72 x 1000 segments, the planner's
unit of work) with the range limit against without it (interleaved repeats).
The initial orbit is the same for both methods, so "centred" is one column.

Run: ``.venv/bin/python benchmarks/bench_plan.py [--scenarios 100] [--seed 0]
[--check-global 10]`` or ``... --scenarios 20 --max-range 400 250``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import open3d as o3d
from scipy import stats

import geotrack.planner.search as search
from geotrack import plan
from geotrack.config import PlanConfig
from geotrack.experiments.scenarios import random_scenario
from geotrack.los.costs import ExactLos
from geotrack.los.samples import sample_target
from geotrack.orbit import Orbit, altitude_amsl
from geotrack.sensor import Sensor
from geotrack.world import World

#: Repeats of the interleaved ``ExactLos.evaluate`` timing of the sensor study.
EVAL_REPEATS = 7

RUNS = {
    "paper1": {"method": "paper", "n_uavs": 1},
    "paper2": {"method": "paper", "n_uavs": 2},
    "global1": {"method": "global", "n_uavs": 1},
    "global2": {"method": "global", "n_uavs": 2},
    "approx1": {"method": "paper", "n_uavs": 1, "los": "approx"},
}


def raw_occlusion_ms(world, p, repeats: int = 3) -> float:
    """Median time (ms) of one raw Embree call on the centred orbit's K x N segments."""
    uav = p.orbit.replace(centre_xy=p.target_xy).uav_positions(p.theta)[:, 0]
    a = np.repeat(p.samples_xyz, len(uav), axis=0)
    b = np.tile(uav, (len(p.samples_xyz), 1))
    rays = np.hstack([a - world.origin, b - a]).astype(np.float32)
    t = o3d.core.Tensor(rays)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        world.scene.test_occlusions(t, tnear=0.0, tfar=1.0)
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def one_scenario(seed: int, index: int) -> dict:
    """Every run of :data:`RUNS` on one scenario, with the baseline."""
    sc = random_scenario(seed, index)
    world = sc.world()
    cfg = sc.config.replace(n_ground=1000, n_theta=72, los="exact")
    out: dict = {"index": index}
    for name, change in RUNS.items():
        t0 = time.perf_counter()
        p = plan(world, sc.target_xy, cfg.replace(**change))
        out[name] = {
            "ms": 1e3 * (time.perf_counter() - t0),
            "cost": [p.cost_eq23_initial, p.cost_eq23_optimised],
            "joint": [p.extra["cost_joint"]["initial"], p.extra["cost_joint"]["optimised"]],
            "visibility": [p.visibility_initial, p.visibility_optimised],
            "evaluations": p.extra["n_evaluations"],
            "phases_deg": [float(np.degrees(v)) for v in p.phases_rad],
        }
        if name == "approx1":
            out[name]["approx_cost_initial"] = p.extra["approx"]["cost_initial"]
        if name == "paper1":
            out["baseline_ms"] = raw_occlusion_ms(world, p)
    return out


def summarise(rows: list[dict]) -> dict:
    """Medians, ratios, improvements and approx-vs-exact agreement."""
    base = np.array([r["baseline_ms"] for r in rows])
    s: dict = {"n_scenarios": len(rows), "baseline_ms_median": float(np.median(base))}
    for name in RUNS:
        ms = np.array([r[name]["ms"] for r in rows])
        key = "joint" if name.endswith("2") else "cost"
        c = np.array([r[name][key] for r in rows])
        s[name] = {
            "ms_median": float(np.median(ms)),
            "ms_p90": float(np.percentile(ms, 90)),
            "ratio_to_baseline_median": float(np.median(ms / base)),
            "evaluations_median": float(np.median([r[name]["evaluations"] for r in rows])),
            "cost_initial_mean": float(c[:, 0].mean()),
            "cost_optimised_mean": float(c[:, 1].mean()),
            "improvement_pct_mean": float(100 * (1 - c[:, 1].mean() / c[:, 0].mean())),
        }
    for name in ("paper2", "global2"):
        sep = np.array([r[name]["phases_deg"][1] for r in rows])
        s[name]["separation_deg_mean"] = float(np.mean(np.minimum(sep, 360.0 - sep)))
    est = np.array([r["approx1"]["approx_cost_initial"] for r in rows])
    ex = np.array([r["paper1"]["cost"][0] for r in rows])
    s["approx_vs_exact"] = {
        "centred_cost_mean_abs_rel_err": float(np.mean(np.abs(est - ex) / ex)),
        "centred_cost_corr": float(np.corrcoef(est, ex)[0, 1]),
        "planned_exact_cost_approx_over_exact": float(
            np.mean([r["approx1"]["cost"][1] for r in rows])
            / np.mean([r["paper1"]["cost"][1] for r in rows])
        ),
        "time_ratio_median": float(
            np.median([r["approx1"]["ms"] / r["paper1"]["ms"] for r in rows])
        ),
    }
    return s


def check_global(seed: int, n: int) -> dict:
    """Global (default settings) and paper against a dense-grid reference, 1 UAV."""
    rows = []
    defaults = (search.GRID_CELLS, search.COARSE_SAMPLES)
    for i in range(n):
        sc = random_scenario(seed, i)
        world = sc.world()
        cfg = sc.config.replace(n_ground=1000, n_theta=72, n_uavs=1)
        paper = plan(world, sc.target_xy, cfg)
        glob = plan(world, sc.target_xy, cfg.replace(method="global"))
        search.GRID_CELLS, search.COARSE_SAMPLES = 15, cfg.n_ground
        try:
            t0 = time.perf_counter()
            ref = plan(world, sc.target_xy, cfg.replace(method="global"))
            ref_ms = 1e3 * (time.perf_counter() - t0)
        finally:
            search.GRID_CELLS, search.COARSE_SAMPLES = defaults
        rows.append(
            (
                paper.cost_eq23_optimised,
                glob.cost_eq23_optimised,
                ref.cost_eq23_optimised,
                glob.timing_s["plan"],
                ref_ms,
            )
        )
    r = np.array(rows)
    return {
        "n_scenarios": n,
        "paper_over_reference_mean": float(np.mean(r[:, 0] / r[:, 2])),
        "global_over_reference_mean": float(np.mean(r[:, 1] / r[:, 2])),
        "global_within_1pct_of_reference": float(np.mean(r[:, 1] <= 1.01 * r[:, 2])),
        "reference_ms_median": float(np.median(r[:, 4])),
        "global_ms_median": float(1e3 * np.median(r[:, 3])),
    }


def mean_spread(values: list[float]) -> str:
    """``mean ± sd [95 % interval of the mean]`` of ``values`` (Student t)."""
    v = np.asarray(values, dtype=float)
    sd = float(v.std(ddof=1)) if len(v) > 1 else 0.0
    half = float(stats.t.ppf(0.975, len(v) - 1) * sd / np.sqrt(len(v))) if len(v) > 1 else 0.0
    return f"{v.mean():.3f} ± {sd:.3f} [{v.mean() - half:.3f}, {v.mean() + half:.3f}]"


def evaluation_ms(world: World, cfg: PlanConfig, target_xy: np.ndarray, sensors: dict) -> dict:
    """Median ms of one ``ExactLos.evaluate`` of the centred orbit (72 waypoints x n_ground
    samples) per sensor, interleaved over :data:`EVAL_REPEATS` repeats (after a warm-up)."""
    samples = sample_target(world, target_xy, cfg, np.random.default_rng(cfg.seed))
    altitude = altitude_amsl(world, target_xy, cfg.altitude_m, cfg.altitude_ref)
    centred = Orbit.initial(target_xy, cfg.radius_m, altitude, 1, 1)
    uav = centred.waypoints(cfg.n_theta)[:, 0]  # (n_theta, 3): one UAV around the orbit
    models = {name: ExactLos(world, samples, sensor) for name, sensor in sensors.items()}
    times: dict[str, list[float]] = {name: [] for name in models}
    for repeat in range(EVAL_REPEATS + 1):
        for name, model in models.items():
            t0 = time.perf_counter()
            model.evaluate(uav)
            if repeat:
                times[name].append(1e3 * (time.perf_counter() - t0))
    return {name: float(np.median(v)) for name, v in times.items()}


def sensor_study(seed: int, n: int, ranges: list[float]) -> dict:
    """Seen fractions, plan times and evaluation times without a range limit and with each
    of ``ranges`` (m)."""
    sensors = {"none": Sensor(), **{f"{r:g} m": Sensor(max_range_m=r) for r in ranges}}
    seen: dict[tuple[str, str], list[float]] = {}
    ms: dict[tuple[str, str], list[float]] = {}
    evals: dict[str, list[float]] = {}
    for i in range(n):
        sc = random_scenario(seed, i)
        world = sc.world()
        cfg = sc.config.replace(n_ground=1000, n_theta=72, n_uavs=2)
        for name, t in evaluation_ms(world, cfg, sc.target_xy, sensors).items():
            evals.setdefault(name, []).append(t)
        for method in ("paper", "global"):
            for name, sensor in sensors.items():  # interleaved: same load for each
                t0 = time.perf_counter()
                p = plan(world, sc.target_xy, cfg.replace(method=method, sensor=sensor))
                ms.setdefault((method, name), []).append(1e3 * (time.perf_counter() - t0))
                if method == "paper":  # the initial orbit is the same for both methods
                    seen.setdefault(("centred", name), []).append(p.visibility_initial)
                seen.setdefault((method, name), []).append(p.visibility_optimised)
    out: dict = {"n_scenarios": n, "seen": {}, "time_ratio_median": {}, "ms_median": {}}
    out["evaluate_ms_median"] = {name: float(np.median(v)) for name, v in evals.items()}
    out["evaluate_ratio_median"] = {
        name: float(np.median(np.array(v) / np.array(evals["none"])))
        for name, v in evals.items()
        if name != "none"
    }
    for (what, name), v in seen.items():
        out["seen"].setdefault(name, {})[what] = v
    for (method, name), v in ms.items():
        out["ms_median"][f"{method}, {name}"] = float(np.median(v))
        if name != "none":
            ratio = np.array(v) / np.array(ms[method, "none"])
            out["time_ratio_median"][f"{method}, {name}"] = float(np.median(ratio))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the per-scenario rows and the summary here")
    ap.add_argument("--check-global", type=int, default=0, metavar="N")
    ap.add_argument("--max-range", type=float, nargs="+", metavar="M", help="sensor study")
    args = ap.parse_args()
    one_scenario(args.seed + 1, 0)  # warm-up: imports, first BVH builds
    if args.max_range:
        s = sensor_study(args.seed, args.scenarios, args.max_range)
        print(f"{s['n_scenarios']} scenarios, 2 UAVs; fraction of the target region seen")
        for name, by in s["seen"].items():
            for what, v in by.items():
                print(f"  range {name:<7} {what:<8} {mean_spread(v)}")
        for key, r in s["time_ratio_median"].items():
            print(f"  plan time {key}: {r:.3f} x the time without a range limit (median)")
        print("  median ms:", json.dumps({k: round(v, 1) for k, v in s["ms_median"].items()}))
        for key, r in s["evaluate_ratio_median"].items():
            print(f"  one ExactLos.evaluate, {key}: {r:.3f} x without a range limit (median)")
        print("  evaluate median ms:", json.dumps(
            {k: round(v, 2) for k, v in s["evaluate_ms_median"].items()}
        ))  # fmt: skip
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(s, fh, indent=1)
        return
    rows = [one_scenario(args.seed, i) for i in range(args.scenarios)]
    s = summarise(rows)
    print(
        f"{s['n_scenarios']} scenarios; raw Embree, 72k segments: {s['baseline_ms_median']:.1f} ms"
    )
    print(f"{'run':8} {'median ms':>9} {'p90 ms':>7} {'x raw':>6} {'evals':>5} {'improvement':>11}")
    for name in RUNS:
        r = s[name]
        print(
            f"{name:8} {r['ms_median']:9.1f} {r['ms_p90']:7.1f} "
            f"{r['ratio_to_baseline_median']:6.1f} {r['evaluations_median']:5.0f} "
            f"{r['improvement_pct_mean']:10.2f}%"
        )
    for name in ("paper2", "global2"):
        print(f"{name}: mean UAV separation {s[name]['separation_deg_mean']:.1f} deg")
    print("approx vs exact:", json.dumps(s["approx_vs_exact"]))
    if args.check_global:
        s["global_check"] = check_global(args.seed, args.check_global)
        print("global vs dense reference:", json.dumps(s["global_check"]))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"summary": s, "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
