"""Rasters read into a :class:`~geotrack.io.terrain.Terrain`: windowed, reprojected, budgeted.

:func:`read_surface` reads a GeoTIFF surface (DEM or DSM) in any CRS, only in
the window the World needs (a box in any CRS), at its own or a coarser cell
size (overviews), reprojected into the World CRS, nodata holes filled; a
window whose surface would need more than the memory budget is refused with
its size and what fits. :func:`read_dem` is the DEM case; a DSM is
``read_surface(path, kind="DSM")``, whose merged cells take the *maximum*
(no obstacle is lowered).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Literal, TypedDict

import numpy as np
import rasterio
import rasterio.errors
import rasterio.fill
import rasterio.transform
import rasterio.vrt
import rasterio.warp
import rasterio.windows
from numpy.typing import NDArray
from pyproj import CRS
from rasterio.enums import ColorInterp, Resampling
from rasterio.transform import Affine
from scipy import ndimage

from geotrack.crs import (
    LONLAT,
    bbox_in_crs,
    check_units,
    crs_label,
    estimate_utm_crs,
    parse_crs,
    require_projected,
)
from geotrack.errors import GeotrackWarning, InputError, fmt_number
from geotrack.io.report import LoadReport
from geotrack.io.terrain import Terrain
from geotrack.limits import budget_note, memory_budget

if TYPE_CHECKING:
    from typing_extensions import Unpack

#: Peak memory (bytes) per raster cell of a surface in a World: the float64 grid, its
#: mesh, Open3D's float32 copies and Embree's BVH (measured 290-380 B per cell on DEMs
#: of 1-4 million cells).
BYTES_PER_CELL = 320

#: The heights (m) a surface of the Earth's land and buildings can have: from below the
#: Dead Sea shore (-430 m) to above Everest (8,849 m). Cells beyond them are no-data values
#: a file does not declare (-9999, -32768, 1e30, the float32 maximum), not heights.
PLAUSIBLE_HEIGHT_M = (-1000.0, 9000.0)

#: What a height raster is: ground heights (``"DEM"``) or the first surface (``"DSM"``).
SurfaceKind = Literal["DEM", "DSM"]

#: Resampling of each kind of surface read decimated or reprojected (:func:`read_surface`).
RESAMPLING: dict[SurfaceKind, Resampling] = {"DEM": Resampling.bilinear, "DSM": Resampling.max}

#: Nodata holes whose cells all lie within this many cells of valid data are
#: filled by :func:`read_dem`; a larger interior hole is an error.
MAX_FILL_CELLS = 10


def _fill_holes(
    data: NDArray[np.float64], name: str, report: LoadReport, kind: str = "DEM"
) -> NDArray[np.float64]:
    """Fill small interior no-data holes of ``data`` (NaN) in place; leave edge no-data NaN."""
    missing = np.isnan(data)
    if not missing.any():
        return data
    labels, _ = ndimage.label(missing, structure=np.ones((3, 3)))
    edge = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    hole = missing & ~np.isin(labels, edge[edge > 0])
    n_edge = int((missing & ~hole).sum())
    if n_edge:
        report.note(f"{kind} {name}: {n_edge} no-data cells at the edge left without terrain")
    if not hole.any():
        return data
    reach = float(ndimage.distance_transform_edt(hole).max())
    if reach > MAX_FILL_CELLS:
        raise InputError(
            f"{name}: {kind} has a no-data hole reaching {reach:.0f} cells from valid data "
            f"(at most {MAX_FILL_CELLS} can be filled)"
        )
    filled = rasterio.fill.fillnodata(
        np.where(missing, 0.0, data),
        mask=~missing,
        max_search_distance=MAX_FILL_CELLS + 1,
        smoothing_iterations=0,
    )
    data[hole] = filled[hole]
    report.note(f"{kind} {name}: {int(hole.sum())} no-data cells filled")
    return data


def _check_heights_raster(src, name: str, kind: str) -> None:
    """Refuse a raster that is not one band of heights (an RGB or palette image)."""
    if src.count != 1:
        raise InputError(
            f"{name}: {kind} has {src.count} bands (an image?); a {kind} is one band of heights (m)"
        )
    if src.colorinterp[0] == ColorInterp.palette or src.dtypes[0] == "bool":
        raise InputError(f"{name}: {kind} is a colour image, not a band of heights (m)")


def _sorted_bounds(bounds) -> tuple[float, float, float, float]:
    """``(west, south, east, north)`` of any corners (a south-up raster's come reversed)."""
    x0, y0, x1, y1 = (float(v) for v in bounds)
    return min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)


