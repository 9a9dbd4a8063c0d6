"""What a Monte-Carlo run computes (:class:`RunSpec`), its table's columns, the paper's figures."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from geotrack.config import LOS_MODES, METHODS, LosMode, Method, PlanConfig
from geotrack.errors import InputError
from geotrack.limits import check_choice, check_integer
from geotrack.planner.fleet_result import OBJECTIVES, Objective
from geotrack.sensor import Sensor

#: The paper's Monte-Carlo (Kim & Kim, 1,000 random maps, centre update of
#: eq. 20, approximate LOS), MATLAB on a 3.06 GHz Pentium IV.
PAPER: dict[str, float | int | str] = {
    "n_scenarios": 1000,
    "cost_eq11_initial_mean": 13470.0,
    "cost_eq11_optimised_mean": 12974.0,
    "cost_change_pct": -3.68,
    "time_mean_s": 2.57,
    "time_sd_s": 1.43,
    "time_min_s": 0.67,
    "time_max_s": 9.73,
    "platform": "MATLAB, 3.06 GHz Pentium IV",
}

#: Columns that measure the machine, not the result; left out when comparing runs.
TIMING_COLUMNS = ("plan_time_s", "world_time_s")
SORT_COLUMNS = ["index", "method", "los"]
COLUMNS = [
    "index",
    "method",
    "los",
    "n_uavs",
    "status",
    "error",
    "n_buildings",
    "cost_eq11_initial",
    "cost_eq11_optimised",
    "cost_eq23_initial",
    "cost_eq23_optimised",
    "cost_change_pct",
    "visibility_initial",
    "visibility_optimised",
    "visibility_gain",
    "centre_shift_m",
    "phases_deg",
    "radius_m",
    "altitude_m",
    "plan_time_s",
    "world_time_s",
]
#: The :class:`~geotrack.sensor.Sensor` fields a run may set (into ``PlanConfig.sensor``).
SENSOR_FIELDS = frozenset(f.name for f in fields(Sensor))
#: PlanConfig fields a run may set (scalars; the run itself sets method, los, n_uavs, seed),
#: and the sensor's.
SETTABLE = (
    frozenset(f.name for f in fields(PlanConfig))
    - {
        "method",
        "los",
        "n_uavs",
        "seed",
        "radius_range_m",
        "altitude_range_m",
        "no_fly",
        "roads",
        "sensor",
    }
) | SENSOR_FIELDS


#: Distances (m) of a K-target scenario's further targets from its own, and their least
#: spacing (the lower bound): :func:`geotrack.experiments.scenarios.scenario_targets`.
TARGET_DISTANCE_M = (30.0, 400.0)


def max_scenario_targets(distance_m: tuple[float, float] = TARGET_DISTANCE_M) -> int:
    """Most targets a random scenario can hold at ``distance_m`` (m): a packing bound.

    Targets at least ``lo`` apart own disjoint discs of radius ``lo / 2``; with
    every target within ``hi`` of the first, the discs lie in the disc of
    radius ``hi + lo / 2``, so there are at most ``((2 hi + lo) / lo)^2`` of
    them, whatever the buildings. A run asking for more is refused before any
    work; below it, a scenario whose buildings leave no room for its draw is
    a failed row.

    >>> max_scenario_targets((30.0, 400.0))
    765
    """
    lo, hi = distance_m
    return int(((2.0 * hi + lo) / lo) ** 2)


@dataclass(frozen=True)
class RunSpec:
    """What a Monte-Carlo run computes (everything that changes its results).

    Parameters
    ----------
    n_scenarios : int
        Scenarios ``0 .. n_scenarios - 1`` of the run.
    seed : int
        Run seed; scenario ``i`` is ``random_scenario(seed, i, terrain=terrain)``.
    n_uavs : int
        UAVs sharing the orbit (step 2 of the paper for more than one).
    methods : tuple of {"paper", "global"}
        Orbit-centre optimisers to compare.
    los : tuple of {"exact", "approx"}
        Line-of-sight models to compare.
    terrain : bool
        Random smooth terrain under the buildings.
    config : mapping of str to scalar
        :class:`~geotrack.config.PlanConfig` fields set on every scenario's
        paper-like config (e.g. ``{"n_ground": 300}``), and the
        :class:`~geotrack.sensor.Sensor` fields of its sensor (e.g.
        ``{"max_range_m": 400.0}``); the scalar fields of :data:`SETTABLE` only.
    n_targets : int
        ``K`` targets per scenario. 1: the paper's Monte-Carlo (one target,
        :func:`geotrack.planner.plan`; ``run.json`` and the rows as without
        this field). More: the scenario's target and ``K - 1`` more at
        :data:`TARGET_DISTANCE_M`, planned by
        :func:`geotrack.planner.fleet.plan_fleet` against the ``split``
        baseline (:mod:`geotrack.experiments.montecarlo.targets`); at most
        :func:`max_scenario_targets`.
    objective : {"mean", "min"}
        The fleet's objective (``K > 1`` only).

    Raises
    ------
    InputError
        A field out of its domain, or ``config`` values the planner refuses
        (checked with :class:`~geotrack.config.PlanConfig`, the
        :class:`~geotrack.sensor.Sensor` and the memory budget for every
        method and LOS model, with ``K`` targets' samples), an objective
        other than the mean for one target, a loiter shape for several,
        before any scenario runs.
    """

    n_scenarios: int
    seed: int = 0
    n_uavs: int = 1
    methods: tuple[Method, ...] = ("paper",)
    los: tuple[LosMode, ...] = ("exact",)
    terrain: bool = False
    config: tuple[tuple[str, object], ...] = ()
    n_targets: int = 1
    objective: Objective = "mean"

    def __post_init__(self) -> None:
        object.__setattr__(self, "methods", tuple(self.methods))
        object.__setattr__(self, "los", tuple(self.los))
        items = self.config.items() if isinstance(self.config, dict) else self.config
        object.__setattr__(self, "config", tuple(sorted((str(k), v) for k, v in items)))
        bad = sorted(k for k, _ in self.config if k not in SETTABLE)
        if bad:
            raise InputError(
                f"config: {','.join(bad)}: not a settable PlanConfig field", params=("config",)
            )
        for name, least in (("n_scenarios", 1), ("seed", 0), ("n_uavs", 1)):
            check_integer(name, getattr(self, name), low=least)
        check_integer("n_targets", self.n_targets, low=1)
        most = max_scenario_targets()
        if self.n_targets > most:
            lo, hi = TARGET_DISTANCE_M
            raise InputError(
                f"n_targets {self.n_targets}: a random scenario holds at most {most} targets "
                f"{lo:g}-{hi:g} m from its own and {lo:g} m apart",
                params=("n_targets",),
            )
        check_choice("objective", self.objective, OBJECTIVES)
        if self.n_targets == 1 and self.objective != "mean":
            raise InputError(
                f"objective {self.objective}: a fleet's objective, for several targets "
                "(n_targets > 1)",
                params=("objective", "n_targets"),
            )
        if self.n_targets > 1 and dict(self.config).get("shape", "circle") != "circle":
            raise InputError(
                f"config: shape {dict(self.config)['shape']!r}: several targets are planned "
                "on circles",
                params=("config", "n_targets"),
            )
        for name, values, allowed in (
            ("methods", self.methods, METHODS),
            ("los", self.los, LOS_MODES),
        ):
            bad = [v for v in values if v not in allowed]
            if bad or not values or len(set(values)) != len(values):
                raise InputError(
                    f"{name} {','.join(values)!s} is not a list of distinct "
                    f"values from {','.join(allowed)}",
                    params=(name,),
                )
        for method in self.methods:
            for los in self.los:
                self._check_config(method, los)

    def _check_config(self, method: Method, los: LosMode) -> None:
        """InputError ``"config: <problem>"`` when the planner would refuse ``config``
        (its fields, or the memory budget) for this method and LOS model, before any work."""
        from geotrack.planner.checks import check_resources  # deferred: Open3D

        try:
            base = PlanConfig(sensor=Sensor())  # a scenario's: scenarios.PAPER_SENSOR
            config = self.plan_config(base, method=method, los=los, n_uavs=self.n_uavs)
        except InputError as exc:
            named = ("n_uavs",) if "n_uavs" in exc.params else ()
            raise InputError(f"config: {exc}", params=("config", *named)) from None
        k = self.n_targets
        try:  # several targets: plan_fleet's check, the union of every target's samples
            check_resources(config.replace(n_ground=int(config.n_ground) * k))
        except InputError as exc:
            named = ("n_uavs",) if "n_uavs" in exc.params else ()
            many = ("n_targets",) if k > 1 else ()
            what = f"n_targets {k} x n_ground {config.n_ground} samples in all: " if k > 1 else ""
            raise InputError(f"config: {what}{exc}", params=("config", *named, *many)) from None

    def plan_config(self, base: PlanConfig, **fixed: object) -> PlanConfig:
        """``base`` with :attr:`config` applied (the sensor's fields to its sensor) and ``fixed``.

        Raises
        ------
        InputError
            Values the config or the sensor refuses.
        """
        given = dict(self.config)
        limits = {k: given.pop(k) for k in SENSOR_FIELDS & given.keys()}
        sensor = replace(base.sensor, **limits)  # type: ignore[arg-type]
        return base.replace(**given, sensor=sensor, **fixed)

    def to_dict(self) -> dict:
        """JSON-ready form (``run.json``); one target's has no ``n_targets`` nor
        ``objective`` (the paper's run, as before several targets).

        >>> sorted(RunSpec(n_scenarios=2).to_dict())
        ['config', 'los', 'methods', 'n_scenarios', 'n_uavs', 'seed', 'terrain']
        >>> RunSpec(n_scenarios=2, n_targets=3).to_dict()["n_targets"]
        3
        """
        d = self._fields()
        if self.n_targets == 1:
            del d["n_targets"], d["objective"]
        return d

    def _fields(self) -> dict:
        """Every field, JSON-ready."""
        d = asdict(self)
        d["methods"] = list(self.methods)
        d["los"] = list(self.los)
        d["config"] = dict(self.config)
        return d

    def resume_conflict(self, recorded: object, name: str) -> InputError | None:
        """Why the run recorded in ``name`` (its ``run.json``, parsed) may not be continued
        by this one, or None when it may: every field but ``n_scenarios`` must agree.

        Examples
        --------
        >>> spec = RunSpec(n_scenarios=4, seed=1)
        >>> spec.resume_conflict({**spec.to_dict(), "n_scenarios": 2}, "run.json") is None
        True
        >>> conflict = spec.resume_conflict({**spec.to_dict(), "seed": 2}, "run.json")
        >>> print(conflict)  # doctest: +ELLIPSIS
        run.json: the recorded run differs in seed (1 here, 2 recorded); resume with ...
        """
        try:
            old = RunSpec(**recorded)  # type: ignore[arg-type]
        except (ValueError, TypeError) as exc:
            return InputError(f"{name}: not a Monte-Carlo run description ({exc})")
        new, was = self._fields(), old._fields()
        changed = [k for k in new if k != "n_scenarios" and new[k] != was[k]]
        if not changed:
            return None
        what = ", ".join(f"{k} ({new[k]!r} here, {was[k]!r} recorded)" for k in changed)
        return InputError(
            f"{name}: the recorded run differs in {what}; resume with the same settings, "
            "or write to another out_dir",
            params=(*changed, "out_dir"),
        )
