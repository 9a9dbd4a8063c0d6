"""Clear lines of sight settled without Embree: a height grid over the scene and horizons.

:meth:`World.visibility <geotrack.world.World.visibility>` casts every segment. When the
same start points (a plan's target samples) are seen from many end points (the
waypoints of the orbits a search scores), most clear segments are clear by a margin
that plain geometry proves:

- :class:`HeightGrid` (one per World, built once from the triangles handed to Embree,
  :meth:`World.mesh_parts <geotrack.world.World.mesh_parts>`): on a regular grid of
  cells about :data:`CELL_M` wide, the highest vertex of every triangle whose bounding
  box meets the cell (every triangle lies below the highest of its vertices), and a
  pyramid of 2 x 2 maxima of it.
- per start point ``s``, a *horizon* (:class:`Horizons`): for azimuth bins and bands
  of horizontal distance, the largest slope ``(H + MARGIN_M - z_s) / rho`` of the
  cells around ``s``, ``H`` a cell's height bound and ``rho`` its horizontal distance
  from ``s`` (the cells nearest ``s`` at the grid's resolution, farther ones from
  coarser levels of the pyramid). A rising segment from ``s`` whose slope exceeds the
  horizon of its azimuth bin over every band up to its own length passes every cell
  its ground track crosses at least ``MARGIN_M`` above the cell's highest triangle:
  it is clear, and Embree is not asked.

Only the other segments are cast (one batched call, the rays of
:mod:`geotrack.world.rays`), so :meth:`Horizons.visibility` equals
``world.visibility(starts, ends)`` — the settled segments are clear in exact
arithmetic by :data:`MARGIN_M` (5 cm), some hundred times Embree's float32 error at
the scene's scale, and the cast ones are the same rays.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import open3d as o3d
from numba import njit
from numpy.typing import NDArray

from geotrack.world.rays import _ray, first_non_finite
from geotrack.world.sight import _EPS32

if TYPE_CHECKING:
    from geotrack.world import World

#: Width (m) of the height grid's cells (wider when the scene would need more cells).
CELL_M = 2.5
#: Most cells of a height grid (the cells widen beyond it).
MAX_CELLS = 4_000_000
#: Height (m) by which a settled segment clears every cell's highest triangle.
MARGIN_M = 0.05
#: Pad (m) of every cell's box in the horizon: float32 rays stray less than this.
PAD_M = 0.05
#: Cells (each way) of each pyramid level around a start point.
RING_CELLS = 8
#: Azimuth bins of a horizon (over the pseudo-angle ``[0, 4)``).
N_BINS = 128
#: Distance bands of a horizon (even in squared distance up to its reach).
N_BANDS = 8
#: Rays per Embree call (bounds the memory used).
_CHUNK_RAYS = 2_000_000


class HeightGrid:
    """Upper bounds of the scene's obstacles on a regular grid (local coordinates, m).

    Attributes
    ----------
    x0, y0 : float
        Corner of cell ``(0, 0)`` relative to the World's origin (m).
    cell_m : float
        Cell width (m) at level 0.
    levels : list of ndarray (ny_L, nx_L) float64
        Level ``L``: cells ``cell_m * 2**L`` wide; the highest triangle vertex
        (m, relative to the origin's z) over each cell, ``-inf`` where no triangle is.
    """

    def __init__(self, world: World) -> None:
        xmin, ymin, xmax, ymax = world.bounds
        o = world.origin
        pad = 2.0 * CELL_M
        self.x0, self.y0 = xmin - o[0] - pad, ymin - o[1] - pad
        w, h = xmax - xmin + 2 * pad, ymax - ymin + 2 * pad
        cell = CELL_M
        while math.ceil(w / cell) * math.ceil(h / cell) > MAX_CELLS:
            cell *= 2.0
        self.cell_m = cell
        nx, ny = math.ceil(w / cell), math.ceil(h / cell)
        top = np.full((ny, nx), -np.inf)
        for vertices, triangles in world.mesh_parts().values():
            _burn_triangles(
                np.ascontiguousarray(vertices, dtype=np.float64),
                np.ascontiguousarray(triangles, dtype=np.int64),
                self.x0,
                self.y0,
                cell,
                top,
            )
        self.levels = [top]
        while max(self.levels[-1].shape) > 1:
            a = self.levels[-1]
            a = np.pad(a, ((0, a.shape[0] % 2), (0, a.shape[1] % 2)), constant_values=-np.inf)
            self.levels.append(a.reshape(a.shape[0] // 2, 2, a.shape[1] // 2, 2).max(axis=(1, 3)))

    def packed(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """The levels in one flat array and ``(offset, ny, nx)`` per level (for numba)."""
        flat = np.concatenate([a.ravel() for a in self.levels])
        sizes = np.array([a.size for a in self.levels])
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        shapes = np.array([a.shape for a in self.levels])
        return flat, np.column_stack([offsets, shapes]).astype(np.int64)


def height_grid(world: World) -> HeightGrid | None:
    """The World's :class:`HeightGrid`, built on first use; None with Beer–Lambert foliage
    (its lines of sight are probabilities)."""
    if world.beer_lambert:
        return None
    cached = world.__dict__.get("_height_grid")
    if cached is None:
        cached = HeightGrid(world)
        world.__dict__["_height_grid"] = cached
    return cached


class Horizons:
    """The horizons of fixed start points (m, World CRS): :meth:`visibility` from them.

    Parameters
    ----------
    world : World
        The scene (without Beer–Lambert foliage).
    starts : ndarray (M, 3)
        Start points of the segments (a plan's target samples; finite).
    reach_m : float
        Longest horizontal length (m) of a segment the horizons settle (longer ones
        are cast).
    """

    def __init__(self, world: World, starts: NDArray[np.float64], reach_m: float) -> None:
        grid = height_grid(world)
        if grid is None:
            raise ValueError("horizons: a World with Beer-Lambert foliage sees probabilities")
        self.world = world
        self.starts = np.ascontiguousarray(starts, dtype=np.float64)
        self.local = self.starts - world.origin
        self.reach_m = float(reach_m)
        n_bands = N_BANDS
        self.band_m2 = self.reach_m**2 / n_bands
        flat, meta = grid.packed()
        self.slope = np.full((len(self.starts), N_BINS, n_bands), -np.inf)
        _horizons(self.local, flat, meta, grid.x0, grid.y0, grid.cell_m, self.reach_m, self.slope)
        self.n_cast = 0
        self.n_settled = 0

    def visibility(self, ends: NDArray[np.float64]) -> NDArray[np.bool_]:
        """``world.visibility(starts, ends)``: (M, K) True where the segment is clear.

        Parameters
        ----------
        ends : ndarray (K, 3)
            End points (m, World CRS; UAV positions).
        """
        world = self.world
        ends = np.ascontiguousarray(ends, dtype=np.float64).reshape(-1, 3)
        m, k = len(self.starts), len(ends)
        if first_non_finite(ends) >= 0 or first_non_finite(self.starts) >= 0:
            return world.visibility(self.starts, ends)  # its InputError
        out = np.empty((m, k), dtype=bool)
        rows = max(1, _CHUNK_RAYS // max(k, 1))
        for r0 in range(0, m, rows):
            part = slice(r0, min(m, r0 + rows))
            settled = out[part]
            _settled(self.local[part], ends, world.origin, self.slope[part], self.band_m2, settled)
            index = np.flatnonzero(~settled)
            self.n_cast += len(index)
            self.n_settled += settled.size - len(index)
            if len(index):
                rays = np.empty((len(index), 6), dtype=np.float32)
                _pair_rays_at(self.starts[part], ends, index, world.origin, _EPS32, rays)
                hit = world.scene.test_occlusions(
                    o3d.core.Tensor.from_numpy(rays), tnear=0.0, tfar=1.0
                ).numpy()
                settled.reshape(-1)[index] = ~hit
        return out


@njit(cache=True, nogil=True, inline="always")
def _separates(nx, ny, px, py, qx, qy, rx, ry, x0, y0, x1, y1):  # pragma: no cover - compiled
    """Whether the axis ``(nx, ny)`` separates triangle ``pqr`` from box ``[x0, x1] x [y0, y1]``
    (projections apart by more than a micrometre: touching is overlapping)."""
    a, b, c = nx * px + ny * py, nx * qx + ny * qy, nx * rx + ny * ry
    t_lo, t_hi = min(a, b, c), max(a, b, c)
    b_lo = min(nx * x0, nx * x1) + min(ny * y0, ny * y1)
    b_hi = max(nx * x0, nx * x1) + max(ny * y0, ny * y1)
    tol = 1e-6 * (abs(nx) + abs(ny))
    return t_hi < b_lo - tol or b_hi < t_lo - tol


@njit(cache=True, nogil=True)
def _burn_triangles(v, tri, x0, y0, cell, top):  # pragma: no cover - compiled
    """Raise ``top`` over the cells each triangle's ground projection meets (separating
    axes: the cell's two and the triangle's three edge normals) to its highest vertex."""
    ny, nx = top.shape
    for t in range(tri.shape[0]):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        px, py, qx, qy, rx, ry = v[a, 0], v[a, 1], v[b, 0], v[b, 1], v[c, 0], v[c, 1]
        z = max(v[a, 2], v[b, 2], v[c, 2])
        j0 = max(int(math.floor((min(px, qx, rx) - x0) / cell)), 0)
        j1 = min(int(math.floor((max(px, qx, rx) - x0) / cell)), nx - 1)
        i0 = max(int(math.floor((min(py, qy, ry) - y0) / cell)), 0)
        i1 = min(int(math.floor((max(py, qy, ry) - y0) / cell)), ny - 1)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                if z <= top[i, j]:
                    continue
                if i1 > i0 or j1 > j0:  # a box of one cell meets it
                    bx0, by0 = x0 + j * cell, y0 + i * cell
                    bx1, by1 = bx0 + cell, by0 + cell
                    if (
                        _separates(qy - py, px - qx, px, py, qx, qy, rx, ry, bx0, by0, bx1, by1)
                        or _separates(ry - qy, qx - rx, px, py, qx, qy, rx, ry, bx0, by0, bx1, by1)
                        or _separates(py - ry, rx - px, px, py, qx, qy, rx, ry, bx0, by0, bx1, by1)
                    ):
                        continue
                top[i, j] = z


@njit(cache=True, nogil=True, inline="always")
def _pseudo_angle(dx, dy):  # pragma: no cover - compiled
    """A monotone stand-in for the azimuth of ``(dx, dy)``, in ``[0, 4)`` (no atan2)."""
    p = dy / (abs(dx) + abs(dy))
    if dx < 0.0:
        return 2.0 - p
    if dy < 0.0:
        return 4.0 + p
    return p


@njit(cache=True, nogil=True)
def _horizons(starts, flat, meta, x0, y0, cell, reach, slope):  # pragma: no cover - compiled
    """Fill ``slope`` (M, bins, bands): the largest cell slope per azimuth bin and band,
    then the running maximum over the bands."""
    n_bins, n_bands = slope.shape[1], slope.shape[2]
    scale = n_bins / 4.0
    band_m2 = reach * reach / n_bands
    for s in range(starts.shape[0]):
        sx, sy, sz = starts[s, 0], starts[s, 1], starts[s, 2]
        blind = False
        for lev in range(meta.shape[0]):
            off, ny, nx = meta[lev, 0], meta[lev, 1], meta[lev, 2]
            cs = cell * (1 << lev)
            ci = int(math.floor((sy - y0) / cs))
            cj = int(math.floor((sx - x0) / cs))
            pi = int(math.floor((sy - y0) / (cs / 2.0)))  # the finer level's centre cell
            pj = int(math.floor((sx - x0) / (cs / 2.0)))
            for i in range(max(ci - RING_CELLS, 0), min(ci + RING_CELLS, ny - 1) + 1):
                for j in range(max(cj - RING_CELLS, 0), min(cj + RING_CELLS, nx - 1) + 1):
                    if lev > 0 and (
                        2 * i >= pi - RING_CELLS
                        and 2 * i + 1 <= pi + RING_CELLS
                        and 2 * j >= pj - RING_CELLS
                        and 2 * j + 1 <= pj + RING_CELLS
                    ):
                        continue  # covered by the finer level
                    rise = flat[off + i * nx + j] + MARGIN_M - sz
                    if rise <= 0.0:
                        continue  # below the start: no rising segment meets it
                    bx0 = x0 + j * cs - PAD_M - sx
                    bx1 = x0 + (j + 1) * cs + PAD_M - sx
                    by0 = y0 + i * cs - PAD_M - sy
                    by1 = y0 + (i + 1) * cs + PAD_M - sy
                    gx = max(bx0, 0.0, -bx1)
                    gy = max(by0, 0.0, -by1)
                    rho = math.sqrt(gx * gx + gy * gy)
                    if rho <= 0.0:
                        blind = True  # a cell under the start itself reaches above it
                        break
                    if rho >= reach:
                        continue
                    t = rise / rho
                    band = min(int(rho * rho / band_m2), n_bands - 1)
                    # the cell's azimuths: the corners' pseudo-angles around the centre's
                    c = _pseudo_angle((bx0 + bx1) / 2.0, (by0 + by1) / 2.0)
                    lo, hi = 0.0, 0.0
                    for cx, cy in ((bx0, by0), (bx1, by0), (bx0, by1), (bx1, by1)):
                        d = _pseudo_angle(cx, cy) - c
                        if d > 2.0:
                            d -= 4.0
                        elif d < -2.0:
                            d += 4.0
                        lo = min(lo, d)
                        hi = max(hi, d)
                    b0 = int(math.floor((c + lo) * scale)) - 1
                    b1 = int(math.floor((c + hi) * scale)) + 1
                    for b in range(b0, b1 + 1):
                        bb = b % n_bins
                        if t > slope[s, bb, band]:
                            slope[s, bb, band] = t
                if blind:
                    break
            if blind or RING_CELLS * cs >= reach:
                break  # every cell within reach was met
        if blind:
            slope[s, :, :] = np.inf
            continue
        for b in range(n_bins):
            for band in range(1, n_bands):
                if slope[s, b, band - 1] > slope[s, b, band]:
                    slope[s, b, band] = slope[s, b, band - 1]


@njit(cache=True, nogil=True, fastmath=True)
def _settled(local, ends, origin, slope, band_m2, out):  # pragma: no cover - compiled
    """``out[s, u]``: whether the horizon of start ``s`` settles the segment to end ``u`` as
    clear. Fast math is safe here: a bin off by one is covered (every cell's bins are
    padded by one), and the slope test has :data:`MARGIN_M` of slack."""
    m, k = local.shape[0], ends.shape[0]
    n_bins, n_bands = slope.shape[1], slope.shape[2]
    scale = n_bins / 4.0
    reach2 = n_bands * band_m2
    inv_band = 1.0 / band_m2
    for s in range(m):
        sx = local[s, 0] + origin[0]
        sy = local[s, 1] + origin[1]
        sz = local[s, 2] + origin[2]
        row = slope[s].ravel()
        for u in range(k):
            dx = ends[u, 0] - sx
            dy = ends[u, 1] - sy
            dz = ends[u, 2] - sz
            a = abs(dx) + abs(dy)
            d2 = dx * dx + dy * dy
            p = dy / max(a, 1e-30)
            pa = 2.0 - p if dx < 0.0 else (4.0 + p if dy < 0.0 else p)
            b = min(max(int(pa * scale), 0), n_bins - 1)
            band = min(int(d2 * inv_band), n_bands - 1)
            t = row[b * n_bands + band]
            clear = (t <= 0.0) | (dz * dz > t * t * d2)
            out[s, u] = (dz > 0.0) & (a > 0.0) & (d2 < reach2) & clear


@njit(cache=True, nogil=True)
def _pair_rays_at(starts, ends, index, origin, eps, rays):  # pragma: no cover - compiled
    """The rays of the pairs ``index`` (flat ``s * K + u``) of ``starts`` x ``ends``."""
    k = ends.shape[0]
    ox, oy, oz = origin[0], origin[1], origin[2]
    for n in range(index.shape[0]):
        s, u = index[n] // k, index[n] % k
        _ray(
            starts[s, 0],
            starts[s, 1],
            starts[s, 2],
            ends[u, 0],
            ends[u, 1],
            ends[u, 2],
            ox,
            oy,
            oz,
            eps,
            rays[n],
        )
