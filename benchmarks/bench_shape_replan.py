"""Benchmark: how long a closed-loop loiter-shape replan takes, now and before the speed-up.

For every map (``--maps``, the maps of ``bench_tracking.py``) the script flies one mission
of ``--strategy`` (default ``global``) with ``--shape`` (default ``auto``), 2 UAVs, the
sensor range ``--range`` (m), ``--duration`` seconds, seed ``--seed`` (the settings of
``bench_loop_shapes.py``), and records every replan's situation (time, observations, fleet,
reference flown). It then replays each situation with the library as it is and with the
replan of the commit ``--baseline`` (the code before the speed-up, loaded from git into
this process: ``shape_search.py`` and ``planner_orbits.py`` of that commit, everything
else shared), alternately (baseline, now, baseline, now...), the first replan of each map
left out of the timings (it warms the caches both share: Embree scene, height grid,
numba). Printed per map: wall and CPU time (``time.process_time``) of a replan, median and
p95, before and now, their ratio, the load average, and how the plans compare on the same
samples: the shape chosen and the visibility (exact, on the replan's samples) of the plan
flown (``shape_search["visibility"]``), now minus before, mean and worst.

The closed loop's fraction of time seen, now vs before, is a paired evaluation:
``bench_loop_shapes.py`` run by the baseline commit (``git archive`` of it) and by this one
on the same runs, compared by ``--compare BEFORE/bench-dir NOW/bench-dir`` (each
``bench_loop_shapes.py --out`` folder), run by run (the same target tracks, checked by
their digests), with the paired 95 % CI.

``--static`` times the static plans instead (``geotrack plan --shape``, both methods, at
the map's default start; before and now twice each, the second timed) and checks that
they are the same plans.

Run: ``.venv/bin/python benchmarks/bench_shape_replan.py [--maps demo,berlin]
[--duration 120] [--seed 0] [--shape auto] [--baseline a074fe1] [--static]``
or ``.venv/bin/python benchmarks/bench_shape_replan.py --compare BEFORE NOW``
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import time
import types
from collections.abc import Iterator
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_tracking import ALL_MAPS, mission_setup  # noqa: E402

from geotrack.closedloop import FixedWing, SimConfig  # noqa: E402
from geotrack.closedloop.loop import run_strategy  # noqa: E402
from geotrack.closedloop.setup import default_start, target_motion  # noqa: E402
from geotrack.closedloop.strategies import planner_orbits  # noqa: E402
from geotrack.config import SHAPE_CHOICES  # noqa: E402
from geotrack.experiments.stats import mean_interval, paired_difference  # noqa: E402
from geotrack.planner import planning, shapes  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: The commit before the loiter-shape replans were sped up (issue 21 part 3).
BASELINE = "a074fe1"


def baseline_module(commit: str, path: str, name: str) -> types.ModuleType:
    """The module at ``path`` (relative to the repository) as it was at ``commit``, loaded
    from git under ``name`` (its imports resolve to the library as it is now)."""
    source = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{commit}:{path}"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    module = types.ModuleType(name)
    module.__file__ = f"{commit}:{path}"
    sys.modules[name] = module  # dataclasses look their module up
    exec(compile(source, module.__file__, "exec"), module.__dict__)
    return module


@contextlib.contextmanager
def baseline_replan(commit: str) -> Iterator[None]:
    """The closed loop's planner replans as at ``commit``: its loiter-shape search
    (``choose_loop``), its ``paper`` / ``global`` replan, and every ellipse building its own
    arc-length table (the shared tables came with the speed-up)."""
    old_search = baseline_module(commit, "geotrack/planner/shape_search.py", "_base_shape_search")
    old_orbits = baseline_module(
        commit, "geotrack/closedloop/strategies/planner_orbits.py", "_base_planner_orbits"
    )
    saved = planning.choose_loop, planner_orbits.Planned.replan, shapes._ellipse_table

    def choose_loop(*args: object, **_: object) -> tuple:  # no warm loops then
        shapes, chosen, info = old_search.choose_loop(*args[:7])
        shapes.found = {}  # what a plan's shape_candidates are read from now
        return shapes, chosen, info

    planning.choose_loop = choose_loop  # type: ignore[assignment]
    planner_orbits.Planned.replan = old_orbits.Planned.replan  # type: ignore[method-assign]
    shapes._ellipse_table = shapes._ellipse_table.__wrapped__  # type: ignore[attr-defined]
    try:
        yield
    finally:
        planning.choose_loop, planner_orbits.Planned.replan, shapes._ellipse_table = saved  # type: ignore[method-assign]


@contextlib.contextmanager
def recording(plans: list) -> Iterator[None]:
    """Every plan the closed loop's planner strategies make, appended to ``plans``."""
    inner = planning.plan  # the planner as it is (the baseline swaps only its shape search)

    def kept(*args: object, **kwargs: object) -> object:
        p = inner(*args, **kwargs)  # type: ignore[arg-type]
        plans.append(p)
        return p

    names = planner_orbits.Planned.replan.__globals__  # the module of the replan in use
    saved = names["plan"]
    names["plan"] = kept
    try:
        yield
    finally:
        names["plan"] = saved


