"""What hides a target from a UAV besides the obstacles, split by what it depends on.

A pair (UAV position, target) is not seen, whatever the line of sight, when
it is outside the sensor's limits (:meth:`geotrack.sensor.Sensor.in_view`)
or, under the ``"blocked"`` policy, when its ground track leaves the World's
coverage (:meth:`geotrack.world.World.unknown_pairs`). A map asks this for
every cell at every UAV position; :class:`TargetSight` answers it with the
same values as those two tests, from a part computed once per set of
targets (which targets stand in the coverage) and a part per UAV position
that is skipped when bounds settle it (every target in the sensor's view,
no coverage boundary near the lines of sight).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from geotrack.config import UnknownPolicy
from geotrack.sensor import Sensor

if TYPE_CHECKING:
    from geotrack.world import World


@dataclass(frozen=True)
class SeenRule:
    """The sensor's limits and the coverage policy of a map.

    Parameters
    ----------
    world : World
        Gives the coverage.
    sensor : Sensor
        Range and elevation limits.
    unknown : {"blocked", "open"}
        A line of sight leaving the coverage is not seen (``"blocked"``) or
        taken as the ray cast finds it (``"open"``: nothing to reject).
    """

    world: World
    sensor: Sensor
    unknown: UnknownPolicy

    def of(self, targets: NDArray[np.float64]) -> TargetSight:
        """The rule for the targets ``targets`` ((M, 3), m, World CRS)."""
        return TargetSight(self, np.asarray(targets, dtype=np.float64))


class TargetSight:
    """:class:`SeenRule` for one set of targets.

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
            self.known = rule.world.covered(targets[:, 0], targets[:, 1])
        else:
            self.known = np.ones(len(targets), dtype=bool)
        kept = targets if self.known.all() else targets[self.known]
        self.targets = np.ascontiguousarray(kept)
        # bounds of the targets for Sensor.all_in_view_within: the centre of their box, their
        # largest horizontal distance to it (m), their lowest and highest z (m); one column
        # at a time (numpy's reductions across the short rows of (K, 3) are slow)
        x, y, z = (self.targets[:, i] if len(self.targets) else np.zeros(1) for i in range(3))
        self._centre = ((x.min() + x.max()) / 2.0, (y.min() + y.max()) / 2.0)
        dx, dy = x - self._centre[0], y - self._centre[1]
        self._spread = float(np.sqrt((dx * dx + dy * dy).max()))
        self._z = float(z.min()), float(z.max())

    def coverage_at(self, uav: NDArray[np.float64]) -> NDArray[np.bool_] | None:
        """The coverage half of :meth:`at`: which known targets' segments to ``uav`` ((3,), m)
        stay in the coverage; None when all of them (always under ``"open"``)."""
        if self.rule.unknown != "blocked":
            return None
        out = self.rule.world.unknown_from(uav, self.targets)
        return None if out is None else ~out

    def surely_in_view(self, uav: NDArray[np.float64]) -> bool:
        """Whether the bounds of the targets put every one in the sensor's view from ``uav``
        ((3,), m; :meth:`~geotrack.sensor.Sensor.all_in_view_within`): True only when sure."""
        du = math.hypot(uav[0] - self._centre[0], uav[1] - self._centre[1])
        return self.rule.sensor.all_in_view_within(
            max(du - self._spread, 0.0), du + self._spread, uav[2] - self._z[1], uav[2] - self._z[0]
        )  # fmt: skip

    def at(self, uav: NDArray[np.float64]) -> NDArray[np.bool_] | None:
        """Which known targets the UAV position ``uav`` ((3,), m) may see; None when all of them.

        Returns
        -------
        ndarray of bool (K,) or None
            False where the pair is not seen whatever the obstacles: equal to
            ``sensor.in_view(uav, t) & ~world.unknown_pairs(uav, t)`` (the
            second term under ``"blocked"`` only) for the known targets ``t``.
        """
        ok = self.coverage_at(uav)
        if ok is not None and not ok.any():
            return ok
        if not self.surely_in_view(uav):
            view = self.rule.sensor.in_view(uav[None, :], self.targets)
            ok = view if ok is None else ok & view
        return ok
