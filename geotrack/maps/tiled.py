"""City-wide visibility maps: tiles computed on Dask, written as one Cloud-Optimised GeoTIFF.

The map's grid (:class:`geotrack.maps.raster.MapGrid`) is cut into square
tiles of ``tile_cells`` cells. Each tile is one Dask task: its worker
rebuilds the World once (:meth:`World.from_source` of the client World's
:attr:`~World.source`, shared per process) and maps
the tile's cells with :func:`geotrack.maps.raster.cell_values` on the tile's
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
import hashlib
import json
import os
import shutil
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rasterio
import rasterio.shutil
from affine import Affine
from pyproj import CRS
from rasterio.windows import Window

from geotrack.batch.runner import Task, connect, run_tasks
from geotrack.errors import GeotrackWarning, InputError
from geotrack.maps.files import map_outputs, preview_path
from geotrack.maps.raster import (
    MODE_LABELS,
    MapGrid,
    Method,
    Mode,
    SeenOptions,
    cell_values,
    write_visibility_png,
)
from geotrack.outputs import Inputs, OutputFiles, output_files
from geotrack.outputs.atomic import atomic_path
from geotrack.world.source import WorldSource

if TYPE_CHECKING:
    from distributed import Client


#: Cells per side of a tile (a multiple of the GeoTIFF's 256-cell blocks).
TILE_CELLS = 1024
#: Maps with more cells than this (4 km² at 1 m) are computed in tiles on Dask
#: (:func:`geotrack.maps.visibility.write_visibility_map`).
TILED_MIN_CELLS = 4_000_000
#: A tile: its row and column ranges in the map's grid.
Tile = tuple[tuple[int, int], tuple[int, int]]
#: Seconds to wait for a Dask scheduler given by its address.
SCHEDULER_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class _Job:
    """One map: what every tile task needs (pickled to the workers)."""

    source: WorldSource
    waypoints: np.ndarray
    x: np.ndarray
    y: np.ndarray
    seen: SeenOptions
    mode: Mode
    method: Method

    def key(self) -> str:
        """Fingerprint of the map: parts saved under another key are not reused."""
        h = hashlib.sha256()
        meta = asdict(self.source) | asdict(self.seen) | {"mode": self.mode, "method": self.method}
        h.update(json.dumps(meta, sort_keys=True, default=str).encode())
        for a in (self.waypoints, self.x, self.y):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        return h.hexdigest()


def map_tile(job: _Job, rows: tuple[int, int], cols: tuple[int, int], part: str) -> tuple:
    """Map one tile and save it as ``part`` (.npy, atomically).

    Returns ``(rows, cols, rays, pairs, method)``: its window, the rays cast,
    the cell x UAV position pairs and the method used.
    """
    from geotrack.world import World

    world = World.from_source(job.source, shared=True)
    info: dict = {}
    values = cell_values(
        world, job.x[cols[0] : cols[1]], job.y[rows[0] : rows[1]], job.waypoints, job.seen,
        mode=job.mode, method=job.method, info=info,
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


def tiled_map(
    source: WorldSource,
    crs: CRS | str,
    waypoints: np.ndarray,
    seen: SeenOptions,
    grid: MapGrid,
    out: str | os.PathLike | OutputFiles,
    *,
    mode: Mode = "fraction",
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

    Called by :func:`geotrack.maps.visibility.write_visibility_map` for maps of
    more than :data:`TILED_MIN_CELLS` cells.

    Parameters
    ----------
    source : WorldSource
        How the workers build the World (:attr:`World.source`).
    crs : CRS-like
        The World CRS (of ``waypoints`` and ``grid``).
    waypoints : ndarray (n_steps, n_uavs, 3)
        UAV positions (m).
    seen : SeenOptions
        Target height, sensor, coverage policy.
    grid : MapGrid
        The map's cells.
    out : path-like or OutputFiles
        Output ``.tif`` (its ``.png`` preview is written beside it); finished
        tiles are kept in ``<out>.parts/`` until the file is written, and
        reused by a rerun of the same map (a damaged one is said and computed
        again). Both files are written through
        :class:`geotrack.outputs.OutputFiles` (locked for the whole run,
        renamed into place at the end), or through the entered ``out``.
    mode, method :
        As :func:`geotrack.maps.raster.cell_values`.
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
    x, y, transform = grid.cells()
    job = _Job(source, np.asarray(waypoints, float), x, y, seen, mode, method)
    target = out.given[0] if isinstance(out, OutputFiles) else Path(out)
    png = preview_path(target)
    declared = out if isinstance(out, OutputFiles) else map_outputs(target, inputs)
    with output_files(declared) as files, contextlib.ExitStack() as stack:
        parts = target.with_name(target.name + ".parts")
        key = job.key()
        todo = tiles(len(y), len(x), tile_cells)
        part_of = {t: parts / f"r{t[0][0]}_c{t[1][0]}.npy" for t in todo}
        ours = _stamp(parts) == key
        done = _saved_tiles(part_of) if ours else []
        if len(done) < len(todo):  # before anything is written: a bad scheduler changes nothing
            client, _ = connect(stack, client, scheduler, n_workers, SCHEDULER_TIMEOUT_S)
        if parts.is_dir() and not ours:
            shutil.rmtree(parts)  # another map's tiles
        parts.mkdir(parents=True, exist_ok=True)
        (parts / "map.json").write_text(json.dumps({"key": key}))
        profile = {
            "driver": "GTiff", "width": len(x), "height": len(y), "count": 1, "dtype": "float32",
            "crs": rasterio.crs.CRS.from_wkt(CRS.from_user_input(crs).to_wkt()),
            "transform": transform, "nodata": np.nan, "compress": "deflate", "predictor": 3,
            "tiled": True, "blockxsize": 256, "blockysize": 256, "BIGTIFF": "IF_SAFER",
        }  # fmt: skip
        staging, cog = parts / "staging.tif", parts / "map.cog.tif"
        with rasterio.open(staging, "w", **profile) as dst:
            stats = _assemble(dst, job, part_of, done, client, progress)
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


def _stamp(parts: Path) -> str | None:
    """The key of the map whose tiles ``parts`` holds (None: none, or unreadable)."""
    try:
        key = json.loads((parts / "map.json").read_text())["key"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return key if isinstance(key, str) else None


def _saved_tiles(part_of: dict[Tile, Path]) -> list[Tile]:
    """The tiles saved by an earlier run of the same map, each checked.

    A tile file that cannot be read or holds another shape or type than its
    tile's is said (one warning naming it) and computed again.
    """
    done = []
    for (rows, cols), path in part_of.items():
        if not path.is_file():
            continue
        shape = (rows[1] - rows[0], cols[1] - cols[0])
        try:
            values = np.load(path, allow_pickle=False)
            good = values.shape == shape and values.dtype == np.float32
        except (OSError, ValueError, EOFError):
            good = False
        if good:
            done.append((rows, cols))
        else:
            warnings.warn(
                GeotrackWarning(f"{path}: not a tile of this map (damaged); computed again"),
                stacklevel=3,
            )
    return done


def _assemble(
    dst: rasterio.io.DatasetWriter,
    job: _Job,
    part_of: dict[Tile, Path],
    done: list[Tile],
    client: Client | None,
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

    for rows, cols in done:
        put(rows, cols)

    def computed(result: tuple) -> None:
        rows, cols, rays, pairs, used = result
        stats["rays"] += rays
        stats["pairs"] += pairs
        stats["method"] = used  # the World's, the same for every tile
        put(rows, cols)

    pending = [t for t in part_of if t not in set(done)]
    if pending:
        assert client is not None
        tasks = [Task(map_tile, (job, r, c, str(part_of[(r, c)]))) for r, c in pending]
        run_tasks(
            client, tasks, computed, progress=progress, total=len(part_of), done=len(done),
            unit="tile",
        )  # fmt: skip
    return stats


def _preview(cog: Path, png: Path, mode: Mode, of: str) -> None:
    """The PNG preview of a COG map, read from a coarse overview level (at most ~2048 px)."""
    with rasterio.open(cog) as ds:
        factor = max(1, int(np.ceil(max(ds.width, ds.height) / 2048)))
        small = ds.read(1, out_shape=(max(1, ds.height // factor), max(1, ds.width // factor)))
        small_transform = ds.transform @ Affine.scale(ds.width / small.shape[1],
                                                      ds.height / small.shape[0])  # fmt: skip
    write_visibility_png(png, small, small_transform, mode=mode, of=of)
