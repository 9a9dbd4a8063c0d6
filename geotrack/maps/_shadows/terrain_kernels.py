"""Compiled kernels of a shadow map's conservative terrain test
(:mod:`geotrack.maps._shadows.terrain`).

Loops that numpy cannot vectorise without a full (cells x UAV positions)
array, each compiled once by numba (``cache=True``):

* :func:`rectangle_max`: the maximum of a grid over the rectangle between
  every cell and one corner cell (the UAV's), in one pass.
* :func:`mark_terrain`: blocks of map cells whose segments to the UAV all
  provably clear the terrain are skipped at once; the cells of the other
  blocks are tested one by one, and those not provably clear get a bit.

Map cells are numbered as in :mod:`geotrack.maps._shadows.cell_kernels`: flat index
``r * cols + c``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def rectangle_max(values, iw, jw, out):
    """Maximum of ``values`` over the rectangle of cells between each cell and ``(iw, jw)``.

    Parameters
    ----------
    values : ndarray (n, m) float64
        Per-cell values.
    iw, jw : int
        The corner cell shared by every rectangle (clipped into the grid).
    out : ndarray (n, m) float64
        Receives ``max(values[min(i, iw):max(i, iw) + 1, min(j, jw):max(j, jw) + 1])``.
    """
    n, m = values.shape
    # the quadrants towards +i and +j first: the others continue from the row iw and
    # the column jw they computed
    for di in (1, -1):
        i_start = iw if di == 1 else iw - 1
        i_stop = n if di == 1 else -1
        if di == -1 and iw == 0:
            continue
        for dj in (1, -1):
            j_start = jw if dj == 1 else jw - 1
            j_stop = m if dj == 1 else -1
            if dj == -1 and jw == 0:
                continue
            for i in range(i_start, i_stop, di):
                for j in range(j_start, j_stop, dj):
                    v = values[i, j]
                    if i != iw:
                        v = max(v, out[i - di, j])
                    if j != jw:
                        v = max(v, out[i, j - dj])
                    out[i, j] = v
    return out


@njit(cache=True, nogil=True)
def _corner_max(values, i0, i1, j0, j1):
    """Largest of ``values`` at the four corners of the index box ``[i0, i1] x [j0, j1]``."""
    return max(max(values[i0, j0], values[i0, j1]), max(values[i1, j0], values[i1, j1]))


@njit(cache=True, nogil=True)
def mark_terrain(hmax, gmax, blk_idx, blk_val, blk_start, cell, cell_dem, cell_val, wx, wy, wz,
                 margin, cols, bits, flag, span_lo, span_hi):  # fmt: skip
    """OR ``flag`` into the cells whose segment to ``W`` is not provably ``margin`` above terrain.

    A segment from a target ``T`` (height ``z``, ground ``g``) to ``W`` has its
    ground track in the rectangle of DEM cells between ``T``'s and ``W``'s,
    where the terrain is at most ``hmax`` and its slope at most ``gmax``. It is
    clear when ``hmax + margin < z`` (it never dips below ``z``), or when
    ``z - g - margin > 0`` and ``z - g - margin > gmax r - (wz - z)`` (the
    terrain rises from ``g`` by at most ``gmax`` per metre along the track, the
    segment by ``(wz - z) / r``; ``r`` the horizontal distance ``T`` to ``W``).

    A block of cells is tested first with the worst case of its cells: the
    rectangle maxima at the four corners of its DEM cells' index box bound
    those of every cell in it (a rectangle from ``W``'s cell to any cell of
    the box lies in the union of the rectangles to its corners), its lowest
    target, highest target, smallest ``z - g`` and farthest cell-centre box
    corner. Only the cells of a block that fails are tested one by one.

    Parameters
    ----------
    hmax, gmax : ndarray (n, m) float64
        :func:`rectangle_max` of the (coarse) DEM cells' highest node and
        steepest triangle towards ``W``'s cell (``+inf`` with no-data nodes).
    blk_idx : ndarray (B, 4) int64
        Per block: the DEM cell index box ``i0, i1, j0, j1`` of its cells.
    blk_val : ndarray (B, 7) float64
        Per block: lowest and highest target, smallest ``z - g`` (m), and the
        box of its cell centres ``x0, x1, y0, y1`` (m).
    blk_start : ndarray (B + 1,) int64
        Block ``b`` owns the cells ``blk_start[b] : blk_start[b + 1]``.
    cell : ndarray (K,) int64
        Flat map index of each cell.
    cell_dem : ndarray (K, 2) int64
        DEM cell (row, column in ``hmax``) of each cell.
    cell_val : ndarray (K, 4) float64
        Per cell: centre ``x, y`` (m), target height ``z`` and ``z - g`` (m).
    wx, wy, wz : float
        UAV position (m).
    margin : float
        Required clearance (m).
    cols : int
        Columns of the map.
    bits : ndarray (rows, cols) uint8
        Receives ``|= flag`` where the terrain is not provably clear.
    flag : int
        The bit to set.
    span_lo, span_hi : ndarray (rows,) int64
        Widened in place to cover every cell that gets the bit.

    Returns
    -------
    int
        Blocks whose cells were tested one by one.
    """
    f = np.uint8(flag)
    failed = 0
    for b in range(len(blk_start) - 1):
        i0, i1, j0, j1 = blk_idx[b, 0], blk_idx[b, 1], blk_idx[b, 2], blk_idx[b, 3]
        h = _corner_max(hmax, i0, i1, j0, j1)
        if h + margin < blk_val[b, 0]:
            continue
        g = _corner_max(gmax, i0, i1, j0, j1)
        rx = max(abs(wx - blk_val[b, 3]), abs(wx - blk_val[b, 4]))
        ry = max(abs(wy - blk_val[b, 5]), abs(wy - blk_val[b, 6]))
        lift = blk_val[b, 2] - margin
        if lift > 0.0 and lift > g * np.sqrt(rx * rx + ry * ry) - (wz - blk_val[b, 1]):
            continue
        failed += 1
        for k in range(blk_start[b], blk_start[b + 1]):
            i, j = cell_dem[k, 0], cell_dem[k, 1]
            z = cell_val[k, 2]
            lift = cell_val[k, 3] - margin
            r = np.sqrt((cell_val[k, 0] - wx) ** 2 + (cell_val[k, 1] - wy) ** 2)
            if hmax[i, j] + margin < z or (lift > 0.0 and lift > gmax[i, j] * r - (wz - z)):
                continue
            row = cell[k] // cols
            c = cell[k] - row * cols
            bits[row, c] |= f
            span_lo[row] = min(span_lo[row], c)
            span_hi[row] = max(span_hi[row], c)
    return failed
