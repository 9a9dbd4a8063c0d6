"""The ``pursuit`` strategy: receding horizon over the fixed-wing's motion primitives.

At each replan :class:`Pursuit` chooses, for each UAV, a free-form path over
the next ``PursuitConfig.horizon_s`` seconds (default 30 s) made of segments —
``fine_segments`` of half a replanning period first, then whole periods — each
an exact arc at a constant turn rate and airspeed: turn rates
``f * turn_margin * v / r_min`` for the fractions ``f`` of ``turn_fractions``,
airspeeds from the slowest to the fastest allowed.
``turn_margin`` < 1 leaves the path follower room to correct (the flown track
turns at most at ``v / r_min``, :func:`geotrack.closedloop.flight.follow`).

- **What the UAV would see.** The predicted target particles
  (:meth:`~geotrack.closedloop.strategies.horizon.Horizon.predicted`, the
  ``horizon`` strategy's predictor with this strategy's particle count and
  spreads: while the target is lost they spread over the region it can have
  reached) are taken every ``dt_s`` seconds. For a target standing
  at the centre of a cell of ``fan_cell_m``, a *fan* of ``n_azimuths`` x
  ``n_radii`` points at the UAVs' altitude (radii denser near the target, out
  to the sensor's horizontal range) is tested with the one seen rule,
  :func:`geotrack.los.sensing.seen_probability` (sensor limits, coverage
  policy, foliage), in one batched Embree call per replan for the cells not met
  before: the fans are kept for the mission (lines of sight do not change), so
  a target that stays in the same streets costs few new rays. A UAV position
  sees a particle with the probability interpolated (bilinearly in azimuth and
  radius) in the fan of the particle's cell, placed on the particle. The search
  itself casts no ray.
- **Score**: the expected time seen, ``sum_t sum_s w[t, s] p[t, s] dt``, over
  the horizon, every ``dt_s`` seconds.
- **Terminal value**, so that the search is not myopic: ``terminal_s`` times
  the expected probability of seeing the target from where the path ends
  (at the horizon's end: where the predicted target stays visible), minus
  ``reach_weight`` times the expected time the UAV would need to be over the
  particles then (straight distance at the nominal airspeed plus the turn
  towards them at the minimum radius); it also ranks the partial paths.
- **Search**: a beam search, one segment per depth, keeping the
  ``beam_width`` best partial paths by score plus terminal value, at most one
  per end cell (``diversity_m``) and heading sector (``diversity_headings``).
  Beside its best path, each UAV's tracks in the fleet's rollouts
  (:func:`geotrack.closedloop.flight.rollout`, the orbit guidance) onto
  orbits that follow the predicted target — the ``horizon`` strategy's kind of
  candidate: centred on the particles' mean ``orbit_leads_s`` after each
  replanning period, offset by ``orbit_offsets_m``, ``n_orbit_radii`` radii —
  are scored alike, so that where circling is best the pursuit circles; and
  the previous replan's choice, continued, is kept unless another scores
  ``margin_s`` more.
- **Airspace**: a sample in a cell that is not free
  (:meth:`~geotrack.closedloop.airspace.Airspace.free_on_grid`: the planner's
  clearance over buildings and terrain, known ground, no-fly zones; ``airspace_cell_m``
  cells, each free when its centre clears by half its diagonal more) costs more
  than any path can be seen, so no path goes there when another can help it. The
  flown reference is linear between the score steps (about 31 m apart), and by default
  only the steps are checked; with ``check_spacing_m`` > 0 every chord between them is
  (:meth:`Pursuit._blocked`: from the grid's clearance bounds at its ends, 1-Lipschitz
  between, :func:`chord_clearance`, halved where that does not settle it).
- **Fleet**: the UAVs plan one after the other, each for the expected time
  seen that the others miss: the particles' weights are multiplied by
  ``1 - p_j`` for every other UAV ``j`` (its new path if planned already this
  replan, else its previous path continued), plus
  :data:`~geotrack.closedloop.config.SEEN_AGAIN_WEIGHT` (a tie-break: a UAV that
  can add nothing keeps the target in view).
- **Separation** (:mod:`~geotrack.closedloop.spacing`): a step of a UAV's candidate path
  within :data:`~geotrack.closedloop.spacing.PLANNED_SEPARATION_M` of an earlier UAV's new
  path at the same time costs as much as a blocked sample, in the beam search and in the
  final choice.

The chosen paths are returned as one :class:`~geotrack.closedloop.references.FlightPath`
(positions every loop ``dt`` at the altitude of the ``centred`` orbit rounded
up to a multiple of :data:`ALTITUDE_STEP_M`, from the UAVs' current positions),
flown by path following. The fans and the free-cell grid are cached per altitude:
over terrain the ``centred`` altitude follows the ground under the target and
changes at every replan, which would compute both anew each time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from geotrack.closedloop.airspace import Airspace
from geotrack.closedloop.config import SEEN_AGAIN_WEIGHT
from geotrack.closedloop.flight import rollout
from geotrack.closedloop.lattice import arc_offsets
from geotrack.closedloop.references import FlightPath
from geotrack.closedloop.spacing import conflicts
from geotrack.closedloop.strategies.horizon import Horizon, HorizonConfig
from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.closedloop.strategies.visibility_volume import radius_bounds
from geotrack.los.sensing import seen_probability

if TYPE_CHECKING:
    from geotrack.closedloop.config import SimConfig
    from geotrack.closedloop.strategies.base import Situation
    from geotrack.config import PlanConfig
    from geotrack.io.tracks import TargetTrack
    from geotrack.world import World

#: Largest fan radius (m) without a sensor range.
UNLIMITED_FAN_M = 500.0
#: Integration sub-steps per score step of the orbit candidates' rollouts.
ROLLOUT_SUBSTEPS = 1
#: Fans kept at most (a mission that meets more starts its cache again).
MAX_FANS = 50_000
#: The flight altitude is the ``centred`` orbit's, rounded up to a multiple of this (m).
ALTITUDE_STEP_M = 5.0
#: The fans' radii grow as ``((j + 0.5) / n_radii) ** FAN_POWER`` (denser near the particle).
FAN_POWER = 1.6


@dataclass(frozen=True)
class PursuitConfig:
    """Parameters of the ``pursuit`` strategy (module docstring).

    Parameters
    ----------
    horizon_s : float
        Planning horizon (s), rounded up to whole replanning periods.
    fine_segments : int
        Segments of half a replanning period at the start of the horizon (the part
        that is flown), before segments of a whole period.
    turn_fractions : tuple of float
        Turn rates of a segment, as fractions of the largest.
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
    fan_cell_m : float
        Side (m) of the cells of the target positions that share a fan.
    n_azimuths, n_radii : int
        Points of each fan: azimuths, and radii from a few metres to the sensor's
        horizontal range (denser near the particle).
    terminal_s : float
        Seconds of seen time that seeing the target with certainty where the path
        ends is worth.
    reach_weight : float
        Seconds of seen time one second of time-to-target at the path's end costs.
    diversity_m : float
        Side (m) of the cells of which the beam keeps one partial path each (with
        ``diversity_headings`` heading sectors).
    diversity_headings : int
        Heading sectors of that rule.
    margin_s : float
        Hysteresis (s of expected seen time): the previous path, continued, is kept
        unless a new one scores this much more.
    orbit_offsets_m : tuple of float
        Distances (m) of the orbit candidates' centres from the predicted target (0: on
        it), each but 0 in ``orbit_directions`` directions.
    orbit_directions : int
        Directions of each non-zero offset.
    orbit_leads_s : tuple of float
        Lead times (s) of the orbit candidates' centres.
    n_orbit_radii : int
        Radii of the orbit candidates, from the turn radius to the configured bound.
    turn_sd, speed_sd : float
        Heading diffusion (rad/sqrt(s)) and relative speed spread of the particles.
    miss_trust : float
        How far a missed sighting rules a particle out: while the target is lost, each
        particle's weight is multiplied by ``1 - miss_trust * p`` for the seen probability
        ``p`` of every UAV's flown position at every score step since the last observation.
    memory_s : float
        Only the last ``memory_s`` seconds (s) of flown positions count in that rule.
    airspace_cell_m : float
        Cell side (m) of the airspace grid
        (:meth:`~geotrack.closedloop.airspace.Airspace.free_on_grid`).
    check_spacing_m : float
        The chords between score steps (the flown reference is linear between them) are
        checked whole (:meth:`Pursuit._blocked`), those near an obstacle halved down to
        pieces of this (m) at most; 0: only the score steps are checked.
    """

    horizon_s: float = 30.0
    fine_segments: int = 2
    turn_fractions: tuple[float, ...] = (-1.0, -0.6, -0.25, 0.0, 0.25, 0.6, 1.0)
    n_airspeeds: int = 3
    turn_margin: float = 0.9
    beam_width: int = 16
    n_particles: int = 32
    dt_s: float = 1.25
    fan_cell_m: float = 5.0
    n_azimuths: int = 36
    n_radii: int = 10
    terminal_s: float = 5.0
    reach_weight: float = 0.1
    diversity_m: float = 15.0
    diversity_headings: int = 16
    margin_s: float = 0.5
    orbit_offsets_m: tuple[float, ...] = (0.0, 75.0)
    orbit_directions: int = 6
    orbit_leads_s: tuple[float, ...] = (0.0, 5.0)
    n_orbit_radii: int = 2
    turn_sd: float = 0.35
    speed_sd: float = 0.25
    miss_trust: float = 0.9
    memory_s: float = 30.0
    airspace_cell_m: float = 5.0
    check_spacing_m: float = 0.0


@dataclass
class _Plan:
    """One UAV's primitives: its turn rate (rad/s) and airspeed (m/s) at every score step."""

    turn: np.ndarray
    speed: np.ndarray


