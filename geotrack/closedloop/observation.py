"""What the loop knows of the target: :class:`TargetEstimate`, motion-aware samples.

Every strategy keeps one estimate of the same kind, fed by its own UAVs'
sightings: the target's last two observed positions (exact positions at the
times it was seen — the sensor model decides *whether* it is seen, not how
well it is located) and their times. From them:

- the last observed position and the time since (:meth:`TargetEstimate.age_s`);
- the observed velocity, the mean velocity between the last two observations;
- the reachable region: while the target is unseen it can be anywhere within
  ``v_tgt * (t_opt + age)`` of the last observation (on the road network:
  within that network distance), so the region a planner plans for grows with
  the time since the target was seen (:meth:`TargetEstimate.region_horizon_s`)
  instead of staying around a stale point.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.los.samples import TargetSamples, sample_target

if TYPE_CHECKING:
    from geotrack.world import World


@dataclass(frozen=True)
class TargetEstimate:
    """The last observations of the target (immutable; :meth:`observe` returns a new one).

    Parameters
    ----------
    times_s : ndarray (k,)
        Times of the last ``k <= 2`` observations (s), oldest first.
    xy : ndarray (k, 2)
        Observed positions (m, World CRS).
    """

    times_s: np.ndarray
    xy: np.ndarray

    @classmethod
    def start(cls, xy: np.ndarray, t_s: float = 0.0) -> TargetEstimate:
        """The estimate at the start of a mission: the target's position is known.

        Parameters
        ----------
        xy : array (2,)
            Start position (m).
        t_s : float
            Its time (s).

        Returns
        -------
        TargetEstimate
        """
        return cls(np.array([float(t_s)]), np.asarray(xy, float).reshape(1, 2))

    def observe(self, times_s: np.ndarray, xy: np.ndarray) -> TargetEstimate:
        """The estimate after sightings at ``times_s`` (later than the last one; others ignored).

        Parameters
        ----------
        times_s : ndarray (m,)
            Times the target was seen (s), increasing.
        xy : ndarray (m, 2)
            Its positions then (m).

        Returns
        -------
        TargetEstimate
            Keeps the two latest observations.
        """
        t = np.asarray(times_s, float)
        new = t > self.last_t_s
        if not new.any():
            return self
        times = np.concatenate([self.times_s, t[new]])[-2:]
        pts = np.concatenate([self.xy, np.asarray(xy, float).reshape(-1, 2)[new]])[-2:]
        return TargetEstimate(times, pts)

    @property
    def last_xy(self) -> np.ndarray:
        """Last observed position (m)."""
        return self.xy[-1]

    @property
    def last_t_s(self) -> float:
        """Time of the last observation (s)."""
        return float(self.times_s[-1])

    @property
    def velocity_mps(self) -> np.ndarray:
        """Mean velocity between the last two observations (m/s); zero before the second."""
        if len(self.times_s) < 2:
            return np.zeros(2)
        return (self.xy[-1] - self.xy[-2]) / (self.times_s[-1] - self.times_s[-2])

    def age_s(self, t_s: float) -> float:
        """Time since the last observation (s) at time ``t_s``."""
        return max(0.0, float(t_s) - self.last_t_s)

    def region_horizon_s(self, t_s: float, t_opt_s: float, max_lost_s: float | None) -> float:
        """Time over which the target may have moved since it was seen, to ``t_s + t_opt_s``.

        Parameters
        ----------
        t_s : float
            Now (s).
        t_opt_s : float
            Planning horizon ahead of now (s).
        max_lost_s : float or None
            Cap on the age (s); ``None``: none (the region grows for as long
            as the target stays unseen).

        Returns
        -------
        float
            ``t_opt + age`` (s): the reachable region has radius ``v_tgt`` times this.
        """
        age = self.age_s(t_s)
        return float(t_opt_s) + (age if max_lost_s is None else min(age, float(max_lost_s)))


def motion_samples(
    world: World,
    obs_xy: np.ndarray,
    velocity: np.ndarray,
    age_s: float,
    config: PlanConfig,
    rng: np.random.Generator,
) -> TargetSamples:
    """Motion-aware target samples: half ahead along the observed motion, half the usual region.

    ``config`` is the replan's (its ``t_opt_s`` already includes the time since
    the target was last seen). Half of ``config.n_ground`` samples are the
    region of ``config.target_model`` around the observation (everything
    reachable); the other half lie around the position predicted at
    mid-horizon, ``obs + v (age + t_opt / 2)`` (m), within ``r_tgt / 2`` — what
    a target keeping its observed velocity (at most ``v_tgt``) covers in
    ``t_opt``: the ``"gaussian"`` law, or with ``target_model == "roads"`` the
    road network within that network distance of the prediction (snapped onto
    the nearest road). Both halves come from
    :func:`geotrack.los.samples.sample_target` (footprints and off-DEM points
    rejected); they are shuffled together, with equal weights.

    Parameters
    ----------
    world : World
        The scene (footprints, DEM).
    obs_xy : array (2,)
        Last observed target position (m, World CRS).
    velocity : array (2,)
        Observed target velocity (m/s).
    age_s : float
        Time since the observation (s).
    config : PlanConfig
        The replan's parameters (``n_ground``, ``t_opt_s`` in s,
        ``target_speed_mps`` in m/s, ``target_model``, ``roads``).
    rng : numpy.random.Generator
        Random source.

    Returns
    -------
    TargetSamples
        ``config.n_ground`` points (m, z AMSL) with weights ``1 / n_ground``.
    """
    n_ahead = config.n_ground // 2
    horizon = config.t_opt_s - age_s
    ahead_xy = np.asarray(obs_xy, float) + velocity * (age_s + horizon / 2)
    ahead_model = "roads" if config.target_model == "roads" else "gaussian"
    disc = sample_target(world, obs_xy, config.replace(n_ground=config.n_ground - n_ahead), rng)
    try:
        ahead = sample_target(
            world,
            ahead_xy,
            config.replace(n_ground=n_ahead, target_model=ahead_model, t_opt_s=horizon / 2),
            rng,
        ).xyz
    except InputError:  # the prediction ran into buildings or off the roads: the disc alone
        ahead = sample_target(world, obs_xy, config.replace(n_ground=n_ahead), rng).xyz
    xyz = rng.permutation(np.concatenate([disc.xyz, ahead]))
    return TargetSamples(xyz, np.full(len(xyz), 1.0 / len(xyz)), "motion")
