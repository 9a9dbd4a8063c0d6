"""Terrain: a DEM on a regular grid in the World CRS, its surface and its mesh.

The surface is piecewise linear: every grid cell (between four cell-centre
nodes) is split into two triangles along the diagonal from its lower-left node
``(i, j)`` to its upper-right node ``(i + 1, j + 1)`` (``i`` row = y index,
``j`` column = x index, both ascending). :meth:`Terrain.ground_z` evaluates
exactly that surface and :meth:`Terrain.mesh` emits exactly those triangles, so
the height a query reports is the height the ray caster sees. A triangle with a
no-data node is left out of the mesh and :meth:`Terrain.ground_z` is NaN there.

Reading DEMs and DSMs into a Terrain: :mod:`geotrack.io.rasters`.
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from pyproj import CRS

from geotrack.crs import (
    crs_label,
    parse_crs,
    require_projected,
)
from geotrack.errors import InputError

#: Longest run of flat cells merged into one pair of triangles by ``Terrain.mesh(merge_flat=True)``:
#: longer, thinner triangles make Embree's ray queries slower (measured on a 4,000 x 4,000 DSM:
#: unbounded runs, 4.1 M triangles, queries 3x slower than 32 M unmerged ones).
MAX_RUN_CELLS = 16


def grid_axes(
    bounds: tuple[float, float, float, float], cell_m: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Node coordinates (m) of a grid covering ``bounds`` every ``cell_m`` from its
    lower-left corner (at least 2 nodes per axis)."""
    xmin, ymin, xmax, ymax = bounds
    nx = max(int(np.ceil((xmax - xmin) / cell_m)) + 1, 2)
    ny = max(int(np.ceil((ymax - ymin) / cell_m)) + 1, 2)
    x = xmin + cell_m * np.arange(nx, dtype=np.float64)
    y = ymin + cell_m * np.arange(ny, dtype=np.float64)
    return x.astype(np.float64, copy=False), y.astype(np.float64, copy=False)


