"""Digital surface models: a DSM raster as an obstacle heightfield, and where a target may stand.

A DSM (LiDAR or photogrammetric heights of the first surface: roofs, trees,
bridges, the ground between them) becomes one more triangle surface in the
World's scene, meshed like a DEM (:meth:`geotrack.io.terrain.Terrain.mesh`, the
same piecewise-linear surface) with each run of flat cells along a row (flat
roofs, streets) as two triangles.

Ground for the target
---------------------
With a DEM (a bare-earth DTM) the DEM is the ground and a DSM cell is ground
when the DSM is at most :data:`DSM_LOW_M` above the DEM at its four corner
nodes (below a target's usual 1.5 m, so a target standing there is above the
DSM surface, not inside it).

Without a DEM the DSM is the ground too, and target samples are kept only
where it is *locally flat and low*. A cell is ground when

1. *low*: at each of its four corner nodes the DSM is at most
   :data:`DSM_LOW_M` above the local ground estimate, the grey-scale
   morphological opening of the DSM with a square window of side
   :data:`DSM_GROUND_WINDOW_M` (an erosion then a dilation: it removes every
   bump narrower than the window, buildings up to that width and trees, and
   leaves slopes and planes unchanged; the one-window form of the
   progressive morphological filter of Zhang et al., 2003, IEEE TGRS 41(4)), and
2. *flat*: the heights of its four corner nodes span at most
   :data:`DSM_MAX_SLOPE` times the cell size (no wall, roof pitch or
   embankment steeper than that).

Roofs wider than the window in both directions (large flat halls) pass the
first test and may receive targets; give a DEM (or footprints) there.
"""

from __future__ import annotations

from dataclasses import dataclass

import geopandas as gpd
import numpy as np
import rasterio.features
import shapely
from numpy.typing import ArrayLike, NDArray
from rasterio.transform import Affine
from scipy import ndimage

from geotrack.errors import InputError, fmt_number
from geotrack.io.layers import ObstacleLayer, grid_extent
from geotrack.io.report import LoadReport
from geotrack.io.terrain import Terrain, broadcast_xy

#: Largest height (m) of the DSM above the ground at which a cell is ground for targets.
DSM_LOW_M = 1.0
#: Side (m) of the square window of the morphological ground estimate (no DEM).
DSM_GROUND_WINDOW_M = 80.0
#: Largest rise over run across a ground cell's corner nodes (0.3: about 17 degrees).
DSM_MAX_SLOPE = 0.3
#: A DSM is the first surface, never below the ground: one whose median lies more than
#: this (m) below the DEM is on another vertical datum (or in other units) and is refused.
DSM_BELOW_DEM_MAX_M = 3.0


@dataclass(frozen=True)
class CellMask:
    """Cells of a node grid where something holds (here: no target may stand).

    Attributes
    ----------
    x, y : ndarray of float64
        Node coordinates (m) of the grid, ascending and evenly spaced.
    cells : ndarray of bool, shape (ny - 1, nx - 1)
        True for the cells (between four nodes) in the mask.
    """

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    cells: NDArray[np.bool_]

    def contains(self, px: ArrayLike, py: ArrayLike) -> NDArray[np.bool_]:
        """Whether points fall in a masked cell (False off the grid).

        Parameters
        ----------
        px, py : array_like of float
            Coordinates (m); broadcast together.

        Returns
        -------
        ndarray of bool
            True in (or on the edge of) a masked cell.
        """
        px, py = broadcast_xy(px, py)
        ny, nx = self.cells.shape
        u = (px - self.x[0]) / (self.x[1] - self.x[0])
        v = (py - self.y[0]) / (self.y[1] - self.y[0])
        on = (u >= 0) & (u <= nx) & (v >= 0) & (v <= ny)  # False for NaN
        hit = np.zeros(px.shape, dtype=bool)
        # A point on a cell edge belongs to every cell it touches.
        for fu in (np.floor, lambda a: np.ceil(a) - 1):
            for fv in (np.floor, lambda a: np.ceil(a) - 1):
                j = np.clip(fu(np.where(on, u, 0.0)), 0, nx - 1).astype(np.intp)
                i = np.clip(fv(np.where(on, v, 0.0)), 0, ny - 1).astype(np.intp)
                hit |= self.cells[i, j]
        return hit & on

    @property
    def fraction(self) -> float:
        """Fraction of the cells in the mask."""
        return float(self.cells.mean())


