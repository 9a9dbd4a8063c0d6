"""Ground-target motion for the closed-loop simulation: :class:`TargetTrack`.

Three sources of motion, all giving a :class:`TargetTrack` (piecewise-linear
position in the World CRS, metres, against time in seconds;
:func:`geotrack.closedloop.mission.target_motion` picks one):

- :func:`free_walk` — a bounded-speed random walk that never enters a building
  footprint and never leaves the map;
- :func:`road_walk` — a random route on a road network, driven at speeds up to
  ``v_tgt``, turning at junctions;
- :func:`geotrack.closedloop.trackfile.read_track` — a given track: a GeoJSON
  LineString or a GPX track, with timestamps or at a constant speed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely

from geotrack.crs import lonlat_text
from geotrack.errors import InputError

if TYPE_CHECKING:
    from geotrack.config import PlanConfig
    from geotrack.roads import RoadNetwork
    from geotrack.world import World

#: Heading diffusion of the free walk (rad per sqrt(s)).
TURN_SD = 0.35
#: Diffusion of the speed phase of the free and road walks (rad per sqrt(s)).
SPEED_SD = 0.25
#: Speeds of the random walks span ``[SPEED_MIN_FRACTION, 1] * v_max``.
SPEED_MIN_FRACTION = 0.2


@dataclass(frozen=True)
class TargetTrack:
    """Piecewise-linear motion of a ground target.

    Parameters
    ----------
    times_s : ndarray (T,)
        Strictly increasing vertex times (s), starting at 0.
    xy : ndarray (T, 2)
        Vertex positions in the World CRS (m).
    """

    times_s: np.ndarray
    xy: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        xy = np.asarray(self.xy, dtype=float)
        if t.ndim != 1 or xy.shape != (len(t), 2) or len(t) < 2:
            raise ValueError("a TargetTrack needs T >= 2 times and a (T, 2) array of positions")
        if not np.all(np.diff(t) > 0):
            raise ValueError("TargetTrack times must be strictly increasing")
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "xy", xy)

    @classmethod
    def at_speed(cls, xy: np.ndarray, speed_mps: float) -> TargetTrack:
        """A track along a polyline driven at a constant speed.

        Parameters
        ----------
        xy : ndarray (T, 2)
            Polyline vertices (m, World CRS); consecutive duplicates are dropped.
        speed_mps : float
            Speed (m/s).

        Returns
        -------
        TargetTrack
            Vertex times = distance along the polyline / speed (s).
        """
        xy = np.asarray(xy, dtype=float)
        step = np.hypot(*np.diff(xy, axis=0).T)
        keep = np.concatenate([[True], step > 0])
        xy = xy[keep]
        s = np.concatenate([[0.0], np.cumsum(step[step > 0])])
        return cls(s / float(speed_mps), xy)

    @property
    def duration_s(self) -> float:
        """Time of the last vertex (s)."""
        return float(self.times_s[-1])

    @property
    def length_m(self) -> float:
        """Length of the polyline (m)."""
        return float(np.hypot(*np.diff(self.xy, axis=0).T).sum())

    @property
    def max_speed_mps(self) -> float:
        """Highest speed over the track's segments (m/s)."""
        seg = np.hypot(*np.diff(self.xy, axis=0).T) / np.diff(self.times_s)
        return float(seg.max())

    def position(self, t: np.ndarray | float) -> np.ndarray:
        """Positions at times ``t``, linear between vertices.

        Parameters
        ----------
        t : float or ndarray (...)
            Times (s); before the start or after the end the target stands at
            the first or last vertex.

        Returns
        -------
        ndarray (..., 2)
            Positions (m, World CRS).
        """
        t = np.asarray(t, dtype=float)
        return np.stack(
            [np.interp(t, self.times_s, self.xy[:, 0]), np.interp(t, self.times_s, self.xy[:, 1])],
            axis=-1,
        )

    def velocity(self, t: np.ndarray | float) -> np.ndarray:
        """Velocities at times ``t`` (that of the segment each time falls in).

        Parameters
        ----------
        t : float or ndarray (...)
            Times (s); outside the track the velocity is zero.

        Returns
        -------
        ndarray (..., 2)
            Velocities (m/s).
        """
        t = np.asarray(t, dtype=float)
        seg_v = np.diff(self.xy, axis=0) / np.diff(self.times_s)[:, None]
        seg_v = np.vstack([np.zeros((1, 2)), seg_v, np.zeros((1, 2))])
        return seg_v[np.searchsorted(self.times_s, t, side="right")]


