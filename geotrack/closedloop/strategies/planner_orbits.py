"""The strategies that fly the planner's orbits: ``centred`` (the paper's initial orbit, no
optimisation), ``paper`` (Kim & Kim's step 1 and step 2) and ``global`` (the global optimiser).

Each replan plans around the strategy's latest observation of the target, with a target
region that grows while the target is lost
(:meth:`~geotrack.closedloop.observation.TargetEstimate.region_horizon_s`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop.observation import motion_samples
from geotrack.orbit import Orbit, altitude_amsl
from geotrack.planner import plan

if TYPE_CHECKING:
    from geotrack.closedloop.config import SimConfig
    from geotrack.closedloop.strategies.base import Situation
    from geotrack.config import PlanConfig
    from geotrack.world import World


def centred_orbit(world: World, target_xy: np.ndarray, config: PlanConfig) -> Orbit:
    """The unoptimised orbit: centred on the target, ``n_uavs`` equally spaced.

    Parameters
    ----------
    world : World
        Gives the ground height at the target (for ``altitude_ref == "agl"``).
    target_xy : array (2,)
        Observed target position (m, World CRS).
    config : PlanConfig
        ``radius_m`` (m), ``n_uavs``, ``altitude_m`` (m) and ``altitude_ref``.

    Returns
    -------
    Orbit
        The planner's initial orbit (:meth:`Orbit.initial`): centre
        ``target_xy``, radius ``config.radius_m`` (m), altitude
        ``config.altitude_m`` AMSL or above the ground at the target (m),
        UAVs evenly spaced on the ``n_theta`` waypoints.
    """
    t = np.asarray(target_xy, float)
    altitude = altitude_amsl(world, t, config.altitude_m, config.altitude_ref)
    return Orbit.initial(t, float(config.radius_m), altitude, config.n_uavs, config.n_theta)


class Centred:
    """``centred``: the orbit centred on the observed target, UAVs equally spaced.

    Parameters
    ----------
    world : World
        The scene.
    config : PlanConfig
        Radius, altitude, UAVs.
    """

    def __init__(self, world: World, config: PlanConfig) -> None:
        self.world = world
        self.config = config

    def replan(self, now: Situation) -> Orbit:
        """The centred orbit around ``now.estimate.last_xy``."""
        return centred_orbit(self.world, now.estimate.last_xy, self.config)


class Planned:
    """``paper`` / ``global``: the planner's orbit around the observed target.

    Parameters
    ----------
    world : World
        The scene.
    method : {"paper", "global"}
        The planner's method.
    config : PlanConfig
        Planner parameters; ``t_opt_s`` (s) is the replanning period.
    sim : SimConfig
        ``motion_aware`` (samples along the observed motion), ``max_lost_s``, ``dt_s``.
    """

    def __init__(self, world: World, method: str, config: PlanConfig, sim: SimConfig) -> None:
        self.world = world
        self.method = method
        self.config = config
        self.sim = sim

    def replan(self, now: Situation) -> Orbit:
        """The planned orbit from ``now.t_s`` (s) on, warm-started at the orbit flown."""
        config, sim, estimate = self.config, self.sim, now.estimate
        obs_xy, velocity = estimate.last_xy, estimate.velocity_mps
        horizon = estimate.region_horizon_s(now.t_s, config.t_opt_s, sim.max_lost_s)
        age = horizon - config.t_opt_s
        cfg = config.replace(method=self.method, t_opt_s=horizon)
        samples = None
        if sim.motion_aware:
            rng = np.random.default_rng((config.seed, round(now.t_s / sim.dt_s)))
            samples = motion_samples(self.world, obs_xy, velocity, age, cfg, rng)
        result = plan(self.world, obs_xy, cfg, samples=samples, warm_start=now.orbit.centre_xy)
        return result.orbit
