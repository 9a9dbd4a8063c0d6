"""Map backgrounds from local files: a basemap GeoTIFF, and the hillshade of a DEM.

:func:`read_basemap` reads a local GeoTIFF (an orthophoto, a scanned map, a
rendered tile mosaic: RGB, RGBA or one grey band, any CRS) reprojected onto a
grid over a figure's extent in the World CRS; nothing is fetched from the
network (URLs and GDAL's network file systems are refused). :func:`hillshade`
shades a height grid (Horn's slope, one light from the north-west), so that
slopes and dead ground read at a glance under a map.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from affine import Affine

from geotrack.errors import InputError

#: Largest side (pixels) of a basemap grid.
MAX_BASEMAP_PX = 1200
#: Direction (degrees clockwise from north) and elevation (degrees) of the hillshade's light.
LIGHT_AZIMUTH_DEG = 315.0
LIGHT_ALTITUDE_DEG = 45.0


@dataclass(frozen=True)
class Basemap:
    """A background image on a grid of the World CRS.

    Attributes
    ----------
    rgba : ndarray (rows, cols, 4) float
        Colours in 0..1, row 0 at the north edge; alpha 0 where the file has
        no data or does not reach.
    extent : (xmin, xmax, ymin, ymax)
        Edges of the grid (m, World CRS), as matplotlib's ``imshow`` takes them.
    """

    rgba: np.ndarray
    extent: tuple[float, float, float, float]


def _local_file(path: str | os.PathLike) -> Path:
    text = os.fspath(path)
    if "://" in text or text.startswith("/vsi"):
        raise InputError(
            f"{text}: a basemap must be a local file (nothing is fetched from the network)",
            params=("basemap",),
        )
    p = Path(text)
    if not p.is_file():
        raise InputError(f"{p}: basemap file not found", params=("basemap",))
    return p


def check_basemap(path: str | os.PathLike, crs: object, extent: tuple[float, ...]) -> None:
    """Refuse a basemap that is not a local georeferenced raster over ``extent``.

    Cheap (the file's header only): called before a long computation whose
    figure :func:`read_basemap` will draw on it.

    Parameters
    ----------
    path : path-like
        The basemap GeoTIFF.
    crs : CRS-like
        The World CRS.
    extent : (xmin, ymin, xmax, ymax)
        The figure's area (m, World CRS).

    Raises
    ------
    InputError
        Not a local file, not a raster, no CRS, or no pixel over ``extent``.
    """
    import rasterio
    from rasterio.errors import RasterioIOError
    from rasterio.warp import transform_bounds

    p = _local_file(path)
    try:
        with rasterio.open(p) as src:
            if src.crs is None:
                raise InputError(f"{p}: the basemap has no CRS", params=("basemap",))
            w, s, e, n = transform_bounds(src.crs, crs, *src.bounds, densify_pts=21)
    except RasterioIOError as exc:
        raise InputError(f"{p}: not a readable raster ({exc})", params=("basemap",)) from None
    xmin, ymin, xmax, ymax = (float(v) for v in extent)
    if not (np.isfinite([w, s, e, n]).all() and w < xmax and e > xmin and s < ymax and n > ymin):
        raise InputError(
            f"{p}: the basemap does not overlap the map's area (it lies elsewhere, or its CRS "
            "is wrong)",
            params=("basemap",),
        )


def read_basemap(
    path: str | os.PathLike,
    crs: object,
    extent: tuple[float, float, float, float],
    max_px: int = MAX_BASEMAP_PX,
) -> Basemap:
    """A local GeoTIFF reprojected onto a grid over ``extent`` (bilinear).

    Parameters
    ----------
    path : path-like
        GeoTIFF with 3 (RGB) or 4 (RGBA) bands of 8-bit colours, or one band
        (drawn in grey, stretched between its 2nd and 98th percentiles); any CRS.
    crs : CRS-like
        The World CRS.
    extent : (xmin, ymin, xmax, ymax)
        Area to cover (m, World CRS).
    max_px : int
        Largest side of the grid (pixels); the cells are square.

    Returns
    -------
    Basemap

    Raises
    ------
    InputError
        Not a local file, not a raster, no CRS, or an unusable band count.
    """
    import rasterio
    from rasterio.errors import RasterioIOError
    from rasterio.warp import Resampling, reproject

    p = _local_file(path)
    xmin, ymin, xmax, ymax = (float(v) for v in extent)
    cell = max(xmax - xmin, ymax - ymin) / max_px
    cols, rows = max(1, round((xmax - xmin) / cell)), max(1, round((ymax - ymin) / cell))
    transform = Affine(cell, 0.0, xmin, 0.0, -cell, ymax)
    try:
        with rasterio.open(p) as src:
            if src.crs is None:
                raise InputError(f"{p}: the basemap has no CRS", params=("basemap",))
            if src.count not in (1, 3, 4):
                raise InputError(
                    f"{p}: a basemap needs 1, 3 or 4 bands, not {src.count}", params=("basemap",)
                )
            bands = np.full((src.count, rows, cols), np.nan, dtype=np.float64)
            for b in range(src.count):
                reproject(
                    rasterio.band(src, b + 1), bands[b], dst_transform=transform, dst_crs=crs,
                    dst_nodata=np.nan, resampling=Resampling.bilinear,
                )  # fmt: skip
            scale = 255.0 if src.dtypes[0] == "uint8" else None
    except RasterioIOError as exc:
        raise InputError(f"{p}: not a readable raster ({exc})", params=("basemap",)) from None
    known = np.isfinite(bands).all(axis=0)
    rgba = np.zeros((rows, cols, 4))
    if len(bands) == 1:
        grey = bands[0]
        lo, hi = np.nanpercentile(grey, [2, 98]) if known.any() else (0.0, 1.0)
        rgba[..., :3] = np.clip((grey - lo) / max(hi - lo, 1e-12), 0, 1)[..., None]
    else:
        rgba[..., : len(bands)] = np.moveaxis(bands, 0, -1) / (scale or np.nanmax(bands))
        if len(bands) == 3:
            rgba[..., 3] = 1.0
    rgba[~known] = 0.0
    edges = (xmin, xmin + cols * cell, ymax - rows * cell, ymax)
    return Basemap(np.clip(np.nan_to_num(rgba), 0.0, 1.0), edges)


def hillshade(
    z: np.ndarray,
    cell_m: float,
    azimuth_deg: float = LIGHT_AZIMUTH_DEG,
    altitude_deg: float = LIGHT_ALTITUDE_DEG,
) -> np.ndarray:
    """Shaded relief of a height grid: 1 facing the light, 0 turned away (NaN stays NaN).

    Parameters
    ----------
    z : ndarray (rows, cols)
        Heights (m), row 0 at the north edge, square cells.
    cell_m : float
        Cell size (m).
    azimuth_deg, altitude_deg : float
        Direction of the light (degrees clockwise from north) and its
        elevation above the horizon (degrees).

    Returns
    -------
    ndarray (rows, cols)
        ``cos(zenith) cos(slope) + sin(zenith) sin(slope) cos(azimuth - aspect)``,
        clipped to 0..1 — the standard hillshade (Horn's gradient by central
        differences).
    """
    dz_dy, dz_dx = np.gradient(np.asarray(z, dtype=float), cell_m)
    dz_dnorth = -dz_dy  # rows grow southwards
    slope = np.arctan(np.hypot(dz_dx, dz_dnorth))
    aspect = np.arctan2(-dz_dx, -dz_dnorth)  # direction the slope faces, from north, clockwise
    zenith = np.radians(90.0 - altitude_deg)
    azimuth = np.radians(azimuth_deg)
    shade = np.cos(zenith) * np.cos(slope) + np.sin(zenith) * np.sin(slope) * np.cos(
        azimuth - aspect
    )
    return np.clip(shade, 0.0, 1.0)
