"""Parameters of the closed loop (:class:`SimConfig`) and its strategies."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

from geotrack.closedloop.flight import FixedWing, Guidance

#: How each replan chooses the orbit (see :mod:`geotrack.closedloop.loop` and
#: :mod:`geotrack.closedloop.strategies`).
Strategy = Literal["centred", "paper", "global", "visibility-volume", "horizon", "oracle"]
STRATEGIES: tuple[Strategy, ...] = get_args(Strategy)
#: Strategies that use knowledge no real tracker has: upper references, not flyable.
REFERENCES: frozenset[str] = frozenset({"oracle"})


@dataclass(frozen=True)
class SimConfig:
    """Parameters of the closed loop (the planner's are in :class:`PlanConfig`).

    Parameters
    ----------
    duration_s : float
        Simulated mission time (s), rounded up to a whole number of ``dt_s``.
    dt_s : float
        Line-of-sight and logging step (s); the replanning period
        ``PlanConfig.t_opt_s`` must be a whole multiple of it.
    substeps : int
        Flight-dynamics sub-steps per ``dt_s``.
    wind_xy : (float, float)
        Steady wind (m/s, east and north: where the air moves to).
    motion_aware : bool
        Plan on samples spread along the observed heading and speed instead of
        the paper's static disc (``paper`` and ``global`` only).
    max_lost_s : float or None
        Cap (s) on the growth of the target region while the target is lost;
        ``None``: it grows for as long as the target stays unseen.
    start_xy : (float, float) or None
        Launch point (m, World CRS): the UAVs start there at the orbit
        altitude, heading for the target; ``None``: on the initial orbit.
    aircraft : FixedWing
        UAV performance.
    guidance : Guidance
        Guidance gains.
    """

    duration_s: float = 300.0
    dt_s: float = 0.5
    substeps: int = 5
    wind_xy: tuple[float, float] = (0.0, 0.0)
    motion_aware: bool = False
    max_lost_s: float | None = None
    start_xy: tuple[float, float] | None = None
    aircraft: FixedWing = field(default_factory=FixedWing)
    guidance: Guidance = field(default_factory=Guidance)

    def to_dict(self) -> dict:
        """JSON-ready parameters."""
        return {
            "duration_s": float(self.duration_s),
            "dt_s": float(self.dt_s),
            "substeps": int(self.substeps),
            "wind_mps": [float(w) for w in self.wind_xy],
            "motion_aware": bool(self.motion_aware),
            "max_lost_s": None if self.max_lost_s is None else float(self.max_lost_s),
            "start_xy": None if self.start_xy is None else [float(v) for v in self.start_xy],
            "airspeed_mps": self.aircraft.airspeed_mps,
            "airspeed_range_mps": [self.aircraft.v_min, self.aircraft.v_max],
            "min_turn_radius_m": self.aircraft.min_turn_radius_m,
            "climb_rate_mps": self.aircraft.climb_rate_mps,
        }
