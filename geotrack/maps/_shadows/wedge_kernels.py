"""Compiled kernels that burn the wedges of a shadow map over terrain
(:mod:`geotrack.maps._shadows.grid`).

Over a DEM every target has its own height, so each footprint edge's wedge
(the ground behind it as seen from the UAV) is compared with the height of
the plane through the UAV and the edge's roof line, row by row
(:func:`burn_wedges`). A row's interval whose plane is above all of its
targets is burned without comparing cells, one below all of them is skipped;
only the rest are compared cell by cell.

Grid convention and the inclusive rule: :mod:`geotrack.maps._shadows.kernels`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from geotrack.maps._shadows.kernels import (
    all_settled,
    edge_setup,
    far_scale,
    polygon_lines,
    row_span,
    settle_cells,
)

#: Relative float64 rounding allowance of the plane heights (a few ulps per operation).
_REL = 1e-14

#: Cells per run of a row whose target heights :func:`burn_wedges` bounds at once (a power of 2).
ROW_BLOCK_BITS = 3
ROW_BLOCK = 1 << ROW_BLOCK_BITS

#: Side (cells) of the square tiles whose lowest target bounds where a shadow can end.
TILE = 8


@njit(cache=True, nogil=True)
def run_bounds(block_min, block_max, r, c0, c1):
    """Lowest and highest target (m) of the runs of :data:`ROW_BLOCK` cells holding the cells
    ``c0 .. c1`` of row ``r``: bounds of those cells' targets."""
    z_lo = np.inf
    z_hi = -np.inf
    for b in range(c0 >> ROW_BLOCK_BITS, (c1 >> ROW_BLOCK_BITS) + 1):
        z_lo = min(z_lo, block_min[r, b])
        z_hi = max(z_hi, block_max[r, b])
    return z_lo, z_hi


