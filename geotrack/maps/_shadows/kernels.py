"""Compiled raster kernels of the shadow map (:mod:`geotrack.maps._shadows.grid`).

Loops that numpy cannot vectorise without O(cells x edges) memory, each
compiled once by numba (``cache=True``: the machine code is kept beside this
file, so later processes start at once). Here the shadows themselves:

* :func:`edge_setup`, :func:`far_scale`: a footprint edge seen from a
  waypoint, and how far its shadow reaches.
* :func:`all_settled`, :func:`settle_cells`: rows of bits marking the cells
  already surely shadowed (or without a target), so that the shadows
  behind them are skipped.
* :func:`sweep_hull`, :func:`hull_spans`, :func:`polygon_lines`,
  :func:`row_span`: a convex piece's shadow as a convex polygon, and its row
  intervals.
* :func:`burn_flat`: the shadows on flat ground into bit rows (may be / surely
  shadowed), nearest pieces first. Over terrain (a height per target):
  :mod:`geotrack.maps._shadows.prism_kernels`,
  :func:`geotrack.maps._shadows.wedge_kernels.burn_wedges`.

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
def polygon_lines(hx, hy, m, lines):
    """The left and right boundary lines of a convex polygon ``(hx, hy)[:m]`` (either orientation).

    A convex polygon is the intersection of its edges' half-planes: at a
    height ``y`` within its extent its points lie between the largest ``x``
    of the lines bounding it on the left and the smallest of those on the
    right (horizontal edges only bound ``y``). Fills ``lines[0]`` (left) and
    ``lines[1]`` (right) with ``(px, py, dx/dy)`` rows (``x = px + (y - py)
    dx/dy``); returns how many lines each side has.
    """
    area = 0.0
    for i in range(m):
        j = (i + 1) % m
        area += hx[i] * hy[j] - hx[j] * hy[i]
    n_left = 0
    n_right = 0
    for i in range(m):
        j = (i + 1) % m
        dy = hy[j] - hy[i]
        if dy == 0.0:
            continue
        if (dy > 0.0) == (area > 0.0):  # interior on the left of i -> j when ccw: x <= line
            side, k = 1, n_right
            n_right += 1
        else:
            side, k = 0, n_left
            n_left += 1
        lines[side, k, 0] = hx[i]
        lines[side, k, 1] = hy[i]
        lines[side, k, 2] = (hx[j] - hx[i]) / dy
    return n_left, n_right


@njit(cache=True, nogil=True)
def row_span(lines, n_left, n_right, yc, wx, x0, res, cols):
    """First and last column whose centre is in the polygon of ``lines`` (:func:`polygon_lines`)
    on the row at ``yc`` (relative to ``W``)."""
    xl = -np.inf
    xr = np.inf
    for k in range(n_left):
        xl = max(xl, lines[0, k, 0] + (yc - lines[0, k, 1]) * lines[0, k, 2])
    for k in range(n_right):
        xr = min(xr, lines[1, k, 0] + (yc - lines[1, k, 1]) * lines[1, k, 2])
    if xl > xr:
        return 1, 0
    c0 = max(0, int(np.ceil((xl + wx - x0) / res - 0.5)))
    c1 = min(cols - 1, int(np.floor((xr + wx - x0) / res - 0.5)))
    return c0, c1


@njit(cache=True, nogil=True)
def hull_spans(hx, hy, m, rows, cols, x0, y0, res, wx, wy, lo, hi):
    """Row intervals of the cell centres inside or on the convex polygon ``(hx, hy)[:m]``.

    The polygon is relative to ``(wx, wy)``, in either orientation. Both
    chains from the top vertex are walked down row by row (one interpolation
    per chain and row, the slope computed once per edge); a horizontal edge on
    a row counts with both ends. Writes the first and last column of each row
    ``r`` into ``lo[r]``, ``hi[r]`` (``lo > hi``: none) and returns the rows
    ``(r0, r1)`` written (``r0 > r1`` when the polygon is off the grid).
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
        return 1, 0
    r0 = max(0, int(np.ceil((y0 - hy[top] - wy) / res - 0.5)))
    r1 = min(rows - 1, int(np.floor((y0 - y_min - wy) / res - 0.5)))
    a = top  # forward chain: edge a -> a1
    a1 = top + 1 if top + 1 < m else 0
    b = top  # backward chain: edge b -> b1
    b1 = top - 1 if top > 0 else m - 1
    steps_a = 0
    steps_b = 0
    slope_a = 0.0 if hy[a] == hy[a1] else (hx[a1] - hx[a]) / (hy[a1] - hy[a])
    slope_b = 0.0 if hy[b] == hy[b1] else (hx[b1] - hx[b]) / (hy[b1] - hy[b])
    for r in range(r0, r1 + 1):
        yc = y0 - (r + 0.5) * res - wy
        if steps_a < m and hy[a1] > yc:
            while steps_a < m and hy[a1] > yc:
                a = a1
                a1 = a1 + 1 if a1 + 1 < m else 0
                steps_a += 1
            slope_a = 0.0 if hy[a] == hy[a1] else (hx[a1] - hx[a]) / (hy[a1] - hy[a])
        if steps_b < m and hy[b1] > yc:
            while steps_b < m and hy[b1] > yc:
                b = b1
                b1 = b1 - 1 if b1 > 0 else m - 1
                steps_b += 1
            slope_b = 0.0 if hy[b] == hy[b1] else (hx[b1] - hx[b]) / (hy[b1] - hy[b])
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
        lo[r] = max(0, int(np.ceil((min(la, lb) + wx - x0) / res - 0.5)))
        hi[r] = min(cols - 1, int(np.floor((max(ha, hb) + wx - x0) / res - 0.5)))
    return r0, r1


