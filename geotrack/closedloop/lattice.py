"""A state lattice of the fixed-wing UAV at one altitude, and the dynamic programme over it.

States are ``(cell, heading)``: square cells of side ``cell_m`` (m) and
``n_headings`` heading bins. A lattice step lasts ``step_s`` seconds; its
motion primitives are the vehicle's own: for each of ``n_airspeeds`` airspeeds
``v`` from the slowest to the fastest allowed, every whole number of heading
bins the vehicle can turn in a step (``|k| * 2 pi / n_headings <= v step_s /
r_min``), flown as one exact constant-rate arc from the cell's centre
(:func:`arc_offsets`). A primitive ends in the cell nearest the arc's end, with
the new heading bin. What is flown is the arc corrected linearly onto that end
cell's centre (``flown``: the arc plus ``t / step_s`` times the end's miss);
its ``S`` sub-samples (the loop's ``dt``: ``dt, 2 dt, ..., step_s``) are the
points of it the path passes every ``dt``. Primitives whose end cell makes
the step slower or faster than the allowed airspeeds are left out (cells round
the arc's length). The primitives depend on the heading bin only, so they are
one table for the whole lattice (:func:`primitives`).

The free check is finer than the cells: each cell is split into ``d x d``
sub-cells (``d = free_divisions``, odd, so that a sub-cell lies in one cell and
the cell's centre is a sub-cell's centre), and a sub-sample is *free* when the
sub-cell containing its flown point is (``free`` is given per sub-cell; the
strategy calls a sub-cell free when its centre clears the obstacles by the
clearance plus half the sub-cell's diagonal, so that every point of it clears
them by the clearance: :mod:`geotrack.closedloop.strategies.oracle_path`). So
every point a path passes every ``dt`` lies in air that was checked, not only
the cell centres; the reward of a sub-sample is that of the cell containing its
flown point.

:func:`best_path` is the dynamic programme: from a start state, over ``N``
steps, the sequence of primitives that collects the most reward, where the
reward of a sub-sample at lattice time ``k`` in cell ``c`` is ``q[k] P[k, c]``
and ``P`` is given on a square window of cells per time (``window_i0``,
``window_j0``, side ``W``): the states of step ``n`` are the cells of the
window at ``k = n S``, and a sub-sample that is not free costs more than any
path can collect, so the programme flies through no such point when it can help
it (a start too close to an obstacle leaves it by the fewest such sub-samples).
It is exact over the lattice (forward Bellman recursion, every state's best
predecessor kept), in one compiled pass (numba): ``O(N W^2 n_headings
n_primitives S)`` time (one look-up per sub-sample: each step's rewards and free
sub-cells are one table per place of a sub-cell in its cell, ``d^2 S (W + 2
reach)^2`` float32, read along its rows),
``O(N W^2 n_headings)`` memory for the back pointers (:func:`lattice_bytes`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from geotrack.closedloop.flight import FixedWing
from geotrack.errors import InputError
from geotrack.limits import check_integer, check_number


@dataclass(frozen=True)
class LatticeConfig:
    """Resolution of a state lattice.

    Parameters
    ----------
    cell_m : float
        Cell side (m).
    n_headings : int
        Heading bins (``2 pi / n_headings`` rad each).
    step_s : float
        Length of a lattice step (s); a whole number of the loop's ``dt_s``.
    n_airspeeds : int
        Airspeeds of the primitives, evenly spaced from the slowest to the fastest
        allowed (one: the nominal airspeed).
    free_divisions : int
        Sub-cells per cell side of the free check (odd; module docstring): 5, sub-cells
        of ``cell_m / 5``.
    """

    cell_m: float = 10.0
    n_headings: int = 32
    step_s: float = 2.0
    n_airspeeds: int = 3
    free_divisions: int = 5

    def __post_init__(self) -> None:
        check_number("cell_m", self.cell_m, low=0.5, high=1000.0, where="lattice: ")
        check_integer("n_headings", self.n_headings, low=4, high=360)
        check_number("step_s", self.step_s, low=0.0, low_open=True, high=60.0, where="lattice: ")
        check_integer("n_airspeeds", self.n_airspeeds, low=1, high=9)
        check_integer("free_divisions", self.free_divisions, low=1, high=15)
        if self.free_divisions % 2 == 0:
            raise InputError(
                f"lattice: free_divisions must be odd, not {self.free_divisions}",
                params=("free_divisions",),
            )

    @property
    def sub_cell_m(self) -> float:
        """Side (m) of the free check's sub-cells."""
        return float(self.cell_m) / self.free_divisions

    def airspeeds(self, aircraft: FixedWing) -> np.ndarray:
        """The primitives' airspeeds (m/s)."""
        if self.n_airspeeds == 1:
            return np.array([aircraft.airspeed_mps])
        return np.linspace(aircraft.v_min, aircraft.v_max, self.n_airspeeds)

    def to_dict(self) -> dict:
        """JSON-ready resolution."""
        return {
            "cell_m": float(self.cell_m),
            "n_headings": int(self.n_headings),
            "step_s": float(self.step_s),
            "n_airspeeds": int(self.n_airspeeds),
            "free_divisions": int(self.free_divisions),
        }


