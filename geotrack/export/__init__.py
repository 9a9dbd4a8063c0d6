"""Outputs of a plan: plan.json, missions (QGC .plan, .waypoints), GeoJSON, KML, figures, meshes.

:func:`write_outputs` is imported on first use (PEP 562): it loads Open3D, which the
light modules of this package (:mod:`~geotrack.export.missions` options for ``--help``)
must not.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from geotrack.export.plan_outputs import write_outputs

__all__ = ["write_outputs"]


def __getattr__(name: str) -> object:
    """:func:`write_outputs`, imported from :mod:`~geotrack.export.plan_outputs` on first use."""
    if name != "write_outputs":
        raise AttributeError(f"module 'geotrack.export' has no attribute {name!r}")
    value = import_module("geotrack.export.plan_outputs").write_outputs
    globals()[name] = value
    return value
