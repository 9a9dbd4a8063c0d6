"""Blocked fractions and the cost of an orbit (eq. 11, 18-19, 23).

A line-of-sight model evaluates the segments from ``K`` UAV positions to the
``N`` target samples in one call and returns a :class:`LosEval`: which
segments are blocked and with what weight each sample counts at each
waypoint. Two models share that interface:

- :class:`ExactLos`: every segment is ray cast against the World (one batched
  Embree call). With Beer–Lambert foliage (``world.beer_lambert``) a segment
  is blocked with a probability, and every fraction and cost below is an
  expected value (foliage draws taken independent from ray to ray).
- :class:`ApproxLos`: the paper's roof-sample approximation, re-sampled per
  waypoint (``ñ_g`` ground and ``ñ_b`` roof samples).

*Blocked* means "not seen" by the one seen rule
(:meth:`geotrack.los.seen_rule.SeenRule.pairs`): ExactLos is that rule,
ApproxLos gives it the roof test's clear lines; both count a segment outside
the sensor's limits (slant range, elevation) or, under ``unknown="blocked"``,
leaving the coverage as blocked.

Costs (lengths in metres, like the paper's): with ``f_k`` the blocked
fraction at waypoint ``k`` of ``K`` on an orbit of radius ``r``,

- eq. 11: ``J = sum_k f_k * 2 pi r / K`` (one UAV);
- eq. 23 (paper, ``n`` UAVs at waypoint shifts ``s_i``):
  ``J = sum_k min_i f_{k + s_i} * 2 pi r / K``;
- joint (exact): a sample counts as seen when at least one UAV sees it,
  ``J = sum_k sum_j w_j prod_i B[k + s_i, j] * 2 pi r / K``.

Eq. 23 is an upper bound of the joint cost (a sample blocked for every UAV
is blocked for the best one, but the others may see samples the best one
misses); both are equal for one UAV. :class:`Eq23Cost` and :class:`JointCost`
evaluate them for batches of shifts and give each UAV's best response (every
shift at once), which is what the phase search of :mod:`geotrack.planner`
needs.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from geotrack.config import UnknownPolicy
from geotrack.los.samples import RoofSamples, TargetSamples
from geotrack.los.seen_rule import SeenRule
from geotrack.sensor import Sensor

if TYPE_CHECKING:
    from geotrack.world import World
    from geotrack.world.horizons import Horizons

#: Upper bound on the values gathered per chunk by the ``cost`` methods.
CHUNK = 5_000_000


@dataclass(frozen=True)
class LosEval:
    """Lines of sight from ``K`` UAV positions to ``N`` target samples.

    Attributes
    ----------
    blocked : ndarray (K, N) of bool, or of float in [0, 1]
        ``True`` where the segment UAV ``k`` → sample ``j`` is not seen:
        blocked, outside the sensor's limits, or unknown under the
        ``"blocked"`` policy; with Beer–Lambert foliage the probability that
        it is not seen.
    weights : ndarray (N,) or (K, N)
        Weight of sample ``j`` at waypoint ``k``; each row sums to 1. One row
        for all waypoints (exact) or one per waypoint (approximate: only the
        waypoint's ``ñ_g`` re-sampled points have weight).
    unknown : ndarray (K, N) of bool or None
        ``True`` where the segment's ground track leaves the World's coverage
        (:meth:`geotrack.world.World.unknown`), whatever the policy; None
        when not computed.
    """

    blocked: np.ndarray
    weights: np.ndarray
    unknown: np.ndarray | None = None

    @property
    def unknown_fraction(self) -> float:
        """Weighted fraction of the waypoint-sample pairs that are unknown (0..1)."""
        if self.unknown is None:
            return 0.0
        w = self.weights if self.weights.ndim == 2 else self.weights[None, :]
        return float((self.unknown * w).sum() / len(self.unknown))

    @property
    def fractions(self) -> np.ndarray:
        """Weighted blocked fraction at each waypoint, ``(K,)`` in [0, 1]."""
        if self.weights.ndim == 1:
            return np.einsum("kn,n->k", self.blocked, self.weights)
        return np.einsum("kn,kn->k", self.blocked, self.weights)


class LosModel(Protocol):
    """What the planner needs from a line-of-sight model."""

    samples: TargetSamples
    n_segments: int

    def evaluate(self, uav_xyz: np.ndarray) -> LosEval:
        """Lines of sight from ``uav_xyz`` (K, 3) (m) to every sample."""
        ...


class ExactLos:
    """Exact lines of sight by ray casting against the World: the seen rule's pairs.

    Parameters
    ----------
    world : World
        The obstacles, the foliage and the coverage (:class:`SeenRule`).
    samples : TargetSamples
        The plan's target samples.
    sensor : Sensor, optional
        Range and elevation limits: segments outside them count as blocked
        (default: :class:`Sensor()`, no range limit).
    unknown : {"blocked", "open"}
        Policy for segments leaving the World's coverage: not seen
        (``"blocked"``), or as ray cast (``"open"``).
    reach_m : float, optional
        For a model scored on many UAV positions (a search's): the longest horizontal
        distance (m) between a UAV and a sample that the samples' horizons
        (:class:`geotrack.world.horizons.Horizons`, built on the first evaluation)
        settle without a ray; the same values as without them, sooner. None (default):
        every segment is cast.
    """

    def __init__(
        self,
        world: World,
        samples: TargetSamples,
        sensor: Sensor | None = None,
        unknown: UnknownPolicy = "blocked",
        reach_m: float | None = None,
    ) -> None:
        self.rule = SeenRule(world, Sensor() if sensor is None else sensor, unknown)
        self.samples = samples
        self.n_segments = 0
        self._cache_key: tuple | None = None
        self.reach_m = reach_m
        self._horizons: Horizons | None = None

    @property
    def cache_key(self) -> tuple:
        """What its evaluations depend on besides the World and the UAV positions: the
        samples (a digest of their coordinates and weights), the sensor and the policy.

        Two models with equal keys give the same :class:`LosEval` for the same UAV
        positions in the same World, so plans may share their evaluations
        (:class:`geotrack.planner.problem.OrbitCache`).
        """
        if self._cache_key is None:
            digest = hashlib.blake2b(digest_size=16)
            for array in (self.samples.xyz, self.samples.weights):
                digest.update(np.ascontiguousarray(array, dtype=float).tobytes())
            self._cache_key = ("exact", digest.digest(), self.rule.sensor, self.rule.unknown)
        return self._cache_key

    def evaluate(self, uav_xyz: np.ndarray) -> LosEval:
        """One batched ray cast of all ``K x N`` segments (:meth:`SeenRule.pairs`).

        Parameters
        ----------
        uav_xyz : ndarray (K, 3)
            UAV positions (m, World CRS).

        Returns
        -------
        LosEval
            ``weights`` = the sample weights (N,); ``blocked`` float (the
            probability) with Beer–Lambert foliage, else bool; ``unknown``.
        """
        clear = None
        world = self.rule.scene
        if self.reach_m is not None and not world.beer_lambert:
            if self._horizons is None:
                from geotrack.world.horizons import Horizons  # Open3D: not for `plan --help`

                self._horizons = Horizons(world, self.samples.xyz, self.reach_m)
            clear = self._horizons.visibility(np.asarray(uav_xyz, dtype=float)).T
        sight = self.rule.pairs(uav_xyz, self.samples.xyz, clear)
        blocked = sight.not_seen
        self.n_segments += blocked.size
        return LosEval(blocked, self.samples.weights, sight.unknown)


class ApproxLos:
    """The paper's approximate line of sight from roof samples (eq. 15-19).

    For each waypoint ``u`` (K of them) a fresh subset of ``ñ_g`` target
    samples and ``ñ_b`` roof samples is drawn (without replacement). The
    segment from target sample ``g`` to ``u`` is **blocked** when some roof
    sample ``p`` of the waypoint's subset satisfies all of

    1. ``0 < t < 1``, where ``t`` is the parameter of the foot of ``p`` on the
       segment's ground projection, ``t = (p - g)·(u - g) / |u - g|²``
       (horizontal components only);
    2. the horizontal distance from ``p`` to that foot is below ``d_near``;
    3. the roof is above the segment there: ``p_z > g_z + t (u_z - g_z)``.

    ``d_near`` defaults to half the mean spacing of one waypoint's roof
    subset, ``0.5 * sqrt(A_roof / ñ_b)`` (``A_roof`` = the sampled roof
    area), so that a segment crossing a roof strip ``w`` metres wide passes
    within ``d_near`` of ``w / spacing`` roof samples on average. The
    approximation sees roofs only: terrain and walls below a roof's edge are
    not modelled (the paper's maps are flat boxes). Sensor limits and the
    coverage policy (with ``world``) as in :class:`ExactLos`.

    Parameters
    ----------
    samples : TargetSamples
        The plan's target samples ``N_g``.
    roofs : RoofSamples
        Roof samples ``N_b``.
    n_ground_sub, n_roof_sub : int
        ``ñ_g``, ``ñ_b`` (clipped to the available samples).
    rng : numpy.random.Generator
        Source of the per-waypoint re-sampling.
    d_near_m : float or None
        Near-segment distance (m); ``None`` for the default above.
    sensor : Sensor, optional
        Range and elevation limits (default: :class:`Sensor()`).
    world : World, optional
        Gives the unknown segments (``unknown_pairs``); without it none is.
    unknown : {"blocked", "open"}
        Policy for the unknown segments (:class:`ExactLos`).
    """

    def __init__(
        self,
        samples: TargetSamples,
        roofs: RoofSamples,
        n_ground_sub: int,
        n_roof_sub: int,
        rng: np.random.Generator,
        d_near_m: float | None = None,
        sensor: Sensor | None = None,
        world: World | None = None,
        unknown: UnknownPolicy = "blocked",
    ) -> None:
        self.samples = samples
        self.roofs = roofs
        self.n_ground_sub = min(int(n_ground_sub), len(samples.xyz))
        self.n_roof_sub = min(int(n_roof_sub), len(roofs.xyz))
        self.rng = rng
        if d_near_m is None:
            d_near_m = 0.5 * np.sqrt(roofs.area_m2 / max(self.n_roof_sub, 1))
        self.d_near_m = float(d_near_m)
        self.rule = SeenRule(world, Sensor() if sensor is None else sensor, unknown)
        self.n_segments = 0

    def evaluate(self, uav_xyz: np.ndarray) -> LosEval:
        """Approximate lines of sight, re-sampled at every waypoint.

        Parameters
        ----------
        uav_xyz : ndarray (K, 3)
            UAV positions (m).

        Returns
        -------
        LosEval
            ``blocked`` (K, N) is meaningful where ``weights`` (K, N) > 0,
            i.e. on each waypoint's ``ñ_g`` samples.
        """
        u = np.asarray(uav_xyz, dtype=float)
        k, n = len(u), len(self.samples.xyz)
        gi = _subsets(self.rng, k, n, self.n_ground_sub)
        g = self.samples.xyz[gi]  # (K, ng, 3)
        seg = u[:, None, :] - g  # (K, ng, 3)
        blocked = np.zeros((k, self.n_ground_sub), dtype=bool)
        if self.n_roof_sub:
            # float32 pair tests (K, ng, nb) by broadcasting (no BLAS: its
            # threads thrash on a shared machine), horizontal coordinates
            # relative to the samples' mean
            c = self.samples.xyz[:, :2].mean(axis=0)
            p = self.roofs.xyz[_subsets(self.rng, k, len(self.roofs.xyz), self.n_roof_sub)]
            pxy = (p[..., :2] - c).astype(np.float32)  # (K, nb, 2)
            gxy = (g[..., :2] - c).astype(np.float32)  # (K, ng, 2)
            d = seg[..., :2].astype(np.float32)  # (K, ng, 2)
            len2 = np.maximum(np.einsum("kgi,kgi->kg", d, d), 1e-6)[..., None]
            px, py = pxy[:, None, :, 0], pxy[:, None, :, 1]
            t = d[..., :1] * px + d[..., 1:] * py - np.einsum("kgi,kgi->kg", gxy, d)[..., None]
            t /= len2
            g2 = np.einsum("kgi,kgi->kg", gxy, gxy)[..., None]
            p2 = np.einsum("kbi,kbi->kb", pxy, pxy)[:, None, :]
            off2 = p2 + g2 - 2.0 * (gxy[..., :1] * px + gxy[..., 1:] * py) - t * t * len2
            gz = g[..., 2:].astype(np.float32)
            dz = seg[..., 2:].astype(np.float32)
            above = p[:, None, :, 2].astype(np.float32) > gz + t * dz
            hit = (t > 0.0) & (t < 1.0) & (off2 < np.float32(self.d_near_m**2)) & above
            blocked = hit.any(axis=2)
        clear = np.ones((k, n), dtype=bool)
        weights = np.zeros((k, n))
        rows = np.arange(k)[:, None]
        clear[rows, gi] = ~blocked
        w = self.samples.weights[gi]
        weights[rows, gi] = w / w.sum(axis=1, keepdims=True)
        sight = self.rule.pairs(u, self.samples.xyz, clear)
        self.n_segments += blocked.size
        return LosEval(sight.not_seen, weights, sight.unknown)


def _subsets(rng: np.random.Generator, k: int, n: int, m: int) -> np.ndarray:
    """``k`` independent subsets of ``m`` of ``range(n)`` without replacement, (k, m)."""
    if m >= n:
        return np.broadcast_to(np.arange(n), (k, n))
    return np.argpartition(rng.random((k, n)), m, axis=1)[:, :m]


def arc_length(radius_m: float, n_theta: int) -> float:
    """Orbit length per waypoint, ``2 pi r / K`` (m)."""
    return 2.0 * np.pi * radius_m / n_theta


def percent_change(initial: float, final: float) -> float:
    """Relative change (%) of a cost, ``100 (final - initial) / initial``; 0 when ``initial`` is 0.

    Parameters
    ----------
    initial, final : float
        The cost before and after (m; any unit).

    Returns
    -------
    float
        Negative for a cheaper (better) orbit; 0 for a zero initial cost (a
        perfect orbit cannot improve); NaN when ``initial`` is NaN.
    """
    return 100.0 * (final - initial) / initial if initial != 0 else 0.0


def orbit_cost(fractions: np.ndarray, radius_m: float) -> float:
    """Cost of eq. 11 (m): ``sum_k f_k * 2 pi r / K``.

    Parameters
    ----------
    fractions : ndarray (K,)
        Blocked fraction at each waypoint.
    radius_m : float
        Orbit radius ``r`` (m).

    Returns
    -------
    float
        Cost (m); ``2 pi r`` when everything is blocked, 0 when nothing is.
    """
    return float(np.sum(fractions) * arc_length(radius_m, len(fractions)))


def _rolled_index(k: int, shifts: np.ndarray) -> np.ndarray:
    """``(k + s) % K`` for each shift, shape ``shifts.shape + (K,)``."""
    return (np.asarray(shifts)[..., None] + np.arange(k)) % k


def _chunked(
    fn: Callable[[np.ndarray], np.ndarray], shifts: np.ndarray, per_uav: int
) -> np.ndarray:
    """``fn`` over row chunks of ``shifts`` (M, n), each gathering at most :data:`CHUNK` values."""
    shifts = np.atleast_2d(shifts)
    step = max(1, CHUNK // (shifts.shape[1] * per_uav))
    return np.concatenate([fn(shifts[i : i + step]) for i in range(0, len(shifts), step)])


def _all_shifts_index(k: int) -> np.ndarray:
    """``idx[k, s] = (k + s) % K`` for every waypoint and shift, (K, K)."""
    return (np.arange(k)[:, None] + np.arange(k)[None, :]) % k


class Eq23Cost:
    """The paper's n-UAV cost (eq. 23) of waypoint shifts, in waypoint units.

    ``cost(s) = sum_k min_i f[(k + s_i) % K]``; multiply by
    :func:`arc_length` for metres.

    Parameters
    ----------
    fractions : ndarray (K,)
        Blocked fraction of one UAV at each waypoint of the orbit.
    """

    def __init__(self, fractions: np.ndarray) -> None:
        self.f = np.asarray(fractions, dtype=float)
        self.k = len(self.f)

    def cost(self, shifts: np.ndarray) -> np.ndarray:
        """Cost of each row of ``shifts`` (M, n) (waypoint indices) → (M,), in chunks."""
        return _chunked(
            lambda s: self.f[_rolled_index(self.k, s)].min(axis=1).sum(axis=1), shifts, self.k
        )

    def response(self, shifts: np.ndarray, i: int) -> np.ndarray:
        """Cost for every value of ``shifts[i]`` (0..K-1), the others fixed → (K,)."""
        others = np.delete(np.asarray(shifts), i)
        g = self.f[_rolled_index(self.k, others)].min(axis=0)
        return np.minimum(g[:, None], self.f[_all_shifts_index(self.k)]).sum(axis=0)


def _all(blocked: np.ndarray, axis: int) -> np.ndarray:
    """Blocked for every UAV along ``axis``: ``all`` of booleans, the product of probabilities."""
    return np.asarray(blocked.all(axis=axis) if blocked.dtype == bool else blocked.prod(axis=axis))


class JointCost:
    """Joint n-UAV cost of waypoint shifts, in waypoint units.

    A sample is blocked at waypoint ``k`` when it is blocked for every UAV:
    ``cost(s) = sum_k sum_j w_j prod_i B[(k + s_i) % K, j]`` (with blocking
    probabilities, the expected cost: draws independent between UAVs).

    Parameters
    ----------
    blocked : ndarray (K, N) of bool or float
        Blocked segments of one UAV along the orbit (or their probabilities).
    weights : ndarray (N,)
        Sample weights (sum to 1).
    """

    def __init__(self, blocked: np.ndarray, weights: np.ndarray) -> None:
        self.b = np.asarray(blocked)
        if self.b.dtype != bool:
            self.b = self.b.astype(float)
        self.w = np.asarray(weights, dtype=float)
        self.k = len(self.b)
        # the same values as rfft(b) of the booleans (cast to float64 either way), sooner
        self._fb = np.fft.rfft(self.b.astype(float, copy=False), axis=0)

    def blocked_all(self, shifts: np.ndarray) -> np.ndarray:
        """Samples blocked for every UAV at each waypoint, (K, N), for one shift vector."""
        return _all(self.b[_rolled_index(self.k, shifts)], axis=0)

    def cost(self, shifts: np.ndarray) -> np.ndarray:
        """Cost of each row of ``shifts`` (M, n) → (M,), in chunks."""
        return _chunked(
            lambda s: np.einsum(
                "mn,n->m", _all(self.b[_rolled_index(self.k, s)], axis=1).sum(1), self.w
            ),
            shifts,
            self.b.size,
        )

    def response(self, shifts: np.ndarray, i: int) -> np.ndarray:
        """Cost for every value of ``shifts[i]``, the others fixed → (K,).

        With ``P`` the samples blocked for all other UAVs, ``cost(s) =
        sum_j w_j sum_k P[k, j] B[(k + s) % K, j]``: a circular
        cross-correlation along the orbit, summed over the samples, computed
        for every ``s`` at once with FFTs (exact to rounding, ~1e-12).
        """
        others = np.delete(np.asarray(shifts), i)
        fp = np.fft.rfft(self.blocked_all(others) * self.w, axis=0)
        return np.fft.irfft((np.conj(fp) * self._fb).sum(axis=1), n=self.k)
