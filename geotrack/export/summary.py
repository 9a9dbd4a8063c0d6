"""A plan's summary for people: the lines ``geotrack plan`` prints (:func:`plan_summary`)."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from geotrack.planner.result import Plan


def plan_summary(plan: Plan, files: Sequence[str | os.PathLike]) -> str:
    """A few lines: centre, phases, visibility and cost, clearance, times, files.

    Parameters
    ----------
    plan : Plan
        The plan.
    files : sequence of path-like
        Files written.

    Returns
    -------
    str
        The summary (no trailing newline); the same numbers as ``plan.json``.
    """
    cfg = plan.config
    shift = plan.centre_xy - plan.target_xy
    bearing = np.degrees(np.arctan2(shift[0], shift[1])) % 360.0  # clockwise from north
    phases = ", ".join(f"{p:.0f}°" for p in np.degrees(plan.phases_rad))
    t = plan.timing_s
    coverage = plan.extra.get("coverage", {"area_m2": float("nan")})
    return "\n".join(
        [
            f"target   {plan.target_lonlat[0]:.6f}, {plan.target_lonlat[1]:.6f} (lon, lat)",
            f"centre   {plan.centre_lonlat[0]:.6f}, {plan.centre_lonlat[1]:.6f}"
            f" ({np.hypot(*shift):.1f} m from the target, bearing {bearing:.0f}°)",
            f"orbit    radius {plan.radius_m:.0f} m at {plan.altitude_m:.1f} m AMSL,"
            f" counter-clockwise; clearance {plan.clearance_m:.1f} m",
            f"UAVs     {plan.n_uavs}, phases {phases}",
            f"seen     {plan.visibility_initial:.1%} -> {plan.visibility_optimised:.1%}"
            f" of the target region, initial -> optimised orbit ({cfg.method},"
            f" {cfg.los} line of sight; plan.json visibility)",
            f"cost     {plan.cost_eq23_initial:.1f} -> {plan.cost_eq23_optimised:.1f} m"
            f" ({plan.cost_change_pct / 100:+.1%}, {plan.cost_definition})",
            f"sensor   {cfg.sensor.describe()}",
            f"unknown  {plan.unknown_initial:.1%} -> {plan.unknown_optimised:.1%} of the sight"
            f" lines leave the map's coverage ({coverage['area_m2'] / 1e6:.3g} km²), counted as"
            f" {'not seen' if cfg.unknown == 'blocked' else 'open sky'} (--unknown {cfg.unknown})",
            *(f"note     {note}" for note in plan.notes),
            f"time     plan {t.get('plan', 0.0):.2f} s, map load {t.get('load', 0.0):.2f} s",
            "wrote    " + ", ".join(str(f) for f in files),
        ]
    )