def _heights(band: np.ma.MaskedArray, name: str, kind: str, declared: bool,
             report: LoadReport) -> NDArray[np.float64]:  # fmt: skip
    """Band values as heights (m), NaN where there is none: the declared no-data, NaN,
    infinities, and (counted as repaired) heights beyond :data:`PLAUSIBLE_HEIGHT_M` —
    the undeclared no-data values of many files, such as int16's -32768."""
    data = np.ma.filled(band.astype(np.float64), np.nan)
    with np.errstate(invalid="ignore"):
        infinite = np.isinf(data)
        lo, hi = PLAUSIBLE_HEIGHT_M
        beyond = np.isfinite(data) & ((data < lo) | (data > hi))
    for n, what in (
        (int(infinite.sum()), "infinite"),
        (int(beyond.sum()), f"beyond {lo:g} .. {hi:g} m"),
    ):
        if n:
            tag = "" if declared else " (no no-data value declared)"
            report.repair(f"{kind} {name}: cells {what} taken as no-data{tag}", n)
    data[infinite | beyond] = np.nan
    return data


def surface_bytes(n_cells: int) -> int:
    """Peak memory (bytes) of a raster surface of ``n_cells`` cells in a World.

    :data:`BYTES_PER_CELL` per cell: the float64 grid, its mesh (vertices,
    two triangles per cell), their float32 copies in Open3D and Embree's BVH.
    """
    return int(n_cells) * BYTES_PER_CELL


def _size(n_bytes: float) -> str:
    """``n_bytes`` in GiB (or MiB below 0.1 GiB), for messages."""
    if n_bytes >= 0.1 * 2**30:
        return f"{n_bytes / 2**30:.1f} GiB"
    return f"{n_bytes / 2**20:.1f} MiB"


