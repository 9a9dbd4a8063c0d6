"""The paper's table of a run: ``summary.json`` and ``summary.md``."""

from __future__ import annotations

import math

import pandas as pd

from geotrack.experiments.montecarlo.spec import PAPER, RunSpec
from geotrack.los.costs import percent_change

COST_NOTE = (
    "Absolute costs are not comparable across settings: the costs of eq. 11 and "
    "eq. 23 are in metres of orbit and scale with the orbit radius, the number "
    "of waypoints n_theta and the maps. Compare only the relative change."
)
ORBITS = ("initial", "optimised")
#: The cost columns of a run's table: eq. 11 of UAV 0 and eq. 23 of the fleet (m).
COST_COLUMNS = tuple(f"cost_{eq}_{orbit}" for eq in ("eq11", "eq23") for orbit in ORBITS)


def summarise(table: pd.DataFrame, spec: RunSpec) -> dict:
    """The paper's table for every method x LOS mode of ``table`` (``summary.json``).

    Parameters
    ----------
    table : DataFrame
        Rows of :data:`COLUMNS`.
    spec : RunSpec
        The run they belong to.

    Returns
    -------
    dict
        ``run``, ``paper`` (:data:`PAPER`), ``note`` and ``groups``: per method
        and LOS mode the scenario count, failures, the mean costs (m) of eq. 11
        (UAV 0 alone) and eq. 23 (the fleet; the paper's cost, equal to eq. 11
        for one UAV), the change of the mean eq. 23 cost (%, negative = better,
        as the paper's -3.68 %), the mean of the per-scenario changes (%),
        plan time mean / sd (ddof 1) / min / max (s), and mean visibility
        (fraction seen by at least one UAV) initial / optimised / gain (0..1).
    """
    groups = []
    for method in spec.methods:
        for los in spec.los:
            g = table[(table["method"] == method) & (table["los"] == los)]
            ok = g[g["status"] == "ok"]
            means = {c: float(ok[c].mean()) if len(ok) else math.nan for c in COST_COLUMNS}
            t = ok["plan_time_s"]
            groups.append(
                {
                    "method": method,
                    "los": los,
                    "n_scenarios": int(len(g)),
                    "n_failed": int(len(g) - len(ok)),
                    **{f"{c}_mean": v for c, v in means.items()},
                    "cost_change_pct": percent_change(
                        means["cost_eq23_initial"], means["cost_eq23_optimised"]
                    ),
                    "cost_change_pct_mean": float(ok["cost_change_pct"].mean()),
                    "time_mean_s": float(t.mean()),
                    "time_sd_s": float(t.std(ddof=1)) if len(t) > 1 else math.nan,
                    "time_min_s": float(t.min()),
                    "time_max_s": float(t.max()),
                    "visibility_initial_mean": float(ok["visibility_initial"].mean()),
                    "visibility_optimised_mean": float(ok["visibility_optimised"].mean()),
                    "visibility_gain_mean": float(ok["visibility_gain"].mean()),
                    "centre_shift_m_mean": float(ok["centre_shift_m"].mean()),
                }
            )
    return {"run": spec.to_dict(), "paper": dict(PAPER), "note": COST_NOTE, "groups": groups}


