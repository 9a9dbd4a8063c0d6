"""The literature's occlusion-aware baseline: an orbit inscribed in the target's visibility volume.

After C. Hague and A. Wolek, "Occlusion-Aware Ground Target Tracking by a
Dubins Vehicle Using Visibility Volumes", arXiv:2506.03400 (2025). Their
visibility volume (VV) of a ground point is the set of airspace points that see
it — a clear line of sight within the sensor range; its cut at the UAV's
altitude is the visibility polygon (VP). The tracker flies a constant-altitude
circular orbit centred on the point of interest whose radius is chosen so that
the orbit lies inside the VP, the radius kept at or above the minimum turn
radius and changed at a bounded rate.

What geotrack implements (:class:`VisibilityVolume`), and what it assumes where
the paper's setting differs from the closed loop's:

- The centre is the target's last observed position (the paper knows the
  target's trajectory; here only the observations are known), the altitude
  the configured one (as the ``centred`` strategy's), the UAVs evenly spaced
  on the orbit (the paper flies one UAV).
- The VP is sampled exactly: lines of sight
  (:func:`geotrack.los.sensing.seen_probability`, so the sensor limits
  applies; through Beer–Lambert foliage a point sees the target when that
  probability is at least one half) from the target, ``target_height_m`` above
  the ground, to :data:`N_AZIMUTH` points on circles of radii
  ``r_min .. r_max`` every :data:`RADIUS_STEP_M` at the orbit altitude, all in
  one Embree call. The orbit radius is the radius of the largest circle
  inscribed in the VP around the target — the largest ``r`` such that every
  circle of radius ``r_min .. r`` lies wholly inside it — refined by bisection
  to :data:`RADIUS_TOL_M`. In a straight street of width ``w`` between walls
  of height ``h`` this is ``(z_uav - z_tgt) w / (2 (h - z_tgt))``.
- Where even the ``r_min`` circle is not wholly inside the VP, the radius
  (on the grid) that maximises the fraction of the circle seeing the target;
  ties go to the radius nearest the current one.
- ``r_min`` is the aircraft's minimum turn radius; ``r_max`` the configured
  orbit radius, or the top of ``PlanConfig.radius_range_m`` when given (the
  same bound as the ``horizon`` strategy's).
- The radius changes by at most :data:`MAX_RADIUS_RATE_MPS` per second
  between replans (the paper bounds the rate of change of consecutive VVs so
  that the time-varying orbit stays flyable; this rate is our choice).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.los.sensing import seen_probability
from geotrack.orbit import circle_xyz

if TYPE_CHECKING:
    from geotrack.closedloop.config import SimConfig
    from geotrack.closedloop.strategies.base import Situation
    from geotrack.config import PlanConfig, UnknownPolicy
    from geotrack.orbit import Orbit
    from geotrack.sensor import Sensor
    from geotrack.world import World

#: Points per circle of the sampled visibility polygon.
N_AZIMUTH = 72
#: Radius grid spacing (m) of the sampled visibility polygon.
RADIUS_STEP_M = 5.0
#: Bisection tolerance (m) of the inscribed radius.
RADIUS_TOL_M = 0.25
#: Largest change of the orbit radius per second (m/s).
MAX_RADIUS_RATE_MPS = 5.0


def radius_bounds(plan_config: PlanConfig, min_turn_radius_m: float) -> tuple[float, float]:
    """The orbit radii (m) a strategy may choose: the turn radius to the configured bound.

    Parameters
    ----------
    plan_config : PlanConfig
        ``radius_m`` (m), or ``radius_range_m`` whose top is the bound.
    min_turn_radius_m : float
        The aircraft's minimum turn radius (m).

    Returns
    -------
    (float, float)
        ``(r_min, r_max)`` (m), ``r_min <= r_max``.
    """
    top = max(plan_config.radius_range_m or (plan_config.radius_m,))
    return float(min_turn_radius_m), float(max(top, min_turn_radius_m))


def inscribed_radius(
    world: World,
    target_xyz: np.ndarray,
    altitude_m: float,
    r_min: float,
    r_max: float,
    sensor: Sensor,
    current_m: float,
    *,
    unknown: UnknownPolicy = "blocked",
) -> tuple[float, bool]:
    """Radius (m) of the orbit inscribed in the target's visibility polygon.

    Parameters
    ----------
    world : World
        The scene.
    target_xyz : array (3,)
        The target (m; z AMSL).
    altitude_m : float
        Orbit altitude (m AMSL).
    r_min, r_max : float
        Allowed radii (m).
    sensor : Sensor
        Range and elevation limits.
    current_m : float
        The current radius (m): breaks ties when no circle fits.
    unknown : {"blocked", "open"}
        The coverage policy (:func:`~geotrack.los.sensing.seen_probability`).

    Returns
    -------
    radius : float
        The largest ``r`` in ``[r_min, r_max]`` with every circle of radius
        ``r_min .. r`` inside the VP (to :data:`RADIUS_TOL_M`); else the grid
        radius whose circle sees the target most.
    inside : bool
        Whether that circle lies wholly inside the VP.
    """
    n = max(1, int(np.ceil((r_max - r_min) / RADIUS_STEP_M)))
    radii = np.linspace(r_min, r_max, n + 1)
    tgt = np.asarray(target_xyz, float)

    azimuths = 2.0 * np.pi * np.arange(N_AZIMUTH) / N_AZIMUTH

    def visible(rs: np.ndarray) -> np.ndarray:
        pts = circle_xyz(np.tile(tgt[:2], (len(rs), 1)), rs, azimuths, altitude_m)
        return seen_probability(world, pts, tgt, sensor, unknown) >= 0.5

    vis = np.asarray(visible(radii))
    full: np.ndarray = np.asarray(vis.all(axis=1))
    if not full[0]:
        frac = vis.mean(axis=1)
        best = np.flatnonzero(frac >= frac.max() - 1e-12)
        return float(radii[best[np.argmin(np.abs(radii[best] - current_m))]]), False
    last = int(np.argmin(full)) - 1 if not full.all() else len(radii) - 1
    lo, hi = radii[last], radii[min(last + 1, len(radii) - 1)]
    while hi - lo > RADIUS_TOL_M:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if visible(np.array([mid]))[0].all() else (lo, mid)
    return float(lo), True


class VisibilityVolume:
    """The ``visibility-volume`` strategy (module docstring): one object per mission.

    Parameters
    ----------
    world : World
        The scene.
    plan_config : PlanConfig
        Orbit altitude, radius bound, UAV count, target height, sensor, unknown policy,
        ``t_opt_s`` (s, the replanning period: bounds the radius change).
    sim : SimConfig
        Gives the aircraft's minimum turn radius (m).
    """

    def __init__(self, world: World, plan_config: PlanConfig, sim: SimConfig) -> None:
        self.world = world
        self.config = plan_config
        self.r_min, self.r_max = radius_bounds(plan_config, sim.aircraft.min_turn_radius_m)
        self.max_step_m = MAX_RADIUS_RATE_MPS * float(plan_config.t_opt_s)

    def replan(self, now: Situation) -> Orbit:
        """Centred on the last observation; radius inscribed in the VP, rate-limited.

        Parameters
        ----------
        now : Situation
            The estimate (last observed position) and the current orbit (radius).

        Returns
        -------
        Orbit
        """
        base = centred_orbit(self.world, now.estimate.last_xy, self.config)
        xy = now.estimate.last_xy
        z = float(self.world.ground_z(xy[0], xy[1])) + self.config.target_height_m
        tgt = np.array([xy[0], xy[1], z])
        want, _ = inscribed_radius(
            self.world,
            tgt,
            base.altitude_m,
            self.r_min,
            self.r_max,
            self.config.sensor,
            now.orbit.radius_m,
            unknown=self.config.unknown,
        )
        step = np.clip(want - now.orbit.radius_m, -self.max_step_m, self.max_step_m)
        radius = float(np.clip(now.orbit.radius_m + step, self.r_min, self.r_max))
        return base.replace(radius_m=radius)
