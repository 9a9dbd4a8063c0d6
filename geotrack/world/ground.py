"""Frames and ground queries of a World: CRS transforms, ground and surface heights, footprints."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import open3d as o3d
import shapely
from numpy.typing import ArrayLike, NDArray
from pyproj import CRS, Transformer

from geotrack.io.dsm import (
    CellMask,
)
from geotrack.io.terrain import (
    Terrain,
    broadcast_xy,
)


class GroundQueries:
    """The frame and ground methods of :class:`geotrack.world.World` (a mixin).

    Attributes used: ``crs``, ``origin``, ``terrain``, ``buildings``,
    ``no_target``, ``scene`` and the World's private extent, transformers and
    footprint tree.
    """

    crs: CRS
    origin: NDArray[np.float64]
    terrain: Terrain | None
    buildings: gpd.GeoDataFrame
    no_target: tuple[CellMask, ...]
    scene: o3d.t.geometry.RaycastingScene
    _bounds: tuple[float, float, float, float]
    _z_range: tuple[float, float]
    _z_top: float
    _to_local: Transformer
    _to_lonlat: Transformer
    _tree: shapely.STRtree

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` (m, World CRS) of the buildings and the DEM."""
        return self._bounds

    @property
    def z_range(self) -> tuple[float, float]:
        """``(zmin, zmax)`` (m): lowest building base or ground, highest roof or ground.

        Every triangle of the scene lies between the two, and without a DEM
        the ground plane z = 0 is below ``zmax``: a point at height
        ``z > zmax`` is at least ``z - zmax`` from every obstacle.
        """
        return self._z_range

    def to_local(self, lon: ArrayLike, lat: ArrayLike) -> tuple:
        """Longitude/latitude to World CRS coordinates.

        Parameters
        ----------
        lon, lat : float or array_like
            WGS 84 longitude and latitude (degrees).

        Returns
        -------
        (x, y) : floats or ndarrays
            Easting and northing (m) in :attr:`crs`.
        """
        return self._to_local.transform(lon, lat)

    def to_lonlat(self, x: ArrayLike, y: ArrayLike) -> tuple:
        """World CRS coordinates to longitude/latitude.

        Parameters
        ----------
        x, y : float or array_like
            Easting and northing (m) in :attr:`crs`.

        Returns
        -------
        (lon, lat) : floats or ndarrays
            WGS 84 longitude and latitude (degrees).
        """
        return self._to_lonlat.transform(x, y)

    # ------------------------------------------------------------------ heights
    def ground_z(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """Ground height at ``(x, y)``: the terrain surface, or 0 without a DEM.

        Parameters
        ----------
        x, y : array_like of float
            Coordinates (m, World CRS), broadcast together.

        Returns
        -------
        ndarray of float64
            Ground height (m, the DEM's datum); NaN outside the DEM.
        """
        if self.terrain is None:
            return np.zeros(broadcast_xy(x, y)[0].shape)
        return self.terrain.ground_z(x, y)

    def surface_z(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """Height of the highest obstacle surface at ``(x, y)``: roof or ground.

        Parameters
        ----------
        x, y : array_like of float
            As :meth:`ground_z`.

        Returns
        -------
        ndarray of float64
            Height (m) of the first surface a vertical ray from above meets
            (one batched ``cast_rays``); the ground where there is no building;
            NaN outside the DEM (when there is one).
        """
        x, y = broadcast_xy(x, y)
        rays = np.zeros((x.size, 6), dtype=np.float32)
        rays[:, 0] = x.ravel() - self.origin[0]
        rays[:, 1] = y.ravel() - self.origin[1]
        rays[:, 2] = self._z_top - self.origin[2]
        rays[:, 5] = -1.0
        t = self.scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
        z = np.where(np.isfinite(t), self._z_top - t, self.ground_z(x.ravel(), y.ravel()))
        return z.reshape(x.shape)

    def _solids_containing(self, x: NDArray, y: NDArray) -> tuple[NDArray, NDArray]:
        """Pairs ``(point index, building index)`` with the point in (or on) the footprint."""
        hits = self._tree.query(shapely.points(x, y), predicate="intersects")
        return hits[0], hits[1]

    def inside_building(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.bool_]:
        """Whether points lie in or on an obstacle's footprint (courtyards excluded).

        Footprints are the rows of :attr:`buildings` (extruded footprints and
        the projections of 3-D models) and the cells of :attr:`no_target`
        (surface-model cells that are not ground: roofs, trees, walls). This
        is where a target cannot stand. ``x``, ``y``: as :meth:`ground_z`.

        Returns
        -------
        ndarray of bool
            True inside or on the boundary of a footprint (one STRtree query)
            or in a no-target cell.
        """
        x, y = broadcast_xy(x, y)
        inside = np.zeros(x.size, dtype=bool)
        inside[self._solids_containing(x.ravel(), y.ravel())[0]] = True
        for mask in self.no_target:
            inside |= mask.contains(x.ravel(), y.ravel())
        return inside.reshape(x.shape)

    # ------------------------------------------------------------------ line of sight
