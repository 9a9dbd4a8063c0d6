"""Rasters as inline images of the report: PNG data URIs placed by their four corners (lon, lat).

MapLibre's ``image`` source draws a picture between four corner coordinates
(top left, top right, bottom right, bottom left); a grid of the World CRS
(UTM) is placed by its corners' lon/lat, which over a few kilometres is
exact to well under a cell.
"""

from __future__ import annotations

import base64
import io
from typing import TYPE_CHECKING

import numpy as np
from affine import Affine

if TYPE_CHECKING:
    from geotrack.world import World

#: Colour map of the visibility rasters (the PNG previews' too).
VISIBILITY_CMAP = "viridis"


def png_data_uri(rgba: np.ndarray) -> str:
    """``data:image/png;base64,...`` of an image.

    Parameters
    ----------
    rgba : ndarray (rows, cols, 4) of uint8, or of float in 0..1
        The picture, row 0 at the top.

    Returns
    -------
    str
        The data URI.

    Examples
    --------
    >>> png_data_uri(np.zeros((1, 1, 4), np.uint8))[:22]
    'data:image/png;base64,'
    """
    from PIL import Image

    pixels = np.asarray(rgba)
    if pixels.dtype != np.uint8:
        pixels = np.round(np.clip(pixels, 0.0, 1.0) * 255).astype(np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(pixels, "RGBA").save(buffer, "PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def corners_lonlat(world: World, transform: Affine, shape: tuple[int, int]) -> list[list[float]]:
    """The four corners of a grid in lon/lat (degrees): top left, top right, bottom right,
    bottom left (the order of MapLibre's image source).

    Parameters
    ----------
    world : World
        Gives ``to_lonlat``.
    transform : Affine
        Pixel -> World CRS transform (north up).
    shape : (rows, cols)
        Grid shape.
    """
    rows, cols = shape
    px = np.array([0, cols, cols, 0], float)
    py = np.array([0, 0, rows, rows], float)
    x = transform.c + transform.a * px + transform.b * py
    y = transform.f + transform.d * px + transform.e * py
    lon, lat = world.to_lonlat(np.asarray(x), np.asarray(y))
    return [[round(float(a), 7), round(float(b), 7)] for a, b in zip(lon, lat, strict=True)]


def overlay(world: World, rgba: np.ndarray, transform: Affine) -> dict:
    """An image layer of the page: ``{"url": data URI, "coordinates": corners}``."""
    return {
        "url": png_data_uri(rgba),
        "coordinates": corners_lonlat(world, transform, rgba.shape[:2]),
    }


def colourise(values: np.ndarray, vmax: float, cmap: str = VISIBILITY_CMAP) -> np.ndarray:
    """Cell values as colours of ``cmap`` over ``0..vmax``; NaN (nodata) transparent.

    Returns
    -------
    ndarray (rows, cols, 4) of uint8
    """
    from matplotlib import colormaps

    v = np.asarray(values, float)
    scaled = np.clip(np.nan_to_num(v / vmax if vmax > 0 else v, nan=0.0), 0.0, 1.0)
    rgba = (colormaps[cmap](scaled) * 255).round().astype(np.uint8)
    rgba[~np.isfinite(v)] = 0
    return rgba


def legend_colours(cmap: str = VISIBILITY_CMAP, n: int = 6) -> list[str]:
    """``n`` evenly spaced colours of ``cmap`` as CSS hex strings (the legend's gradient).

    Examples
    --------
    >>> legend_colours(n=2)
    ['#440154', '#fde725']
    """
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    return [to_hex(colormaps[cmap](t)) for t in np.linspace(0.0, 1.0, n)]


class CrsFrame:
    """``to_lonlat`` of a CRS, for a raster drawn without its World.

    Parameters
    ----------
    crs : CRS-like
        The raster's CRS (pyproj or rasterio CRS, WKT, ``"EPSG:..."``).

    Examples
    --------
    >>> lon, lat = CrsFrame("EPSG:32611").to_lonlat(np.array([500000.0]), np.array([0.0]))
    >>> round(float(lon[0]), 6), round(float(lat[0]), 6)
    (-117.0, 0.0)
    """

    def __init__(self, crs: object) -> None:
        from pyproj import CRS, Transformer

        wkt = crs.to_wkt() if hasattr(crs, "to_wkt") else crs
        self._to_lonlat = Transformer.from_crs(
            CRS.from_user_input(wkt), "EPSG:4326", always_xy=True
        )

    def to_lonlat(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Degrees of CRS coordinates (m)."""
        lon, lat = self._to_lonlat.transform(np.asarray(x, float), np.asarray(y, float))
        return np.asarray(lon), np.asarray(lat)
