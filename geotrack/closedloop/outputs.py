"""The files of a simulation: ``metrics.json``, ``tracks.geojson``, the figures."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from geotrack.closedloop.metrics import Simulation
from geotrack.closedloop.plots import plot_comparison, save_animation
from geotrack.outputs import Inputs, OutputFolder, with_world_sources, write_output_set
from geotrack.outputs.atomic import write_json

if TYPE_CHECKING:
    from geotrack.world import World

METRICS_JSON = "metrics.json"
TRACKS_GEOJSON = "tracks.geojson"
COMPARISON_PNG = "comparison.png"
ANIMATION_GIF = "animation.gif"


def tracks_geojson(sim: Simulation, world: World) -> dict:
    """GeoJSON FeatureCollection (EPSG:4326) of every vehicle's track per strategy.

    Parameters
    ----------
    sim : Simulation
        The simulated missions.
    world : World
        Gives the lon/lat conversion.

    Returns
    -------
    dict
        One LineString per strategy and vehicle (``target``, ``uav0``, ...):
        lon/lat in degrees (8 decimals), z = altitude AMSL (m, 2 decimals),
        with properties ``strategy``, ``vehicle`` and ``times_s`` (one time in
        seconds per vertex); ``inputs``: the map it was flown
        over (:meth:`~geotrack.world.source.WorldSource.inputs_document`), when the
        World was built from files.
    """
    feats = []
    for name, run in sim.runs.items():
        paths = {"target": run.target_xyz}
        paths.update({f"uav{i}": run.uav_xyz[:, i] for i in range(run.uav_xyz.shape[1])})
        times = [round(float(t), 3) for t in run.times_s]
        for vehicle, xyz in paths.items():
            lon, lat = world.to_lonlat(xyz[:, 0], xyz[:, 1])
            coords = np.column_stack([np.round(lon, 8), np.round(lat, 8), np.round(xyz[:, 2], 2)])
            feats.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "LineString", "coordinates": coords.tolist()},
                    "properties": {"strategy": name, "vehicle": vehicle, "times_s": times},
                }
            )
    doc: dict = {"type": "FeatureCollection", "features": feats}
    if world.source is not None:
        doc["inputs"] = world.source.inputs_document()
    return doc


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
