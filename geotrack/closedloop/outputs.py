"""The files of a simulation: ``metrics.json``, ``tracks.geojson`` (the tracks flown and the
references planned), the figures."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop.metrics import Simulation
from geotrack.closedloop.plots import plot_comparison, save_animation
from geotrack.closedloop.references import LoopPath, Reference
from geotrack.orbit import Orbit
from geotrack.outputs import Inputs, OutputFolder, with_world_sources, write_output_set
from geotrack.outputs.atomic import write_json

if TYPE_CHECKING:
    from geotrack.world import World

METRICS_JSON = "metrics.json"
TRACKS_GEOJSON = "tracks.geojson"
COMPARISON_PNG = "comparison.png"
ANIMATION_GIF = "animation.gif"


#: Vertices of an orbit's outline in ``tracks.geojson``.
ORBIT_VERTICES = 72


def tracks_geojson(sim: Simulation, world: World) -> dict:
    """GeoJSON FeatureCollection (EPSG:4326): every vehicle's track and every plan, per strategy.

    Parameters
    ----------
    sim : Simulation
        The simulated missions.
    world : World
        Gives the lon/lat conversion.

    Returns
    -------
    dict
        3-D LineStrings, lon/lat in degrees (8 decimals), z = altitude AMSL
        (m, 2 decimals). The flown tracks: one per strategy and vehicle
        (``target``, ``uav0``, ...), with properties ``strategy``, ``vehicle``
        and ``times_s`` (one time in seconds per vertex). Then what each
        replan chose (:func:`reference_features`): ``vehicle`` ``"planned"``
        for an orbit, ``"planned-uav<i>"`` for each UAV's part of a flight path.
        ``inputs``: the map it was flown over
        (:meth:`~geotrack.world.source.WorldSource.inputs_document`), when the
        World was built from files.
    """
    feats = []
    for name, run in sim.runs.items():
        paths = {"target": run.target_xyz}
        paths.update({f"uav{i}": run.uav_xyz[:, i] for i in range(run.uav_xyz.shape[1])})
        times = [round(float(t), 3) for t in run.times_s]
        for vehicle, xyz in paths.items():
            feats.append(
                _line(world, xyz, {"strategy": name, "vehicle": vehicle, "times_s": times})
            )
        feats += reference_features(name, run.replan_times_s, run.references, world)
    doc: dict = {"type": "FeatureCollection", "features": feats}
    if world.source is not None:
        doc["inputs"] = world.source.inputs_document()
    return doc


def reference_features(
    strategy: str, replan_times_s: np.ndarray, references: list[Reference], world: World
) -> list[dict]:
    """GeoJSON Features (EPSG:4326) of what each replan of one strategy chose.

    Parameters
    ----------
    strategy : str
        The strategy (property ``strategy``).
    replan_times_s : ndarray (k,)
        Time of each replan (s).
    references : list of Reference
        What each replan chose.
    world : World
        Gives the lon/lat conversion.

    Returns
    -------
    list of dict
        An orbit: its closed outline (:data:`ORBIT_VERTICES` vertices) at its
        altitude, with ``vehicle`` ``"planned"``, ``kind`` ``"orbit"``,
        ``replan_t_s``, ``centre_lonlat``, ``radius_m``, ``altitude_m``,
        ``phases_deg`` and ``direction``. A flight path: one LineString per
        UAV ``i`` through its planned positions, ``vehicle``
        ``"planned-uav<i>"``, ``kind`` ``"path"``, ``replan_t_s`` and
        ``times_s`` (a loiter shape's :class:`LoopPath` also ``shape``:
        :meth:`~geotrack.planner.shapes.Loop.shape_fields`); a path a later replan
        returns again is written once.
    """
    feats: list[dict] = []
    previous: Reference | None = None
    for t, ref in zip(replan_times_s, references, strict=True):
        base = {"strategy": strategy, "replan_t_s": round(float(t), 3)}
        if isinstance(ref, Orbit):
            lon, lat = world.to_lonlat(*ref.centre_xy)
            props = {
                **base,
                "vehicle": "planned",
                "kind": "orbit",
                "centre_lonlat": [round(float(lon), 8), round(float(lat), 8)],
                "radius_m": ref.radius_m,
                "altitude_m": ref.altitude_m,
                "phases_deg": [round(float(p), 6) for p in np.degrees(ref.phases_rad)],
                "direction": ref.direction,
            }
            feats.append(_line(world, ref.outline(ORBIT_VERTICES), props))
        elif ref is not previous:
            times = [round(float(x), 3) for x in ref.times_s]
            if isinstance(ref, LoopPath):
                base["shape"] = ref.loop.shape_fields()
            for i in range(ref.n_uavs):
                props = {**base, "vehicle": f"planned-uav{i}", "kind": "path", "times_s": times}
                feats.append(_line(world, ref.xyz[:, i], props))
        previous = ref
    return feats


def _line(world: World, xyz: np.ndarray, properties: dict) -> dict:
    """A 3-D LineString Feature of positions ``xyz`` (m, World CRS) in lon/lat."""
    lon, lat = world.to_lonlat(xyz[:, 0], xyz[:, 1])
    coords = np.column_stack([np.round(lon, 8), np.round(lat, 8), np.round(xyz[:, 2], 2)])
    return {
        "type": "Feature",
        "geometry": {"type": "LineString", "coordinates": coords.tolist()},
        "properties": properties,
    }


def write_outputs(
    sim: Simulation,
    world: World,
    out_dir: str | os.PathLike | OutputFolder,
    *,
    animation: bool = False,
    inputs: Inputs | None = None,
    progress: Callable[[int, int], object] | None = None,
) -> dict[str, Path]:
    """Write ``metrics.json``, ``tracks.geojson``, ``comparison.png`` (and the GIF).

    The set replaces the folder's content as a whole, with a
    ``manifest.json`` (:class:`geotrack.outputs.OutputFolder`): on an error
    the folder is left as it was.

    Parameters
    ----------
    sim : Simulation
        The simulated missions.
    world : World
        Their map.
    out_dir : path-like or OutputFolder
        Output folder (created when missing), or one already entered.
    animation : bool
        Also write ``animation.gif`` (:func:`~geotrack.closedloop.plots.save_animation`).
    inputs : mapping of parameter name to path, optional
        Input files that no output may replace (for a new ``OutputFolder``);
        the files the World was read from are protected in any case.
    progress : callable, optional
        Called as ``progress(frame_index, n_frames)`` as the GIF's frames are drawn.

    Returns
    -------
    dict of str to Path
        ``{"metrics", "tracks", "plot"[, "animation"]}`` to the files written.
    """
    writers = {
        "metrics": (METRICS_JSON, lambda p: write_json(p, sim.metrics())),
        "tracks": (TRACKS_GEOJSON, lambda p: write_json(p, tracks_geojson(sim, world))),
        "plot": (COMPARISON_PNG, lambda p: plot_comparison(sim, world).savefig(p, dpi=120)),
    }
    if animation:
        writers["animation"] = (
            ANIMATION_GIF,
            lambda p: save_animation(sim, world, p, progress=progress),
        )
    return write_output_set(out_dir, writers, inputs=with_world_sources(inputs, world))
