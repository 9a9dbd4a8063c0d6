"""Planner parameters (:class:`PlanConfig`), in SI units throughout."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Literal, get_args

from geotrack.errors import InputError
from geotrack.limits import (
    MAX_AIRSPEED_MPS,
    MAX_ALTITUDE_M,
    MAX_CLEARANCE_M,
    MAX_N_THETA,
    MAX_RADIUS_M,
    MAX_SAMPLES,
    MAX_STEPS,
    MAX_TARGET_HEIGHT_M,
    MIN_RADIUS_M,
    check_choice,
    check_integer,
    check_number,
)
from geotrack.sensor import Sensor

Method = Literal["paper", "global"]
LosMode = Literal["exact", "approx"]
TargetModel = Literal["paper", "uniform", "gaussian", "roads"]
AltitudeRef = Literal["agl", "amsl"]
UnknownPolicy = Literal["blocked", "open"]
ShapeKind = Literal["circle", "ellipse", "racetrack", "figure-eight"]
ShapeChoice = Literal["circle", "ellipse", "racetrack", "figure-eight", "auto"]
#: The choices of each field above, in order (the CLI's choices, the checks' lists).
METHODS: tuple[Method, ...] = get_args(Method)
LOS_MODES: tuple[LosMode, ...] = get_args(LosMode)
TARGET_MODELS: tuple[TargetModel, ...] = get_args(TargetModel)
ALTITUDE_REFS: tuple[AltitudeRef, ...] = get_args(AltitudeRef)
UNKNOWN_POLICIES: tuple[UnknownPolicy, ...] = get_args(UnknownPolicy)
#: The loiter shapes (:mod:`geotrack.planner.shapes`), and the choices of ``PlanConfig.shape``
#: (``"auto"``: the best of them on the plan's samples).
SHAPES: tuple[ShapeKind, ...] = get_args(ShapeKind)
SHAPE_CHOICES: tuple[ShapeChoice, ...] = get_args(ShapeChoice)
#: Cruise airspeed (m/s) of the UAVs: the plan's missions and the closed loop's aircraft.
DEFAULT_AIRSPEED_MPS = 25.0
#: Minimum turn radius (m) of the UAVs: the closed loop's aircraft and the loiter shapes' limit.
DEFAULT_TURN_RADIUS_M = 100.0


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
        ``[r_min, r_max]`` (m) searched by the ``global`` method; ``None`` keeps
        ``radius_m`` fixed. The initial orbit keeps ``radius_m``.
    altitude_range_m : (float, float) or None
        ``[h_min, h_max]`` (m, in the reference ``altitude_ref``) searched by
        the ``global`` method; ``None`` keeps ``altitude_m`` fixed. The
        initial orbit keeps ``altitude_m``.
    search_radius_m : float or None
        Radius (m) of the disc around the target where the ``global`` method
        searches the orbit centre; ``None`` means ``radius_m``.
    clearance_m : float
        Minimum 3-D clearance (m) of the orbit over buildings and terrain.
    sensor : Sensor
        Range and elevation limits of the camera (:class:`geotrack.sensor.Sensor`;
        default: no range limit, elevation 0-90°). The optimisers plan with it
        and every figure of the plan is scored with it.
    unknown : {"blocked", "open"}
        What a line of sight whose ground track leaves ``world.coverage``
        (where the map is known) counts as: not seen (``"blocked"``, the
        conservative default: flying into missing data never pays) or as its
        ray cast says (``"open"``: the space beyond the data is empty).
    min_separation_deg : float or None
        Smallest phase difference (degrees) between two UAVs of the orbit, a
        hard constraint of step 2; ``None`` means ``360 / (4 n_uavs)``. It is
        rounded up to whole waypoints (:attr:`min_gap_waypoints`), at least one:
        two UAVs never share a phase.
    no_fly : sequence of shapely geometries or None
        Polygons (in the World CRS) that the orbit must not cross.
    roads : GeoDataFrame or None
        Road lines in the World CRS for ``target_model == "roads"``.
    seed : int
        Seed of every random draw of the plan (common random numbers), >= 0.
    airspeed_mps : float
        Cruise airspeed of the UAVs (m/s, at most ``MAX_AIRSPEED_MPS``): the speed
        their missions command and the closed loop flies
        (:class:`geotrack.closedloop.flight.FixedWing`).
    shape : {"circle", "ellipse", "racetrack", "figure-eight", "auto"}
        The loiter path (:mod:`geotrack.planner.shapes`): the paper's circle
        (of ``radius_m``), or a shape whose centre, orientation and size are
        optimised on the plan's samples and costs; ``"auto"``: the one of
        them all, the circle included, that sees most of the target region.
    turn_radius_m : float
        The UAVs' minimum turn radius (m): no loiter shape other than the
        circle curves more tightly than ``1 / turn_radius_m``; with a shape
        other than the circle, ``radius_m`` (and ``radius_range_m``) must be
        at least this (the circle is a candidate too).
    max_half_length_m : float or None
        Largest half-length (m) of a loiter shape: the farthest its points
        may lie from its centre; ``None`` means twice the largest radius
        (``radius_m``, or the top of ``radius_range_m``).

    Raises
    ------
    InputError
        A field outside its domain (every number finite; the upper limits of
        :mod:`geotrack.limits`; ``n_uavs <= n_theta``; a separation the orbit
        can hold), checked when the config is made, so the library, the
        command line and ``montecarlo --set`` give the same message.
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
    altitude_range_m: tuple[float, float] | None = None
    search_radius_m: float | None = None
    clearance_m: float = 30.0
    sensor: Sensor = field(default_factory=Sensor)
    unknown: UnknownPolicy = "blocked"
    min_separation_deg: float | None = None
    no_fly: tuple | None = field(default=None, compare=False)
    roads: object | None = field(default=None, compare=False)
    seed: int = 0
    airspeed_mps: float = DEFAULT_AIRSPEED_MPS
    shape: ShapeChoice = "circle"
    turn_radius_m: float = DEFAULT_TURN_RADIUS_M
    max_half_length_m: float | None = None

    def __post_init__(self) -> None:
        for name, low, high in (
            ("n_theta", 4, MAX_N_THETA),
            ("n_uavs", 1, None),
            ("n_ground", 1, MAX_SAMPLES),
            ("n_roof", 1, MAX_SAMPLES),
            ("n_ground_sub", 1, MAX_SAMPLES),
            ("n_roof_sub", 1, MAX_SAMPLES),
            ("max_steps", 1, MAX_STEPS),
            ("seed", 0, None),
        ):
            check_integer(name, getattr(self, name), low=low, high=high)
        if self.n_uavs > self.n_theta:
            raise InputError(
                f"n_uavs ({self.n_uavs}) must be <= n_theta ({self.n_theta}): two UAVs "
                "never share a waypoint",
                params=("n_uavs", "n_theta"),
            )
        positive = {"low": 0.0, "low_open": True}
        for name, kw in (
            ("radius_m", {"low": MIN_RADIUS_M, "high": MAX_RADIUS_M}),
            ("altitude_m", {"low": -MAX_ALTITUDE_M, "high": MAX_ALTITUDE_M}),
            ("target_speed_mps", positive),
            ("t_opt_s", positive),
            ("target_height_m", {"low": 0.0, "high": MAX_TARGET_HEIGHT_M}),
            ("clearance_m", {"low": 0.0, "high": MAX_CLEARANCE_M}),
            ("step_m", {**positive, "optional": True}),
            ("search_radius_m", {**positive, "high": MAX_RADIUS_M, "optional": True}),
            ("min_separation_deg", {**positive, "high": 360.0, "optional": True}),
            ("airspeed_mps", {**positive, "high": MAX_AIRSPEED_MPS}),
            ("turn_radius_m", {**positive, "high": MAX_RADIUS_M}),
            ("max_half_length_m", {**positive, "high": MAX_RADIUS_M, "optional": True}),
        ):
            check_number(name, getattr(self, name), **kw)  # type: ignore[arg-type]
        if not self.r_tgt_m <= MAX_RADIUS_M:
            raise InputError(
                f"t_opt_s * target_speed_mps (the target region's radius) must be <= "
                f"{MAX_RADIUS_M:g} m, got {self.r_tgt_m:.4g} m",
                params=("t_opt_s", "target_speed_mps"),
            )
        for name, choices in (
            ("method", METHODS),
            ("los", LOS_MODES),
            ("altitude_ref", ALTITUDE_REFS),
            ("target_model", TARGET_MODELS),
            ("unknown", UNKNOWN_POLICIES),
            ("shape", SHAPE_CHOICES),
        ):
            check_choice(name, getattr(self, name), choices)
        if not isinstance(self.sensor, Sensor):  # its own limits are checked when it is made
            raise InputError(
                f"sensor must be a geotrack.Sensor, got {self.sensor!r}", params=("sensor",)
            )
        if self.radius_range_m is not None:
            self._check_radius_range()
        if self.altitude_range_m is not None:
            self._check_altitude_range()
        if self.shape != "circle":
            self._check_shape_sizes()
        gap, n, k = self.min_gap_waypoints, self.n_uavs, self.n_theta
        if n * gap > k:
            most = 360.0 * (k // n) / k
            raise InputError(
                f"min_separation_deg ({self.min_separation:g}) needs {gap} waypoints between "
                f"each two of the n_uavs ({n}) UAVs on n_theta ({k}) waypoints; at most "
                f"{most:g} degrees fits",
                params=("min_separation_deg", "n_theta", "n_uavs"),
            )

    def _check_radius_range(self) -> None:
        """InputError unless ``radius_range_m`` is ``(r_min, r_max)`` with limits on both."""
        try:
            lo, hi = (float(r) for r in self.radius_range_m)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            lo = hi = math.nan
        ok = MIN_RADIUS_M <= lo <= hi <= MAX_RADIUS_M
        if not ok:
            raise InputError(
                f"radius_range_m must be (r_min, r_max) with {MIN_RADIUS_M:g} <= r_min <= r_max "
                f"<= {MAX_RADIUS_M:g} m, got {self.radius_range_m!r}",
                params=("radius_range_m",),
            )

    def _check_altitude_range(self) -> None:
        """InputError unless ``altitude_range_m`` is ``(h_min, h_max)`` within the altitude
        limits (the limits of ``altitude_m``)."""
        try:
            lo, hi = (float(h) for h in self.altitude_range_m)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            lo = hi = math.nan
        if not -MAX_ALTITUDE_M <= lo <= hi <= MAX_ALTITUDE_M:
            raise InputError(
                f"altitude_range_m must be (h_min, h_max) with {-MAX_ALTITUDE_M:g} <= h_min <= "
                f"h_max <= {MAX_ALTITUDE_M:g} m, got {self.altitude_range_m!r}",
                params=("altitude_range_m",),
            )

    def _check_shape_sizes(self) -> None:
        """InputError unless a loiter shape other than the circle can be flown: every radius
        the circle may have at least ``turn_radius_m``, the half-length limit not below it."""
        smallest = min(self.radius_range_m or (self.radius_m,))
        if smallest < self.turn_radius_m:
            raise InputError(
                f"shape {self.shape!r}: the circle's radius ({smallest:g} m) is below the UAVs' "
                f"turn radius turn_radius_m ({self.turn_radius_m:g} m), so a fixed wing could "
                "not fly it; raise radius_m or lower turn_radius_m",
                params=("shape", "radius_m", "turn_radius_m"),
            )
        if self.shape_half_length_m < self.turn_radius_m:
            raise InputError(
                f"max_half_length_m ({self.shape_half_length_m:g} m) is below turn_radius_m "
                f"({self.turn_radius_m:g} m): no loiter shape fits",
                params=("max_half_length_m", "turn_radius_m"),
            )

    @property
    def shape_half_length_m(self) -> float:
        """The largest half-length (m) of a loiter shape: ``max_half_length_m``, or twice the
        largest radius of the circle."""
        if self.max_half_length_m is not None:
            return float(self.max_half_length_m)
        return 2.0 * max(self.radius_range_m or (self.radius_m,))

    @property
    def min_separation(self) -> float:
        """The smallest phase difference between two UAVs (degrees): ``min_separation_deg``,
        or ``360 / (4 n_uavs)``."""
        if self.min_separation_deg is not None:
            return float(self.min_separation_deg)
        return 360.0 / (4 * self.n_uavs)

    @property
    def min_gap_waypoints(self) -> int:
        """:attr:`min_separation` in whole waypoints (rounded up, at least 1)."""
        waypoints = self.min_separation * self.n_theta / 360.0
        return max(1, math.ceil(waypoints - 1e-9))

    @property
    def r_tgt_m(self) -> float:
        """Radius of the target region, ``t_opt * v_tgt`` (m)."""
        return self.t_opt_s * self.target_speed_mps

    def replace(self, **changes) -> PlanConfig:
        """A copy with some fields changed."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready scalars (the geometry fields are left out).

        ``sensor`` is a dict of its limits; ``max_range_m`` repeats the
        sensor's range, the key ``plan.json`` ``config`` had before the
        sensor model (keys are added, never removed).
        """
        d = asdict(self)
        d.pop("no_fly")
        d.pop("roads")
        d["max_range_m"] = self.sensor.max_range_m
        return d

    def options(self) -> dict:
        """The fields other than the geometry ones (``no_fly``, ``roads``), as they are
        (``sensor`` a :class:`Sensor`): keyword arguments of ``PlanConfig``."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in _GEOMETRY}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> PlanConfig:
        """The PlanConfig of a :meth:`to_dict` (e.g. ``plan.json`` ``inputs.plan_config``).

        ``sensor`` is a dict of the sensor's limits; without it (a plan made
        before the sensor model) the sensor has the range ``max_range_m``.
        Lists are read as tuples (JSON has no tuples).

        Raises
        ------
        ValueError
            Fields unknown to this version (named in the message).
        TypeError
            Malformed values.
        InputError
            Values a PlanConfig or a Sensor refuses.
        """
        known = {f.name for f in fields(cls)} - _GEOMETRY
        unknown = sorted(set(values) - known - {"max_range_m"})
        if unknown:
            raise ValueError(
                f"planner option(s) {', '.join(unknown)} unknown to this geotrack; update it"
            )
        d: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
        max_range_m = d.pop("max_range_m", None)
        sensor = d.pop("sensor", None)
        if isinstance(sensor, Mapping):
            d["sensor"] = Sensor(**sensor)
        elif sensor is None:
            d["sensor"] = Sensor(max_range_m=max_range_m)
        else:
            raise TypeError(f"sensor must be a mapping of its limits, got {sensor!r}")
        return cls(**d)


#: The fields holding geometry (not in :meth:`PlanConfig.to_dict`).
_GEOMETRY = frozenset({"no_fly", "roads"})
