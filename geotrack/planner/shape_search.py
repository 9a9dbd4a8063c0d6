"""The loiter shapes' optimisation: each shape's placement and sizes on the plan's samples.

A shape other than the circle (:mod:`geotrack.planner.shapes`) is scored
exactly as the planner scores a circle (:class:`~geotrack.planner.problem.OrbitProblem`):
UAV 0 at ``n_theta`` waypoints evenly spaced by arc length, one line-of-sight
call, the fleet's phases by step 2 (the plan's objective, eq. 23 or joint,
with the minimum separation), a cost in waypoint units (the mean blocked
fraction times ``n_theta``, independent of the loop's length, so loops of
any size compare fairly), and feasibility over the whole length
(:meth:`OrbitProblem.points_feasible`: check points at most
:data:`~geotrack.planner.problem.CIRCLE_SPACING_M` apart with the Lipschitz
margin, the DEM, the no-fly zones). Infeasible loops cost ``inf``.

Each shape has five parameters: the centre (within ``search_radius_m``, default
``radius_m``, of the target, or as far as the plan's circle moved), the
orientation of its major axis (mod pi: every shape is symmetric under a half
turn) and two sizes, bounded so that it is flyable (curvature at most
``1 / turn_radius_m``) and within ``PlanConfig.shape_half_length_m`` of its
centre:

- ellipse: semi-minor ``b`` in ``[r_turn, H]``, semi-major ``a`` in
  ``[b, min(H, b^2 / r_turn)]`` (``b^2 / a`` is its tightest turn);
- racetrack: turn radius ``rho`` in ``[r_turn, H]``, straights ``l`` in
  ``[0, 2 (H - rho)]``;
- figure eight: lobe radius ``rho`` in ``[r_turn, H / 2]``, half-length in
  ``[2 rho, H]``.

The search, like the global method's (:mod:`geotrack.planner.search`): a
coarse grid (the circle's centre and the target, :data:`N_ORIENTATIONS`
orientations, two sizes each) on the first
:data:`~geotrack.planner.search.COARSE_SAMPLES` samples, a compass search of
the five parameters from the :data:`N_STARTS` best, steps halved on failure
down to :data:`MIN_STEP_M` (the orientation's step
measured at the loop's far end), and the finalists re-scored on the full
samples. ``auto`` then keeps, of the best of each shape and the plan's circle,
the one that sees most of the target region (the joint visibility with exact
lines of sight, each with its own phases), the circle on a tie: never worse
than the circle on the plan's samples. Every shape's coarse stage shares one model
(:func:`~geotrack.planner.search.coarse_model`: the clear lines of sight settled by
the samples' horizons, the same values as casting them all).

Warm starts (``plan(warm_loops=...)``, the closed loop's replans: the previous
replan's best loop of each shape, :attr:`ShapeProblem.found`): a shape whose warm
loop, brought into the new bounds, is still feasible is searched by one compass
search from it, with steps :data:`WARM_STEP_DIVISOR` times smaller and no coarse
grid, and its finalists are the warm loop and where that search stopped (so it is
never worse than the warm loop on the full samples); an infeasible warm loop is
searched for from scratch. ``auto`` still compares every shape with the plan's
circle as above.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from geotrack.config import SHAPES
from geotrack.los.costs import ExactLos, JointCost, LosEval, LosModel
from geotrack.los.samples import TargetSamples
from geotrack.planner.phases import RESTARTS
from geotrack.planner.problem import CIRCLE_SPACING_M, OrbitProblem, Score
from geotrack.planner.search import coarse_model
from geotrack.planner.shapes import LOOP_CLASSES, Loop

#: The compass search stops when every move (m) is below this (the circle's search stops at
#: 4 m since issue 27; the shapes' was not re-measured and keeps 2 m).
MIN_STEP_M = 2.0
#: Orientations of the coarse grid (evenly spaced over a half turn).
N_ORIENTATIONS = 8
#: Best coarse candidates the compass search starts from.
N_STARTS = 2
#: Visibility differences (0..1) smaller than this are a tie (the circle wins).
TIE_TOL = 1e-12
#: A warm-started compass search (the closed loop's replans) starts with the steps of
#: :meth:`ShapeBounds.steps` divided by this: the previous replan's loop is near its optimum.
WARM_STEP_DIVISOR = 4.0


@dataclass
class LoopScore:
    """A loop scored with its best phases (cost in waypoint units of the plan's objective)."""

    loop: Loop
    cost: float
    shifts: np.ndarray
    search: str


@dataclass(frozen=True)
class ShapeBounds:
    """Where and how large the loops may be (m, World CRS).

    Attributes
    ----------
    target : ndarray (2,)
        The target: the centre of the disc of loop centres.
    disc_m : float
        Radius of that disc (m).
    turn_radius_m : float
        Tightest turn a loop may have (m).
    half_length_m : float
        Farthest a loop's point may lie from its centre (m).
    """

    target: np.ndarray
    disc_m: float
    turn_radius_m: float
    half_length_m: float

    def fits(self, kind: str) -> bool:
        """Whether a loop of ``kind`` fits the bounds at all (a figure eight needs a
        half-length of twice the turn radius)."""
        need = 2.0 if kind == "figure-eight" else 1.0
        return self.half_length_m >= need * self.turn_radius_m

    def project(self, kind: str, x: np.ndarray) -> np.ndarray:
        """Parameters ``(cx, cy, orientation, p, q)`` brought into the bounds (see the module
        docstring for ``p, q`` of each shape)."""
        x = np.array(x, dtype=float)
        offset = x[:2] - self.target
        far = float(np.hypot(*offset))
        if far > self.disc_m:
            x[:2] = self.target + offset * (self.disc_m / far)
        x[2] = float(np.mod(x[2], np.pi)) % np.pi  # in [0, pi): mod of a tiny negative is pi
        r, h = self.turn_radius_m, self.half_length_m
        if kind == "ellipse":  # p = a, q = b
            x[4] = min(max(x[4], r), h)
            x[3] = min(max(x[3], x[4]), min(h, x[4] ** 2 / r))
        elif kind == "racetrack":  # p = rho, q = straight
            x[3] = min(max(x[3], r), h)
            x[4] = min(max(x[4], 0.0), 2.0 * (h - x[3]))
        else:  # figure eight: p = rho, q = half-length
            x[3] = min(max(x[3], r), h / 2.0)
            x[4] = min(max(x[4], 2.0 * x[3]), h)
        return x

    def coarse_sizes(self, kind: str, radius_m: float) -> list[tuple[float, float]]:
        """The two sizes ``(p, q)`` (m) of ``kind`` the coarse grid tries for a circle of
        ``radius_m``: the first keeps the circle's radius as the semi-minor axis (ellipse) or
        turns at the limit with straights of ``H - r_turn`` (racetrack) and lobes touching
        (figure eight); the second reaches the half-length limit ``H``."""
        r, h = self.turn_radius_m, self.half_length_m
        rc = min(max(radius_m, r), h)
        return {
            "ellipse": [(min(h, rc * rc / r), rc), (h, math.sqrt(r * h))],
            "racetrack": [(r, h - r), (r, 2.0 * (h - r))],
            "figure-eight": [(r, 2.0 * r), (r, h)],
        }[kind]

    def starts(self, kind: str, circle: Score) -> np.ndarray:
        """The coarse grid of ``kind``: two centres, :data:`N_ORIENTATIONS` orientations and
        two sizes each, ``(G, 5)`` projected parameters."""
        sizes = self.coarse_sizes(kind, float(circle.radius))
        centres = [np.asarray(circle.centre, dtype=float), self.target]
        if np.allclose(centres[0], centres[1]):
            centres = centres[:1]
        grid = [
            [*c, k * np.pi / N_ORIENTATIONS, p, q]
            for c in centres
            for k in range(N_ORIENTATIONS)
            for p, q in sizes
        ]
        return np.array([self.project(kind, np.array(x)) for x in grid])

    def steps(self, kind: str) -> np.ndarray:
        """Initial compass steps of ``(cx, cy, orientation, p, q)`` (m, m, rad, m, m)."""
        size = max((self.half_length_m - self.turn_radius_m) / 4.0, 2.0 * MIN_STEP_M)
        centre = max(self.disc_m / 3.0, 2.0 * MIN_STEP_M)
        return np.array([centre, centre, np.pi / 16.0, size, size])


class ShapeProblem:
    """Loops of one plan, evaluated, checked and scored like the circles of an OrbitProblem.

    Parameters
    ----------
    prob : OrbitProblem
        The plan's problem: World, config, waypoint count, phases, feasibility.
    altitude : float
        Altitude of every loop (m AMSL): the plan's circle's.
    """

    def __init__(self, prob: OrbitProblem, altitude: float) -> None:
        self.prob = prob
        self.altitude = float(altitude)
        cfg = prob.config
        disc = cfg.search_radius_m if cfg.search_radius_m is not None else cfg.radius_m
        self.bounds = ShapeBounds(
            prob.target, float(disc), float(cfg.turn_radius_m), float(cfg.shape_half_length_m)
        )
        self._loops: dict[tuple, Loop] = {}
        #: The best loop of each shape :func:`choose_loop` searched, scored (UAV 0 alone on it).
        self.found: dict[str, LoopScore] = {}
        self._feasible: dict[tuple, bool] = {}
        self._evals: dict[tuple, LosEval] = {}
        self._scores: dict[tuple, LoopScore] = {}

    def loop(self, kind: str, x: np.ndarray) -> Loop:
        """The loop of parameters ``x`` (already projected), UAV 0 alone on it (cached: an
        ellipse's arc-length table is built once)."""
        key = self.key(kind, x)
        if key not in self._loops:
            self._loops[key] = self._make_loop(kind, x)
        return self._loops[key]

    def _make_loop(self, kind: str, x: np.ndarray) -> Loop:
        cls = LOOP_CLASSES[kind]
        p, q = float(x[3]), float(x[4])
        if kind == "ellipse":
            sizes = {"semi_major_m": p, "semi_minor_m": q}
        elif kind == "racetrack":
            sizes = {"arc_radius_m": p, "straight_m": q}
        else:
            sizes = {"lobe_radius_m": p, "major_radius_m": q}
        return cls(np.asarray(x[:2]), self.altitude, float(x[2]), np.zeros(1), **sizes)  # type: ignore[call-arg]

    @staticmethod
    def key(kind: str, x: np.ndarray) -> tuple:
        """Cache key of a loop: its kind and µm / µrad-rounded parameters."""
        return (kind, *np.round(np.asarray(x, dtype=float), 6).tolist())

    def feasible(self, kind: str, xs: np.ndarray) -> np.ndarray:
        """Feasibility (M,) of M loops of ``kind`` over their whole length, cached."""
        keys = [self.key(kind, x) for x in xs]
        todo = [i for i, k in enumerate(keys) if k not in self._feasible]
        if todo:
            loops = [self.loop(kind, xs[i]) for i in todo]
            p = max(math.ceil(lp.length_m / CIRCLE_SPACING_M) for lp in loops)
            pts = np.stack(
                [lp.along(lp.length_m * np.arange(p) / p)[0] for lp in loops]
            )  # (M, P, 2): every loop on the same number of points, each <= 2 m apart
            pts = np.concatenate([pts, np.full((*pts.shape[:2], 1), self.altitude)], axis=-1)
            half = np.array([lp.length_m / (2 * p) for lp in loops])
            ok = self.prob.points_feasible(pts, half, np.full(len(loops), self.altitude))
            self._feasible.update(zip([keys[i] for i in todo], ok.tolist(), strict=True))
        return np.array([self._feasible[k] for k in keys], dtype=bool)

    def evaluate(self, los: LosModel, kind: str, xs: np.ndarray) -> list[LosEval]:
        """One line-of-sight call for the loops not seen before (cached per model)."""
        keys = [(id(los), self.key(kind, x)) for x in xs]
        todo = list({keys[i]: i for i in range(len(xs)) if keys[i] not in self._evals}.values())
        if todo:
            k = self.prob.k
            uav = np.concatenate([self.loop(kind, xs[i]).waypoints(k)[:, 0] for i in todo])
            ev = los.evaluate(uav)
            self.prob.n_evaluations += len(todo)
            w = ev.weights
            for j, i in enumerate(todo):
                rows = slice(j * k, (j + 1) * k)
                unknown = None if ev.unknown is None else ev.unknown[rows]
                self._evals[keys[i]] = LosEval(
                    ev.blocked[rows], w if w.ndim == 1 else w[rows], unknown
                )
        return [self._evals[key] for key in keys]

    def score_many(
        self,
        los: LosModel,
        kind: str,
        xs: np.ndarray,
        objective: str,
        n: int,
        restarts: int = RESTARTS,
    ) -> list[LoopScore]:
        """Score M loops of ``kind`` (cached per model); infeasible ones cost ``inf``."""
        xs = np.atleast_2d(xs)
        keys = [(id(los), restarts, self.key(kind, x)) for x in xs]
        ok = self.feasible(kind, xs)
        for i in np.flatnonzero(~ok).tolist():
            self._scores[keys[i]] = LoopScore(
                self.loop(kind, xs[i]), math.inf, np.zeros(n, dtype=int), ""
            )
        todo = list({keys[i]: i for i in range(len(xs)) if keys[i] not in self._scores}.values())
        if todo:
            evs = self.evaluate(los, kind, xs[todo])
            for i, ev in zip(todo, evs, strict=True):
                cost, s, how = self.prob.score(ev, objective, n, restarts)
                self._scores[keys[i]] = LoopScore(self.loop(kind, xs[i]), cost, s, how)
        return [self._scores[key] for key in keys]

    def search(
        self,
        los: LosModel,
        coarse: LosModel,
        kind: str,
        circle: Score,
        objective: str,
        n: int,
        warm: Loop | None = None,
    ) -> LoopScore | None:
        """The best loop of ``kind`` on the full samples; None when none is feasible.

        Parameters
        ----------
        los : LosModel
            The plan's line-of-sight model (the finalists are scored with it).
        coarse : LosModel
            The coarse stage's model (:meth:`coarse_model`).
        kind : str
            A shape other than the circle.
        circle : Score
            The plan's circle: a start of the grid, and its radius the grid's size.
        objective : {"eq23", "joint"}
            The fleet's score (one UAV: eq. 11).
        n : int
            Number of UAVs.
        warm : Loop, optional
            A loop of ``kind`` found before (the closed loop's previous replan): when it is
            still feasible (brought into the bounds), the search is one compass search from
            it with steps :data:`WARM_STEP_DIVISOR` times smaller, no coarse grid, and the
            finalists are the warm loop and where that search stopped.
        """
        if not self.bounds.fits(kind):
            return None
        if warm is not None:
            x = self.bounds.project(kind, loop_parameters(warm))
            if self.feasible(kind, x[None])[0]:
                step = self.bounds.steps(kind) / WARM_STEP_DIVISOR
                stop = self.pattern_search(coarse, kind, x, objective, n, step)
                return self.best_of(los, kind, [x, stop], objective, n)
        grid = self.bounds.starts(kind, circle)
        scores = self.score_many(coarse, kind, grid, objective, n, 0)
        order = [i for i in np.argsort([s.cost for s in scores]) if np.isfinite(scores[i].cost)]
        finalists = [grid[i] for i in order[:N_STARTS]]
        finalists += [self.pattern_search(coarse, kind, x, objective, n) for x in finalists]
        return self.best_of(los, kind, finalists, objective, n)

    def best_of(
        self, los: LosModel, kind: str, finalists: list[np.ndarray], objective: str, n: int
    ) -> LoopScore | None:
        """The finalist of least cost on ``los`` (the full samples); None when there is none
        or none is feasible."""
        if not finalists:
            return None
        final = self.score_many(los, kind, np.array(finalists), objective, n)
        best = min(final, key=lambda s: s.cost)
        return best if np.isfinite(best.cost) else None

    def pattern_search(
        self,
        los: LosModel,
        kind: str,
        x0: np.ndarray,
        objective: str,
        n: int,
        step: np.ndarray | None = None,
    ) -> np.ndarray:
        """Compass search of the five parameters from ``x0``: poll ± each step (default
        :meth:`ShapeBounds.steps`), move to the best poll that lowers the cost, halve every
        step on failure; stop once the centre's, the sizes' and the far end's moves are all
        below ``MIN_STEP_M``."""
        x = np.asarray(x0, dtype=float)
        cur = self.score_many(los, kind, x, objective, n, 0)[0]
        step = self.bounds.steps(kind) if step is None else np.asarray(step, dtype=float)
        reach = self.bounds.half_length_m
        while max(step[0], step[3], step[2] * reach) >= MIN_STEP_M:
            moves = np.zeros((10, 5))
            moves[np.arange(10), np.repeat(np.arange(5), 2)] = np.tile([1.0, -1.0], 5) * np.repeat(
                step, 2
            )
            polls = np.array([self.bounds.project(kind, x + m) for m in moves])
            scores = self.score_many(los, kind, polls, objective, n, 0)
            j = int(np.argmin([s.cost for s in scores]))
            if scores[j].cost < cur.cost - 1e-12:
                x, cur = polls[j], scores[j]
            else:
                step = step / 2.0
        return x


def visibility_of(ev: LosEval, shifts: np.ndarray) -> float:
    """The joint visibility (0..1) of an exact evaluation of UAV 0's waypoints with the
    fleet at ``shifts``: the mean over the waypoints of the weighted share of the samples
    that at least one UAV sees."""
    units = JointCost(ev.blocked, ev.weights).cost(np.asarray(shifts)[None])[0]
    return min(max(1.0 - float(units) / len(ev.blocked), 0.0), 1.0)


def choose_loop(
    prob: OrbitProblem,
    los: LosModel,
    exact: ExactLos,
    samples: TargetSamples,
    circle: Score,
    objective: str,
    n: int,
    warm: Mapping[str, Loop] | None = None,
) -> tuple[ShapeProblem, LoopScore | None, dict]:
    """The plan's loop: the best of ``config.shape``, or for ``auto`` of every shape and the
    circle (module docstring).

    Parameters
    ----------
    prob : OrbitProblem
        The plan's problem.
    los, exact : LosModel, ExactLos
        The plan's model and the exact one (the same object with exact lines of sight).
    samples : TargetSamples
        The plan's samples.
    circle : Score
        The plan's circle (centre, radius, altitude, phases).
    objective : {"eq23", "joint"}
        The fleet's score.
    n : int
        Number of UAVs.
    warm : mapping of str to Loop, optional
        Loops found before, by shape (the closed loop's previous replan,
        :attr:`ShapeProblem.found`): each a warm start of its shape's search
        (:meth:`ShapeProblem.search`).

    Returns
    -------
    shapes : ShapeProblem
        The loops' problem (its caches hold the chosen loop's evaluations;
        :attr:`~ShapeProblem.found` the best loop of each shape searched).
    chosen : LoopScore or None
        The loop (phases as waypoint shifts), or None: the circle stays (``auto``),
        or no loop of the shape asked for is feasible (``info["chosen"]`` None).
    info : dict
        ``plan.json`` ``shape_search``: ``requested`` (the config's shape),
        ``chosen``, ``turn_radius_m``, ``max_half_length_m`` and per candidate
        (the circle included) ``visibility`` (exact, on the plan's samples;
        None when no loop of that shape is feasible).
    """
    cfg = prob.config
    shapes = ShapeProblem(prob, circle.altitude)
    kinds = [k for k in SHAPES if k != "circle"] if cfg.shape == "auto" else [cfg.shape]
    ex_circle = prob.evaluate(exact, circle.centre, circle.radius, circle.altitude)[0]
    seen: dict[str, float | None] = {"circle": visibility_of(ex_circle, circle.shifts)}
    best: dict[str, LoopScore] = {}
    b = shapes.bounds  # every waypoint of a loop lies within disc + half-length of the target
    coarse = coarse_model(prob, los, samples, b.disc_m + b.half_length_m)
    for kind in kinds:
        found = shapes.search(los, coarse, kind, circle, objective, n, (warm or {}).get(kind))
        if found is None:
            seen[kind] = None
            continue
        best[kind] = shapes.found[kind] = found
        x = loop_parameters(found.loop)
        seen[kind] = visibility_of(shapes.evaluate(exact, kind, x[None])[0], found.shifts)
    info = {
        "requested": cfg.shape,
        "turn_radius_m": float(cfg.turn_radius_m),
        "max_half_length_m": float(cfg.shape_half_length_m),
        "visibility": dict(seen),
    }
    if cfg.shape != "auto":
        kind = cfg.shape
        if kind not in best:
            return shapes, None, {**info, "chosen": None}
        return shapes, best[kind], {**info, "chosen": kind}
    top = max(best, key=lambda k: seen[k] or 0.0, default=None)
    circle_seen = seen["circle"] or 0.0
    if top is None or (seen[top] or 0.0) <= circle_seen + TIE_TOL:
        return shapes, None, {**info, "chosen": "circle"}
    return shapes, best[top], {**info, "chosen": top}


def loop_parameters(loop: Loop) -> np.ndarray:
    """The search parameters ``(cx, cy, orientation, p, q)`` of a loop (not a circle): the
    key of its evaluations in a :class:`ShapeProblem`."""
    sizes = [getattr(loop, name) for name in loop.sizes]
    return np.array([*loop.centre_xy, loop.orientation_rad, *sizes], dtype=float)


__all__ = [
    "LoopScore",
    "ShapeBounds",
    "ShapeProblem",
    "choose_loop",
    "loop_parameters",
    "visibility_of",
]
