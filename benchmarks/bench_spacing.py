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

Run (the "before" code: the commit before the rule, e.g. unpacked with ``git archive``
next to a ``shared`` link and put first on ``PYTHONPATH``)::

    nice -n 5 .venv/bin/python benchmarks/bench_tracking.py --runs 6 --duration 120 \\
        --maps dense,nyc,berlin --ranges 400 --strategies horizon,pursuit --out after
    .venv/bin/python benchmarks/bench_spacing.py --before before --after after
"""

from __future__ import annotations

import argparse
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


def main() -> None:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="bench_tracking folder without the rule")
    ap.add_argument("--after", required=True, help="bench_tracking folder with the rule")
    args = ap.parse_args()
    rows = compare(Path(args.before), Path(args.after))
    below = f"< {MIN_SEPARATION_M:g} m"
    print(
        "| map | strategy | runs | seen before | seen after | after - before (95 % CI) | "
        f"closest min / median, runs {below}, mean time {below}: before | ... after |"
    )
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
