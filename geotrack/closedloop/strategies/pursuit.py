"""The ``pursuit`` strategy: receding horizon over the fixed-wing's motion primitives.

At each replan :class:`Pursuit` chooses, for each UAV, a path over the next
``PursuitConfig.horizon_s`` seconds (default 30 s) made of segments of one
replanning period, each an exact arc at a constant turn rate and airspeed:
turn rates ``f * turn_margin * v / r_min`` for the fractions ``f`` of
``turn_fractions`` (finer, ``first_turn_fractions``, in the first segment,
the one flown until the next replan), airspeeds from the slowest to the fastest
allowed. ``turn_margin`` < 1 leaves the path follower room to correct (the
flown track turns at most at ``v / r_min``,
:func:`geotrack.closedloop.flight.follow`).

- **Score**: the expected time the target is seen along the path — every
  ``dt_s`` the predicted target particles (:class:`~geotrack.closedloop.strategies.horizon.Predictor`,
  the ``horizon`` strategy's predictor: they spread over the region the target
  can have reached while it is lost) each seen with
  :func:`geotrack.los.sensing.seen_probability` (sensor limits, coverage policy,
  foliage), weighted — one batched Embree call per search depth.
- **Terminal value**, so that the search is not myopic: minus
  ``terminal_weight`` times the time the UAV would need, from where the path
  ends, to be over the predicted target then (the straight distance at the
  nominal airspeed plus the turn towards it at the minimum radius), averaged
  over the particles; it also ranks the partial paths of the search.
- **Search**: a beam search, depth by depth (one segment each), keeping the
  ``beam_width`` best partial paths by score plus terminal value, at most one
  per end cell (``diversity_m``) and heading sector (``diversity_headings``);
  the previous replan's path, continued, is scored too and kept unless a new
  one scores ``margin_s`` more.
- **Airspace**: a sample in a cell that is not free
  (:meth:`~geotrack.closedloop.airspace.Airspace.free_on_grid`: the planner's
  clearance over buildings and terrain, known ground, no-fly zones, the
  coverage under ``unknown="blocked"``) costs more than any path can be seen,
  so no path goes there when another can help it.
- **Fleet**: the UAVs plan one after the other, each for the expected time
  seen that the others miss: the particles' weights are multiplied by
  ``1 - p_j`` for every other UAV ``j`` (its new path if planned already this
  replan, else its previous path continued).

The chosen paths are returned as one :class:`~geotrack.closedloop.references.FlightPath`
(positions every loop ``dt`` at the altitude of the ``centred`` orbit, from
the UAVs' current positions), flown by path following.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop.airspace import Airspace
from geotrack.closedloop.lattice import arc_offsets
from geotrack.closedloop.references import FlightPath
from geotrack.closedloop.strategies.horizon import Predictor
from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.los.sensing import seen_probability

if TYPE_CHECKING:
    from geotrack.closedloop.config import SimConfig
    from geotrack.closedloop.strategies.base import Situation
    from geotrack.config import PlanConfig
    from geotrack.world import World


@dataclass(frozen=True)
class PursuitConfig:
    """Parameters of the ``pursuit`` strategy (module docstring).

    Parameters
    ----------
    horizon_s : float
        Planning horizon (s), rounded up to whole replanning periods.
    turn_fractions : tuple of float
        Turn rates of the segments after the first, as fractions of the largest.
    first_turn_fractions : tuple of float
        Turn rates of the first segment, as fractions of the largest.
    n_airspeeds : int
        Airspeeds per segment, evenly spaced from the slowest to the fastest.
    turn_margin : float
        The largest planned turn rate, as a fraction of ``v / r_min``.
    beam_width : int
        Partial paths kept at each depth.
    n_particles : int
        Predicted target trajectories.
    dt_s : float
        Time step (s) of the seen count along the paths.
    terminal_weight : float
        Seconds of seen time one second of time-to-target at the horizon's end costs.
    diversity_m : float
        Side (m) of the cells of which the beam keeps one partial path each (with
        ``diversity_headings`` heading sectors).
    diversity_headings : int
        Heading sectors of that rule.
    margin_s : float
        Hysteresis (s of expected seen time): the previous path, continued, is kept
        unless a new one scores this much more.
    turn_sd, speed_sd : float
        Heading diffusion (rad/sqrt(s)) and relative speed spread of the particles.
    """

    horizon_s: float = 30.0
    turn_fractions: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    first_turn_fractions: tuple[float, ...] = (-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0)
    n_airspeeds: int = 3
    turn_margin: float = 0.9
    beam_width: int = 8
    n_particles: int = 16
    dt_s: float = 1.0
    terminal_weight: float = 0.2
    diversity_m: float = 25.0
    diversity_headings: int = 12
    margin_s: float = 0.5
    turn_sd: float = 0.35
    speed_sd: float = 0.25


@dataclass
class _Plan:
    """One UAV's primitives: a turn rate (rad/s) and an airspeed (m/s) per segment."""

    turn: np.ndarray
    speed: np.ndarray