def _budget_error(name: str, kind: str, shape: tuple[int, int], max_bytes: int) -> InputError:
    """The refusal of a raster window of ``shape`` (rows, cols) over the memory budget."""
    rows, cols = shape
    fits = max(max_bytes // BYTES_PER_CELL, 0)
    side = int(np.sqrt(fits))
    return InputError(
        f"{name}: the {kind} window is {cols:,} x {rows:,} cells "
        f"({_size(surface_bytes(rows * cols))} as a surface), more than the memory "
        f"budget of {_size(max_bytes)} {budget_note()}, which fits about {fits:,} cells "
        f"({side:,} x {side:,}): read a smaller area or at a coarser resolution"
    )


def _pixel_window(src, bbox, bbox_crs, src_crs: CRS, name: str, kind: str, area: str | None):
    """The window of ``src`` over ``bbox`` plus one cell of margin (all of it without).

    The box's corners are taken into pixel coordinates through the inverse of the
    file's geotransform, so north-up, south-up and rotated rasters are alike.
    """
    if bbox is None:
        return rasterio.windows.Window(0, 0, src.width, src.height)
    west, south, east, north = bbox_in_crs(bbox, bbox_crs, src_crs)
    cols, rows = ~src.transform * (
        np.array([west, east, east, west]),
        np.array([south, south, north, north]),
    )
    c0 = max(int(np.floor(np.min(cols))) - 1, 0)
    r0 = max(int(np.floor(np.min(rows))) - 1, 0)
    c1 = min(int(np.ceil(np.max(cols))) + 1, src.width)
    r1 = min(int(np.ceil(np.max(rows))) + 1, src.height)
    if c1 - c0 < 2 or r1 - r0 < 2:
        where = area or f"the bbox {tuple(round(float(v), 6) for v in bbox)}"
        raise InputError(f"{name}: {kind} does not cover {where}")
    return rasterio.windows.Window(c0, r0, c1 - c0, r1 - r0)


def _read_band(
    src, src_crs: CRS, window, transform: Affine, shape: tuple[int, int], resampling: Resampling
):
    """Band 1 of ``src`` over ``window`` at ``shape`` (masked): decimated with
    ``resampling`` when ``shape`` is smaller than the window (GDAL reads the
    overviews then); the methods GDAL only offers when warping (``max``, ...)
    go through a :class:`rasterio.vrt.WarpedVRT` on the coarse grid."""
    if shape == (int(window.height), int(window.width)):
        return src.read(1, masked=True, window=window)
    if resampling.value < Resampling.max.value:  # nearest .. gauss: plain reads
        return src.read(1, masked=True, window=window, out_shape=shape, resampling=resampling)
    with rasterio.vrt.WarpedVRT(
        src, src_crs=src_crs, crs=src_crs, transform=transform, width=shape[1],
        height=shape[0], resampling=resampling,
    ) as vrt:  # fmt: skip
        return vrt.read(1, masked=True)


class RasterRead(TypedDict, total=False):
    """How much of a height raster is read, and how: the keywords :func:`read_surface` and
    :func:`read_dem` share, each optional.

    Attributes
    ----------
    bbox : (west, south, east, north) or None
        Read only the cells over this box (in ``bbox_crs``) plus one cell of
        margin. Default: the whole raster.
    bbox_crs : CRS-like
        CRS of ``bbox`` (default lon/lat degrees).
    resolution : float or None
        Cell size (m) wanted when it is coarser than the file's: the window is
        read decimated (GDAL then reads the file's overviews when it has them).
        Finer values are ignored.
    max_bytes : int or None
        Memory budget (bytes) of the surface (default
        :func:`geotrack.limits.memory_budget`).
    area : str or None
        What ``bbox`` is, for the message when the raster misses it
        (default ``"the bbox (...)"``).
    report : LoadReport or None
        Receives the file name and notes (window, reprojection, filled cells).
    """

    bbox: tuple[float, float, float, float] | None
    bbox_crs: object
    resolution: float | None
    max_bytes: int | None
    area: str | None
    report: LoadReport | None


def read_surface(
    path: str | os.PathLike,
    *,
    kind: SurfaceKind = "DEM",
    crs: object | None = None,
    file_crs: object | None = None,
    file_crs_params: tuple[str, ...] = ("file_crs",),
    resampling: Resampling | None = None,
    **read: Unpack[RasterRead],
) -> Terrain:
    """Read a single-band height raster (a DEM or a DSM) into a :class:`Terrain`.

    Only the window over ``bbox`` is read (a windowed read: a national
    60,000 x 60,000 cell raster costs what the window costs), optionally at a
    coarser ``resolution`` (GDAL then reads the file's overviews when it has
    them). A window whose surface would need more than ``max_bytes``
    (:func:`surface_bytes`) is refused before anything is read.

    Parameters
    ----------
    path : str or path-like
        GeoTIFF (or any raster GDAL reads) of heights (m); any CRS, including
        a custom WKT without an EPSG code. No-data cells (the file's nodata
        value, e.g. float32 max, or NaN) are masked.
    kind : str
        What the raster is (``"DEM"`` or ``"DSM"``), for messages and notes.
    crs : CRS-like, optional
        Target CRS (projected, metres). Default: the UTM zone of the window's
        lon/lat extent.
    file_crs : CRS-like, optional
        The CRS of a file that declares none (a file that declares one keeps
        it). A file with neither is refused: its CRS is never guessed.
    file_crs_params : tuple of str
        The parameters that say ``file_crs`` to the caller, named in that refusal.
    resampling : rasterio.enums.Resampling, optional
        Resampling of a decimated read and of the reprojection; default
        :data:`RESAMPLING` of ``kind`` (bilinear for a DEM, the maximum for a
        DSM: a coarser DSM lowers no obstacle).
    **read : RasterRead
        ``bbox``, ``bbox_crs``, ``resolution``, ``max_bytes``, ``area``, ``report``.

    Returns
    -------
    Terrain
        Reprojected at about the read resolution (no resampling when the file
        is already north-up in the target CRS); interior no-data holes within
        :data:`MAX_FILL_CELLS` cells of data are filled with
        :func:`rasterio.fill.fillnodata`.

    Raises
    ------
    InputError
        Missing file, not a raster, not georeferenced, no CRS and no
        ``file_crs``, coordinates that contradict the CRS, a window over the
        memory budget, a hole too large to fill, a ``bbox`` outside the raster,
        or fewer than 2 x 2 valid cells.
    """
    unknown = sorted(set(read) - RasterRead.__optional_keys__)
    if unknown:  # as for a named keyword: a misspelt one is an error, never ignored
        raise TypeError(f"read_surface() got unexpected keyword arguments {', '.join(unknown)}")
    bbox, bbox_crs = read.get("bbox"), read.get("bbox_crs", "EPSG:4326")
    resolution, area = read.get("resolution"), read.get("area")
    max_bytes = read.get("max_bytes")
    max_bytes = memory_budget() if max_bytes is None else max_bytes
    report = read.get("report")
    report = report if report is not None else LoadReport()
    resampling = RESAMPLING[kind] if resampling is None else resampling
    name = str(path)
    if not Path(path).is_file():
        raise InputError(f"{name}: no such file")
    if resolution is not None and not (np.isfinite(resolution) and resolution > 0):
        raise InputError(f"{name}: resolution must be a finite number of metres > 0")
    try:
        src = rasterio.open(path)
    except rasterio.errors.RasterioError:
        raise InputError(f"{name}: not a raster GDAL can read") from None
    with src:
        _check_heights_raster(src, name, kind)
        if src.crs is None and src.transform.is_identity and not src.gcps[0]:
            raise InputError(f"{name}: {kind} is not georeferenced (no CRS, no geotransform)")
        if src.crs is None and file_crs is None:
            raise InputError(
                f"{name}: {kind} has no CRS; say which it is in with "
                f"{' or '.join(file_crs_params)}",
                params=file_crs_params,
            )
        src_crs = CRS.from_user_input(src.crs) if src.crs is not None else parse_crs(file_crs, name)
        check_units(_sorted_bounds(src.bounds), src_crs, name)
        window = _pixel_window(src, bbox, bbox_crs, src_crs, name, kind, area)
        window_bounds = rasterio.windows.bounds(window, src.transform)
        if crs is not None:
            dst_crs = require_projected(parse_crs(crs, name), name)
        else:
            lonlat = rasterio.warp.transform_bounds(src_crs, LONLAT, *window_bounds)
            dst_crs = estimate_utm_crs(*lonlat)
        width, height = int(window.width), int(window.height)
        full = (src.width, src.height)
        if resolution is not None:
            native, _, _ = rasterio.warp.calculate_default_transform(
                src_crs, dst_crs, width, height, *_sorted_bounds(window_bounds)
            )
            factor = resolution / abs(native.a)
            if factor > 1.0:
                width = max(int(np.ceil(window.width / factor)), 2)
                height = max(int(np.ceil(window.height / factor)), 2)
            elif factor < 1.0 - 1e-6:
                text = (
                    f"{name}: raster_resolution {fmt_number(resolution)} m is finer than the "
                    f"{kind}'s {fmt_number(abs(native.a), 3)} m cells; read at its own cells"
                )
                report.note(text)
                warnings.warn(GeotrackWarning(text, params=("raster_resolution",)), stacklevel=2)
        if surface_bytes(width * height) > max_bytes:
            raise _budget_error(name, kind, (height, width), max_bytes)
        transform = src.window_transform(window) @ Affine.scale(
            window.width / width, window.height / height
        )
        try:
            band = _read_band(src, src_crs, window, transform, (height, width), resampling)
        except rasterio.errors.RasterioError as exc:
            cause = exc.__cause__ or exc.__context__ or exc  # GDAL's own message
            reason = " ".join(str(cause).split())
            raise InputError(
                f"{name}: {kind} cannot be read (truncated or corrupt?): {reason}"
            ) from None
        nodata_declared = src.nodata is not None
        data = _heights(band, name, kind, nodata_declared, report)
        src_bounds = _sorted_bounds(rasterio.transform.array_bounds(height, width, transform))
    report.sources.append(name)
    if (width, height) != full:
        report.note(f"{kind} {name}: read {width} x {height} cells of {full[0]} x {full[1]}")
    data = _fill_holes(data, name, report, kind)

    if dst_crs == src_crs and transform.b == 0 and transform.d == 0:
        dst, dst_transform = data, transform
    else:
        dst_transform, w, h = rasterio.warp.calculate_default_transform(
            src_crs, dst_crs, width, height, *src_bounds
        )
        if surface_bytes(w * h) > max_bytes:
            raise _budget_error(name, kind, (h, w), max_bytes)
        dst = np.full((h, w), np.nan)
        rasterio.warp.reproject(
            data,
            dst,
            src_transform=transform,
            src_crs=src_crs,
            src_nodata=np.nan,
            dst_transform=dst_transform,
            dst_crs=dst_crs,
            dst_nodata=np.nan,
            resampling=resampling,
        )
        label = crs_label(dst_crs, short=True)
        report.note(f"{kind} {name}: reprojected to {label} at {abs(dst_transform.a):.3g} m")
    h, w = dst.shape
    x = dst_transform.c + dst_transform.a * (np.arange(w) + 0.5)
    y = dst_transform.f + dst_transform.e * (np.arange(h) + 0.5)
    if dst_transform.a < 0:
        x, dst = x[::-1], dst[:, ::-1]
    if dst_transform.e < 0:
        y, dst = y[::-1], dst[::-1]
    if np.isfinite(dst).sum() < 4:
        raise InputError(
            f"{name}: {kind} has fewer than 2 x 2 valid cells (no-data, or heights beyond "
            f"{PLAUSIBLE_HEIGHT_M[0]:g} .. {PLAUSIBLE_HEIGHT_M[1]:g} m)"
        )
    return Terrain(x, y, np.ascontiguousarray(dst), dst_crs, source=name)


def read_dem(
    path: str | os.PathLike,
    *,
    crs: object | None = None,
    dem_crs: object | None = None,
    **read: Unpack[RasterRead],
) -> Terrain:
    """Read a single-band GeoTIFF DEM (ground heights) into a :class:`Terrain`.

    :func:`read_surface` with ``kind="DEM"`` and bilinear resampling: only
    the window over ``bbox`` is read, a window over ``max_bytes`` is refused.

    Parameters
    ----------
    path : str or path-like
        GeoTIFF of ground heights (m), any CRS; nodata aware.
    crs : CRS-like, optional
        Target CRS (projected, metres); default the UTM zone of the window.
    dem_crs : CRS-like, optional
        The CRS of a file that declares none; without it such a file is refused.
    **read : RasterRead
        ``bbox``, ``bbox_crs``, ``resolution``, ``max_bytes``, ``area``, ``report``.

    Returns
    -------
    Terrain

    Raises
    ------
    InputError
        As :func:`read_surface`.
    """
    return read_surface(
        path, kind="DEM", crs=crs, file_crs=dem_crs, file_crs_params=("dem_crs", "crs"), **read
    )
