"""The ``oracle-path`` reference: each UAV's best path over its state lattice, knowing the future.

Not a strategy a user can fly: it knows the target's true positions over the
whole mission. It bounds what free-form paths can achieve, as ``oracle`` bounds
what the candidate orbits can.

At its first replan :class:`OraclePath` plans the whole mission over the state
lattice of :mod:`geotrack.closedloop.lattice` (default 10 m cells, 32 headings,
2 s steps, airspeeds ``v_min``, ``V``, ``v_max``; turns within ``v / r_min``)
at the altitude of the initial orbit (the ``centred`` strategy's), and returns
the same :class:`~geotrack.closedloop.references.FlightPath` at every replan;
the loop flies it by path following, so the logged figure is that of the
track flown, with the one seen rule.

- The reward of a UAV at lattice time ``k`` (every loop ``dt``) in cell ``c``
  is the probability that the cell's centre sees the target's true position
  then (:func:`geotrack.los.sensing.seen_probability`: the sensor's limits, the
  coverage policy, Beer–Lambert foliage), computed for every cell of a square
  window of half-side ``window_m`` around the target (default the sensor's
  range, :data:`UNLIMITED_WINDOW_M` without one) in batched Embree calls. The
  UAV's states at each step are the cells of that step's window: the paths
  stay within ``window_m`` of the target along each axis.
- The free check is on sub-cells of ``cell_m / free_divisions`` (default 5: 2 m
  sub-cells of the 10 m cells): a sub-cell is free when its centre clears the
  obstacles by the planner's ``clearance_m`` plus half the sub-cell's diagonal
  (1.41 m by default; clearance is 1-Lipschitz, so every point of a free sub-cell
  clears them by ``clearance_m``), over known ground and outside the no-fly zones
  (:meth:`~geotrack.closedloop.airspace.Airspace.free` with that margin). Every
  point the path passes every ``dt`` (the flown sub-samples of the primitives, below)
  must lie in a free sub-cell (a fleet starting too close to an obstacle leaves it by
  the fewest sub-samples that are not, :func:`~geotrack.closedloop.lattice.best_path`),
  so the reference plans only air a flyable strategy may plan (``pursuit``'s airspace
  grid asks the same of its samples: every point of a free cell clears). Checking
  only the cell centres instead let the flown arcs, up to half a cell's diagonal
  (7.07 m) and the correction onto the next node away from the centres checked, pass
  closer than the clearance (``benchmarks/diag_oracle_clearance.py``). The margin is
  the price of checking points of a grid: half the 10 m cell's diagonal at the cell
  centres (``free_divisions=1``) closes the dense city's 18 m streets and cuts its
  figure by a third; finer sub-cells give the air back (docs/strategies.md, "The free
  check": 3.33 m sub-cells see less than 2 m ones, 1.43 m ones about as much).
- Several UAVs, sequentially: UAV 0's path maximises its expected time seen;
  UAV ``i`` then maximises the expected time seen that the earlier ones miss,
  ``sum_k P_i[k, c] (prod_{j < i} (1 - p_j[k]) + e)`` (``e``:
  :data:`~geotrack.closedloop.config.SEEN_AGAIN_WEIGHT`, a tie-break that keeps a UAV
  that can add nothing over the target). Each path is exact over its
  lattice, so the fleet's paths are an achievable fleet plan and their score a
  *lower bound* of the omniscient fleet optimum over the lattice (a joint
  programme could only do better), itself, discretisation aside, a lower
  bound of the optimum over all flyable paths.
- Separation (:mod:`~geotrack.closedloop.spacing`): for UAV ``i`` the cells within
  :data:`~geotrack.closedloop.spacing.PLANNED_SEPARATION_M` plus half a cell's diagonal
  of an earlier UAV's path at lattice time ``k`` cost at ``k`` as much as a cell that is
  not free (:meth:`OraclePath._kept_apart`), so no path comes that close to an earlier
  one when another can help it.
- The path of a UAV runs through its nodes' cell centres; between nodes it
  follows the exact arc of the primitive, corrected linearly onto the next
  node, sampled every ``dt`` (the primitives' ``flown`` offsets: the points whose
  sub-cells were checked, and whose cells' rewards were summed).
- Receding (``OraclePathConfig.receding_s``, a diagnostic, not the reference): at every
  replan the fleet's paths over only the next ``receding_s`` seconds of the true future,
  planned by the same programme from the fleet's state then (its cell and heading bin),
  with no value beyond the window; the loop flies each until the next replan. What a
  receding-horizon search would see with a perfect prediction over its horizon
  (``benchmarks/diag_pursuit.py --receding``). The free sub-cells and rewards are computed once, at
  the first replan, for the rest of the mission.

Cost: ``(N + 1) W^2 n_headings`` back pointers (2 bytes) for ``N`` steps and a
window of ``W = 2 ceil(window_m / cell_m) + 1`` cells, checked against the
memory budget (:func:`geotrack.limits.check_memory`) before anything runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop.airspace import Airspace
from geotrack.closedloop.config import SEEN_AGAIN_WEIGHT
from geotrack.closedloop.lattice import (
    LatticeConfig,
    LatticePath,
    Primitives,
    best_path,
    lattice_bytes,
    primitives,
)
from geotrack.closedloop.references import FlightPath
from geotrack.closedloop.spacing import PLANNED_SEPARATION_M, near_cells
from geotrack.closedloop.strategies.planner_orbits import centred_orbit
from geotrack.errors import InputError
from geotrack.limits import check_memory, check_number, format_bytes, memory_budget
from geotrack.los.sensing import seen_probability

if TYPE_CHECKING:
    from geotrack.closedloop.config import SimConfig
    from geotrack.closedloop.flight import FlightState
    from geotrack.closedloop.strategies.base import Situation
    from geotrack.config import PlanConfig
    from geotrack.io.tracks import TargetTrack
    from geotrack.world import World

#: Window half-side (m) without a sensor range.
UNLIMITED_WINDOW_M = 600.0
#: Lines of sight per seen_probability call of the reward table.
CHUNK_PAIRS = 1_000_000


@dataclass(frozen=True)
class _Tables:
    """What every plan of a mission shares: the lattice times (s) from the first plan on,
    the sub-samples per step and the primitives, the grid's origin (m), each time's window
    (first cell), the free sub-cells, the reward table (K, W, W) and the altitude (m)."""

    times: np.ndarray
    substeps: int
    prims: Primitives
    origin: np.ndarray
    wi: np.ndarray
    wj: np.ndarray
    free: np.ndarray
    reward: np.ndarray
    altitude: float


@dataclass(frozen=True)
class OraclePathConfig:
    """Parameters of the ``oracle-path`` reference.

    Parameters
    ----------
    lattice : LatticeConfig
        The lattice's resolution.
    window_m : float or None
        Half-side (m) of each step's window around the target; ``None``: the
        sensor's range, or :data:`UNLIMITED_WINDOW_M` without one.
    receding_s : float or None
        ``None``: plan the whole mission once. Otherwise a diagnostic (module
        docstring, "Receding"): at every replan, plan only the next ``receding_s``
        seconds of the true future (s, rounded up to whole lattice steps), from the
        fleet's state then.
    receding_commit : bool
        With ``receding_s``: each replan keeps the previous paths up to their next lattice
        node and plans on from that node (its cell and heading bin) instead of from the
        fleet's state rounded onto the lattice.
    """

    lattice: LatticeConfig = field(default_factory=LatticeConfig)
    window_m: float | None = None
    receding_s: float | None = None
    receding_commit: bool = False

    def __post_init__(self) -> None:
        if self.receding_s is not None:
            check_number(
                "receding_s", self.receding_s, low=0.0, low_open=True, where="oracle-path: "
            )


@dataclass
class OraclePath:
    """The ``oracle-path`` reference (module docstring); one object per mission.

    Parameters
    ----------
    world : World
        The scene.
    plan_config : PlanConfig
        Altitude, UAVs, target height, sensor, coverage policy, clearance, no-fly zones.
    sim : SimConfig
        Aircraft, ``dt_s`` (the sub-sample step) and ``duration_s``.
    truth : TargetTrack
        The target's true motion.
    config : OraclePathConfig
        Lattice and window.
    """

    world: World
    plan_config: PlanConfig
    sim: SimConfig
    truth: TargetTrack
    config: OraclePathConfig = field(default_factory=OraclePathConfig)

    def __post_init__(self) -> None:
        self.path: FlightPath | None = None
        #: The programme's expected fraction of the lattice's times the fleet sees the target
        #: (of the last plan's times, with ``receding_s``).
        self.expected_fraction: float | None = None
        self._tables: _Tables | None = None
        #: The last plan: its first lattice time, every UAV's lattice path, positions (K, n, 2).
        self._last: tuple[int, list[LatticePath], np.ndarray] | None = None

    def replan(self, now: Situation) -> FlightPath:
        """The mission's paths (planned at the first replan, from the fleet's state then);
        with ``receding_s``, the next ``receding_s`` seconds' paths, planned now."""
        if self.config.receding_s is not None:
            self.path = self.plan(now.state, now.t_s, self.config.receding_s)
        elif self.path is None:
            self.path = self.plan(now.state, now.t_s)
        return self.path

    def window_m(self) -> float:
        """Half-side (m) of the windows."""
        if self.config.window_m is not None:
            return float(self.config.window_m)
        rng = self.plan_config.sensor.max_range_m
        return UNLIMITED_WINDOW_M if rng is None else float(rng)

    def plan(
        self, state: FlightState, t0_s: float = 0.0, until_s: float | None = None
    ) -> FlightPath:
        """Every UAV's best path from ``state`` at ``t0_s`` to the end of the mission
        (or over the next ``until_s`` seconds, rounded up to whole lattice steps).

        The free cells and the reward table are computed at the first call, from its
        ``t0_s`` to the end of the mission, and reused by the later calls (a later
        ``t0_s`` must be on that call's grid of ``dt``).

        Parameters
        ----------
        state : FlightState
            The fleet (positions, headings).
        t0_s : float
            Now (s).
        until_s : float or None
            How far ahead to plan (s); ``None``: to the end of the mission.

        Returns
        -------
        FlightPath
            Positions every ``dt`` (m, at the initial orbit's altitude).

        Raises
        ------
        InputError
            ``step_s`` not a whole number of ``dt``, the lattice over the memory
            budget, or a UAV starting outside the first window.
        """
        lat, dt = self.config.lattice, float(self.sim.dt_s)
        tables = self._tables or self._build_tables(t0_s, len(state.heading_rad))
        self._tables = tables
        s, prims = tables.substeps, tables.prims
        k_now = round((t0_s - float(tables.times[0])) / dt)
        k0, starts, prefix = k_now, None, np.zeros((0, len(state.heading_rad), 2))
        if self.config.receding_commit and self._last is not None:
            k0, starts, prefix = self._committed(k_now, s, len(tables.times))
        left = (len(tables.times) - 1 - k0) // s
        want = left if until_s is None else math.ceil(until_s / lat.step_s - 1e-9)
        n_steps = max(1, min(want, left))
        ks = slice(k0, k0 + n_steps * s + 1)
        times, reward = tables.times[ks], tables.reward[ks]
        wi, wj = tables.wi[ks], tables.wj[ks]
        origin, cell = tables.origin, float(lat.cell_m)
        weight = np.ones(len(times), np.float32)
        xyz = np.empty((len(times), len(state.heading_rad), 3))
        missed = np.ones(len(times))
        paths = []
        for u in range(len(state.heading_rad)):
            ij = np.rint((state.xyz[u, :2] - origin) / cell).astype(np.int64)
            h0 = int(np.rint(state.heading_rad[u] / (2 * np.pi / lat.n_headings))) % lat.n_headings
            start = (int(ij[0]), int(ij[1]), h0) if starts is None else starts[u]
            own = self._kept_apart(reward, weight, xyz[:, :u, :2], origin, wi, wj, cell)
            best = best_path(own, weight, wi, wj, tables.free, prims, start)
            seen = self._seen_along(best, prims, reward, wi, wj)
            missed *= 1.0 - seen
            weight = (missed + SEEN_AGAIN_WEIGHT).astype(np.float32)
            xyz[:, u, :2] = self._positions(best, prims, origin, cell)
            paths.append(best)
        self._last = (k0, paths, xyz[..., :2].copy())
        self.expected_fraction = float(np.mean(1.0 - missed))
        xyz = np.concatenate([np.concatenate([prefix, np.zeros((*prefix.shape[:2], 1))], 2), xyz])
        xyz[..., 2] = tables.altitude
        return FlightPath(tables.times[k_now : k0 + len(times)], xyz)

    def _committed(
        self, k_now: int, s: int, k_n: int
    ) -> tuple[int, list[tuple[int, int, int]] | None, np.ndarray]:
        """``receding_commit``: the previous plan's first node at or after lattice time
        ``k_now`` (its lattice time, every UAV's cell and heading bin there) and the previous
        positions (m) from ``k_now`` up to it; ``k_now``, None and no positions when that
        node is beyond the previous plan or leaves no step before ``k_n``."""
        assert self._last is not None
        k_start, paths, xy = self._last
        n = -(-(k_now - k_start) // s)
        k0 = k_start + n * s
        if n >= len(paths[0].cells) or (k_n - 1 - k0) // s < 1:
            return k_now, None, np.zeros((0, xy.shape[1], 2))
        starts = [(int(p.cells[n, 0]), int(p.cells[n, 1]), int(p.headings[n])) for p in paths]
        return k0, starts, xy[k_now - k_start : k0 - k_start]

    def _build_tables(self, t0_s: float, n_uavs: int) -> _Tables:
        """The free cells and the reward table from ``t0_s`` to the end of the mission
        (one lattice step more with ``receding_s``, so that a replan just before the end
        still has a step), after the memory check."""
        lat, dt = self.config.lattice, float(self.sim.dt_s)
        s = round(lat.step_s / dt)
        if s < 1 or abs(s * dt - lat.step_s) > 1e-9 * lat.step_s:
            raise InputError(
                f"oracle-path: the lattice step {lat.step_s:g} s must be a whole number of "
                f"dt = {dt:g} s",
                params=("step_s",),
            )
        prims = primitives(self.sim.aircraft, lat, s)
        n_steps = max(1, math.ceil((self.sim.duration_s - t0_s) / lat.step_s - 1e-9))
        receding = self.config.receding_s
        if receding is not None:
            n_steps += 1
        times = t0_s + dt * np.arange(n_steps * s + 1, dtype=float)
        cell = float(lat.cell_m)
        half = math.ceil(self.window_m() / cell)
        w = 2 * half + 1
        planned = n_steps if receding is None else min(n_steps, math.ceil(receding / lat.step_s))
        self._check_memory(planned, w, s, n_uavs, n_steps)
        pc = self.plan_config
        tgt_xy = self.truth.position(times)
        tgt = np.column_stack(
            [tgt_xy, self.world.ground_z(tgt_xy[:, 0], tgt_xy[:, 1]) + pc.target_height_m]
        )
        altitude = centred_orbit(self.world, self.truth.position(t0_s), pc).altitude_m
        pad = half + prims.reach + 1
        origin = np.floor(tgt_xy.min(axis=0) / cell) * cell - pad * cell
        centre_cells = np.rint((tgt_xy - origin) / cell).astype(np.int64)
        wi, wj = centre_cells[:, 0] - half, centre_cells[:, 1] - half
        shape = (int(wi.max()) + w + pad, int(wj.max()) + w + pad)
        free = self._free(origin, shape, wi, wj, w, altitude, cell)
        reward = self._reward(origin, wi, wj, w, altitude, cell, tgt)
        return _Tables(times, s, prims, origin, wi, wj, free, reward, altitude)

    @staticmethod
    def _kept_apart(
        reward: np.ndarray,
        weight: np.ndarray,
        earlier_xy: np.ndarray,
        origin: np.ndarray,
        wi: np.ndarray,
        wj: np.ndarray,
        cell: float,
    ) -> np.ndarray:
        """``reward`` (K, W, W) with the cells too close to the earlier UAVs' paths
        ``earlier_xy`` (K, u, 2) at each time set to cost ``K + 1`` once weighted (as a
        cell that is not free, :func:`~geotrack.closedloop.lattice.best_path`); ``reward``
        itself when ``u = 0``."""
        if earlier_xy.shape[1] == 0:
            return reward
        out = reward.copy()
        w = reward.shape[1]
        radius = PLANNED_SEPARATION_M + cell / math.sqrt(2.0)
        idx = cell * np.arange(w)
        chunk = max(1, CHUNK_PAIRS // (w * w))
        for k0 in range(0, len(reward), chunk):
            ks = np.arange(k0, min(k0 + chunk, len(reward)))
            centres = np.empty((len(ks), w, w, 2))
            centres[..., 0] = (origin[0] + cell * wi[ks])[:, None, None] + idx[:, None]
            centres[..., 1] = (origin[1] + cell * wj[ks])[:, None, None] + idx[None, :]
            near = near_cells(centres, earlier_xy[ks], radius)
            cost = (-(len(reward) + 1) / np.maximum(weight[ks], 1e-30)).astype(np.float32)
            out[ks] = np.where(near, cost[:, None, None], out[ks])
        return out

    def _check_memory(self, n_steps: int, w: int, s: int, n_uavs: int, table_steps: int) -> None:
        """Refuse a lattice whose programme over ``n_steps`` steps exceeds the memory budget,
        before any work; with several UAVs, one more reward table (float32, the sub-samples'
        windows): the copy :meth:`_kept_apart` makes for the UAVs after the first; with
        ``receding_s``, the reward table's ``table_steps - n_steps`` steps beyond a plan."""
        lat = self.config.lattice
        copy = (n_uavs > 1) * (n_steps * s + 1) * w * w * 4
        beyond = (table_steps - n_steps) * s * w * w * 4
        need = lattice_bytes(n_steps, w, lat.n_headings, s) + copy + beyond
        per_step = (
            lattice_bytes(1, w, lat.n_headings, s)
            - lattice_bytes(0, w, lat.n_headings, s)
            + (n_uavs > 1) * s * w * w * 4
        )
        fits = int(memory_budget() // max(per_step, 1))
        check_memory(
            need,
            f"oracle-path: a lattice of {w} x {w} cells of {lat.cell_m:g} m x "
            f"{lat.n_headings} headings x {n_steps:,} steps",
            f"at most about {fits:,} steps of {lat.step_s:g} s fit ({format_bytes(per_step)} "
            "each): coarser cells or headings, longer steps or a shorter mission",
            params=("cell_m", "n_headings", "step_s", "duration_s"),
        )

    def _free(
        self,
        origin: np.ndarray,
        shape: tuple[int, int],
        wi: np.ndarray,
        wj: np.ndarray,
        w: int,
        altitude: float,
        cell: float,
    ) -> np.ndarray:
        """Free sub-cells (d I, d J) of the grid (module docstring): those of the union of
        the windows checked with half a sub-cell's diagonal as margin, the rest not free.

        A sub-cell's centre is within ``rho = (cell - sub) / sqrt 2`` of its cell's centre,
        and clearance is 1-Lipschitz: where a cell's centre clears by the margin plus
        ``rho`` every sub-cell does, where it misses the margin minus ``rho`` none does, so
        only the sub-cells of the cells in between are checked one by one (known ground
        and the no-fly zones are checked at every sub-cell's centre)."""
        d, sub = self.config.lattice.free_divisions, self.config.lattice.sub_cell_m
        used = np.zeros(shape, bool)
        for i, j in set(zip(wi.tolist(), wj.tolist(), strict=True)):
            used[i : i + w, j : j + w] = True
        ci, cj = np.nonzero(used)
        margin, rho = sub / math.sqrt(2.0), (cell - sub) / math.sqrt(2.0)
        airspace = Airspace(self.world, self.plan_config)
        centres = np.column_stack(
            [origin[0] + cell * ci, origin[1] + cell * cj, np.full(len(ci), altitude)]
        )
        ground = airspace.free(centres, -math.inf)  # known ground, outside the no-fly zones
        clear = ground & airspace.free(centres, margin + rho)  # every sub-cell clears
        none = ground & ~airspace.free(centres, margin - rho)  # no sub-cell clears
        # every sub-cell of the used cells: (cells, d * d), sub-cell d i + d // 2 the centre
        q = np.arange(d) - d // 2
        gi = (
            (d * ci[:, None, None] + d // 2 + q[None, :, None]).repeat(d, axis=2).reshape(-1, d * d)
        )
        gj = (
            (d * cj[:, None, None] + d // 2 + q[None, None, :]).repeat(d, axis=1).reshape(-1, d * d)
        )
        pts = np.stack([origin[0] + sub * (gi - d // 2), origin[1] + sub * (gj - d // 2)], axis=-1)
        pts = np.concatenate([pts, np.full((*pts.shape[:2], 1), altitude)], axis=-1)
        ok = airspace.free(pts, -math.inf) & ~none[:, None]
        each = ~(clear | none)
        ok[each] &= airspace.free(pts[each], margin)
        free = np.zeros((d * shape[0], d * shape[1]), bool)
        free[gi, gj] = ok
        return free

    def _reward(
        self,
        origin: np.ndarray,
        wi: np.ndarray,
        wj: np.ndarray,
        w: int,
        altitude: float,
        cell: float,
        tgt: np.ndarray,
    ) -> np.ndarray:
        """``P[k]`` (K, W, W) float32: each window cell's centre sees the target at time ``k``."""
        pc = self.plan_config
        li, lj = np.meshgrid(np.arange(w), np.arange(w), indexing="ij")
        out = np.empty((len(tgt), w, w), np.float32)
        per = max(1, CHUNK_PAIRS // (w * w))
        for k0 in range(0, len(tgt), per):
            ks = np.arange(k0, min(k0 + per, len(tgt)))
            uav = np.empty((len(ks), w, w, 3))
            uav[..., 0] = origin[0] + cell * (wi[ks, None, None] + li)
            uav[..., 1] = origin[1] + cell * (wj[ks, None, None] + lj)
            uav[..., 2] = altitude
            p = seen_probability(self.world, uav, tgt[ks, None, None], pc.sensor, pc.unknown)
            out[ks] = p
        return out

    @staticmethod
    def _seen_along(
        path: LatticePath, prims: Primitives, reward: np.ndarray, wi: np.ndarray, wj: np.ndarray
    ) -> np.ndarray:
        """The reward table's probability (K,) at the path's cell of each lattice time."""
        cells = np.concatenate([path.cells[:1], path.sub_cells(prims)])
        w = reward.shape[1]
        li, lj = cells[:, 0] - wi, cells[:, 1] - wj
        inside = (li >= 0) & (li < w) & (lj >= 0) & (lj < w)
        k = np.arange(len(cells))
        p = np.zeros(len(cells))
        p[inside] = reward[k[inside], li[inside], lj[inside]]
        return p

    @staticmethod
    def _positions(
        path: LatticePath, prims: Primitives, origin: np.ndarray, cell: float
    ) -> np.ndarray:
        """Positions (K, 2) (m): nodes at cell centres, the primitives' flown arcs between."""
        nodes = origin + cell * path.cells.astype(float)  # (N + 1, 2)
        between = nodes[:-1, None] + prims.flown[path.headings[:-1], path.actions]  # (N, S, 2)
        return np.concatenate([nodes[:1], between.reshape(-1, 2)])
