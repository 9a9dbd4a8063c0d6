"""What a CityJSON file gives a World: the :class:`CityModel`, its obstacle layers, its ground.

Read by :func:`geotrack.io.cityjson.read_cityjson`.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace

import geopandas as gpd
import numpy as np
import shapely
from numpy.typing import NDArray
from pyproj import CRS, Transformer

from geotrack.io.cityjson_faces import subset_triangles
from geotrack.io.layers import ObstacleLayer
from geotrack.io.terrain import Terrain, grid_axes

#: Spacing (m) of the model ground grid (coarser when the model is large, see
#: :func:`model_ground`), and its margin (m) beyond the model's footprints.
MODEL_GROUND_CELL_M = 5.0
MODEL_GROUND_MARGIN_M = 500.0
#: Most nodes of a model ground grid.
MODEL_GROUND_MAX_NODES = 1_000_000


@dataclass(frozen=True)
class CityModel:
    """The obstacles, vegetation and ground of a CityJSON file, in one projected CRS.

    Attributes
    ----------
    crs : pyproj.CRS
        Horizontal CRS of every coordinate (m).
    footprints : GeoDataFrame
        One row per obstacle object with a footprint: ``id``, ``type``, ``lod``,
        geometry (2-D Polygon or MultiPolygon, m), ``ground_m`` (lowest vertex
        of its building, m), ``base_m`` / ``top_m`` (its own lowest and highest
        vertex, m), ``height_m = top_m - ground_m``, ``min_height_m = base_m -
        ground_m``, ``height_source = "model"``, ``solid = "cityjson"``.
    vertices : ndarray of float64, shape (V, 3)
        Every vertex (m; templates instanced).
    triangles : ndarray of int32, shape (T, 3)
        The obstacles' triangles (indices into ``vertices``).
    triangle_object : ndarray of int64, shape (T,)
        Row of ``footprints`` each triangle belongs to.
    vegetation : GeoDataFrame
        One row per vegetation object: ``id``, ``type``, ``lod``, footprint
        geometry, ``base_m``, ``top_m``.
    vegetation_triangles : ndarray of int32, shape (Tv, 3)
    vegetation_object : ndarray of int64, shape (Tv,)
        Row of ``vegetation`` each of those triangles belongs to.
    ground_points : ndarray of float64, shape (G, 3)
        Points on the ground (m) for a model ground surface.
    source : str
        The file.
    version : str
        CityJSON version of the file.
    counts : Counter
        City objects by ``(type, outcome)``; every object read is counted once.
    """

    crs: CRS
    footprints: gpd.GeoDataFrame
    vertices: NDArray[np.float64]
    triangles: NDArray[np.int32]
    triangle_object: NDArray[np.int64]
    vegetation: gpd.GeoDataFrame
    vegetation_triangles: NDArray[np.int32]
    vegetation_object: NDArray[np.int64]
    ground_points: NDArray[np.float64]
    source: str
    version: str
    counts: Counter = field(default_factory=Counter)

    def to_crs(self, crs: CRS) -> CityModel:
        """The model with x, y reprojected into ``crs`` (heights unchanged)."""
        if crs == self.crs:
            return self
        t = Transformer.from_crs(self.crs, crs, always_xy=True)
        v = self.vertices.copy()
        v[:, 0], v[:, 1] = t.transform(v[:, 0], v[:, 1])
        g = self.ground_points.copy()
        if len(g):
            g[:, 0], g[:, 1] = t.transform(g[:, 0], g[:, 1])
        return replace(
            self,
            crs=crs,
            vertices=v,
            ground_points=g,
            footprints=self.footprints.to_crs(crs),
            vegetation=self.vegetation.to_crs(crs),
        )

    def clip(self, box: shapely.Geometry) -> CityModel:
        """The objects whose footprint intersects ``box`` (same CRS)."""
        keep = shapely.intersects(self.footprints.geometry.values, box)
        keep_veg = shapely.intersects(self.vegetation.geometry.values, box)
        tri, obj = subset_triangles(self.triangles, self.triangle_object, keep)
        vtri, vobj = subset_triangles(self.vegetation_triangles, self.vegetation_object, keep_veg)
        g = self.ground_points
        near = shapely.contains_xy(box.buffer(box.length / 4), g[:, 0], g[:, 1]) if len(g) else []
        return replace(
            self,
            footprints=self.footprints[keep].reset_index(drop=True),
            triangles=tri,
            triangle_object=obj,
            vegetation=self.vegetation[keep_veg].reset_index(drop=True),
            vegetation_triangles=vtri,
            vegetation_object=vobj,
            ground_points=g[near] if len(g) else g,
        )


def model_layers(model: CityModel, extent: shapely.Geometry | None = None) -> list[ObstacleLayer]:
    """The model's obstacle and vegetation triangles as layers.

    Parameters
    ----------
    model : CityModel
        In the World CRS.
    extent : shapely geometry, optional
        Where the model is known (the bbox it was read in); default the convex
        hull of its footprints (and plant covers).

    Returns
    -------
    list of ObstacleLayer
        ``"cityjson"`` (the obstacles) and ``"vegetation"`` (the plant
        covers and solitary vegetation objects), each when there are any.
    """
    if extent is None:
        geoms = np.concatenate([model.footprints.geometry.values, model.vegetation.geometry.values])
        extent = shapely.convex_hull(shapely.union_all(geoms))
    layers = []
    for name, triangles in (
        ("cityjson", model.triangles),
        ("vegetation", model.vegetation_triangles),
    ):
        if len(triangles):
            layers.append(ObstacleLayer(name, model.vertices, triangles, extent, model.source))
    return layers


def model_ground(model: CityModel) -> Terrain:
    """The ground of a model without a DEM: its ground points interpolated on a grid.

    Parameters
    ----------
    model : CityModel
        In the World CRS.

    Returns
    -------
    Terrain
        Over the footprints' extent plus :data:`MODEL_GROUND_MARGIN_M`, nodes
        every :data:`MODEL_GROUND_CELL_M` m (coarser when that would exceed
        :data:`MODEL_GROUND_MAX_NODES`): linear between the ground points
        (Delaunay), the nearest point's height beyond them.
    """
    geoms = np.concatenate([model.footprints.geometry.values, model.vegetation.geometry.values])
    xmin, ymin, xmax, ymax = shapely.total_bounds(geoms)
    m = MODEL_GROUND_MARGIN_M
    box = (xmin - m, ymin - m, xmax + m, ymax + m)
    area = (box[2] - box[0]) * (box[3] - box[1])
    cell = max(MODEL_GROUND_CELL_M, float(np.sqrt(area / MODEL_GROUND_MAX_NODES)))
    points = model.ground_points
    if len(points) == 0:  # vegetation only: its lowest vertices
        points = model.vertices[np.unique(model.vegetation_triangles)]
    x, y = grid_axes(box, cell)
    return Terrain.from_points(points, x, y, model.crs, source=f"{model.source} (ground)")
