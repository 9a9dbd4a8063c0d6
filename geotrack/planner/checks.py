"""Checks of the planner's inputs, and the message when no orbit is feasible."""

from __future__ import annotations

import math
import os
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import shapely
from numpy.typing import ArrayLike

from geotrack.config import SHAPES, PlanConfig
from geotrack.crs import LONLAT, bbox_in_crs, lonlat_text
from geotrack.errors import InfeasibleError, InputError
from geotrack.limits import check_memory, memory_budget
from geotrack.orbit import ring_points
from geotrack.planner.problem import CIRCLE_SPACING_M, OrbitProblem
from geotrack.planner.search import COARSE_SAMPLES
from geotrack.planner.shape_search import N_STARTS

if TYPE_CHECKING:
    from geotrack.world import World


def map_name(world: World) -> str:
    """Names of the files the World was read from, for messages."""
    sources = getattr(world.report, "sources", None) or []
    return ", ".join(os.path.basename(str(s)) for s in sources) or "map"


#: Most points :func:`highest_surface_near` samples, and how many per ``surface_z`` call.
BAND_POINTS = 4_000_000
BAND_CHUNK = 500_000
#: Full-sample evaluations the planner may cache beyond the line search's ``2 max_steps``
#: (the centred orbit, the finalists of the global method).
_EXTRA_ORBITS = 8
#: Coarse-sample evaluations of the global method: its grid and pattern polls.
_COARSE_ORBITS = 1_000
#: Coarse-sample evaluations of one loiter shape's search (its grid and compass polls), and
#: its full-sample ones (the finalists, and the exact evaluation of the best).
_SHAPE_COARSE_LOOPS = 1_000
_SHAPE_FULL_LOOPS = 2 * N_STARTS + 2
#: Orbits whose clearance is checked in one batch (the global grid, 3 radii).
_CHECKED_ORBITS = 150
#: Bytes per clearance check point (coordinates, Open3D query, ground, footprint test).
_BYTES_PER_CHECK_POINT = 200
#: Bytes per target or roof sample (coordinates, the footprint test of its draw).
_BYTES_PER_SAMPLE = 200


def plan_memory_bytes(config: PlanConfig) -> float:
    """Estimated peak memory (bytes) of :func:`geotrack.plan` with ``config``, beyond the World.

    The terms, each an upper bound of what the planner holds at once, with
    ``K = n_theta`` waypoints and ``N = n_ground`` samples: the cached
    evaluations (a ``K x N`` bool matrix per orbit, ``2 max_steps + 8``
    orbits; the approximate model adds per-waypoint float64 weights), the
    global method's coarse evaluations on ``min(N, 200)`` samples, the
    temporaries of one batch of four full-sample orbits (the ray results, the
    range test's offsets), step 2 for several UAVs (the joint cost's FFTs,
    ``48 K N`` bytes, or eq. 23's ``K x K`` tables), the approximate model's
    pair tests (``32 K ñ_g ñ_b`` bytes), the clearance check points of a
    batch of 150 orbits (every 2 m along the largest circle) and the samples.

    Parameters
    ----------
    config : PlanConfig
        The planner parameters.

    Returns
    -------
    float
        Bytes.
    """
    k, n = float(config.n_theta), float(config.n_ground)
    approx = config.los == "approx"
    per_pair = 9.0 if approx else 1.0
    cache = (2 * config.max_steps + _EXTRA_ORBITS) * k * n * per_pair
    if config.method == "global":
        cache += _COARSE_ORBITS * k * min(n, COARSE_SAMPLES) * per_pair
    if config.shape != "circle":  # each shape's search (every one of them for auto)
        kinds = len(SHAPES) - 1 if config.shape == "auto" else 1
        shapes = _SHAPE_COARSE_LOOPS * k * min(n, COARSE_SAMPLES) + _SHAPE_FULL_LOOPS * k * n
        cache += kinds * shapes * per_pair
    limited = config.sensor.max_range_m is not None or config.sensor.limits_elevation
    batch = 4 * k * n * (2.0 + (24.0 if limited else 0.0))
    phases = 0.0
    if config.n_uavs > 1:
        joint = config.method == "global" and not approx
        phases = 48.0 * k * n if joint else 24.0 * k * k
    pairs = 0.0
    if approx:
        pairs = 32.0 * k * min(config.n_ground_sub, n) * min(config.n_roof_sub, config.n_roof)
    radii = [config.radius_m, *(config.radius_range_m or ())]
    points = _CHECKED_ORBITS * ring_points(max(radii), CIRCLE_SPACING_M)
    samples = (n + (config.n_roof if approx else 0)) * _BYTES_PER_SAMPLE
    return cache + batch + phases + pairs + points * _BYTES_PER_CHECK_POINT + samples


