"""Compiled kernel that burns the shadows of convex prisms over terrain
(:mod:`geotrack.maps._shadows.grid`).

A convex footprint ``F`` below the UAV ``W`` shadows the homothetic sweep
``{W + s (c - W) : c in F, s >= 1}`` (:func:`geotrack.maps._shadows.kernels.sweep_hull`),
and there the height of its shadow, ``max`` over the wedges of
:func:`geotrack.maps._shadows.wedge_kernels.burn_wedges` containing a cell, is the
*minimum* of the planes of its edges facing away from ``W``: the scale at
which the ray from ``W`` through a cell leaves ``K = conv(W, F)`` is the
gauge of ``K``, the largest of the linear gauges of those edges, and the
plane ``wz + (top - wz) s`` decreases with ``s``. So one interval per row
and prism carries both the may-shadow test of ``P+`` and the surely-shadowed
test of ``P-`` (:func:`burn_prisms`), instead of one interval per wedge and
pass. Prisms at or above the UAV stay with the wedges.

Grid convention and the inclusive rule: :mod:`geotrack.maps._shadows.kernels`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from geotrack.maps._shadows.kernels import (
    MAYBE,
    SURE,
    all_settled,
    far_scale,
    footprint_distance,
    polygon_lines,
    row_span,
    settle_cells,
    sweep_hull,
)
from geotrack.maps._shadows.prisms import PRISM_VERTICES
from geotrack.maps._shadows.wedge_kernels import _REL, box_min, run_bounds

#: Vertices of a sweep hull of a footprint of :data:`PRISM_VERTICES` vertices.
_HULL = 2 * PRISM_VERTICES + 2


@njit(cache=True, nogil=True)
def _back_planes(vx, vy, v0, n, wx, wy, wz, top, reach, x0, res, planes):
    """The planes through ``W`` and the roof lines of the edges of ``(vx, vy)[v0 : v0 + n]``
    (counter-clockwise) that face away from ``W``, as ``(h at column 0 and y = 0, dh/dy,
    dh per column)`` rows of ``planes`` (padded with planes at ``+inf``); returns the
    rounding tolerance of their heights (as in
    :func:`~geotrack.maps._shadows.wedge_kernels.burn_wedges`)."""
    dz = top - wz
    tol = 0.0
    k = 0
    for i in range(n):
        ax = vx[v0 + i] - wx
        ay = vy[v0 + i] - wy
        ex = vx[v0 + (i + 1) % n] - wx - ax
        ey = vy[v0 + (i + 1) % n] - wy - ay
        den = ex * ay - ey * ax
        if not den < 0.0:  # faces W or points at it
            continue
        gx = -dz * ey / den
        planes[k, 0] = wz + gx * (x0 + 0.5 * res - wx)
        planes[k, 1] = dz * ex / den
        planes[k, 2] = gx * res
        scale = abs(dz) * (np.hypot(ex, ey) * (reach + np.hypot(ax, ay))) / abs(den)
        tol = max(tol, 1e-9 + _REL * (abs(wz) + abs(top) + 4.0 * scale))
        k += 1
    for j in range(k, planes.shape[0]):
        planes[j, 0] = np.inf
        planes[j, 1] = 0.0
        planes[j, 2] = 0.0
    return tol


@njit(cache=True, nogil=True)
def _plane_bounds(planes, yc, c0, c1):
    """Smallest value over columns ``c0 .. c1`` of the lowest of ``planes`` on the row at
    ``yc``, and an upper bound of its largest value."""
    low = np.inf
    high = np.inf
    for k in range(planes.shape[0]):
        h = planes[k, 0] + planes[k, 1] * yc
        ha = h + planes[k, 2] * c0
        hb = h + planes[k, 2] * c1
        low = min(low, min(ha, hb))
        high = min(high, max(ha, hb))
    return low, high


@njit(cache=True, nogil=True)
def burn_prisms(bits, settled, span_lo, span_hi, zt, block_min, block_max, tile_min, x0, y0, res,
                wx, wy, wz, pvx, pvy, pstart, ptop, mvx, mvy, mstart, mtop, mbase, zmin,
                reach):  # fmt: skip
    """OR :data:`MAYBE` / :data:`SURE` into the cells convex prisms ``P+`` may / ``P-`` surely
    shadow, both prisms of a building in one pass over the rows of its shadow.

    The prisms go from the nearest to ``W`` to the farthest; a row of a
    shadow whose cells are all settled already (:func:`~geotrack.maps._shadows.kernels.all_settled`:
    surely shadowed by a nearer prism, or without a target) is skipped (a
    prism whose rows all are, before its planes and ``P-`` piece are made), and
    the cells a row surely shadows as a whole are settled.

    Parameters
    ----------
    bits : ndarray (rows, cols) uint8
        Receives the bits.
    settled : ndarray (rows, ceil(cols / 64)) uint64
        Bit rows of the settled cells; updated.
    span_lo, span_hi : ndarray (rows,) int64
        Widened in place to cover every column given a bit in each row.
    zt : ndarray (rows, cols) float64
        Target heights (m); NaN cells are skipped.
    block_min, block_max, tile_min : ndarray float64
        As :func:`~geotrack.maps._shadows.wedge_kernels.burn_wedges`.
    x0, y0, res : float
        Top-left grid corner and cell size (m).
    wx, wy, wz : float
        UAV position (m).
    pvx, pvy, pstart, ptop : ndarray
        ``P+``'s convex pieces (:class:`~geotrack.maps._shadows.prisms.Prisms`):
        vertices (m, counter-clockwise), piece ``k`` owning ``pstart[k] :
        pstart[k + 1]``, roof heights (m). Pieces with a roof at or above
        ``wz`` are left to the wedges.
    mvx, mvy, mstart, mtop, mbase : ndarray
        The same for ``P-`` (piece ``k`` of ``P-`` is piece ``k`` of ``P+``
        shrunk; none when empty), and the lowest target each piece may surely
        shadow (m).
    zmin : float
        Lowest target height of the grid (m): shadows end where their plane is below it.
    reach : float
        Horizontal distance (m) from ``W`` beyond which no cell lies.
    """
    rows, cols = zt.shape
    hx = np.empty(_HULL)
    hy = np.empty(_HULL)
    lines_p = np.empty((2, _HULL, 3))
    lines_m = np.empty((2, _HULL, 3))
    planes_p = np.empty((PRISM_VERTICES, 3))
    planes_m = np.empty((PRISM_VERTICES, 3))
    may = np.uint8(MAYBE)
    sure = np.uint8(SURE)
    near = np.empty(len(ptop))
    for k in range(len(ptop)):
        near[k] = footprint_distance(pvx, pvy, pstart[k], pstart[k + 1] - pstart[k], wx, wy)
    for k in np.argsort(near):
        ip = k
        im = k
        top_p = ptop[ip]
        if top_p >= wz:
            continue
        v0 = pstart[ip]
        n = pstart[ip + 1] - v0
        dist = near[k]
        # the shadow ends where its plane is below every target it covers: cut it at the
        # lowest target of the tiles under it
        z_cut = zmin
        m = sweep_hull(pvx, pvy, v0, n, wx, wy, far_scale(reach, dist, wz, z_cut, top_p, False,
                       False), hx, hy)  # fmt: skip
        z_low = box_min(tile_min, x0, y0, res, hx[:m].min() + wx, hx[:m].max() + wx,
                        hy[:m].min() + wy, hy[:m].max() + wy)  # fmt: skip
        if z_low == np.inf:
            continue  # no target under the shadow
        if z_low > z_cut:
            z_cut = z_low
            m = sweep_hull(pvx, pvy, v0, n, wx, wy, far_scale(reach, dist, wz, z_cut, top_p,
                           False, False), hx, hy)  # fmt: skip
        if hx[:m].max() + wx < x0 or hx[:m].min() + wx > x0 + cols * res:
            continue
        r0 = max(0, int(np.ceil((y0 - wy - hy[:m].max()) / res - 0.5)))
        r1 = min(rows - 1, int(np.floor((y0 - wy - hy[:m].min()) / res - 0.5)))
        nl_p, nr_p = polygon_lines(hx, hy, m, lines_p)
        hidden = True
        for r in range(r0, r1 + 1):
            c0, c1 = row_span(lines_p, nl_p, nr_p, y0 - (r + 0.5) * res - wy, wx, x0, res, cols)
            if c0 <= c1 and not all_settled(settled, r, c0, c1):
                r0 = r  # the rows above are settled
                hidden = False
                break
        if hidden:
            continue
        tol_p = _back_planes(pvx, pvy, v0, n, wx, wy, wz, top_p, reach, x0, res, planes_p)
        u0 = mstart[im]
        un = mstart[im + 1] - u0
        y_lo_m, y_hi_m, tol_m = np.inf, -np.inf, 0.0  # no P- piece: nothing surely shadowed
        if un >= 3:
            dist = footprint_distance(mvx, mvy, u0, un, wx, wy)
            mm = sweep_hull(mvx, mvy, u0, un, wx, wy, far_scale(reach, dist, wz, z_cut,
                            mtop[im], False, False), hx, hy)  # fmt: skip
            y_lo_m = hy[:mm].min()
            y_hi_m = hy[:mm].max()
            nl_m, nr_m = polygon_lines(hx, hy, mm, lines_m)
            tol_m = _back_planes(mvx, mvy, u0, un, wx, wy, wz, mtop[im], reach, x0, res,
                                 planes_m)  # fmt: skip
        zb = mbase[im]
        for r in range(r0, r1 + 1):
            yc = y0 - (r + 0.5) * res - wy
            c0, c1 = row_span(lines_p, nl_p, nr_p, yc, wx, x0, res, cols)
            if c0 > c1 or all_settled(settled, r, c0, c1):
                continue
            z_lo, z_hi = run_bounds(block_min, block_max, r, c0, c1)
            low_p, high_p = _plane_bounds(planes_p, yc, c0, c1)
            if high_p + tol_p < z_lo:
                continue  # no target at or below P+'s shadow (nor P-'s, which is lower)
            span_lo[r] = min(span_lo[r], c0)
            span_hi[r] = max(span_hi[r], c1)
            out = bits[r]
            row = zt[r]
            # P-: surely shadowed (its cells are within P+'s: clipped to them)
            s0, s1 = 1, 0
            if y_lo_m <= yc <= y_hi_m:
                s0, s1 = row_span(lines_m, nl_m, nr_m, yc, wx, x0, res, cols)
                s0 = max(s0, c0)
                s1 = min(s1, c1)
            deep = False
            if s0 <= s1:
                low_m, high_m = _plane_bounds(planes_m, yc, s0, s1)
                if high_m - tol_m > z_lo:
                    if low_m - tol_m > z_hi and z_lo >= zb:
                        deep = True
                        for c in range(s0, s1 + 1):
                            out[c] |= sure
                        settle_cells(settled, r, s0, s1)
                    else:
                        h0 = planes_m[0, 0] + planes_m[0, 1] * yc - tol_m
                        h1 = planes_m[1, 0] + planes_m[1, 1] * yc - tol_m
                        h2 = planes_m[2, 0] + planes_m[2, 1] * yc - tol_m
                        h3 = planes_m[3, 0] + planes_m[3, 1] * yc - tol_m
                        d0, d1 = planes_m[0, 2], planes_m[1, 2]
                        d2, d3 = planes_m[2, 2], planes_m[3, 2]
                        o = out[s0 : s1 + 1]
                        z_row = row[s0 : s1 + 1]
                        for i in range(s1 + 1 - s0):
                            f = float(np.int32(s0 + i))  # (int32: the loop vectorises)
                            h = min(min(h0 + d0 * f, h1 + d1 * f), min(h2 + d2 * f, h3 + d3 * f))
                            z = z_row[i]
                            o[i] = o[i] | (sure if (z < h) & (z >= zb) else np.uint8(0))
            # P+: may be shadowed (not needed where P- surely is)
            if low_p + tol_p >= z_hi:
                for c in range(c0, s0 if deep else c1 + 1):
                    out[c] |= may
                for c in range(s1 + 1 if deep else c1 + 1, c1 + 1):
                    out[c] |= may
                continue
            h0 = planes_p[0, 0] + planes_p[0, 1] * yc + tol_p
            h1 = planes_p[1, 0] + planes_p[1, 1] * yc + tol_p
            h2 = planes_p[2, 0] + planes_p[2, 1] * yc + tol_p
            h3 = planes_p[3, 0] + planes_p[3, 1] * yc + tol_p
            d0, d1, d2, d3 = planes_p[0, 2], planes_p[1, 2], planes_p[2, 2], planes_p[3, 2]
            o = out[c0 : c1 + 1]
            z_row = row[c0 : c1 + 1]
            for i in range(c1 + 1 - c0):
                f = float(np.int32(c0 + i))  # (int32: the loop vectorises)
                h = min(min(h0 + d0 * f, h1 + d1 * f), min(h2 + d2 * f, h3 + d3 * f))
                o[i] = o[i] | (may if z_row[i] <= h else np.uint8(0))