@dataclass(frozen=True)
class Primitives:
    """The motion primitives of every heading bin (padded to ``A`` per bin).

    Attributes
    ----------
    di, dj : ndarray (H, A) of int64
        Cell displacement (east, north) at the end of the step.
    dh : ndarray (H, A) of int64
        Heading change (bins).
    oi, oj : ndarray (H, A, S) of int64
        Offsets of the cells containing the flown sub-samples ``1 .. S`` (the last is
        ``di, dj``).
    fi, fj : ndarray (H, A, S) of int64
        Offsets of the sub-cells containing them, from the start cell's central sub-cell.
    arc : ndarray (H, A, S, 2)
        The exact arc's offsets (m) at the sub-samples, from the cell's centre.
    flown : ndarray (H, A, S, 2)
        The flown offsets (m): the arc corrected linearly onto the end cell's centre.
    count : ndarray (H,) of int64
        Primitives of each heading bin (the first ``count[h]`` of row ``h``).
    divisions : int
        Sub-cells per cell side of the free check.
    """

    di: np.ndarray
    dj: np.ndarray
    dh: np.ndarray
    oi: np.ndarray
    oj: np.ndarray
    fi: np.ndarray
    fj: np.ndarray
    arc: np.ndarray
    flown: np.ndarray
    count: np.ndarray
    divisions: int

    @property
    def reach(self) -> int:
        """The largest cell displacement of any sub-sample (cells)."""
        return int(max(np.abs(self.oi).max(), np.abs(self.oj).max()))


def arc_offsets(
    heading_rad: np.ndarray, airspeed_mps: np.ndarray, turn_rate: np.ndarray, t_s: np.ndarray
) -> np.ndarray:
    """Offsets (m) after ``t_s`` seconds of an exact constant-rate arc, broadcast.

    Parameters
    ----------
    heading_rad, airspeed_mps, turn_rate : ndarray
        Initial heading (rad, counter-clockwise from east), airspeed (m/s) and
        turn rate (rad/s).
    t_s : ndarray
        Times (s) since the start of the arc.

    Returns
    -------
    ndarray (..., 2)
        ``v t sinc(omega t / 2 pi) (cos, sin)(psi + omega t / 2)`` (m), the chord
        of the arc (calm air).

    Examples
    --------
    A quarter circle of radius 100 m at 25 m/s (``omega = 0.25`` rad/s, 2 pi s):

    >>> arc_offsets(np.array(0.0), np.array(25.0), np.array(0.25), np.array(2 * np.pi)).round(6)
    array([100., 100.])
    """
    chord = airspeed_mps * t_s * np.sinc(turn_rate * t_s / (2 * np.pi))
    mid = heading_rad + 0.5 * turn_rate * t_s
    return np.stack(np.broadcast_arrays(chord * np.cos(mid), chord * np.sin(mid)), axis=-1)