def open_ground_near(
    world: World,
    xy: np.ndarray,
    max_search_m: float = 1000.0,
    *,
    avoid: shapely.Geometry | None = None,
    standoff_m: float = 0.0,
) -> np.ndarray:
    """The nearest point (m) to ``xy`` on open ground: outside buildings and on the map.

    Candidates lie on a polar grid (1 m rings, 5 degrees) around ``xy``.

    Parameters
    ----------
    world : World
        The scene.
    xy : array (2,)
        Wanted position in the World CRS (m).
    max_search_m : float
        Search radius (m).
    avoid : shapely geometry, optional
        Further areas (m, World CRS; e.g. no-fly zones) the point must lie outside.
    standoff_m : float
        Smallest distance (m) from the point to any building footprint and to
        ``avoid``.

    Returns
    -------
    ndarray (2,)
        The open point (m, World CRS); ``xy`` itself when it is open.

    Raises
    ------
    InputError
        When no open ground lies within ``max_search_m``.
    """
    xy = np.asarray(xy, dtype=float)
    r, a = np.meshgrid(np.arange(0.0, max_search_m, 1.0), np.radians(np.arange(0, 360, 5)))
    cand = xy + np.column_stack([(r * np.cos(a)).ravel(), (r * np.sin(a)).ravel()])
    ok = open_ground(world, cand)
    keep_out = _keep_out(world, xy, max_search_m + standoff_m, avoid, standoff_m)
    if keep_out is not None:
        ok &= ~shapely.intersects_xy(keep_out, cand[:, 0], cand[:, 1])
    if not ok.any():
        raise InputError(
            f"no open ground within {max_search_m:.0f} m of ({xy[0]:.1f}, {xy[1]:.1f})"
        )
    return cand[np.flatnonzero(ok)[np.argmin(r.ravel()[ok])]]


def _keep_out(
    world: World,
    xy: np.ndarray,
    reach_m: float,
    avoid: shapely.Geometry | None,
    standoff_m: float,
) -> shapely.Geometry | None:
    """``avoid`` and the footprints within ``reach_m`` of ``xy``, grown by ``standoff_m``.

    None when there is nothing more to keep out than the footprints themselves.
    """
    parts = [] if avoid is None else [avoid]
    if standoff_m > 0 and len(world.buildings):
        hits = world.buildings.sindex.query(shapely.Point(*xy).buffer(reach_m))
        parts += list(world.buildings.geometry.values[hits])
    if not parts:
        return None
    zone = shapely.union_all(parts)
    return zone.buffer(standoff_m) if standoff_m > 0 else zone


def orbit_margin_m(world: World, config: PlanConfig) -> float:
    """How far (m) a generated target should keep from the map edge.

    Over a DEM the orbit must stay over the terrain (the planner refuses
    orbits that leave it), so a target closer than the orbit radius plus the
    target-region radius to the edge of the map could not be planned for.
    Without a DEM the ground is an unbounded plane and no margin is needed.

    Parameters
    ----------
    world : World
        The scene.
    config : PlanConfig
        The planner settings (``radius_m``, ``r_tgt_m``).

    Returns
    -------
    float
        ``radius_m + r_tgt_m`` (m) with a DEM, else 0.
    """
    return config.radius_m + config.r_tgt_m if world.terrain is not None else 0.0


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
    if not _on_map(world, start[None], margin_m)[0]:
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
        From :meth:`geotrack.roads.RoadNetwork.from_lines`.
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


def check_on_map(
    world: World, track: TargetTrack, source: str, times_s: np.ndarray | None = None
) -> TargetTrack:
    """``track`` itself when it stays on the map (bounds, and the DEM if any).

    Parameters
    ----------
    world : World
        The map.
    track : TargetTrack
        Track in the World CRS (m).
    source : str
        Named in the message (the file the track came from).
    times_s : ndarray, optional
        Check the positions at these times (s) instead of the vertices.

    Returns
    -------
    TargetTrack
        ``track``.

    Raises
    ------
    InputError
        When some points are off the map; the message counts them and gives
        the time (s) of the first.
    """
    times = track.times_s if times_s is None else np.asarray(times_s, dtype=float)
    on = _on_map(world, track.position(times))
    if not on.all():
        raise InputError(
            f"{source}: {int((~on).sum())} of {len(on)} track points lie outside the map "
            f"(the first at t = {times[np.argmin(on)]:.1f} s)"
        )
    return track


