"""The planner's entry point, :func:`plan` (see :mod:`geotrack.planner` for the method)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from geotrack.config import PlanConfig
from geotrack.crs import crs_label
from geotrack.los.costs import (
    ApproxLos,
    Eq23Cost,
    ExactLos,
    JointCost,
    LosEval,
    LosModel,
    arc_length,
    orbit_cost,
)
from geotrack.los.samples import TargetSamples, sample_roofs, sample_target
from geotrack.orbit import altitude_amsl, even_shifts
from geotrack.planner.checks import (
    check_coverage,
    check_resources,
    check_target,
    clearing_altitude,
    coverage_warnings,
    infeasibility_reasons,
    infeasible_error,
    shape_infeasible_error,
)
from geotrack.planner.paper import paper_step1
from geotrack.planner.problem import CIRCLE_SPACING_M, OrbitCache, OrbitProblem, Score
from geotrack.planner.result import Plan
from geotrack.planner.search import coarse_model, global_search
from geotrack.planner.shape_search import choose_loop, loop_parameters

if TYPE_CHECKING:
    from geotrack.planner.shapes import Loop
    from geotrack.world import World

#: Smallest drop of the fleet's cost (waypoint units) that makes a move of the centre worth it.
GAIN_TOL = 1e-9
#: Orbits whose centres, radii and altitudes differ by at most this (m) are the same orbit.
SAME_ORBIT_M = 1e-6


def plan(
    world: World,
    target: ArrayLike,
    config: PlanConfig | None = None,
    *,
    load_s: float = 0.0,
    samples: TargetSamples | None = None,
    warm_start: np.ndarray | None = None,
    warm_loops: Mapping[str, Loop] | None = None,
    cache: OrbitCache | None = None,
) -> Plan:
    """Plan the orbit of ``config.n_uavs`` UAVs around a target.

    Parameters
    ----------
    world : World
        Buildings and terrain.
    target : array-like (2,)
        Last known target position ``(x, y)`` (m, World CRS).
    config : PlanConfig, optional
        Planner parameters (defaults: :class:`PlanConfig()`).
    load_s : float
        Time (s) spent loading the World, reported in ``timing_s["load"]``.
    samples : TargetSamples, optional
        Target samples to score on instead of drawing ``config.target_model``'s
        (a custom target region, e.g. the closed loop's motion-aware one; the
        samples must be in random order: the global coarse stage uses a prefix).
    warm_start : array-like (2,), optional
        A previous orbit centre (m): one more start of the global pattern search.
    warm_loops : mapping of str to Loop, optional
        A previous plan's best loop of each loiter shape (its
        :attr:`~geotrack.planner.result.Plan.shape_candidates`): each shape's search starts
        from it instead of its coarse grid while it is feasible
        (:meth:`~geotrack.planner.shape_search.ShapeProblem.search`; the closed loop's
        replans).
    cache : OrbitCache, optional
        Feasibility and exact evaluations shared with other plans in ``world``
        (the same plan, sooner: :class:`~geotrack.planner.problem.OrbitCache`).

    Returns
    -------
    Plan
        Orbit centre, radius, altitude (AMSL), phases and their exact cost,
        visibility and profile, initial (centred) and optimised.

    Raises
    ------
    InputError
        A plan over the memory budget (:func:`~geotrack.planner.checks.check_resources`;
        the fields themselves are checked by :class:`PlanConfig`); a target
        outside the map, outside the DEM or inside a building; a target region
        without free ground.
    InfeasibleError
        No orbit clears the obstacles (the message gives the lowest altitude
        that would) or avoids the no-fly zones; no loop of the loiter shape
        asked for does.

    Examples
    --------
    Two UAVs over the demo city of ``data/`` (run from the repository's root),
    with geotrack's default camera (400 m range) and method (global):

    >>> import geotrack
    >>> world = geotrack.World.from_files("data/demo_city.geojson", "data/demo_dem.tif")
    >>> target = world.to_local(-119.05, 40.85)  # the downtown square
    >>> config = geotrack.PlanConfig(n_uavs=2, n_ground=300)
    >>> g = plan(world, target, config)  # the joint cost
    >>> g.n_uavs, g.to_dict()["cost"]["definition"], g.config.sensor.max_range_m
    (2, 'eq23', 400.0)
    >>> f"seen {g.visibility_initial:.1%} -> {g.visibility_optimised:.1%}", g.notes
    ('seen 76.5% -> 96.3%', [])
    >>> p = plan(world, target, config.replace(method="paper"))  # Kim & Kim's
    >>> bool(p.cost_eq23_optimised <= p.cost_eq23_initial)  # what the paper's method minimises
    True
    >>> f"seen {p.visibility_initial:.1%} -> {p.visibility_optimised:.1%}", p.notes
    ('seen 76.5% -> 96.0%', [])
    """
    t0 = time.perf_counter()
    config = PlanConfig() if config is None else config
    check_resources(config)
    txy = check_target(world, target)
    check_coverage(world, txy, config)
    z0 = float(world.ground_z(txy[:1], txy[1:])[0])
    altitude = altitude_amsl(world, txy, config.altitude_m, config.altitude_ref)
    rng = np.random.default_rng(config.seed)
    samples = sample_target(world, txy, config, rng) if samples is None else samples
    exact = ExactLos(world, samples, config.sensor, config.unknown)
    approx_info: dict = {}
    if config.los == "approx":
        roofs = sample_roofs(world, txy, config, altitude, rng)
        approx = ApproxLos(
            samples,
            roofs,
            config.n_ground_sub,
            config.n_roof_sub,
            np.random.default_rng((config.seed, 1)),
            sensor=config.sensor,
            world=world,
            unknown=config.unknown,
        )
        approx_info = {
            "r_blg_m": roofs.r_blg_m,
            "d_near_m": approx.d_near_m,
            "n_roof": len(roofs.xyz),
        }
        los: LosModel = approx
    else:
        los = exact
    prob = OrbitProblem(world, config, txy, altitude, config.seed, cache)
    n, r0 = int(config.n_uavs), float(config.radius_m)
    # the fleet's score: joint with exact lines of sight (global), else eq. 23
    objective = "joint" if config.method == "global" and config.los == "exact" else "eq23"

    paper, info = paper_step1(prob, los, r0)  # on every sample: global is never worse than it
    if config.method == "global":
        coarse = coarse_model(prob, los, samples)
        best = global_search(prob, los, coarse, paper, objective, n, warm_start)
    else:
        if paper is None:
            raise infeasible_error(prob, r0, z0)
        ev = prob.evaluate(los, paper.centre, paper.radius)[0]
        cost, s, how = prob.score(ev, objective, n)
        best = Score(paper.centre, paper.radius, paper.altitude, cost, s, how)
    if best is None:
        raise infeasible_error(prob, r0, z0)
    best, dropped = keep_centre_without_gain(prob, los, best, objective, n)
    shapes, chosen, shape_info = None, None, dict[str, object]()
    if config.shape != "circle":
        shapes, chosen, shape_info = choose_loop(
            prob, los, exact, samples, best, objective, n, warm_loops
        )
        if shape_info["chosen"] is None:
            raise shape_infeasible_error(prob, best.altitude)

    # the initial orbit, the same for every method: centred, UAVs evenly spaced
    s_init = even_shifts(n, prob.k)
    per_init = arc_length(r0, prob.k)  # orbit length (m) per waypoint
    ev_init = prob.evaluate(los, txy, r0)[0]
    if chosen is None:  # the circle
        loop, shifts = None, best.shifts
        per_best, length = arc_length(best.radius, prob.k), 2.0 * np.pi * best.radius
        ev_best = prob.evaluate(los, best.centre, best.radius, best.altitude)[0]
        path_pts = prob.circle(best.centre, best.radius, best.altitude)[0]
    else:
        assert shapes is not None
        loop, shifts = chosen.loop, chosen.shifts
        per_best, length = loop.length_m / prob.k, loop.length_m
        ev_best = shapes.evaluate(los, loop.kind, loop_parameters(loop)[None])[0]
        path_pts = loop.check_points(CIRCLE_SPACING_M)[0]
    if los is not exact:
        approx_info["cost_initial"] = _eq_cost(ev_init, s_init, objective, per_init)
        approx_info["cost_optimised"] = _eq_cost(ev_best, shifts, objective, per_best)
        if loop is None:
            ex_init, ex_best = prob.evaluate(
                exact,
                np.vstack([txy, best.centre]),
                [r0, best.radius],
                [altitude, best.altitude],
            )
        else:
            assert shapes is not None
            ex_init = prob.evaluate(exact, txy, r0, altitude)[0]
            ex_best = shapes.evaluate(exact, loop.kind, loop_parameters(loop)[None])[0]
    else:
        ex_init, ex_best = ev_init, ev_best
    eq23 = {
        "initial": _eq_cost(ex_init, s_init, "eq23", per_init),
        "optimised": _eq_cost(ex_best, shifts, "eq23", per_best),
    }
    joint = {
        "initial": _eq_cost(ex_init, s_init, "joint", per_init),
        "optimised": _eq_cost(ex_best, shifts, "joint", per_best),
    }
    eq11 = {
        "initial": orbit_cost(ex_init.fractions, r0),
        "optimised": float(np.sum(ex_best.fractions) * per_best),
    }
    ok_init = bool(prob.feasible(txy, r0)[0])
    clear = prob.min_clearance(path_pts[None])
    centre = np.asarray(best.centre if loop is None else loop.centre_xy, dtype=float)
    phases = 2.0 * np.pi * np.asarray(shifts, dtype=float) / prob.k
    extra = {
        "objective": {
            "centre": "eq11" if config.method == "paper" else objective,
            "phases": objective if n > 1 else None,
            "los": config.los,
        },
        "phase_search": best.search,
        "n_evaluations": prob.n_evaluations,
        "n_segments": int(exact.n_segments + (los.n_segments if los is not exact else 0)),
        "centre_shift_m": float(np.hypot(*(centre - txy))),
        "centre_kept": dropped is not None,
        "dropped_shift_m": 0.0 if dropped is None else float(np.hypot(*(dropped.centre - txy))),
        "initial_feasible": ok_init,
        "initial_infeasible_reasons": [] if ok_init else infeasibility_reasons(prob, txy, r0),
        "initial_clearing_altitude_m": None if ok_init else _finite(clearing_altitude(prob, r0)[1]),
        "cost_eq11": eq11,
        "cost_eq23": eq23,
        "cost_joint": joint,
        "sensor": config.sensor.to_dict(),
        "coverage": {
            "policy": config.unknown,
            "area_m2": world.coverage_area_m2,
            "given": world.coverage_given,
        },
        "warnings": coverage_warnings(prob, path_pts),
        **info,
    }
    if shape_info:
        extra["shape_search"] = shape_info
    if approx_info:
        extra["approx"] = approx_info
    lon, lat = world.to_lonlat(np.array([txy[0], centre[0]]), np.array([txy[1], centre[1]]))
    return Plan(
        config=config,
        crs=crs_label(world.crs),
        target_xy=txy,
        target_lonlat=np.array([lon[0], lat[0]]),
        centre_xy=centre,
        centre_lonlat=np.array([lon[1], lat[1]]),
        radius_m=float(best.radius if loop is None else loop.half_length_m),
        altitude_m=float(best.altitude),
        phases_rad=phases,
        theta=prob.theta,
        samples_xyz=samples.xyz,
        sample_weights=samples.weights,
        profile_initial=ex_init.fractions,
        profile_optimised=ex_best.fractions,
        cost_eq11_initial=eq11["initial"],
        cost_eq11_optimised=eq11["optimised"],
        cost_eq23_initial=eq23["initial"],
        cost_eq23_optimised=eq23["optimised"],
        visibility_initial=_share(1.0 - joint["initial"] / (2.0 * np.pi * r0)),
        visibility_optimised=_share(1.0 - joint["optimised"] / length),
        clearance_m=float(clear[0]),
        timing_s={"load": float(load_s), "plan": time.perf_counter() - t0},
        extra=extra,
        initial_altitude_m=float(altitude),
        unknown_initial=ex_init.unknown_fraction,
        unknown_optimised=ex_best.unknown_fraction,
        shape=None if loop is None else loop.replace(phases_rad=phases),
        shape_candidates={} if shapes is None else {k: s.loop for k, s in shapes.found.items()},
    )


def keep_centre_without_gain(
    prob: OrbitProblem, los: LosModel, best: Score, objective: str, n: int
) -> tuple[Score, Score | None]:
    """The centred orbit instead of ``best`` when moving did not lower the fleet's cost.

    A move of the centre (or a change of radius or altitude) that does not
    lower the fleet's objective (``objective``: eq. 23 or joint, with each
    orbit's best phases, on the same samples) by more than :data:`GAIN_TOL`
    waypoint units is not a plan: the orbit stays centred on the target, at
    the configured radius and altitude, with its own best phases. An
    infeasible centred orbit is never kept.

    Returns
    -------
    score : Score
        ``best``, or the centred orbit's score.
    dropped : Score or None
        ``best`` when it was dropped, else None.
    """
    centred = prob.score_many(los, prob.target, prob.config.radius_m, objective, n)[0]
    same = (
        float(np.hypot(*(best.centre - centred.centre))) <= SAME_ORBIT_M
        and abs(best.radius - centred.radius) <= SAME_ORBIT_M
        and abs(best.altitude - centred.altitude) <= SAME_ORBIT_M
    )
    if same or not np.isfinite(centred.cost) or best.cost < centred.cost - GAIN_TOL:
        return best, None
    return centred, best


def _eq_cost(ev: LosEval, shifts: np.ndarray, objective: str, per_waypoint_m: float) -> float:
    """Cost (m) of given shifts: eq. 23 (= eq. 11 for one UAV) or joint, on a path of
    ``per_waypoint_m`` metres per waypoint."""
    s = np.asarray(shifts)[None]
    if objective == "joint":
        units = JointCost(ev.blocked, ev.weights).cost(s)[0]
    else:
        units = Eq23Cost(ev.fractions).cost(s)[0]
    return float(units * per_waypoint_m)


def _finite(value: float) -> float | None:
    """``value``, or None when it is NaN (JSON has no NaN)."""
    return float(value) if np.isfinite(value) else None


def _share(value: float) -> float:
    """``value`` in [0, 1]: a share computed as ``1 - cost / length`` (rounding can leave
    it a few ulps outside)."""
    return min(max(float(value), 0.0), 1.0)
