"""Library messages in the command line's words: parameter names become option names.

The library names its parameters (``n_scenarios``, ``resume``) and lists the
ones a message names in :attr:`geotrack.errors.InputError.params`; here they
become the options a user types (``--scenarios``, ``--resume``), through the
one table :data:`FLAGS`.
"""

from __future__ import annotations

import re

from geotrack.errors import InputError

#: Library parameter -> the option that sets it.
FLAGS: dict[str, str] = {
    "altitude_step_m": "--altitude-step",
    "basemap": "--basemap",
    "bbox": "--bbox",
    "buildings": "--buildings",
    "centre": "--centre",
    "config": "--set",
    "dem": "--dem",
    "firmware": "--firmware",
    "home_lonlat": "--home",
    "los": "--los",
    "max_range_m": "--max-range",
    "methods": "--methods",
    "n_scenarios": "--scenarios",
    "n_theta": "--n-theta",
    "n_uavs": "--uavs",
    "n_workers": "--workers",
    "no_fly": "--no-fly",
    "off_road": "--off-road",
    "out_dir": "--out",
    "phases_deg": "--phases",
    "plan": "--plan",
    "resume": "--resume",
    "road_tolerance_m": "--road-tolerance",
    "roads": "--roads",
    "scheduler": "--scheduler",
    "seed": "--seed",
    "target": "--target",
    "target_height_m": "--target-height",
    "target_track": "--target-track",
    "terrain": "--terrain",
}
# a parameter name standing alone: not part of a word, a path, a file name or a quoted value
_EDGE_BEFORE = r"(?<![\w/\\.'\"-])"
_EDGE_AFTER = r"(?![\w/\\'\"-]|\.\w)"


def cli_message(exc: InputError) -> str:
    """``str(exc)`` with each parameter of ``exc.params`` replaced by its option.

    Parameters
    ----------
    exc : InputError
        The error raised by the library.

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