@dataclass
class _Sight:
    """What a UAV would see at each score time of one replan (the fans, module docstring).

    Attributes
    ----------
    fans : ndarray (N, A, R) of float32
        Seen probability of each fan point (fan, azimuth, radius).
    radii : ndarray (R,)
        The fans' radii (m).
    particles : ndarray (S, T, 2)
        Particle positions at the score times (m).
    fan_of : ndarray (S, T) of int64
        The fan of each particle at each score time.
    weights : ndarray (T, S)
        The particles' weights at the score times.
    """

    fans: np.ndarray
    radii: np.ndarray
    particles: np.ndarray
    fan_of: np.ndarray
    weights: np.ndarray

    def seen(self, pos: np.ndarray, t0: int) -> np.ndarray:
        """Probabilities (M, n, S) that positions ``pos`` (M, n, 2) at score times
        ``t0 .. t0 + n - 1`` see each particle."""
        return _fan_lookup(
            np.ascontiguousarray(pos, dtype=np.float64), t0, self.particles, self.fan_of,
            self.fans, self.radii,
        )  # fmt: skip


class _FanCache:
    """Fans of target cells at one altitude, computed once per mission (module docstring)."""

    def __init__(self, n_azimuths: int, radii: np.ndarray) -> None:
        az = 2 * np.pi * np.arange(n_azimuths) / n_azimuths
        self.ring = np.stack([np.cos(az)[:, None] * radii, np.sin(az)[:, None] * radii], -1)
        self.index: dict[tuple[float, int, int], int] = {}
        self.fans = np.zeros((0, *self.ring.shape[:2]), np.float32)

    def of(self, pursuit: Pursuit, cells: np.ndarray, altitude: float) -> np.ndarray:
        """Fan indices (P,) of target cells (P, 2), computing the missing fans at once."""
        cell_m, pc = pursuit.config.fan_cell_m, pursuit.plan_config
        alt = round(float(altitude), 1)
        keys = [(alt, int(i), int(j)) for i, j in cells.tolist()]
        new = sorted({k for k in keys if k not in self.index})
        if len(self.index) + len(new) > MAX_FANS:
            self.index, self.fans = {}, self.fans[:0]
            new = sorted(set(keys))
        if new:
            xy = cell_m * np.array([k[1:] for k in new], float)
            tgt = np.column_stack(
                [xy, pursuit.world.ground_z(xy[:, 0], xy[:, 1]) + pc.target_height_m]
            )
            uav = np.empty((len(new), *self.ring.shape[:2], 3))
            uav[..., :2] = xy[:, None, None, :] + self.ring
            uav[..., 2] = alt
            known = np.isfinite(tgt[:, 2])
            fans = np.zeros(uav.shape[:3], np.float32)
            if known.any():
                fans[known] = seen_probability(
                    pursuit.world, uav[known], tgt[known, None, None, :], pc.sensor, pc.unknown
                )
            start = len(self.fans)
            self.fans = np.concatenate([self.fans, fans])
            self.index.update({k: start + n for n, k in enumerate(new)})
        return np.array([self.index[k] for k in keys], np.int64)


