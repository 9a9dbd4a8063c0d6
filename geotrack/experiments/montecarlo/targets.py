"""The Monte-Carlo with ``K`` targets: the assignment planner against ``split`` per scenario.

A run with ``RunSpec.n_targets = K > 1`` draws scenario ``i`` as the paper's
(:func:`~geotrack.experiments.scenarios.random_scenario`), with its own target
and ``K - 1`` more in the open ground around it
(:func:`~geotrack.experiments.scenarios.scenario_targets`: each at a distance
``~ U(30, 400)`` m from the first target in a uniform direction, redrawn until
it is outside every footprint and at least 30 m from the targets before it,
:data:`~geotrack.experiments.montecarlo.spec.TARGET_DISTANCE_M`). Every
scenario is planned, for each method and LOS model, by
:func:`geotrack.planner.fleet.plan_fleet` (``RunSpec.objective``), which also
gives the ``split`` baseline on the same samples; each target's fraction seen
is measured with exact lines of sight and the scenario's sensor, as the
single-target Monte-Carlo's visibility. One row per scenario x method x LOS
(:func:`target_columns`); :func:`summarise_targets` pairs planner and split
per scenario (:func:`geotrack.experiments.stats.paired_difference`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
import pandas as pd

from geotrack.errors import InputError
from geotrack.experiments.montecarlo.spec import TARGET_DISTANCE_M, RunSpec
from geotrack.experiments.montecarlo.summary import format_value, run_settings
from geotrack.experiments.scenarios import Scenario, random_scenario, scenario_targets
from geotrack.experiments.stats import CI_METHOD, paired_difference
from geotrack.planner.fleet_result import FleetPlan, objective_value
from geotrack.planner.separation import conflicts

#: What the planner and split figures are, as ``summary.json`` and ``summary.md`` say.
TARGETS_NOTE = (
    "Per target: the fraction of its region (r_tgt around it) seen by at least one UAV of "
    "its group, averaged over the orbit (exact lines of sight, the scenario's sensor). "
    "split: the UAVs divided as evenly as possible, each group on the orbit centred on its "
    "target, not separated (where its orbits share airspace its figures bound a flyable "
    "split's from above). Differences are paired per scenario."
)


def target_columns(n_targets: int) -> list[str]:
    """The columns of a ``K``-target run's table.

    ``planner_t<i>`` / ``split_t<i>``: target ``i``'s fraction seen (0..1);
    ``*_mean`` / ``*_min``: their mean and minimum over the targets;
    ``gain_*``: planner - split; ``spread_m``: the farthest target from the
    first (m); ``layout``: the planner's groups (``{targets}xUAVs``);
    ``search``: exact or local; ``split_feasible``: every split orbit clears
    the obstacles; ``split_separated``: no two split orbits share airspace
    (closer than the planner's separation: split is not separated, the
    planner's groups are); ``plan_time_s``: :func:`~geotrack.planner.fleet.plan_fleet`'s
    time (s, split included).

    >>> target_columns(2)[9:13]
    ['planner_t0', 'planner_t1', 'split_t0', 'split_t1']
    """
    return [
        "index",
        "method",
        "los",
        "n_uavs",
        "n_targets",
        "objective",
        "status",
        "error",
        "n_buildings",
        *(f"{who}_t{i}" for who in ("planner", "split") for i in range(n_targets)),
        "planner_mean",
        "planner_min",
        "split_mean",
        "split_min",
        "gain_mean",
        "gain_min",
        "spread_m",
        "layout",
        "search",
        "n_group_plans",
        "split_feasible",
        "split_separated",
        "plan_time_s",
        "world_time_s",
    ]


def run_targets_chunk(spec: RunSpec, indices: Sequence[int]) -> pd.DataFrame:
    """Plan the ``K``-target scenarios ``indices`` of ``spec`` (a Dask task).

    Returns
    -------
    DataFrame
        Rows of :func:`target_columns`, one per index x method x LOS mode
        (:func:`scenario_rows`).
    """
    rows = []
    for index in indices:
        scenario = random_scenario(spec.seed, int(index), terrain=spec.terrain)
        try:
            targets = scenario_targets(scenario, spec.n_targets, TARGET_DISTANCE_M)
        except InputError as exc:  # no room for K targets among this map's buildings
            rows += [
                {**_head(scenario, spec, m, los), "status": "failed", "error": str(exc)}
                for m in spec.methods
                for los in spec.los
            ]
            continue
        rows += scenario_rows(scenario, targets, spec)
    return pd.DataFrame(rows).reindex(columns=target_columns(spec.n_targets))


def scenario_rows(scenario: Scenario, targets: np.ndarray, spec: RunSpec) -> list[dict]:
    """One scenario's rows: ``targets`` (K, 2) (m) planned for every method and LOS mode.

    Parameters
    ----------
    scenario : Scenario
        The map (its World is built here) and its paper-like config.
    targets : ndarray (K, 2)
        The targets (m, the scenario's CRS).
    spec : RunSpec
        The run (``n_uavs``, ``objective``, ``config``, methods, LOS modes).

    Returns
    -------
    list of dict
        Rows of :func:`target_columns`; a scenario the planner rejects
        (:class:`InputError`, e.g. no feasible layout) is ``status ==
        "failed"`` with the message in ``error``.
    """
    t0 = time.perf_counter()
    world = scenario.world()
    world_s = time.perf_counter() - t0
    from geotrack.planner.fleet import plan_fleet  # deferred: Open3D

    spread = float(np.hypot(*(targets - targets[0]).T).max())
    rows = []
    for method in spec.methods:
        for los in spec.los:
            config = spec.plan_config(scenario.config, method=method, los=los, n_uavs=spec.n_uavs)
            row = {**_head(scenario, spec, method, los), "world_time_s": world_s}
            row["spread_m"] = spread
            try:
                fleet = plan_fleet(world, list(targets), config, objective=spec.objective)
            except InputError as exc:
                rows.append({**row, "status": "failed", "error": str(exc)})
                continue
            rows.append({**row, **_fleet_row(fleet)})
    return rows


def _head(scenario: Scenario, spec: RunSpec, method: str, los: str) -> dict:
    """The columns every row has, planned or not."""
    return {
        "index": scenario.index,
        "method": method,
        "los": los,
        "n_uavs": spec.n_uavs,
        "n_targets": spec.n_targets,
        "objective": spec.objective,
        "n_buildings": len(scenario.buildings),
    }


def _fleet_row(fleet: FleetPlan) -> dict:
    """The columns of one FleetPlan: per-target fractions, their aggregates, the layout."""
    row: dict = {"status": "ok", "error": ""}
    weights = fleet.weights
    for who, fractions in (("planner", fleet.fractions), ("split", fleet.split_fractions)):
        row.update({f"{who}_t{i}": float(v) for i, v in enumerate(fractions)})
        for agg in ("mean", "min"):
            row[f"{who}_{agg}"] = objective_value(fractions, weights, agg)
    for agg in ("mean", "min"):
        row[f"gain_{agg}"] = row[f"planner_{agg}"] - row[f"split_{agg}"]
    row["layout"] = fleet.layout
    row["search"] = str(fleet.search["method"])
    row["n_group_plans"] = int(fleet.search["group_plans"])
    row["split_feasible"] = all(g.feasible for g in fleet.split)
    split = [g.orbit for g in fleet.split]
    row["split_separated"] = not any(
        conflicts(o, split[:i], fleet.separation_m) for i, o in enumerate(split)
    )
    row["plan_time_s"] = float(fleet.timing_s["plan"])
    return row


def summarise_targets(table: pd.DataFrame, spec: RunSpec) -> dict:
    """``summary.json`` of a ``K``-target run: planner against split per method x LOS mode.

    Parameters
    ----------
    table : DataFrame
        Rows of :func:`target_columns`.
    spec : RunSpec
        The run.

    Returns
    -------
    dict
        ``run``, ``distance_m``, ``note``, ``ci_method`` and ``groups``: per
        method and LOS mode the scenario count, failures, the means over the
        scenarios of the per-scenario mean and minimum over targets (planner,
        split; 0..1), the paired differences planner - split of both (mean,
        95 % CI, n, sd), the scenarios where the planner is below split (by
        more than 1e-9), those with an infeasible split orbit and those whose
        split orbits share airspace (not flyable as such), the layouts
        chosen (count per layout) and the plan time mean / sd / min / max (s).
    """
    groups = []
    for method in spec.methods:
        for los in spec.los:
            g = table[(table["method"] == method) & (table["los"] == los)]
            ok = g[g["status"] == "ok"]
            t = ok["plan_time_s"]
            entry: dict = {"method": method, "los": los, "n_scenarios": int(len(g))}
            entry["n_failed"] = int(len(g) - len(ok))
            for agg in ("mean", "min"):
                planner, split = ok[f"planner_{agg}"], ok[f"split_{agg}"]
                entry[f"planner_{agg}"] = float(planner.mean()) if len(ok) else math.nan
                entry[f"split_{agg}"] = float(split.mean()) if len(ok) else math.nan
                entry[f"gain_{agg}"] = paired_difference(planner, split).to_dict()
                entry[f"below_split_{agg}"] = int((planner < split - 1e-9).sum())
            entry["split_infeasible"] = int((~ok["split_feasible"].astype(bool)).sum())
            entry["split_unseparated"] = int((~ok["split_separated"].astype(bool)).sum())
            entry["layouts"] = {str(k): int(v) for k, v in ok["layout"].value_counts().items()}
            entry["time_mean_s"] = float(t.mean()) if len(t) else math.nan
            entry["time_sd_s"] = float(t.std(ddof=1)) if len(t) > 1 else math.nan
            entry["time_min_s"] = float(t.min()) if len(t) else math.nan
            entry["time_max_s"] = float(t.max()) if len(t) else math.nan
            groups.append(entry)
    return {
        "run": spec.to_dict(),
        "distance_m": list(TARGET_DISTANCE_M),
        "note": TARGETS_NOTE,
        "ci_method": CI_METHOD,
        "groups": groups,
    }


def targets_markdown(summary: dict, *, wall_s: float | None = None, machine: str = "") -> str:
    """The text of a ``K``-target run's ``summary.md`` (:func:`summarise_targets` output,
    NaN as None): one column per method x LOS mode."""
    run = summary["run"]

    def ci(d: dict) -> str:
        if d["mean"] is None:
            return "n/a"
        low, high = (format_value(d[k], "+.3f") for k in ("ci_low", "ci_high"))
        return f"{d['mean']:+.3f} ({low} .. {high})"

    rows = [
        ("scenarios", lambda g: str(g["n_scenarios"])),
        ("failed", lambda g: str(g["n_failed"])),
        ("mean over targets, planner", lambda g: format_value(g["planner_mean"], ".3f")),
        ("mean over targets, split", lambda g: format_value(g["split_mean"], ".3f")),
        ("planner - split, mean (95 % CI)", lambda g: ci(g["gain_mean"])),
        ("scenarios below split (mean)", lambda g: str(g["below_split_mean"])),
        ("minimum over targets, planner", lambda g: format_value(g["planner_min"], ".3f")),
        ("minimum over targets, split", lambda g: format_value(g["split_min"], ".3f")),
        ("planner - split, minimum (95 % CI)", lambda g: ci(g["gain_min"])),
        ("scenarios below split (minimum)", lambda g: str(g["below_split_min"])),
        ("split with an infeasible orbit", lambda g: str(g["split_infeasible"])),
        ("split with orbits closer than the separation", lambda g: str(g["split_unseparated"])),
        ("planning time, mean (s)", lambda g: format_value(g["time_mean_s"], ".3f")),
        ("planning time, max (s)", lambda g: format_value(g["time_max_s"], ".3f")),
    ]
    groups = summary["groups"]
    head = ["", *(f"geotrack {g['method']} / {g['los']}" for g in groups)]
    lo, hi = summary["distance_m"]
    lines = [
        f"# Monte-Carlo: {run['n_scenarios']} random scenarios, {run['n_targets']} targets",
        "",
        f"seed {run['seed']}, {run['n_uavs']} UAV(s), objective {run['objective']}, targets "
        f"{lo:g}-{hi:g} m from the scenario's own, terrain: {'yes' if run['terrain'] else 'no'}"
        + run_settings(run, machine, wall_s),
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    lines += ["| " + " | ".join([label, *(cell(g) for g in groups)]) + " |" for label, cell in rows]
    lines += ["", summary["note"], "", f"Intervals: {summary['ci_method']}.", ""]
    for g in groups:
        layouts = ", ".join(f"{k}: {v}" for k, v in g["layouts"].items())
        lines.append(f"Layouts, {g['method']} / {g['los']}: {layouts or 'none'}.")
    lines.append("")
    return "\n".join(lines)