def check_resources(config: PlanConfig) -> None:
    """Refuse a plan whose estimated peak memory (:func:`plan_memory_bytes`) exceeds the budget.

    Parameters
    ----------
    config : PlanConfig
        The planner parameters (already checked field by field).

    Raises
    ------
    InputError
        The estimate exceeds :func:`geotrack.limits.memory_budget`; the
        message gives the largest ``n_ground`` that fits with this ``n_theta``.
    """
    need = plan_memory_bytes(config)
    if need <= memory_budget():
        return
    lo, hi = 0, config.n_ground  # the largest n_ground that fits, by bisection
    while hi - lo > 1:
        mid = (lo + hi) // 2
        ok = plan_memory_bytes(replace(config, n_ground=mid)) <= memory_budget()
        lo, hi = (mid, hi) if ok else (lo, mid)
    fits = (
        f"with n_theta = {config.n_theta} at most n_ground = {lo} fits"
        if lo >= 1
        else "lower n_theta, radius_m or n_roof_sub"
    )
    check_memory(
        need,
        f"a plan with n_theta = {config.n_theta}, n_ground = {config.n_ground}, "
        f"radius_m = {config.radius_m:g}",
        fits,
        params=("n_theta", "n_ground", "radius_m", "n_roof_sub"),
    )


def check_target(world: World, target: ArrayLike, label: str | None = None) -> np.ndarray:
    """The target as (2,) float64, checked against the map.

    Parameters
    ----------
    world : World
        The map.
    target : array-like (2,)
        Target position (m, World CRS).
    label : str, optional
        How messages name the target; default ``"target LON,LAT (lon,lat)"``
        (a front end passes the value as its user typed it).

    Returns
    -------
    ndarray (2,)
        The target.

    Raises
    ------
    InputError
        Not two finite numbers; outside the map's bounds (the message gives
        the map's extent in lon/lat) unless inside a coverage the user gave
        (``coverage=``: the map is known there, e.g. empty), inside a building
        footprint, or outside the DEM.
    """
    try:
        xy = np.asarray(target, dtype=float).ravel()
    except (TypeError, ValueError):
        xy = np.array([])
    if xy.size != 2 or not np.all(np.isfinite(xy)):
        shown = label or f"target {target!r}"
        raise InputError(f"{shown}: expected two finite coordinates", params=("target",))
    x, y = xy
    where = map_name(world)
    label = label or f"target {lonlat_text(*world.to_lonlat(x, y))}"
    xmin, ymin, xmax, ymax = world.bounds
    given = world.coverage_given and bool(world.covered(x, y))
    if not (xmin <= x <= xmax and ymin <= y <= ymax) and not given:
        w, s, e, n = bbox_in_crs(world.bounds, world.crs, LONLAT)
        raise InputError(
            f"{where}: {label} is outside the map (lon {w:.6f} .. {e:.6f}, lat {s:.6f} .. {n:.6f})",
            params=("target",),
        )
    if world.inside_building(xy[:1], xy[1:])[0]:
        raise InputError(f"{where}: {label} is inside a building footprint", params=("target",))
    if not np.isfinite(world.ground_z(xy[:1], xy[1:])[0]):
        raise InputError(f"{where}: {label} is outside the DEM", params=("target",))
    return xy