def situations(name: str, args: argparse.Namespace) -> tuple[object, object, list]:
    """One mission's World, strategy and the situation of every replan."""
    _, world, config = mission_setup(name, None if args.range == "none" else float(args.range))
    config = config.replace(shape=args.shape, seed=args.seed)
    sim = SimConfig(duration_s=args.duration, aircraft=FixedWing(config.airspeed_mps))
    track = target_motion(
        world, tuple(default_start(world)), sim.duration_s, config, np.random.default_rng(args.seed)
    )
    seen: list = []
    replan = planner_orbits.Planned.replan

    def kept(self: planner_orbits.Planned, now: object) -> object:
        seen.append(now)
        return replan(self, now)  # type: ignore[arg-type]

    planner_orbits.Planned.replan = kept  # type: ignore[method-assign]
    try:
        run_strategy(world, track, args.strategy, config, sim)
    finally:
        planner_orbits.Planned.replan = replan  # type: ignore[method-assign]
    return world, planner_orbits.Planned(world, args.strategy, config, sim), seen


def timed(strategy: planner_orbits.Planned, now: object) -> tuple[float, float, object]:
    """Wall and CPU time (s) of one replan, and its plan."""
    plans: list = []
    with recording(plans):
        w0, c0 = time.perf_counter(), time.process_time()
        strategy.replan(now)  # type: ignore[arg-type]
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    return wall, cpu, plans[-1]


def flown_visibility(p: object) -> tuple[str, float]:
    """The shape a plan flies and its visibility on the plan's samples (exact)."""
    info = p.extra["shape_search"]  # type: ignore[attr-defined]
    return str(info["chosen"]), float(info["visibility"][info["chosen"]])


def quantiles(values: list[float]) -> str:
    """``median / p95`` (ms)."""
    v = 1000.0 * np.asarray(values)
    return f"{np.median(v):.0f} / {np.quantile(v, 0.95):.0f}"


def measure(name: str, args: argparse.Namespace) -> dict:
    """Replay one mission's replans before and now; times and plans."""
    _, strategy, seen = situations(name, args)
    load = [os.getloadavg()[0]]
    rows: dict[str, list] = {"before": [], "now": []}
    for i, now in enumerate(seen):
        for arm in ("before", "now"):
            with baseline_replan(args.baseline) if arm == "before" else contextlib.nullcontext():
                wall, cpu, p = timed(strategy, now)
            if i > 0:
                rows[arm].append((wall, cpu, *flown_visibility(p)))
    load.append(os.getloadavg()[0])
    out: dict = {"replans": len(rows["now"]), "load": load}
    for arm, r in rows.items():
        out[arm] = {
            "wall": [x[0] for x in r],
            "cpu": [x[1] for x in r],
            "chosen": [x[2] for x in r],
            "visibility": [x[3] for x in r],
        }
    return out


def row(name: str, r: dict) -> str:
    """One markdown row of a map's figures."""
    b, n = r["before"], r["now"]
    dv = np.asarray(n["visibility"]) - np.asarray(b["visibility"])
    same = sum(x == y for x, y in zip(b["chosen"], n["chosen"], strict=True))
    cells = [
        name,
        str(r["replans"]),
        quantiles(b["wall"]),
        quantiles(n["wall"]),
        quantiles(b["cpu"]),
        quantiles(n["cpu"]),
        f"{np.median(b['wall']) / np.median(n['wall']):.1f}x",
        f"{dv.mean():+.4f} / {dv.min():+.4f}",
        f"{same}/{r['replans']}",
        f"{r['load'][0]:.1f} -> {r['load'][1]:.1f}",
    ]
    return "| " + " | ".join(cells) + " |"