def summary_markdown(summary: dict, *, wall_s: float | None = None, machine: str = "") -> str:
    """The text of ``summary.md``: the paper's column beside one per method x LOS mode.

    Parameters
    ----------
    summary : dict
        :func:`summarise` output (NaN replaced by None).
    wall_s : float, optional
        Wall time of the run (s), shown in the header.
    machine : str
        Where it ran, shown in the header.

    Returns
    -------
    str
        Markdown: header, table (costs in m, times in s, visibility 0..1) and
        the notes on the LOS modes and on cost units.
    """
    run = summary["run"]
    paper = summary["paper"]
    groups = summary["groups"]

    if run["n_uavs"] == 1:  # eq. 23 is eq. 11: one pair of rows, as the paper's
        kinds = [("eq11", "mean cost (eq. 11)")]
    else:  # the paper's Monte-Carlo has one UAV: its column has no fleet figures
        paper = {k: v for k, v in paper.items() if not k.startswith("cost_")}
        kinds = [
            ("eq23", "mean cost of the fleet (eq. 23)"),
            ("eq11", "mean cost of UAV 0 (eq. 11)"),
        ]
    names = {"initial": "original", "optimised": "optimised"}
    costs = [
        (f"{what}, {names[orbit]} orbit (m)", f"cost_{eq}_{orbit}_mean", ",.0f")
        for eq, what in kinds
        for orbit in ORBITS
    ]
    rows = [
        ("scenarios", "n_scenarios", "d"),
        ("failed (infeasible)", "n_failed", "d"),
        *costs,
        ("change of the mean cost (%)", "cost_change_pct", "+.2f"),
        ("mean of per-scenario changes (%)", "cost_change_pct_mean", "+.2f"),
        ("planning time, mean (s)", "time_mean_s", ".3f"),
        ("planning time, sd (s)", "time_sd_s", ".3f"),
        ("planning time, min (s)", "time_min_s", ".3f"),
        ("planning time, max (s)", "time_max_s", ".3f"),
        ("mean visibility (seen by >= 1 UAV), original orbit", "visibility_initial_mean", ".3f"),
        ("mean visibility (seen by >= 1 UAV), optimised orbit", "visibility_optimised_mean", ".3f"),
        ("mean visibility gain", "visibility_gain_mean", "+.4f"),
        ("mean centre shift (m)", "centre_shift_m_mean", ".1f"),
    ]
    head = ["", f"Kim & Kim ({paper['platform']})"] + [
        f"geotrack {g['method']} / {g['los']}" for g in groups
    ]
    lines = [
        f"# Monte-Carlo: {run['n_scenarios']} random scenarios",
        "",
        f"seed {run['seed']}, {run['n_uavs']} UAV(s), terrain: "
        f"{'yes' if run['terrain'] else 'no'}" + run_settings(run, machine, wall_s),
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for label, key, fmt in rows:
        cells = [label, format_value(paper.get(key, math.nan), fmt)]
        cells += [format_value(g[key], fmt) for g in groups]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "The paper's column is its centre update (eq. 20) with its approximate "
        "line of sight. geotrack's LOS mode is the model its optimiser used; "
        "every cost and visibility above is then measured with exact line of "
        "sight, and every column reports the same costs (the paper's eq. 11 "
        "and eq. 23, whatever the optimiser minimised) and the same visibility "
        "(the fraction seen by at least one UAV), so the columns compare "
        "orbits, not models. The change is that of the paper's cost (eq. 23; "
        "eq. 11 for one UAV); a negative change is a cheaper (better) orbit. "
        "Planning time is per scenario and method, world construction excluded.",
        "",
        summary["note"],
        "",
    ]
    return "\n".join(lines)


def format_value(v: float | None, fmt: str) -> str:
    """A summary's number as text, ``n/a`` for a missing one (None or NaN).

    >>> format_value(0.25, "+.3f"), format_value(None, ".1f")
    ('+0.250', 'n/a')
    """
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)


def run_settings(run: dict, machine: str, wall_s: float | None) -> str:
    """The end of a summary's header: the ``--set`` values, where it ran, its wall time.

    >>> run_settings({"config": {"n_ground": 300}}, "2 workers", 12.04)
    ', n_ground = 300; 2 workers; wall time 12.0 s'
    """
    return (
        "".join(f", {k} = {v}" for k, v in run.get("config", {}).items())
        + (f"; {machine}" if machine else "")
        + (f"; wall time {wall_s:.1f} s" if wall_s is not None else "")
    )


def json_safe(obj: object) -> object:
    """Replace NaN by None (strict JSON)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, float) and math.isnan(obj):
        return None
    return obj