@dataclass
class Pursuit:
    """The ``pursuit`` strategy (module docstring); one object per mission.

    Parameters
    ----------
    world : World
        The scene.
    plan_config : PlanConfig
        Altitude, UAVs, target speed bound and height, sensor, coverage policy,
        clearance, no-fly zones, ``t_opt_s`` (s: the replanning period and segment),
        seed, target model and roads.
    sim : SimConfig
        Aircraft, wind and ``dt_s`` (the returned path's sample step).
    config : PursuitConfig
        Strategy parameters.
    """

    world: World
    plan_config: PlanConfig
    sim: SimConfig
    config: PursuitConfig = field(default_factory=PursuitConfig)

    def __post_init__(self) -> None:
        pc, c = self.plan_config, self.config
        self.segment_s = float(pc.t_opt_s)
        self.depth = max(1, math.ceil(c.horizon_s / self.segment_s - 1e-9))
        self.per_seg = max(1, round(self.segment_s / c.dt_s))
        self.dt_s = self.segment_s / self.per_seg
        self.airspace = Airspace(self.world, pc)
        self.predictor = Predictor(self.world, pc, c.n_particles, c.turn_sd, c.speed_sd)
        ac = self.sim.aircraft
        self.speeds = (
            np.array([ac.airspeed_mps])
            if c.n_airspeeds == 1
            else np.linspace(ac.v_min, ac.v_max, c.n_airspeeds)
        )
        self.wind = np.asarray(self.sim.wind_xy, float)
        self.previous: list[_Plan] | None = None

    # ------------------------------------------------------------------ geometry
    def _positions(
        self, xy: np.ndarray, psi: np.ndarray, turn: np.ndarray, speed: np.ndarray, t: np.ndarray
    ) -> np.ndarray:
        """Positions (M, len(t), 2) after ``t`` s of one segment from ``xy`` (M, 2), ``psi`` (M,)."""
        air = arc_offsets(psi[:, None], speed[:, None], turn[:, None], t[None, :])
        return xy[:, None, :] + air + self.wind * t[None, :, None]

    def _fly(self, xy: np.ndarray, psi: float, plan: _Plan, step: float) -> np.ndarray:
        """A UAV's positions (D * segment / step, 2) every ``step`` s along ``plan``, from ``xy``."""
        per = round(self.segment_s / step)
        t = step * np.arange(1, per + 1)
        out, at, heading = [], np.asarray(xy, float)[None], np.array([psi])
        for turn, speed in zip(plan.turn, plan.speed, strict=True):
            seg = self._positions(at, heading, np.array([turn]), np.array([speed]), t)[0]
            out.append(seg)
            at, heading = seg[-1:], heading + turn * self.segment_s
        return np.concatenate(out)

    # ------------------------------------------------------------------ scoring
    def _seen(self, uav_xy: np.ndarray, altitude: float, tgt: np.ndarray) -> np.ndarray:
        """Seen probabilities (..., T, S) of UAV positions (..., T, 2) and particles (S, T, 3)."""
        uav = np.concatenate([uav_xy, np.full(uav_xy.shape[:-1] + (1,), altitude)], -1)
        cfg = self.plan_config
        return seen_probability(
            self.world, uav[..., None, :], np.swapaxes(tgt, 0, 1), cfg.sensor, cfg.unknown
        )

    def _blocked(self, uav_xy: np.ndarray, altitude: float) -> np.ndarray:
        """Samples (...,) of ``uav_xy`` (..., T, 2) in cells that are not free."""
        return (~self.airspace.free_on_grid(uav_xy, altitude)).sum(axis=-1)

    def _terminal(
        self, xy: np.ndarray, psi: np.ndarray, tgt_xy: np.ndarray, w: np.ndarray
    ) -> np.ndarray:
        """Minus ``terminal_weight`` times the expected time (s) to be over the target (M,).

        ``xy`` (M, 2), ``psi`` (M,): where the paths end; ``tgt_xy`` (S, 2) and ``w`` (S,):
        the particles then. Time: straight distance at the nominal airspeed plus the
        turn towards the particle at the minimum radius.
        """
        ac = self.sim.aircraft
        rel = tgt_xy[None, :, :] - xy[:, None, :]
        dist = np.hypot(rel[..., 0], rel[..., 1])
        off = np.abs(np.angle(np.exp(1j * (np.arctan2(rel[..., 1], rel[..., 0]) - psi[:, None]))))
        t = (dist + ac.min_turn_radius_m * off) / ac.airspeed_mps
        return -self.config.terminal_weight * (t * w[None, :]).sum(axis=1)

    # ------------------------------------------------------------------ search
    def _search(
        self,
        xy0: np.ndarray,
        psi0: float,
        altitude: float,
        tgt: np.ndarray,
        weight: np.ndarray,
        keep: _Plan | None,
    ) -> _Plan:
        """The best plan of one UAV from ``xy0``, ``psi0`` against particles ``tgt`` (S, T, 3)
        weighted ``weight`` (T, S); ``keep``: the previous plan continued (hysteresis)."""
        c, ac = self.config, self.sim.aircraft
        t = self.dt_s * np.arange(1, self.per_seg + 1)
        penalty = self.depth * self.segment_s + 1.0
        xy, psi = np.asarray(xy0, float)[None], np.array([float(psi0)])
        score = np.zeros(1)
        turns, speeds = np.zeros((1, 0)), np.zeros((1, 0))
        for d in range(self.depth):
            frac = np.asarray(c.first_turn_fractions if d == 0 else c.turn_fractions)
            f, v = (g.ravel() for g in np.meshgrid(frac, self.speeds, indexing="ij"))
            n_b, n_a = len(psi), len(f)
            parent = np.repeat(np.arange(n_b), n_a)
            speed = np.tile(v, n_b)
            turn = np.tile(f * c.turn_margin * v / ac.min_turn_radius_m, n_b)
            pos = self._positions(xy[parent], psi[parent], turn, speed, t)  # (M, n_t, 2)
            k = slice(d * self.per_seg, (d + 1) * self.per_seg)
            p = self._seen(pos, altitude, tgt[:, k])  # (M, n_t, S)
            gain = np.einsum("mts,ts->m", p, weight[k]) * self.dt_s
            score_c = score[parent] + gain - penalty * self._blocked(pos, altitude)
            end_xy, end_psi = pos[:, -1], psi[parent] + turn * self.segment_s
            last = (d + 1) * self.per_seg - 1
            w_end = weight[last] / max(float(weight[last].sum()), 1e-12)
            rank = score_c + self._terminal(end_xy, end_psi, tgt[:, last, :2], w_end)
            chosen = self._diverse_best(rank, end_xy, end_psi)
            xy, psi, score = end_xy[chosen], end_psi[chosen], score_c[chosen]
            turns = np.column_stack([turns[parent[chosen]], turn[chosen]])
            speeds = np.column_stack([speeds[parent[chosen]], speed[chosen]])
            final_rank = rank[chosen]
        best = _Plan(turns[0], speeds[0])
        if keep is not None:
            kept = self._total(xy0, psi0, altitude, tgt, weight, keep)
            if kept + c.margin_s >= float(final_rank[0]):
                return keep
        return best

    def _diverse_best(self, rank: np.ndarray, xy: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """Indices of the ``beam_width`` best ranks, at most one per end cell and heading sector."""
        c = self.config
        sector = np.floor(np.mod(psi, 2 * np.pi) / (2 * np.pi) * c.diversity_headings)
        cell = np.floor(xy / c.diversity_m)
        order = np.argsort(-rank, kind="stable")
        keys = np.column_stack([cell, sector])[order]
        _, first = np.unique(keys, axis=0, return_index=True)
        return order[np.sort(first)][: c.beam_width]

    def _total(
        self,
        xy0: np.ndarray,
        psi0: float,
        altitude: float,
        tgt: np.ndarray,
        weight: np.ndarray,
        plan: _Plan,
    ) -> float:
        """Score plus terminal value of one whole plan (the search's final ranking)."""
        pos = self._fly(xy0, psi0, plan, self.dt_s)  # (T, 2)
        p = self._seen(pos, altitude, tgt)  # (T, S)
        penalty = self.depth * self.segment_s + 1.0
        score = float((p * weight).sum()) * self.dt_s - penalty * int(self._blocked(pos, altitude))
        psi_end = psi0 + float(plan.turn.sum()) * self.segment_s
        last = weight[-1] / max(float(weight[-1].sum()), 1e-12)
        term = self._terminal(pos[-1:], np.array([psi_end]), tgt[:, -1, :2], last)
        return score + float(term[0])

    # ------------------------------------------------------------------ replan
    def replan(self, now: Situation) -> FlightPath:
        """Every UAV's path over the horizon, from where the fleet is (module docstring).

        Parameters
        ----------
        now : Situation
            Time, estimate and the fleet's state.

        Returns
        -------
        FlightPath
            Positions every ``sim.dt_s`` from ``now.t_s`` (the UAVs' current positions)
            to the horizon's end, at the ``centred`` orbit's altitude (m AMSL).
        """
        pc, state = self.plan_config, now.state
        n = len(state.heading_rad)
        altitude = centred_orbit(self.world, now.estimate.last_xy, pc).altitude_m
        times = now.t_s + self.dt_s * np.arange(1, self.depth * self.per_seg + 1)
        tgt, w = self.predictor.predict(now, times)
        xy0 = state.xyz[:, :2]
        kept = self._continued()
        paths: list[np.ndarray | None] = [
            None if kept is None else self._fly(xy0[i], float(state.heading_rad[i]), kept[i],
                                                self.dt_s)
            for i in range(n)
        ]  # fmt: skip
        seen = [None if p is None else self._seen(p, altitude, tgt) for p in paths]
        plans: list[_Plan] = []
        for i in range(n):
            others = np.ones_like(w)
            for j in range(n):
                if j != i and seen[j] is not None:
                    others = others * (1.0 - seen[j])
            keep = None if kept is None else kept[i]
            plan = self._search(xy0[i], float(state.heading_rad[i]), altitude, tgt, w * others,
                                keep)  # fmt: skip
            plans.append(plan)
            paths[i] = self._fly(xy0[i], float(state.heading_rad[i]), plan, self.dt_s)
            seen[i] = self._seen(paths[i], altitude, tgt)
        self.previous = plans
        step = float(self.sim.dt_s)
        out = np.empty((self.depth * round(self.segment_s / step) + 1, n, 3))
        for i, plan in enumerate(plans):
            out[0, i, :2] = xy0[i]
            out[1:, i, :2] = self._fly(xy0[i], float(state.heading_rad[i]), plan, step)
        out[..., 2] = altitude
        return FlightPath(now.t_s + step * np.arange(len(out)), out)

    def _continued(self) -> list[_Plan] | None:
        """The previous plans without their first segment, their last one repeated."""
        if self.previous is None:
            return None
        return [
            _Plan(np.append(p.turn[1:], p.turn[-1]), np.append(p.speed[1:], p.speed[-1]))
            for p in self.previous
        ]
