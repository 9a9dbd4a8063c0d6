"""Where a UAV may be: clear of the obstacles by the planner's clearance, over known ground,
outside the no-fly zones — the planner's own checks (:class:`geotrack.planner.problem.OrbitProblem`)
applied to points instead of circles, for the strategies that fly free-form paths."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import shapely

from geotrack.planner.problem import BOUND_TOL_M, OrbitProblem

if TYPE_CHECKING:
    from geotrack.config import PlanConfig
    from geotrack.world import World


class Airspace:
    """The free airspace of a mission (one object per mission; the no-fly union prepared once).

    Parameters
    ----------
    world : World
        The scene.
    config : PlanConfig
        ``clearance_m`` (m) and ``no_fly``.
    """

    def __init__(self, world: World, config: PlanConfig) -> None:
        self.world = world
        self.clearance_m = float(config.clearance_m)
        zero = np.zeros(2)
        self._problem = OrbitProblem(world, config, zero, float(world.z_range[1]), config.seed)

    def free(self, xyz: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Which points (..., 3) a UAV may occupy.

        Parameters
        ----------
        xyz : ndarray (..., 3)
            Positions (m, World CRS; z AMSL).
        margin_m : float
            Extra clearance (m) on top of the configured one, for the space between
            checked points (clearance is 1-Lipschitz: a point within ``margin_m`` of a
            free one clears the obstacles by at least ``clearance_m``).

        Returns
        -------
        ndarray of bool, ``xyz.shape[:-1]``
            Known ground below (over the DEM), ``world.clearance >= clearance_m + margin_m``
            (the height above the scene's highest point settles most points without a
            distance query), and outside every no-fly zone.

        Examples
        --------
        >>> import geopandas as gpd, shapely
        >>> from geotrack.config import PlanConfig
        >>> from geotrack.world import World
        >>> tower = gpd.GeoDataFrame({"height_m": [150.0]},
        ...     geometry=[shapely.box(500_000, 4_500_000, 500_040, 4_500_040)], crs="EPSG:32633")
        >>> air = Airspace(World.from_geodataframe(tower), PlanConfig(clearance_m=30.0))
        >>> air.free(np.array([[500_020.0, 4_500_060.0, 120.0], [500_020.0, 4_500_080.0, 120.0],
        ...                    [500_020.0, 4_500_020.0, 190.0]])).tolist()
        [False, True, True]
        """
        pts = np.asarray(xyz, dtype=float)
        flat = pts.reshape(-1, 1, 3)
        need = self.clearance_m + float(margin_m)
        ok = self._problem.over_dem(flat)
        exact = ok & (flat[:, 0, 2] - self.world.z_range[1] - BOUND_TOL_M < need)
        if exact.any():
            ok[exact] = self._problem.min_clearance(flat[exact]) >= need
        if self._problem.no_fly is not None:
            ok &= ~shapely.intersects_xy(self._problem.no_fly, flat[:, 0, 0], flat[:, 0, 1])
        return ok.reshape(pts.shape[:-1])
