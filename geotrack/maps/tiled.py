"""City-wide visibility maps: tiles computed on Dask, written as one Cloud-Optimised GeoTIFF.

The map's grid (:func:`geotrack.maps.raster.raster_grid`) is cut into square
tiles of ``tile_cells`` cells. Each tile is one Dask task: its worker
rebuilds the World once (:class:`WorldSource`, cached per process) and maps
the tile's cells with :func:`geotrack.maps.raster.grid_values` on the tile's
slices of the map's cell-centre coordinates, against the whole scene, so a
tile's cells are the untiled map's, bit for bit: no overlap between tiles is
needed, because every cell's lines of sight are cast in the full World, not
in a cut of it. A finished tile is saved under ``<out>.parts/`` (atomically),
so an interrupted run resumes where it stopped; the client writes each tile
into a tiled, compressed GeoTIFF as it arrives (never the whole raster in
memory), then GDAL's COG driver rewrites it with overviews in COG layout.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rasterio
import rasterio.shutil
from pyproj import CRS
from rasterio.windows import Window
from tqdm import tqdm

from geotrack.batch.cluster import open_client
from geotrack.config import UnknownPolicy
from geotrack.errors import InputError
from geotrack.io.heights import DEFAULT_HEIGHT_M, STOREY_HEIGHT_M
from geotrack.maps.files import map_outputs, preview_path
from geotrack.maps.raster import (
    MODE_LABELS,
    Method,
    Mode,
    grid_values,
    raster_grid,
    write_visibility_png,
)
from geotrack.outputs import Inputs, OutputFiles, output_files
from geotrack.outputs.atomic import atomic_path
from geotrack.sensor import Sensor

if TYPE_CHECKING:
    from distributed import Client

    from geotrack.world import World

#: Cells per side of a tile (a multiple of the GeoTIFF's 256-cell blocks).
TILE_CELLS = 1024
#: Maps with more cells than this (4 km² at 1 m) are computed in tiles on Dask
#: (:meth:`geotrack.maps.orbits.MapSteps.write_map`).
TILED_MIN_CELLS = 4_000_000
#: Seconds to wait for a Dask scheduler given by its address.
SCHEDULER_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class WorldSource:
    """The :meth:`World.from_files` arguments a worker rebuilds the World from.

    Attributes
    ----------
    buildings, dem : str or None
        Files (as given to :meth:`World.from_files`).
    crs : str or None
        World CRS (WKT or "EPSG:..."), the one of the client's World.
    default_height, storey_height : float
        Height fallbacks (m).
    bbox : tuple or None
        Read window (west, south, east, north) in ``bbox_crs``.
    bbox_crs : str
        CRS of ``bbox``.
    others : tuple of (str, value) pairs
        The other keyword arguments of :meth:`World.from_files` (``dsm``,
        ``meshes``, ``vegetation``, ``foliage``, ``around``, ...), sorted by
        name, lists as tuples (hashable: the World is cached per source).
    """

    buildings: str | None
    dem: str | None
    crs: str | None
    default_height: float
    storey_height: float
    bbox: tuple[float, float, float, float] | None = None
    bbox_crs: str = "EPSG:4326"
    others: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def of(cls, world_crs: str | None, **arguments: Any) -> WorldSource:
        """The source of a World built by ``World.from_files(**arguments)`` in ``world_crs``.

        Parameters
        ----------
        world_crs : str or None
            The World CRS (WKT or ``"EPSG:..."``): workers build the client's
            World; it replaces ``arguments["crs"]``.
        **arguments
            Keyword arguments of :meth:`World.from_files` (paths as given).
        """
        arguments.pop("crs", None)
        named = {key: arguments.pop(key) for key in _NAMED if key in arguments}
        for key in ("buildings", "dem"):
            named[key] = None if named.get(key) is None else str(named[key])
        named.setdefault("default_height", DEFAULT_HEIGHT_M)
        named.setdefault("storey_height", STOREY_HEIGHT_M)
        others = sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in arguments.items())
        return cls(crs=world_crs, others=tuple(others), **named)

    def load(self) -> World:
        """The World (built once per process and source)."""
        return _load_world(self)


#: :class:`WorldSource` fields that are arguments of ``World.from_files`` of the same name.
_NAMED = ("buildings", "dem", "default_height", "storey_height", "bbox", "bbox_crs")


@functools.lru_cache(maxsize=2)
def _load_world(source: WorldSource) -> World:
    from geotrack.world import World

    return World.from_files(
        source.buildings, source.dem, crs=source.crs, default_height=source.default_height,
        storey_height=source.storey_height, bbox=source.bbox, bbox_crs=source.bbox_crs,
        **dict(source.others),
    )  # fmt: skip


@dataclass(frozen=True)
class _Job:
    """One map: what every tile task needs (pickled to the workers)."""

    source: WorldSource
    waypoints: np.ndarray
    x: np.ndarray
    y: np.ndarray
    target_height_m: float
    mode: Mode
    sensor: Sensor | None
    unknown: UnknownPolicy
    method: Method

    def key(self) -> str:
        """Fingerprint of the map: parts saved under another key are not reused."""
        h = hashlib.sha256()
        meta = asdict(self.source) | {
            "target_height_m": self.target_height_m, "mode": self.mode,
            "sensor": self.sensor, "unknown": self.unknown, "method": self.method,
        }  # fmt: skip
        h.update(json.dumps(meta, sort_keys=True, default=str).encode())
        for a in (self.waypoints, self.x, self.y):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        return h.hexdigest()


def map_tile(job: _Job, rows: tuple[int, int], cols: tuple[int, int], part: str) -> tuple:
    """Map one tile and save it as ``part`` (.npy, atomically).

    Returns ``(rows, cols, rays, pairs, method)``: its window, the rays cast,
    the cell x UAV position pairs and the method used.
    """
    world = job.source.load()
    info: dict = {}
    values = grid_values(
        world, job.x[cols[0] : cols[1]], job.y[rows[0] : rows[1]], job.waypoints,
        target_height_m=job.target_height_m, mode=job.mode, sensor=job.sensor, unknown=job.unknown,
        method=job.method, info=info,
    )  # fmt: skip
    with atomic_path(Path(part)) as tmp, open(tmp, "wb") as f:
        np.save(f, values)
    return rows, cols, info.get("rays", 0), info.get("pairs", 0), info.get("method", job.method)


def tiles(rows: int, cols: int, size: int) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Row and column ranges of the tiles of a ``rows x cols`` grid, row-major."""
    return [
        ((r, min(r + size, rows)), (c, min(c + size, cols)))
        for r in range(0, rows, size)
        for c in range(0, cols, size)
    ]


