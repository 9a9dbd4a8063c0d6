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


#: Default cell side (m) of the cached grid of :meth:`Airspace.clearance_on_grid`.
GRID_CELL_M = 5.0
#: Cells per side of one cached tile of that grid.
TILE_CELLS = 64
#: The grid's clearances are exact up to ``clearance_m`` plus this (m) above the scene's
#: highest point; higher up, the height above that point stands for them (a lower bound).
GRID_EXACT_ABOVE_M = 60.0


def grid_margin(cell_m: float) -> float:
    """How much (m) the clearance at a point may be below the clearance at its grid cell's
    centre: half a cell's diagonal (clearance is 1-Lipschitz).

    Parameters
    ----------
    cell_m : float
        Cell side (m).

    Returns
    -------
    float
        Margin (m).

    Examples
    --------
    >>> round(grid_margin(5.0), 3), round(grid_margin(2.5), 3)
    (3.536, 1.768)
    """
    return float(cell_m) / math.sqrt(2.0)


class Airspace:
    """The free airspace of a mission (one object per mission; the no-fly union prepared once).

    Parameters
    ----------
    world : World
        The scene.
    config : PlanConfig
        ``clearance_m`` (m) and ``no_fly``.
    cell_m : float
        Cell side (m) of the grid of :meth:`clearance_on_grid`.
    """

    def __init__(self, world: World, config: PlanConfig, cell_m: float = GRID_CELL_M) -> None:
        self.world = world
        self.clearance_m = float(config.clearance_m)
        self.cell_m = float(cell_m)
        self.margin_m = grid_margin(self.cell_m)
        zero = np.zeros(2)
        self._problem = OrbitProblem(world, config, zero, float(world.z_range[1]), config.seed)
        self._grids: dict[float, _TileGrid] = {}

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

        With ``margin_m = -inf``, only known ground and the no-fly zones are asked:

        >>> zone = shapely.box(500_100, 4_500_100, 500_200, 4_500_200)
        >>> air = Airspace(World.from_geodataframe(tower), PlanConfig(no_fly=(zone,)))
        >>> air.free(np.array([[500_150.0, 4_500_150.0, 120.0], [500_020.0, 4_500_020.0, 1.0]]),
        ...          -np.inf).tolist()
        [False, True]
        """
        need = self.clearance_m + float(margin_m)
        bound = self.clearance_bound(xyz, need)
        return np.isfinite(bound) & (bound >= need)  # never off known ground nor in a zone

    def clearance_bound(self, xyz: np.ndarray, exact_below_m: float) -> np.ndarray:
        """A lower bound (m) of each point's clearance, exact where it matters.

        Parameters
        ----------
        xyz : ndarray (..., 3)
            Positions (m, World CRS; z AMSL).
        exact_below_m : float
            Points less than this (m) above the scene's highest point get their exact
            ``world.clearance``; higher ones their height above that point (less than
            their clearance), without a distance query.

        Returns
        -------
        ndarray of float, ``xyz.shape[:-1]``
            The bound (m); ``-inf`` off known ground (no DEM below) and in no-fly zones.
        """
        pts = np.asarray(xyz, dtype=float)
        flat = pts.reshape(-1, 1, 3)
        high = flat[:, 0, 2] - self.world.z_range[1] - BOUND_TOL_M
        out = np.where(self._problem.over_dem(flat), high, -np.inf)
        exact = np.isfinite(out) & (high < exact_below_m)
        if exact.any():
            out[exact] = self._problem.min_clearance(flat[exact])
        if self._problem.no_fly is not None:
            inside = shapely.intersects_xy(self._problem.no_fly, flat[:, 0, 0], flat[:, 0, 1])
            out[inside] = -np.inf
        return out.reshape(pts.shape[:-1])

    def free_on_grid(self, xy: np.ndarray, altitude_m: float) -> np.ndarray:
        """Whether each point (..., 2, m) at ``altitude_m`` (m AMSL) lies in a free cell of the
        cached grid (:meth:`clearance_on_grid`, same arguments, at least ``clearance_m``):
        every point of a free cell is free. Returns bool, ``xy.shape[:-1]``."""
        return self.clearance_on_grid(xy, altitude_m) >= self.clearance_m

    def clearance_on_grid(self, xy: np.ndarray, altitude_m: float) -> np.ndarray:
        """A lower bound (m) of the clearance at each point (..., 2) at ``altitude_m``, from a
        cached grid: its cell centre's :meth:`clearance_bound` minus half a cell's diagonal
        (:func:`grid_margin`), so it holds for every point of the cell.

        The cells (``cell_m``) are computed exactly up to :data:`GRID_EXACT_ABOVE_M` above the
        clearance, in tiles of :data:`TILE_CELLS` x :data:`TILE_CELLS` cells when a point first
        falls in them, per altitude, and kept for the mission (float32, rounded down).

        Parameters
        ----------
        xy : ndarray (..., 2)
            Positions (m, World CRS).
        altitude_m : float
            Their altitude (m AMSL).

        Returns
        -------
        ndarray of float, ``xy.shape[:-1]``
            Clearance bound (m); ``-inf`` off known ground and in no-fly zones.

        Examples
        --------
        A 40 m tower 150 m tall, 2.5 m cells: 60 m north of it at 120 m, the clearance is
        20 m at most and at least 20 m minus the 1.77 m margin:

        >>> import geopandas as gpd, shapely
        >>> from geotrack.config import PlanConfig
        >>> from geotrack.world import World
        >>> tower = gpd.GeoDataFrame({"height_m": [150.0]},
        ...     geometry=[shapely.box(500_000, 4_500_000, 500_040, 4_500_040)], crs="EPSG:32633")
        >>> air = Airspace(World.from_geodataframe(tower), PlanConfig(clearance_m=30.0), 2.5)
        >>> bound = air.clearance_on_grid(np.array([500_020.0, 4_500_060.0]), 120.0)
        >>> bool(20.0 - 1.77 <= bound <= 20.0)
        True
        """
        pts = np.asarray(xy, dtype=float).reshape(-1, 2)
        cells = np.floor(pts / self.cell_m + 0.5).astype(np.int64)
        tiles = np.floor_divide(cells, TILE_CELLS)
        alt = round(float(altitude_m), 1)
        grid = self._grids.setdefault(alt, _TileGrid())
        at = grid.find(tiles)
        missing = at < 0
        if missing.any():
            for ti, tj in np.unique(tiles[missing], axis=0).tolist():
                grid.add(ti, tj, self._tile(alt, ti, tj))
            at = grid.find(tiles)
        local = cells - tiles * TILE_CELLS
        out = grid.tiles[at, local[:, 0], local[:, 1]].astype(float)
        return out.reshape(np.shape(xy)[:-1])

    def _tile(self, altitude_m: float, ti: int, tj: int) -> np.ndarray:
        """Clearance bounds (TILE_CELLS, TILE_CELLS) of one tile's cells at ``altitude_m``
        (:meth:`clearance_on_grid`), float32 rounded down."""
        idx = np.arange(TILE_CELLS)
        gi, gj = np.meshgrid(ti * TILE_CELLS + idx, tj * TILE_CELLS + idx, indexing="ij")
        cell = self.cell_m
        centres = np.stack([gi * cell, gj * cell, np.full(gi.shape, altitude_m)], -1)
        bound = self.clearance_bound(centres, self.clearance_m + GRID_EXACT_ABOVE_M)
        low = bound - self.margin_m
        rounded = low.astype(np.float32)
        return np.where(rounded > low, np.nextafter(rounded, np.float32(-np.inf)), rounded)


class _TileGrid:
    """The computed tiles of one altitude: an index (tile rows x columns over the tiles'
    bounding box, -1 where none is computed yet) into a stack of tiles."""

    def __init__(self) -> None:
        self.origin = np.zeros(2, np.int64)
        self.index = np.full((0, 0), -1, np.int64)
        self.tiles = np.zeros((0, TILE_CELLS, TILE_CELLS), np.float32)
        self.count = 0

    def find(self, tiles: np.ndarray) -> np.ndarray:
        """Stack positions (N,) of tiles (N, 2) (-1: not computed)."""
        rel = tiles - self.origin
        inside = (rel >= 0).all(axis=1) & (rel < np.array(self.index.shape)).all(axis=1)
        out = np.full(len(tiles), -1, np.int64)
        out[inside] = self.index[rel[inside, 0], rel[inside, 1]]
        return out

    def add(self, ti: int, tj: int, tile: np.ndarray) -> None:
        """Keep ``tile`` as tile (ti, tj), growing the index and the stack as needed."""
        here = np.array([ti, tj], np.int64)
        lo, hi = here, here + 1
        if self.index.size:
            lo, hi = np.minimum(self.origin, lo), np.maximum(self.origin + self.index.shape, hi)
        if self.index.size == 0 or (lo != self.origin).any() or (hi - lo != self.index.shape).any():
            index = np.full(tuple(hi - lo), -1, np.int64)
            if self.index.size:
                o = self.origin - lo
                rows, cols = self.index.shape
                index[o[0] : o[0] + rows, o[1] : o[1] + cols] = self.index
            self.origin, self.index = lo, index
        if self.count == len(self.tiles):
            grown = np.zeros((max(8, 2 * len(self.tiles)), TILE_CELLS, TILE_CELLS), np.float32)
            grown[: self.count] = self.tiles[: self.count]
            self.tiles = grown
        self.tiles[self.count] = tile
        self.index[ti - self.origin[0], tj - self.origin[1]] = self.count
        self.count += 1
