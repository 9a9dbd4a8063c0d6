"""The demo's story in three lines: what circling the target sees, what the plan sees, and
how long each closed-loop strategy kept a moving target in view.

:func:`track_paired` runs the closed loop's paired evaluation in this process
(:func:`geotrack.experiments.evaluation.runs.fly_runs`: a few target walks, the
orbit circling the target and the receding-horizon planner each flown on
every walk) and summarises it with the evaluation's statistics
(:func:`geotrack.experiments.evaluation.report.summarise`: Student t 95 %
intervals on the per-run fractions of time seen and on their paired
differences); :class:`DemoStory` tells the result.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from geotrack.closedloop import FixedWing, SimConfig
from geotrack.closedloop.config import BEST_FLYABLE
from geotrack.errors import InputError
from geotrack.experiments.evaluation.report import summarise, summary_markdown, tracks_geojson
from geotrack.experiments.evaluation.runs import fly_runs
from geotrack.experiments.evaluation.spec import BASELINE, EvaluationSpec
from geotrack.outputs import add_files
from geotrack.outputs.atomic import write_json
from geotrack.planner.result import Plan

if TYPE_CHECKING:
    from geotrack.world import World

#: The strategy the demo's closed loop compares with circling the target.
TRACKER = BEST_FLYABLE

#: The compass point (of 8) of a bearing in degrees clockwise from north.
_COMPASS = (
    "north",
    "north-east",
    "east",
    "south-east",
    "south",
    "south-west",
    "west",
    "north-west",
)


def track_paired(
    world: World,
    plan: Plan,
    duration_s: float,
    n_runs: int,
    *,
    progress: Callable[[float], object] | None = None,
) -> tuple[dict, pd.DataFrame]:
    """Circling the target and the horizon planner, closed loop, on ``n_runs`` target walks.

    Parameters
    ----------
    world : World
        The map the plan was made in, built from files (its :attr:`~World.source`
        is recorded in the result's ``evaluation``).
    plan : Plan
        Gives the start of the walks (its target), the planner options (the
        sensor range among them), the UAVs' airspeed and the seed of walk 0.
    duration_s : float
        Length of each walk and mission (s).
    n_runs : int
        Number of walks; walk ``i`` is seeded by the plan's seed + ``i``.
    progress : callable, optional
        Called with the simulated seconds of each finished loop segment.

    Returns
    -------
    summary : dict
        :func:`geotrack.experiments.evaluation.report.summarise` of the runs
        (strategies ``"centred"`` and ``"horizon"``), with ``wall_s`` (s).
    tracks : DataFrame
        Every logged position of the runs
        (:data:`geotrack.experiments.evaluation.spec.TRACK_COLUMNS`).
    """
    start = time.perf_counter()
    if world.source is None:
        raise InputError("the demo's closed loop needs a World built from files (World.source)")
    config = plan.config
    spec = EvaluationSpec(
        world.source,
        (float(plan.target_xy[0]), float(plan.target_xy[1])),
        n_runs,
        seed=config.seed,
        strategies=(BASELINE, TRACKER),
        plan_config=config,
        sim_config=SimConfig(duration_s=duration_s, aircraft=FixedWing(config.airspeed_mps)),
    )
    table, tracks = fly_runs(world, spec, range(n_runs), progress=progress)
    return summarise(table, spec) | {"wall_s": time.perf_counter() - start}, tracks


@dataclass(frozen=True)
class DemoStory:
    """What the demo shows, from a plan and (optionally) its closed-loop comparison.

    Attributes
    ----------
    plan : Plan
        The demo's plan.
    tracking : dict or None
        :func:`track_paired` of the plan, or None (no closed-loop line).
    """

    plan: Plan
    tracking: dict | None = None

    def lines(self) -> list[str]:
        """Two or three lines: the centred orbit, the plan, and (with tracking) the loop."""
        p, cfg = self.plan, self.plan.config
        shift = p.centre_xy - p.target_xy
        bearing = float(np.degrees(np.arctan2(shift[0], shift[1])) % 360.0)
        where = _COMPASS[int((bearing + 22.5) // 45) % 8]
        gain = 100.0 * (p.visibility_optimised - p.visibility_initial)
        lines = [
            f"circling the target, {p.n_uavs} UAV(s) see {p.visibility_initial:.0%} of where it "
            f"can be {cfg.t_opt_s:g} s later (the {cfg.r_tgt_m:.0f} m target region)",
            f"geotrack's orbit ({cfg.method}), its centre {np.hypot(*shift):.0f} m {where}, "
            f"sees {p.visibility_optimised:.0%} ({gain:+.0f} points)",
        ]
        if self.tracking is not None:
            lines.append(tracking_line(self.tracking))
        return lines


def tracking_line(tracking: dict) -> str:
    """The closed-loop line: both fractions of time seen and their paired difference with CI.

    Parameters
    ----------
    tracking : dict
        :func:`track_paired` output.

    Returns
    -------
    str
        E.g. ``"tracking the target on 120 s walks (each walk flown by both):
        horizon keeps it in view 93% of the time vs circling 78% (paired
        difference +15.2 points [+9.8, +20.6], 95 % CI, 10 runs)"``.
    """
    m = tracking["strategies"]
    seen, circling = m[TRACKER]["fraction_seen"], m[BASELINE]["fraction_seen"]
    d = m[TRACKER]["vs_centred"]
    if d["ci_low"] is None:  # one run: no interval
        spread = "no interval from one run"
    else:
        spread = f"[{100 * d['ci_low']:+.1f}, {100 * d['ci_high']:+.1f}], 95 % CI"
    duration = tracking["evaluation"]["simulation"]["duration_s"]
    return (
        f"tracking the target on {duration:.0f} s walks (each walk flown by both): "
        f"{TRACKER} keeps it in view {seen['mean']:.0%} of the time vs circling "
        f"{circling['mean']:.0%} (paired difference {100 * d['mean']:+.1f} points "
        f"{spread}, {d['n']} runs)"
    )


#: The demo's own document in its output folder (the report reads it).
DEMO_JSON = "demo.json"


def write_demo_files(
    out: str | os.PathLike,
    world: World,
    story: DemoStory,
    tracks: pd.DataFrame | None = None,
) -> dict[str, Path]:
    """Add the demo's story (``demo.json``) and the closed loop's tracks to its output set.

    Parameters
    ----------
    out : path-like
        The demo's output folder (the plan's set, already written).
    world : World
        Gives the tracks' lon/lat.
    story : DemoStory
        What the demo printed.
    tracks : DataFrame, optional
        :func:`track_paired`'s tracks, written as ``tracks.geojson``
        (:func:`geotrack.experiments.evaluation.report.tracks_geojson`).

    Returns
    -------
    dict of str to Path
        The files added (:func:`geotrack.outputs.add_files`).
    """
    doc: dict = {"story": story.lines(), "tracking": story.tracking}
    if story.tracking is not None:
        doc["tracking_summary"] = summary_markdown(story.tracking)
    writers = {DEMO_JSON: lambda p: write_json(p, doc)}
    if tracks is not None:
        runs = sorted(int(r) for r in tracks["run"].unique())
        geojson = tracks_geojson(tracks, world, runs)
        writers["tracks.geojson"] = lambda p: write_json(p, geojson)
    return add_files(out, writers)
