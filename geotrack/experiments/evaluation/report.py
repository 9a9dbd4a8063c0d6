"""What a paired evaluation reports: statistics, the summary, the figure, the tracks.

:func:`summarise` turns the run table (one row per run x strategy) into
``metrics.json``: per strategy the mean fraction of time seen with its 95 %
confidence interval and the paired difference against ``centred`` with its
interval (:mod:`geotrack.experiments.stats`: Student t on the per-run values
and on the per-run differences), the means of the other metrics, the pooled
distribution of replan times, and the share of the gap between ``centred`` and
each upper reference (``oracle``, ``oracle-path``) that each flyable strategy
closes. :func:`write_results` writes it with
``runs.parquet``, ``summary.md`` (:func:`summary_markdown`),
``comparison.png`` (:func:`plot_comparison`) and ``tracks.geojson``
(:func:`tracks_geojson`) as one output set.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import TYPE_CHECKING, cast

import numpy as np
import pandas as pd

from geotrack.batch.checkpoints import RUN_JSON, is_checkpoint, is_scratch
from geotrack.closedloop.config import REFERENCES
from geotrack.closedloop.metrics import clearance_why
from geotrack.closedloop.plots import COLOURS
from geotrack.experiments.evaluation.spec import BASELINE, EvaluationSpec, load_world
from geotrack.experiments.stats import CI_METHOD, mean_interval, paired_difference
from geotrack.outputs import OutputFolder, Writer, output_folder
from geotrack.outputs.atomic import jsonable, write_json, write_text

if TYPE_CHECKING:
    import os
    from pathlib import Path

    from matplotlib.figure import Figure

    from geotrack.world import World

#: Confidence level of every interval.
LEVEL = 0.95
#: Per-run metrics whose mean metrics.json and summary.md report beside the fraction seen.
MEAN_METRICS = (
    "longest_loss_s",
    "n_losses",
    "n_losses_over_30s",
    "reacquire_mean_s",
    "reacquire_worst_s",
    "mean_range_m",
    "distance_flown_m",
    "replan_failures",
    "time_below_separation_s",
    "time_below_clearance_s",
)
#: File names of the results.
FILES = {
    "runs": "runs.parquet",
    "metrics": "metrics.json",
    "summary": "summary.md",
    "plot": "comparison.png",
    "tracks": "tracks.geojson",
}


def summarise(table: pd.DataFrame, spec: EvaluationSpec) -> dict:
    """The ``metrics.json`` document of a run table.

    Only *complete* runs (every strategy flown without failure) enter the
    statistics, so every strategy is averaged over the same target motions.

    Parameters
    ----------
    table : DataFrame
        :func:`geotrack.experiments.evaluation.run.runs_table` output.
    spec : EvaluationSpec
        The evaluation.

    Returns
    -------
    dict
        ``ci_method``, ``level``, ``n_runs``, ``n_complete``, ``failed`` (rows
        that failed: run, strategy, error), ``strategies`` (per strategy:
        ``reference``, ``fraction_seen`` (mean, CI, sd, n), ``vs_centred``
        (paired difference and CI; absent for ``centred``), the means of
        :data:`MEAN_METRICS`, ``closest_approach_m`` (the smallest over the runs of the
        closest two UAVs came, m; None with one UAV), ``replan_time_s`` (mean, p50, p95, max over
        every replan), ``gap_closed`` (per flyable strategy other than centred and
        per reference flown: the share of the centred -> reference gap in mean
        fraction seen that the strategy closes, :func:`gap_shares`),
        ``horizon_gap_closed`` (horizon's share of the centred -> oracle gap,
        when all three were flown), ``warnings`` (:func:`clearance_summary`),
        ``evaluation`` (the spec).
    """
    good, doc = complete_runs(table, len(spec.strategies), spec.n_runs)
    wide = good.pivot(index="run", columns="strategy", values="fraction_seen")
    for name in spec.strategies:
        g = good[good["strategy"] == name]
        entry: dict = {
            "reference": name in REFERENCES,
            "fraction_seen": mean_interval(g["fraction_seen"], LEVEL).to_dict(),
        }
        if name != BASELINE and BASELINE in wide:
            d = paired_difference(wide[name], wide[BASELINE], LEVEL)
            entry["vs_centred"] = d.to_dict()
        for col in MEAN_METRICS:
            entry[col] = float(g[col].mean()) if len(g) else None
        closest = pd.to_numeric(g["closest_approach_m"], errors="coerce").dropna()
        entry["closest_approach_m"] = float(closest.min()) if len(closest) else None
        times = np.concatenate([np.zeros(0), *(np.asarray(t, float) for t in g["replan_times_s"])])
        entry["replan_time_s"] = {
            k: (float(f(times)) if len(times) else None)
            for k, f in (
                ("mean", np.mean),
                ("p50", lambda v: np.percentile(v, 50)),
                ("p95", lambda v: np.percentile(v, 95)),
                ("max", np.max),
            )
        }
        doc["strategies"][name] = entry
    means = {name: float(wide[name].mean()) for name in wide} if len(wide) else {}
    doc["gap_closed"] = gap_shares(means)
    if "oracle" in doc["gap_closed"].get("horizon", {}):
        doc["horizon_gap_closed"] = doc["gap_closed"]["horizon"]["oracle"]
    doc["warnings"] = clearance_summary(
        table[table["status"] == "ok"], spec.plan_config.clearance_m
    )
    doc["evaluation"] = spec.to_dict()
    return cast("dict", jsonable(doc))


def complete_runs(table: pd.DataFrame, n_strategies: int, n_runs: int) -> tuple[pd.DataFrame, dict]:
    """The rows of the complete runs (every strategy flown without failure) and the start of
    ``metrics.json``: ``ci_method``, ``level``, ``n_runs``, ``n_complete``, ``failed`` (run,
    strategy, error of each failed row), an empty ``strategies``."""
    ok = table[table["status"] == "ok"]
    per_run = ok.groupby("run")["strategy"].nunique()
    complete = sorted(per_run.index[per_run == n_strategies].astype(int))
    doc: dict = {
        "ci_method": CI_METHOD,
        "level": LEVEL,
        "n_runs": n_runs,
        "n_complete": len(complete),
        "failed": [
            {"run": int(r.run), "strategy": r.strategy, "error": r.error}
            for r in table[table["status"] != "ok"].itertuples()
        ],
        "strategies": {},
    }
    return ok[ok["run"].isin(complete)], doc


def gap_shares(means: dict[str, float]) -> dict[str, dict[str, float | None]]:
    """Each flyable strategy's share of the gap between ``centred`` and each reference.

    Parameters
    ----------
    means : dict of str to float
        Mean fraction of time seen per strategy (over the same runs).

    Returns
    -------
    dict
        ``{strategy: {reference: (m_s - m_centred) / (m_ref - m_centred)}}`` for every
        flyable strategy but ``centred`` and every reference in ``means``
        (:data:`~geotrack.closedloop.config.REFERENCES`); ``None`` where the reference
        is no better than ``centred``. Empty without ``centred``.

    Examples
    --------
    >>> gap_shares({"centred": 0.5, "horizon": 0.75, "oracle": 0.875, "oracle-path": 1.0})
    {'horizon': {'oracle': 0.6666666666666666, 'oracle-path': 0.5}}
    """
    if BASELINE not in means:
        return {}
    c = means[BASELINE]
    refs = [r for r in means if r in REFERENCES]
    out: dict[str, dict[str, float | None]] = {}
    for name, m in means.items():
        if name == BASELINE or name in REFERENCES or not refs:
            continue
        out[name] = {r: (m - c) / (means[r] - c) if means[r] > c else None for r in refs}
    return out


def clearance_summary(rows: pd.DataFrame, clearance_m: float) -> list[str]:
    """One sentence when UAVs of some runs flew closer to an obstacle than ``clearance_m``.

    Parameters
    ----------
    rows : DataFrame
        The flown runs (``run``, ``strategy``, ``min_clearance_m``: the smallest
        clearance of the run's UAVs, m).
    clearance_m : float
        The planned clearance (m).

    Returns
    -------
    list of str
        E.g. ``"closed loop: in 7 of 10 runs a UAV came closer to an obstacle than the
        planned clearance of 30 m (closest 28.34 m, strategy centred, run 3) (...)"``;
        empty when none did.
    """
    close = rows[rows["min_clearance_m"] < clearance_m]
    if not len(close):
        return []
    worst = close.loc[close["min_clearance_m"].idxmin()]
    return [
        f"closed loop: in {close['run'].nunique()} of {rows['run'].nunique()} runs a UAV came "
        f"closer to an obstacle than the planned clearance of {clearance_m:g} m (closest "
        f"{float(worst['min_clearance_m']):.2f} m, strategy {worst['strategy']}, run "
        f"{int(worst['run'])}) {clearance_why(str(worst['strategy']))}"
    ]


# ---------------------------------------------------------------------- outputs
def runs_line(metrics: dict) -> str:
    """What the runs were: seeds, UAVs, length, sensor range (``summary.md`` and the figure).

    Examples
    --------
    >>> runs_line({"evaluation": {"seed": 1, "n_runs": 10, "plan_config": {"n_uavs": 2,
    ...     "max_range_m": 400.0}, "simulation": {"duration_s": 120.0}}})
    'seeds 1 .. 10, 2 UAV(s), 120 s each, sensor range 400 m'
    """
    ev = metrics["evaluation"]
    cfg = ev["plan_config"]
    sensor = f"{cfg['max_range_m']:g} m" if cfg["max_range_m"] else "unlimited"
    return (
        f"seeds {ev['seed']} .. {ev['seed'] + ev['n_runs'] - 1}, {cfg['n_uavs']} UAV(s), "
        f"{ev['simulation']['duration_s']:g} s each, sensor range {sensor}"
    )


def summary_markdown(metrics: dict) -> str:
    """The text of ``summary.md``: one row per strategy, the CI method and the gap closed.

    Parameters
    ----------
    metrics : dict
        :func:`summarise` output.

    Returns
    -------
    str
        Markdown.
    """

    def ci(d: dict | None, fmt: str = ".3f", signed: bool = False) -> str:
        if not d or d.get("mean") is None:
            return "–"
        f = ("+" if signed else "") + fmt
        if d.get("ci_low") is None:
            return format(d["mean"], f)
        return f"{d['mean']:{f}} [{d['ci_low']:{f}}, {d['ci_high']:{f}}]"

    def num(v: float | None, fmt: str) -> str:
        return "–" if v is None else format(v, fmt)

    level = round(100 * metrics["level"])
    lines = [
        f"# Closed-loop evaluation: {metrics['n_complete']} paired runs",
        "",
        f"{metrics['n_complete']} of {metrics['n_runs']} runs complete: {runs_line(metrics)}"
        f"; wall time {metrics.get('wall_s', float('nan')):.0f} s.",
        "",
        f"| strategy | fraction of time seen ({level} % CI) | paired difference vs centred "
        f"({level} % CI) | longest loss (s) | losses > 30 s | re-acquire mean / worst (s) "
        "| mean range (m) | closest UAVs (m) | below separation (s) | below clearance (UAV s) "
        "| replan p50 / p95 (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in metrics["strategies"].items():
        label = f"{name} (upper reference, not flyable)" if s["reference"] else name
        rt = s["replan_time_s"]
        p50 = num(None if rt["p50"] is None else 1000 * rt["p50"], ".0f")
        p95 = num(None if rt["p95"] is None else 1000 * rt["p95"], ".0f")
        lines.append(
            f"| {label} | {ci(s['fraction_seen'])} | {ci(s.get('vs_centred'), signed=True)} "
            f"| {num(s['longest_loss_s'], '.1f')} | {num(s['n_losses_over_30s'], '.2f')} "
            f"| {num(s['reacquire_mean_s'], '.1f')} / {num(s['reacquire_worst_s'], '.1f')} "
            f"| {num(s['mean_range_m'], '.0f')} | {num(s.get('closest_approach_m'), '.1f')} "
            f"| {num(s.get('time_below_separation_s'), '.1f')} "
            f"| {num(s.get('time_below_clearance_s'), '.1f')} | {p50} / {p95} |"
        )
    lines += ["", f"Intervals: {metrics['ci_method']}, {level} %."]
    for name, shares in metrics.get("gap_closed", {}).items():
        parts = [
            f"{100 * v:.0f} % of the gap between centred and {ref}"
            for ref, v in shares.items()
            if v is not None
        ]
        if parts:
            lines.append(f"{name} closes " + " and ".join(parts) + " (mean fraction of time seen).")
    if metrics["failed"]:
        lines.append(f"{len(metrics['failed'])} strategy runs failed (left out with their runs).")
    return "\n".join(lines) + "\n"


def plot_comparison(table: pd.DataFrame, metrics: dict) -> Figure:
    """Per-strategy distributions of the fraction seen, and the paired differences vs centred.

    Parameters
    ----------
    table : DataFrame
        ``runs.parquet`` rows.
    metrics : dict
        :func:`summarise` output (means and intervals).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    names = list(metrics["strategies"])
    ok = table[table["status"] == "ok"]
    wide = ok.pivot(index="run", columns="strategy", values="fraction_seen").reindex(columns=names)
    wide = wide.dropna()
    fig = Figure(figsize=(12, 4.8), layout="constrained")
    ax_d, ax_p = fig.subplots(1, 2)
    jitter = np.random.default_rng(0).uniform(-0.12, 0.12, len(wide))
    for k, name in enumerate(names):
        v = 100 * wide[name].to_numpy()
        ax_d.boxplot(v, positions=[k], widths=0.5, showfliers=False)
        ax_d.plot(k + jitter, v, "o", ms=3, alpha=0.6, color=COLOURS.get(name, "k"))
    ax_d.set_xticks(range(len(names)), [_short(n, metrics) for n in names], fontsize=8)
    ax_d.set_ylabel("time seen by >= 1 UAV (%)")
    ax_d.set_title(f"fraction of time seen, {len(wide)} paired runs", fontsize=10)
    others = [n for n in names if n != BASELINE and "vs_centred" in metrics["strategies"][n]]
    for k, name in enumerate(others):
        d = 100 * (wide[name] - wide[BASELINE]).to_numpy()
        ax_p.plot(k + jitter, d, "o", ms=3, alpha=0.5, color=COLOURS.get(name, "k"))
        iv = metrics["strategies"][name]["vs_centred"]
        if iv["ci_low"] is not None:
            lo, hi = 100 * iv["ci_low"], 100 * iv["ci_high"]
            ax_p.errorbar(
                k + 0.3, 100 * iv["mean"], yerr=[[100 * iv["mean"] - lo], [hi - 100 * iv["mean"]]],
                fmt="s", color="k", capsize=4,
            )  # fmt: skip
    ax_p.axhline(0.0, color="0.5", lw=0.8)
    ax_p.set_xticks(range(len(others)), [_short(n, metrics) for n in others], fontsize=8)
    ax_p.set_ylabel("minus centred, same run (percentage points)")
    ax_p.set_title(
        f"paired differences; mean and {round(100 * metrics['level'])} % CI (black)", fontsize=10
    )
    fig.suptitle(f"{metrics['n_complete']} paired runs: {runs_line(metrics)}", fontsize=10)
    return fig


def _short(name: str, metrics: dict) -> str:
    """Axis label: the strategy, marked when it is a reference."""
    return f"{name}\n(reference)" if metrics["strategies"][name]["reference"] else name


def tracks_geojson(tracks: pd.DataFrame, world: World, runs: Sequence[int]) -> dict:
    """GeoJSON FeatureCollection (EPSG:4326) of every vehicle per run and strategy.

    Parameters
    ----------
    tracks : DataFrame
        :data:`TRACK_COLUMNS` rows (m, World CRS).
    world : World
        Gives the lon/lat conversion.
    runs : sequence of int
        The runs to include.

    Returns
    -------
    dict
        One 3-D LineString (lon, lat in degrees with 8 decimals, z AMSL in m
        with 2) per run, strategy and vehicle, properties ``run``,
        ``strategy``, ``vehicle`` and ``times_s``; ``inputs``: the map it was flown
        over (:meth:`~geotrack.world.source.WorldSource.inputs_document`), when the
        World was built from files.
    """
    t = tracks[tracks["run"].isin(list(runs))]
    lon, lat = world.to_lonlat(t["x"].to_numpy(float), t["y"].to_numpy(float))
    t = t.assign(lon=np.round(lon, 8), lat=np.round(lat, 8), z=np.round(t["z"].to_numpy(float), 2))
    feats = []
    for (run, strategy, vehicle), g in t.groupby(["run", "strategy", "vehicle"], sort=True):
        g = g.sort_values("t")
        feats.append(
            {
                "type": "Feature",
                "geometry": {
                    "type": "LineString",
                    "coordinates": g[["lon", "lat", "z"]].to_numpy().tolist(),
                },
                "properties": {
                    "run": int(run),
                    "strategy": strategy,
                    "vehicle": vehicle,
                    "times_s": [round(float(x), 3) for x in g["t"]],
                },
            }
        )
    doc: dict = {"type": "FeatureCollection", "features": feats}
    if world.source is not None:
        doc["inputs"] = world.source.inputs_document()
    return doc


def write_results(
    table: pd.DataFrame,
    tracks: pd.DataFrame,
    metrics: dict,
    spec: EvaluationSpec,
    out_dir: str | os.PathLike | OutputFolder,
) -> dict[str, Path]:
    """Write the evaluation's results as one set (with ``run.json`` and the checkpoints).

    Parameters
    ----------
    table : DataFrame
        :func:`geotrack.experiments.evaluation.run.runs_table` output.
    tracks : DataFrame
        Checkpointed tracks (:data:`geotrack.experiments.evaluation.spec.TRACK_COLUMNS`).
    metrics : dict
        :func:`summarise` output.
    spec : EvaluationSpec
        The evaluation (its World gives lon/lat).
    out_dir : path-like or OutputFolder
        Output folder, or one already entered.

    Returns
    -------
    dict of str to Path
        ``runs``, ``metrics``, ``summary``, ``plot``, ``tracks`` (:data:`FILES`).
    """
    doc = tracks_geojson(tracks, load_world(spec.world), range(spec.n_runs))
    writers: dict[str, Writer] = {
        FILES["runs"]: lambda p: table.to_parquet(p, index=False),
        FILES["metrics"]: lambda p: write_json(p, metrics),
        FILES["summary"]: lambda p: write_text(p, summary_markdown(metrics)),
        FILES["plot"]: functools.partial(plot_comparison(table, metrics).savefig, dpi=110),
        FILES["tracks"]: lambda p: write_json(p, doc),
        RUN_JSON: lambda p: write_json(p, spec.to_dict()),
    }
    with output_folder(out_dir, keep=is_checkpoint, scratch=is_scratch) as folder:
        paths = folder.write(writers)
    return {key: paths[name] for key, name in FILES.items()}