def check_above_ground(
    dsm: Terrain, base: NDArray[np.float64], dem_name: str, report: LoadReport
) -> None:
    """Refuse a DSM that lies below the DEM; count its nodes more than :data:`DSM_LOW_M` below.

    A first surface is never below the ground: a DSM whose median lies more than
    :data:`DSM_BELOW_DEM_MAX_M` below the DEM is on another vertical datum (or in
    other units). Single nodes below it (noise, a different survey) are kept:
    they are hidden under the DEM's surface; those more than :data:`DSM_LOW_M`
    below are counted in ``report.warnings``.

    Parameters
    ----------
    dsm : Terrain
        The surface grid.
    base : ndarray
        The DEM at the DSM's nodes (:func:`node_ground`).
    dem_name : str
        The DEM, for messages.
    report : LoadReport
        Receives the count of nodes below the DEM.

    Raises
    ------
    InputError
        The DSM's median lies more than :data:`DSM_BELOW_DEM_MAX_M` below the DEM.
    """
    with np.errstate(invalid="ignore"):
        above = dsm.z - base
    both = np.isfinite(above)
    if not both.any():
        return
    median = float(np.median(above[both]))
    if median < -DSM_BELOW_DEM_MAX_M:
        raise InputError(
            f"{dsm.source}: the DSM lies {fmt_number(-median, 1)} m below the DEM {dem_name} "
            "(median over their common cells); a surface model is never below the ground: "
            "are they on different vertical datums, or in different units?"
        )
    below = int((above[both] < -DSM_LOW_M).sum())
    report.warn(f"DSM {dsm.source}: nodes more than {DSM_LOW_M:g} m below the DEM (kept)", below)


