"""The map API: UAV positions + a grid + the seen options -> visibility values.

The UAV positions and their seen options are a :class:`~geotrack.maps.steps.MapSteps`
(an orbit, a ``Plan`` or several, a fleet of plan.json orbits, a simulated
mission's tracks, any positions); the cells a :class:`~geotrack.maps.raster.MapGrid`.
:func:`visibility_map` computes the values in memory;
:func:`write_visibility_map` writes them as a GeoTIFF with a PNG preview,
in tiles on Dask (:mod:`geotrack.maps.tiled`, the World rebuilt on the
workers from :attr:`World.source`) when the map has more than
:data:`~geotrack.maps.tiled.TILED_MIN_CELLS` cells. Both compute every cell with
:func:`geotrack.maps.raster.cell_values`, so a tiled map is the map in memory,
bit for bit.

Examples
--------
A plan's map on the demo city (run from the repository's root):

>>> from geotrack import PlanConfig, World, plan
>>> world = World.from_files("data/demo_city.geojson", "data/demo_dem.tif")
>>> p = plan(world, world.to_local(-119.05, 40.85), PlanConfig(n_theta=12, n_ground=50))
>>> steps = MapSteps.of_plans(p)
>>> values, transform = visibility_map(world, steps, MapGrid(steps.extent(world), 10.0))
>>> values.shape, 0.0 <= float(np.nanmean(values)) <= 1.0
((30, 30), True)
"""

from __future__ import annotations

import json
import os
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from affine import Affine

from geotrack.errors import InputError
from geotrack.io.basemap import check_basemap
from geotrack.limits import check_memory, memory_budget
from geotrack.maps import tiled as tiled_maps
from geotrack.maps.files import preview_path, write_visibility_geotiff
from geotrack.maps.orbits import map_summary
from geotrack.maps.raster import (
    BYTES_PER_CELL,
    CellOptions,
    MapGrid,
    Method,
    Mode,
    cell_values,
    check_map_size,
)
from geotrack.maps.steps import MapSteps
from geotrack.orbit import Orbit
from geotrack.outputs import Inputs

if TYPE_CHECKING:
    from distributed import Client
    from typing_extensions import Unpack

    from geotrack.world import World


def visibility_map(
    world: World,
    steps: MapSteps,
    grid: MapGrid,
    **options: Unpack[CellOptions],
) -> tuple[np.ndarray, Affine]:
    """The visibility map of ``steps`` over ``grid``, in memory.

    Parameters
    ----------
    world : World
        The obstacles and the ground.
    steps : MapSteps
        UAV positions step by step and their seen options (target height,
        sensor, coverage policy).
    grid : MapGrid
        The cells (m, World CRS).
    **options : CellOptions
        ``mode``, ``method``, ``batch``, ``progress``, ``info``: as
        :func:`geotrack.maps.raster.cell_values` (``"fraction"``: fraction of
        the steps at which at least one UAV sees the cell).

    Returns
    -------
    values : ndarray (rows, cols) float32
        Visibility per cell; NaN inside buildings and where the ground is unknown.
    transform : Affine
        Pixel → World CRS transform (north up).

    Raises
    ------
    InputError
        A grid over the memory budget, or anything the computation rejects.
    """
    x, y, transform = grid.cells()
    check_memory(
        len(x) * len(y) * BYTES_PER_CELL,
        f"a map of {len(y):,} x {len(x):,} cells in memory",
        f"at most {memory_budget() // BYTES_PER_CELL:,} cells fit: use a coarser resolution "
        "or a smaller area",
    )
    check_map_size(len(x) * len(y), int(np.prod(np.shape(steps.waypoints)[:2])))
    values = cell_values(
        world, x, y, np.asarray(steps.waypoints, dtype=float), steps.seen, **options
    )
    return values, transform


