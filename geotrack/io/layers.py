"""Obstacle layers beyond extruded footprints and the ground: triangles in absolute coordinates.

An :class:`ObstacleLayer` is what a surface model (DSM), a 3-D city model
(CityJSON), a mesh file or the vegetation adds to a World's one
``RaycastingScene``: triangles whose vertices are float64 coordinates of the
World CRS (the World subtracts its origin before Embree's float32 cast), the
polygon where the layer's data is known (its *extent*, in the World CRS: the
input to the World's coverage) and where it came from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray


@dataclass(frozen=True)
class ObstacleLayer:
    """Triangles of one obstacle source, in absolute World CRS coordinates.

    Attributes
    ----------
    name : str
        Part name in :meth:`geotrack.world.World.mesh_parts` (``"dsm"``,
        ``"cityjson"``, ``"mesh"``, ``"vegetation"``).
    vertices : ndarray of float64, shape (V, 3)
        Vertex positions (m, World CRS; z on the heights' vertical datum).
    triangles : ndarray of int32, shape (T, 3)
        Vertex indices.
    extent : shapely geometry
        Where the layer's data is known (m, World CRS): a polygon or multipolygon.
    source : str
        File (or files) the layer came from.
    """

    name: str
    vertices: NDArray[np.float64]
    triangles: NDArray[np.int32]
    extent: shapely.Geometry
    source: str

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=np.float64)
        t = np.asarray(self.triangles, dtype=np.int32)
        if v.ndim != 2 or v.shape[1] != 3 or t.ndim != 2 or t.shape[1] != 3:
            raise ValueError(f"{self.source}: layer needs (V, 3) vertices and (T, 3) triangles")
        if len(t) and (t.min() < 0 or t.max() >= len(v)):
            raise ValueError(f"{self.source}: triangle index outside the vertex array")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "triangles", t)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` (m) of the vertices used by triangles."""
        used = self.vertices[np.unique(self.triangles)]
        return (*used[:, :2].min(axis=0), *used[:, :2].max(axis=0))

    @property
    def z_range(self) -> tuple[float, float]:
        """Lowest and highest vertex height (m) used by triangles."""
        z = self.vertices[np.unique(self.triangles), 2]
        return float(z.min()), float(z.max())

    def __len__(self) -> int:
        return len(self.triangles)


def grid_extent(
    x: NDArray[np.float64], y: NDArray[np.float64], valid: NDArray[np.bool_]
) -> shapely.Geometry:
    """The valid-data extent of a grid of cell-centre nodes: the union of its valid cells.

    Parameters
    ----------
    x, y : ndarray of float64, shapes (nx,), (ny,)
        Node coordinates (m), ascending and evenly spaced.
    valid : ndarray of bool, shape (ny, nx)
        Nodes with data.

    Returns
    -------
    shapely geometry
        Union (m) of the grid cells whose four corner nodes all have data
        (where the surface is defined); runs of cells along each row are
        merged first, so the union is over rows, not cells.
    """
    cells = valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:] & valid[1:, 1:]
    if not cells.any():
        return shapely.Polygon()
    padded = np.pad(cells, ((0, 0), (1, 1)))
    step = np.diff(padded.astype(np.int8), axis=1)
    rows, start = np.nonzero(step == 1)
    _, stop = np.nonzero(step == -1)  # same row order: one stop per start
    boxes = shapely.box(x[start], y[rows], x[stop], y[rows + 1])
    return shapely.union_all(boxes)
