"""The targets of a several-target plan: :class:`Target`, their checks, regions and clusters.

Each target has its own region ``S_tgt`` (eq. 1): the samples
:func:`geotrack.los.samples.sample_target` draws around it (the very draw of
:func:`geotrack.planner.plan` for that target alone), or samples given with it
(the closed loop's motion-aware region). A *cluster* is a set of targets one
orbit watches together; its region is the union of theirs, each target
weighted by its ``weight`` (:func:`union_samples`), and its orbit is planned
around its *anchor*, the centre of the smallest circle enclosing its targets
(:func:`cluster_anchor`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely
from numpy.typing import ArrayLike

from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.los.samples import TargetSamples, sample_target
from geotrack.planner.checks import check_target
from geotrack.world.open_ground import open_ground_near

if TYPE_CHECKING:
    from geotrack.world import World

#: Two targets closer than this (m) are the same target given twice.
SAME_TARGET_M = 1.0


@dataclass(frozen=True)
class Target:
    """One target of a several-target plan.

    Attributes
    ----------
    id : str
        Its name (``plan.json`` ``targets[].id``), unique within a plan.
    xy : ndarray (2,)
        Last known position (m, World CRS).
    weight : float
        Its weight in the fleet's objective (> 0; default 1).
    samples : TargetSamples or None
        Its region's samples; None: drawn around ``xy`` by the plan's
        ``target_model`` (:func:`target_samples`).
    """

    id: str
    xy: np.ndarray
    weight: float = 1.0
    samples: TargetSamples | None = None

    @classmethod
    def at(cls, id: str, xy: ArrayLike, weight: float = 1.0) -> Target:
        """A target at ``xy`` (m; any pair of numbers) with a weight."""
        return cls(str(id), np.asarray(xy, dtype=float), float(weight))


def as_targets(targets: Sequence[Target | ArrayLike]) -> tuple[Target, ...]:
    """Targets, or bare positions ``(x, y)`` named ``"0"``, ``"1"``... in order.

    >>> [t.id for t in as_targets([(0.0, 0.0), Target("b", np.array([5.0, 0.0]))])]
    ['0', 'b']
    """
    return tuple(
        t if isinstance(t, Target) else Target(str(i), np.asarray(t, dtype=float))
        for i, t in enumerate(targets)
    )


def check_targets(world: World, targets: Sequence[Target | ArrayLike]) -> tuple[Target, ...]:
    """The targets, checked: on the map, off buildings, named once, given once.

    Parameters
    ----------
    world : World
        The map.
    targets : sequence of Target or (x, y)
        At least one; bare positions are named by their index.

    Returns
    -------
    tuple of Target
        With ``xy`` as float64 (2,).

    Raises
    ------
    InputError
        No target; a weight not finite and positive; a target outside the
        map, the DEM or inside a building
        (:func:`~geotrack.planner.checks.check_target`); two targets less
        than :data:`SAME_TARGET_M` apart (the same target given twice); an
        id given twice.
    """
    given = as_targets(targets)
    if not given:
        raise InputError("targets: none given", params=("targets",))
    checked = []
    for t in given:
        if not (np.isfinite(t.weight) and t.weight > 0):
            raise InputError(
                f"targets: target {t.id!r} has weight {t.weight!r}; weights are positive numbers",
                params=("targets",),
            )
        xy = check_target(world, t.xy, label=f"target {t.id!r}" if len(given) > 1 else None)
        checked.append(Target(t.id, xy, float(t.weight), t.samples))
    xy = np.array([t.xy for t in checked])
    gap = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    i, j = np.nonzero(np.triu(gap < SAME_TARGET_M, k=1))
    if len(i):
        a, b = checked[int(i[0])], checked[int(j[0])]
        raise InputError(
            f"targets: {a.id!r} and {b.id!r} are the same target given twice "
            f"({gap[i[0], j[0]]:.2f} m apart, less than {SAME_TARGET_M:g} m)",
            params=("targets",),
        )
    ids = [t.id for t in checked]
    twice = next((i for k, i in enumerate(ids) if i in ids[:k]), None)
    if twice is not None:
        raise InputError(f"targets: id {twice!r} is given twice", params=("targets",))
    return tuple(checked)


def target_samples(world: World, target: Target, config: PlanConfig) -> TargetSamples:
    """A target's region samples: its own, or the draw :func:`geotrack.planner.plan` makes.

    The draw is :func:`~geotrack.los.samples.sample_target` from
    ``default_rng(config.seed)``, the first draw of ``plan(world, target.xy,
    config)``: a target alone in its group is planned on exactly the samples of
    its single-target plan.
    """
    if target.samples is not None:
        return target.samples
    return sample_target(world, target.xy, config, np.random.default_rng(config.seed))


def union_samples(
    regions: Sequence[TargetSamples], weights: ArrayLike, seed: int
) -> tuple[TargetSamples, np.ndarray]:
    """The samples of a cluster: its targets' regions together, each weighted per target.

    Sample ``j`` of target ``t`` weighs ``w_t / sum(w) * p_j`` (``p_j`` its
    weight in its own region), so the joint visibility of the union is the
    weighted mean of the targets' visibilities. The samples are shuffled
    (seeded by ``seed``): the global method's coarse stage scores a prefix of
    them, which must draw from every target.

    Parameters
    ----------
    regions : sequence of TargetSamples
        One region per target of the cluster.
    weights : sequence of float
        The targets' weights (> 0).
    seed : int
        Seed of the shuffle.

    Returns
    -------
    samples : TargetSamples
        The union (weights sum to 1).
    owner : ndarray (N,) of int
        Position in ``regions`` of the target each sample belongs to.
    """
    if len(regions) == 1:
        return regions[0], np.zeros(len(regions[0].xyz), dtype=int)
    share = np.asarray(weights, dtype=float) / float(np.sum(weights))
    xyz = np.concatenate([r.xyz for r in regions])
    w = np.concatenate(
        [s * r.weights / r.weights.sum() for s, r in zip(share, regions, strict=True)]
    )
    owner = np.concatenate([np.full(len(r.xyz), i) for i, r in enumerate(regions)])
    order = np.random.default_rng((seed, 4)).permutation(len(xyz))
    models = {r.model for r in regions}
    model = models.pop() if len(models) == 1 else "union"
    return TargetSamples(xyz[order], w[order] / w.sum(), model), owner[order]


def enclosing_circle(points: ArrayLike) -> tuple[np.ndarray, float]:
    """Centre (2,) and radius (m) of the smallest circle enclosing ``points`` (M, 2).

    >>> c, r = enclosing_circle([(0.0, 0.0), (50.0, 0.0)])
    >>> c.round(6).tolist(), round(r, 6)
    ([25.0, 0.0], 25.0)
    """
    xy = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(xy) == 1:
        return xy[0].copy(), 0.0
    hull = shapely.multipoints(xy)
    centre = shapely.get_coordinates(shapely.centroid(shapely.minimum_bounding_circle(hull)))[0]
    if len(xy) == 2:  # exact: the midpoint
        centre = xy.mean(axis=0)
    return centre, float(np.hypot(*(xy - centre).T).max())


def cluster_anchor(world: World, points: ArrayLike, config: PlanConfig) -> np.ndarray:
    """Where a cluster's orbit is planned around (m): its enclosing circle's centre.

    The centre of the smallest circle enclosing the targets
    (:func:`enclosing_circle`), or, when that point is in a building or off
    the known map, the open ground nearest to it
    (:func:`geotrack.world.open_ground.open_ground_near`): the planner's
    initial orbit is centred there, and its search disc too.
    """
    centre, _ = enclosing_circle(points)
    known = config.unknown == "open" or bool(world.covered(*centre))
    try:
        if known:
            return check_target(world, centre)  # where a target could stand: a fine anchor
    except InputError:
        pass
    return open_ground_near(world, centre, in_coverage=config.unknown == "blocked")
