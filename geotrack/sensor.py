"""The sensor model: which clear lines of sight the camera can use.

A line of sight from a UAV to a target is **seen** when it is clear of every
obstacle (:meth:`geotrack.world.World.blocked`) **and** inside the sensor's
limits (:meth:`Sensor.in_view`):

- slant range: the 3-D distance UAV -> target is at most ``max_range_m``
  (``None``: unlimited, what ``Sensor()`` has; no real camera sees forever,
  so geotrack's default camera, :data:`DEFAULT_SENSOR`, sees
  :data:`DEFAULT_RANGE_M` = 400 m);
- elevation: the angle of the UAV above the horizontal, seen from the
  target, ``atan2(dz, horizontal distance)`` in degrees, is within
  ``[min_elevation_deg, max_elevation_deg]``. Both limits are **inclusive**
  (a UAV exactly at a limit is in view; compared within
  :data:`ANGLE_TOL_DEG`). ``min_elevation_deg`` is a grazing-angle limit
  (a line of sight lower than that is lost in clutter); ``max_elevation_deg
  < 90`` is a gimbal that cannot look straight down (a UAV right above the
  target, elevation 90°, is then out of view).

:meth:`Sensor.in_view` is the one vectorised test: the planner's
line-of-sight models (:mod:`geotrack.los.costs`), the plan figures, the
visibility maps and the closed loop all apply it, so every figure respects
the same sensor.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from geotrack.errors import InputError
from geotrack.limits import MAX_SENSOR_RANGE_M, check_number

#: Tolerance (degrees) of the elevation limits (inclusive limits, float rounding).
ANGLE_TOL_DEG = 1e-9

#: Relative margin of the range bounds (:meth:`Sensor.all_in_view_within`,
#: :func:`all_in_range`, :func:`all_out_of_range`) over the rounding of each
#: pair's own test: a pair within it of the limit is not sure either way.
RANGE_MARGIN = 1e-9


@dataclass(frozen=True)
class Sensor:
    """Range and elevation limits of the camera (see the module docstring).

    Parameters
    ----------
    max_range_m : float or None
        Largest slant range (m) at which the target is seen; ``None`` for
        no limit (the default of this class; geotrack's default camera,
        :data:`DEFAULT_SENSOR`, has 400 m).
    min_elevation_deg : float
        Lowest elevation (degrees above the horizontal) of the UAV seen from
        the target; 0 by default (any UAV above the target's horizon).
    max_elevation_deg : float
        Highest elevation (degrees); 90 by default (straight down allowed).

    Raises
    ------
    InputError
        A range that is not a positive number, or elevation limits outside
        ``-90 <= min <= max <= 90``.

    Examples
    --------
    >>> s = Sensor(max_range_m=250.0)
    >>> s.in_view([[0.0, 0.0, 300.0], [0.0, 0.0, 200.0]], [[0.0, 0.0, 0.0]]).tolist()
    [False, True]
    """

    max_range_m: float | None = None
    min_elevation_deg: float = 0.0
    max_elevation_deg: float = 90.0

    def __post_init__(self) -> None:
        check_number(
            "max_range_m", self.max_range_m, low=0.0, high=MAX_SENSOR_RANGE_M, low_open=True,
            optional=True,
        )  # fmt: skip
        lo, hi = self.min_elevation_deg, self.max_elevation_deg
        if not all(isinstance(v, numbers.Real) and math.isfinite(v) for v in (lo, hi)):
            raise InputError(f"elevation limits must be numbers (degrees), got {lo!r}, {hi!r}")
        if not -90.0 <= lo <= hi <= 90.0:
            raise InputError(
                "elevation limits must satisfy -90 <= min_elevation_deg <= "
                f"max_elevation_deg <= 90, got {lo:g}, {hi:g}",
                params=("min_elevation_deg", "max_elevation_deg"),
            )

    @property
    def limits_elevation(self) -> bool:
        """Whether the elevation limits differ from ``[0, 90]`` (above the target's horizon)."""
        return self.min_elevation_deg != 0.0 or self.max_elevation_deg != 90.0

    @property
    def range_squared(self) -> float:
        """``max_range_m`` squared (m²), -1 for an unlimited range: the limit the compiled
        test :func:`in_range_pair` takes."""
        return -1.0 if self.max_range_m is None else float(self.max_range_m**2)

    def in_view(self, uav_xyz: ArrayLike, target_xyz: ArrayLike) -> NDArray[np.bool_]:
        """Whether each UAV -> target pair is inside the range and elevation limits.

        Parameters
        ----------
        uav_xyz : array_like of float, shape (..., 3)
            UAV positions (m, any metric frame; z up).
        target_xyz : array_like of float, shape (..., 3)
            Target positions (m), broadcast against ``uav_xyz``.

        Returns
        -------
        ndarray of bool, the broadcast shape without the last axis
            True where the slant range is ``<= max_range_m`` and the
            elevation of the UAV seen from the target is within
            ``[min_elevation_deg, max_elevation_deg]`` (inclusive). Obstacles
            are not considered: combine with a clear line of sight.
        """
        u = np.asarray(uav_xyz, dtype=float)
        t = np.asarray(target_xyz, dtype=float)
        if u.size == 3 and t.ndim == 2 and not self.limits_elevation:  # one UAV, many targets
            shape = np.broadcast_shapes(u.shape[:-1], t.shape[:-1])
            ok = np.empty(len(t), dtype=bool)
            ux, uy, uz = u.ravel().tolist()
            _in_range_from(ux, uy, uz, np.ascontiguousarray(t), self.range_squared, ok)
            return ok.reshape(shape)
        dz = u[..., 2] - t[..., 2]
        if self.max_range_m is None and not self.limits_elevation:
            return np.asarray(dz >= 0.0)  # elevation in [0, 90]: not below the horizon
        dx = u[..., 0] - t[..., 0]
        dy = u[..., 1] - t[..., 1]
        h2 = dx * dx + dy * dy
        if self.max_range_m is None:
            ok = np.ones(dz.shape, dtype=bool)
        else:
            ok = np.asarray(h2 + dz * dz <= self.max_range_m**2)
        if self.limits_elevation:
            elevation = np.degrees(np.arctan2(dz, np.sqrt(h2)))
            ok &= elevation >= self.min_elevation_deg - ANGLE_TOL_DEG
            ok &= elevation <= self.max_elevation_deg + ANGLE_TOL_DEG
        else:
            ok &= dz >= 0.0
        return ok

    def in_view_pairs(self, uav_xyz: ArrayLike, targets_xyz: ArrayLike) -> NDArray[np.bool_]:
        """:meth:`in_view` of every UAV position (K, 3) and target (N, 3) (m), (K, N):
        compiled, one pass without temporaries, when there are no elevation limits.

        >>> s = Sensor(max_range_m=100.0)
        >>> s.in_view_pairs([[0, 0, 50], [0, 0, -1]], [[0, 0, 0], [90, 0, 0]]).tolist()
        [[True, False], [False, False]]
        """
        u = np.ascontiguousarray(uav_xyz, dtype=float).reshape(-1, 3)
        t = np.ascontiguousarray(targets_xyz, dtype=float).reshape(-1, 3)
        if self.limits_elevation:
            return self.in_view(u[:, None, :], t[None])
        ok = np.empty((len(u), len(t)), dtype=bool)
        _in_range_grid(u, t, self.range_squared, ok)
        return ok

    def all_in_view(self, uav_xyz: ArrayLike, targets_xyz: ArrayLike) -> bool:
        """Whether every pair of ``uav_xyz`` (K, 3) and ``targets_xyz`` (N, 3) is in view,
        from bounds (no per-pair work): True only when it is sure.

        The horizontal distance of every pair lies within ``|u - c| -+ r`` (``c``
        the centre of the targets' bounding box, ``r`` their largest distance to
        it), the height difference within the extremes of the z's; the slant
        range and the elevation ``atan2(dz, h)`` (monotone in ``dz`` and ``h``)
        are bounded over that box. The planner's evaluations skip
        :meth:`in_view` when this holds (most orbits are well within range).

        Parameters
        ----------
        uav_xyz : array_like (K, 3)
            UAV positions (m).
        targets_xyz : array_like (N, 3)
            Target positions (m).

        Returns
        -------
        bool
        """
        u = np.asarray(uav_xyz, dtype=float).reshape(-1, 3)
        t = np.asarray(targets_xyz, dtype=float).reshape(-1, 3)
        if not len(u) or not len(t):
            return True
        return self.all_in_view_within(*TargetBounds.of(t).offsets(u))

    def all_in_view_within(self, h_min: float, h_max: float, dz_min: float, dz_max: float) -> bool:
        """Whether every pair whose horizontal distance is in ``[h_min, h_max]`` and height
        difference (UAV minus target) in ``[dz_min, dz_max]`` (m) is in view: the bound
        behind :meth:`all_in_view`, for callers that know those ranges. A pair within a
        relative :data:`RANGE_MARGIN` of the range limit is not sure (its own test may round
        either way)."""
        if self.max_range_m is not None:
            if (h_max**2 + max(dz_min**2, dz_max**2)) * (1.0 + RANGE_MARGIN) > self.max_range_m**2:
                return False
        low = math.degrees(math.atan2(dz_min, h_max if dz_min >= 0 else h_min))
        high = math.degrees(math.atan2(dz_max, h_min if dz_max >= 0 else h_max))
        return low >= self.min_elevation_deg and high <= self.max_elevation_deg

    def to_dict(self) -> dict:
        """JSON-ready limits (``plan.json`` / ``metrics.json`` ``sensor``)."""
        return asdict(self)

    def describe(self) -> str:
        """One line for people, e.g. ``"range 400 m, elevation 0-90°"``."""
        rng = "unlimited range" if self.max_range_m is None else f"range {self.max_range_m:g} m"
        return f"{rng}, elevation {self.min_elevation_deg:g}-{self.max_elevation_deg:g}°"


@dataclass(frozen=True)
class TargetBounds:
    """Where a set of targets lies, for :meth:`Sensor.all_in_view_within`.

    Attributes
    ----------
    centre_xy : (float, float)
        Centre of the targets' bounding box (m).
    spread_m : float
        Largest horizontal distance (m) of a target to that centre.
    z_min, z_max : float
        Lowest and highest target (m).
    """

    centre_xy: tuple[float, float]
    spread_m: float
    z_min: float
    z_max: float

    @classmethod
    def of(cls, targets_xyz: ArrayLike) -> TargetBounds:
        """The bounds of ``targets_xyz`` ((N, 3), m, N >= 1)."""
        t = np.asarray(targets_xyz, dtype=float).reshape(-1, 3)
        # one column at a time: numpy's reductions across the short rows of (N, 3) are slow
        x, y, z = t[:, 0], t[:, 1], t[:, 2]
        cx, cy = (x.min() + x.max()) / 2.0, (y.min() + y.max()) / 2.0
        dx, dy = x - cx, y - cy
        spread = float(np.sqrt((dx * dx + dy * dy).max()))
        return cls((float(cx), float(cy)), spread, float(z.min()), float(z.max()))

    def offsets(self, uav_xyz: ArrayLike) -> tuple[float, float, float, float]:
        """Bounds ``(h_min, h_max, dz_min, dz_max)`` (m) of the horizontal distance and the
        height difference (UAV minus target) of every pair of a position of ``uav_xyz``
        ((K, 3) or (3,), m, K >= 1) and a target within these bounds (the triangle
        inequality through the centre)."""
        u = np.asarray(uav_xyz, dtype=float).reshape(-1, 3)
        du = np.hypot(u[:, 0] - self.centre_xy[0], u[:, 1] - self.centre_xy[1])
        h_min = max(float(du.min()) - self.spread_m, 0.0)
        h_max = float(du.max()) + self.spread_m
        return h_min, h_max, float(u[:, 2].min()) - self.z_max, float(u[:, 2].max()) - self.z_min


#: Slant range (m) of geotrack's default camera.
DEFAULT_RANGE_M = 400.0
#: geotrack's default camera: a 400 m slant range, elevation 0-90°. ``PlanConfig.sensor``
#: defaults to it, so ``geotrack plan``, ``simulate``, ``demo`` and ``visibility`` (and the
#: library's plans, closed loop and maps) all use it unless told otherwise; the
#: Monte-Carlo keeps the paper's sensor, with no range limit (``Sensor()``).
DEFAULT_SENSOR = Sensor(max_range_m=DEFAULT_RANGE_M)


@njit(cache=True, nogil=True)
def in_range_pair(ux, uy, uz, tx, ty, tz, r2):
    """:meth:`Sensor.in_view` of one pair for a sensor without elevation limits, compiled:
    the slant range at most ``sqrt(r2)`` (m; ``r2 < 0``: unlimited, see
    :attr:`Sensor.range_squared`) and the UAV not below the target. The same float
    operations as :meth:`Sensor.in_view`, so the same answers (False with a NaN)."""
    dx = ux - tx
    dy = uy - ty
    dz = uz - tz
    h2 = dx * dx + dy * dy
    return (dz >= 0.0) & ((r2 < 0.0) | (h2 + dz * dz <= r2))  # (no branch: vectorises)


@njit(cache=True, nogil=True)
def _in_range_from(ux, uy, uz, targets, r2, out):
    """:func:`in_range_pair` of one UAV ``(ux, uy, uz)`` and each of ``targets`` (N, 3),
    into ``out`` (N,) bool."""
    for k in range(targets.shape[0]):
        out[k] = in_range_pair(ux, uy, uz, targets[k, 0], targets[k, 1], targets[k, 2], r2)


@njit(cache=True, nogil=True)
def _in_range_grid(uavs, targets, r2, out):
    """:func:`in_range_pair` of every UAV of ``uavs`` (K, 3) and target of ``targets``
    (N, 3), into ``out`` (K, N) bool."""
    for i in range(uavs.shape[0]):
        _in_range_from(uavs[i, 0], uavs[i, 1], uavs[i, 2], targets, r2, out[i])


@njit(cache=True, nogil=True)
def all_in_range(dx_far, dy, dz_lo, dz_hi, r2):
    """Whether every pair with a horizontal offset within ``dx_far`` (m, absolute) along x,
    ``dy`` along y and a height difference in ``[dz_lo, dz_hi]`` (m, UAV minus target) is
    surely in range for :func:`in_range_pair` (:data:`RANGE_MARGIN` over the rounding of
    each pair's own test); the compiled twin of :meth:`Sensor.all_in_view_within` without
    elevation limits, for the map kernels."""
    if not dz_lo >= 0.0:
        return False  # a target may stand above the UAV
    if r2 < 0.0:
        return True
    return (dx_far * dx_far + dy * dy + dz_hi * dz_hi) * (1.0 + RANGE_MARGIN) <= r2


@njit(cache=True, nogil=True)
def all_out_of_range(dx_near, dy, dz_lo, dz_hi, r2):
    """Whether every pair as in :func:`all_in_range` (``dx_near``: the smallest offset
    along x) is surely out of range, or below the target (``dz_hi < 0``), with the same
    margin."""
    if dz_hi < 0.0:
        return True
    if r2 < 0.0:
        return False
    dz_near = max(dz_lo, 0.0)
    return (dx_near * dx_near + dy * dy + dz_near * dz_near) * (1.0 - RANGE_MARGIN) > r2
