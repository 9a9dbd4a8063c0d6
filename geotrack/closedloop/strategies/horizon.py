"""Receding-horizon, transition-aware orbit choice: the ``horizon`` strategy and the ``oracle``.

At each replan :class:`Horizon` scores a set of candidate orbit *policies* by
flying the fleet's own kinematics (:func:`geotrack.closedloop.flight.rollout`, the model
and integration step the loop flies) forward from its **current** state over
a horizon of ``HorizonConfig.horizon_s`` seconds (default 25 s, five
replanning periods) against predicted target positions, and counting the
expected time the target is seen (:func:`geotrack.los.sensing.seen_probability`,
one Embree call for every candidate, time step, UAV and predicted position). Because every
candidate starts from where the UAVs are, the time a transition costs is in
its score: a move that does not pay for its transition scores below staying.

Candidates (:meth:`Horizon.candidates`):

- ``stay``: the orbit being flown, unchanged (centre, radius, altitude, phases);
- ``track``: an orbit that follows the target — in each ``t_opt`` segment of
  the rollout centred on the mean predicted target position ``lead`` seconds
  after the segment starts, plus a fixed offset (0, or 50, 100 and 150 m in
  six directions) — for every lead time (0 and 5 s), offset and radius (three,
  from the turn radius to the configured bound,
  :func:`geotrack.closedloop.strategies.visibility_volume.radius_bounds`), UAVs evenly spaced, at
  the configured altitude (the maximum allowed: any lower orbit only lowers
  the elevation angles, so altitude is not searched). With zero lead and
  offset and the configured radius this is the ``centred`` strategy's orbit.

Candidates whose first orbit the planner would refuse
(:meth:`geotrack.planner.problem.OrbitProblem.feasible`: clearance, DEM,
no-fly zones) are
dropped. A candidate whose rollout brings two UAVs within
:data:`~geotrack.closedloop.spacing.PLANNED_SEPARATION_M` of each other, or a UAV
closer than the clearance to an obstacle (on the way onto its orbits too), loses,
per step, more than any candidate can be seen (:meth:`Horizon.score`,
:mod:`~geotrack.closedloop.spacing`). Near-ties (within ``HorizonConfig.tie_s``
of the best score) go to the candidate whose UAVs stay nearest the target (mean predicted range): on
open maps, where every candidate sees the target, this keeps the fleet close
to a fast target. Hysteresis: the policy chosen at the previous replan (at the
start: ``stay``) is kept unless the best scores more than
``HorizonConfig.margin_s`` seconds above it.

Prediction (:func:`predict_free`, :func:`predict_roads`): particles leave the
last observed position at the last observation's time with the observed
velocity — on the road network, when the planner's target model is
``"roads"``, along random routes that start in the observed direction; else
with a diffusing heading, turning away from buildings and the map's edge —
so while the target is unseen they spread over the region it can have
reached. Common random numbers: every candidate is scored on the same
particles, seeded by the plan seed and the time.

The ``oracle`` is the same object with the true track: its single "particle"
is the target's true future, and its rollouts integrate exactly as the loop
flies (``SimConfig.dt_s`` and ``substeps``). It knows what no tracker knows
and is an upper reference, not a flyable strategy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop.flight import rollout
from geotrack.closedloop.spacing import fleet_conflicts
from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.closedloop.strategies.visibility_volume import radius_bounds
from geotrack.io.roads import RoadNetwork
from geotrack.los.sensing import seen_probability
from geotrack.orbit import Orbit
from geotrack.planner.problem import OrbitProblem
from geotrack.world.open_ground import open_ground

if TYPE_CHECKING:
    from geotrack.closedloop.config import SimConfig
    from geotrack.closedloop.observation import TargetEstimate
    from geotrack.closedloop.strategies.base import Situation
    from geotrack.config import PlanConfig
    from geotrack.io.tracks import TargetTrack
    from geotrack.world import World


@dataclass(frozen=True)
class HorizonConfig:
    """Parameters of the receding-horizon strategy.

    Parameters
    ----------
    horizon_s : float
        Rollout horizon ``H`` (s); rounded up to whole replanning periods.
    n_particles : int
        Predicted target trajectories.
    dt_s : float
        Time step (s) of the rollouts' log and of the seen count (the oracle
        uses the loop's ``SimConfig.dt_s``).
    substeps : int
        Integration sub-steps per ``dt_s`` of the rollouts (the oracle: the
        loop's ``SimConfig.substeps``, so its rollouts are the flight itself).
    lead_times_s : tuple of float
        Lead times (s) of the ``track`` candidates' centres.
    offsets_m : tuple of float
        Distances (m) of the ``track`` candidates' centres from the predicted
        position (0: on it), each in ``n_directions`` directions.
    n_directions : int
        Directions of each non-zero offset.
    n_radii : int
        Radii from the turn radius to the bound, evenly spaced.
    margin_s : float
        Hysteresis (s of expected seen time over the horizon).
    tie_s : float
        Candidates within this much (s) of the best score tie; among them the
        one whose UAVs stay nearest the target (mean predicted range) wins.
    turn_sd : float
        Heading diffusion of the free-motion particles (rad per sqrt(s)).
    speed_sd : float
        Spread of the particles' speeds, as a fraction of ``v_tgt``.
    """

    horizon_s: float = 25.0
    n_particles: int = 16
    dt_s: float = 1.0
    substeps: int = 4
    lead_times_s: tuple[float, ...] = (0.0, 5.0)
    offsets_m: tuple[float, ...] = (0.0, 50.0, 100.0, 150.0)
    n_directions: int = 6
    n_radii: int = 3
    margin_s: float = 1.0
    tie_s: float = 0.1
    turn_sd: float = 0.35
    speed_sd: float = 0.25


@dataclass(frozen=True)
class Candidates:
    """Candidate orbit policies of one replan.

    Attributes
    ----------
    keys : list of tuple
        Identity of each candidate across replans (for the hysteresis).
    centres_xy : ndarray (M, K, 2)
        Orbit centre in each of the ``K`` rollout segments (m).
    radii_m, altitudes_m : ndarray (M,)
        Radius (m) and altitude AMSL (m).
    phases_rad : ndarray (M, n)
        Separation angles (rad).
    """

    keys: list[tuple]
    centres_xy: np.ndarray
    radii_m: np.ndarray
    altitudes_m: np.ndarray
    phases_rad: np.ndarray

    def take(self, keep: np.ndarray) -> Candidates:
        """The candidates where ``keep`` (M,) is True."""
        idx = np.flatnonzero(keep)
        return Candidates(
            [self.keys[i] for i in idx],
            self.centres_xy[idx],
            self.radii_m[idx],
            self.altitudes_m[idx],
            self.phases_rad[idx],
        )


def predict_free(
    world: World,
    estimate: TargetEstimate,
    times_s: np.ndarray,
    n: int,
    max_speed_mps: float,
    rng: np.random.Generator,
    turn_sd: float,
    speed_sd: float,
    dt_s: float = 1.0,
) -> np.ndarray:
    """Particles of a freely moving target from its last observation.

    Each particle starts at the last observed position at the time of that
    observation and moves at a constant speed drawn around the observed speed
    (sd ``speed_sd * v_tgt``, clipped to ``[0, v_tgt]``) with a heading that
    starts along the observed velocity (uniform when it is unknown) and
    diffuses by ``turn_sd`` rad per sqrt(s). A step that would end inside a
    building or off the map (:func:`geotrack.world.open_ground.open_ground`) is not
    taken and the particle turns away by a random angle in ``[pi/2, 3 pi/2]``,
    so the particles stay in the streets and open spaces the target can use.

    Parameters
    ----------
    world : World
        The map.
    estimate : TargetEstimate
        Last observations.
    times_s : ndarray (T,)
        Times (s) at which positions are wanted, not before the last observation.
    n : int
        Particles.
    max_speed_mps : float
        ``v_tgt`` (m/s).
    rng : numpy.random.Generator
        Random source.
    turn_sd, speed_sd : float
        Heading diffusion (rad/sqrt(s)) and relative speed spread.
    dt_s : float
        Integration step (s).

    Returns
    -------
    ndarray (n, T, 2)
        Positions (m).
    """
    t0 = estimate.last_t_s
    v = estimate.velocity_mps
    speed0 = float(np.hypot(*v))
    steps = int(np.ceil((float(np.max(times_s)) - t0) / dt_s)) + 1
    if speed0 > 1e-6:
        psi = np.full(n, np.arctan2(v[1], v[0]))
    else:
        psi = rng.uniform(0.0, 2.0 * np.pi, n)
    speed = np.clip(speed0 + rng.normal(0.0, speed_sd * max_speed_mps, n), 0.0, max_speed_mps)
    turn = rng.normal(0.0, turn_sd * np.sqrt(dt_s), (steps, n))
    away = rng.uniform(0.5 * np.pi, 1.5 * np.pi, (steps, n))
    path = np.empty((n, steps + 1, 2))
    path[:, 0] = estimate.last_xy
    for k in range(steps):
        psi = psi + turn[k]
        prop = path[:, k] + (speed * dt_s)[:, None] * np.column_stack([np.cos(psi), np.sin(psi)])
        ok = open_ground(world, prop)
        path[:, k + 1] = np.where(ok[:, None], prop, path[:, k])
        psi = np.where(ok, psi, psi + away[k])
    return _interp_grid(path, (np.asarray(times_s) - t0) / dt_s)


def predict_roads(
    network: RoadNetwork,
    estimate: TargetEstimate,
    times_s: np.ndarray,
    n: int,
    max_speed_mps: float,
    rng: np.random.Generator,
    speed_sd: float,
) -> np.ndarray:
    """Particles of a target driving on the road network from its last observation.

    Each particle drives a random route (:meth:`RoadNetwork.random_route`,
    leaving in the observed direction of travel) at a constant speed drawn
    as in :func:`predict_free`.

    Parameters
    ----------
    network : RoadNetwork
        The roads.
    estimate : TargetEstimate
        Last observations.
    times_s : ndarray (T,)
        Times (s), not before the last observation.
    n, max_speed_mps, rng :
        As :func:`predict_free`.
    speed_sd : float
        Relative speed spread.

    Returns
    -------
    ndarray (n, T, 2)
        Positions on the roads (m).
    """
    t0 = estimate.last_t_s
    v = estimate.velocity_mps
    speed = np.clip(
        float(np.hypot(*v)) + rng.normal(0.0, speed_sd * max_speed_mps, n), 0.0, max_speed_mps
    )
    dist = speed[:, None] * (np.asarray(times_s) - t0)[None, :]
    out = np.empty((n, len(times_s), 2))
    for i in range(n):
        route = network.random_route(estimate.last_xy, float(dist[i, -1]) + 1.0, rng, v)
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
        out[i, :, 0] = np.interp(dist[i], s, route[:, 0])
        out[i, :, 1] = np.interp(dist[i], s, route[:, 1])
    return out


def _interp_grid(path: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``path`` (n, G, 2) sampled at fractional grid indices ``u`` (T,), linearly: (n, T, 2)."""
    u = np.clip(u, 0.0, path.shape[1] - 1.0)
    i = np.minimum(np.floor(u).astype(int), path.shape[1] - 2)
    f = (u - i)[None, :, None]
    return path[:, i] * (1.0 - f) + path[:, i + 1] * f


@dataclass
class Horizon:
    """The ``horizon`` strategy (``truth=None``) or the ``oracle`` reference (module docstring).

    Parameters
    ----------
    world : World
        The scene.
    plan_config : PlanConfig
        Orbit altitude, radius bound, UAV count, target height and speed bound,
        sensor range, clearance, ``t_opt_s`` (s: the replanning period), seed,
        target model and roads.
    sim : SimConfig
        The aircraft, guidance and wind the rollouts fly.
    truth : TargetTrack, optional
        The target's true motion: makes this the ``oracle``.
    config : HorizonConfig
        Strategy parameters.
    """

    world: World
    plan_config: PlanConfig
    sim: SimConfig
    truth: TargetTrack | None = None
    config: HorizonConfig = field(default_factory=HorizonConfig)

    def __post_init__(self) -> None:
        pc = self.plan_config
        self.period_s = float(pc.t_opt_s)
        self.n_seg = max(1, int(np.ceil(self.config.horizon_s / self.period_s - 1e-9)))
        # the oracle integrates its rollouts exactly as the loop flies; horizon more coarsely
        exact = self.truth is not None
        self.dt_s = self.sim.dt_s if exact else self.config.dt_s
        self.substeps = self.sim.substeps if exact else self.config.substeps
        self.per_seg = max(1, int(round(self.period_s / self.dt_s)))
        self.r_min, self.r_max = radius_bounds(pc, self.sim.aircraft.min_turn_radius_m)
        self.incumbent: tuple = ("stay",)
        roads = pc.roads if pc.target_model == "roads" else None
        self.network: RoadNetwork | None = (
            roads
            if roads is None or isinstance(roads, RoadNetwork)
            else RoadNetwork.from_lines(roads)
        )
        self.last_scores: dict[tuple, float] = {}

    # ------------------------------------------------------------------ prediction
    def times(self, t_s: float) -> np.ndarray:
        """Rollout sample times (s) after ``t_s``."""
        return t_s + self.dt_s * np.arange(1, self.n_seg * self.per_seg + 1)

    def predicted(self, now: Situation, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Target positions (S, T, 3) at ``times_s`` and their weights (T, S), summing to 1.

        The oracle's single "particle" is the true track; the strategy's are
        :func:`predict_roads` or :func:`predict_free` particles, weighted 0
        inside buildings and off the map.
        """
        pc, hc = self.plan_config, self.config
        if self.truth is not None:
            xy = self.truth.position(times_s)[None]
        else:
            rng = np.random.default_rng((pc.seed, round(now.t_s * 1000)))
            if self.network is not None:
                xy = predict_roads(
                    self.network, now.estimate, times_s, hc.n_particles, pc.target_speed_mps,
                    rng, hc.speed_sd,
                )  # fmt: skip
            else:
                xy = predict_free(
                    self.world, now.estimate, times_s, hc.n_particles, pc.target_speed_mps, rng,
                    hc.turn_sd, hc.speed_sd,
                )  # fmt: skip
        z = self.world.ground_z(xy[..., 0], xy[..., 1])
        ok = np.isfinite(z)
        w = ok.T.astype(float)
        total = w.sum(axis=1, keepdims=True)
        w = np.divide(w, total, out=np.zeros_like(w), where=total > 0)
        xyz = np.concatenate([xy, (np.where(ok, z, 0.0) + pc.target_height_m)[..., None]], -1)
        return xyz, w

    # ------------------------------------------------------------------ candidates
    def candidates(self, now: Situation, track_xy: np.ndarray) -> Candidates:
        """Every candidate policy of this replan.

        Parameters
        ----------
        now : Situation
            The current orbit (the ``stay`` candidate).
        track_xy : ndarray (L, K, 2)
            Predicted target position (m) at lead time ``l`` after the start
            of segment ``k`` of the rollout.

        Returns
        -------
        Candidates
        """
        hc, pc = self.config, self.plan_config
        n = int(pc.n_uavs)
        cur = now.orbit
        base = centred_orbit(self.world, now.estimate.last_xy, pc)
        ang = 2.0 * np.pi * np.arange(hc.n_directions) / hc.n_directions
        dist = [0.0] + [float(d) for d in hc.offsets_m if d > 0]
        polar = [(0.0, 0.0)] + [(d, a) for d in dist[1:] for a in ang]  # (distance, angle)
        off = np.array([[d * np.cos(a), d * np.sin(a)] for d, a in polar])  # (O, 2)
        radius_set = np.unique(np.linspace(self.r_min, self.r_max, hc.n_radii))
        li, oi, ri = (g.ravel() for g in np.indices((len(track_xy), len(off), len(radius_set))))
        keys = [("stay",)] + [
            ("track", hc.lead_times_s[i], polar[o][0], round(polar[o][1], 6), float(radius_set[r]))
            for i, o, r in zip(li, oi, ri, strict=True)
        ]
        centres = np.concatenate(
            [cur.centre_xy[None, None].repeat(self.n_seg, axis=1), track_xy[li] + off[oi, None]]
        )
        return Candidates(
            keys,
            centres,
            np.concatenate([[cur.radius_m], radius_set[ri]]),
            np.concatenate([[cur.altitude_m], np.full(len(li), base.altitude_m)]),
            np.concatenate(
                [cur.phases_rad[None], np.tile(2 * np.pi * np.arange(n) / n, (len(li), 1))]
            ),
        )

    # ------------------------------------------------------------------ scoring
    def score(
        self, now: Situation, cand: Candidates, xyz: np.ndarray, w: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Expected seen time (s) and mean range (m) of each candidate over the horizon.

        Parameters
        ----------
        now : Situation
            The fleet's current state.
        cand : Candidates
            The candidates.
        xyz : ndarray (S, T, 3)
            Predicted target positions at :meth:`times` (m).
        w : ndarray (T, S)
            Their weights.

        Returns
        -------
        seen_s : ndarray (M,)
            ``dt * sum_t sum_s w[t, s] * [some UAV sees particle s at t]`` (s).
        range_m : ndarray (M,)
            Mean UAV-to-particle distance (m), weighted alike.

        Notes
        -----
        Separation (:mod:`~geotrack.closedloop.spacing`): ``seen_s`` is lowered, for every
        step at which two UAVs of the candidate's rollout come within
        :data:`~geotrack.closedloop.spacing.PLANNED_SEPARATION_M`, by more than any candidate
        can be seen (the horizon plus 1 s). Clearance: likewise for every rollout sample
        at which some UAV is closer than ``PlanConfig.clearance_m`` to an obstacle
        (:meth:`World.clearance`): the flight onto a candidate's orbit, not only the orbit
        the planner checks, must keep the clearance.
        """
        uav = rollout(
            now.state,
            cand.centres_xy,
            cand.radii_m,
            cand.altitudes_m,
            cand.phases_rad,
            self.period_s,
            self.sim.aircraft,
            guidance=self.sim.guidance,
            wind_xy=self.sim.wind_xy,
            dt_s=self.dt_s,
            substeps=self.substeps,
        )[:, :, :, None, :]  # (M, T, n, 1, 3)
        tgt = np.transpose(xyz, (1, 0, 2))[None, :, None]  # (1, T, 1, S, 3)
        cfg = self.plan_config
        p = seen_probability(self.world, uav, tgt, cfg.sensor, cfg.unknown)  # (M, T, n, S)
        vis = 1.0 - np.prod(1.0 - p, axis=2)  # some UAV sees it, (M, T, S)
        dist = np.linalg.norm(uav - tgt, axis=-1).mean(axis=2)  # (M, T, S)
        start = np.broadcast_to(now.state.xyz, (len(uav), 1, *now.state.xyz.shape))
        crowded = fleet_conflicts(np.concatenate([start, uav[:, :, :, 0]], axis=1))
        near = self.world.clearance(uav.reshape(-1, 3)).reshape(uav.shape[:3]) < cfg.clearance_m
        blocked = near.any(axis=2).sum(axis=1)  # rollout samples with a UAV too close
        penalty = uav.shape[1] * self.dt_s + 1.0  # more than any candidate can be seen (s)
        return (
            np.einsum("mts,ts->m", vis, w) * self.dt_s - penalty * (crowded + blocked),
            np.einsum("mts,ts->m", dist, w) / max(float(w.sum()), 1e-12),
        )

    def replan(self, now: Situation) -> Orbit:
        """The first orbit of the best candidate policy (with hysteresis).

        Parameters
        ----------
        now : Situation
            Time, estimate, fleet state and current orbit.

        Returns
        -------
        Orbit
        """
        times = self.times(now.t_s)
        leads = np.asarray(self.config.lead_times_s)
        seg_start = now.t_s + self.period_s * np.arange(self.n_seg)
        at = (seg_start[None, :] + leads[:, None]).ravel()
        xyz, w = self.predicted(now, np.concatenate([times, at]))
        track_xy = xyz[:, len(times) :, :2].mean(axis=0).reshape(len(leads), self.n_seg, 2)
        xyz, w = xyz[:, : len(times)], w[: len(times)]
        cand = self.candidates(now, track_xy)
        problem = OrbitProblem(
            self.world,
            self.plan_config,
            now.estimate.last_xy,
            float(cand.altitudes_m[1]),
            self.plan_config.seed,
        )
        ok = problem.feasible(cand.centres_xy[1:, 0], cand.radii_m[1:])
        cand = cand.take(np.concatenate([[True], ok]))
        scores, ranges = self.score(now, cand, xyz, w)
        self.last_scores = dict(zip(cand.keys, scores.tolist(), strict=True))
        near = np.flatnonzero(scores >= scores.max() - self.config.tie_s)
        best = int(near[np.argmin(ranges[near])])
        keep = self.incumbent if self.incumbent in self.last_scores else ("stay",)
        if scores[best] <= self.last_scores[keep] + self.config.margin_s:
            best = cand.keys.index(keep)
        self.incumbent = cand.keys[best]
        return Orbit(
            cand.centres_xy[best, 0],
            float(cand.radii_m[best]),
            float(cand.altitudes_m[best]),
            cand.phases_rad[best],
        )
