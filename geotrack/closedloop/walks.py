"""Ground-target motion for the closed-loop simulation: random walks on the map.

Three sources of motion, all giving a :class:`~geotrack.io.tracks.TargetTrack` (piecewise-linear
position in the World CRS, metres, against time in seconds;
:func:`geotrack.closedloop.setup.target_motion` picks one):

- :func:`free_walk` — a bounded-speed random walk that never enters a building
  footprint and never leaves the map;
- :func:`road_walk` — a random route on a road network, driven at speeds up to
  ``v_tgt``, turning at junctions;
- :func:`geotrack.io.tracks.read_track` — a given track: a GeoJSON
  LineString or a GPX track, with timestamps or at a constant speed.

Where a target may be (open ground) is :mod:`geotrack.world.open_ground`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import shapely

from geotrack.crs import lonlat_text
from geotrack.errors import InputError
from geotrack.io.tracks import TargetTrack
from geotrack.world.open_ground import on_map, open_ground

if TYPE_CHECKING:
    from geotrack.io.roads import RoadNetwork
    from geotrack.world import World

#: Heading diffusion of the free walk (rad per sqrt(s)).
TURN_SD = 0.35
#: Diffusion of the speed phase of the free and road walks (rad per sqrt(s)).
SPEED_SD = 0.25
#: Speeds of the random walks span ``[SPEED_MIN_FRACTION, 1] * v_max``.
SPEED_MIN_FRACTION = 0.2


def free_walk(
    world: World,
    start_xy: np.ndarray,
    duration_s: float,
    max_speed_mps: float,
    rng: np.random.Generator,
    *,
    dt_s: float = 0.5,
    chunk: int = 64,
    max_turns: int = 200,
    margin_m: float = 0.0,
) -> TargetTrack:
    """A bounded-speed random walk that never enters a building nor leaves the map.

    The heading diffuses (:data:`TURN_SD` rad/sqrt(s)); the speed follows
    ``v_max * (0.6 + 0.4 sin(phi))`` with a diffusing phase ``phi`` so it stays in
    ``[0.2, 1] * v_max``. Steps of ``dt_s`` are proposed in vectorised chunks;
    the first step whose segment touches a footprint or leaves the map (bounds,
    or outside the DEM) is rejected and the walker turns away by a random angle
    in ``[pi/2, 3pi/2]`` (a reflection off the obstacle) before going on.

    Parameters
    ----------
    world : World
        The scene (uses ``world.buildings``, ``world.bounds``, ``world.ground_z``).
    start_xy : array (2,)
        Start on open ground (m, World CRS).
    duration_s : float
        Length of the track (s).
    max_speed_mps : float
        Speed bound ``v_tgt`` (m/s).
    rng : numpy.random.Generator
        Source of randomness (the track is a function of its state).
    dt_s : float
        Step (s).
    chunk : int
        Steps proposed at once.
    max_turns : int
        Consecutive rejected first steps after which the start is declared enclosed.
    margin_m : float
        The walk keeps this far (m) inside the map's bounds, e.g. an orbit
        radius plus the target-region radius, so that an orbit around the
        target still fits over the DEM.

    Returns
    -------
    TargetTrack
        Vertices every ``dt_s`` (s) from ``start_xy``, ``ceil(duration_s / dt_s)``
        steps (m, World CRS).

    Raises
    ------
    InputError
        When the start is inside a building, off the map, or enclosed.
    """
    start = np.asarray(start_xy, dtype=float)
    where = lonlat_text(*world.to_lonlat(start[0], start[1]))
    if not open_ground(world, start[None])[0]:
        raise InputError(f"target start {where} is inside a building or off the map")
    if not on_map(world, start[None], margin_m)[0]:
        raise InputError(f"target start {where} is within {margin_m:.0f} m of the map edge")
    n_steps = int(np.ceil(duration_s / dt_s))
    pts, cur = [start[None]], start
    done, psi, phi, failures = 0, rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi), 0
    while done < n_steps:
        k = min(chunk, n_steps - done)
        psis = psi + np.cumsum(rng.normal(0.0, TURN_SD * np.sqrt(dt_s), k))
        phis = phi + np.cumsum(rng.normal(0.0, SPEED_SD * np.sqrt(dt_s), k))
        step = _speed(phis, max_speed_mps) * dt_s
        prop = cur + np.cumsum(np.column_stack([np.cos(psis), np.sin(psis)]) * step[:, None], 0)
        bad = _first_bad_step(world, cur, prop, margin_m)
        done += bad
        if bad:
            pts.append(prop[:bad])
            cur, psi, phi, failures = prop[bad - 1], psis[bad - 1], phis[bad - 1], 0
        if bad < k:
            failures += 1
            if failures > max_turns:
                raise InputError(f"target start {where} is enclosed by buildings")
            psi = psis[bad] + rng.uniform(0.5 * np.pi, 1.5 * np.pi)
    xy = np.vstack(pts)
    return TargetTrack(np.arange(len(xy)) * dt_s, xy)


def road_walk(
    network: RoadNetwork,
    start_xy: np.ndarray,
    duration_s: float,
    max_speed_mps: float,
    rng: np.random.Generator,
    *,
    dt_s: float = 0.5,
) -> TargetTrack:
    """A random route on a road network driven at speeds up to ``max_speed_mps``.

    The route comes from ``network.random_route`` (which turns at junctions); the
    speed follows the same bounded process as :func:`free_walk`. The track keeps
    every route vertex (timed by inverting the distance driven) and the ``dt_s``
    grid, so corners are not cut.

    Parameters
    ----------
    network : RoadNetwork
        From :meth:`geotrack.io.roads.RoadNetwork.from_lines`.
    start_xy : array (2,)
        Wanted start (m); the route starts on the road nearest to it.
    duration_s, max_speed_mps, rng, dt_s
        As in :func:`free_walk` (s, m/s, generator, s).

    Returns
    -------
    TargetTrack
        On the roads (m, World CRS), lasting ``ceil(duration_s / dt_s) * dt_s``
        seconds.
    """
    n_steps = int(np.ceil(duration_s / dt_s))
    t_grid = np.arange(n_steps + 1) * dt_s
    phis = rng.uniform(0, 2 * np.pi) + np.cumsum(rng.normal(0.0, SPEED_SD * np.sqrt(dt_s), n_steps))
    s_grid = np.concatenate([[0.0], np.cumsum(_speed(phis, max_speed_mps) * dt_s)])
    route = network.random_route(np.asarray(start_xy, float), s_grid[-1], rng)
    s_route = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
    s_vert = s_route[s_route < s_grid[-1]]
    t_all = np.concatenate([t_grid, np.interp(s_vert, s_grid, t_grid)])
    s_all = np.concatenate([s_grid, s_vert])
    order = np.argsort(t_all, kind="stable")
    t_all, s_all = t_all[order], s_all[order]
    keep = np.concatenate([[True], np.diff(t_all) > 1e-9])
    t_all, s_all = t_all[keep], np.minimum(s_all[keep], s_route[-1])
    xy = np.column_stack(
        [np.interp(s_all, s_route, route[:, 0]), np.interp(s_all, s_route, route[:, 1])]
    )
    return TargetTrack(t_all, xy)


def _speed(phase: np.ndarray, max_speed_mps: float) -> np.ndarray:
    """Bounded speed (m/s) of the random walks from a diffusing phase (rad)."""
    mid = 0.5 * (1.0 + SPEED_MIN_FRACTION)
    return max_speed_mps * (mid + (1.0 - mid) * np.sin(phase))


def _first_bad_step(world: World, start: np.ndarray, prop: np.ndarray, margin_m: float) -> int:
    """Index of the first proposed step (start -> prop[0] -> ...) that is not open; len if none."""
    bad = ~open_ground(world, prop, margin_m)
    if len(world.buildings):
        seg = np.stack([np.vstack([start[None], prop[:-1]]), prop], axis=1)
        hit, _ = world.buildings.sindex.query(shapely.linestrings(seg), predicate="intersects")
        bad[hit] = True
    return int(np.argmax(bad)) if bad.any() else len(prop)