def tiled_visibility(
    source: WorldSource,
    crs: CRS | str,
    waypoints: np.ndarray,
    *,
    area: Sequence[float],
    out: str | os.PathLike | OutputFiles,
    resolution_m: float = 1.0,
    target_height_m: float = 1.5,
    mode: Mode = "fraction",
    sensor: Sensor | None = None,
    unknown: UnknownPolicy = "blocked",
    method: Method = "shadows",
    tags: dict | None = None,
    tile_cells: int = TILE_CELLS,
    scheduler: str | None = None,
    n_workers: int | None = None,
    client: Client | None = None,
    progress: bool = False,
    inputs: Inputs | None = None,
) -> dict:
    """Map a large area tile by tile on Dask into one COG GeoTIFF (and a PNG preview).

    Parameters
    ----------
    source : WorldSource
        How the workers build the World.
    crs : CRS-like
        The World CRS (of ``waypoints`` and ``area``).
    waypoints : ndarray (n_steps, n_uavs, 3)
        UAV positions (m).
    area : (xmin, ymin, xmax, ymax)
        Extent (m, World CRS).
    out : path-like or OutputFiles
        Output ``.tif`` (its ``.png`` preview is written beside it); finished
        tiles are kept in ``<out>.parts/`` until the file is written, and
        reused by a rerun of the same map. Both files are written through
        :class:`geotrack.outputs.OutputFiles` (locked for the whole run,
        renamed into place at the end), or through the entered ``out``.
    resolution_m, target_height_m, mode, sensor, unknown, method :
        As :func:`geotrack.maps.raster.visibility_raster`.
    tags : dict or None
        Extra GeoTIFF tags.
    tile_cells : int
        Cells per tile side (a multiple of 256).
    scheduler : str or None
        Address of a running Dask scheduler; default a local cluster.
    n_workers : int or None
        Workers of the local cluster (default: the CPU count).
    client : distributed.Client or None
        A client to use instead (``scheduler`` and ``n_workers`` are ignored).
    progress : bool
        Show a tqdm progress bar (tiles).
    inputs : mapping of parameter name to path(s), optional
        Input files that neither output may replace.

    Returns
    -------
    dict
        ``shape``, ``tiles``, ``tiles_reused``, ``pairs``, ``rays`` (of the tiles
        computed in this run), ``method`` (the one the computed tiles used),
        ``mean``, ``nodata_fraction``, ``tif``, ``png``.
    """
    if tile_cells < 256 or tile_cells % 256:
        raise InputError(f"tile size must be a multiple of 256 cells, got {tile_cells}")
    if mode not in MODE_LABELS:
        raise InputError(f"visibility mode must be 'fraction' or 'count', got {mode!r}")
    x, y, transform = raster_grid(area, resolution_m)
    job = _Job(source, np.asarray(waypoints, float), x, y, float(target_height_m), mode,
               sensor, unknown, method)  # fmt: skip
    target = out.given[0] if isinstance(out, OutputFiles) else Path(out)
    png = preview_path(target)
    declared = out if isinstance(out, OutputFiles) else map_outputs(target, inputs)
    with output_files(declared) as files:
        parts = target.with_name(target.name + ".parts")
        key = job.key()
        stamp = parts / "map.json"
        if parts.is_dir() and (not stamp.is_file() or json.loads(stamp.read_text())["key"] != key):
            shutil.rmtree(parts)  # another map's tiles
        parts.mkdir(parents=True, exist_ok=True)
        stamp.write_text(json.dumps({"key": key}))
        todo = tiles(len(y), len(x), tile_cells)
        part_of = {t: str(parts / f"r{t[0][0]}_c{t[1][0]}.npy") for t in todo}
        done = [t for t in todo if Path(part_of[t]).is_file()]
        profile = {
            "driver": "GTiff", "width": len(x), "height": len(y), "count": 1, "dtype": "float32",
            "crs": rasterio.crs.CRS.from_wkt(CRS.from_user_input(crs).to_wkt()),
            "transform": transform, "nodata": np.nan, "compress": "deflate", "predictor": 3,
            "tiled": True, "blockxsize": 256, "blockysize": 256, "BIGTIFF": "IF_SAFER",
        }  # fmt: skip
        staging, cog = parts / "staging.tif", parts / "map.cog.tif"
        with rasterio.open(staging, "w", **profile) as dst:
            stats = _assemble(dst, job, part_of, done, client, scheduler, n_workers, progress)
            dst.set_band_description(1, MODE_LABELS[mode])
            dst.update_tags(mode=mode, **{k: str(v) for k, v in (tags or {}).items()})
        rasterio.shutil.copy(
            staging, cog, driver="COG", COMPRESS="DEFLATE", PREDICTOR="YES", BLOCKSIZE=256,
            OVERVIEWS="AUTO", RESAMPLING="AVERAGE", BIGTIFF="IF_SAFER",
        )  # fmt: skip
        # the preview from the COG's overviews, then the COG itself moved into place
        files.write(
            {
                png: lambda p: _preview(cog, p, mode, target.name),
                target: lambda p: os.replace(cog, p),
            }
        )
        shutil.rmtree(parts)
    cells = len(x) * len(y)
    return {
        "tif": str(target),
        "png": str(png),
        "shape": [len(y), len(x)],
        "tiles": len(todo),
        "tiles_reused": len(done),
        "pairs": stats["pairs"],
        "rays": stats["rays"],
        "method": stats["method"] or method,
        "mean": stats["sum"] / stats["finite"] if stats["finite"] else None,
        "nodata_fraction": 1.0 - stats["finite"] / cells,
    }