def broadcast_xy(x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Coordinates ``x`` and ``y`` (m) as float64 arrays broadcast to one shape.

    Parameters
    ----------
    x, y : array_like of float
        Coordinates (m); scalars or arrays of broadcastable shapes.

    Returns
    -------
    (x, y) : ndarrays of float64
        Read-only views of one common shape.
    """
    bx, by = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    return bx, by


class Terrain:
    """A DEM on a regular, north-up grid of cell-centre nodes in a projected CRS.

    Parameters
    ----------
    x : array_like of float, shape (nx,)
        Cell-centre x coordinates (m), evenly spaced and ascending, ``nx >= 2``.
    y : array_like of float, shape (ny,)
        Cell-centre y coordinates (m), evenly spaced and ascending, ``ny >= 2``.
    z : array_like of float, shape (ny, nx)
        Ground height (m above the DEM's vertical datum) at node ``(y[i], x[j])``;
        NaN where there is no data.
    crs : pyproj.CRS
        Projected metric CRS of ``x`` and ``y``.
    source : str
        Where the grid came from (a file name), used in error messages.
    """

    def __init__(
        self, x: ArrayLike, y: ArrayLike, z: ArrayLike, crs: CRS, source: str = "terrain"
    ) -> None:
        self.x = np.asarray(x, dtype=np.float64)
        self.y = np.asarray(y, dtype=np.float64)
        self.z = np.asarray(z, dtype=np.float64)
        self.crs = require_projected(parse_crs(crs, source), source)
        self.source = str(source)
        ny, nx = self.z.shape
        if (ny, nx) != (len(self.y), len(self.x)) or nx < 2 or ny < 2:
            raise InputError(f"{self.source}: terrain grid must be at least 2 x 2 nodes")
        self.dx = float(self.x[1] - self.x[0])
        self.dy = float(self.y[1] - self.y[0])
        if not (
            self.dx > 0
            and self.dy > 0
            and np.allclose(np.diff(self.x), self.dx)
            and np.allclose(np.diff(self.y), self.dy)
        ):
            raise InputError(f"{self.source}: terrain x and y must be evenly spaced and ascending")
        if not np.isfinite(self.z).any():
            raise InputError(f"{self.source}: terrain has no valid heights")

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` (m) of the nodes that have data."""
        rows, cols = np.nonzero(np.isfinite(self.z))
        return (
            float(self.x[cols.min()]),
            float(self.y[rows.min()]),
            float(self.x[cols.max()]),
            float(self.y[rows.max()]),
        )

    @property
    def z_range(self) -> tuple[float, float]:
        """Lowest and highest ground height (m) on the grid."""
        return float(np.nanmin(self.z)), float(np.nanmax(self.z))

    def ground_z(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """Height (m) of the piecewise-linear terrain surface at ``(x, y)``.

        Parameters
        ----------
        x, y : array_like of float
            Coordinates (m) in :attr:`crs`; broadcast together.

        Returns
        -------
        ndarray of float64
            Ground height (m); NaN outside the grid or on a triangle with no data.
        """
        x, y = broadcast_xy(x, y)
        ny, nx = self.z.shape
        u = (x - self.x[0]) / self.dx
        v = (y - self.y[0]) / self.dy
        inside = (u >= 0) & (u <= nx - 1) & (v >= 0) & (v <= ny - 1)  # False for NaN
        u = np.where(inside, u, 0.0)  # outside (or NaN, inf): no arithmetic on it below
        v = np.where(inside, v, 0.0)
        j = np.clip(np.floor(u), 0, nx - 2).astype(np.intp)
        i = np.clip(np.floor(v), 0, ny - 2).astype(np.intp)
        fu = u - j
        fv = v - i
        z00 = self.z[i, j]
        z10 = self.z[i, j + 1]
        z01 = self.z[i + 1, j]
        z11 = self.z[i + 1, j + 1]
        lower = z00 + fu * (z10 - z00) + fv * (z11 - z10)  # triangle (00, 10, 11)
        upper = z00 + fv * (z01 - z00) + fu * (z11 - z01)  # triangle (00, 11, 01)
        z = np.where(fu > fv, lower, np.where(fu < fv, upper, np.fmax(lower, upper)))
        return np.where(inside, z, np.nan)

    def min_under(self, polygons: ArrayLike) -> NDArray[np.float64]:
        """Lowest terrain height (m) under each footprint.

        The surface is linear on each triangle, so its minimum over a polygon is
        reached at a vertex of the overlay of the polygon and the triangulation:
        a polygon vertex, a crossing of a polygon edge with a grid line or a cell
        diagonal, or a grid node inside the polygon. All three are evaluated.

        Parameters
        ----------
        polygons : array_like of shapely.Polygon, shape (N,)
            Footprints in :attr:`crs` (m).

        Returns
        -------
        ndarray of float64, shape (N,)
            Minimum ground height (m); NaN when part of a footprint has no terrain.
        """
        polys = np.asarray(polygons, dtype=object)
        n = len(polys)
        rings, ring_poly = shapely.get_rings(polys, return_index=True)
        xy, ring_of_pt = shapely.get_coordinates(rings, return_index=True)
        poly_of_pt = ring_poly[ring_of_pt]
        u = (xy[:, 0] - self.x[0]) / self.dx
        v = (xy[:, 1] - self.y[0]) / self.dy
        start = np.flatnonzero(ring_of_pt[:-1] == ring_of_pt[1:])
        px, py = [poly_of_pt], [xy]
        for f in (u, v, u - v):  # grid columns, grid rows, cell diagonals
            fp, fq = f[start], f[start + 1]
            lo = np.ceil(np.minimum(fp, fq))
            span = np.floor(np.maximum(fp, fq)) - lo + 1
            count = np.where(fp != fq, np.maximum(span, 0), 0).astype(np.intp)
            edge = np.repeat(np.arange(len(start)), count)
            first = np.cumsum(count) - count
            k = lo[edge] + (np.arange(count.sum()) - first[edge])
            t = (k - fp[edge]) / (fq[edge] - fp[edge])
            a, b = xy[start[edge]], xy[start[edge] + 1]
            py.append(a + t[:, None] * (b - a))
            px.append(poly_of_pt[start[edge]])
        # Grid nodes inside each footprint's bounding box, tested against the footprint.
        box = shapely.bounds(polys)
        j0 = np.clip(np.ceil((box[:, 0] - self.x[0]) / self.dx), 0, len(self.x)).astype(np.intp)
        j1 = np.clip(np.floor((box[:, 2] - self.x[0]) / self.dx) + 1, 0, len(self.x))
        i0 = np.clip(np.ceil((box[:, 1] - self.y[0]) / self.dy), 0, len(self.y)).astype(np.intp)
        i1 = np.clip(np.floor((box[:, 3] - self.y[0]) / self.dy) + 1, 0, len(self.y))
        nj = np.maximum(j1.astype(np.intp) - j0, 0)
        ni = np.maximum(i1.astype(np.intp) - i0, 0)
        cnt = ni * nj
        owner = np.repeat(np.arange(n), cnt)
        local = np.arange(cnt.sum()) - (np.cumsum(cnt) - cnt)[owner]
        nx_node = self.x[j0[owner] + local % nj[owner]]
        ny_node = self.y[i0[owner] + local // nj[owner]]
        inside = shapely.contains_xy(polys[owner], nx_node, ny_node)
        px.append(owner[inside])
        py.append(np.column_stack([nx_node[inside], ny_node[inside]]))

        pts = np.concatenate(py)
        z = self.ground_z(pts[:, 0], pts[:, 1])
        low = np.full(n, np.inf)
        with np.errstate(invalid="ignore"):  # NaN (no terrain) must propagate
            np.minimum.at(low, np.concatenate(px), z)
        return low

    def mesh(
        self, origin: ArrayLike, *, merge_flat: bool = False
    ) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
        """The terrain surface as triangles, two per cell (see the module docstring).

        Parameters
        ----------
        origin : array_like of float, shape (3,)
            Local origin (m) subtracted from every vertex.
        merge_flat : bool
            Replace each run of consecutive flat cells of a row (four corner
            nodes at one height, the same for the whole run; at most
            :data:`MAX_RUN_CELLS` long) by two triangles spanning the run: the
            same surface, far fewer triangles on a surface model's flat roofs
            and streets. The long edges meet the
            row above and below in T-junctions (collinear edges, no gap).

        Returns
        -------
        vertices : ndarray of float64, shape (ny * nx, 3)
            Node positions relative to ``origin`` (m); no-data nodes get z = 0
            and are not referenced by any triangle.
        triangles : ndarray of int32, shape (T, 3)
            Counter-clockwise seen from above (normals up); triangles touching a
            no-data node are left out.
        """
        origin = np.asarray(origin, dtype=np.float64)
        ny, nx = self.z.shape
        gx, gy = np.meshgrid(self.x - origin[0], self.y - origin[1])
        valid = np.isfinite(self.z)
        gz = np.where(valid, self.z - origin[2], 0.0)
        vertices = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
        node = np.arange(ny * nx).reshape(ny, nx)
        keep = np.ones((ny - 1, nx - 1), dtype=bool)
        runs = np.zeros((0, 3), dtype=np.int64)
        if merge_flat:
            z = self.z
            h = z[:-1, :-1]
            with np.errstate(invalid="ignore"):
                flat = (h == z[1:, :-1]) & (h == z[:-1, 1:]) & (h == z[1:, 1:])  # NaN: False
            joined = flat[:, 1:] & flat[:, :-1] & (h[:, 1:] == h[:, :-1])
            first = flat & ~np.pad(joined, ((0, 0), (1, 0)))
            last = flat & ~np.pad(joined, ((0, 0), (0, 1)))
            i, j0 = np.nonzero(first)
            _, j1 = np.nonzero(last)  # the same row order: one end per start
            pieces = (j1 - j0) // MAX_RUN_CELLS + 1  # compact triangles keep the BVH fast
            k = np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)
            start = np.repeat(j0, pieces) + k * MAX_RUN_CELLS
            stop = np.minimum(start + MAX_RUN_CELLS - 1, np.repeat(j1, pieces))
            runs = np.column_stack([np.repeat(i, pieces), start, stop])
            keep = ~flat
        n00, n10 = node[:-1, :-1][keep], node[:-1, 1:][keep]
        n01, n11 = node[1:, :-1][keep], node[1:, 1:][keep]
        r00, r10 = node[runs[:, 0], runs[:, 1]], node[runs[:, 0], runs[:, 2] + 1]
        r01, r11 = node[runs[:, 0] + 1, runs[:, 1]], node[runs[:, 0] + 1, runs[:, 2] + 1]
        tris = np.concatenate(
            [
                np.column_stack([n00, n10, n11]),
                np.column_stack([n00, n11, n01]),
                np.column_stack([r00, r10, r11]),
                np.column_stack([r00, r11, r01]),
            ]
        )
        ok = valid.ravel()
        tris = tris[ok[tris].all(axis=1)]
        return vertices, tris.astype(np.int32)

    def crop(self, xmin: float, ymin: float, xmax: float, ymax: float) -> Terrain:
        """The part of the grid needed for the surface over a box.

        Parameters
        ----------
        xmin, ymin, xmax, ymax : float
            Box (m) in :attr:`crs`.

        Returns
        -------
        Terrain
            Nodes from the last one at or before ``xmin`` / ``ymin`` to the first
            one at or after ``xmax`` / ``ymax`` (clipped to the grid), so
            :meth:`ground_z` inside the box is unchanged.

        Raises
        ------
        InputError
            When the box and the grid overlap by less than one cell.
        """
        j0 = int(np.clip(np.floor((xmin - self.x[0]) / self.dx), 0, len(self.x) - 1))
        j1 = int(np.clip(np.ceil((xmax - self.x[0]) / self.dx), 0, len(self.x) - 1))
        i0 = int(np.clip(np.floor((ymin - self.y[0]) / self.dy), 0, len(self.y) - 1))
        i1 = int(np.clip(np.ceil((ymax - self.y[0]) / self.dy), 0, len(self.y) - 1))
        if j1 <= j0 or i1 <= i0:
            raise InputError(f"{self.source}: DEM does not cover the box {xmin, ymin, xmax, ymax}")
        return Terrain(
            self.x[j0 : j1 + 1],
            self.y[i0 : i1 + 1],
            self.z[i0 : i1 + 1, j0 : j1 + 1],
            self.crs,
            source=self.source,
        )

    @classmethod
    def from_points(
        cls,
        points: ArrayLike,
        x: ArrayLike,
        y: ArrayLike,
        crs: CRS,
        source: str = "ground points",
    ) -> Terrain:
        """A grid interpolated from scattered ground points.

        Linear interpolation on the Delaunay triangulation of the points
        inside their convex hull (:class:`matplotlib.tri.LinearTriInterpolator`),
        the nearest point's height outside it.

        Parameters
        ----------
        points : array_like of float, shape (N, 3)
            Ground points (m): x, y in ``crs`` and height; N >= 1.
        x, y : array_like of float
            Node coordinates (m) of the grid (:func:`grid_axes`).
        crs : pyproj.CRS
            Projected CRS of the points.
        source : str
            Name for messages.

        Returns
        -------
        Terrain
        """
        import matplotlib.tri as mtri  # its trapezoid-map point location is O(log n)
        from scipy.interpolate import NearestNDInterpolator

        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        gx, gy = np.meshgrid(np.asarray(x, float), np.asarray(y, float))
        xy, keep = np.unique(p[:, :2], axis=0, return_index=True)
        z = p[keep, 2]
        heights = NearestNDInterpolator(xy, z)(gx, gy)
        if len(xy) >= 3 and np.linalg.matrix_rank(xy - xy.mean(axis=0)) == 2:
            c = xy.mean(axis=0)  # centred: the triangulation's tolerances are relative
            tri = mtri.Triangulation(xy[:, 0] - c[0], xy[:, 1] - c[1])
            linear = mtri.LinearTriInterpolator(tri, z)(gx - c[0], gy - c[1])
            heights = np.where(np.ma.getmaskarray(linear), heights, np.ma.getdata(linear))
        return cls(x, y, heights, crs, source=source)

    def __repr__(self) -> str:
        ny, nx = self.z.shape
        return (
            f"Terrain({self.source!r}, {nx} x {ny} nodes, {self.dx:g} x {self.dy:g} m, "
            f"{crs_label(self.crs, short=True)})"
        )
