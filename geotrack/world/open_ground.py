"""Where a ground target may be: open ground (on the map, in its coverage, off buildings).

- :func:`open_ground`: which points are open; :func:`on_map`: which lie on the
  map (its bounds and DEM);
- :func:`open_ground_near`: the open point nearest a wanted one (target
  starts, the missions' home);
- :func:`orbit_margin_m`: how far a generated target keeps from the map edge;
- :func:`check_on_map`, :func:`check_off_buildings`: a given track refused
  where it leaves the map or enters a building footprint.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import shapely

from geotrack.crs import lonlat_text
from geotrack.errors import InputError

if TYPE_CHECKING:
    from geotrack.config import PlanConfig
    from geotrack.io.tracks import TargetTrack
    from geotrack.world import World


#: Outer radii (m) of the bands of rings :func:`open_ground_near` tests in turn.
SEARCH_BANDS_M = (50.0, 200.0)


def open_ground_near(
    world: World,
    xy: np.ndarray,
    max_search_m: float = 1000.0,
    *,
    avoid: shapely.Geometry | None = None,
    standoff_m: float = 0.0,
    in_coverage: bool = True,
) -> np.ndarray:
    """The nearest point (m) to ``xy`` on open ground: outside buildings and on the map.

    Candidates lie on a polar grid (1 m rings, 5 degrees) around ``xy``, tested band by
    band of rings (:data:`SEARCH_BANDS_M`) until one holds an open point.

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
    in_coverage : bool
        The point must also lie in ``world.coverage`` (where the map is known;
        False when the space beyond it is taken to be empty, ``unknown="open"``).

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
    keep_out = _keep_out(world, xy, max_search_m + standoff_m, avoid, standoff_m)
    rings = np.arange(0.0, max_search_m, 1.0)
    # the rings in growing bands, nearest first: the first band with an open point holds the
    # nearest one (every nearer candidate was in it or an earlier band)
    for band in np.split(rings, np.searchsorted(rings, SEARCH_BANDS_M)):
        if not len(band):
            continue
        r, a = np.meshgrid(band, np.radians(np.arange(0, 360, 5)))
        cand = xy + np.column_stack([(r * np.cos(a)).ravel(), (r * np.sin(a)).ravel()])
        ok = open_ground(world, cand, in_coverage=in_coverage)
        if keep_out is not None:
            ok &= ~shapely.intersects_xy(keep_out, cand[:, 0], cand[:, 1])
        if ok.any():
            return cand[np.flatnonzero(ok)[np.argmin(r.ravel()[ok])]]
    raise InputError(f"no open ground within {max_search_m:.0f} m of ({xy[0]:.1f}, {xy[1]:.1f})")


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
    on = on_map(world, track.position(times))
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
        ``track``, unchanged.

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


def on_map(world: World, xy: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """True where the points (N, 2) are ``margin_m`` inside the World's bounds and on its DEM."""
    xmin, ymin, xmax, ymax = np.asarray(world.bounds) + [margin_m, margin_m, -margin_m, -margin_m]
    x, y = xy[:, 0], xy[:, 1]
    return (x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax) & np.isfinite(world.ground_z(x, y))


def open_ground(
    world: World, xy: np.ndarray, margin_m: float = 0.0, *, in_coverage: bool = True
) -> np.ndarray:
    """Where a ground target may be: on the map, in its coverage and outside every footprint.

    Parameters
    ----------
    world : World
        The map (bounds, DEM extent, coverage, footprints).
    xy : ndarray (N, 2)
        Points (m, World CRS).
    margin_m : float
        Keep this far (m) inside the map's bounds.
    in_coverage : bool
        Also inside ``world.coverage`` (generated and predicted motion stays
        where the map is known); False: anywhere on the map (the space beyond
        the coverage taken to be empty).

    Returns
    -------
    ndarray (N,) of bool
    """
    x, y = xy[:, 0], xy[:, 1]
    ok = on_map(world, xy, margin_m) & ~world.inside_building(x, y)
    return ok & world.covered(x, y) if in_coverage else ok