def ground_estimate(dsm: Terrain, window_m: float = DSM_GROUND_WINDOW_M) -> NDArray[np.float64]:
    """The morphological ground under a DSM: its grey opening with a square window.

    Parameters
    ----------
    dsm : Terrain
        The surface grid.
    window_m : float
        Side (m) of the square window; bumps narrower than it are removed.

    Returns
    -------
    ndarray of float64, shape of ``dsm.z``
        Ground height estimate (m) at every node; -inf where the window holds
        no data at all (such nodes are never low). The grid is first extended
        by half a window with an odd reflection (a linear continuation), so a
        slope is not lowered near the edges.
    """
    size = (
        max(int(round(window_m / dsm.dy)) | 1, 1),
        max(int(round(window_m / dsm.dx)) | 1, 1),
    )
    pad = ((size[0] // 2, size[0] // 2), (size[1] // 2, size[1] // 2))
    z = np.where(np.isfinite(dsm.z), dsm.z, np.inf)
    with np.errstate(invalid="ignore"):  # inf - inf at no-data edges: NaN, dropped below
        z = np.pad(z, pad, mode="reflect", reflect_type="odd")  # slopes go on past the edge
    z[np.isnan(z)] = np.inf
    eroded = ndimage.minimum_filter(z, size=size, mode="nearest")
    eroded[~np.isfinite(eroded)] = -np.inf
    opened = ndimage.maximum_filter(eroded, size=size, mode="nearest")
    return opened[pad[0][0] : opened.shape[0] - pad[0][1], pad[1][0] : opened.shape[1] - pad[1][1]]


def _corners(a: NDArray) -> NDArray:
    """The four corner nodes of every cell, stacked: shape (4, ny - 1, nx - 1)."""
    return np.stack([a[:-1, :-1], a[1:, :-1], a[:-1, 1:], a[1:, 1:]])


def node_ground(dsm: Terrain, ground: Terrain | None = None) -> NDArray[np.float64]:
    """The ground (m) at every DSM node: ``ground`` (a DEM) there, else :func:`ground_estimate`."""
    if ground is None:
        return ground_estimate(dsm)
    if (
        ground.z.shape == dsm.z.shape
        and np.array_equal(ground.x, dsm.x)
        and np.array_equal(ground.y, dsm.y)
    ):
        return ground.z
    gx, gy = np.meshgrid(dsm.x, dsm.y)
    return ground.ground_z(gx, gy)


def obstacle_footprints(
    dsm: Terrain,
    ground: Terrain | None = None,
    solid: str = "dsm",
    base: NDArray[np.float64] | None = None,
) -> gpd.GeoDataFrame:
    """Footprints of what stands on the ground of a surface: a footprint table for a World.

    A cell is raised when one of its corner nodes is more than
    :data:`DSM_LOW_M` above the ground (:func:`node_ground`); each
    4-connected group of raised cells is one footprint (polygonised by
    :func:`rasterio.features.shapes` on the cell grid), from the lowest
    ground to the highest surface node of its cells.

    Parameters
    ----------
    dsm : Terrain
        The surface grid.
    ground : Terrain, optional
        The ground (a DEM); default the DSM's own ground estimate.
    solid : str
        The ``solid`` value of the rows (the layer holding the surface).
    base : ndarray, optional
        :func:`node_ground` of ``dsm`` and ``ground``, when already computed.

    Returns
    -------
    GeoDataFrame
        In ``dsm.crs``: Polygons, ``ground_m``, ``height_m`` (top above
        ``ground_m``), ``min_height_m`` (0), ``height_source`` (``"model"``),
        ``solid``.
    """
    base = node_ground(dsm, ground) if base is None else base
    with np.errstate(invalid="ignore"):
        raised = _corners(dsm.z - base > DSM_LOW_M).any(axis=0)
    labels, n = ndimage.label(raised)
    if n == 0:
        return gpd.GeoDataFrame(
            {"ground_m": [], "height_m": [], "min_height_m": [], "height_source": [], "solid": []},
            geometry=[],
            crs=dsm.crs,
        )
    owner = labels[raised] - 1
    top = np.full(n, -np.inf)
    floor = np.full(n, np.inf)
    np.maximum.at(top, owner, np.fmax.reduce(_corners(dsm.z), axis=0)[raised])
    np.minimum.at(floor, owner, np.fmin.reduce(_corners(base), axis=0)[raised])
    transform = Affine(dsm.dx, 0.0, dsm.x[0], 0.0, dsm.dy, dsm.y[0])
    shapes = rasterio.features.shapes(labels.astype(np.int32), raised, 4, transform)
    geoms, owner = zip(*((shapely.geometry.shape(g), int(v)) for g, v in shapes), strict=True)
    parts = gpd.GeoDataFrame({"label": owner}, geometry=list(geoms), crs=dsm.crs)
    parts = parts.dissolve(by="label")
    label = parts.index.to_numpy() - 1
    ground_m = np.where(np.isfinite(floor[label]), floor[label], top[label] - DSM_LOW_M)
    return gpd.GeoDataFrame(
        {
            "ground_m": ground_m,
            "height_m": np.maximum(top[label] - ground_m, DSM_LOW_M),
            "min_height_m": 0.0,
            "height_source": "model",
            "solid": solid,
        },
        geometry=parts.geometry.values,
        crs=dsm.crs,
    )


def no_target_cells(
    dsm: Terrain, ground: Terrain | None = None, base: NDArray[np.float64] | None = None
) -> CellMask:
    """The DSM cells where no target may stand (see the module docstring for the rule).

    Parameters
    ----------
    dsm : Terrain
        The surface grid.
    ground : Terrain, optional
        A DEM (bare earth) in the same CRS: the ground; without it the ground
        is :func:`ground_estimate` and cells must also be flat.
    base : ndarray, optional
        :func:`node_ground` of ``dsm`` and ``ground``, when already computed.

    Returns
    -------
    CellMask
        On the DSM grid; True where the DSM is not ground (roofs, trees,
        walls, no data).
    """
    z = dsm.z
    base = node_ground(dsm, ground) if base is None else base
    with np.errstate(invalid="ignore"):
        low = (z - base) <= DSM_LOW_M  # False where either is NaN
    corners = _corners(z)
    ok = _corners(low).all(axis=0)
    if ground is None:
        with np.errstate(invalid="ignore"):
            span = corners.max(axis=0) - corners.min(axis=0)
            ok &= span <= DSM_MAX_SLOPE * max(dsm.dx, dsm.dy)
    return CellMask(dsm.x, dsm.y, np.asarray(~ok, dtype=bool))


def dsm_layer(dsm: Terrain) -> ObstacleLayer:
    """The DSM as an obstacle layer: its heightfield mesh in absolute coordinates.

    Parameters
    ----------
    dsm : Terrain
        The surface grid (World CRS).

    Returns
    -------
    ObstacleLayer
        ``name="dsm"``; the surface of :meth:`Terrain.mesh` with runs of flat
        cells merged (``merge_flat=True``), extent the cells with data.
    """
    vertices, triangles = dsm.mesh(np.zeros(3), merge_flat=True)
    extent = grid_extent(dsm.x, dsm.y, np.isfinite(dsm.z))
    return ObstacleLayer("dsm", vertices, triangles, extent, dsm.source)
