"""Compiled raster kernels of the shadow map (:mod:`geotrack.maps._shadows.grid`).

Loops that numpy cannot vectorise without O(cells x edges) memory, each
compiled once by numba (``cache=True``: the machine code is kept beside this
file, so later processes start at once). Here the shadows themselves:

* :func:`edge_setup`, :func:`far_scale`: a footprint edge seen from a
  waypoint, and how far its shadow reaches.
* :func:`all_settled`, :func:`settle_cells`: rows of bits marking the cells
  already surely shadowed (or without a target), so that the shadows
  behind them are skipped.
* :func:`burn_intervals`, :func:`burn_hulls`: the shadows on flat ground, as
  row intervals of convex wedges and hulls. Over terrain (a height per
  target): :func:`geotrack.maps._shadows.wedge_kernels.burn_wedges`.

Deciding the cells from them: :mod:`geotrack.maps._shadows.cell_kernels`.

Grid convention (shared with :func:`geotrack.maps.raster.raster_grid`): cell
``(r, c)`` has its centre at ``x = x0 + (c + 0.5) res``,
``y = y0 - (r + 0.5) res``, ``(x0, y0)`` the top-left corner of the grid.
Every test is inclusive on the boundary (a centre on a wedge's side or on a
polygon's edge counts as inside); the callers build their shapes with
margins that make an inclusive test conservative.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Bits of the per-UAV cell state set by the burns: may be shadowed, surely is; by
#: :func:`geotrack.maps._shadows.terrain_kernels.mark_terrain`: the terrain may block; and by
#: :func:`geotrack.maps._shadows.cell_kernels.mark_unseen`: out of the sensor's view or the coverage
#: (not seen whatever the obstacles).
MAYBE, SURE, TERRAIN, UNSEEN = 1, 2, 4, 8


@njit(cache=True, nogil=True)
def _word_bits(lo, hi):
    """The bits ``lo .. hi`` (0 <= lo <= hi <= 63) of a uint64."""
    if hi - lo == 63:
        return np.uint64(0xFFFFFFFFFFFFFFFF)
    return ((np.uint64(1) << np.uint64(hi - lo + 1)) - np.uint64(1)) << np.uint64(lo)


@njit(cache=True, nogil=True)
def all_settled(settled, r, c0, c1):
    """Whether every cell ``c0 .. c1`` of row ``r`` is set in the bit rows ``settled``
    (rows, ceil(cols / 64)) uint64: cells without a target or surely shadowed already."""
    for w in range(c0 >> 6, (c1 >> 6) + 1):
        want = _word_bits(max(c0 - 64 * w, 0), min(c1 - 64 * w, 63))
        if settled[r, w] & want != want:
            return False
    return True


@njit(cache=True, nogil=True)
def settle_cells(settled, r, c0, c1):
    """Set the cells ``c0 .. c1`` of row ``r`` in ``settled`` (see :func:`all_settled`)."""
    for w in range(c0 >> 6, (c1 >> 6) + 1):
        settled[r, w] |= _word_bits(max(c0 - 64 * w, 0), min(c1 - 64 * w, 63))


@njit(cache=True, nogil=True)
def edge_setup(px, py, qx, qy, top, e, wx, wy, wz):
    """Edge ``e`` seen from ``W``: its end points relative to ``W``, the sign test, and
    its horizontal distance to ``W``. Returns ``(ax, ay, bx, by, den, tall, dist, use)``;
    ``use`` is False for an edge that cannot carry the shadow's maximum (it faces ``W``
    while the roof is below ``W``, or the other way round), points at ``W``, or touches it."""
    ax = px[e] - wx
    ay = py[e] - wy
    bx = qx[e] - wx
    by = qy[e] - wy
    ex = bx - ax
    ey = by - ay
    den = ex * ay - ey * ax  # cross(q - p, p - W): < 0 when W is on the interior side
    tall = top[e] >= wz
    use = den != 0.0 and not ((not tall and den > 0.0) or (tall and den < 0.0))
    dist = _dist_to_segment(ax, ay, bx, by)
    return ax, ay, bx, by, den, tall, dist, use and dist > 0.0


@njit(cache=True, nogil=True)
def _dist_to_segment(ax, ay, bx, by):
    """Distance from the origin to the segment ``a -> b``."""
    ex = bx - ax
    ey = by - ay
    len2 = ex * ex + ey * ey
    t = 0.0 if len2 == 0.0 else min(1.0, max(0.0, -(ax * ex + ay * ey) / len2))
    return np.hypot(ax + t * ex, ay + t * ey)


@njit(cache=True, nogil=True)
def far_scale(reach, dist, wz, z, top, tall, sure):
    """How far (scale about ``W``) a shadow reaches: where the plane through ``W`` and the
    roof line meets height ``z`` (none for a roof at or above ``W``), and no farther than
    ``reach`` (m) from ``W``, the prism being ``dist`` (m) away. ``sure``: a little short of
    it (<= 1: nothing surely shadowed); else a little past it (at least just over 1)."""
    if sure:
        s = np.inf if dist == 0.0 else reach / dist
        if not tall:
            s = min(s, (wz - z) / (wz - top) * (1.0 - 1e-9) - 1e-9)
        return s
    s = np.inf if dist == 0.0 else reach / dist * (1.0 + 1e-9) + 1e-9
    if not tall:
        s = min(s, (wz - z) / (wz - top) * (1.0 + 1e-9) + 1e-9)
    return max(s, 1.0 + 1e-9)


@njit(cache=True, nogil=True)
def _convex_rows(hx, hy, m, rows, cols, x0, y0, res, wx, wy, out_r, out_c0, out_c1):
    """Row intervals of the cell centres inside or on the convex polygon ``(hx, hy)[:m]``.

    The polygon is relative to ``(wx, wy)``, in either orientation. Both
    chains from the top vertex are walked down row by row (one interpolation
    per chain and row, the slope computed once per edge); a horizontal edge on
    a row counts with both ends. Writes rows and first / last columns into
    ``out_r``, ``out_c0``, ``out_c1`` (at least ``rows`` long) and returns
    their number.
    """
    top = 0
    y_min = hy[0]
    x_min = hx[0]
    x_max = hx[0]
    for i in range(1, m):
        if hy[i] > hy[top]:
            top = i
        y_min = min(y_min, hy[i])
        x_min = min(x_min, hx[i])
        x_max = max(x_max, hx[i])
    if x_max + wx < x0 or x_min + wx > x0 + cols * res:  # left or right of the grid
        return 0
    r0 = max(0, int(np.ceil((y0 - hy[top] - wy) / res - 0.5)))
    r1 = min(rows - 1, int(np.floor((y0 - y_min - wy) / res - 0.5)))
    a = top  # forward chain: edge a -> a + 1
    b = top  # backward chain: edge b -> b - 1
    steps_a = -1
    steps_b = -1
    slope_a = 0.0
    slope_b = 0.0
    n = 0
    for r in range(r0, r1 + 1):
        yc = y0 - (r + 0.5) * res - wy
        moved = steps_a < 0
        steps_a = max(steps_a, 0)
        while steps_a < m and hy[(a + 1) % m] > yc:
            a = (a + 1) % m
            steps_a += 1
            moved = True
        a1 = (a + 1) % m
        if moved and hy[a] != hy[a1]:
            slope_a = (hx[a1] - hx[a]) / (hy[a1] - hy[a])
        moved = steps_b < 0
        steps_b = max(steps_b, 0)
        while steps_b < m and hy[(b - 1) % m] > yc:
            b = (b - 1) % m
            steps_b += 1
            moved = True
        b1 = (b - 1) % m
        if moved and hy[b] != hy[b1]:
            slope_b = (hx[b1] - hx[b]) / (hy[b1] - hy[b])
        if hy[a] == hy[a1]:
            la, ha = min(hx[a], hx[a1]), max(hx[a], hx[a1])
        else:
            la = hx[a] + (yc - hy[a]) * slope_a
            ha = la
        if hy[b] == hy[b1]:
            lb, hb = min(hx[b], hx[b1]), max(hx[b], hx[b1])
        else:
            lb = hx[b] + (yc - hy[b]) * slope_b
            hb = lb
        c0 = max(0, int(np.ceil((min(la, lb) + wx - x0) / res - 0.5)))
        c1 = min(cols - 1, int(np.floor((max(ha, hb) + wx - x0) / res - 0.5)))
        if c0 > c1:
            continue
        out_r[n] = r
        out_c0[n] = c0
        out_c1[n] = c1
        n += 1
    return n


@njit(cache=True, nogil=True)
def _scan_convex(hx, hy, m, cover, span_lo, span_hi, x0, y0, res, wx, wy, out_r, out_c0, out_c1):
    """Add the row intervals of a convex polygon (:func:`_convex_rows`) to ``cover``."""
    rows = cover.shape[0]
    n = _convex_rows(hx, hy, m, rows, cover.shape[1] - 1, x0, y0, res, wx, wy, out_r, out_c0,
                     out_c1)  # fmt: skip
    for k in range(n):
        r, c0, c1 = out_r[k], out_c0[k], out_c1[k]
        cover[r, c0] += 1
        cover[r, c1 + 1] -= 1
        span_lo[r] = min(span_lo[r], c0)
        span_hi[r] = max(span_hi[r], c1)


@njit(cache=True, nogil=True)
def burn_intervals(
    cover, span_lo, span_hi, x0, y0, res, wx, wy, wz, px, py, qx, qy, top, zbase, zt, reach, sure
):
    """The wedges of :func:`~geotrack.maps._shadows.wedge_kernels.burn_wedges` for targets all at
    one height.

    On flat ground every target is at height ``zt``, so the plane test of
    :func:`~geotrack.maps._shadows.wedge_kernels.burn_wedges` only cuts each wedge at the scale
    where the plane
    reaches ``zt``; the wedge is then a plain quadrilateral. Each of its rows
    adds ``+1`` at its first column and ``-1`` after its last to ``cover``; a
    running sum along the row (:func:`cover_to_bits`) counts the wedges over
    each cell.

    Parameters
    ----------
    cover : ndarray (rows, cols + 1) int32
        Interval end points, incremented in place.
    span_lo, span_hi : ndarray (rows,) int64
        Widened in place to cover every column touched in each row.
    x0, y0, res, wx, wy, wz, px, py, qx, qy, top, zbase, reach :
        As :func:`geotrack.maps._shadows.wedge_kernels.burn_wedges`.
    zt : float
        The targets' height (m).
    sure : bool
        False: the wedge reaches a little past the plane's cut (may be
        shadowed). True: it stops a little short of it, and edges with
        ``zbase > zt`` are left out (surely shadowed).
    """
    vx = np.empty(4)
    vy = np.empty(4)
    out_r = np.empty(cover.shape[0], dtype=np.int64)
    out_c0 = np.empty(cover.shape[0], dtype=np.int64)
    out_c1 = np.empty(cover.shape[0], dtype=np.int64)
    for e in range(len(px)):
        if sure and zt < zbase[e]:
            continue
        ax, ay, bx, by, den, tall, dist, use = edge_setup(px, py, qx, qy, top, e, wx, wy, wz)
        if not use:
            continue
        s_far = far_scale(reach, dist, wz, zt, top[e], tall, sure)
        if s_far <= 1.0:
            continue
        vx[0], vy[0], vx[1], vy[1] = ax, ay, bx, by
        vx[2], vy[2], vx[3], vy[3] = s_far * bx, s_far * by, s_far * ax, s_far * ay
        _scan_convex(vx, vy, 4, cover, span_lo, span_hi, x0, y0, res, wx, wy, out_r, out_c0, out_c1)


@njit(cache=True, nogil=True)
def footprint_distance(vx, vy, v0, n, wx, wy):
    """Horizontal distance (m) from ``W`` to the convex footprint ``(vx, vy)[v0 : v0 + n]``
    (counter-clockwise), 0 when ``W`` is strictly inside it."""
    dist = np.inf
    inside = True
    for i in range(n):
        ax = vx[v0 + i] - wx
        ay = vy[v0 + i] - wy
        bx = vx[v0 + (i + 1) % n] - wx
        by = vy[v0 + (i + 1) % n] - wy
        if (bx - ax) * ay - (by - ay) * ax >= 0.0:  # W not strictly on the interior side
            inside = False
        dist = min(dist, _dist_to_segment(ax, ay, bx, by))
    return 0.0 if inside else dist


@njit(cache=True, nogil=True)
def sweep_hull(vx, vy, v0, n, wx, wy, s_far, hx, hy):
    """The homothetic sweep ``{W + s (c - W) : c in F, 1 <= s <= s_far}`` of a convex
    footprint ``F = (vx, vy)[v0 : v0 + n]`` (counter-clockwise) as a convex polygon.

    Walking ``F`` counter-clockwise, the edges facing ``W`` keep their
    vertices, the others take the scaled ones, and each change of facing adds
    the segment along the ray from ``W`` through the shared vertex. Writes the
    vertices relative to ``W``, counter-clockwise, into ``hx``, ``hy`` (at
    least ``2 n + 2`` long) and returns their number.
    """
    m = 0
    for i in range(n):
        ip = (i - 1) % n
        ax = vx[v0 + ip] - wx
        ay = vy[v0 + ip] - wy
        bx = vx[v0 + i] - wx
        by = vy[v0 + i] - wy
        cx = vx[v0 + (i + 1) % n] - wx
        cy = vy[v0 + (i + 1) % n] - wy
        back_prev = (bx - ax) * ay - (by - ay) * ax < 0.0
        back = (cx - bx) * by - (cy - by) * bx < 0.0
        if back_prev != back:
            f = s_far if back_prev else 1.0
            hx[m] = f * bx
            hy[m] = f * by
            m += 1
        f = s_far if back else 1.0
        hx[m] = f * bx
        hy[m] = f * by
        m += 1
    return m


@njit(cache=True, nogil=True)
def burn_hulls(
    cover, span_lo, span_hi, x0, y0, res, wx, wy, wz, vx, vy, start, top, zbase, zt, reach, sure
):
    """The shadows of convex prisms on flat ground, as row intervals (see :func:`burn_intervals`).

    For a convex footprint ``F`` the union of its wedges is the homothetic
    sweep ``{W + s (c - W) : c in F, 1 <= s <= s_far}``, itself convex: the
    hull of ``F`` and its copy scaled by ``s_far`` about ``W``
    (:func:`sweep_hull`). One interval per row and prism, instead of one per
    wedge.

    Parameters
    ----------
    cover, span_lo, span_hi, x0, y0, res, wx, wy, wz, zt, reach, sure :
        As :func:`burn_intervals`.
    vx, vy : ndarray float64
        Footprint vertices (m), counter-clockwise, each ring without its
        closing vertex, prism after prism.
    start : ndarray (P + 1,) int64
        Prism ``k`` owns vertices ``start[k] : start[k + 1]``.
    top, zbase : ndarray (P,) float64
        Roof of each prism; with ``sure``, the lowest target height it may
        surely shadow.
    """
    hx = np.empty(256)
    hy = np.empty(256)
    out_r = np.empty(cover.shape[0], dtype=np.int64)
    out_c0 = np.empty(cover.shape[0], dtype=np.int64)
    out_c1 = np.empty(cover.shape[0], dtype=np.int64)
    for k in range(len(start) - 1):
        if sure and zt < zbase[k]:
            continue
        v0 = start[k]
        n = start[k + 1] - v0
        if 2 * n + 2 > len(hx):
            hx = np.empty(2 * n + 2)
            hy = np.empty(2 * n + 2)
        tall = top[k] >= wz
        dist = footprint_distance(vx, vy, v0, n, wx, wy)
        if tall and dist == 0.0:
            continue  # the UAV is in the solid: such positions are never trusted
        s_far = far_scale(reach, dist, wz, zt, top[k], tall, sure)
        if s_far <= 1.0:
            continue
        m = sweep_hull(vx, vy, v0, n, wx, wy, s_far, hx, hy)
        _scan_convex(hx, hy, m, cover, span_lo, span_hi, x0, y0, res, wx, wy, out_r, out_c0, out_c1)
