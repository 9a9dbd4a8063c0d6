"""Benchmark: what the separation rule between the UAVs of one fleet costs, paired before/after.

Compares two folders written by ``benchmarks/bench_tracking.py`` with the same options
(the same seeds, so run ``i`` of a map flies the same target motion in both: the script
checks the tracks' digests): ``--before``, flown by the code without the rule, and
``--after``, with it (:mod:`geotrack.closedloop.spacing`). Per map and strategy it prints
the mean fraction of time seen before and after, the paired difference after - before
with its 95 % CI, and, recomputed from the logged tracks of every run by the same
function (:func:`~geotrack.closedloop.spacing.closest_approach`), the closest two UAVs
came (smallest and median over the runs), the runs in which they came closer than
:data:`~geotrack.closedloop.spacing.MIN_SEPARATION_M` and the mean time below it.

With ``--targets-before`` / ``--targets-after`` (the ``--json`` files of two
``benchmarks/bench_targets_loop.py`` runs with the same options) it prints the same for the
several-target loop: the mean per-target fraction seen and each run's ``closest_approach_m``
(the code before the rule measured it at the samples only, an upper bound of the
closest approach between them).

Run (the "before" code: the commit before the rule, e.g. unpacked with ``git archive``
next to a ``shared`` link and put first on ``PYTHONPATH``)::

    nice -n 5 .venv/bin/python benchmarks/bench_tracking.py --runs 6 --duration 120 \\
        --maps dense,nyc,berlin --ranges 400 --strategies horizon,pursuit --out after
    .venv/bin/python benchmarks/bench_spacing.py --before before --after after
    nice -n 5 .venv/bin/python benchmarks/bench_targets_loop.py --maps nyc berlin --runs 8 \
        --duration 120 --strategies split horizon pursuit --json targets-after.json
    .venv/bin/python benchmarks/bench_spacing.py --targets-before targets-before.json \
        --targets-after targets-after.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from geotrack.closedloop.spacing import MIN_SEPARATION_M, closest_approach, time_below
from geotrack.experiments.stats import paired_difference


def run_separations(folder: Path) -> pd.DataFrame:
    """Per run and strategy of one evaluation folder: the closest approach (m) and the time
    below the separation (s), from its logged tracks (``parts/tracks-*.parquet``)."""
    tracks = pd.concat(
        [pd.read_parquet(p) for p in sorted((folder / "parts").glob("tracks-*.parquet"))]
    )
    uavs = tracks[tracks["vehicle"].str.startswith("uav")]
    rows = []
    for (run, strategy), g in uavs.groupby(["run", "strategy"]):
        wide = g.pivot(index="t", columns="vehicle", values=["x", "y", "z"])
        names = sorted(g["vehicle"].unique())
        xyz = np.stack([wide[c][names].to_numpy() for c in ("x", "y", "z")], axis=-1)
        t = wide.index.to_numpy(float)
        rows.append(
            {
                "run": run,
                "strategy": strategy,
                "closest_m": closest_approach(t, xyz).distance_m,
                "below_s": time_below(t, xyz),
            }
        )
    return pd.DataFrame(rows)


def compare(before: Path, after: Path) -> list[str]:
    """Markdown rows, one per map folder and strategy found in both."""
    out = []
    for folder in sorted(p for p in after.iterdir() if (p / "runs.parquet").exists()):
        old = before / folder.name
        if not (old / "runs.parquet").exists():
            continue
        a, b = pd.read_parquet(folder / "runs.parquet"), pd.read_parquet(old / "runs.parquet")
        a, b = a[a["status"] == "ok"], b[b["status"] == "ok"]
        sa, sb = run_separations(folder), run_separations(old)
        for strategy in sorted(set(a["strategy"]) & set(b["strategy"])):
            x = a[a["strategy"] == strategy].set_index("run").sort_index()
            y = b[b["strategy"] == strategy].set_index("run").sort_index()
            runs = x.index.intersection(y.index)
            x, y = x.loc[runs], y.loc[runs]
            if not (x["track_digest"] == y["track_digest"]).all():
                raise SystemExit(f"{folder.name}: the runs' target tracks differ before/after")
            d = paired_difference(x["fraction_seen"], y["fraction_seen"])
            ca = sa[sa["strategy"] == strategy].set_index("run").loc[runs]
            cb = sb[sb["strategy"] == strategy].set_index("run").loc[runs]

            def near(c: pd.DataFrame) -> str:
                return (
                    f"{c['closest_m'].min():.1f} / {c['closest_m'].median():.1f} m, "
                    f"{int((c['closest_m'] < MIN_SEPARATION_M).sum())} runs, "
                    f"{c['below_s'].mean():.1f} s"
                )

            out.append(
                f"| {folder.name} | {strategy} | {len(runs)} | {y['fraction_seen'].mean():.3f} "
                f"| {x['fraction_seen'].mean():.3f} | {d.mean:+.3f} [{d.low:+.3f}, "
                f"{d.high:+.3f}] | {near(cb)} | {near(ca)} |"
            )
    return out


def compare_targets(before: Path, after: Path) -> list[str]:
    """Markdown rows, one per map and strategy of two ``bench_targets_loop.py`` JSON files."""
    old, new = json.loads(before.read_text()), json.loads(after.read_text())
    out = []
    for name in sorted(set(old) & set(new)):
        rows_a, rows_b = new[name]["rows"], old[name]["rows"]
        if [r["seed"] for r in rows_a] != [r["seed"] for r in rows_b]:
            raise SystemExit(f"{name}: the runs' seeds differ before/after")
        for strategy in [k for k in rows_a[0] if isinstance(rows_a[0][k], dict)]:
            x = np.array([r[strategy]["mean"] for r in rows_a])
            y = np.array([r[strategy]["mean"] for r in rows_b])
            d = paired_difference(x, y)
            near = []
            for rows in (rows_b, rows_a):
                c = np.array([r[strategy]["closest_approach_m"] for r in rows])
                below = [r[strategy].get("time_below_separation_s") for r in rows]
                mean_below = "–" if None in below else f"{np.mean(below):.1f} s"
                near.append(
                    f"{c.min():.1f} / {np.median(c):.1f} m, "
                    f"{int((c < MIN_SEPARATION_M).sum())} runs, {mean_below}"
                )
            out.append(
                f"| {name} | {strategy} | {len(x)} | {y.mean():.3f} | {x.mean():.3f} | "
                f"{d.mean:+.3f} [{d.low:+.3f}, {d.high:+.3f}] | {near[0]} | {near[1]} |"
            )
    return out


def main() -> None:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", help="bench_tracking folder without the rule")
    ap.add_argument("--after", help="bench_tracking folder with the rule")
    ap.add_argument("--targets-before", help="bench_targets_loop --json file without the rule")
    ap.add_argument("--targets-after", help="bench_targets_loop --json file with the rule")
    args = ap.parse_args()
    rows = []
    if args.before and args.after:
        rows += compare(Path(args.before), Path(args.after))
    if args.targets_before and args.targets_after:
        rows += compare_targets(Path(args.targets_before), Path(args.targets_after))
    below = f"< {MIN_SEPARATION_M:g} m"
    print(
        "| map | strategy | runs | seen before | seen after | after - before (95 % CI) | "
        f"closest min / median, runs {below}, mean time {below}: before | ... after |"
    )
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
