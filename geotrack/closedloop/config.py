"""Parameters of the closed loop (:class:`SimConfig`) and its strategies."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, get_args

from geotrack.closedloop.flight import FixedWing, Guidance
from geotrack.errors import InputError
from geotrack.limits import (
    MAX_AIRSPEED_MPS,
    MAX_DT_S,
    MAX_DURATION_S,
    MAX_SIM_STEPS,
    check_integer,
    check_number,
)

#: How each replan chooses the orbit (see :mod:`geotrack.closedloop.loop` and
#: :mod:`geotrack.closedloop.strategies`).
Strategy = Literal[
    "centred",
    "paper",
    "global",
    "visibility-volume",
    "horizon",
    "pursuit",
    "oracle",
    "oracle-path",
]
STRATEGIES: tuple[Strategy, ...] = get_args(Strategy)
#: Strategies that use knowledge no real tracker has: upper references, not flyable.
REFERENCES: frozenset[str] = frozenset({"oracle", "oracle-path"})
#: What ``simulate`` flies unless told: every strategy but ``oracle-path``, whose dynamic
#: programme over the whole mission is much slower (ask for it by name).
DEFAULT_STRATEGIES: tuple[Strategy, ...] = tuple(s for s in STRATEGIES if s != "oracle-path")
#: Strategies that fly the planner's loiter shape (``PlanConfig.shape``); the others choose
#: their own references and ignore it (:func:`shape_ignored_message`).
SHAPE_STRATEGIES: frozenset[str] = frozenset({"centred", "paper", "global"})
#: Strategies that check the flight they plan for clearance, not only their orbits
#: (:func:`geotrack.closedloop.metrics.clearance_why`).
PLANNED_FLIGHT_CHECKED: frozenset[str] = frozenset({"horizon", "oracle", "pursuit", "oracle-path"})


def check_targets_shape(shape: str) -> None:
    """Refuse a loiter shape other than the circle for several targets (their groups fly
    circles; the shapes are flown for one target).

    Parameters
    ----------
    shape : str
        ``PlanConfig.shape``.

    Raises
    ------
    InputError
        ``shape`` is not ``"circle"``.

    Examples
    --------
    >>> check_targets_shape("circle")
    >>> try:  # doctest: +NORMALIZE_WHITESPACE
    ...     check_targets_shape("racetrack")
    ... except InputError as exc:
    ...     print(exc)
    shape racetrack: loiter shapes are flown for one target; with several targets the
    groups fly circles
    """
    if shape != "circle":
        raise InputError(
            f"shape {shape}: loiter shapes are flown for one target; with several targets "
            "the groups fly circles",
            params=("shape",),
        )


def shape_ignored_message(strategies: Sequence[str], shape: str) -> str | None:
    """The warning when a loiter shape is asked for strategies that do not plan orbits.

    Parameters
    ----------
    strategies : sequence of str
        The strategies to fly.
    shape : str
        ``PlanConfig.shape``.

    Returns
    -------
    str or None
        One line naming the strategies that ignore ``shape``; None when the shape is the
        circle or every strategy flies it.

    Examples
    --------
    >>> print(shape_ignored_message(("global", "horizon", "pursuit"), "auto"))
    ... # doctest: +NORMALIZE_WHITESPACE
    shape 'auto' applies to centred, paper and global only, not to horizon, pursuit (they
    choose their own references)
    >>> shape_ignored_message(("centred", "global"), "racetrack") is None
    True
    """
    ignore = [s for s in strategies if s not in SHAPE_STRATEGIES]
    if shape == "circle" or not ignore:
        return None
    return (
        f"shape {shape!r} applies to centred, paper and global only, not to "
        f"{', '.join(ignore)} (they choose their own references)"
    )


#: The best flyable strategy (paired evaluation, benchmarks/README.md): the default of every
#: command that tracks with one strategy (the demo's story, the live loop).
BEST_FLYABLE: Strategy = "horizon"
#: Fleets planned one UAV after the other (``pursuit``, ``oracle-path``): what a later UAV
#: values an instant the earlier ones already see, relative to one they miss — a tie-break,
#: so that a UAV that can add nothing still keeps the target in view.
SEEN_AGAIN_WEIGHT = 1e-3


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

    Raises
    ------
    InputError
        A field outside its domain (finite numbers, ``max_lost_s`` and
        ``start_xy`` or None; ``duration_s`` at most
        :data:`~geotrack.limits.MAX_DURATION_S`, ``dt_s`` at most
        :data:`~geotrack.limits.MAX_DT_S`, at most
        :data:`~geotrack.limits.MAX_SIM_STEPS` time steps), checked when the
        config is made.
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

    def __post_init__(self) -> None:
        check_number("duration_s", self.duration_s, low=0.0, low_open=True, high=MAX_DURATION_S)
        check_number("dt_s", self.dt_s, low=0.0, low_open=True, high=MAX_DT_S)
        check_integer("substeps", self.substeps, low=1, high=1000)
        check_number("max_lost_s", self.max_lost_s, low=0.0, high=MAX_DURATION_S, optional=True)
        for value in () if self.start_xy is None else self.start_xy:
            check_number("start_xy", value)
        try:
            east, north = self.wind_xy
        except (TypeError, ValueError):
            raise InputError(
                f"wind_xy must be (east, north) in m/s, got {self.wind_xy!r}", params=("wind_xy",)
            ) from None
        for value in (east, north):
            check_number("wind_xy", value, low=-MAX_AIRSPEED_MPS, high=MAX_AIRSPEED_MPS)
        steps = math.ceil(self.duration_s / self.dt_s - 1e-9)
        if steps > MAX_SIM_STEPS:
            raise InputError(
                f"duration_s / dt_s = {self.duration_s:g} s / {self.dt_s:g} s = {steps:,} time "
                f"steps; at most {MAX_SIM_STEPS:,} fit: raise dt_s or shorten duration_s",
                params=("duration_s", "dt_s"),
            )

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
