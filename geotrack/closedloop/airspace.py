"""Where a UAV may be: clear of the obstacles by the planner's clearance, over known ground,
outside the no-fly zones — the planner's own checks (:class:`geotrack.planner.problem.OrbitProblem`)
applied to points instead of circles, for the strategies that fly free-form paths. Like the orbits,
the paths may leave the map's coverage (a line of sight from there is not seen under
``unknown="blocked"``, by the seen rule)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import shapely

from geotrack.planner.problem import BOUND_TOL_M, OrbitProblem

if TYPE_CHECKING:
    from geotrack.config import PlanConfig
    from geotrack.world import World


#: Default cell side (m) of the cached grid of :meth:`Airspace.free_on_grid`.
GRID_CELL_M = 5.0
#: Cells per side of one cached tile of that grid.
TILE_CELLS = 64


def grid_margin(cell_m: float, spacing_m: float = 0.0) -> float:
    """Margin (m) on top of the clearance at the grid's cell centres: half a cell's diagonal,
    so that every point of a free cell is free, plus half ``spacing_m``, so that every point
    within ``spacing_m / 2`` of a free cell is free too (the points between samples taken
    ``spacing_m`` apart along a line, each in a free cell).

    Parameters
    ----------
    cell_m : float
        Cell side (m).
    spacing_m : float
        Largest distance (m) between the checked samples of a line.

    Returns
    -------
    float
        Margin (m).

    Examples
    --------
    >>> round(grid_margin(5.0), 3), round(grid_margin(2.5, 2.5), 3)
    (3.536, 3.018)
    """
    return float(cell_m) / math.sqrt(2.0) + 0.5 * float(spacing_m)


class Airspace:
    """The free airspace of a mission (one object per mission; the no-fly union prepared once).

    Parameters
    ----------
    world : World
        The scene.
    config : PlanConfig
        ``clearance_m`` (m) and ``no_fly``.
    cell_m : float
        Cell side (m) of the grid of :meth:`free_on_grid`.
    spacing_m : float
        Largest spacing (m) of the samples of a line that :meth:`free_on_grid` will check
        (:func:`grid_margin`: the grid's cells are free only when every point within
        ``spacing_m / 2`` of them is).
    """

    def __init__(
        self,
        world: World,
        config: PlanConfig,
        cell_m: float = GRID_CELL_M,
        spacing_m: float = 0.0,
    ) -> None:
        self.world = world
        self.clearance_m = float(config.clearance_m)
        self.cell_m = float(cell_m)
        self.margin_m = grid_margin(self.cell_m, float(spacing_m))
        zero = np.zeros(2)
        self._problem = OrbitProblem(world, config, zero, float(world.z_range[1]), config.seed)
        self._tiles: dict[tuple[float, int, int], np.ndarray] = {}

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

    def free_on_grid(self, xy: np.ndarray, altitude_m: float) -> np.ndarray:
        """Whether each point (..., 2) at ``altitude_m`` lies in a free cell of a cached grid.

        The grid's cells (``cell_m``) are checked by :meth:`free` at their centres with
        :func:`grid_margin` as margin (``margin_m``), so every point of a free cell, and
        within ``spacing_m / 2`` of it, is free; tiles of :data:`TILE_CELLS` x :data:`TILE_CELLS` cells are
        computed when a point first falls in them, per altitude, and kept for the mission.

        Parameters
        ----------
        xy : ndarray (..., 2)
            Positions (m, World CRS).
        altitude_m : float
            Their altitude (m AMSL).

        Returns
        -------
        ndarray of bool, ``xy.shape[:-1]``
        """
        pts = np.asarray(xy, dtype=float).reshape(-1, 2)
        cells = np.floor(pts / self.cell_m + 0.5).astype(np.int64)
        tiles = np.floor_divide(cells, TILE_CELLS)
        flat = tiles[:, 0] * (1 << 32) + tiles[:, 1]  # one integer per tile
        order = np.argsort(flat, kind="stable")
        keys, starts = np.unique(flat[order], return_index=True)
        ends = np.append(starts[1:], len(order))
        out = np.empty(len(pts), bool)
        alt = round(float(altitude_m), 1)
        for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
            at = order[a:b]
            ti, tj = int(tiles[at[0], 0]), int(tiles[at[0], 1])
            grid = self._tiles.get((alt, ti, tj))
            if grid is None:
                grid = self._tile(alt, ti, tj)
                self._tiles[(alt, ti, tj)] = grid
            local = cells[at] - np.array([ti, tj]) * TILE_CELLS
            out[at] = grid[local[:, 0], local[:, 1]]
        return out.reshape(np.shape(xy)[:-1])

    def _tile(self, altitude_m: float, ti: int, tj: int) -> np.ndarray:
        """Free cells (TILE_CELLS, TILE_CELLS) of one tile at ``altitude_m``."""
        idx = np.arange(TILE_CELLS)
        gi, gj = np.meshgrid(ti * TILE_CELLS + idx, tj * TILE_CELLS + idx, indexing="ij")
        cell = self.cell_m
        centres = np.stack([gi * cell, gj * cell, np.full(gi.shape, altitude_m)], -1)
        return self.free(centres, self.margin_m)