def check_off_buildings(world: World, track: TargetTrack, source: str) -> TargetTrack:
    """``track`` itself when no part of it lies in or on a building footprint.

    A target cannot stand inside a building, and its lines of sight from
    there would be blocked by the walls around it: a track that enters a
    footprint anywhere (a vertex, or a segment crossing one) is refused.

    Parameters
    ----------
    world : World
        The map (its footprints).
    track : TargetTrack
        Track in the World CRS (m).
    source : str
        Named in the message (the file the track came from).

    Returns
    -------
    TargetTrack
        ``track``.

    Raises
    ------
    InputError
        Giving the time (s) and the position (lon/lat) where the track first
        enters a footprint, and how many footprints it touches.
    """
    if not len(world.buildings):
        return track
    seg = np.stack([track.xy[:-1], track.xy[1:]], axis=1)  # (T-1, 2, 2)
    lines = shapely.linestrings(seg)
    hit_seg, hit_bld = world.buildings.sindex.query(lines, predicate="intersects")
    if not hit_seg.size:
        return track
    i = int(hit_seg.min())
    footprints = world.buildings.geometry.values[hit_bld[hit_seg == i]]
    entry = shapely.intersection(lines[i], footprints)  # the parts of segment i inside
    start = shapely.points(seg[i, 0])
    along = float(shapely.distance(start, entry).min())  # straight segment: distance = arc
    length = float(np.hypot(*(seg[i, 1] - seg[i, 0])))
    f = along / length if length > 0 else 0.0
    t = track.times_s[i] + f * (track.times_s[i + 1] - track.times_s[i])
    x, y = seg[i, 0] + f * (seg[i, 1] - seg[i, 0])
    lon, lat = world.to_lonlat(x, y)
    raise InputError(
        f"{source}: the target track enters a building footprint at t = {t:.1f} s "
        f"({lonlat_text(lon, lat)}); it touches {len(np.unique(hit_bld))} footprint(s) in all; "
        "a target cannot be inside a building"
    )


def _speed(phase: np.ndarray, max_speed_mps: float) -> np.ndarray:
    """Bounded speed (m/s) of the random walks from a diffusing phase (rad)."""
    mid = 0.5 * (1.0 + SPEED_MIN_FRACTION)
    return max_speed_mps * (mid + (1.0 - mid) * np.sin(phase))


def _on_map(world: World, xy: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """True where the points (N, 2) are ``margin_m`` inside the World's bounds and on its DEM."""
    xmin, ymin, xmax, ymax = np.asarray(world.bounds) + [margin_m, margin_m, -margin_m, -margin_m]
    x, y = xy[:, 0], xy[:, 1]
    return (x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax) & np.isfinite(world.ground_z(x, y))


def open_ground(world: World, xy: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """Where a ground target may be: on the map and outside every building footprint.

    Parameters
    ----------
    world : World
        The map (bounds, DEM extent, footprints).
    xy : ndarray (N, 2)
        Points (m, World CRS).
    margin_m : float
        Keep this far (m) inside the map's bounds.

    Returns
    -------
    ndarray (N,) of bool
    """
    return _on_map(world, xy, margin_m) & ~world.inside_building(xy[:, 0], xy[:, 1])


def _first_bad_step(world: World, start: np.ndarray, prop: np.ndarray, margin_m: float) -> int:
    """Index of the first proposed step (start -> prop[0] -> ...) that is not open; len if none."""
    bad = ~open_ground(world, prop, margin_m)
    if len(world.buildings):
        seg = np.stack([np.vstack([start[None], prop[:-1]]), prop], axis=1)
        hit, _ = world.buildings.sindex.query(shapely.linestrings(seg), predicate="intersects")
        bad[hit] = True
    return int(np.argmax(bad)) if bad.any() else len(prop)
