"""Library messages in the command line's words: parameter names become option names.

The library names its parameters (``n_scenarios``, ``resume``) and lists the
ones a message names in :attr:`geotrack.errors.InputError.params`; here they
become the options a user types (``--scenarios``, ``--resume``), through the
one table :data:`FLAGS`.
"""

from __future__ import annotations

import re

#: Library parameter -> the option that sets it.
FLAGS: dict[str, str] = {
    "airspeed_mps": "--airspeed",
    "area": "--area",
    "altitude_m": "--altitude",
    "altitude_range_m": "--altitude-range",
    "altitude_step_m": "--altitude-step",
    "basemap": "--basemap",
    "bbox": "--bbox",
    "buildings": "--buildings",
    "centre": "--centre",
    "chunk_size": "--chunk",
    "clearance_m": "--clearance",
    "climb_rate_mps": "--climb-rate",
    "config": "--set",
    "coverage": "--coverage",
    "crs": "--crs",
    "default_height": "--default-height",
    "dem": "--dem",
    "dem_crs": "--dem-crs",
    "dt_s": "--dt",
    "duration_s": "--duration",
    "firmware": "--firmware",
    "home_lonlat": "--home",
    "los": "--los",
    "max_elevation_deg": "--max-elevation",
    "max_half_length_m": "--max-half-length",
    "max_range_m": "--max-range",
    "min_elevation_deg": "--min-elevation",
    "methods": "--methods",
    "min_separation_deg": "--min-separation",
    "min_turn_radius_m": "--turn-radius",
    "n_ground": "--n-ground",
    "n_scenarios": "--scenarios",
    "n_targets": "--n-targets",
    "n_theta": "--n-theta",
    "n_uavs": "--uavs",
    "n_workers": "--workers",
    "no_fly": "--no-fly",
    "off_road": "--off-road",
    "out_dir": "--out",
    "phases_deg": "--phases",
    "plan": "--plan",
    "radius_m": "--radius",
    "radius_range_m": "--radius-range",
    "raster_resolution": "--raster-resolution",
    "resolution_m": "--resolution",
    "resume": "--resume",
    "road_tolerance_m": "--road-tolerance",
    "roads": "--roads",
    "scheduler": "--scheduler",
    "seed": "--seed",
    "shape": "--shape",
    "storey_height": "--storey-height",
    "turn_radius_m": "--turn-radius",
    "t_opt_s": "--t-opt",
    "objective": "--objective",
    "target": "--target",
    "targets": "--target/--targets",
    "target_height_m": "--target-height",
    "target_speed_mps": "--target-speed",
    "target_track": "--target-track",
    "terrain": "--terrain",
    "unknown": "--unknown",
    "wind_xy": "--wind",
}
# a parameter name standing alone: not part of a word, a path, a file name or a quoted value
_EDGE_BEFORE = r"(?<![\w/\\.'\"-])"
_EDGE_AFTER = r"(?![\w/\\'\"-]|\.\w)"


def cli_message(exc: Exception) -> str:
    """``str(exc)`` with each parameter of ``exc.params`` replaced by its option.

    Parameters
    ----------
    exc : Exception
        The error raised by the library (an :class:`~geotrack.errors.InputError`),
        or the warning it issued (a :class:`~geotrack.errors.GeotrackWarning`).

    Returns
    -------
    str
        The message, e.g. ``"--scenarios must be >= 1, got 0"`` for the
        library's ``"n_scenarios must be >= 1, got 0"``; parameters without an
        entry in :data:`FLAGS` stay as they are.
    """
    text = str(exc)
    for name in getattr(exc, "params", ()):
        if name in FLAGS:
            pattern = _EDGE_BEFORE + re.escape(name) + _EDGE_AFTER
            text = re.sub(pattern, FLAGS[name].replace("\\", r"\\"), text)
    return text
