"""The result of planning for several targets: :class:`FleetPlan` and its ``plan.json`` form.

A :class:`FleetPlan` holds the chosen layout's groups (:class:`FleetGroup`:
its targets, its UAVs, its orbit, each target's fraction
seen, the group's own :class:`~geotrack.planner.result.Plan`) and the same
for the ``split`` baseline, with the fleet's objective over the per-target
fractions (:func:`objective_value`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, get_args

import numpy as np

from geotrack.config import PlanConfig
from geotrack.orbit import Orbit
from geotrack.planner.result import Plan, point_fields
from geotrack.planner.separation import conflicts

if TYPE_CHECKING:
    from geotrack.planner.targets import Target

Objective = Literal["mean", "min"]
#: The fleet objectives (``--objective``): the weighted mean or the minimum of the
#: per-target fractions seen.
OBJECTIVES: tuple[Objective, ...] = get_args(Objective)


def objective_value(fractions: np.ndarray, weights: np.ndarray, objective: Objective) -> float:
    """The fleet's objective: the ``weights``-weighted mean, or the minimum, of ``fractions``.

    >>> objective_value(np.array([0.5, 1.0]), np.array([1.0, 3.0]), "mean")
    0.875
    >>> objective_value(np.array([0.5, 1.0]), np.array([1.0, 3.0]), "min")
    0.5
    """
    f = np.asarray(fractions, dtype=float)
    if objective == "min":
        return float(f.min())
    w = np.asarray(weights, dtype=float)
    return float(f @ w / w.sum())


@dataclass(frozen=True)
class FleetGroup:
    """One orbit of a several-target plan and the targets it watches.

    Attributes
    ----------
    targets : tuple of int
        Indices of its targets in :attr:`FleetPlan.targets`.
    uavs : tuple of int
        The fleet's UAV numbers on this orbit, in the order of its phases
        (the group's UAV ``k`` is the fleet's ``uavs[k]``).
    orbit : Orbit
        Centre, radius, altitude (m AMSL) and phases.
    centre_lonlat : ndarray (2,)
        Its centre (degrees).
    anchor_xy : ndarray (2,)
        Where it was planned around (m): its target, or for several targets
        the centre of their enclosing circle (:func:`~geotrack.planner.targets.cluster_anchor`).
    fractions : ndarray (len(targets),)
        Fraction of each of its targets' regions seen by at least one of its
        UAVs, averaged over the orbit (0..1; exact lines of sight).
    plan : Plan or None
        The group's plan (None for the ``split`` baseline's centred orbits).
    feasible : bool
        Whether the orbit clears the obstacles and the no-fly zones (a
        ``split`` orbit may not).
    kept_clear : bool
        Whether it was planned again to keep clear of earlier groups' orbits
        (:mod:`geotrack.planner.separation`).
    """

    targets: tuple[int, ...]
    uavs: tuple[int, ...]
    orbit: Orbit
    centre_lonlat: np.ndarray
    anchor_xy: np.ndarray
    fractions: np.ndarray
    plan: Plan | None = None
    feasible: bool = True
    kept_clear: bool = False

    @property
    def n_uavs(self) -> int:
        """Number of UAVs of the group."""
        return len(self.uavs)


@dataclass
class FleetPlan:
    """Orbits for ``n_uavs`` UAVs watching several targets, and the ``split`` baseline.

    Attributes
    ----------
    config : PlanConfig
        The fleet's parameters (``n_uavs`` is the fleet's size; each group's
        plan has its own).
    crs : str
        The World CRS (``"EPSG:…"`` or WKT).
    targets : tuple of Target
        The targets, in the order given.
    target_lonlat : ndarray (K, 2)
        Their positions (degrees).
    objective : {"mean", "min"}
        What the layout maximised (:func:`objective_value`).
    groups : tuple of FleetGroup
        The chosen layout, groups by their first target.
    split : tuple of FleetGroup
        The ``split`` baseline: UAVs divided as evenly as possible among the
        targets, each group on the orbit centred on its target.
    separation_m : float
        The separation (m) kept between groups (:mod:`geotrack.planner.separation`).
    search : dict
        How the layout was found: ``method`` (``"exact"`` or ``"local"``),
        ``layouts`` (enumerated, or met by the search), ``layouts_separated``
        (scored with separation), ``group_plans`` made, ``exact_limit``,
        ``rounds`` (of the local search).
    timing_s : dict
        ``{"load": s, "plan": s}``.
    warnings : list of str
        The group plans' warnings, each naming its group.
    """

    config: PlanConfig
    crs: str
    targets: tuple[Target, ...]
    target_lonlat: np.ndarray
    objective: Objective
    groups: tuple[FleetGroup, ...]
    split: tuple[FleetGroup, ...]
    separation_m: float
    search: dict = field(default_factory=dict)
    timing_s: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def n_uavs(self) -> int:
        """Number of UAVs of the fleet."""
        return sum(g.n_uavs for g in self.groups)

    @property
    def n_targets(self) -> int:
        """Number of targets."""
        return len(self.targets)

    @property
    def weights(self) -> np.ndarray:
        """The targets' weights (K,)."""
        return np.array([t.weight for t in self.targets])

    @staticmethod
    def _per_target(groups: tuple[FleetGroup, ...], k: int) -> np.ndarray:
        out = np.full(k, np.nan)
        for g in groups:
            out[list(g.targets)] = g.fractions
        return out

    @property
    def fractions(self) -> np.ndarray:
        """Fraction of each target's region seen by its group (K,), the plan's."""
        return self._per_target(self.groups, self.n_targets)

    @property
    def split_fractions(self) -> np.ndarray:
        """The same for the ``split`` baseline (K,)."""
        return self._per_target(self.split, self.n_targets)

    @property
    def value(self) -> float:
        """The objective of the plan."""
        return objective_value(self.fractions, self.weights, self.objective)

    @property
    def split_value(self) -> float:
        """The objective of the ``split`` baseline."""
        return objective_value(self.split_fractions, self.weights, self.objective)

    @property
    def layout(self) -> str:
        """The assignment in one line: each group's targets (by number) and its UAV count,
        e.g. ``"{0,1}x2 {2}x1"`` (the Monte-Carlo table's and the benchmarks' ``layout``)."""
        return " ".join(
            "{" + ",".join(str(t) for t in g.targets) + f"}}x{g.n_uavs}" for g in self.groups
        )

    def group_of(self, target: int) -> int:
        """Index of the group watching target ``target``."""
        return next(i for i, g in enumerate(self.groups) if target in g.targets)

    @property
    def notes(self) -> list[str]:
        """What the summary must say (``plan.json`` ``notes``), one sentence each.

        - a group planned again to keep clear of earlier groups' orbits;
        - ``split`` orbits that share airspace, or are infeasible (its figures
          are then of orbits that cannot be flown as such);
        - with ``objective="min"``, that each orbit maximises the weighted
          mean over its own targets.
        """
        out, sep = [], self.separation_m
        for i, g in enumerate(self.groups):
            if g.kept_clear:
                out.append(
                    f"group {i}'s orbit was planned again to stay {sep:.0f} m clear of the "
                    "earlier groups' orbits (the missions' separation, at one altitude)"
                )
        orbits = [g.orbit for g in self.split]
        close = [(i, j) for i in range(len(orbits)) for j in conflicts(orbits[i], orbits[:i], sep)]
        if close:
            pairs = ", ".join(f"{j} and {i}" for i, j in close)
            out.append(
                f"the split baseline's orbits of groups {pairs} come within {sep:.0f} m at one "
                "altitude: it cannot be flown as such, and its figures bound a separated split's"
            )
        for i, g in enumerate(self.split):
            if not g.feasible:
                ids = ", ".join(self.targets[t].id for t in g.targets)
                out.append(
                    f"the split baseline's orbit centred on {ids} (its group {i}) is "
                    "infeasible: its figures are of an orbit that cannot be flown"
                )
        if self.objective == "min" and any(len(g.targets) > 1 for g in self.groups):
            out.append(
                "objective min: the layout maximises the smallest per-target fraction; an "
                "orbit shared by several targets maximises their weighted mean"
            )
        return out

    def _group_fields(self, i: int, g: FleetGroup) -> dict:
        ids = [self.targets[t].id for t in g.targets]
        return {
            "group": i,
            "targets": ids,
            "uavs": [int(u) for u in g.uavs],
            "kept_clear": bool(g.kept_clear),
            "feasible": bool(g.feasible),
            "centre": point_fields(g.centre_lonlat, g.orbit.centre_xy),
            "planned_around": {"x": float(g.anchor_xy[0]), "y": float(g.anchor_xy[1])},
            **g.orbit.plan_fields(),
            "visibility": {t: float(f) for t, f in zip(ids, g.fractions, strict=True)},
        }

    def to_dict(self) -> dict:
        """The several-target ``plan.json`` document (without the per-vehicle orders).

        Keys: ``n_targets``, ``n_uavs``, ``crs``, ``method``, ``los``,
        ``n_theta``, ``seed``, ``r_tgt_m``, ``target_height_m``, ``objective``
        (``name``, ``definition``, ``value``, ``split``, ``gain``), ``assignment``
        (:attr:`search`), ``separation`` (``rule``, ``separation_m``),
        ``targets`` (per target: ``id``, ``lon``, ``lat``, ``x``, ``y``,
        ``weight``, ``region``, ``group``, ``uavs``, ``visibility``
        ``{optimised, split}``), ``groups`` (per group: its targets and UAVs,
        centre, orbit fields, per-target visibility and ``plan``, the
        group's own single-target plan document), ``split`` (its groups),
        ``timing_s``, ``config``, ``warnings``, ``notes``.
        """
        cfg = self.config
        fractions, split = self.fractions, self.split_fractions
        targets = []
        for k, t in enumerate(self.targets):
            gi = self.group_of(k)
            targets.append(
                {
                    "id": t.id,
                    **point_fields(self.target_lonlat[k], t.xy),
                    "weight": float(t.weight),
                    "region": _region(t, cfg),
                    "group": gi,
                    "uavs": [int(u) for u in self.groups[gi].uavs],
                    "visibility": {"optimised": float(fractions[k]), "split": float(split[k])},
                }
            )
        groups = []
        for i, g in enumerate(self.groups):
            doc = self._group_fields(i, g)
            if g.plan is not None:
                doc["plan"] = g.plan.to_dict()
            groups.append(doc)
        what = "weighted mean" if self.objective == "mean" else "minimum"
        return {
            "n_targets": self.n_targets,
            "n_uavs": self.n_uavs,
            "crs": self.crs,
            "method": cfg.method,
            "los": cfg.los,
            "n_theta": int(cfg.n_theta),
            "seed": int(cfg.seed),
            "r_tgt_m": float(cfg.r_tgt_m),
            "target_height_m": float(cfg.target_height_m),
            "objective": {
                "name": self.objective,
                "definition": (
                    f"{what} over the targets of the fraction of each target's region seen by "
                    "at least one UAV of its group, averaged over the orbit"
                ),
                "value": self.value,
                "split": self.split_value,
                "gain": self.value - self.split_value,
            },
            "assignment": dict(self.search),
            "separation": {
                "rule": "lateral, at one altitude: orbits of different groups at least "
                "separation_m apart",
                "separation_m": float(self.separation_m),
            },
            "targets": targets,
            "groups": groups,
            "split": {
                "definition": (
                    "UAVs divided as evenly as possible among the targets (targets in the order "
                    "given), each group on the orbit centred on its target(s), not separated"
                ),
                "groups": [self._group_fields(i, g) for i, g in enumerate(self.split)],
            },
            "timing_s": {k: float(v) for k, v in self.timing_s.items()},
            "config": cfg.to_dict(),
            "warnings": list(self.warnings),
            "notes": self.notes,
        }


def _region(target: Target, config: PlanConfig) -> dict:
    """What a target's region is, for ``plan.json``."""
    if target.samples is not None:
        return {"model": "given", "n_samples": len(target.samples.xyz)}
    return {
        "model": config.target_model,
        "r_tgt_m": float(config.r_tgt_m),
        "n_samples": int(config.n_ground),
    }
