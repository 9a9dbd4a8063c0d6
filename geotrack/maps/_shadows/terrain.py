"""The terrain of a shadow map: a conservative per-position test by blocks, and where it is solid.

Over a DEM, :func:`geotrack.maps._shadows.grid.grid_visibility` needs, for every UAV
position, the cells whose segment to the UAV provably clears the terrain
(the others get a ray). :class:`TerrainBounds` bounds the terrain between a
cell and the UAV by the highest DEM node and the steepest DEM triangle in
the rectangle of DEM cells between them (:mod:`geotrack.maps._shadows.terrain_kernels`),
on DEM cells merged ``coarse`` x ``coarse`` (a larger rectangle: still a
bound), and decides square blocks of map cells at once.

It also says whether the terrain under the map is solid enough for the
shadows of buildings standing on it to count below their base
(:attr:`TerrainBounds.solid_below`, the proof is in :mod:`geotrack.maps._shadows.grid`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from geotrack.maps._shadows import terrain_kernels as terrain_k
from geotrack.maps._shadows.geometry import END_CUT_M

if TYPE_CHECKING:
    from geotrack.world import World

#: Side (map cells) of the square blocks decided at once.
BLOCK_CELLS = 8


def _block_max(values: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    """Maxima of ``values`` (n, m) over ``k`` x ``k`` blocks (the last ones may be smaller)."""
    n, m = values.shape
    rows = np.maximum.reduceat(values, np.arange(0, n, k), axis=0)
    return np.maximum.reduceat(rows, np.arange(0, m, k), axis=1)


class TerrainBounds:
    """Per-position terrain test of a map's cells, block by block.

    Parameters
    ----------
    world : World
        A World with terrain.
    grid_box : ndarray (2, 2)
        ``[[xmin, ymin], [xmax, ymax]]`` of the map (m).
    pos : ndarray (P, 3)
        Every UAV position of the map (m).
    cells : ndarray (K,) int64
        Flat indices ``r * cols + c`` of the map cells with a target.
    cols : int
        Columns of the map.
    xy : ndarray (K, 2)
        Cell centres (m).
    zt, ground : ndarray (K,)
        Target and ground heights at the cells (m).
    eta : float
        The map's perturbation bound (m, :func:`geotrack.maps._shadows.geometry.eta_bound`).
    res : float
        Cell size (m).
    """

    def __init__(
        self,
        world: World,
        grid_box: NDArray[np.float64],
        pos: NDArray[np.float64],
        cells: NDArray[np.int64],
        cols: int,
        xy: NDArray[np.float64],
        zt: NDArray[np.float64],
        ground: NDArray[np.float64],
        eta: float,
        res: float,
    ) -> None:
        t = world.terrain
        if t is None:
            raise ValueError("terrain bounds need a World with terrain")
        self.margin = 2.0 * eta + 1e-6
        self.cols = cols
        lo = np.minimum(grid_box[0], pos[:, :2].min(axis=0))
        hi = np.maximum(grid_box[1], pos[:, :2].max(axis=0))
        ny, nx = t.z.shape
        fj0 = int(np.floor((lo[0] - t.x[0]) / t.dx))
        fj1 = int(np.ceil((hi[0] - t.x[0]) / t.dx))
        fi0 = int(np.floor((lo[1] - t.y[0]) / t.dy))
        fi1 = int(np.ceil((hi[1] - t.y[0]) / t.dy))
        j0, j1 = int(np.clip(fj0, 0, nx - 2)), int(np.clip(fj1, 0, nx - 1))
        i0, i1 = int(np.clip(fi0, 0, ny - 2)), int(np.clip(fi1, 0, ny - 1))
        j1, i1 = max(j1, j0 + 1), max(i1, i0 + 1)
        z = t.z[i0 : i1 + 1, j0 : j1 + 1]
        z00, z10, z01, z11 = z[:-1, :-1], z[:-1, 1:], z[1:, :-1], z[1:, 1:]
        with np.errstate(invalid="ignore"):
            top = np.maximum(np.maximum(z00, z10), np.maximum(z01, z11))
            slope = np.maximum(
                np.hypot((z10 - z00) / t.dx, (z11 - z10) / t.dy),  # triangle (00, 10, 11)
                np.hypot((z11 - z01) / t.dx, (z01 - z00) / t.dy),  # triangle (00, 11, 01)
            )
        top = np.where(np.isfinite(top), top, np.inf)
        slope = np.where(np.isfinite(slope), slope, np.inf)
        # the DEM, one cell more on every side, holds every track within eta of the map's
        inside = fj0 >= 1 and fi0 >= 1 and fj1 <= nx - 2 and fi1 <= ny - 2
        complete = inside and bool(np.isfinite(t.z[fi0 - 1 : fi1 + 2, fj0 - 1 : fj1 + 2]).all())
        lift = zt - ground
        self.solid_below = complete and bool(
            lift.size and lift.min() > END_CUT_M + 2.0 * eta + slope.max() * (END_CUT_M + eta)
        )
        self.coarse = max(1, int(round(BLOCK_CELLS * res / max(t.dx, t.dy))))
        self.top = _block_max(top, self.coarse)
        self.slope = _block_max(slope, self.coarse)
        self.x0, self.y0, self.dx, self.dy = t.x[j0], t.y[i0], t.dx, t.dy
        self._blocks(cells, xy, zt, lift)

    def _blocks(self, cells, xy, zt, lift) -> None:
        """Group the cells by block; each block's index box and worst-case values."""
        r, c = np.divmod(cells, self.cols)
        n_bc = -(-self.cols // BLOCK_CELLS)
        block = (r // BLOCK_CELLS) * n_bc + c // BLOCK_CELLS
        order = np.argsort(block, kind="stable")
        block = block[order]
        self.cell = cells[order]
        i, j = self._cell(xy[order, 0], xy[order, 1])
        self.cell_dem = np.column_stack([i, j])
        self.cell_val = np.empty((len(order), 4))
        self.cell_val[:, :2] = xy[order]
        self.cell_val[:, 2] = zt[order]
        self.cell_val[:, 3] = lift[order]
        start = np.flatnonzero(np.r_[True, block[1:] != block[:-1]]) if block.size else block
        self.blk_start = np.r_[start, block.size].astype(np.int64)

        def per_block(ufunc: np.ufunc, v: NDArray) -> NDArray:
            return ufunc.reduceat(v, start) if block.size else v[:0]

        lo, hi = np.minimum, np.maximum
        self.blk_idx = np.column_stack(
            [per_block(lo, i), per_block(hi, i), per_block(lo, j), per_block(hi, j)]
        ).astype(np.int64)
        v = self.cell_val
        self.blk_val = np.column_stack(
            [per_block(lo, v[:, 2]), per_block(hi, v[:, 2]), per_block(lo, v[:, 3]),
             per_block(lo, v[:, 0]), per_block(hi, v[:, 0]), per_block(lo, v[:, 1]),
             per_block(hi, v[:, 1])]
        )  # fmt: skip

    def _cell(self, x: NDArray, y: NDArray) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Coarse DEM cell (row, column) holding each point, clipped into the window."""
        n, m = self.top.shape
        k = self.coarse
        # integer floor division (the same values as float ``//``, several times faster)
        i = np.floor((np.asarray(y) - self.y0) / self.dy).astype(np.int64) // k
        j = np.floor((np.asarray(x) - self.x0) / self.dx).astype(np.int64) // k
        return np.minimum(np.maximum(i, 0), n - 1), np.minimum(np.maximum(j, 0), m - 1)

    def scratch(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Buffers for :meth:`mark` (one pair per thread)."""
        return np.empty_like(self.top), np.empty_like(self.slope)

    def mark(
        self,
        uav: NDArray[np.float64],
        bits: NDArray[np.uint8],
        flag: int,
        span_lo: NDArray[np.int64],
        span_hi: NDArray[np.int64],
        scratch: tuple[NDArray[np.float64], NDArray[np.float64]],
    ) -> int:
        """OR ``flag`` into ``bits`` (rows, cols) of the cells whose segment to ``uav`` is not
        provably clear of the terrain
        (:func:`~geotrack.maps._shadows.terrain_kernels.mark_terrain`); widen
        the spans over them. Returns the blocks tested cell by cell."""
        n, m = self.top.shape
        k = self.coarse
        iw = min(max(int(np.floor((uav[1] - self.y0) / self.dy)) // k, 0), n - 1)
        jw = min(max(int(np.floor((uav[0] - self.x0) / self.dx)) // k, 0), m - 1)
        top_rect, slope_rect = scratch
        terrain_k.rectangle_max(self.top, iw, jw, top_rect)
        terrain_k.rectangle_max(self.slope, iw, jw, slope_rect)
        return terrain_k.mark_terrain(
            top_rect, slope_rect, self.blk_idx, self.blk_val, self.blk_start, self.cell,
            self.cell_dem, self.cell_val, float(uav[0]), float(uav[1]), float(uav[2]),
            self.margin, self.cols, bits, flag, span_lo, span_hi,
        )  # fmt: skip