def static(name: str, args: argparse.Namespace) -> list[str]:
    """One static plan (``geotrack plan --shape``) per method at the map's default start,
    before and now, twice each alternately (the second timed): wall, CPU, and whether the
    plans agree (the shape chosen and its visibility)."""
    _, world, config = mission_setup(name, None if args.range == "none" else float(args.range))
    target = default_start(world)
    lines = []
    for method in ("paper", "global"):
        cfg = config.replace(shape=args.shape, method=method, seed=args.seed)
        got: dict[str, tuple] = {}
        for arm in ("before", "now", "before", "now"):
            with baseline_replan(args.baseline) if arm == "before" else contextlib.nullcontext():
                w0, c0 = time.perf_counter(), time.process_time()
                p = planning.plan(world, target, cfg)
                got[arm] = (time.perf_counter() - w0, time.process_time() - c0, p)
        (wb, cb, pb), (wn, cn, pn) = got["before"], got["now"]
        same = flown_visibility(pb) == flown_visibility(pn)
        lines.append(
            f"| {name} | {method} | {1000 * wb:.0f} / {1000 * cb:.0f} | {1000 * wn:.0f} / "
            f"{1000 * cn:.0f} | {flown_visibility(pn)[0]} {flown_visibility(pn)[1]:.4f} | "
            f"{'yes' if same else 'NO'} | {os.getloadavg()[0]:.1f} |"
        )
        print(lines[-1], flush=True)
    return lines


def compare(before: Path, now: Path, shape: str) -> None:
    """The fraction of time seen of ``shape`` in two ``bench_loop_shapes.py`` folders, paired
    by run (the same target tracks): before, now, now - before with 95 % CIs."""
    import pandas as pd

    head = "| map | runs | before | now | now - before (paired) |"
    print(head + "\n|---|---|---|---|---|")
    for folder in sorted(p for p in now.iterdir() if p.name.endswith(f"-{shape}")):
        old = before / folder.name
        if not old.is_dir():
            continue
        tables = [
            pd.read_parquet(f / "runs.parquet").query("status == 'ok'").set_index("run")
            for f in (old, folder)
        ]
        runs = tables[0].index.intersection(tables[1].index)
        if not (tables[0].loc[runs, "track_digest"] == tables[1].loc[runs, "track_digest"]).all():
            raise SystemExit(f"{folder.name}: the two evaluations flew different target tracks")
        a, b = (t.loc[runs, "fraction_seen"].to_numpy() for t in tables)
        cells = [mean_interval(a).to_dict(), mean_interval(b).to_dict()]
        d = paired_difference(b, a).to_dict()
        text = [f"{c['mean']:.3f} [{c['ci_low']:.3f}, {c['ci_high']:.3f}]" for c in cells]
        diff = f"{d['mean']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]"
        print(f"| {folder.name} | {len(runs)} | {text[0]} | {text[1]} | {diff} |")


def main() -> None:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", default="demo,berlin", help=f"of {','.join(ALL_MAPS)}")
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shape", default="auto", choices=[s for s in SHAPE_CHOICES if s != "circle"])
    ap.add_argument("--strategy", default="global", choices=["paper", "global"])
    ap.add_argument("--range", default="400", help="sensor range (m), 'none' = unlimited")
    ap.add_argument("--baseline", default=BASELINE, help="the commit before the speed-up")
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "NOW"))
    ap.add_argument("--static", action="store_true", help="time static plans instead")
    args = ap.parse_args()
    if args.compare:
        compare(*args.compare, args.shape)
        return
    if args.static:
        head = "| map | method | before wall / CPU (ms) | now wall / CPU (ms) | chosen, visibility"
        lines = [head + " | same plan | load |", "|---|---|---|---|---|---|---|"]
        for name in args.maps.split(","):
            lines += static(name, args)
        print("\n".join(lines))
        return
    head = ["map", "replans", "wall before p50/p95 (ms)", "wall now p50/p95 (ms)"]
    head += ["CPU before p50/p95 (ms)", "CPU now p50/p95 (ms)", "median speed-up"]
    head += ["visibility now - before, mean / worst", "same shape", "load"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in args.maps.split(","):
        lines.append(row(name, measure(name, args)))
        print(lines[-1], flush=True)
    print(f"{args.strategy} --shape {args.shape}, {args.duration:g} s, seed {args.seed}")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
