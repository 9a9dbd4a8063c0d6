"""Writing single-band GeoTIFFs: one writer for DEMs, scenario terrain and visibility maps."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import rasterio
import rasterio.io
from affine import Affine
from numpy.typing import ArrayLike
from pyproj import CRS
from rasterio.enums import Resampling

#: Side (cells) of the tiles of a compressed GeoTIFF.
TILE_SIZE = 256
#: Overviews are halved until their longer side is under this many cells.
OVERVIEW_MIN_SIZE = 128


def overview_factors(rows: int, cols: int) -> list[int]:
    """Decimation factors 2, 4, 8, ... down to :data:`OVERVIEW_MIN_SIZE` cells.

    Parameters
    ----------
    rows, cols : int
        Raster size (cells).

    Returns
    -------
    list of int
        The factors, empty for a raster smaller than ``2 * OVERVIEW_MIN_SIZE``.
    """
    factors: list[int] = []
    while max(rows, cols) / (2 ** (len(factors) + 1)) >= OVERVIEW_MIN_SIZE:
        factors.append(2 ** (len(factors) + 1))
    return factors


def write_geotiff(
    path: str | os.PathLike,
    band: ArrayLike,
    transform: Affine,
    crs: CRS | str | None,
    *,
    nodata: float | None = None,
    dtype: str = "float32",
    compress: bool = False,
    zlevel: int | None = None,
    description: str | None = None,
    tags: dict[str, object] | None = None,
    overviews: bool = False,
) -> Path:
    """Write one raster band as a GeoTIFF (to ``path`` itself: callers choose atomicity).

    Parameters
    ----------
    path : path-like
        Output file.
    band : array_like (rows, cols)
        Cell values, north-up (row 0 is the northern edge).
    transform : Affine
        Pixel -> CRS transform (rasterio convention).
    crs : pyproj.CRS, str or None
        CRS of the raster (a pyproj CRS, or anything rasterio accepts, e.g.
        ``"EPSG:32611"`` or WKT); None writes a raster without one.
    nodata : float or None
        Nodata value recorded in the file (NaN allowed); None records none.
    dtype : str
        Cell data type written.
    compress : bool
        DEFLATE with the floating-point (or, for integers, horizontal)
        predictor, tiled :data:`TILE_SIZE` x :data:`TILE_SIZE`, BigTIFF when
        needed: the layout QGIS opens fast. Otherwise stripped and uncompressed.
    zlevel : int or None
        DEFLATE level (GDAL's default 6 when None).
    description : str or None
        Description of the band.
    tags : dict or None
        Metadata tags (values written as text).
    overviews : bool
        Build internal averaged overviews (:func:`overview_factors`).

    Returns
    -------
    Path
        ``path``.
    """
    data = np.asarray(band).astype(dtype, copy=False)
    rows, cols = data.shape
    profile: dict[str, object] = {
        "driver": "GTiff",
        "width": cols,
        "height": rows,
        "count": 1,
        "dtype": dtype,
        "transform": transform,
    }
    if crs is not None:
        profile["crs"] = rasterio.crs.CRS.from_user_input(
            crs.to_wkt() if isinstance(crs, CRS) else crs
        )
    if nodata is not None:
        profile["nodata"] = nodata
    if compress:
        floating = np.issubdtype(data.dtype, np.floating)
        profile.update(
            compress="deflate",
            predictor=3 if floating else 2,
            tiled=True,
            blockxsize=TILE_SIZE,
            blockysize=TILE_SIZE,
            BIGTIFF="IF_SAFER",
        )
        if zlevel is not None:
            profile["zlevel"] = zlevel
    factors = overview_factors(rows, cols) if overviews else []
    # Made in memory, then written by Python: a write the disk cannot hold is one OSError
    # (ENOSPC), never a truncated file GDAL keeps quiet about (libtiff prints to stderr).
    with rasterio.io.MemoryFile() as memory:
        with memory.open(**profile) as dst:
            dst.write(data, 1)
            if description is not None:
                dst.set_band_description(1, description)
            if tags:
                dst.update_tags(**{k: str(v) for k, v in tags.items()})
            if factors:
                dst.build_overviews(factors, Resampling.average)
                dst.update_tags(ns="rio_overview", resampling="average")
        with open(path, "wb") as f:
            f.write(memory.getbuffer())
    return Path(path)