def write_visibility_map(
    world: World,
    steps: MapSteps,
    out: str | os.PathLike,
    grid: MapGrid,
    *,
    mode: Mode = "fraction",
    method: Method = "shadows",
    scheduler: str | None = None,
    n_workers: int | None = None,
    client: Client | None = None,
    inputs: Inputs | None = None,
    progress: bool = False,
    basemap: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Compute the map and write it as a GeoTIFF with a PNG preview beside it.

    Maps of more than :data:`geotrack.maps.tiled.TILED_MIN_CELLS` cells are
    computed in tiles on Dask (workers rebuild the World from its
    :attr:`~World.source`) and written as one COG; smaller ones in memory
    (:func:`visibility_map`, :func:`~geotrack.maps.files.write_visibility_geotiff`).
    The GeoTIFF's tags hold the steps' (:attr:`MapSteps.tags`) and, for a World
    built from files, ``inputs``: its map's files and options as JSON
    (:meth:`~geotrack.world.source.WorldSource.inputs_document`).

    Parameters
    ----------
    world : World
        The obstacles and the ground.
    steps : MapSteps
        UAV positions and their seen options.
    out : path-like
        Output ``.tif``.
    grid : MapGrid
        The cells, e.g. ``MapGrid(steps.extent(world), resolution_m)``.
    mode, method : str
        Cell value and how it is computed (:func:`geotrack.maps.raster.cell_values`).
    scheduler, n_workers, client : optional
        Dask scheduler address, local workers or a client, for a tiled map only.
    inputs : mapping of parameter name to path(s), optional
        Input files that no output may replace.
    progress : bool
        Show a progress bar.
    basemap : path-like, optional
        A local GeoTIFF under the preview of a map made in memory
        (:meth:`MapSteps.preview_marks`; a tiled map's preview is the plain map).

    Returns
    -------
    dict
        ``tif``, ``png``, ``shape``, ``mean``, ``nodata_fraction``,
        ``method`` (the one used), ``pairs`` (cell x UAV position pairs),
        ``rays`` (Embree rays cast), ``tiles`` (0 when not tiled), ``timings_s``
        (wall seconds: ``map`` computing the values and ``writing`` the GeoTIFF and
        its PNG; a tiled map, whose tiles are written as they are done:
        ``map_and_writing``).

    Raises
    ------
    InputError
        ``scheduler`` / ``n_workers`` for a map that is not tiled, a tiled
        map of a World not built from files, or anything the map's computation
        rejects.
    """
    tags = {**steps.tags, **steps.step_tags()}
    if world.source is not None:  # the map's inputs, as plan.json records them
        tags["inputs"] = json.dumps(world.source.inputs_document())
    tiled = grid.n_cells > tiled_maps.TILED_MIN_CELLS
    held = tiled_maps.TILE_CELLS**2 if tiled else None
    check_map_size(grid.n_cells, int(np.prod(np.shape(steps.waypoints)[:2])), held)
    if basemap is not None:
        check_basemap(basemap, world.crs, grid.area)  # before the (long) map
    start = time.perf_counter()
    if tiled:
        if world.source is None:
            raise InputError("a city-wide (tiled) map needs a World built from files")
        result = tiled_maps.tiled_map(
            world.source, world.crs, steps.waypoints, steps.seen, grid, out, mode=mode,
            method=method, tags=tags, scheduler=scheduler,
            n_workers=n_workers,
            client=client, progress=progress, inputs=inputs,
        )  # fmt: skip
        keys = ("tif", "png", "shape", "mean", "nodata_fraction", "method", "pairs", "rays")
        timings = {"map_and_writing": time.perf_counter() - start}
        return {key: result[key] for key in keys} | {"tiles": result["tiles"], "timings_s": timings}
    if scheduler is not None or n_workers is not None:
        raise InputError(
            f"scheduler and n_workers are for city-wide maps (tiled: more than "
            f"{tiled_maps.TILED_MIN_CELLS:,} cells)",
            params=("scheduler", "n_workers"),
        )
    info: dict[str, Any] = {}
    values, transform = visibility_map(
        world, steps, grid, mode=mode, method=method, progress=progress, info=info
    )
    mapped = time.perf_counter()
    drawn = None  # a circle is drawn from its centre and radius, a shape by its outline
    if isinstance(steps.orbit, Orbit):
        drawn = (steps.orbit.centre_xy, steps.orbit.radius_m)
    path = write_visibility_geotiff(
        out, values, transform, world.crs, mode=mode, tags=tags,
        orbit=drawn,
        inputs=inputs, marks=steps.preview_marks(world, values.shape, transform, basemap=basemap),
    )  # fmt: skip
    return {
        "tif": str(path),
        "png": str(preview_path(path)),
        **map_summary(values),
        "method": info["method"],
        "pairs": info["pairs"],
        "rays": info["rays"],
        "tiles": 0,
        "timings_s": {"map": mapped - start, "writing": time.perf_counter() - mapped},
    }
