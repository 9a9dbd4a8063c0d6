"""Planning for several targets: which UAVs watch which target, and on which orbit.

:func:`plan_fleet` assigns the ``N = config.n_uavs`` UAVs to ``K`` targets and
plans each group's orbit. One call takes the targets (with their regions)
and the fleet (its size and, optionally, where each UAV is) and returns the
assignment and every group's orbit: the call the closed loop makes at each
replan.

**Objective.** Target ``t`` is *seen* at a waypoint when one UAV of its group
sees it; its fraction ``v_t`` is the weighted share of its region's samples
seen, averaged over the orbit (the joint visibility of
:class:`~geotrack.planner.result.Plan`). The fleet maximises ``mean``: the
weighted mean ``sum_t w_t v_t / sum_t w_t``, or ``min``: ``min_t v_t``. An
orbit watching a cluster of targets is planned by
:func:`geotrack.planner.plan` on the union of their regions, each target
weighted by ``w_t`` (:func:`~geotrack.planner.targets.union_samples`): the
paper's eq. 23 cost (``method="paper"``) or the joint cost (``"global"``)
generalised to the union. The union is optimised on ``n_ground`` samples in
all, the first ``ceil(n_ground / m)`` of each of its ``m`` targets' draws
(i.i.d. draws: a prefix samples the region), so a shared orbit costs about
what a single-target plan costs; every fraction ``v_t`` is measured on the
target's full draw. A target alone in its group is planned exactly as by
``plan(world, target, config)`` with the group's number of UAVs.

**Clusters.** A cluster of several targets may share one orbit when the
smallest circle enclosing them has a radius of at most the orbit radius (the
largest of ``radius_range_m``): an orbit around their centre then encircles
them all. When the fleet has fewer UAVs than there are targets and no layout
of such clusters exists, any cluster may share an orbit.

**Layouts** (:mod:`geotrack.planner.layouts`): exact enumeration of every
layout, by branch and bound (:func:`~geotrack.planner.layouts.best_bounded`:
a layout's groups are planned one at a time, each target of a group not
planned yet counted as fully seen, and the layout is dropped once that bound
cannot beat the best so far; it is planned again for separation only when its
value without separation could) when the group plans they need number at most
:data:`~geotrack.planner.layouts.EXACT_GROUP_PLANS` (24; e.g. any fleet of
up to 5 UAVs over 3 targets, or 8 UAVs over 2) and ``K <=``
:data:`EXACT_MAX_TARGETS`; beyond, steepest-ascent local search from the
``split`` layout (:func:`~geotrack.planner.layouts.local_search`). Layouts
compare by the objective, then the other aggregate (``min`` for ``mean``,
and the reverse), then fewer groups.

**Separation** (:mod:`geotrack.planner.separation`): lateral, at the
configured altitude. Groups are placed one after the other; a group whose
orbit comes within ``separation_m`` (default the missions' 50 m) of an
earlier group's is planned again with the earlier groups' loops, widened by
``separation_m``, as no-fly zones. When that is needed, every order of
placement is tried (up to :data:`ORDERED_GROUPS` groups; beyond, the order of
the first targets and its reverse) and the best kept; a layout where no order
finds every group an orbit is infeasible.

**UAVs.** With ``uav_xy`` (each UAV's position) the UAVs take the places on
the orbits (each group's entry points, :meth:`Orbit.uav_positions` at 0) that
minimise the total distance flown to them (the assignment problem, solved
exactly); without, they are numbered group by group.

**split** baseline: the UAVs divided as evenly as possible among the
targets (the first ``N mod K`` targets one more), each group on the orbit
centred on its target (the initial orbit of :func:`plan`); with ``K > N``, the
targets divided as evenly as possible, in the order given, among the UAVs,
each UAV centred on its targets' enclosing circle. Its figures are computed on
the same samples; its orbits are not separated (they are where the baseline
puts them): where two share airspace it cannot be flown as such, and its
figures bound a separated split's from above.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

from geotrack.config import PlanConfig
from geotrack.crs import crs_label
from geotrack.errors import InfeasibleError, InputError
from geotrack.limits import MAX_RADIUS_M, check_choice, check_number
from geotrack.los.costs import ExactLos, JointCost
from geotrack.los.samples import TargetSamples
from geotrack.orbit import MIN_SEPARATION_M, Orbit, altitude_amsl
from geotrack.planner.checks import check_resources
from geotrack.planner.fleet_result import (
    OBJECTIVES,
    FleetGroup,
    FleetPlan,
    Objective,
    objective_value,
)
from geotrack.planner.layouts import (
    EXACT_GROUP_PLANS,
    Cluster,
    Layout,
    Score,
    best_bounded,
    group_plans,
    layouts,
    local_search,
)
from geotrack.planner.planning import plan
from geotrack.planner.problem import OrbitCache, OrbitProblem
from geotrack.planner.result import Plan
from geotrack.planner.separation import conflicts, keep_clear_zones
from geotrack.planner.targets import (
    Target,
    check_targets,
    cluster_anchor,
    enclosing_circle,
    target_samples,
    union_samples,
)

if TYPE_CHECKING:
    from geotrack.world import World

#: Most targets whose layouts are enumerated (Bell(8) = 4,140 partitions).
EXACT_MAX_TARGETS = 8
INFEASIBLE: Score = (-np.inf, -np.inf, -np.inf)
#: Most groups whose every placement order is tried when separation is needed (3! = 6).
ORDERED_GROUPS = 3


@dataclass(frozen=True)
class ClusterRegion:
    """A cluster's region: where its orbit is planned around, and its samples.

    ``samples`` (with ``owner``, the position in the cluster of each sample's
    target) are every target's full draw, on which fractions are measured;
    ``plan_samples`` the ``n_ground`` its orbit is optimised on (None: the
    planner's own draw, for a lone target).
    """

    anchor_xy: np.ndarray
    samples: TargetSamples
    owner: np.ndarray
    plan_samples: TargetSamples | None


@dataclass(frozen=True)
class GroupResult:
    """One group plan: its Plan, each of its targets' fractions seen, and whether it was
    planned again to keep clear of earlier groups."""

    plan: Plan
    fractions: np.ndarray
    kept_clear: bool = False


def seen_shares(
    world: World,
    config: PlanConfig,
    samples: TargetSamples,
    orbit: Orbit,
    cache: OrbitCache | None = None,
) -> np.ndarray:
    """Share of ``orbit``'s waypoints at which at least one of its UAVs sees each sample.

    Exact lines of sight (:class:`~geotrack.los.costs.ExactLos`, the plan's
    sensor and coverage policy) from every UAV at each of ``config.n_theta``
    waypoints to every sample; a sample is seen at a waypoint when any UAV
    sees it (foliage probabilities: independent between UAVs). When the UAVs
    sit on the waypoints (phases that are whole waypoint shifts, as the
    planner's), the lines of sight of UAV 0 along the orbit serve every UAV
    (:meth:`~geotrack.los.costs.JointCost.blocked_all`, the plan's own
    visibility), taken from ``cache`` when a plan there scored that orbit.

    Returns
    -------
    ndarray (N,)
        In [0, 1] (an expected share with Beer–Lambert foliage).
    """
    los = ExactLos(world, samples, config.sensor, config.unknown)
    k = int(config.n_theta)
    shifts = np.rint(np.asarray(orbit.phases_rad) * k / (2.0 * np.pi)).astype(int)
    on_waypoints = np.allclose(2.0 * np.pi * shifts / k, orbit.phases_rad, rtol=0.0, atol=1e-9)
    if orbit.direction == "ccw" and on_waypoints:
        centre, radius, altitude = orbit.centre_xy, orbit.radius_m, orbit.altitude_m
        prob = OrbitProblem(world, config, centre, altitude, config.seed, cache)
        ev = prob.evaluate(los, centre, radius, altitude)[0]
        hidden = JointCost(ev.blocked, ev.weights).blocked_all(shifts)
    else:
        waypoints = orbit.waypoints(k)
        blocked = los.evaluate(waypoints.reshape(-1, 3)).blocked.reshape(*waypoints.shape[:2], -1)
        hidden = np.asarray(blocked.all(axis=1) if blocked.dtype == bool else blocked.prod(axis=1))
    return np.asarray(1.0 - hidden.mean(axis=0))


def seen_fractions(
    world: World,
    config: PlanConfig,
    region: ClusterRegion,
    orbit: Orbit,
    cache: OrbitCache | None = None,
) -> np.ndarray:
    """Fraction of each target's region (of a cluster) seen by at least one UAV of ``orbit``:
    its samples' weighted mean of :func:`seen_shares`.

    Returns
    -------
    ndarray (m,)
        One fraction (0..1) per target of the cluster, in ``region.owner``'s order.
    """
    seen = seen_shares(world, config, region.samples, orbit, cache) * region.samples.weights
    m = int(region.owner.max()) + 1
    w = np.bincount(region.owner, weights=region.samples.weights, minlength=m)
    return np.clip(np.bincount(region.owner, weights=seen, minlength=m) / w, 0.0, 1.0)


def split_layout(n_targets: int, n_uavs: int) -> Layout:
    """The ``split`` baseline's layout: UAVs (or, with more targets, targets) dealt evenly.

    >>> split_layout(2, 3).groups
    ((frozenset({0}), 2), (frozenset({1}), 1))
    >>> split_layout(3, 2).groups
    ((frozenset({0, 1}), 1), (frozenset({2}), 1))
    """
    if n_targets <= n_uavs:
        base, extra = divmod(n_uavs, n_targets)
        return Layout.of([([t], base + (t < extra)) for t in range(n_targets)])
    base, extra = divmod(n_targets, n_uavs)
    sizes = [base + (u < extra) for u in range(n_uavs)]
    edges = np.cumsum([0, *sizes])
    return Layout.of([(range(a, b), 1) for a, b in zip(edges[:-1], edges[1:], strict=True)])


class GroupPlanner:
    """Group plans, cached per (cluster, number of UAVs, orbits kept clear of), and layout scores.

    Parameters
    ----------
    world : World
        The map.
    targets : tuple of Target
        Checked targets.
    config : PlanConfig
        The fleet's parameters.
    objective : {"mean", "min"}
        The fleet's objective.
    separation_m : float
        Separation (m) between groups.
    cache : OrbitCache
        Evaluations shared by every group plan.
    warm_starts : mapping, optional
        Cluster (frozenset of target indices) -> a previous orbit centre (m).
    """

    def __init__(
        self,
        world: World,
        targets: tuple[Target, ...],
        config: PlanConfig,
        objective: Objective,
        separation_m: float,
        cache: OrbitCache,
        warm_starts: Mapping[Cluster, ArrayLike] | None = None,
    ) -> None:
        self.world, self.targets, self.config = world, targets, config
        self.objective, self.separation_m, self.cache = objective, separation_m, cache
        self.warm_starts = dict(warm_starts or {})
        self.weights = np.array([t.weight for t in targets])
        self.regions = [target_samples(world, t, config) for t in targets]
        self.reach_m = max([config.radius_m, *(config.radius_range_m or ())])
        self._clusters: dict[Cluster, ClusterRegion] = {}
        self._plans: dict[tuple, GroupResult | InfeasibleError] = {}
        self._scores: dict[Layout, tuple[Score, tuple[GroupResult, ...]]] = {}

    @property
    def n_group_plans(self) -> int:
        """Group plans made so far."""
        return len(self._plans)

    @property
    def n_layouts(self) -> int:
        """Layouts scored so far."""
        return len(self._scores)

    def encircled(self, cluster: Cluster) -> bool:
        """Whether one orbit around the cluster's enclosing circle encircles all its targets."""
        _, r = enclosing_circle([self.targets[t].xy for t in sorted(cluster)])
        return r <= self.reach_m

    def cluster(self, cluster: Cluster) -> ClusterRegion:
        """The region of a cluster (cached): anchor, union samples, owners."""
        if cluster not in self._clusters:
            members = sorted(cluster)
            regions, weights = [self.regions[t] for t in members], self.weights[members]
            samples, owner = union_samples(regions, weights, self.config.seed)
            if len(members) == 1:
                anchor = self.targets[members[0]].xy
                # a lone target without samples of its own: plan() draws the same ones itself
                own = self.targets[members[0]].samples is None
                plan_samples = None if own else samples
            else:
                anchor = cluster_anchor(
                    self.world, [self.targets[t].xy for t in members], self.config
                )
                share = -(-int(self.config.n_ground) // len(members))
                plan_samples, _ = union_samples(
                    [r.head(share) for r in regions], weights, self.config.seed
                )
            self._clusters[cluster] = ClusterRegion(
                np.asarray(anchor, float), samples, owner, plan_samples
            )
        return self._clusters[cluster]

    def group(
        self, cluster: Cluster, n_uavs: int, clear_of: tuple[Orbit, ...] = ()
    ) -> GroupResult | InfeasibleError:
        """The plan of ``n_uavs`` UAVs watching ``cluster`` (cached), kept clear of the
        orbits ``clear_of`` (:func:`~geotrack.planner.separation.keep_clear_zones`), or why
        there is none."""
        key = (cluster, n_uavs, tuple(_orbit_key(o) for o in clear_of))
        if key not in self._plans:
            region = self.cluster(cluster)
            cfg = self.config.replace(n_uavs=n_uavs)
            zones = keep_clear_zones(clear_of, self.separation_m)
            planned = cfg.replace(no_fly=(*(cfg.no_fly or ()), *zones)) if zones else cfg
            warm = self.warm_starts.get(cluster)
            try:
                p = plan(
                    self.world,
                    region.anchor_xy,
                    planned,
                    samples=region.plan_samples,
                    warm_start=None if warm is None else np.asarray(warm, float),
                    cache=self.cache,
                )
                # the Plan's config as given: its missions fence the no-fly zones, not the bands
                p = dataclasses.replace(p, config=cfg)
                result: GroupResult | InfeasibleError = GroupResult(
                    p, seen_fractions(self.world, cfg, region, p.orbit, self.cache), bool(zones)
                )
            except InfeasibleError as exc:
                result = exc
            self._plans[key] = result
        return self._plans[key]

    def placed(self, lay: Layout) -> tuple[Score, tuple[GroupResult, ...]]:
        """A layout's score and its groups' plans (in the layout's order), separation kept
        (cached).

        Groups are placed one after the other; a group whose orbit shares
        airspace with a group placed before it is planned again clear of all
        of them (:meth:`place`). When that happens in the layout's order (by
        first target), every other order is tried too (for up to
        :data:`ORDERED_GROUPS` groups; beyond, the reverse order only) and the
        best kept. Infeasible (:data:`INFEASIBLE`) when no order finds every
        group a feasible orbit.
        """
        if lay not in self._scores:
            best: tuple[Score, tuple[GroupResult, ...]] = (INFEASIBLE, ())
            free = self.unseparated(lay)  # no order can do better
            m = len(lay.groups)
            first = tuple(range(m))
            if m <= ORDERED_GROUPS:
                orders = list(itertools.permutations(first))
            else:
                orders = [first, first[::-1]]
            for order in orders:
                done = self.place(lay, order)
                if done is None:
                    continue
                fractions = np.full(len(self.targets), np.nan)
                for (cluster, _), res in zip(lay.groups, done, strict=True):
                    fractions[sorted(cluster)] = res.fractions
                score = self.score(fractions, lay)
                if score > best[0]:
                    best = (score, done)
                if not best[0] < free:
                    break  # as good as without separation: no other order can be better
            self._scores[lay] = best
        return self._scores[lay]

    def unseparated(self, lay: Layout) -> Score:
        """The layout's score with each group planned as if alone (:data:`INFEASIBLE` when
        one has no feasible orbit): an upper bound of :meth:`placed`'s."""
        fractions = np.full(len(self.targets), np.nan)
        for cluster, n in lay.groups:
            res = self.group(cluster, n)
            if isinstance(res, InfeasibleError):
                return INFEASIBLE
            fractions[sorted(cluster)] = res.fractions
        return self.score(fractions, lay)

    def place(self, lay: Layout, order: Sequence[int]) -> tuple[GroupResult, ...] | None:
        """The layout's group plans, placed in ``order`` (indices of ``lay.groups``), each
        planned again clear of those before it when it shares their airspace; None when a
        group has no feasible orbit. Returned in the layout's order."""
        done: dict[int, GroupResult] = {}
        for g in order:
            cluster, n = lay.groups[g]
            others = tuple(done[h].plan.orbit for h in order if h in done)
            res = self.group(cluster, n)
            if isinstance(res, GroupResult) and conflicts(
                res.plan.orbit, others, self.separation_m
            ):
                res = self.group(cluster, n, others)
            if isinstance(res, InfeasibleError):
                return None
            done[g] = res
        return tuple(done[g] for g in range(len(lay.groups)))

    def score(self, fractions: np.ndarray, lay: Layout) -> Score:
        """The layout's comparison key: the objective, the other aggregate, -groups."""
        other: Objective = "min" if self.objective == "mean" else "mean"
        return (
            objective_value(fractions, self.weights, self.objective),
            objective_value(fractions, self.weights, other),
            -float(len(lay.groups)),
        )

    def value(self, lay: Layout) -> Score:
        """The layout's score (:meth:`placed`)."""
        return self.placed(lay)[0]

    def bounds(self, lay: Layout) -> Iterator[Score]:
        """Upper bounds of a layout's score, tighter at each step; the last is its score.

        Each step plans one more of its groups (those already planned first,
        then by fewest UAVs per target: the likeliest to rule the layout out);
        a group not planned yet counts every target of it as fully seen. Once
        all are planned the bound is the score without separation, and the
        last step the score with it (:meth:`placed`; keeping clear of other
        orbits can only cost, up to the search's own approximation).
        """
        order = sorted(
            lay.groups,
            key=lambda g: ((g[0], g[1], ()) not in self._plans, g[1] / len(g[0]), min(g[0])),
        )
        fractions = np.ones(len(self.targets))
        yield self.score(fractions, lay)
        for cluster, n in order:
            res = self.group(cluster, n)
            if isinstance(res, InfeasibleError):
                yield INFEASIBLE
                return
            fractions[sorted(cluster)] = res.fractions
            yield self.score(fractions, lay)
        yield self.value(lay)

    def first_error(self) -> InfeasibleError | None:
        """The first group plan that found no feasible orbit, if any."""
        return next((r for r in self._plans.values() if isinstance(r, InfeasibleError)), None)


def _orbit_key(orbit: Orbit) -> tuple[float, ...]:
    """An orbit as a cache key: centre, radius, altitude (µm) and phases (µrad)."""
    return tuple(
        np.round([*orbit.centre_xy, orbit.radius_m, orbit.altitude_m, *orbit.phases_rad], 6)
    )


def _split_orbits(planner: GroupPlanner) -> list[tuple[Cluster, Orbit, bool]]:
    """The ``split`` baseline's groups: cluster, centred orbit, feasible."""
    world, cfg = planner.world, planner.config
    out = []
    for cluster, n in split_layout(len(planner.targets), cfg.n_uavs).groups:
        anchor = planner.cluster(cluster).anchor_xy
        altitude = altitude_amsl(world, anchor, cfg.altitude_m, cfg.altitude_ref)
        orbit = Orbit.initial(anchor, cfg.radius_m, altitude, n, cfg.n_theta)
        prob = OrbitProblem(world, cfg, anchor, altitude, cfg.seed, planner.cache)
        out.append((cluster, orbit, bool(prob.feasible(anchor, cfg.radius_m, altitude)[0])))
    return out


def match_uavs(orbits: Sequence[Orbit], uav_xy: np.ndarray | None) -> list[tuple[int, ...]]:
    """The fleet's UAV numbers of each orbit's places: by distance to ``uav_xy``, or in order.

    With ``uav_xy`` (N, 2) (m) the UAVs take the places (each orbit's entry
    points, :meth:`Orbit.uav_positions` at 0) that minimise the total distance
    to them (the assignment problem, solved exactly).

    >>> a = Orbit.initial((0.0, 0.0), 100.0, 50.0, 1, 36)  # its place: (100, 0)
    >>> b = Orbit.initial((1000.0, 0.0), 100.0, 50.0, 1, 36)  # (1100, 0)
    >>> match_uavs([a, b], np.array([[1090.0, 0.0], [90.0, 0.0]]))
    [(1,), (0,)]
    >>> match_uavs([a, b], None)
    [(0,), (1,)]
    """
    sizes = [o.n_uavs for o in orbits]
    if uav_xy is None:
        edges = np.cumsum([0, *sizes])
        return [tuple(range(a, b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    entries = np.vstack([o.uav_positions(0.0)[:, :2] for o in orbits])
    cost = np.hypot(*(uav_xy[:, None, :] - entries[None, :, :]).transpose(2, 0, 1))
    uav, place = linear_sum_assignment(cost)
    of_place = np.empty(len(entries), dtype=int)
    of_place[place] = uav
    out, start = [], 0
    for size in sizes:
        out.append(tuple(int(u) for u in of_place[start : start + size]))
        start += size
    return out


def _lonlat(world: World, xy: np.ndarray) -> np.ndarray:
    """Degrees (M, 2) of World points (M, 2) (m)."""
    lon, lat = world.to_lonlat(xy[:, 0], xy[:, 1])
    return np.column_stack([np.asarray(lon, float), np.asarray(lat, float)])


def _check_uav_xy(uav_xy: ArrayLike | None, n_uavs: int) -> np.ndarray | None:
    if uav_xy is None:
        return None
    xy = np.asarray(uav_xy, dtype=float)
    if xy.shape != (n_uavs, 2) or not np.isfinite(xy).all():
        raise InputError(
            f"uav_xy: expected {n_uavs} finite (x, y) positions, got an array of shape {xy.shape}",
            params=("uav_xy",),
        )
    return xy


def plan_fleet(
    world: World,
    targets: Sequence[Target | ArrayLike],
    config: PlanConfig | None = None,
    *,
    objective: Objective = "mean",
    uav_xy: ArrayLike | None = None,
    warm_starts: Mapping[Cluster, ArrayLike] | None = None,
    separation_m: float = MIN_SEPARATION_M,
    load_s: float = 0.0,
    cache: OrbitCache | None = None,
) -> FleetPlan:
    """Assign ``config.n_uavs`` UAVs to the targets and plan each group's orbit.

    Parameters
    ----------
    world : World
        Buildings and terrain.
    targets : sequence of Target or (x, y)
        The targets (m, World CRS); bare positions are named ``"0"``, ``"1"``...
        A :class:`~geotrack.planner.targets.Target` may carry its own region
        samples (the closed loop's estimate) and a weight.
    config : PlanConfig, optional
        Planner parameters; ``n_uavs`` is the size of the fleet.
    objective : {"mean", "min"}
        The weighted mean or the minimum of the per-target fractions seen.
    uav_xy : array-like (n_uavs, 2), optional
        Where each UAV is (m): the UAVs then take the orbits' places nearest
        to them in total.
    warm_starts : mapping, optional
        Cluster (frozenset of target indices) -> a previous orbit centre (m),
        one more start of the global search of that cluster's orbit.
    separation_m : float
        Separation (m) between the orbits of different groups
        (:mod:`geotrack.planner.separation`).
    load_s : float
        Time (s) spent loading the World (``timing_s["load"]``).
    cache : OrbitCache, optional
        Evaluations to share (e.g. across replans in the same World).

    Returns
    -------
    FleetPlan
        The groups (targets, UAVs, orbit, per-target fractions, plan),
        the ``split`` baseline and the objective of both.

    Raises
    ------
    InputError
        Bad targets (:func:`~geotrack.planner.targets.check_targets`), an
        unknown objective, ``uav_xy`` of the wrong shape, a loiter shape other
        than the circle (``config.shape``), a plan over the memory budget.
    InfeasibleError
        No layout whose every group has a feasible orbit.

    Examples
    --------
    Two UAVs and two targets 50 m apart in the demo city (run from the repository's root):

    >>> import geotrack
    >>> world = geotrack.World.from_files("data/demo_city.geojson", "data/demo_dem.tif")
    >>> a = np.array(world.to_local(-119.05, 40.85))
    >>> config = geotrack.PlanConfig(n_uavs=2, n_ground=200, n_theta=36)
    >>> fleet = plan_fleet(world, [a, a + (50.0, 0.0)], config)
    >>> [(g.targets, g.uavs) for g in fleet.groups]  # one orbit watches both
    [((0, 1), (0, 1))]
    >>> bool(fleet.value >= fleet.split_value)
    True
    """
    t0 = time.perf_counter()
    config = PlanConfig() if config is None else config
    check_choice("objective", objective, OBJECTIVES)
    check_number("separation_m", separation_m, low=0.0, high=MAX_RADIUS_M)
    if config.shape != "circle":  # groups, separation, missions: circles
        raise InputError(
            f"shape {config.shape!r}: several targets are planned on circles; plan a loiter "
            "shape for one target",
            params=("shape",),
        )
    checked = check_targets(world, targets)
    k, n = len(checked), int(config.n_uavs)
    xy = _check_uav_xy(uav_xy, n)
    check_resources(config.replace(n_ground=int(config.n_ground) * k))  # the largest union
    planner = GroupPlanner(
        world, checked, config, objective, separation_m, cache or OrbitCache(world), warm_starts
    )
    allowed: Callable[[Cluster], bool] | None = planner.encircled
    if next(layouts(k, n, allowed), None) is None:
        allowed = None  # fewer UAVs than targets far apart: any cluster may share an orbit
    start = split_layout(k, n)
    method, rounds, n_layouts = "local", 0, 0
    needed = (
        group_plans(layouts(k, n, allowed), EXACT_GROUP_PLANS) if k <= EXACT_MAX_TARGETS else None
    )
    if needed is not None and len(needed) <= EXACT_GROUP_PLANS:
        method = "exact"
        candidates = list(layouts(k, n, allowed))
        best, _ = best_bounded(candidates, planner.bounds)
        n_layouts = len(candidates)
    else:
        best, rounds = local_search(start, planner.value, allowed)
    score, done = planner.placed(best)
    if score == INFEASIBLE:
        raise planner.first_error() or InfeasibleError("no layout has feasible orbits")

    baseline = _split_orbits(planner)
    numbers = match_uavs([res.plan.orbit for res in done], xy)
    split_numbers = match_uavs([o for _, o, _ in baseline], xy)
    groups = tuple(
        FleetGroup(
            targets=tuple(sorted(cluster)),
            uavs=uavs,
            orbit=res.plan.orbit,
            centre_lonlat=res.plan.centre_lonlat,
            anchor_xy=planner.cluster(cluster).anchor_xy,
            fractions=res.fractions,
            plan=res.plan,
            kept_clear=res.kept_clear,
        )
        for (cluster, _), res, uavs in zip(best.groups, done, numbers, strict=True)
    )
    split_centres = _lonlat(world, np.array([o.centre_xy for _, o, _ in baseline]))
    split = tuple(
        FleetGroup(
            targets=tuple(sorted(cluster)),
            uavs=uavs,
            orbit=orbit,
            centre_lonlat=split_centres[i],
            anchor_xy=orbit.centre_xy,
            fractions=seen_fractions(
                world,
                config.replace(n_uavs=orbit.n_uavs),
                planner.cluster(cluster),
                orbit,
                planner.cache,
            ),
            feasible=feasible,
        )
        for i, ((cluster, orbit, feasible), uavs) in enumerate(
            zip(baseline, split_numbers, strict=True)
        )
    )
    warnings = [
        f"group {i}: {w}" for i, res in enumerate(done) for w in res.plan.extra.get("warnings", [])
    ]
    return FleetPlan(
        config=config,
        crs=crs_label(world.crs),
        targets=checked,
        target_lonlat=_lonlat(world, np.array([t.xy for t in checked])),
        objective=objective,
        groups=groups,
        split=split,
        separation_m=float(separation_m),
        search={
            "method": method,
            "layouts": n_layouts or planner.n_layouts,
            "layouts_separated": planner.n_layouts,
            "group_plans": planner.n_group_plans,
            "exact_limit": EXACT_GROUP_PLANS,
            "rounds": rounds,
        },
        timing_s={"load": float(load_s), "plan": time.perf_counter() - t0},
        warnings=warnings,
    )