@njit(cache=True, nogil=True)
def box_min(tile_min, x0, y0, res, x_lo, x_hi, y_lo, y_hi):
    """Lowest target height (m) of the cells whose centre is in the box ``[x_lo, x_hi] x
    [y_lo, y_hi]`` (m), or lower: the minimum over the :data:`TILE` x :data:`TILE` tiles
    holding them (``tile_min``, inf for tiles without a target); inf when there is none."""
    n_r, n_c = tile_min.shape
    r0 = max(0, int(np.ceil((y0 - y_hi) / res - 0.5)) // TILE)
    r1 = min(n_r - 1, int(np.floor((y0 - y_lo) / res - 0.5)) // TILE)
    c0 = max(0, int(np.ceil((x_lo - x0) / res - 0.5)) // TILE)
    c1 = min(n_c - 1, int(np.floor((x_hi - x0) / res - 0.5)) // TILE)
    low = np.inf
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            low = min(low, tile_min[r, c])
    return low


@njit(cache=True, nogil=True)
def burn_wedges(
    bits,
    settled,
    span_lo,
    span_hi,
    zt,
    row_min,
    block_min,
    block_max,
    tile_min,
    x0,
    y0,
    res,
    wx,
    wy,
    wz,
    px,
    py,
    qx,
    qy,
    top,
    zbase,
    handed,
    zmin,
    reach,
    flag,
    sure,
):
    """OR ``flag`` into the cells a set of prism edges may (or surely) shadow.

    For an edge ``p -> q`` of a footprint (interior on its left) with roof
    height ``top``, seen from the waypoint ``W = (wx, wy, wz)``, the wedge is
    ``{W + s (c - W) : c on [p, q], s >= 1}`` and the plane through ``W`` and
    the roof line has height ``h = wz + (top - wz) s`` at scale ``s``. A
    target of height ``z`` in the wedge has its segment to ``W`` pass over the
    edge at or below the roof iff ``z <= h``. Only the edges that can carry
    the maximum of ``h`` are burned: those facing away from ``W`` when the
    roof is below the waypoint, towards it when at or above.

    Parameters
    ----------
    bits : ndarray (rows, cols) uint8
        Receives ``bits |= flag``.
    settled : ndarray (rows, ceil(cols / 64)) uint64
        Bit rows of the cells settled already (surely shadowed, or without a
        target): a row of a wedge with only such cells is skipped; with
        ``sure``, the rows burned as a whole are settled
        (:func:`~geotrack.maps._shadows.kernels.settle_cells`).
    span_lo, span_hi : ndarray (rows,) int64
        Widened in place to cover every column given a bit in each row.
    zt : ndarray (rows, cols) float64
        Target heights (m); NaN cells are skipped.
    row_min : ndarray (rows,) float64
        Lowest target height of each row (m; inf without targets): where a
        wedge's plane is below it, no cell of the row can be burned, and the
        row's scan stops there.
    block_min, block_max : ndarray (rows, ceil(cols / ROW_BLOCK)) float64
        Lowest and highest target height (m; inf / -inf without targets) of
        each run of :data:`ROW_BLOCK` cells of a row: a row's interval whose
        plane is above every target of its runs is burned without comparing
        cells (below every target: skipped).
    tile_min : ndarray (ceil(rows / TILE), ceil(cols / TILE)) float64
        Lowest target height (m; inf without targets) of each :data:`TILE` x
        :data:`TILE` tile: a wedge ends where its plane is below the lowest
        target of the tiles under it (:func:`box_min`).
    x0, y0, res : float
        Top-left grid corner and cell size (m).
    wx, wy, wz : float
        Waypoint (m).
    px, py, qx, qy : ndarray (E,) float64
        Edge end points (m).
    top : ndarray (E,) float64
        Roof height of each edge (m).
    zbase : ndarray (E,) float64
        With ``sure``: only targets at or above this height are burned.
    handed : ndarray (E,) float64
        Edges with ``handed < wz`` are skipped (their prism's shadows are
        burned by :func:`geotrack.maps._shadows.prism_kernels.burn_prisms`); ``+inf``: never.
    zmin : float
        Lowest target height of the grid (m): wedges end where ``h < zmin``.
    reach : float
        Horizontal distance (m) from ``W`` beyond which no cell lies.
    flag : int
        Bit to set.
    sure : bool
        False: burn ``z <= h + tol`` (may be shadowed). True: burn
        ``zbase <= z < h - tol`` (surely shadowed); ``tol`` bounds the float64
        rounding of ``h``.
    """
    rows, cols = zt.shape
    vx = np.empty(4)
    vy = np.empty(4)
    lines = np.empty((2, 4, 3))
    f = np.uint8(flag)
    for e in range(len(px)):
        if handed[e] < wz:
            continue
        ax, ay, bx, by, den, tall, dist, use = edge_setup(px, py, qx, qy, top, e, wx, wy, wz)
        if not use:
            continue
        ex = bx - ax
        ey = by - ay
        # both passes cut where the plane meets the lowest target under the wedge (twice:
        # each cut shrinks the tiles under it); the cells test the rest
        z_cut = zmin
        for it in range(3):
            s_far = far_scale(reach, dist, wz, z_cut, top[e], tall, False)
            vx[0] = ax
            vy[0] = ay
            vx[1] = bx
            vy[1] = by
            vx[2] = s_far * bx
            vy[2] = s_far * by
            vx[3] = s_far * ax
            vy[3] = s_far * ay
            if it == 2 or tall:
                break
            z_low = box_min(tile_min, x0, y0, res, vx.min() + wx, vx.max() + wx, vy.min() + wy,
                            vy.max() + wy)  # fmt: skip
            if not z_low > z_cut:
                break
            z_cut = z_low
        if z_cut == np.inf:
            continue  # no target under the wedge
        if vx.max() + wx < x0 or vx.min() + wx > x0 + cols * res:  # left or right of the grid
            continue
        n_left, n_right = polygon_lines(vx, vy, 4, lines)
        dz = top[e] - wz
        scale = abs(dz) * (np.hypot(ex, ey) * (reach + np.hypot(ax, ay))) / abs(den)
        tol = 1e-9 + _REL * (abs(wz) + abs(top[e]) + 4.0 * scale)
        # h(x, y) = wz + dz * (ex * y - ey * x) / den, x and y relative to W
        gx = -dz * ey / den
        gy = dz * ex / den
        step = gx * res
        h_col0 = wz + gx * (x0 + 0.5 * res - wx)
        zb = zbase[e]
        r0 = max(0, int(np.ceil((y0 - wy - vy.max()) / res - 0.5)))
        r1 = min(rows - 1, int(np.floor((y0 - wy - vy.min()) / res - 0.5)))
        for r in range(r0, r1 + 1):
            if not np.isfinite(row_min[r]):
                continue
            yc = y0 - (r + 0.5) * res - wy
            c0, c1 = row_span(lines, n_left, n_right, yc, wx, x0, res, cols)
            if c0 > c1:
                continue
            h_row = h_col0 + gy * yc
            # the plane h_row + step c is linear along the row: keep the cells where it is
            # not below the row's lowest target (one cell of slack for the rounding)
            floor_z = row_min[r] + (tol if sure else -tol)
            if step != 0.0:
                t = (floor_z - h_row) / step  # the column where the plane meets floor_z
                if step > 0.0:
                    if t > c1 + 1:
                        continue
                    if t > c0:
                        c0 = max(c0, int(np.ceil(t)) - 1)
                else:
                    if t < c0 - 1:
                        continue
                    if t < c1:
                        c1 = min(c1, int(np.floor(t)) + 1)
            elif h_row < floor_z:
                continue
            if c0 > c1 or all_settled(settled, r, c0, c1):
                continue
            z_lo, z_hi = run_bounds(block_min, block_max, r, c0, c1)
            # the plane at both ends of the interval bounds it (it is linear along the row)
            ha = h_row + step * c0
            hb = h_row + step * c1
            if sure:
                if max(ha, hb) - tol <= z_lo:
                    continue  # no target below the plane
                deep = min(ha, hb) - tol > z_hi and z_lo >= zb
            else:
                if max(ha, hb) + tol < z_lo:
                    continue  # no target at or below the plane
                deep = min(ha, hb) + tol >= z_hi
            span_lo[r] = min(span_lo[r], c0)
            span_hi[r] = max(span_hi[r], c1)
            out = bits[r]
            if deep:  # every target of the interval is below (or on) the plane
                for c in range(c0, c1 + 1):
                    out[c] |= f
                if sure:
                    settle_cells(settled, r, c0, c1)
                continue
            row = zt[r]
            # branch-free (vectorised) loops; comparisons with NaN are False
            if sure:
                lim = h_row - tol
                for c in range(c0, c1 + 1):
                    z = row[c]
                    out[c] |= f * np.uint8((z < lim + step * c) & (z >= zb))
            else:
                lim = h_row + tol
                for c in range(c0, c1 + 1):
                    out[c] |= f * np.uint8(row[c] <= lim + step * c)
