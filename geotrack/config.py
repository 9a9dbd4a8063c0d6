"""Planner parameters (:class:`PlanConfig`), in SI units throughout."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Literal, get_args

Method = Literal["paper", "global"]
LosMode = Literal["exact", "approx"]
TargetModel = Literal["paper", "uniform", "gaussian", "roads"]
AltitudeRef = Literal["agl", "amsl"]
#: The choices of each field above, in order (the CLI's choices, the checks' lists).
METHODS: tuple[Method, ...] = get_args(Method)
LOS_MODES: tuple[LosMode, ...] = get_args(LosMode)
TARGET_MODELS: tuple[TargetModel, ...] = get_args(TargetModel)
ALTITUDE_REFS: tuple[AltitudeRef, ...] = get_args(AltitudeRef)
#: Cruise airspeed (m/s) of the UAVs: the plan's missions and the closed loop's aircraft.
DEFAULT_AIRSPEED_MPS = 25.0


@dataclass(frozen=True)
class PlanConfig:
    """Everything :func:`geotrack.plan` needs besides the World and the target.

    Parameters
    ----------
    n_uavs : int
        Number of UAVs sharing the orbit (step 2 chooses their phases).
    radius_m : float
        Orbit radius ``r_uav`` (m), the UAVs' minimum turn radius.
    altitude_m : float
        Orbit altitude (m); above the ground at the target when
        ``altitude_ref == "agl"``, above mean sea level when ``"amsl"``.
        The Plan always stores it AMSL.
    altitude_ref : {"agl", "amsl"}
        Reference of ``altitude_m``.
    target_speed_mps : float
        Maximum target speed ``v_tgt`` (m/s).
    t_opt_s : float
        Planning horizon ``t_opt`` (s); ``r_tgt = t_opt_s * target_speed_mps``.
    target_height_m : float
        Height of the sampled target points above the ground (m).
    n_theta : int
        Number of orbit waypoints (eq. 11).
    n_ground : int
        Number of ground samples ``n_g`` of the target region (eq. 14).
    n_roof : int
        Number of roof samples ``n_b`` (approximate LOS only, eq. 15-17).
    n_ground_sub, n_roof_sub : int
        Per-waypoint re-sample sizes ``ñ_g``, ``ñ_b`` of the approximate LOS.
    method : {"paper", "global"}
        Orbit-centre optimiser.
    los : {"exact", "approx"}
        Exact ray casting (Embree) or the paper's roof-sample approximation.
    target_model : {"paper", "uniform", "gaussian", "roads"}
        Law of the target position in the region: the paper's (eq. 14, uniform
        in radius and angle), uniform over the area, Gaussian (sd = r_tgt / 2,
        truncated to the disc), or on the road network (needs ``roads``).
    step_m : float or None
        Line-search step ``Δr`` (m) of eq. 20; ``None`` means ``r_tgt / 10``.
    max_steps : int
        Upper bound on line-search steps (a safety net; eq. 20 stops earlier).
    radius_range_m : (float, float) or None
        ``[r_min, r_max]`` searched by the ``global`` method; ``None`` keeps
        ``radius_m`` fixed.
    search_radius_m : float or None
        Radius (m) of the disc around the target where the ``global`` method
        searches the orbit centre; ``None`` means ``radius_m``.
    clearance_m : float
        Minimum 3-D clearance (m) of the orbit over buildings and terrain.
    max_range_m : float or None
        Sensor range (m): a line of sight longer than this counts as blocked.
    no_fly : sequence of shapely geometries or None
        Polygons (in the World CRS) that the orbit must not cross.
    roads : GeoDataFrame or None
        Road lines in the World CRS for ``target_model == "roads"``.
    seed : int
        Seed of every random draw of the plan (common random numbers).
    airspeed_mps : float
        Cruise airspeed of the UAVs (m/s): the speed their missions command
        and the closed loop flies (:class:`geotrack.closedloop.flight.FixedWing`).
    """

    n_uavs: int = 1
    radius_m: float = 150.0
    altitude_m: float = 120.0
    altitude_ref: AltitudeRef = "agl"
    target_speed_mps: float = 20.0
    t_opt_s: float = 5.0
    target_height_m: float = 1.5
    n_theta: int = 72
    n_ground: int = 1000
    n_roof: int = 2000
    n_ground_sub: int = 100
    n_roof_sub: int = 200
    method: Method = "paper"
    los: LosMode = "exact"
    target_model: TargetModel = "paper"
    step_m: float | None = None
    max_steps: int = 50
    radius_range_m: tuple[float, float] | None = None
    search_radius_m: float | None = None
    clearance_m: float = 30.0
    max_range_m: float | None = None
    no_fly: tuple | None = field(default=None, compare=False)
    roads: object | None = field(default=None, compare=False)
    seed: int = 0
    airspeed_mps: float = DEFAULT_AIRSPEED_MPS

    @property
    def r_tgt_m(self) -> float:
        """Radius of the target region, ``t_opt * v_tgt`` (m)."""
        return self.t_opt_s * self.target_speed_mps

    def replace(self, **changes) -> PlanConfig:
        """A copy with some fields changed."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready scalars (the geometry fields are left out)."""
        d = asdict(self)
        d.pop("no_fly")
        d.pop("roads")
        return d