def primitives(aircraft: FixedWing, config: LatticeConfig, substeps: int) -> Primitives:
    """The lattice's motion primitives (module docstring).

    Parameters
    ----------
    aircraft : FixedWing
        Airspeed range (m/s) and minimum turn radius (m).
    config : LatticeConfig
        The resolution.
    substeps : int
        Sub-samples ``S`` per step (``step_s / dt``).

    Returns
    -------
    Primitives
        Distinct primitives per heading bin (two airspeeds whose flown sub-samples lie in
        the same sub-cells, with the same heading change, are one primitive).

    Raises
    ------
    InputError
        A heading bin without any primitive (cells too coarse for the step).
    """
    h_n, step, cell = config.n_headings, float(config.step_s), float(config.cell_m)
    d = config.free_divisions
    dpsi = 2.0 * np.pi / h_n
    tau = step * np.arange(1, substeps + 1) / substeps
    frac = (np.arange(1, substeps + 1) / substeps)[:, None]
    rows: list[list[tuple]] = []
    for h in range(h_n):
        seen: dict[tuple, tuple] = {}
        for v in config.airspeeds(aircraft):
            k_max = int(math.floor(v * step / aircraft.min_turn_radius_m / dpsi + 1e-9))
            for k in range(-k_max, k_max + 1):
                arc = arc_offsets(np.array(h * dpsi), np.array(v), np.array(k * dpsi / step), tau)
                end = np.rint(arc[-1] / cell).astype(np.int64)
                speed = np.hypot(*end) * cell / step
                if not aircraft.v_min - 1e-9 <= speed <= aircraft.v_max + 1e-9:
                    continue
                flown = arc + frac * (cell * end - arc[-1])
                subs = np.rint(flown / config.sub_cell_m).astype(np.int64)  # (S, 2)
                cells = np.floor_divide(subs + d // 2, d)  # the cell holding each sub-cell
                key = (k, *subs.ravel().tolist())
                seen.setdefault(key, (k, cells, subs, arc, flown))
        if not seen:
            raise InputError(
                f"lattice: no motion primitive at heading bin {h} with {cell:g} m cells and "
                f"{step:g} s steps; use finer cells or longer steps",
                params=("cell_m", "step_s"),
            )
        rows.append(list(seen.values()))
    a_n = max(len(r) for r in rows)
    di, dj, dh = (np.zeros((h_n, a_n), np.int64) for _ in range(3))
    oi, oj, fi, fj = (np.zeros((h_n, a_n, substeps), np.int64) for _ in range(4))
    arcs, flowns = np.zeros((h_n, a_n, substeps, 2)), np.zeros((h_n, a_n, substeps, 2))
    for h, row in enumerate(rows):
        for a, (k, cells, subs, arc, flown) in enumerate(row):
            dh[h, a] = k
            oi[h, a], oj[h, a] = cells[:, 0], cells[:, 1]
            fi[h, a], fj[h, a] = subs[:, 0], subs[:, 1]
            di[h, a], dj[h, a] = cells[-1]
            arcs[h, a], flowns[h, a] = arc, flown
    count = np.array([len(r) for r in rows], np.int64)
    return Primitives(di, dj, dh, oi, oj, fi, fj, arcs, flowns, count, d)


def lattice_bytes(n_steps: int, window: int, n_headings: int, substeps: int) -> int:
    """Peak memory (bytes) of one :func:`best_path`: back pointers, two value layers, rewards."""
    states = window * window * n_headings
    return (n_steps + 1) * states * 2 + 2 * states * 4 + (n_steps * substeps + 1) * window**2 * 4


@dataclass(frozen=True)
class LatticePath:
    """The programme's best path.

    Attributes
    ----------
    cells : ndarray (N + 1, 2) of int64
        Cell (i east, j north) of each node, in the grid of ``free``.
    headings : ndarray (N + 1,) of int64
        Heading bin of each node.
    actions : ndarray (N,) of int64
        Primitive taken at each node (index into its heading bin's row).
    value : float
        Reward collected (sum of ``q[k] P[k, c]`` over the sub-samples, minus ``K + 1`` per
        sub-sample that is not free).
    """

    cells: np.ndarray
    headings: np.ndarray
    actions: np.ndarray
    value: float

    def sub_cells(self, prims: Primitives) -> np.ndarray:
        """Cells (N S, 2) of the path's sub-samples at lattice times ``1 .. N S``."""
        h, a = self.headings[:-1], self.actions
        sub_i = self.cells[:-1, 0, None] + prims.oi[h, a]
        sub_j = self.cells[:-1, 1, None] + prims.oj[h, a]
        return np.stack([sub_i.ravel(), sub_j.ravel()], axis=-1)

    def sub_free_cells(self, prims: Primitives) -> np.ndarray:
        """Sub-cells (N S, 2) of the free check holding the sub-samples at ``1 .. N S``."""
        h, a, d = self.headings[:-1], self.actions, prims.divisions
        sub_i = d * self.cells[:-1, 0, None] + d // 2 + prims.fi[h, a]
        sub_j = d * self.cells[:-1, 1, None] + d // 2 + prims.fj[h, a]
        return np.stack([sub_i.ravel(), sub_j.ravel()], axis=-1)


def best_path(
    reward: np.ndarray,
    weight: np.ndarray,
    window_i0: np.ndarray,
    window_j0: np.ndarray,
    free: np.ndarray,
    prims: Primitives,
    start: tuple[int, int, int],
) -> LatticePath:
    """The path of most reward from ``start`` over ``N = (K - 1) / S`` lattice steps.

    Parameters
    ----------
    reward : ndarray (K, W, W) of float32
        ``P[k]`` on the window of lattice time ``k`` (``K = N S + 1``).
    weight : ndarray (K,) of float32
        ``q[k]``: the weight of the rewards at time ``k``.
    window_i0, window_j0 : ndarray (K,) of int64
        Grid cell of each window's first row and column.
    free : ndarray (d I, d J) of bool
        Sub-cells a path's sub-samples may lie in (``d = prims.divisions``; sub-cell
        ``(d i + d // 2, d j + d // 2)`` is the centre of cell ``(i, j)`` of the grid of
        the cell indices).
    prims : Primitives
        The motion primitives (``S`` sub-samples).
    start : (int, int, int)
        Start cell ``(i, j)`` (in the window of time 0) and heading bin.

    Returns
    -------
    LatticePath

    Raises
    ------
    InputError
        The start outside the first window, or no path lasts ``N`` steps in the windows.
    """
    s = prims.oi.shape[2]
    k_n, w = reward.shape[0], reward.shape[1]
    n_steps = (k_n - 1) // s
    i0, j0, h0 = start
    li, lj = i0 - int(window_i0[0]), j0 - int(window_j0[0])
    if not (0 <= li < w and 0 <= lj < w):
        raise InputError("oracle-path: the UAV starts outside the lattice's first window")
    a_n = prims.di.shape[1]
    codes = np.int16 if prims.di.shape[0] * a_n <= np.iinfo(np.int16).max else np.int32
    back = np.full((n_steps + 1, prims.di.shape[0], w, w), -1, codes)
    last = _forward(
        reward, weight, window_i0, window_j0, free, prims.di, prims.dj, prims.dh, prims.oi,
        prims.oj, prims.fi, prims.fj, prims.count, prims.divisions, n_steps, li, lj, int(h0),
        back,
    )  # fmt: skip
    if not np.isfinite(last).any():
        raise InputError("oracle-path: no path over the lattice stays in its windows")
    best = np.unravel_index(int(np.argmax(last)), last.shape)
    value = float(last[best])
    cells = np.empty((n_steps + 1, 2), np.int64)
    heads = np.empty(n_steps + 1, np.int64)
    acts = np.empty(n_steps, np.int64)
    h = int(best[0])
    ci, cj = int(best[1]) + int(window_i0[n_steps * s]), int(best[2]) + int(window_j0[n_steps * s])
    for n in range(n_steps, 0, -1):
        cells[n], heads[n] = (ci, cj), h
        code = int(back[n, h, ci - window_i0[n * s], cj - window_j0[n * s]])
        ph, a = divmod(code, a_n)
        ci, cj, h = ci - int(prims.di[ph, a]), cj - int(prims.dj[ph, a]), ph
        acts[n - 1] = a
    cells[0], heads[0] = (ci, cj), h
    return LatticePath(cells, heads, acts, value)


@njit(cache=True, nogil=True)
def _step_rewards(reward, weight, wi, wj, free, k0, s, pad, out):
    """Rewards ``q[k] P[k]`` of step ``k0 / s``'s sub-samples on its window grown by ``pad``,
    per place of the sub-sample's sub-cell in its cell.

    ``out[qi, qj, f, ei, ej]`` is the weighted reward of sub-sample ``f`` (time ``k0 + f +
    1``) in sub-cell ``(qi, qj)`` (of ``d x d``) of grid cell ``(wi[k0] - pad + ei, wj[k0] -
    pad + ej)``: ``-(K + 1)`` (more than any path can collect) where that sub-cell is not
    free, ``-inf`` off the grid, 0 outside the time's window, otherwise the cell's reward.
    """
    w = reward.shape[1]
    penalty = -np.float32(reward.shape[0] + 1)
    d = out.shape[0]
    fi, fj = free.shape
    e = out.shape[3]
    for f in range(s):
        k = k0 + f + 1
        for ei in range(e):
            ci = wi[k0] - pad + ei
            for ej in range(e):
                cj = wj[k0] - pad + ej
                pi, pj = ci - wi[k], cj - wj[k]
                inside = 0 <= pi < w and 0 <= pj < w
                value = weight[k] * reward[k, pi, pj] if inside else np.float32(0.0)
                for qi in range(d):
                    gi = d * ci + qi
                    for qj in range(d):
                        gj = d * cj + qj
                        if gi < 0 or gi >= fi or gj < 0 or gj >= fj:
                            out[qi, qj, f, ei, ej] = -np.inf
                        elif not free[gi, gj]:
                            out[qi, qj, f, ei, ej] = penalty
                        else:
                            out[qi, qj, f, ei, ej] = value


@njit(cache=True, nogil=True)
def _forward(
    reward, weight, wi, wj, free, di, dj, dh, oi, oj, fi, fj, count, d, n_steps, li0, lj0, h0,
    back,
):  # fmt: skip
    """Forward Bellman recursion over the lattice; fills the back pointers ``ph * A + a``.

    Values and back pointers are laid out (heading, row, column), and the loops run over
    the cells of one primitive innermost, so that every array is read along its rows; a
    sub-sample's reward is read from the step's table of its sub-cell's place in its cell
    (``_step_rewards``), fixed per primitive and sub-sample.
    """
    w = reward.shape[1]
    h_n, a_n = di.shape
    s = oi.shape[2]
    pad = 0
    for h in range(h_n):
        for a in range(count[h]):
            for f in range(s):
                pad = max(pad, abs(oi[h, a, f]), abs(oj[h, a, f]))
    # the place (of d x d) of each sub-sample's sub-cell in its cell
    qi, qj = fi + d // 2 - d * oi, fj + d // 2 - d * oj
    e = w + 2 * pad
    sub = np.empty((d, d, s, e, e), np.float32)
    flat = sub.reshape(-1)
    base = np.empty(s, np.int64)  # each sub-sample's place in ``flat`` from cell (0, 0)
    cur = np.full((h_n, w, w), -np.inf, np.float32)
    nxt = np.full((h_n, w, w), -np.inf, np.float32)
    cur[h0, li0, lj0] = 0.0
    for n in range(n_steps):
        k0 = n * s
        _step_rewards(reward, weight, wi, wj, free, k0, s, pad, sub)
        nxt[:] = -np.inf
        si, sj = wi[k0] - wi[k0 + s], wj[k0] - wj[k0 + s]  # this window in the next one's frame
        for h in range(h_n):
            for a in range(count[h]):
                th = (h + dh[h, a]) % h_n
                ti0, tj0 = si + di[h, a], sj + dj[h, a]
                lo_i, hi_i = max(0, -ti0), min(w, w - ti0)
                lo_j, hi_j = max(0, -tj0), min(w, w - tj0)
                code = h * a_n + a
                for f in range(s):
                    plane = (qi[h, a, f] * d + qj[h, a, f]) * s + f
                    base[f] = (plane * e + pad + oi[h, a, f]) * e + pad + oj[h, a, f]
                for li in range(lo_i, hi_i):
                    row = li * e
                    for lj in range(lo_j, hi_j):
                        v0 = cur[h, li, lj]
                        if v0 == -np.inf:
                            continue
                        r = np.float32(0.0)
                        for f in range(s):
                            r += flat[base[f] + row + lj]
                        c = v0 + r
                        if c > nxt[th, li + ti0, lj + tj0]:
                            nxt[th, li + ti0, lj + tj0] = c
                            back[n + 1, th, li + ti0, lj + tj0] = code
        cur, nxt = nxt, cur
    return cur
