"""The one seen rule: whether a UAV position sees a target, for pairs, segments and grids.

A line of sight from a UAV position to a target is **seen** when it is

1. *clear*: the segment meets no obstacle triangle (:meth:`World.blocked
   <geotrack.world.World.blocked>`); through Beer–Lambert foliage
   (:attr:`World.beer_lambert <geotrack.world.World.beer_lambert>`) it is
   clear with the foliage's transmittance (:meth:`World.seen_probability
   <geotrack.world.World.seen_probability>`), and *seen* is a probability;
2. *in view*: inside the sensor's limits (:meth:`geotrack.sensor.Sensor.in_view`:
   slant range, elevation, inclusive);
3. *known*, under the ``"blocked"`` policy: its ground track stays in the
   World's coverage (not :meth:`World.unknown <geotrack.world.World.unknown>`);
   under ``"open"`` an unknown line of sight counts as the ray cast finds it.

:class:`SeenRule` holds the three (World, sensor, policy) and answers in the
three shapes its callers need, with the same values for the same pair:

- **pairs**, ``K`` UAV positions x ``M`` targets (:meth:`SeenRule.pairs`): the
  planner's :class:`~geotrack.los.costs.ExactLos` and the ray maps; a model
  with its own obstacle test (:class:`~geotrack.los.costs.ApproxLos`' roof
  samples) passes its clear lines and the rule adds the limits. The rays go
  from the targets to the UAVs (occlusion is symmetric; a blocked ray ends at
  its first hit, usually near the ground).
- **segments** ``a[i] -> b[i]``, broadcast (:meth:`SeenRule.probability`,
  :meth:`SeenRule.seen`, which draws the outcome through foliage): the closed
  loop and its strategies (through :mod:`geotrack.los.sensing`). The rays go
  from ``a`` to ``b``.
- **grids**, one fixed set of targets (a map's cells) seen from one UAV
  position after another (:meth:`SeenRule.of` -> :class:`TargetSight`): the
  limits only, split into a part computed once (which targets are covered)
  and a part per position that is skipped when bounds settle it; the
  obstacles are the shadow maps' (:mod:`geotrack.maps._shadows`).

Examples
--------
A 60 m wall 40 m east of a target (x = 40-42 m, y = -50-50 m) and a sensor
that sees 120 m: from a UAV 100 m east and 100 m up the line passes the wall
at 41.5 m (hidden); one 50 m east and 100 m south passes beyond the wall's end
but is 150 m away (out of range); one 30 m east, short of the wall and 104 m
away, sees the target.

>>> import geopandas as gpd, numpy as np, shapely
>>> from geotrack.world import World
>>> wall = gpd.GeoDataFrame({"height_m": [60.0]}, crs="EPSG:32633",
...                         geometry=[shapely.box(500040, 4499950, 500042, 4500050)])
>>> world = World.from_geodataframe(wall, coverage=shapely.box(4e5, 4.4e6, 6e5, 4.6e6))
>>> target = np.array([[500000.0, 4500000.0, 1.5]])
>>> uavs = np.array([[500100.0, 4500000.0, 101.5], [500050.0, 4499900.0, 101.5],
...                  [500030.0, 4500000.0, 101.5]])
>>> rule = SeenRule(world, Sensor(max_range_m=120.0))
>>> rule.pairs(uavs, target).seen[:, 0].tolist()
[False, False, True]
>>> rule.seen(uavs, target).tolist()
[False, False, True]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from geotrack.config import UnknownPolicy
from geotrack.sensor import Sensor, TargetBounds

if TYPE_CHECKING:
    from geotrack.world import World


@dataclass(frozen=True)
class PairSight:
    """The seen rule for ``K`` UAV positions x ``M`` targets (:meth:`SeenRule.pairs`).

    Attributes
    ----------
    seen : ndarray (K, M) of bool, or of float in [0, 1]
        Whether UAV position ``k`` sees target ``m``; with Beer–Lambert
        foliage the probability that it does.
    unknown : ndarray (K, M) of bool or None
        Whether the pair's ground track leaves the World's coverage, whatever
        the policy; None for a rule without a World.
    """

    seen: NDArray
    unknown: NDArray[np.bool_] | None

    @property
    def not_seen(self) -> NDArray:
        """``~seen`` (bool), or ``1 - seen`` (probabilities): what the LOS models call blocked."""
        return ~self.seen if self.seen.dtype == bool else 1.0 - self.seen


@dataclass(frozen=True)
class SeenRule:
    """The World, the sensor and the coverage policy: whether a line of sight is seen.

    Parameters
    ----------
    world : World or None
        The obstacles, the foliage and the coverage. None only for
        :meth:`pairs` with the caller's own ``clear`` lines: then every line
        is known.
    sensor : Sensor
        Range and elevation limits (default :class:`Sensor()`, no range limit).
    unknown : {"blocked", "open"}
        A line of sight leaving the coverage is not seen (``"blocked"``) or
        taken as the ray cast finds it (``"open"``).
    """

    world: World | None
    sensor: Sensor = Sensor()
    unknown: UnknownPolicy = "blocked"

    @property
    def scene(self) -> World:
        """The World; a ``ValueError`` for a rule made without one."""
        if self.world is None:
            raise ValueError("this seen rule has no World: it takes the clear lines of sight")
        return self.world

    # ------------------------------------------------------------------ pairs
    def pairs(
        self, uav_xyz: ArrayLike, targets_xyz: ArrayLike, clear: NDArray | None = None
    ) -> PairSight:
        """The rule for every UAV position and target.

        Parameters
        ----------
        uav_xyz : array_like (K, 3)
            UAV positions (m, World CRS; z AMSL).
        targets_xyz : array_like (M, 3)
            Target positions (m).
        clear : ndarray (K, M) of bool or float, optional
            The lines of sight clear of obstacles (or their probabilities), for a
            model with its own obstacle test; default: the World's ray cast
            (:meth:`World.visibility`, or :meth:`World.visibility_probability`
            with Beer–Lambert foliage; one batched Embree call).

        Returns
        -------
        PairSight
            ``seen`` C-contiguous, bool (float with foliage or a float ``clear``),
            False (0) outside the sensor's limits and, under ``"blocked"``,
            where unknown.
        """
        uav = np.asarray(uav_xyz, dtype=float).reshape(-1, 3)
        targets = np.asarray(targets_xyz, dtype=float).reshape(-1, 3)
        if clear is not None:
            seen = np.array(clear, order="C")
        elif self.scene.beer_lambert:
            seen = np.ascontiguousarray(self.scene.visibility_probability(targets, uav).T)
        else:
            seen = np.ascontiguousarray(self.scene.visibility(targets, uav).T)
        unknown = None
        if self.world is not None:
            unknown = self.world.unknown_pairs(uav, targets)
            if self.unknown == "blocked":
                seen[unknown] = False
        if not self.sensor.all_in_view(uav, targets):
            seen[~self.sensor.in_view_pairs(uav, targets)] = False
        return PairSight(seen, unknown)

    # ------------------------------------------------------------------ segments
    def probability(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        """Probability that each ``a`` sees each ``b`` (broadcast), in one Embree call.

        Parameters
        ----------
        a : array_like (..., 3)
            UAV positions (m, World CRS; z AMSL).
        b : array_like (..., 3)
            Target positions (m), broadcast against ``a``.

        Returns
        -------
        ndarray of float64, the broadcast shape without its last axis
            0 outside the sensor's limits, where unknown (under ``"blocked"``)
            or blocked (:meth:`World.blocked`); the foliage's transmittance
            with Beer–Lambert foliage; else 1.
        """
        a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
        shape = a.shape[:-1]
        a, b = a.reshape(-1, 3), b.reshape(-1, 3)
        clear = self.scene.seen_probability(a, b)  # 0 / 1 without Beer–Lambert foliage
        ok = self.sensor.in_view(a, b)
        if self.unknown == "blocked":
            ok &= ~self.scene.unknown(a, b)
        return np.where(ok, clear, 0.0).reshape(shape)

    def seen(
        self, a: ArrayLike, b: ArrayLike, rng: np.random.Generator | None = None
    ) -> NDArray[np.bool_]:
        """Whether each ``a`` sees each ``b`` (broadcast, as :meth:`probability`).

        Parameters
        ----------
        a, b : array_like (..., 3)
            As :meth:`probability`.
        rng : numpy.random.Generator, optional
            Draws the outcomes through Beer–Lambert foliage (one uniform number
            per line of sight, in C order); needed with such foliage.

        Returns
        -------
        ndarray of bool, the broadcast shape without its last axis
            :meth:`probability` > 0; with foliage, drawn with that probability.

        Raises
        ------
        ValueError
            Beer–Lambert foliage and no ``rng``.
        """
        draws = self.scene.beer_lambert
        if draws and rng is None:
            raise ValueError("seen: Beer-Lambert foliage needs an rng for its draws")
        p = self.probability(a, b)
        return rng.random(p.shape) < p if draws and rng is not None else p > 0.0

    # ------------------------------------------------------------------ grids
    def of(self, targets: NDArray[np.float64]) -> TargetSight:
        """The grid form: the limits for the targets ``targets`` ((M, 3), m, World CRS)."""
        return TargetSight(self, np.asarray(targets, dtype=np.float64))


class TargetSight:
    """The limits of :class:`SeenRule` (sensor, coverage) for one set of targets.

    Parameters
    ----------
    rule : SeenRule
    targets : ndarray (M, 3)
        Target positions (m, World CRS).

    Attributes
    ----------
    known : ndarray of bool (M,)
        Targets that some UAV position may see: under ``"blocked"``, those in
        the coverage (a target outside it is never seen); all of them under
        ``"open"``.
    targets : ndarray (K, 3)
        The known targets, the ones :meth:`at` answers for.
    """

    def __init__(self, rule: SeenRule, targets: NDArray[np.float64]) -> None:
        self.rule = rule
        if rule.unknown == "blocked":
            self.known = rule.scene.covered(targets[:, 0], targets[:, 1])
        else:
            self.known = np.ones(len(targets), dtype=bool)
        kept = targets if self.known.all() else targets[self.known]
        self.targets = np.ascontiguousarray(kept)
        self._bounds = TargetBounds.of(self.targets) if len(self.targets) else None

    def coverage_at(self, uav: NDArray[np.float64]) -> NDArray[np.bool_] | None:
        """The coverage half of :meth:`at`: which known targets' segments to ``uav`` ((3,), m)
        stay in the coverage; None when all of them (always under ``"open"``)."""
        if self.rule.unknown != "blocked":
            return None
        out = self.rule.scene.unknown_from(uav, self.targets)
        return None if out is None else ~out

    def surely_in_view(self, uav: NDArray[np.float64]) -> bool:
        """Whether the bounds of the targets put every one in the sensor's view from ``uav``
        ((3,), m; :meth:`~geotrack.sensor.Sensor.all_in_view_within`): True only when sure."""
        if self._bounds is None:
            return True  # no target
        return self.rule.sensor.all_in_view_within(*self._bounds.offsets(uav))

    def at(self, uav: NDArray[np.float64]) -> NDArray[np.bool_] | None:
        """Which known targets the UAV position ``uav`` ((3,), m) may see; None when all of them.

        Returns
        -------
        ndarray of bool (K,) or None
            False where the pair is not seen whatever the obstacles: equal to
            :meth:`SeenRule.pairs` of ``uav`` and the known targets with every
            line clear.
        """
        ok = self.coverage_at(uav)
        if ok is not None and not ok.any():
            return ok
        if not self.surely_in_view(uav):
            view = self.rule.sensor.in_view(uav[None, :], self.targets)
            ok = view if ok is None else ok & view
        return ok
