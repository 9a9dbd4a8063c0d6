"""Outputs of a plan: plan.json, missions (QGC .plan, .waypoints), GeoJSON, KML, figures, meshes.

:func:`write_outputs` is imported on first use (PEP 562): it loads Open3D, which the
light modules of this package (:mod:`~geotrack.export.missions` options for ``--help``)
must not.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from geotrack import lazy_exports

if TYPE_CHECKING:
    from geotrack.export.plan_outputs import write_outputs

__all__ = ["write_outputs"]


#: :func:`write_outputs`, imported from :mod:`~geotrack.export.plan_outputs` on first use.
__getattr__ = lazy_exports(__name__, {"write_outputs": "geotrack.export.plan_outputs"})
