"""Orbit evaluation for the planner: waypoints, feasibility and scores, batched and cached."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely
from numpy.typing import ArrayLike

from geotrack.config import PlanConfig
from geotrack.los.costs import Eq23Cost, JointCost, LosEval, LosModel
from geotrack.orbit import circle_xyz, ring_points
from geotrack.planner.phases import RESTARTS, best_phases

if TYPE_CHECKING:
    from geotrack.world import World

CIRCLE_SPACING_M = 2.0
BOUND_TOL_M = 0.01


@dataclass
class Score:
    """An orbit scored with its best phases (cost in waypoint units; altitude AMSL, m)."""

    centre: np.ndarray
    radius: float
    altitude: float
    cost: float
    shifts: np.ndarray
    search: str


class OrbitProblem:
    """Orbit evaluation with caches: waypoints, feasibility, scores (cost in waypoint units).

    An orbit is a centre (m), a radius (m) and an altitude (m AMSL); every
    method takes M of them as arrays, the altitudes defaulting to the
    configured one (``altitude``).
    """

    def __init__(
        self, world: World, config: PlanConfig, target_xy: np.ndarray, altitude: float, seed: int
    ) -> None:
        self.world = world
        self.config = config
        self.target = target_xy
        self.altitude = altitude
        #: ``(h_min, h_max)`` (m AMSL) the global method may fly at.
        self.altitude_range = (altitude, altitude)
        if config.altitude_range_m is not None:
            lo, hi = config.altitude_range_m
            base = altitude - config.altitude_m  # the ground at the target for AGL, else 0
            self.altitude_range = (base + float(lo), base + float(hi))
        self.k = int(config.n_theta)
        self.theta = 2.0 * np.pi * np.arange(self.k) / self.k
        self.phase_rng = np.random.default_rng((seed, 2))
        self.no_fly = None
        if config.no_fly:
            self.no_fly = shapely.union_all(np.asarray(list(config.no_fly), dtype=object))
            shapely.prepare(self.no_fly)
        self._feasible: dict[tuple, bool] = {}
        self._scores: dict[tuple, Score] = {}
        self._evals: dict[tuple, LosEval] = {}
        self.n_evaluations = 0

    def batch(
        self, centres: ArrayLike, radii: ArrayLike, altitudes: ArrayLike | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
        """Centres (M, 2), radii (M,) and altitudes (M,) (m) of M orbits, and their
        cache keys (µm-rounded); ``altitudes`` default to :attr:`altitude`."""
        c = np.asarray(centres, dtype=float).reshape(-1, 2)
        r = np.broadcast_to(np.asarray(radii, dtype=float), (len(c),))
        h = np.broadcast_to(
            np.asarray(self.altitude if altitudes is None else altitudes, dtype=float), (len(c),)
        )
        keys = list(map(tuple, np.round(np.column_stack([c, r, h]), 6).tolist()))
        return c, r, h, keys

    def waypoints(self, centres: ArrayLike, radii: ArrayLike, altitudes: ArrayLike) -> np.ndarray:
        """UAV 0 positions (M*K, 3) for M orbits, orbit after orbit."""
        h = np.asarray(altitudes, dtype=float).reshape(-1, 1)
        return circle_xyz(centres, radii, self.theta, h).reshape(-1, 3)

    def evaluate(
        self,
        los: LosModel,
        centres: ArrayLike,
        radii: ArrayLike,
        altitudes: ArrayLike | None = None,
    ) -> list[LosEval]:
        """One LOS call for the M orbits not seen before (cached); a :class:`LosEval` each."""
        c, r, h, orbits = self.batch(centres, radii, altitudes)
        keys = [(id(los), key) for key in orbits]
        todo = list({keys[i]: i for i in range(len(c)) if keys[i] not in self._evals}.values())
        if todo:
            ev = los.evaluate(self.waypoints(c[todo], r[todo], h[todo]))
            self.n_evaluations += len(todo)
            w = ev.weights
            for j, i in enumerate(todo):
                rows = slice(j * self.k, (j + 1) * self.k)
                unknown = None if ev.unknown is None else ev.unknown[rows]
                self._evals[keys[i]] = LosEval(
                    ev.blocked[rows], w if w.ndim == 1 else w[rows], unknown
                )
        return [self._evals[key] for key in keys]

    def circle(
        self, centres: ArrayLike, radii: ArrayLike, altitudes: ArrayLike | None = None
    ) -> np.ndarray:
        """Clearance check points (M, P, 3) along each circle, at most CIRCLE_SPACING_M apart."""
        c, r, h, _ = self.batch(centres, radii, altitudes)
        p = ring_points(float(np.max(r)), CIRCLE_SPACING_M)
        return circle_xyz(c, r, 2.0 * np.pi * np.arange(p) / p, h[:, None])

    def over_dem(self, pts: np.ndarray) -> np.ndarray:
        """Whether every point of each row of ``pts`` (M, P, 3) has known ground, (M,)."""
        return np.asarray(np.isfinite(self.world.ground_z(pts[..., 0], pts[..., 1])).all(axis=-1))

    def min_clearance(self, pts: np.ndarray) -> np.ndarray:
        """Smallest ``world.clearance`` (m) of the points of each row of ``pts`` (M, P, 3), (M,)."""
        return self.world.clearance(pts.reshape(-1, 3)).reshape(pts.shape[:2]).min(axis=1)

    def feasible(
        self, centres: ArrayLike, radii: ArrayLike, altitudes: ArrayLike | None = None
    ) -> np.ndarray:
        """Feasibility (M,) of M circles, batched and cached.

        A circle is feasible over the DEM, off the no-fly zones, and when its
        check points clear the obstacles by ``clearance_m`` plus half their
        spacing. The orbit's height above the scene's highest point
        (``world.z_range``) is a lower bound of every clearance: the exact
        distances are computed only for the circles that bound does not settle.
        """
        c, r, h, keys = self.batch(centres, radii, altitudes)
        todo = [i for i, key in enumerate(keys) if key not in self._feasible]
        if todo:
            pts = self.circle(c[todo], r[todo], h[todo])
            half = np.pi * r[todo] / pts.shape[1]  # half the spacing of the check points
            ok = self.points_feasible(pts, half, h[todo])
            self._feasible.update(zip([keys[i] for i in todo], ok.tolist(), strict=True))
        return np.array([self._feasible[key] for key in keys])

    def points_feasible(
        self, pts: np.ndarray, half: np.ndarray, altitudes: np.ndarray
    ) -> np.ndarray:
        """Feasibility (M,) of M closed paths given by their check points (M, P, 3), in order
        along each path, ``half`` (M,) m apart at most from every point of the path.

        Feasible: over the DEM, clear of the obstacles by ``clearance_m`` plus ``half`` at
        every check point (the Lipschitz margin: a clearance changes by at most the distance
        moved, so the bound holds between the points), and off the no-fly zones (the closed
        polyline of the points). The path's height above the scene's highest point
        (``world.z_range``, ``altitudes`` (M,) m AMSL) is a lower bound of every clearance:
        the exact distances are computed only for the paths it does not settle.
        """
        ok = self.over_dem(pts)
        above = np.asarray(altitudes, dtype=float) - self.world.z_range[1] - BOUND_TOL_M
        exact = ok & (above - half < self.config.clearance_m)
        if exact.any():
            clear = self.min_clearance(pts[exact])
            ok[exact] = clear - half[exact] >= self.config.clearance_m
        if self.no_fly is not None:
            lines = shapely.linestrings(np.concatenate([pts, pts[:, :1]], axis=1)[..., :2])
            ok &= ~shapely.intersects(self.no_fly, lines)
        return ok

    def score(
        self, ev: LosEval, objective: str, n: int, restarts: int = RESTARTS
    ) -> tuple[float, np.ndarray, str]:
        """Best phases and cost (waypoint units) of one evaluated orbit; the UAVs at least
        ``config.min_gap_waypoints`` apart."""
        if n == 1:
            return float(ev.fractions.sum()), np.zeros(1, dtype=int), "exhaustive"
        obj = JointCost(ev.blocked, ev.weights) if objective == "joint" else Eq23Cost(ev.fractions)
        s, c, how = best_phases(obj, n, self.phase_rng, restarts, self.config.min_gap_waypoints)
        return c, s, how

    def score_many(
        self,
        los: LosModel,
        centres: ArrayLike,
        radii: ArrayLike,
        objective: str,
        n: int,
        restarts: int = RESTARTS,
        altitudes: ArrayLike | None = None,
    ) -> list[Score]:
        """Score M candidate orbits (cached per model); infeasible ones cost ``inf``."""
        c, r, h, orbits = self.batch(centres, radii, altitudes)
        keys = [(id(los), restarts, key) for key in orbits]
        ok = self.feasible(c, r, h)
        for i in np.flatnonzero(~ok).tolist():
            self._scores[keys[i]] = Score(
                c[i], float(r[i]), float(h[i]), np.inf, np.zeros(n, dtype=int), ""
            )
        todo = list({keys[i]: i for i in range(len(c)) if keys[i] not in self._scores}.values())
        if todo:
            evs = self.evaluate(los, c[todo], r[todo], h[todo])
            for i, ev in zip(todo, evs, strict=True):
                cost, s, how = self.score(ev, objective, n, restarts)
                self._scores[keys[i]] = Score(c[i], float(r[i]), float(h[i]), cost, s, how)
        return [self._scores[key] for key in keys]
