"""The files of a several-target mission: ``metrics.json``, ``summary.md``, ``tracks.geojson``."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

from geotrack.closedloop.outputs import METRICS_JSON, TRACKS_GEOJSON, _line
from geotrack.closedloop.targets_mission import TargetsSimulation
from geotrack.outputs import Inputs, OutputFolder, with_world_sources, write_output_set
from geotrack.outputs.atomic import write_json, write_text

if TYPE_CHECKING:
    from geotrack.world import World

SUMMARY_MD = "summary.md"


def targets_tracks_geojson(sim: TargetsSimulation, world: World) -> dict:
    """GeoJSON FeatureCollection (EPSG:4326) of every strategy's mission after the targets.

    Returns
    -------
    dict
        3-D LineStrings (lon/lat degrees, z AMSL m), per strategy: each target's true
        track (``vehicle`` ``"target"``, ``target`` its id) and its estimate, the last
        observed position at every sample (``vehicle`` ``"estimate"``, ``target``);
        each UAV's track (``vehicle`` ``"uav<i>"``) with the targets of its group at
        every replan (``replan_times_s``, ``targets``: one list of ids per replan).
        Every feature has ``strategy`` and ``times_s`` (one time per vertex, s).
    """
    feats = []
    period = float(sim.plan_config.t_opt_s)
    for name, run in sim.runs.items():
        times = [round(float(t), 3) for t in run.times_s]
        observed = run.observed_xy
        for t, target in enumerate(sim.ids):
            base = {"strategy": name, "target": target, "times_s": times}
            feats.append(_line(world, run.target_xyz[:, t], {**base, "vehicle": "target"}))
            xyz = run.target_xyz[:, t].copy()
            xyz[:, :2] = observed[:, t]
            feats.append(_line(world, xyz, {**base, "vehicle": "estimate"}))
        replans = [round(k * period, 3) for k in range(len(run.groups))]
        for u in range(run.uav_xyz.shape[1]):
            watched = [
                next([sim.ids[t] for t in targets] for targets, uavs in groups if u in uavs)
                for groups in run.groups
            ]
            props = {
                "strategy": name,
                "vehicle": f"uav{u}",
                "times_s": times,
                "replan_times_s": replans,
                "targets": watched,
            }
            feats.append(_line(world, run.uav_xyz[:, u], props))
    doc: dict = {"type": "FeatureCollection", "features": feats}
    if world.source is not None:
        doc["inputs"] = world.source.inputs_document()
    return doc


def targets_summary_md(metrics: dict) -> str:
    """``summary.md``: one row per strategy, the fleet's figures then each target's.

    >>> m = {"targets": [{"id": "a"}, {"id": "b"}], "n_uavs": 3, "simulation": {"duration_s": 60},
    ...      "strategies": {"split": {"mean_fraction_seen": 0.5, "min_fraction_seen": 0.4,
    ...      "all_seen_fraction": 0.3, "fraction_seen": {"a": 0.6, "b": 0.4},
    ...      "longest_loss_s": {"a": 5.0, "b": 9.5}, "regroupings_per_min": 1.0,
    ...      "closest_approach_m": 21.04}}}
    >>> print(targets_summary_md(m).splitlines()[4])
    | split | 0.500 | 0.400 | 0.300 | 1.00 | 21.0 m | 0.600 / 5.0 s | 0.400 / 9.5 s |
    """
    ids = [t["id"] for t in metrics["targets"]]
    head = ["strategy", "mean seen", "min seen", "all seen", "regroupings/min", "closest UAVs"]
    head += [f"{i}: seen / longest loss" for i in ids]
    lines = [
        f"# Several targets: {len(ids)} targets, {metrics['n_uavs']} UAVs, "
        f"{metrics['simulation']['duration_s']:g} s",
        "",
        "| " + " | ".join(head) + " |",
        "|" + " --- |" * len(head),
    ]
    for name, m in metrics["strategies"].items():
        cells = [
            name,
            f"{m['mean_fraction_seen']:.3f}",
            f"{m['min_fraction_seen']:.3f}",
            f"{m['all_seen_fraction']:.3f}",
            f"{m['regroupings_per_min']:.2f}",
            _metres(m.get("closest_approach_m")),
        ]
        cells += [f"{m['fraction_seen'][i]:.3f} / {m['longest_loss_s'][i]:.1f} s" for i in ids]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Fraction of the mission each target is seen by at least one UAV; closest UAVs: the "
        "smallest 3-D distance between two UAVs (docs/strategies.md); one mission "
        "decides nothing (paired runs with confidence intervals: --runs).",
    ]
    return "\n".join(lines) + "\n"


def _metres(value: float | None) -> str:
    """A distance (m) for the table; ``-`` without one (one UAV, or an older metrics.json)."""
    return "-" if value is None or not math.isfinite(value) else f"{value:.1f} m"


def write_targets_outputs(
    sim: TargetsSimulation,
    world: World,
    out_dir: str | os.PathLike | OutputFolder,
    *,
    inputs: Inputs | None = None,
) -> dict[str, Path]:
    """Write ``metrics.json``, ``summary.md`` and ``tracks.geojson`` as one output set.

    Returns
    -------
    dict of str to Path
        ``{"metrics", "summary", "tracks"}``.
    """
    metrics = sim.metrics()
    writers = {
        "metrics": (METRICS_JSON, lambda p: write_json(p, metrics)),
        "summary": (SUMMARY_MD, lambda p: write_text(p, targets_summary_md(metrics))),
        "tracks": (TRACKS_GEOJSON, lambda p: write_json(p, targets_tracks_geojson(sim, world))),
    }
    return write_output_set(out_dir, writers, inputs=with_world_sources(inputs, world))
