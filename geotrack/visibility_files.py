"""Visibility maps as files: the float32 GeoTIFF (through the output writer) and its PNG preview.

Computed by :mod:`geotrack.viewshed`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from affine import Affine
from numpy.typing import ArrayLike
from pyproj import CRS
from rasterio.transform import array_bounds

from geotrack.atomic import atomic_path
from geotrack.errors import InputError
from geotrack.geotiff import write_geotiff
from geotrack.outputs import Inputs, Writer, output_files

if TYPE_CHECKING:
    pass

Mode = Literal["fraction", "count"]

#: Band description and colour-bar label of each cell value.
MODE_LABELS = {
    "fraction": "fraction of orbit waypoints with line of sight",
    "count": "mean number of UAVs with line of sight",
}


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
) -> Path:
    """Write a visibility map as a float32 GeoTIFF (and a PNG preview).

    The GeoTIFF is :func:`geotrack.geotiff.write_geotiff`'s compressed layout
    (DEFLATE, tiled, internal averaged overviews), NaN as nodata, in ``crs``.
    Both files are written to temporary names, then renamed into place
    (:class:`geotrack.outputs.OutputFiles`); neither may replace an input.

    Parameters
    ----------
    path : path-like
        Output ``.tif``.
    values : ndarray (rows, cols)
        Cell values (NaN = nodata), as from :func:`visibility_raster`.
    transform : Affine
        Pixel → CRS transform.
    crs : pyproj.CRS or str
        CRS of the map (the World CRS).
    mode : {"fraction", "count"}
        What the values are (band description, colour bar label and range).
    tags : dict or None
        Extra metadata stored as GeoTIFF tags (orbit parameters, ...).
    preview : bool
        Also write ``path`` with suffix ``.png``: the map with a colour bar.
    orbit : ((x, y), radius_m) or None
        Orbit centre and radius (m, CRS) to draw on the preview.
    inputs : mapping of parameter name to path, optional
        Input files that neither output may replace.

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
        writers[target.with_suffix(".png")] = lambda p: write_visibility_png(
            p, data, transform, mode=mode, orbit=orbit
        )
    with output_files(list(writers), inputs=inputs) as files:
        files.write(writers)
    return target


def write_visibility_png(
    path: str | os.PathLike,
    values: np.ndarray,
    transform: Affine,
    *,
    mode: Mode = "fraction",
    vmax: float | None = None,
    orbit: tuple[ArrayLike, float] | None = None,
) -> Path:
    """Write a PNG preview of a visibility map with a colour bar (atomic).

    Parameters
    ----------
    path : path-like
        Output ``.png``.
    values : ndarray (rows, cols)
        Cell values; NaN (buildings, no ground) is drawn grey.
    transform : Affine
        Pixel → CRS transform (axes are labelled in metres of the CRS).
    mode : {"fraction", "count"}
        Colour bar label; its range is 0..1 for ``"fraction"``.
    vmax : float or None
        Top of the colour scale; default 1 for ``"fraction"``, the largest
        value (at least 1) for ``"count"``.
    orbit : ((x, y), radius_m) or None
        Orbit centre and radius (m, CRS), drawn as a dashed red circle.

    Returns
    -------
    Path
        ``path``.
    """
    xmin, ymin, xmax, ymax = array_bounds(*values.shape, transform)
    if vmax is None:
        finite = values[np.isfinite(values)]
        vmax = 1.0 if mode == "fraction" or finite.size == 0 else max(1.0, float(finite.max()))
    from matplotlib import colormaps  # imported here: only the preview needs matplotlib
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    fig = Figure(figsize=(7.0, 6.0), dpi=120, layout="constrained")
    ax = fig.add_subplot()
    cmap = colormaps["viridis"].with_extremes(bad="0.6")
    img = ax.imshow(
        values,
        extent=(xmin, xmax, ymin, ymax),
        cmap=cmap,
        vmin=0.0,
        vmax=vmax,
        interpolation="nearest",
    )
    fig.colorbar(img, ax=ax, label=MODE_LABELS[mode], shrink=0.85)
    if orbit is not None:
        centre, radius = orbit
        ox, oy = (float(v) for v in np.asarray(centre, dtype=float).reshape(2))
        ax.add_patch(Circle((ox, oy), radius, fill=False, color="red", ls="--", label="orbit"))
        ax.plot(ox, oy, "r+")
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(ymin, ymax)
    ax.set_xlabel("easting (m)")
    ax.set_ylabel("northing (m)")
    ax.set_title("visibility from the orbit (grey: building or no data)")
    ax.ticklabel_format(useOffset=False, style="plain")
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    return Path(path)
