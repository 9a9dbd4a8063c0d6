"""One thread's share of a shadow map: the per-waypoint rasterising, settling and pending rays.

:class:`ShadowJob` is what every waypoint shares (read-only);
:class:`ShadowWorker` rasterises the shadows of its waypoints
(:mod:`geotrack.maps._shadows.kernels`), settles the cells they decide and casts the
rays of the others (:mod:`geotrack.maps._shadows.grid` explains why that is exact).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from geotrack.los.seen_rule import TargetSight
from geotrack.maps._shadows import cell_kernels as cells_k
from geotrack.maps._shadows import kernels as kern
from geotrack.maps._shadows import prism_kernels as prisms_k
from geotrack.maps._shadows import wedge_kernels as wedges_k
from geotrack.maps._shadows.geometry import Solids
from geotrack.maps._shadows.prisms import Prisms
from geotrack.maps._shadows.terrain import TerrainBounds

if TYPE_CHECKING:
    from geotrack.world import World


@dataclass
class CellJob:
    """What the per-cell path shares: over a DEM, or with targets at several heights, the
    shadows are compared with each target's own height (:mod:`prism_kernels`,
    :mod:`wedge_kernels`) into per-cell bits."""

    row_min: NDArray[np.float64]  # (rows,) lowest target of each row, inf = none
    block_min: NDArray[np.float64]  # (rows, blocks) lowest target of each run of a row
    block_max: NDArray[np.float64]  # (rows, blocks) highest target of each run of a row
    tile_min: NDArray[np.float64]  # (tile rows, tile cols) lowest target of each tile
    valid: NDArray[np.bool_]  # (rows, cols)
    near: NDArray[np.bool_]  # (rows, cols)
    kind: NDArray[np.uint8]  # (rows, cols): 0 no target, 1 target, 2 target near a footprint
    plus: Solids  # P+ of every building, as edges (the wedges)
    minus: Solids  # P- of every building, as edges
    sure_base: NDArray[np.float64]  # per P- edge: lowest target it may surely shadow (m)
    prisms: Prisms  # pieces of the buildings that can meet a segment (minus_base: sure bases)
    handed: tuple[NDArray, NDArray]  # per P+ / P- edge: casters.*_handed, -inf for the others
    horizon: TerrainBounds | None


@dataclass
class ShadowJob:
    """Everything the per-waypoint work of :func:`grid_visibility` shares (read-only).

    Exactly one of ``flat`` (flat ground: every target at height ``zmin``; bit
    rows, :func:`kernels.burn_flat`) and ``per_cell`` is set.
    """

    world: World
    x: NDArray[np.float64]  # (cols,) cell-centre eastings
    y: NDArray[np.float64]  # (rows,) cell-centre northings
    zt: NDArray[np.float64]  # (rows, cols) target heights, NaN = no target
    grid: tuple[float, float, float]  # x0, y0 (top-left corner), res
    no_target: NDArray[np.uint64]  # (rows, ceil(cols / 64)) bit rows: the cells without a target
    valid_bits: NDArray[np.uint64]  # the same bit rows of the cells with a target
    near_bits: NDArray[np.uint64]  # the same bit rows of the cells next to a footprint
    cells: NDArray[np.int64]  # flat indices of the valid cells
    pos: NDArray[np.float64]  # (n_theta * n_uavs, 3)
    n_uavs: int
    n_theta: int
    trusted: NDArray[np.bool_]
    reach: NDArray[np.float64]
    zmin: float
    flat: Prisms | None  # every building that can meet a segment, as convex pieces
    per_cell: CellJob | None
    sight: TargetSight | None  # sensor and coverage rule for the targets of ``cells``
    fraction: bool
    batch: int


class Waypoints:
    """The waypoints ``0 .. n - 1`` handed out one at a time to the threads that ask first
    (a thread slowed by other work on the machine takes fewer; the map is the same)."""

    def __init__(self, n: int) -> None:
        self._next = iter(range(n))
        self._lock = threading.Lock()

    def take(self) -> int | None:
        """The next waypoint, or None when all are taken."""
        with self._lock:
            return next(self._next, None)


def in_range_reach(r2: float, dz: float) -> float:
    """Horizontal distance (m) beyond which every target ``dz`` m below a UAV (above it when
    negative) is out of a sensor's range (``r2``: the squared range, m²), with a margin over
    the float rounding of :func:`~geotrack.sensor.in_range_pair`: 0 when all of them are."""
    if dz < 0.0:
        return 0.0  # the UAV is below the targets: none is in view
    return math.sqrt(max(r2 * (1.0 + 4e-9) - dz * dz, 0.0)) + 1e-6


class ShadowWorker:
    """One thread's share of the waypoints: its buffers, losses and pending rays."""

    def __init__(self, job: ShadowJob) -> None:
        self.job = job
        rows, cols = job.zt.shape
        n = job.n_uavs
        words = job.no_target.shape
        most = job.n_theta * (1 if job.fraction else n)  # the largest loss count of a cell
        # flat ground: bit rows per UAV, bit-sliced loss counters
        flat = words if job.flat is not None else (0, 0)
        self.maybe = np.zeros((n, *flat), dtype=np.uint64)
        self.unseen = np.zeros((n, *flat), dtype=np.uint64)
        self.flat_settled = np.zeros((n, *flat), dtype=np.uint64)
        self.flat_settled[:] = ~job.valid_bits if job.flat is not None else 0  # (settle_words)
        self.planes = np.zeros((int(most).bit_length(), *flat), dtype=np.uint64)
        # the per-cell path: bits per cell and UAV, row spans to visit
        cell = job.per_cell
        self.bits = np.zeros((n, rows, cols) if cell else (n, 0, 0), dtype=np.uint8)
        self.settled = np.empty_like(job.no_target)
        self.span_lo = np.empty(rows, dtype=np.int64)
        self.span_hi = np.empty(rows, dtype=np.int64)
        self.scratch = cell.horizon.scratch() if cell and cell.horizon else None
        self.pair_table = cells_k.pair_table(job.fraction)
        if cell is not None:
            any_near = cell.near.any(axis=1)
            self.near_lo = np.where(any_near, cell.near.argmax(axis=1), cols).astype(np.int64)
            self.near_hi = np.where(
                any_near, cols - 1 - cell.near[:, ::-1].argmax(axis=1), -1
            ).astype(np.int64)
        self.lost = np.zeros(rows * cols, dtype=np.int64)
        self.pair_cell = np.empty(n * rows * cols, dtype=np.int64)
        self.pair_uav = np.empty(n * rows * cols, dtype=np.int64)
        self.pending: list[tuple[NDArray, NDArray | int]] = []
        self.n_pending = 0
        self.rays = 0

    def run(self, waypoints: Waypoints, bar: tqdm) -> None:
        """Settle every cell for each waypoint this thread takes from ``waypoints``."""
        while (k := waypoints.take()) is not None:
            self.waypoint(k)
            bar.update(1)

    def waypoint(self, k: int) -> None:
        """Burn the shadows of waypoint ``k``'s UAVs, settle the cells, queue the rays."""
        job = self.job
        first = k * job.n_uavs
        sight = job.sight
        # without elevation limits the sensor is tested on the grid (mark_out_of_range),
        # the coverage per target; otherwise both per target (TargetSight.at)
        on_grid = sight is not None and not sight.rule.sensor.limits_elevation
        views = [None] * job.n_uavs if sight is None else [
            (sight.coverage_at if on_grid else sight.at)(job.pos[first + i])
            for i in range(job.n_uavs)
        ]  # fmt: skip
        ranged = [
            on_grid and sight is not None and not sight.surely_in_view(job.pos[first + i])
            for i in range(job.n_uavs)
        ]  # fmt: skip
        if job.flat is not None:
            self._flat_waypoint(first, views, ranged)
        else:
            self._cell_waypoint(first, views, ranged)

    def _flat_waypoint(self, first: int, views: list, ranged: list[bool]) -> None:
        """:meth:`waypoint` on flat ground: bit rows (:func:`kernels.burn_flat`), settled 64
        cells at a time (:func:`cell_kernels.settle_words`)."""
        job = self.job
        q = job.flat
        assert q is not None
        x0, y0, res = job.grid
        cols = job.zt.shape[1]
        for i in range(job.n_uavs):
            j = first + i
            wx, wy, wz = job.pos[j]
            settled = self.flat_settled[i]  # the cells without a target (settle_words)
            view = views[i]
            if view is not None:
                cells_k.unseen_words(self.unseen[i], settled, job.cells[np.flatnonzero(~view)],
                                     cols)  # fmt: skip
            reach = float(job.reach[j])
            if ranged[i] and job.sight is not None:
                r2 = job.sight.rule.sensor.range_squared
                cells_k.out_of_range_flat(self.unseen[i], settled, job.x, job.y, job.zmin, wx, wy,
                                          wz, r2)  # fmt: skip
                reach = min(reach, in_range_reach(r2, wz - job.zmin))
            if job.trusted[j]:
                kern.burn_flat(
                    self.maybe[i], settled, cols, x0, y0, res, wx, wy, wz, q.plus_x, q.plus_y,
                    q.plus_start, q.plus_top, q.minus_x, q.minus_y, q.minus_start, q.minus_top,
                    q.minus_base, job.zmin, reach,
                )  # fmt: skip
        n = cells_k.settle_words(
            self.maybe, self.flat_settled, self.unseen, job.valid_bits, job.near_bits,
            job.trusted[first : first + job.n_uavs], job.fraction, self.planes, self.pair_cell,
            self.pair_uav, cols,
        )  # fmt: skip
        self._queue(n, first, self.pair_uav[:n])

    def _cell_waypoint(self, first: int, views: list, ranged: list[bool]) -> None:
        """:meth:`waypoint` per cell (over a DEM): shadow bits per cell
        (:func:`prism_kernels.burn_prisms`, :func:`wedge_kernels.burn_wedges`, the terrain
        test), then :func:`cell_kernels.settle`."""
        job = self.job
        cj = job.per_cell
        assert cj is not None
        x0, y0, res = job.grid
        cols = job.zt.shape[1]
        sight = job.sight
        if not job.trusted[first : first + job.n_uavs].all():
            self.span_lo[:] = 0
            self.span_hi[:] = cols - 1
        else:
            self.span_lo[:] = self.near_lo
            self.span_hi[:] = self.near_hi
        for i in range(job.n_uavs):
            j = first + i
            wx, wy, wz = job.pos[j]
            # the cells this position cannot see, before the burns: their shadows are skipped
            self.settled[:] = job.no_target
            view = views[i]
            if view is not None:
                cells_k.mark_unseen(
                    self.bits[i], job.cells[np.flatnonzero(~view)], self.span_lo, self.span_hi,
                    self.settled,
                )  # fmt: skip
            if ranged[i] and sight is not None:
                cells_k.mark_out_of_range(
                    self.bits[i], self.settled, self.span_lo, self.span_hi, cj.kind, job.x,
                    job.y, job.zt, cj.block_min, cj.block_max, wx, wy, wz,
                    sight.rule.sensor.range_squared,
                )  # fmt: skip
            if job.trusted[j]:
                p, m, q = cj.plus, cj.minus, cj.prisms
                prisms_k.burn_prisms(
                    self.bits[i], self.settled, self.span_lo, self.span_hi, job.zt, cj.block_min,
                    cj.block_max, cj.tile_min, x0, y0, res, wx, wy, wz, q.plus_x, q.plus_y,
                    q.plus_start, q.plus_top, q.minus_x, q.minus_y, q.minus_start, q.minus_top,
                    q.minus_base, job.zmin, float(job.reach[j]),
                )  # fmt: skip
                for solid, base, handed, flag, sure in (
                    (p, p.base, cj.handed[0], kern.MAYBE, False),
                    (m, cj.sure_base, cj.handed[1], kern.SURE, True),
                ):
                    e = solid.edges
                    wedges_k.burn_wedges(
                        self.bits[i], self.settled, self.span_lo, self.span_hi, job.zt, cj.row_min,
                        cj.block_min, cj.block_max, cj.tile_min, x0, y0, res, wx, wy, wz,
                        e[:, 0], e[:, 1],
                        e[:, 2], e[:, 3], solid.top, base, handed, job.zmin,
                        float(job.reach[j]), flag, sure,
                    )  # fmt: skip
            if cj.horizon is not None and self.scratch is not None:
                cj.horizon.mark(
                    job.pos[j], self.bits[i], kern.TERRAIN, self.span_lo, self.span_hi,
                    self.scratch,
                )  # fmt: skip
        if job.n_uavs == 1:
            n = cells_k.settle_one(
                self.bits[0], self.span_lo, self.span_hi, cj.kind, bool(job.trusted[first]),
                self.lost, self.pair_cell,
            )  # fmt: skip
            self._queue(n, first)
            return
        if job.n_uavs == 2 and job.trusted[first : first + 2].all():
            n = cells_k.settle_pair(
                self.bits, self.span_lo, self.span_hi, cj.kind, self.pair_table, self.lost,
                self.pair_cell, self.pair_uav,
            )  # fmt: skip
        else:
            n = cells_k.settle(
                self.bits, self.span_lo, self.span_hi, cj.valid, cj.near, job.trusted[first:
                first + job.n_uavs], job.fraction, self.lost,
                self.pair_cell, self.pair_uav,
            )  # fmt: skip
        self._queue(n, first, self.pair_uav[:n])

    def _queue(self, n: int, first: int, uav: NDArray | int = 0) -> None:
        """Queue the first ``n`` undecided pairs (UAV positions ``first + uav``)."""
        if n:
            self.pending.append((self.pair_cell[:n].copy(), first + uav))
            self.n_pending += n
            if self.n_pending >= self.job.batch:
                self.flush()

    def flush(self) -> None:
        """Cast the pending rays; every one found clear takes its loss back."""
        if not self.pending:
            return
        job = self.job
        cell = np.concatenate([p[0] for p in self.pending])
        pos = np.concatenate([np.broadcast_to(p[1], p[0].shape) for p in self.pending])
        self.pending.clear()
        self.n_pending = 0
        r, col = np.divmod(cell, job.zt.shape[1])
        a = np.column_stack([job.x[col], job.y[r], job.zt.ravel()[cell]])  # the ray map's targets
        clear = ~job.world.blocked(a, job.pos[pos])
        self.rays += len(cell)
        cell, pos = cell[clear], pos[clear]
        if job.fraction:  # a waypoint is lost once per cell, however many UAVs saw it
            key = np.unique(cell * job.n_theta + pos // job.n_uavs)
            np.subtract.at(self.lost, key // job.n_theta, 1)
        else:
            np.subtract.at(self.lost, cell, 1)

    def losses(self) -> NDArray[np.int64]:
        """Waypoints (or UAV positions, in count mode) lost per cell (flat index), after
        :meth:`flush`: the per-cell counts and the bit-sliced ones."""
        lost = self.lost.copy()
        cells_k.add_counts(self.planes, self.job.zt.shape[1], lost)
        return lost