def check_coverage(world: World, target_xy: np.ndarray, config: PlanConfig) -> None:
    """InputError when the target is outside the map's coverage under ``unknown="blocked"``.

    There, no line of sight to the target is known: every figure would be
    "unseen". Under ``unknown="open"`` the space beyond the coverage is taken
    to be empty and the target may stand there.
    """
    if config.unknown != "blocked" or world.covered(*target_xy):
        return
    x, y = target_xy
    xmin, ymin, xmax, ymax = world.coverage.bounds if not world.coverage.is_empty else (0,) * 4
    raise InputError(
        f"{map_name(world)}: target {lonlat_text(*world.to_lonlat(x, y))} is where the map is "
        "not known "
        f"(its obstacle data covers {world.coverage_area_m2 / 1e6:.3g} km² within "
        f"[{xmin:.1f}, {xmax:.1f}] x [{ymin:.1f}, {ymax:.1f}]); give the known area's "
        "polygons with coverage, or unknown 'open' when the surroundings are known to be empty",
        params=("coverage", "unknown"),
    )


def coverage_warnings(prob: OrbitProblem, pts: np.ndarray) -> list:
    """Warnings about an orbit that leaves the map's coverage (``plan.json`` ``warnings``).

    Parameters
    ----------
    prob : OrbitProblem
        Gives the World and the coverage policy.
    pts : ndarray (P, 3)
        The orbit's (or loop's) check points, evenly spaced along it (m).

    Returns
    -------
    list of str
        One sentence when some of the orbit's check points are outside
        ``world.coverage``, saying how much and what the lines of sight there
        count as; else empty.
    """
    outside = float(np.mean(~prob.world.covered(pts[:, 0], pts[:, 1])))
    if outside == 0.0:
        return []
    policy = prob.config.unknown
    counted = "not seen" if policy == "blocked" else "open sky"
    return [
        f"the orbit leaves the map's coverage (where its obstacle data is known) over "
        f"{outside:.0%} of its length; lines of sight leaving the coverage count as {counted} "
        f"(policy '{policy}')"
    ]


def highest_surface_near(world: World, centre: ArrayLike, radius: float, reach: float) -> float:
    """The highest obstacle surface (m) sampled within ``reach`` metres horizontally of a circle.

    Rings of radius ``radius + o`` for ``|o| <= reach``, clipped to the
    distances at which the map's bounds lie from ``centre`` (beyond them there
    is only the ground), with points at most
    :data:`~geotrack.planner.problem.CIRCLE_SPACING_M` apart, or further
    apart when that would exceed :data:`BAND_POINTS` (the value is then a
    lower bound of the true highest surface); ``world.surface_z`` in chunks of
    :data:`BAND_CHUNK` points, so memory stays bounded whatever ``reach``.

    Parameters
    ----------
    world : World
        Gives ``surface_z`` and ``bounds``.
    centre : array-like (2,)
        Circle centre (m, World CRS).
    radius, reach : float
        Circle radius and horizontal reach (m).

    Returns
    -------
    float
        Height (m); NaN when every sampled point is outside the DEM.
    """
    cx, cy = (float(v) for v in np.asarray(centre, dtype=float).ravel()[:2])
    xmin, ymin, xmax, ymax = world.bounds
    near = math.hypot(max(xmin - cx, 0.0, cx - xmax), max(ymin - cy, 0.0, cy - ymax))
    far = max(math.hypot(x - cx, y - cy) for x in (xmin, xmax) for y in (ymin, ymax))
    lo, hi = max(radius - reach, near, 0.0), min(radius + reach, far)
    if lo > hi:  # the band misses the map: only the ground under the circle itself
        lo = hi = radius
    area = math.pi * (hi * hi - lo * lo) + 2.0 * math.pi * hi * CIRCLE_SPACING_M
    spacing = max(CIRCLE_SPACING_M, math.sqrt(area / BAND_POINTS))
    radii = np.linspace(lo, hi, max(3, math.ceil((hi - lo) / spacing) + 1))
    top = -math.inf
    seen = False
    chunk: list[np.ndarray] = []
    size = 0
    for i, r in enumerate(radii):
        p = ring_points(float(r), spacing)
        angles = 2.0 * np.pi * np.arange(p) / p
        chunk.append(np.column_stack([cx + r * np.cos(angles), cy + r * np.sin(angles)]))
        size += p
        if size >= BAND_CHUNK or i == len(radii) - 1:
            xy = np.concatenate(chunk)
            z = world.surface_z(xy[:, 0], xy[:, 1])
            z = z[np.isfinite(z)]
            if z.size:
                top, seen = max(top, float(z.max())), True
            chunk, size = [], 0
    return top if seen else math.nan