def _assemble(
    dst: rasterio.io.DatasetWriter,
    job: _Job,
    part_of: dict,
    done: list,
    client: Client | None,
    scheduler: str | None,
    n_workers: int | None,
    progress: bool,
) -> dict[str, Any]:
    """Write every tile into ``dst``: the saved ones, then the others as Dask computes them.

    Returns the rays and pairs of the computed tiles, the method they used
    (None when every tile was saved) and the sum and count of the finite cells.
    """
    stats: dict[str, Any] = {"pairs": 0, "rays": 0, "method": None, "sum": 0.0, "finite": 0}

    def put(rows: tuple, cols: tuple) -> None:
        values = np.load(part_of[(rows, cols)])
        dst.write(values, 1, window=Window(cols[0], rows[0], cols[1] - cols[0], rows[1] - rows[0]))
        finite = values[np.isfinite(values)]
        stats["sum"] += float(finite.sum(dtype=np.float64))
        stats["finite"] += finite.size

    pending = [t for t in part_of if t not in set(done)]
    with contextlib.ExitStack() as stack:
        bar = stack.enter_context(tqdm(total=len(part_of), unit="tile", disable=not progress))
        for rows, cols in done:
            put(rows, cols)
            bar.update(1)
        if pending:
            if client is None:
                client = open_client(stack, scheduler, n_workers, SCHEDULER_TIMEOUT_S)
            from distributed import as_completed

            futures = [client.submit(map_tile, job, r, c, part_of[(r, c)], pure=False)
                       for r, c in pending]  # fmt: skip
            for future in as_completed(futures):
                rows, cols, rays, pairs, used = future.result()
                stats["rays"] += rays
                stats["pairs"] += pairs
                stats["method"] = used  # the World's, the same for every tile
                put(rows, cols)
                bar.update(1)
    return stats


def _preview(cog: Path, png: Path, mode: Mode, of: str) -> None:
    """The PNG preview of a COG map, read from a coarse overview level (at most ~2048 px)."""
    with rasterio.open(cog) as ds:
        factor = max(1, int(np.ceil(max(ds.width, ds.height) / 2048)))
        small = ds.read(1, out_shape=(max(1, ds.height // factor), max(1, ds.width // factor)))
        small_transform = ds.transform * ds.transform.scale(ds.width / small.shape[1],
                                                            ds.height / small.shape[0])  # fmt: skip
    write_visibility_png(png, small, small_transform, mode=mode, of=of)
