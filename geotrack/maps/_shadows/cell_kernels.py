"""Compiled kernels that decide the cells of a shadow map (:mod:`geotrack.maps._shadows.grid`).

Loops that numpy cannot vectorise without O(cells x edges) memory, each
compiled once by numba (``cache=True``: the machine code is kept beside this
file, so later processes start at once). Here what decides the cells, from
the shadow bits of :mod:`geotrack.maps._shadows.kernels`:

* :func:`burn_polygons`: cell centres inside polygons with holes (even-odd
  rule), for the masks computed once per map.
* :func:`mark_unseen`, :func:`mark_out_of_range`: the cells a UAV position
  cannot see whatever the obstacles (coverage, sensor) into shadow bits;
  :func:`unseen_words`, :func:`out_of_range_flat`: the same into bit rows.
* :func:`settle`, :func:`settle_one`, :func:`settle_pair`: one waypoint's
  bits into seen / lost / a ray to cast; :func:`settle_words`: the same on
  flat ground, from bit rows, 64 cells at a time, into bit-sliced counters
  (:func:`add_counts`).

The terrain's bits come from :mod:`geotrack.maps._shadows.terrain_kernels`.
The grid convention and the inclusive boundary tests are those of
:mod:`geotrack.maps._shadows.kernels`.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import trailing_zeros

from geotrack.maps._shadows.kernels import MAYBE, SURE, TERRAIN, UNSEEN, settle_cells
from geotrack.maps._shadows.wedge_kernels import ROW_BLOCK
from geotrack.sensor import all_in_range, all_out_of_range, in_range_pair

#: Cell decisions of :func:`settle`.
BLOCKED, CLEAR, UNDECIDED = 0, 1, 2


@njit(cache=True, nogil=True)
def burn_polygons(mask, x0, y0, res, ex0, ey0, ex1, ey1, edge_start, ylo, yhi, which):
    """Set ``mask`` True at the cell centres inside (or on) polygons with holes.

    Parameters
    ----------
    mask : ndarray (rows, cols) bool
        Receives True; never cleared.
    x0, y0, res : float
        Top-left grid corner and cell size (m).
    ex0, ey0, ex1, ey1 : ndarray (E,) float64
        Edges of every ring of every polygon (m), polygon by polygon.
    edge_start : ndarray (P + 1,) int64
        Polygon ``k`` owns edges ``edge_start[k] : edge_start[k + 1]``.
    ylo, yhi : ndarray (P,) float64
        y extent of each polygon (m).
    which : ndarray (K,) int64
        The polygons to burn.
    """
    rows, cols = mask.shape
    xs = np.empty(64)
    for k in which:
        e0 = edge_start[k]
        e1 = edge_start[k + 1]
        r0 = max(0, int(np.ceil((y0 - yhi[k]) / res - 0.5)))
        r1 = min(rows - 1, int(np.floor((y0 - ylo[k]) / res - 0.5)))
        if e1 - e0 > len(xs):
            xs = np.empty(e1 - e0)
        for r in range(r0, r1 + 1):
            yc = y0 - (r + 0.5) * res
            n = 0
            for e in range(e0, e1):
                ya = ey0[e]
                yb = ey1[e]
                if ya == yb:  # horizontal edge: its centres are burned below
                    if ya == yc:
                        ca = max(0, int(np.ceil((min(ex0[e], ex1[e]) - x0) / res - 0.5)))
                        cb = min(cols - 1, int(np.floor((max(ex0[e], ex1[e]) - x0) / res - 0.5)))
                        mask[r, ca : cb + 1] = True
                    continue
                if (ya <= yc < yb) or (yb <= yc < ya):  # half-open: each vertex counted once
                    xv = ex0[e] + (yc - ya) * (ex1[e] - ex0[e]) / (yb - ya)
                    i = n  # insertion into the sorted crossings (a few per row)
                    while i > 0 and xs[i - 1] > xv:
                        xs[i] = xs[i - 1]
                        i -= 1
                    xs[i] = xv
                    n += 1
                elif yc == ya or yc == yb:  # the top vertex of an edge: on the boundary
                    xv = ex0[e] if yc == ya else ex1[e]
                    c = int(np.floor((xv - x0) / res))
                    if 0 <= c < cols and x0 + (c + 0.5) * res == xv:
                        mask[r, c] = True
            for i in range(0, n - 1, 2):
                ca = max(0, int(np.ceil((xs[i] - x0) / res - 0.5)))
                cb = min(cols - 1, int(np.floor((xs[i + 1] - x0) / res - 0.5)))
                if ca <= cb:
                    mask[r, ca : cb + 1] = True


@njit(cache=True, nogil=True)
def mark_unseen(bits, cells, span_lo, span_hi, settled):
    """OR :data:`UNSEEN` into the cells ``cells`` (flat indices), and settle them.

    An unseen cell needs no shadow bits (:data:`UNSEEN` decides it whatever
    they are), so it is set in ``settled`` as well: marked before the burns,
    the shadows may skip it.

    Parameters
    ----------
    bits : ndarray (rows, cols) uint8
        One UAV's bits; updated.
    cells : ndarray (K,) int64
        Flat indices of the cells whose target the UAV position cannot see
        whatever the obstacles (:meth:`geotrack.los.seen_rule.TargetSight.at`).
    span_lo, span_hi : ndarray (rows,) int64
        Widened in place to cover every cell marked.
    settled : ndarray (rows, ceil(cols / 64)) uint64
        Bit rows of the settled cells (:func:`~geotrack.maps._shadows.kernels.all_settled`);
        updated.
    """
    cols = bits.shape[1]
    unseen = np.uint8(UNSEEN)
    for k in range(len(cells)):
        r = cells[k] // cols
        c = cells[k] - r * cols
        bits[r, c] |= unseen
        settle_cells(settled, r, c, c)
        span_lo[r] = min(span_lo[r], c)
        span_hi[r] = max(span_hi[r], c)


@njit(cache=True, nogil=True)
def _row_out_of_range(kind, x, y, zt, block_min, block_max, r, ux, uy, uz, r2, out):
    """The targets of row ``r`` out of range (see :func:`mark_out_of_range`) as bit rows:
    ``out`` (ceil(cols / 64),) uint64 receives them; returns whether there is any. Rows,
    and runs of :data:`ROW_BLOCK` cells (:data:`ROW_BLOCK` divides 64: one word), whose
    bounds are surely in range are skipped; runs surely out of range are taken whole."""
    cols = kind.shape[1]
    for w in range(out.shape[0]):
        out[w] = 0
    dy = uy - y[r]
    z_lo = np.inf
    z_hi = -np.inf
    for b in range(block_min.shape[1]):
        z_lo = min(z_lo, block_min[r, b])
        z_hi = max(z_hi, block_max[r, b])
    x_far = max(abs(ux - x[0]), abs(ux - x[cols - 1]))
    if z_lo == np.inf or all_in_range(x_far, dy, uz - z_hi, uz - z_lo, r2):
        return False
    found = False
    for b in range(block_min.shape[1]):
        if block_min[r, b] == np.inf:
            continue  # no target
        c0 = b * ROW_BLOCK
        c1 = min(c0 + ROW_BLOCK, cols) - 1
        dx0 = ux - x[c0]
        dx1 = ux - x[c1]
        dx_far = max(abs(dx0), abs(dx1))
        dz_lo = uz - block_max[r, b]
        dz_hi = uz - block_min[r, b]
        if all_in_range(dx_far, dy, dz_lo, dz_hi, r2):
            continue
        dx_near = 0.0 if dx0 * dx1 <= 0.0 else min(abs(dx0), abs(dx1))
        beyond = all_out_of_range(dx_near, dy, dz_lo, dz_hi, r2)
        word = np.uint64(0)
        for c in range(c0, c1 + 1):
            if kind[r, c] == 0:
                continue
            if not beyond and in_range_pair(ux, uy, uz, x[c], y[r], zt[r, c], r2):
                continue
            word |= np.uint64(1) << np.uint64(c & 63)
        if word:
            out[c0 >> 6] |= word
            found = True
    return found


@njit(cache=True, nogil=True)
def mark_out_of_range(bits, settled, span_lo, span_hi, kind, x, y, zt, block_min, block_max,
                      ux, uy, uz, r2):  # fmt: skip
    """:func:`mark_unseen` of the targets out of a sensor's range (no elevation limits).

    Each cell's decision is :func:`~geotrack.sensor.in_range_pair` of its
    target ``(x[c], y[r], zt[r, c])`` (the map's targets, the same floats), as
    :meth:`geotrack.sensor.Sensor.in_view` decides it; rows and runs of
    :data:`~geotrack.maps._shadows.wedge_kernels.ROW_BLOCK` cells whose bounds are surely
    in range (:func:`~geotrack.sensor.all_in_range`) are skipped.

    Parameters
    ----------
    bits, settled, span_lo, span_hi :
        As :func:`mark_unseen`; updated.
    kind : ndarray (rows, cols) uint8
        0: no target, 1: a target, 2: a target next to a footprint: only cells
        with a target are marked.
    x, y : ndarray (cols,), (rows,) float64
        Cell-centre coordinates (m).
    zt : ndarray (rows, cols) float64
        Target heights (m).
    block_min, block_max : ndarray (rows, ceil(cols / ROW_BLOCK)) float64
        Lowest and highest target of each run of a row (inf / -inf: none).
    ux, uy, uz : float
        UAV position (m).
    r2 : float
        :attr:`geotrack.sensor.Sensor.range_squared` (m²).

    Returns
    -------
    int
        Cells marked.
    """
    rows, cols = kind.shape
    unseen = np.uint8(UNSEEN)
    row = np.empty(settled.shape[1], dtype=np.uint64)
    n = 0
    for r in range(rows):
        if not _row_out_of_range(kind, x, y, zt, block_min, block_max, r, ux, uy, uz, r2, row):
            continue
        lo = span_lo[r]
        hi = span_hi[r]
        for w in range(row.shape[0]):
            word = row[w]
            settled[r, w] |= word
            while word:
                c = 64 * w + trailing_zeros(word)
                word &= word - np.uint64(1)
                bits[r, c] |= unseen
                lo = min(lo, c)
                hi = c
                n += 1
        span_lo[r] = lo
        span_hi[r] = max(span_hi[r], hi)
    return n


@njit(cache=True, nogil=True)
def out_of_range_flat(unseen, settled, x, y, zt, ux, uy, uz, r2):
    """:func:`mark_out_of_range` into bit rows, for targets all at height ``zt`` (m; flat
    ground), every cell of the grid ``x`` (cols,), ``y`` (rows,) taken as a target.

    Along a row, :func:`~geotrack.sensor.in_range_pair` (whose float operations
    are monotonic in ``|ux - x|``) holds on one run of columns around the
    column nearest the UAV, or on none: the run's ends are found from the
    circle's chord and corrected by the pair test itself, so every decision
    is that test's. The cells outside the run are set in ``unseen`` and
    ``settled`` (rows, ceil(cols / 64)) uint64 (cells without a target too:
    they are settled already).
    """
    rows = y.shape[0]
    cols = x.shape[0]
    res = x[1] - x[0] if cols > 1 else 1.0
    dz = uz - zt
    for r in range(rows):
        ty = y[r]
        near = min(max(int(np.floor((ux - x[0]) / res + 0.5)), 0), cols - 1)
        for c in (near - 1, near + 1):
            if 0 <= c < cols and abs(ux - x[c]) < abs(ux - x[near]):
                near = c
        lo = 0
        hi = -1  # no column in range
        if in_range_pair(ux, uy, uz, x[near], ty, zt, r2):
            dy = uy - ty
            half = np.sqrt(max(r2 - dy * dy - dz * dz, 0.0))
            lo = min(max(int(np.floor((ux - half - x[0]) / res)), 0), near)
            while lo > 0 and in_range_pair(ux, uy, uz, x[lo - 1], ty, zt, r2):
                lo -= 1
            while not in_range_pair(ux, uy, uz, x[lo], ty, zt, r2):
                lo += 1
            hi = max(min(int(np.ceil((ux + half - x[0]) / res)), cols - 1), near)
            while hi < cols - 1 and in_range_pair(ux, uy, uz, x[hi + 1], ty, zt, r2):
                hi += 1
            while not in_range_pair(ux, uy, uz, x[hi], ty, zt, r2):
                hi -= 1
        if lo > hi:
            settle_cells(unseen, r, 0, cols - 1)
            settle_cells(settled, r, 0, cols - 1)
            continue
        if lo > 0:
            settle_cells(unseen, r, 0, lo - 1)
            settle_cells(settled, r, 0, lo - 1)
        if hi < cols - 1:
            settle_cells(unseen, r, hi + 1, cols - 1)
            settle_cells(settled, r, hi + 1, cols - 1)


@njit(cache=True, nogil=True)
def unseen_words(unseen, settled, cells, cols):
    """:func:`mark_unseen` into bit rows: the cells ``cells`` (flat indices) are set in
    ``unseen`` and ``settled`` (rows, ceil(cols / 64)) uint64."""
    for k in range(len(cells)):
        r = cells[k] // cols
        c = cells[k] - r * cols
        bit = np.uint64(1) << np.uint64(c & 63)
        unseen[r, c >> 6] |= bit
        settled[r, c >> 6] |= bit


@njit(cache=True, nogil=True)
def _count_word(planes, r, w, carry):
    """Add 1 to the bit-sliced counters of the cells set in ``carry`` (word ``w`` of row
    ``r``): plane ``p`` of ``planes`` (P, rows, words) holds bit ``p`` of every count."""
    for p in range(planes.shape[0]):
        if not carry:
            return
        t = planes[p, r, w] & carry
        planes[p, r, w] ^= carry
        carry = t


@njit(cache=True, nogil=True)
def _list_pairs(word, base, uav, pair_cell, pair_uav, n):
    """Append the cells set in ``word`` (flat index ``base`` + bit) with UAV ``uav``."""
    while word:
        low = word & (~word + np.uint64(1))  # the lowest set bit
        pair_cell[n] = base + trailing_zeros(word)
        pair_uav[n] = uav
        n += 1
        word ^= low
    return n


@njit(cache=True, nogil=True)
def settle_words(maybe, settled, unseen, valid, near, trusted, fraction, planes, pair_cell,
                 pair_uav, cols):  # fmt: skip
    """:func:`settle` on bit rows, 64 cells at a time, for flat ground (:func:`burn_flat`).

    Per UAV ``i`` a cell is seen when it has a target, is not next to a
    footprint, and is neither settled (surely shadowed, unseen) nor maybe
    shadowed; it needs a ray when it is not unseen and is next to a footprint,
    its UAV position is not trusted, or it is maybe shadowed but not settled.
    A cell that no UAV sees is lost (``fraction``; one loss per UAV that
    does not see it otherwise) and its undecided pairs are listed; the loss
    is added to bit-sliced counters (``planes``, one carry chain per word).

    Parameters
    ----------
    maybe, settled, unseen : ndarray (n_uavs, rows, words) uint64
        Bit rows per UAV (:func:`~geotrack.maps._shadows.kernels.burn_flat`,
        :func:`out_of_range_flat`, :func:`unseen_words`); on return ``maybe`` and
        ``unseen`` are cleared and ``settled`` holds the cells without a target
        (``~valid``), ready for the next waypoint.
    valid, near : ndarray (rows, words) uint64
        Bit rows of the cells with a target, and of those next to a footprint.
    trusted : ndarray (n_uavs,) bool
        UAV positions whose bits are valid.
    fraction : bool
        As :func:`settle`.
    planes : ndarray (P, rows, words) uint64
        Bit-sliced loss counters (bit ``p`` of each cell's count in plane ``p``);
        updated (:func:`add_counts` reads them).
    pair_cell, pair_uav : ndarray (n_uavs * rows * cols,) int64
        Receive the flat cell index and UAV of each undecided pair.
    cols : int
        Columns of the grid.

    Returns
    -------
    int
        Number of pairs written.
    """
    n_uavs, rows, words = maybe.shape
    zero = np.uint64(0)
    n = 0
    for r in range(rows):
        for w in range(words):
            v = valid[r, w]
            if v == zero:
                for i in range(n_uavs):
                    maybe[i, r, w] = zero
                    settled[i, r, w] = ~v
                    unseen[i, r, w] = zero
                continue
            nr = near[r, w]
            seen_any = zero
            base = r * cols + 64 * w
            for i in range(n_uavs):
                m = maybe[i, r, w]
                s = settled[i, r, w]
                u = unseen[i, r, w]
                maybe[i, r, w] = zero
                settled[i, r, w] = ~v
                unseen[i, r, w] = zero
                if trusted[i]:
                    seen = v & ~(nr | m | s)
                    ray = v & ~u & (nr | (m & ~s))
                else:
                    seen = zero
                    ray = v & ~u
                seen_any |= seen
                if not fraction:
                    _count_word(planes, r, w, v & ~seen)
                    n = _list_pairs(ray, base, i, pair_cell, pair_uav, n)
                else:
                    maybe[i, r, w] = ray  # kept until every UAV's seen is known
            if fraction:
                lost = v & ~seen_any
                _count_word(planes, r, w, lost)
                for i in range(n_uavs):
                    n = _list_pairs(maybe[i, r, w] & lost, base, i, pair_cell, pair_uav, n)
                    maybe[i, r, w] = zero
    return n


@njit(cache=True, nogil=True)
def add_counts(planes, cols, out):
    """Add the bit-sliced counts of ``planes`` (P, rows, words) to ``out`` (rows * cols,)."""
    for p in range(planes.shape[0]):
        for r in range(planes.shape[1]):
            for w in range(planes.shape[2]):
                word = planes[p, r, w]
                base = r * cols + 64 * w
                while word:
                    out[base + trailing_zeros(word)] += 1 << p
                    word &= word - np.uint64(1)


@njit(cache=True, nogil=True)
def settle(
    bits,
    span_lo,
    span_hi,
    valid,
    near,
    trusted,
    fraction,
    lost,
    pair_cell,
    pair_uav,
):
    """Decide one waypoint's cells from their bits; count the losses; list the rays needed.

    A cell is decided per UAV: not seen when out of the sensor's view or the
    coverage (:data:`UNSEEN` bit) or surely shadowed (:data:`SURE` bit), undecided when its UAV
    position is not trusted, the cell is ``near`` a footprint, it may be
    shadowed (:data:`MAYBE` bit) or its terrain is not provably clear
    (:data:`TERRAIN` bit), seen otherwise. Only the columns ``span_lo[r] ..
    span_hi[r]`` of each row are visited (the caller makes them cover every
    cell that is not plainly seen by every UAV); their bits are cleared.

    Parameters
    ----------
    bits : ndarray (n_uavs, rows, cols) uint8
        :data:`MAYBE` / :data:`SURE` / :data:`TERRAIN` / :data:`UNSEEN` bits per
        UAV, from :func:`geotrack.maps._shadows.wedge_kernels.burn_wedges`,
        :func:`geotrack.maps._shadows.terrain_kernels.mark_terrain` and :func:`mark_unseen`.
    span_lo, span_hi : ndarray (rows,) int64
        Columns to visit in each row (none when ``span_lo > span_hi``).
    valid, near : ndarray (rows, cols) bool
        Cells with a target; cells next to a footprint.
    trusted : ndarray (n_uavs,) bool
        UAV positions whose bits are valid.
    fraction : bool
        True: the waypoint is lost for a cell unless some UAV sees it (one loss
        per cell); False: one loss per UAV that does not see it.
    lost : ndarray (rows * cols,) int64
        Incremented in place. An undecided cell is counted as lost; the ray
        that finds it seen takes the loss back.
    pair_cell, pair_uav : ndarray (n_uavs * rows * cols,) int64
        Receive the flat cell index and UAV of each undecided pair.

    Returns
    -------
    int
        Number of pairs written.
    """
    n_uavs, rows, cols = bits.shape
    state = np.empty(n_uavs, dtype=np.uint8)
    n = 0
    for r in range(rows):
        for c in range(span_lo[r], span_hi[r] + 1):
            if not valid[r, c]:
                for i in range(n_uavs):
                    bits[i, r, c] = 0
                continue
            seen = 0
            undecided = 0
            for i in range(n_uavs):
                b = bits[i, r, c]
                bits[i, r, c] = 0
                if b & UNSEEN:
                    state[i] = BLOCKED
                elif not trusted[i] or near[r, c]:
                    state[i] = UNDECIDED
                elif b & SURE:
                    state[i] = BLOCKED
                elif b & (MAYBE | TERRAIN):
                    state[i] = UNDECIDED
                else:
                    state[i] = CLEAR
                if state[i] == CLEAR:
                    seen += 1
                elif state[i] == UNDECIDED:
                    undecided += 1
            if fraction:
                if seen:
                    continue
                lost[r * cols + c] += 1
            else:
                lost[r * cols + c] += n_uavs - seen
            if undecided:
                for i in range(n_uavs):
                    if state[i] == UNDECIDED:
                        pair_cell[n] = r * cols + c
                        pair_uav[n] = i
                        n += 1
    return n


@njit(cache=True, nogil=True)
def settle_one(bits, span_lo, span_hi, kind, trusted, lost, pair_cell):
    """:func:`settle` for a single UAV (the common case), without its per-UAV bookkeeping.

    Parameters are those of :func:`settle` with ``n_uavs = 1`` (``bits`` of
    shape (rows, cols), ``trusted`` a bool) and ``kind`` as in :func:`settle_pair`.

    Returns
    -------
    int
        Number of undecided cells written to ``pair_cell``.
    """
    rows, cols = kind.shape
    n = 0
    for r in range(rows):
        base = r * cols
        for c in range(span_lo[r], span_hi[r] + 1):
            b = bits[r, c]
            bits[r, c] = 0
            k = kind[r, c]
            if k == 0:
                continue
            if b & UNSEEN:
                lost[base + c] += 1
            elif not trusted or k == 2:
                lost[base + c] += 1
                pair_cell[n] = base + c
                n += 1
            elif b & SURE:
                lost[base + c] += 1
            elif b & (MAYBE | TERRAIN):
                lost[base + c] += 1
                pair_cell[n] = base + c
                n += 1
    return n


def pair_table(fraction: bool) -> np.ndarray:
    """:func:`settle`'s decisions for two trusted UAVs, as a table for :func:`settle_pair`.

    Entry ``kind * 256 + bits0 * 16 + bits1`` (``kind`` as in :func:`settle_pair`,
    ``bits*`` the four low bits of each UAV) holds the losses of the cell
    (0, 1 or 2) in bits 0-1 and whether UAV 0 / UAV 1 needs a ray in bits 2 / 3.

    Parameters
    ----------
    fraction : bool
        As :func:`settle`.

    Returns
    -------
    ndarray (768,) uint8
    """
    entry = np.arange(768)
    kind, b0, b1 = entry // 256, entry // 16 % 16, entry % 16
    table = np.zeros(768, dtype=np.uint8)
    states = []
    for b in (b0, b1):
        state = np.where(b & SURE, BLOCKED, np.where(b & (MAYBE | TERRAIN), UNDECIDED, CLEAR))
        state = np.where(kind == 2, UNDECIDED, state)
        states.append(np.where(b & UNSEEN, BLOCKED, state))
    seen = (states[0] == CLEAR).astype(np.uint8) + (states[1] == CLEAR)
    lost = (seen == 0).astype(np.uint8) if fraction else 2 - seen
    ray = [((s == UNDECIDED) & (lost > 0)).astype(np.uint8) for s in states]
    table[:] = lost | ray[0] << 2 | ray[1] << 3
    table[kind == 0] = 0
    return table


@njit(cache=True, nogil=True)
def settle_pair(bits, span_lo, span_hi, kind, table, lost, pair_cell, pair_uav):
    """:func:`settle` for two trusted UAVs, by a table lookup per cell.

    Parameters
    ----------
    bits : ndarray (2, rows, cols) uint8
        Bits of both UAVs (cleared within the spans).
    span_lo, span_hi : ndarray (rows,) int64
        Columns to visit in each row.
    kind : ndarray (rows, cols) uint8
        0: no target, 1: a target, 2: a target next to a footprint (always a ray).
    table : ndarray (768,) uint8
        :func:`pair_table` of the mode.
    lost, pair_cell, pair_uav :
        As :func:`settle`.

    Returns
    -------
    int
        Number of pairs written.
    """
    rows, cols = kind.shape
    n = 0
    for r in range(rows):
        base = r * cols
        for c in range(span_lo[r], span_hi[r] + 1):
            t = table[kind[r, c] * 256 + (bits[0, r, c] & 15) * 16 + (bits[1, r, c] & 15)]
            bits[0, r, c] = 0
            bits[1, r, c] = 0
            lost[base + c] += t & 3
            if t & 12:
                for i in range(2):
                    if t & (4 << i):
                        pair_cell[n] = base + c
                        pair_uav[n] = i
                        n += 1
    return n