def infeasible_error(prob: OrbitProblem, radius: float, z0: float) -> InfeasibleError:
    """The error when no centre is feasible, with the altitude that would clear.

    The lowest clearing altitude of the centred orbit is the highest obstacle
    surface within ``clearance_m`` horizontally of the circle
    (:func:`highest_surface_near`), plus ``clearance_m`` (then every point of
    the circle is at least ``clearance_m`` above everything within
    ``clearance_m`` of it).
    """
    cfg = prob.config
    c = cfg.clearance_m
    ring = prob.circle(prob.target, radius)[0]
    top = highest_surface_near(prob.world, prob.target, radius, c)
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


def infeasibility_reasons(prob: OrbitProblem, centre: ArrayLike, radius: float) -> list[str]:
    """Why the orbit of ``centre`` (m) and ``radius`` (m) at the problem's altitude is refused.

    Parameters
    ----------
    prob : OrbitProblem
        The planning problem (World, altitude, clearance, no-fly zones).
    centre : array_like (2,)
        Orbit centre (m, World CRS).
    radius : float
        Orbit radius (m).

    Returns
    -------
    list of str
        One phrase per broken constraint, e.g. ``"hits a building"``, ``"hits
        the terrain"``, ``"passes 12.3 m from an obstacle (clearance 30 m)"``,
        ``"crosses a no-fly zone"``, ``"leaves the DEM"``; empty when the
        orbit is feasible.
    """
    pts = prob.circle(centre, radius)
    reasons = []
    if not prob.over_dem(pts)[0]:
        reasons.append("leaves the DEM (terrain unknown there)")
    p = pts[0][np.isfinite(prob.world.ground_z(pts[0, :, 0], pts[0, :, 1]))]
    clear = prob.world.clearance(p)
    inside = prob.world.inside_building(p[:, 0], p[:, 1])
    below = p[:, 2] < prob.world.ground_z(p[:, 0], p[:, 1])
    if ((clear < 0) & inside & ~below).any():
        reasons.append("hits a building")
    if below.any():
        reasons.append("hits the terrain")
    half = np.pi * radius / pts.shape[1]  # the check points' Lipschitz margin
    if len(clear) and not (clear < 0).any() and clear.min() - half < prob.config.clearance_m:
        reasons.append(
            f"passes {clear.min():.1f} m from an obstacle (clearance {prob.config.clearance_m:g} m)"
        )
    if prob.no_fly is not None and shapely.intersects(
        prob.no_fly, shapely.linearrings(pts[0, :, :2])
    ):
        reasons.append("crosses a no-fly zone")
    return reasons


def shape_infeasible_error(prob: OrbitProblem, altitude: float) -> InfeasibleError:
    """The error when no loop of the loiter shape asked for (``config.shape``) is feasible.

    Parameters
    ----------
    prob : OrbitProblem
        The plan's problem (config: shape, turn radius, half-length limit, clearance).
    altitude : float
        The loops' altitude (m AMSL).
    """
    cfg = prob.config
    return InfeasibleError(
        f"{map_name(prob.world)}: no {cfg.shape} with turns of at least {cfg.turn_radius_m:g} m "
        f"and a half-length of at most {cfg.shape_half_length_m:g} m clears the obstacles by "
        f"{cfg.clearance_m:g} m at {altitude:.1f} m AMSL within the search disc (or keeps off "
        "the no-fly zones); try shape circle or auto, or a larger max_half_length_m",
        params=("shape", "max_half_length_m"),
    )
