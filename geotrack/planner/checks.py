"""Checks of the planner's inputs, and the message when no orbit is feasible."""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from geotrack.config import ALTITUDE_REFS, LOS_MODES, METHODS, TARGET_MODELS, PlanConfig
from geotrack.crs import crs_label
from geotrack.errors import InfeasibleError, InputError
from geotrack.planner.problem import CIRCLE_SPACING_M, OrbitProblem

if TYPE_CHECKING:
    from geotrack.world import World


def map_name(world: World) -> str:
    """Names of the files the World was read from, for messages."""
    sources = getattr(world.report, "sources", None) or []
    return ", ".join(os.path.basename(str(s)) for s in sources) or "map"


def check_config(config: PlanConfig) -> None:
    """InputError on a parameter outside its domain."""
    checks = [
        (config.n_uavs >= 1, f"n_uavs must be >= 1, got {config.n_uavs}"),
        (config.radius_m > 0, f"radius_m must be > 0, got {config.radius_m}"),
        (config.n_theta >= 4, f"n_theta must be >= 4, got {config.n_theta}"),
        (config.n_ground >= 1, f"n_ground must be >= 1, got {config.n_ground}"),
        (math.isfinite(config.altitude_m), f"altitude_m must be finite, got {config.altitude_m}"),
        (
            config.target_height_m >= 0,
            f"target_height_m must be >= 0, got {config.target_height_m}",
        ),
        (config.max_steps >= 1, f"max_steps must be >= 1, got {config.max_steps}"),
        (
            min(config.n_roof, config.n_ground_sub, config.n_roof_sub) >= 1,
            "n_roof, n_ground_sub and n_roof_sub must be >= 1, got "
            f"{config.n_roof}, {config.n_ground_sub}, {config.n_roof_sub}",
        ),
        (config.r_tgt_m > 0, f"t_opt_s * target_speed_mps must be > 0, got {config.r_tgt_m}"),
        (config.clearance_m >= 0, f"clearance_m must be >= 0, got {config.clearance_m}"),
        (config.step_m is None or config.step_m > 0, f"step_m must be > 0, got {config.step_m}"),
        (config.method in METHODS, f"unknown method {config.method!r}"),
        (config.los in LOS_MODES, f"unknown los {config.los!r}"),
        (config.altitude_ref in ALTITUDE_REFS, f"unknown altitude_ref {config.altitude_ref!r}"),
        (
            config.target_model in TARGET_MODELS,
            f"unknown target_model {config.target_model!r}",
        ),
        (
            config.max_range_m is None or config.max_range_m > 0,
            f"max_range_m must be > 0, got {config.max_range_m}",
        ),
        (
            config.search_radius_m is None or config.search_radius_m > 0,
            f"search_radius_m must be > 0, got {config.search_radius_m}",
        ),
    ]
    if config.radius_range_m is not None:
        lo, hi = config.radius_range_m
        checks.append(
            (0 < lo <= hi, f"radius_range_m must satisfy 0 < r_min <= r_max, got {(lo, hi)}")
        )
    for ok, msg in checks:
        if not ok:
            raise InputError(f"config: {msg}")


def check_target(world: World, target: ArrayLike) -> np.ndarray:
    """The target as (2,) float64, checked against the map."""
    try:
        xy = np.asarray(target, dtype=float).ravel()
    except (TypeError, ValueError):
        xy = np.array([])
    if xy.size != 2 or not np.all(np.isfinite(xy)):
        raise InputError(f"target: expected finite (x, y) in the World CRS, got {target!r}")
    x, y = xy
    xmin, ymin, xmax, ymax = world.bounds
    where = map_name(world)
    if not (xmin <= x <= xmax and ymin <= y <= ymax):
        crs = crs_label(world.crs, short=True)
        raise InputError(
            f"{where}: target ({x:.1f}, {y:.1f}) is outside the map "
            f"[{xmin:.1f}, {xmax:.1f}] x [{ymin:.1f}, {ymax:.1f}] ({crs})"
        )
    if world.inside_building(xy[:1], xy[1:])[0]:
        raise InputError(f"{where}: target ({x:.1f}, {y:.1f}) is inside a building footprint")
    if not np.isfinite(world.ground_z(xy[:1], xy[1:])[0]):
        raise InputError(f"{where}: target ({x:.1f}, {y:.1f}) is outside the DEM")
    return xy


def infeasible_error(prob: OrbitProblem, radius: float, z0: float) -> InfeasibleError:
    """The error when no centre is feasible, with the altitude that would clear.

    The lowest clearing altitude of the centred orbit is the highest obstacle
    surface (``world.surface_z``) within ``clearance_m`` horizontally of the
    circle, plus ``clearance_m`` (then every point of the circle is at least
    ``clearance_m`` above everything within ``clearance_m`` of it).
    """
    cfg = prob.config
    c = cfg.clearance_m
    ring = prob.circle(prob.target, radius)[0]
    offsets = np.linspace(-c, c, max(3, math.ceil(2 * c / CIRCLE_SPACING_M) + 1))
    band = prob.circle(np.tile(prob.target, (len(offsets), 1)), radius + offsets)
    top = float(np.nanmax(prob.world.surface_z(band[..., 0], band[..., 1])))
    need = top + c + CIRCLE_SPACING_M / 2.0
    where = map_name(prob.world)
    if need > prob.altitude:
        return InfeasibleError(
            f"{where}: no orbit of radius {radius:g} m at {prob.altitude:.1f} m AMSL clears the "
            f"obstacles by {c:g} m; the centred orbit needs at least {need:.1f} m AMSL "
            f"({need - z0:.1f} m above the target's ground)"
        )
    if not prob.over_dem(ring[None])[0]:
        dem = getattr(prob.world.terrain, "source", "")
        return InfeasibleError(
            f"{where}: every candidate orbit of radius {radius:g} m leaves the DEM "
            f"{dem} (terrain unknown there); use a smaller radius, "
            "a target further from the DEM's edge or a DEM (or bbox) covering the orbit",
            params=("bbox",),
        )
    return InfeasibleError(
        f"{where}: every candidate orbit of radius {radius:g} m crosses a no-fly zone "
        "or fails the clearance; move the target or change the no-fly zones"
    )
