"""geotrack: plan UAV orbits that keep a moving ground target in line of sight.

Kim & Kim's method (eq. 11-23) with exact Embree line of sight over real
GIS cities and terrain::

    import geotrack
    world = geotrack.World.from_files("buildings.geojson")
    p = geotrack.plan(world, world.to_local(-73.99, 40.735), geotrack.PlanConfig(n_uavs=2))

The names below are imported on first use (PEP 562), so that importing a
light module such as :mod:`geotrack.errors` (the CLI's ``--help``) does not
load Open3D.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from importlib import import_module
from typing import TYPE_CHECKING

#: Public name -> module defining it.
_EXPORTS = {
    "GeotrackError": "geotrack.errors",
    "InfeasibleError": "geotrack.errors",
    "InputError": "geotrack.errors",
    "Orbit": "geotrack.orbit",
    "Plan": "geotrack.planner.result",
    "PlanConfig": "geotrack.config",
    "Sensor": "geotrack.sensor",
    "World": "geotrack.world",
    "plan": "geotrack.planner",
}

__all__ = [
    "GeotrackError",
    "InfeasibleError",
    "InputError",
    "Orbit",
    "Plan",
    "PlanConfig",
    "Sensor",
    "World",
    "plan",
]

if TYPE_CHECKING:
    from geotrack.config import PlanConfig
    from geotrack.errors import GeotrackError, InfeasibleError, InputError
    from geotrack.orbit import Orbit
    from geotrack.planner import plan
    from geotrack.planner.result import Plan
    from geotrack.sensor import Sensor
    from geotrack.world import World


def lazy_exports(package: str, exports: Mapping[str, str]) -> Callable[[str], object]:
    """The module ``__getattr__`` (PEP 562) of ``package``: each name of ``exports``
    imported from its module on first use, then kept in the package's namespace.

    Parameters
    ----------
    package : str
        The package's ``__name__`` (already in :data:`sys.modules`, as it is while its
        ``__init__`` runs).
    exports : mapping of str to str
        Public name -> module defining it.

    Returns
    -------
    callable
        ``__getattr__(name)``: the value, or AttributeError for a name not in ``exports``.

    Examples
    --------
    >>> getattr_ = lazy_exports("geotrack", {"Sensor": "geotrack.sensor"})
    >>> getattr_("Sensor").__name__
    'Sensor'
    >>> getattr_("nothing")
    Traceback (most recent call last):
    ...
    AttributeError: module 'geotrack' has no attribute 'nothing'
    """
    namespace = sys.modules[package].__dict__

    def __getattr__(name: str) -> object:
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(exports[name]), name)
        namespace[name] = value
        return value

    return __getattr__


__getattr__ = lazy_exports(__name__, _EXPORTS)


def __dir__() -> list[str]:
    """Module attributes, the lazily imported public names included."""
    return sorted({*globals(), *__all__})