@njit(cache=True, nogil=True)
def burn_flat(
    maybe, settled, cols, x0, y0, res, wx, wy, wz, pvx, pvy, pstart, ptop, mvx, mvy, mstart,
    mtop, mbase, zt, reach,
):  # fmt: skip
    """The shadows of convex prisms on flat ground (every target at height ``zt``), as bit rows.

    For a convex footprint ``F`` the union of its wedges (the shadow of
    :mod:`geotrack.maps._shadows.grid`) is the homothetic sweep ``{W + s (c -
    W) : c in F, 1 <= s <= s_far}``, itself convex: the hull of ``F`` and its
    copy scaled by ``s_far`` about ``W`` (:func:`sweep_hull`), one interval
    per row. ``P+``'s sweep reaches a little past the scale where the plane
    through ``W`` and the roof meets ``zt`` (may be shadowed: ``maybe``),
    ``P-``'s stops a little short of it (surely shadowed: ``settled``); a
    prism at or above ``W`` sweeps to ``reach``.

    The pieces are burned nearest first, and a row of a ``P+`` sweep whose
    cells are all settled already (surely shadowed by a nearer piece, out of
    view, or without a target) is skipped with its ``P-`` row: it decides no
    cell. A piece whose rows all are is skipped before its ``P-`` sweep is
    made.

    Parameters
    ----------
    maybe : ndarray (rows, ceil(cols / 64)) uint64
        Bit rows (:func:`all_settled`) of the cells that may be shadowed; OR-ed.
    settled : ndarray (rows, ceil(cols / 64)) uint64
        Bit rows of the settled cells (surely shadowed, out of view, or
        without a target); the cells ``P-`` surely shadows are added.
    cols : int
        Columns of the grid.
    x0, y0, res : float
        Top-left grid corner and cell size (m).
    wx, wy, wz : float
        UAV position (m).
    pvx, pvy, pstart, ptop, mvx, mvy, mstart, mtop, mbase : ndarray
        The convex pieces of ``P+`` and ``P-``, as
        :func:`~geotrack.maps._shadows.prism_kernels.burn_prisms` takes them
        (any number of vertices here, and roofs at or above ``W`` too).
    zt : float
        The targets' height (m).
    reach : float
        Horizontal distance (m) from ``W`` beyond which no cell lies, or none
        that is not settled already.
    """
    rows = maybe.shape[0]
    size = 16
    for k in range(len(ptop)):
        size = max(size, 2 * max(pstart[k + 1] - pstart[k], mstart[k + 1] - mstart[k]) + 2)
    hx = np.empty(size)
    hy = np.empty(size)
    p_lo = np.empty(rows, dtype=np.int64)
    p_hi = np.empty(rows, dtype=np.int64)
    m_lo = np.empty(rows, dtype=np.int64)
    m_hi = np.empty(rows, dtype=np.int64)
    near = np.empty(len(ptop))
    for k in range(len(ptop)):
        near[k] = footprint_distance(pvx, pvy, pstart[k], pstart[k + 1] - pstart[k], wx, wy)
    for k in np.argsort(near):
        dist = near[k]
        tall = ptop[k] >= wz
        if tall and dist == 0.0:
            continue  # the UAV is in the solid: such positions are never trusted
        if dist >= reach:
            break  # this shadow and the farther ones lie beyond every cell
        s_far = far_scale(reach, dist, wz, zt, ptop[k], tall, False)
        v0 = pstart[k]
        m = sweep_hull(pvx, pvy, v0, pstart[k + 1] - v0, wx, wy, s_far, hx, hy)
        r0, r1 = hull_spans(hx, hy, m, rows, cols, x0, y0, res, wx, wy, p_lo, p_hi)
        while r0 <= r1 and (p_lo[r0] > p_hi[r0] or all_settled(settled, r0, p_lo[r0], p_hi[r0])):
            r0 += 1  # the rows above are settled
        if r0 > r1:
            continue
        u0 = mstart[k]
        un = mstart[k + 1] - u0
        m_r0, m_r1 = 1, 0  # no P- sweep: nothing surely shadowed
        if un >= 3 and zt >= mbase[k]:
            dist_m = footprint_distance(mvx, mvy, u0, un, wx, wy)
            tall_m = mtop[k] >= wz
            s_sure = far_scale(reach, dist_m, wz, zt, mtop[k], tall_m, True)
            if s_sure > 1.0 and not (tall_m and dist_m == 0.0):
                mm = sweep_hull(mvx, mvy, u0, un, wx, wy, s_sure, hx, hy)
                m_r0, m_r1 = hull_spans(hx, hy, mm, rows, cols, x0, y0, res, wx, wy, m_lo, m_hi)
        for r in range(r0, r1 + 1):
            c0 = p_lo[r]
            c1 = p_hi[r]
            if c0 > c1 or all_settled(settled, r, c0, c1):
                continue
            settle_cells(maybe, r, c0, c1)
            if m_r0 <= r <= m_r1 and m_lo[r] <= m_hi[r]:
                settle_cells(settled, r, m_lo[r], m_hi[r])
