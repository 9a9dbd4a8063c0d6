"""Visibility rasters: how well each ground cell is seen from UAV positions (the kernel).

The 3-D, exact, whole-orbit counterpart of a GIS viewshed. For every cell of a
regular grid in the World CRS, a target standing at the cell centre
(``target_height_m`` above :meth:`World.ground_z`) is tested against every
waypoint of every UAV with :meth:`World.visibility` (Embree ray casting), in
batches of cells so that memory stays bounded. Cells inside building
footprints, or outside the DEM, are nodata (NaN).

Waypoint convention (shared with the planner, :meth:`geotrack.orbit.Orbit.waypoints`):
UAV 0 sits at orbit angle ``theta_k = 2 pi k / n_theta``, ``k = 0 .. n_theta - 1``,
counter-clockwise from east, and UAV ``i`` at ``theta_k + phases_rad[i]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, TypedDict

import numpy as np
from affine import Affine
from rasterio.transform import from_origin
from tqdm import tqdm

from geotrack.config import UnknownPolicy
from geotrack.errors import InputError, fmt_number
from geotrack.limits import check_memory, memory_budget
from geotrack.los.costs import ExactLos
from geotrack.los.samples import TargetSamples
from geotrack.los.seen_rule import SeenRule
from geotrack.maps._shadows.grid import footprint_scene, grid_visibility
from geotrack.maps.files import (
    MODE_LABELS,
    Mode,
    write_visibility_geotiff,
    write_visibility_png,
)
from geotrack.sensor import DEFAULT_SENSOR, Sensor

if TYPE_CHECKING:
    from geotrack.world import World

Method = Literal["shadows", "rays"]

#: Rays per Embree call: 2**20 rays keep the peak memory near 100 MB.
DEFAULT_BATCH_RAYS = 1 << 20
#: Cells per footprint test (shapely points cost about 250 bytes each).
CELL_CHUNK = 1 << 18
#: Refuse grids larger than this many cells (a typo in --resolution, usually).
MAX_CELLS = 100_000_000
#: Bytes per cell of a visibility map held in memory (cell centres, ground, footprint
#: test, targets, values); tiled maps hold one tile at a time.
BYTES_PER_CELL = 80
#: Bytes per UAV position (step x UAV) of a map: the positions, their rays in one Embree
#: call (the rays method) or their per-position shadow state (measured: 60 B by rays and
#: 190 B by shadows for 810,000 positions of the demo city).
BYTES_PER_POSITION = 200
#: Most cell x UAV-position pairs of one map: about an hour of rays on two cores (the
#: demo city: 3e6 pairs per second).
MAX_MAP_PAIRS = 10**10


def check_map_size(n_cells: int, n_positions: int, held_cells: int | None = None) -> None:
    """Refuse a map whose work or memory is beyond bounds, before any of it is done.

    Parameters
    ----------
    n_cells : int
        Cells of the map.
    n_positions : int
        UAV positions (steps x UAVs).
    held_cells : int, optional
        Cells held in memory at once (a tiled map's tile); default ``n_cells``.

    Raises
    ------
    InputError
        More than :data:`MAX_MAP_PAIRS` cell-position pairs, or more memory
        than the budget (:data:`BYTES_PER_CELL`, :data:`BYTES_PER_POSITION`).
    """
    pairs = float(n_cells) * float(n_positions)
    if pairs > MAX_MAP_PAIRS:
        raise InputError(
            f"a map of {n_cells:,} cells seen from {n_positions:,} UAV positions (steps x UAVs) "
            f"is {pairs:.3g} cell-position pairs, more than {MAX_MAP_PAIRS:.0e} (hours of ray "
            "casting): use fewer waypoints or UAVs, a coarser resolution or a smaller area"
        )
    held = n_cells if held_cells is None else min(held_cells, n_cells)
    fit = max(memory_budget() - held * BYTES_PER_CELL, 0) // BYTES_PER_POSITION
    check_memory(
        held * BYTES_PER_CELL + n_positions * BYTES_PER_POSITION,
        f"a map of {held:,} cells (at once) from {n_positions:,} UAV positions",
        f"at most {fit:,} UAV positions (steps x UAVs) fit with these cells",
    )


def visibility_at_points(
    world: World,
    points_xyz: np.ndarray,
    waypoints: np.ndarray,
    *,
    mode: Mode = "fraction",
    sensor: Sensor | None = None,
    unknown: UnknownPolicy = "blocked",
    batch: int = DEFAULT_BATCH_RAYS,
    progress: bool = False,
) -> np.ndarray:
    """Whole-orbit visibility of target points.

    Lines of sight are those of the planner's exact model
    (:class:`geotrack.los.costs.ExactLos`: :meth:`World.visibility`, sensor limits
    applied), so a map agrees with ``plan.json`` by construction.

    Parameters
    ----------
    world : World
        The obstacles.
    points_xyz : ndarray (M, 3)
        Target positions (m, World CRS, z AMSL).
    waypoints : ndarray (n_theta, n_uavs, 3)
        UAV positions (m), as from :meth:`geotrack.orbit.Orbit.waypoints`.
    mode : {"fraction", "count"}
        ``"fraction"``: fraction of the waypoints at which at least one UAV
        has line of sight (0..1). ``"count"``: number of UAVs with line of
        sight, averaged over the waypoints (0..n_uavs).
    sensor : Sensor or None
        Range and elevation limits (:class:`~geotrack.sensor.Sensor`; default
        ``Sensor()``): a line of sight outside them is not seen.
    unknown : {"blocked", "open"}
        A line of sight leaving the World's coverage: not seen, or as ray
        cast (:class:`~geotrack.los.costs.ExactLos`).
    batch : int
        Rays per :meth:`World.visibility` call (bounds the memory).
    progress : bool
        Show a tqdm progress bar (cells).

    Returns
    -------
    ndarray (M,) float64
        The visibility of each point, in the unit of ``mode``.
    """
    if mode not in MODE_LABELS:
        raise InputError(f"visibility mode must be 'fraction' or 'count', got {mode!r}")
    pts = np.asarray(points_xyz, float).reshape(-1, 3)
    wp = np.asarray(waypoints, float)
    n_theta, n_uavs = wp.shape[:2]
    uav = wp.reshape(-1, 3)
    step = max(1, int(batch) // len(uav))
    out = np.empty(len(pts))
    weights = np.full(step, 1.0 / step)  # unused by the visibility, required by TargetSamples
    with tqdm(total=len(pts), unit="cell", disable=not progress, desc="visibility") as bar:
        for start in range(0, len(pts), step):
            chunk = pts[start : start + step]
            samples = TargetSamples(chunk, weights[: len(chunk)], "grid")
            los = ExactLos(world, samples, sensor, unknown)
            blocked = los.evaluate(uav).blocked.reshape(n_theta, n_uavs, len(chunk))
            if blocked.dtype == bool:
                seen = ~blocked
                per_waypoint = seen.any(axis=1) if mode == "fraction" else seen.sum(axis=1)
            elif mode == "fraction":  # Beer–Lambert foliage: expected values
                per_waypoint = 1.0 - blocked.prod(axis=1)
            else:
                per_waypoint = (1.0 - blocked).sum(axis=1)
            out[start : start + len(chunk)] = per_waypoint.mean(axis=0)
            bar.update(len(chunk))
    return out


def raster_grid(
    area: Sequence[float], resolution_m: float
) -> tuple[np.ndarray, np.ndarray, Affine]:
    """Cell-centre coordinates and affine transform of a north-up grid.

    Parameters
    ----------
    area : (xmin, ymin, xmax, ymax)
        Extent (m, World CRS); the grid starts at the top-left corner
        ``(xmin, ymax)`` and covers the area, its last row and column
        overhanging by less than one cell.
    resolution_m : float
        Cell size (m).

    Returns
    -------
    x : ndarray (cols,)
        Easting of the cell centres (m).
    y : ndarray (rows,)
        Northing of the cell centres (m), decreasing.
    transform : Affine
        Pixel → CRS transform (rasterio convention).
    """
    xmin, ymin, xmax, ymax = (float(v) for v in area)
    if not (np.isfinite([xmin, ymin, xmax, ymax]).all() and xmax > xmin and ymax > ymin):
        raise InputError(f"area must be (xmin, ymin, xmax, ymax) with max > min, got {area}")
    if not (np.isfinite(resolution_m) and resolution_m > 0):
        raise InputError(f"resolution must be a positive number of metres, got {resolution_m}")
    cols_f = np.ceil((xmax - xmin) / resolution_m - 1e-9)
    rows_f = np.ceil((ymax - ymin) / resolution_m - 1e-9)
    if rows_f * cols_f > MAX_CELLS:
        raise InputError(
            f"area at {fmt_number(resolution_m)} m resolution is {rows_f:.4g} x {cols_f:.4g} "
            f"cells (more than {MAX_CELLS:,}); use a coarser resolution or a smaller area"
        )
    if rows_f < 2 or cols_f < 2:
        raise InputError(
            f"area of {fmt_number(xmax - xmin)} x {fmt_number(ymax - ymin)} m at resolution_m "
            f"{fmt_number(resolution_m)} is {max(rows_f, 1):.0f} x {max(cols_f, 1):.0f} cells; "
            "a map needs at least 2 x 2: give a finer resolution or a larger area",
            params=("resolution_m",),
        )
    rows, cols = int(rows_f), int(cols_f)
    x = xmin + (np.arange(cols) + 0.5) * resolution_m
    y = ymax - (np.arange(rows) + 0.5) * resolution_m
    return x, y, from_origin(xmin, ymax, resolution_m, resolution_m)


@dataclass(frozen=True)
class MapGrid:
    """The ground cells of a map: a north-up grid over ``area`` (m, World CRS).

    Attributes
    ----------
    area : (xmin, ymin, xmax, ymax)
        Extent (m, World CRS); the last row and column overhang by less than a cell.
    resolution_m : float
        Cell size (m).

    Examples
    --------
    >>> x, y, transform = MapGrid((0.0, 0.0, 4.0, 4.0), 2.0).cells()
    >>> x.tolist(), y.tolist(), transform.c, transform.f
    ([1.0, 3.0], [3.0, 1.0], 0.0, 4.0)
    """

    area: tuple[float, float, float, float]
    resolution_m: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "area", tuple(float(v) for v in self.area))

    def cells(self) -> tuple[np.ndarray, np.ndarray, Affine]:
        """Cell-centre eastings, northings and the transform (:func:`raster_grid`)."""
        return raster_grid(self.area, self.resolution_m)

    @property
    def n_cells(self) -> int:
        """Cells of the grid."""
        x, y, _ = self.cells()
        return len(x) * len(y)


@dataclass(frozen=True)
class SeenOptions:
    """When a target in a cell counts as seen from a UAV position: the seen options of a map.

    Attributes
    ----------
    target_height_m : float
        Height of the target above the ground (m).
    sensor : Sensor
        Range and elevation limits (:class:`~geotrack.sensor.Sensor`; default
        :data:`~geotrack.sensor.DEFAULT_SENSOR`, 400 m): a line of sight outside
        them is not seen.
    unknown : {"blocked", "open"}
        A line of sight leaving the World's coverage: not seen, or as ray cast
        (:class:`~geotrack.los.costs.ExactLos`).
    """

    target_height_m: float = 1.5
    sensor: Sensor = DEFAULT_SENSOR
    unknown: UnknownPolicy = "blocked"


class HasSeenOptions:
    """Mixin of what holds ``target_height_m``, ``sensor`` and ``unknown``: :attr:`seen`."""

    target_height_m: float
    sensor: Sensor
    unknown: UnknownPolicy

    @property
    def seen(self) -> SeenOptions:
        """The map's seen options: target height, sensor, coverage policy."""
        return SeenOptions(self.target_height_m, self.sensor, self.unknown)


class CellOptions(TypedDict, total=False):
    """The keywords of :func:`cell_values` (``mode``, ``method``, ``batch``, ``progress``,
    ``info``; each said there), which the map functions built on it pass on
    (:func:`geotrack.maps.visibility.visibility_map`)."""

    mode: Mode
    method: Method
    batch: int
    progress: bool
    info: dict | None


def cell_values(
    world: World,
    x: np.ndarray,
    y: np.ndarray,
    waypoints: np.ndarray,
    seen: SeenOptions,
    *,
    mode: Mode = "fraction",
    method: Method = "shadows",
    batch: int = DEFAULT_BATCH_RAYS,
    progress: bool = False,
    info: dict | None = None,
) -> np.ndarray:
    """Visibility of the cells of a grid given by its cell-centre coordinates.

    The one computation of every map (:func:`geotrack.maps.visibility.visibility_map`
    in memory, a tile of :mod:`geotrack.maps.tiled`).

    Parameters
    ----------
    world : World
    x : ndarray (cols,)
        Cell-centre eastings (m), ascending, evenly spaced (:meth:`MapGrid.cells`,
        or a slice of it: a tile's cells are the map's, bit for bit).
    y : ndarray (rows,)
        Cell-centre northings (m), descending, same spacing.
    waypoints : ndarray (n_steps, n_uavs, 3)
        UAV positions (m).
    seen : SeenOptions
        Target height, sensor, coverage policy.
    mode : {"fraction", "count"}
        Cell value: fraction of the steps at which at least one UAV sees the
        target (0..1), or the number of UAVs seeing it, averaged over the
        steps (0..n_uavs).
    method : {"shadows", "rays"}
        ``"rays"``: one Embree ray per cell, step and UAV
        (:func:`visibility_at_points`). ``"shadows"``: the same values, cell
        for cell, from building shadows with rays only where a shadow cannot
        decide (:func:`geotrack.maps._shadows.grid.grid_visibility`); worlds with other
        obstacle layers than footprints and a DEM use rays.
    batch : int
        Rays per Embree call (memory bound: about 100 bytes per ray).
    progress : bool
        Show a tqdm progress bar.
    info : dict or None
        When given, receives ``method`` (the one used), ``pairs`` (cell x
        UAV position pairs) and ``rays`` (Embree rays cast).

    Returns
    -------
    ndarray (rows, cols) float32
        Visibility per cell; NaN inside buildings and where the ground is unknown.
    """
    if method not in ("shadows", "rays"):
        raise InputError(f"visibility method must be 'shadows' or 'rays', got {method!r}")
    if mode not in MODE_LABELS:
        raise InputError(f"visibility mode must be 'fraction' or 'count', got {mode!r}")
    if method == "shadows" and footprint_scene(world):
        rule = SeenRule(world, seen.sensor, seen.unknown)
        values, stats = grid_visibility(
            world, x, y, seen.target_height_m, waypoints,
            mode=mode, seen=rule, batch=batch, progress=progress,
        )  # fmt: skip
        if info is not None:
            info.update(
                method="shadows", pairs=stats.pairs, rays=stats.rays,
                fallback_positions=stats.fallback_positions,
            )  # fmt: skip
        return values
    gx, gy = np.meshgrid(x, y)
    gx, gy = gx.ravel(), gy.ravel()
    ground = np.empty(gx.size)
    inside = np.empty(gx.size, bool)
    for start in range(0, gx.size, CELL_CHUNK):  # bounds the point-in-footprint memory
        part = slice(start, start + CELL_CHUNK)
        ground[part] = world.ground_z(gx[part], gy[part])
        inside[part] = world.inside_building(gx[part], gy[part])
    valid = np.isfinite(ground) & ~inside
    targets = np.column_stack([gx[valid], gy[valid], ground[valid] + seen.target_height_m])
    values = np.full(gx.shape, np.nan, np.float32)
    values[valid] = visibility_at_points(
        world, targets, waypoints, mode=mode, sensor=seen.sensor, unknown=seen.unknown,
        batch=batch, progress=progress,
    )  # fmt: skip
    if info is not None:
        rays = len(targets) * waypoints.shape[0] * waypoints.shape[1]
        info.update(method="rays", pairs=rays, rays=rays)
    return values.reshape(len(y), len(x))


__all__ = [
    "CELL_CHUNK",
    "DEFAULT_BATCH_RAYS",
    "HasSeenOptions",
    "MAX_CELLS",
    "MAX_MAP_PAIRS",
    "check_map_size",
    "MODE_LABELS",
    "MapGrid",
    "Method",
    "Mode",
    "SeenOptions",
    "cell_values",
    "raster_grid",
    "visibility_at_points",
    "write_visibility_geotiff",
    "write_visibility_png",
]