@dataclass
class Pursuit:
    """The ``pursuit`` strategy (module docstring); one object per mission.

    Parameters
    ----------
    world : World
        The scene.
    plan_config : PlanConfig
        Altitude, UAVs, target speed bound and height, sensor, coverage policy,
        clearance, no-fly zones, ``t_opt_s`` (s: the replanning period), seed,
        target model and roads.
    sim : SimConfig
        Aircraft, guidance and wind.
    config : PursuitConfig
        Strategy parameters.
    truth : TargetTrack, optional
        The target's true motion as the only particle (a diagnostic of the search alone,
        ``benchmarks/diag_pursuit.py``: not a strategy a user can fly).
    """

    world: World
    plan_config: PlanConfig
    sim: SimConfig
    config: PursuitConfig = field(default_factory=PursuitConfig)
    truth: TargetTrack | None = None

    def __post_init__(self) -> None:
        pc, c = self.plan_config, self.config
        period = float(pc.t_opt_s)
        per = max(2, 2 * round(period / (2 * c.dt_s)))  # score steps per period, even
        self.dt_s = period / per
        n_periods = max(1, math.ceil(c.horizon_s / period - 1e-9))
        fine = min(c.fine_segments, 2 * n_periods)
        coarse = n_periods - (fine + 1) // 2
        #: Score steps of each segment of the search.
        self.segments = [per // 2] * fine + [per] * coarse
        self.n_steps = sum(self.segments)
        self.per_period = per
        self.airspace = Airspace(self.world, pc, c.airspace_cell_m)
        spread = HorizonConfig(n_particles=c.n_particles, turn_sd=c.turn_sd, speed_sd=c.speed_sd)
        self.predictor = Horizon(self.world, pc, self.sim, self.truth, spread)  # its predictor only
        ac = self.sim.aircraft
        self.speeds = (
            np.array([ac.airspeed_mps])
            if c.n_airspeeds == 1
            else np.linspace(ac.v_min, ac.v_max, c.n_airspeeds)
        )
        self.wind = np.asarray(self.sim.wind_xy, float)
        self.penalty = self.n_steps * self.dt_s + 1.0  # more than any path can be seen (s)
        self.previous: list[tuple] | None = None
        #: The last paths chosen (times, positions every score step), and those already flown.
        self.planned: tuple[np.ndarray, np.ndarray] | None = None
        self.flown: list[tuple[np.ndarray, np.ndarray]] = []
        rng = pc.sensor.max_range_m
        top = UNLIMITED_FAN_M if rng is None else math.sqrt(max(rng**2 - 1.0, 1.0))
        self.radii = top * ((np.arange(c.n_radii) + 0.5) / c.n_radii) ** FAN_POWER
        self.fans = _FanCache(c.n_azimuths, self.radii)

    # ------------------------------------------------------------------ geometry
    def _positions(
        self, xy: np.ndarray, psi: np.ndarray, turn: np.ndarray, speed: np.ndarray, n: int
    ) -> np.ndarray:
        """Positions (M, n, 2) every score step of one arc from ``xy`` (M, 2), ``psi`` (M,)."""
        t = self.dt_s * np.arange(1, n + 1)
        air = arc_offsets(psi[:, None], speed[:, None], turn[:, None], t[None, :])
        return xy[:, None, :] + air + self.wind * t[None, :, None]

    def _fly(self, xy: np.ndarray, psi: float, plan: _Plan) -> np.ndarray:
        """A UAV's positions (T, 2) every score step along ``plan`` from ``xy``, ``psi``."""
        h = self.dt_s
        heading = psi + np.concatenate([[0.0], np.cumsum(plan.turn * h)[:-1]])
        step = arc_offsets(heading, plan.speed, plan.turn, np.full(len(heading), h)) + self.wind * h
        return np.asarray(xy, float) + np.cumsum(step, axis=0)

    # ------------------------------------------------------------------ what is seen
    def _sight(self, now: Situation, altitude: float) -> _Sight:
        """The particles over the horizon and their fans (new ones in one seen_probability call),
        weighted by the sightings the fleet missed since the last observation (:meth:`_missed`)."""
        past_t, past_xy = self._flown_since(now.estimate.last_t_s)
        times = now.t_s + self.dt_s * np.arange(1, self.n_steps + 1)
        xyz, w = self.predictor.predicted(now, np.concatenate([past_t, times]))
        p = len(past_t)
        future = self._particles(xyz[:, p:, :2], altitude, w[p:])
        if p:
            past = self._particles(xyz[:, :p, :2], altitude, w[:p])
            future.weights = _missed(past, past_xy, self.config.miss_trust) * future.weights
            total = future.weights.sum(axis=1, keepdims=True)
            future.weights = np.divide(
                future.weights, total, out=np.zeros_like(future.weights), where=total > 0
            )
        return future

    def _particles(self, xy: np.ndarray, altitude: float, weights: np.ndarray) -> _Sight:
        """Particles ``xy`` (S, T, 2) with ``weights`` (T, S) and their fans at ``altitude``."""
        particles = np.ascontiguousarray(xy)
        cells = np.floor(particles.reshape(-1, 2) / self.config.fan_cell_m + 0.5).astype(np.int64)
        fan_of = self.fans.of(self, cells, altitude).reshape(particles.shape[:2])
        return _Sight(self.fans.fans, self.radii, particles, fan_of, weights)

    def _flown_since(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Times (P,) after ``t_s`` and the fleet's planned positions (P, n, 2) then, over
        the last ``memory_s`` seconds of the paths already flown (followed within metres)."""
        if not self.flown:
            return np.zeros(0), np.zeros((0, 0, 2))
        t = np.concatenate([f[0] for f in self.flown])
        xy = np.concatenate([f[1] for f in self.flown])
        keep = (t > t_s + 1e-9) & (t > t[-1] - self.config.memory_s)
        return t[keep], xy[keep]

    def _blocked(self, start_xy: np.ndarray, pos: np.ndarray, altitude: float) -> np.ndarray:
        """Which chords (M, n) of the polylines from ``start_xy`` (M, 2) through ``pos``
        (M, n, 2) may come closer to an obstacle than the clearance.

        With ``check_spacing_m`` > 0, a chord is blocked when an end's clearance bound on the
        grid (:meth:`~geotrack.closedloop.airspace.Airspace.clearance_on_grid`) is below the
        clearance, free when the bound along it (:func:`chord_clearance`) is not; a chord
        that bound does not settle is halved (its midpoint's bound looked up) until its
        pieces settle, and is blocked when a piece of ``check_spacing_m`` or less still does
        not. Without, a chord is blocked when its end is in a cell that is not free (the
        chord itself is not checked).
        """
        air, spacing = self.airspace, self.config.check_spacing_m
        if spacing <= 0:
            return ~air.free_on_grid(pos, altitude)
        need = air.clearance_m
        pts = np.concatenate([np.asarray(start_xy, float)[:, None], pos], axis=1)
        bound = air.clearance_on_grid(pts, altitude)
        a, b = pts[:, :-1].reshape(-1, 2), pts[:, 1:].reshape(-1, 2)
        ba, bb = bound[:, :-1].ravel(), bound[:, 1:].ravel()
        length = np.sqrt(((b - a) ** 2).sum(axis=-1))
        blocked = np.minimum(ba, bb) < need
        keep = ~blocked & (chord_clearance(ba, bb, length) < need)
        which = np.nonzero(keep)[0]
        a, b, ba, bb, length = a[keep], b[keep], ba[keep], bb[keep], length[keep]
        while len(which):  # the pieces not settled yet
            small = length <= spacing
            blocked[which[small]] = True
            which, a, b, ba, bb, length = (x[~small] for x in (which, a, b, ba, bb, length))
            mid = 0.5 * (a + b)
            bm = air.clearance_on_grid(mid, altitude)
            blocked[which[bm < need]] = True
            which, ba, bb = np.tile(which, 2), np.concatenate([ba, bm]), np.concatenate([bm, bb])
            a, b, length = np.vstack([a, mid]), np.vstack([mid, b]), np.tile(length / 2, 2)
            keep = ~blocked[which] & (chord_clearance(ba, bb, length) < need)
            which, a, b, ba, bb, length = (x[keep] for x in (which, a, b, ba, bb, length))
        return blocked.reshape(pos.shape[:2])

    def _terminal(
        self, xy: np.ndarray, psi: np.ndarray, sight: _Sight, weight: np.ndarray
    ) -> np.ndarray:
        """Terminal values (M,) of paths ending at ``xy`` (M, 2), ``psi`` (M,) (module docstring);
        ``weight`` (T, S): the particles' weights for this UAV."""
        c, ac = self.config, self.sim.aircraft
        w_end = (weight[-1] / max(float(sight.weights[-1].sum()), 1e-12)).astype(np.float64)
        wrapped = np.mod(psi + np.pi, 2 * np.pi) - np.pi
        return _terminal_values(
            np.ascontiguousarray(xy, dtype=np.float64), wrapped.astype(np.float64),
            sight.particles, sight.fan_of, sight.fans, sight.radii, w_end,
            ac.min_turn_radius_m, ac.airspeed_mps, c.terminal_s, c.reach_weight,
        )  # fmt: skip

    def _score(self, pos: np.ndarray, t0: int, sight: _Sight, weight: np.ndarray) -> np.ndarray:
        """Expected seen time (M,) (s) of positions (M, n, 2) at score steps ``t0 ..``."""
        return _gains(
            np.ascontiguousarray(pos, dtype=np.float64), t0, sight.particles, sight.fan_of,
            sight.fans, sight.radii,
            np.ascontiguousarray(weight, dtype=np.float64),
        ) * self.dt_s  # fmt: skip

    # ------------------------------------------------------------------ search
    def _crowded(self, start_xy: np.ndarray, pos: np.ndarray, ahead: np.ndarray) -> np.ndarray:
        """Steps (M,) of positions ``pos`` (M, n, 2) after ``start_xy`` (M, 2) too close to
        the earlier UAVs' new paths ``ahead`` (n + 1, k, 2) (:func:`.spacing.conflicts`)."""
        return conflicts(np.concatenate([start_xy[:, None], pos], axis=1), ahead)

    def _beam(
        self,
        xy0: np.ndarray,
        psi0: float,
        altitude: float,
        sight: _Sight,
        weight: np.ndarray,
        ahead: np.ndarray,
    ) -> _Plan:
        """The beam search's best plan of one UAV from ``xy0``, ``psi0``; ``weight`` (T, S):
        the particles' weights for it; ``ahead`` (T + 1, k, 2): the earlier UAVs' new paths."""
        c, ac = self.config, self.sim.aircraft
        frac = np.asarray(c.turn_fractions)
        f, v = (g.ravel() for g in np.meshgrid(frac, self.speeds, indexing="ij"))
        xy, psi = np.asarray(xy0, float)[None], np.array([float(psi0)])
        score = np.zeros(1)
        turns, speeds = np.zeros((1, 0)), np.zeros((1, 0))
        k = 0
        for n in self.segments:
            parent = np.repeat(np.arange(len(psi)), len(f))
            speed = np.tile(v, len(psi))
            turn = np.tile(f * c.turn_margin * v / ac.min_turn_radius_m, len(psi))
            pos = self._positions(xy[parent], psi[parent], turn, speed, n)  # (M, n, 2)
            gain = self._score(pos, k, sight, weight)
            blocked = self._blocked(xy[parent], pos, altitude).sum(axis=1)
            score_c = score[parent] + gain - self.penalty * blocked
            score_c -= self.penalty * self._crowded(xy[parent], pos, ahead[k : k + n + 1])
            end_xy, end_psi = pos[:, -1], psi[parent] + turn * n * self.dt_s
            rank = score_c + self._terminal(end_xy, end_psi, sight, weight)
            chosen = self._diverse_best(rank, end_xy, end_psi)
            xy, psi, score = end_xy[chosen], end_psi[chosen], score_c[chosen]
            turns = np.column_stack([turns[parent[chosen]], np.repeat(turn[chosen, None], n, 1)])
            speeds = np.column_stack([speeds[parent[chosen]], np.repeat(speed[chosen, None], n, 1)])
            k += n
        return _Plan(turns[0], speeds[0])

    def _diverse_best(self, rank: np.ndarray, xy: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """Indices of the ``beam_width`` best ranks, at most one per end cell and heading sector."""
        c = self.config
        sector = np.floor(np.mod(psi, 2 * np.pi) / (2 * np.pi) * c.diversity_headings)
        cell = np.floor(xy / c.diversity_m).astype(np.int64)
        key = (cell[:, 0] * (1 << 24) + cell[:, 1]) * c.diversity_headings + sector.astype(np.int64)
        order = np.argsort(-rank, kind="stable")
        _, first = np.unique(key[order], return_index=True)
        return order[np.sort(first)][: c.beam_width]

    def _totals(
        self,
        paths: np.ndarray,
        psi_end: np.ndarray,
        altitude: float,
        sight: _Sight,
        weight: np.ndarray,
        start_xy: np.ndarray,
        ahead: np.ndarray,
    ) -> np.ndarray:
        """Score plus terminal value (M,) of whole paths (M, T, 2) from ``start_xy`` (2,) ending
        at ``psi_end`` (M,); ``ahead`` (T + 1, k, 2): the earlier UAVs' new paths."""
        start = np.broadcast_to(np.asarray(start_xy, float), (len(paths), 2))
        blocked = self._blocked(start, paths, altitude).sum(axis=1)
        score = self._score(paths, 0, sight, weight) - self.penalty * blocked
        score = score - self.penalty * self._crowded(start, paths, ahead)
        return score + self._terminal(paths[:, -1], psi_end, sight, weight)

    def _orbits(self, now: Situation, altitude: float, sight: _Sight) -> tuple[list, np.ndarray]:
        """The orbit candidates (module docstring): keys and the fleet's tracks (M, T, n, 2)."""
        c, pc = self.config, self.plan_config
        n = len(now.state.heading_rad)
        period = float(pc.t_opt_s)
        n_seg = self.n_steps // self.per_period
        w = sight.weights / np.maximum(sight.weights.sum(axis=1, keepdims=True), 1e-12)
        mean = np.einsum("ts,stx->tx", w, sight.particles)  # (T, 2)
        ang = 2 * np.pi * np.arange(c.orbit_directions) / c.orbit_directions
        offsets = [(0.0, 0.0)] + [(d, a) for d in c.orbit_offsets_m if d > 0 for a in ang]
        r_min, r_max = radius_bounds(pc, self.sim.aircraft.min_turn_radius_m)
        radii = np.unique(np.linspace(r_min, r_max, c.n_orbit_radii))
        keys, centres, rad = [], [], []
        for lead in c.orbit_leads_s:
            at = self.per_period * np.arange(n_seg) + round(lead / self.dt_s) - 1
            idx = np.clip(at, 0, len(mean) - 1)
            for d, a in offsets:
                for r in radii:
                    keys.append(("orbit", lead, d, round(a, 6), float(r)))
                    centres.append(mean[idx] + d * np.array([np.cos(a), np.sin(a)]))
                    rad.append(r)
        phases = np.tile(2 * np.pi * np.arange(n) / n, (len(keys), 1))
        tracks = rollout(
            now.state, np.asarray(centres), np.asarray(rad), np.full(len(keys), altitude), phases,
            period, self.sim.aircraft, guidance=self.sim.guidance, wind_xy=self.sim.wind_xy,
            dt_s=self.dt_s, substeps=ROLLOUT_SUBSTEPS,
        )  # fmt: skip
        return keys, tracks[..., :2]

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
            Positions every score step from ``now.t_s`` (the UAVs' current positions) to
            the horizon's end, at :func:`flight_altitude` (m AMSL).
        """
        pc, state, c = self.plan_config, now.state, self.config
        n = len(state.heading_rad)
        altitude = flight_altitude(centred_orbit(self.world, now.estimate.last_xy, pc).altitude_m)
        self._remember(now.t_s)
        sight = self._sight(now, altitude)
        xy0, psi0 = state.xyz[:, :2], state.heading_rad
        orbit_keys, orbit_tracks = self._orbits(now, altitude, sight)
        d = orbit_tracks[:, -1] - orbit_tracks[:, -2]
        orbit_psi = np.arctan2(d[..., 1], d[..., 0])  # (M, n): heading of the last step
        kept = self._continued()
        chosen: list[np.ndarray] = []
        if kept is not None:
            chosen = [self._fly(xy0[i], float(psi0[i]), kept[i]) for i in range(n)]
        seen = [sight.seen(p[None], 0)[0] for p in chosen] + [None] * (n - len(chosen))
        choices: list[tuple] = []
        for i in range(n):
            others = np.ones_like(sight.weights)
            for j, p in enumerate(seen):
                if j != i and p is not None:
                    others = others * (1.0 - p)
            weight = sight.weights * (others + SEEN_AGAIN_WEIGHT)
            ahead = np.zeros((self.n_steps + 1, 0, 2))  # the earlier UAVs' new paths, kept apart
            if i:
                ahead = np.concatenate([xy0[None, :i], np.stack(chosen[:i], axis=1)])
            plans = [self._beam(xy0[i], float(psi0[i]), altitude, sight, weight, ahead)]
            if kept is not None:
                plans.append(kept[i])
            paths = [self._fly(xy0[i], float(psi0[i]), p) for p in plans]
            ends = [float(psi0[i]) + float(p.turn.sum()) * self.dt_s for p in plans]
            totals = np.concatenate([
                self._totals(
                    np.stack(paths), np.asarray(ends), altitude, sight, weight, xy0[i], ahead
                ),
                self._totals(
                    orbit_tracks[:, :, i], orbit_psi[:, i], altitude, sight, weight, xy0[i], ahead
                ),
            ])  # fmt: skip
            tags = [("path", p) for p in plans] + [("orbit", key) for key in orbit_keys]
            best = int(np.argmax(totals))
            incumbent = self._incumbent(tags, i)
            if incumbent is not None and totals[incumbent] + c.margin_s >= totals[best]:
                best = incumbent
            choices.append(tags[best])
            path = paths[best] if best < len(paths) else orbit_tracks[best - len(paths), :, i]
            if i < len(chosen):
                chosen[i] = path
            else:
                chosen.append(path)
            seen[i] = sight.seen(path[None], 0)[0]
        self.previous = choices
        out = np.empty((self.n_steps + 1, n, 3))
        out[0, :, :2] = xy0
        out[1:, :, :2] = np.stack(chosen, axis=1)
        out[..., 2] = altitude
        times = now.t_s + self.dt_s * np.arange(len(out), dtype=np.float64)
        self.planned = (times[1:], out[1:, :, :2])
        return FlightPath(times, out)

    def _remember(self, t_s: float) -> None:
        """Keep the previous paths' positions up to ``t_s`` (what the fleet flew since then)."""
        if self.planned is None:
            return
        t, xy = self.planned
        done = (t > t_s - self.per_period * self.dt_s + 1e-9) & (t <= t_s + 1e-9)
        self.flown.append((t[done], xy[done]))
        horizon = self.config.memory_s + self.per_period * self.dt_s
        self.flown = [f for f in self.flown if len(f[0]) and f[0][-1] > t_s - horizon]

    def _incumbent(self, tags: list[tuple], uav: int) -> int | None:
        """Index in ``tags`` of UAV ``uav``'s previous choice (its continued path is the
        second tag; an orbit, its key), or None."""
        if self.previous is None:
            return None
        kind, what = self.previous[uav]
        if kind == "path":
            return 1
        return tags.index(("orbit", what)) if ("orbit", what) in tags else None

    def _continued(self) -> list[_Plan] | None:
        """The previous primitive plans without their first replanning period, the last step
        repeated (a UAV that chose an orbit continues straight: its orbit is a candidate again)."""
        if self.previous is None:
            return None
        skip = self.per_period
        out = []
        for kind, p in self.previous:
            if kind != "path":
                p = _Plan(
                    np.zeros(self.n_steps), np.full(self.n_steps, self.sim.aircraft.airspeed_mps)
                )
            out.append(
                _Plan(
                    np.concatenate([p.turn[skip:], np.repeat(p.turn[-1:], skip)]),
                    np.concatenate([p.speed[skip:], np.repeat(p.speed[-1:], skip)]),
                )
            )
        return out


def _missed(past: _Sight, uav_xy: np.ndarray, trust: float) -> np.ndarray:
    """Likelihood (S,) of each particle given that the fleet at ``uav_xy`` (P, n, 2) did not
    see the target at the past score steps of ``past``: ``prod (1 - trust p)`` over the UAVs
    and steps, scaled to a largest value of 1 (all ones when every particle is ruled out).

    Examples
    --------
    One particle right under a UAV whose fan sees everything, one out of range:

    >>> fans, radii = np.ones((1, 4, 2), np.float32), np.array([10.0, 20.0])
    >>> parts = np.array([[[0.0, 0.0]], [[500.0, 0.0]]])
    >>> past = _Sight(fans, radii, parts, np.zeros((2, 1), np.int64), np.full((1, 2), 0.5))
    >>> _missed(past, np.zeros((1, 1, 2)), 0.9).round(3).tolist()
    [0.1, 1.0]
    """
    p = past.seen(np.ascontiguousarray(np.swapaxes(uav_xy, 0, 1)), 0)  # (n, P, S)
    like = np.prod(1.0 - trust * p.astype(np.float64), axis=(0, 1))
    top = float(like.max()) if len(like) else 0.0
    return like / top if top > 1e-12 else np.ones_like(like)


def chord_clearance(start_m: np.ndarray, end_m: np.ndarray, length_m: np.ndarray) -> np.ndarray:
    """A lower bound (m) of the clearance along straight chords, from lower bounds at their
    ends: clearance is 1-Lipschitz, so at distance ``s`` along a chord of length ``L`` it is
    at least ``max(a - s, b - (L - s))``, whose least value is ``(a + b - L) / 2`` (no more
    than ``a`` or ``b`` when the two lines meet on the chord; the smaller of ``a`` and ``b``
    bounds it otherwise).

    Parameters
    ----------
    start_m, end_m : ndarray
        Clearance bounds (m) at the chords' ends.
    length_m : ndarray
        The chords' lengths (m), broadcast with them.

    Returns
    -------
    ndarray
        Clearance bound (m) over each whole chord.

    Examples
    --------
    >>> chord_clearance(np.array([40.0, 40.0, 10.0]), np.array([40.0, 20.0, 90.0]), 30.0)
    array([25., 15., 10.])
    """
    return np.minimum(np.minimum(start_m, end_m), 0.5 * (start_m + end_m - length_m))


def flight_altitude(centred_altitude_m: float) -> float:
    """The altitude pursuit flies at: ``centred_altitude_m`` rounded up to a multiple
    of :data:`ALTITUDE_STEP_M` (never lower, so the planner's clearance holds).

    Parameters
    ----------
    centred_altitude_m : float
        The ``centred`` orbit's altitude (m AMSL).

    Returns
    -------
    float
        Altitude (m AMSL).

    Examples
    --------
    >>> flight_altitude(120.0), flight_altitude(121.3), flight_altitude(-3.0)
    (120.0, 125.0, 0.0)
    """
    steps = math.ceil(centred_altitude_m / ALTITUDE_STEP_M - 1e-9)
    return float(ALTITUDE_STEP_M * steps)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _atan2(y, x):
    """atan2 (rad) within 1e-5 rad, without the library call (a polynomial on [0, 1])."""
    ax, ay = abs(x), abs(y)
    hi, lo = max(ax, ay), min(ax, ay)
    if hi == 0.0:
        return 0.0
    a = lo / hi
    q = a * a
    r = ((-0.0464964749 * q + 0.15931422) * q - 0.327622764) * q * a + a
    if ay > ax:
        r = 0.5 * np.pi - r
    if x < 0.0:
        r = np.pi - r
    return -r if y < 0.0 else r


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _fan_value(x, y, px, py, fans, f, radii):
    """Seen probability of UAV position (x, y) in fan ``fans[f]`` placed on a particle at
    (px, py): bilinear in azimuth (wrapping) and radius; beyond the last radius zero, inside
    the first the first."""
    a_n, r_n = fans.shape[1], fans.shape[2]
    dx, dy = x - px, y - py
    r = math.sqrt(dx * dx + dy * dy)
    if r > radii[r_n - 1]:
        return 0.0
    u = _atan2(dy, dx) * (a_n / (2.0 * np.pi))
    if u < 0.0:
        u += a_n
    a0 = int(u)
    fa = u - a0
    if a0 >= a_n:
        a0 -= a_n
    a1 = a0 + 1
    if a1 == a_n:
        a1 = 0
    if r <= radii[0]:
        return fans[f, a0, 0] * (1.0 - fa) + fans[f, a1, 0] * fa
    j0 = 0
    while radii[j0 + 1] < r:
        j0 += 1
    fr = (r - radii[j0]) / (radii[j0 + 1] - radii[j0])
    lo = fans[f, a0, j0] * (1.0 - fa) + fans[f, a1, j0] * fa
    hi = fans[f, a0, j0 + 1] * (1.0 - fa) + fans[f, a1, j0 + 1] * fa
    return lo * (1.0 - fr) + hi * fr


@njit(cache=True, nogil=True, error_model="numpy")
def _fan_lookup(pos, t0, particles, fan_of, fans, radii):
    """Seen probabilities (M, n, S) of positions ``pos`` (M, n, 2) at score steps ``t0 ..``,
    interpolated in each particle's fan placed on the particle (:func:`_fan_value`); the
    positions innermost, so that each fan is read while it is in the cache."""
    m_n, n_t = pos.shape[0], pos.shape[1]
    s_n = particles.shape[0]
    out = np.zeros((m_n, n_t, s_n), np.float32)
    for i in range(n_t):
        k = t0 + i
        for s in range(s_n):
            px, py, f = particles[s, k, 0], particles[s, k, 1], fan_of[s, k]
            for m in range(m_n):
                out[m, i, s] = _fan_value(pos[m, i, 0], pos[m, i, 1], px, py, fans, f, radii)
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _gains(pos, t0, particles, fan_of, fans, radii, weight):
    """``sum_i sum_s weight[t0 + i, s] p[m, i, s]`` (M,) of :func:`_fan_lookup`'s ``p``."""
    m_n, n_t = pos.shape[0], pos.shape[1]
    s_n = particles.shape[0]
    out = np.zeros(m_n)
    for i in range(n_t):
        k = t0 + i
        for s in range(s_n):
            w = weight[k, s]
            if w <= 0.0:
                continue
            px, py, f = particles[s, k, 0], particles[s, k, 1], fan_of[s, k]
            for m in range(m_n):
                out[m] += w * _fan_value(pos[m, i, 0], pos[m, i, 1], px, py, fans, f, radii)
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _terminal_values(xy, psi, particles, fan_of, fans, radii, w_end, r_min, v, seen_s, reach_w):
    """Terminal values (M,): ``sum_s w_end[s] (seen_s p_s - reach_w t_s)`` at the last step,
    ``t_s`` = (distance + r_min |bearing - heading|) / v."""
    m_n = xy.shape[0]
    s_n = particles.shape[0]
    k = particles.shape[1] - 1
    out = np.zeros(m_n)
    for s in range(s_n):
        w = w_end[s]
        if w <= 0.0:
            continue
        px, py, f = particles[s, k, 0], particles[s, k, 1], fan_of[s, k]
        for m in range(m_n):
            p = _fan_value(xy[m, 0], xy[m, 1], px, py, fans, f, radii)
            dx, dy = px - xy[m, 0], py - xy[m, 1]
            off = abs(_atan2(dy, dx) - psi[m])  # psi wrapped into (-pi, pi]: off in [0, 2 pi)
            if off > np.pi:
                off = 2.0 * np.pi - off
            reach = (math.sqrt(dx * dx + dy * dy) + r_min * off) / v
            out[m] += w * (seen_s * p - reach_w * reach)
    return out
