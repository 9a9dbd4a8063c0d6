"""Visibility maps as files: the float32 GeoTIFF (through the output writer) and its PNG preview.

Computed by :mod:`geotrack.maps.raster`; the preview is drawn by
:mod:`geotrack.maps.preview` (re-exported here).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from affine import Affine
from numpy.typing import ArrayLike
from pyproj import CRS

from geotrack.errors import InputError
from geotrack.io.geotiff import write_geotiff
from geotrack.maps.preview import (
    MODE_LABELS,
    Mode,
    PreviewMarks,
    is_preview_of,
    write_visibility_png,
)
from geotrack.outputs import Inputs, OutputFiles, Writer, side_path

__all__ = [
    "MODE_LABELS",
    "Mode",
    "is_preview_of",
    "map_outputs",
    "preview_path",
    "write_visibility_geotiff",
    "write_visibility_png",
]


def write_visibility_geotiff(
    path: str | os.PathLike,
    values: np.ndarray,
    transform: Affine,
    crs: CRS | str,
    *,
    mode: Mode = "fraction",
    tags: dict | None = None,
    preview: bool = True,
    orbit: tuple[ArrayLike, float] | None = None,
    inputs: Inputs | None = None,
    marks: PreviewMarks | None = None,
) -> Path:
    """Write a visibility map as a float32 GeoTIFF (and a PNG preview).

    The GeoTIFF is :func:`geotrack.io.geotiff.write_geotiff`'s compressed layout
    (DEFLATE, tiled, internal averaged overviews), NaN as nodata, in ``crs``.
    Both files are written to temporary names, then renamed into place
    (:class:`geotrack.outputs.OutputFiles`); neither may replace an input.

    Parameters
    ----------
    path : path-like
        Output ``.tif``.
    values : ndarray (rows, cols)
        Cell values (NaN = nodata), as from :func:`geotrack.maps.visibility.visibility_map`.
    transform : Affine
        Pixel → CRS transform.
    crs : pyproj.CRS or str
        CRS of the map (the World CRS).
    mode : {"fraction", "count"}
        What the values are (band description, colour bar label and range).
    tags : dict or None
        Extra metadata stored as GeoTIFF tags (orbit parameters, ...).
    preview : bool
        Also write :func:`preview_path` (``v.tif.png``): the map with a colour bar
        (:func:`geotrack.maps.preview.write_visibility_png`); a file there that is
        not geotrack's preview of ``path`` is refused, never replaced.
    orbit : ((x, y), radius_m) or None
        Orbit centre and radius (m, CRS) to draw on the preview.
    inputs : mapping of parameter name to path, optional
        Input files that neither output may replace.
    marks : PreviewMarks, optional
        Target, UAVs, hillshade and basemap of the preview
        (:func:`geotrack.maps.preview.write_visibility_png`).

    Returns
    -------
    Path
        ``path``.
    """
    if mode not in MODE_LABELS:
        raise InputError(f"visibility mode must be 'fraction' or 'count', got {mode!r}")
    data = np.asarray(values, np.float32)
    target = Path(path)
    writers: dict[str | os.PathLike, Writer] = {
        target: lambda p: write_geotiff(
            p,
            data,
            transform,
            CRS.from_user_input(crs),
            nodata=np.nan,
            compress=True,
            description=MODE_LABELS[mode],
            tags={"mode": mode, **(tags or {})},
            overviews=True,
        )
    }
    if preview:
        writers[preview_path(target)] = lambda p: write_visibility_png(
            p, data, transform, mode=mode, orbit=orbit, marks=marks, of=target.name
        )
    with map_outputs(target, inputs, preview=preview) as files:
        files.write(writers)
    return target


def map_outputs(tif: str | os.PathLike, inputs: Inputs | None = None, *,
                preview: bool = True) -> OutputFiles:  # fmt: skip
    """The outputs of a map ``tif``: it and its preview (not entered; its
    :meth:`~geotrack.outputs.OutputFiles.check` refuses collisions before any work)."""
    target = Path(tif)
    png = preview_path(target)
    owned = {png: lambda p: is_preview_of(p, target.name)}
    return OutputFiles([target, png] if preview else [target], inputs=inputs, owned=owned)


def preview_path(tif: str | os.PathLike) -> Path:
    """The PNG preview of the map ``tif``: ``v.tif`` -> ``v.tif.png`` (:func:`side_path`)."""
    return side_path(tif, ".png")
