"""The World: buildings and terrain in one Open3D ``RaycastingScene``.

Frames: every public method takes and returns absolute coordinates (float64,
metres) in :attr:`World.crs`. The scene stores float32 vertices relative to
:attr:`World.origin` (the centre of the data), so a UTM northing of 4.5e6 m
costs no precision.

Line-of-sight conventions (:meth:`World.blocked`):

* A segment ``a -> b`` is *blocked* when the open segment hits a triangle.
  Each segment is shortened by :data:`SEGMENT_EPS_M` at both ends before the
  Embree query, so a segment that starts or ends exactly on a roof or on the
  ground is not blocked by its own endpoint.
* Grazing: a segment that touches a roof edge or corner without entering the
  solid is undecided within float32 rounding (about 1e-4 m near the origin).
  Passing :data:`SEGMENT_EPS_M` above an edge is always clear; dipping
  :data:`SEGMENT_EPS_M` below it, through the solid, is always blocked.
* Without a DEM the ground is the plane z = 0, which is not in the scene: a
  segment between points at or above z = 0 never crosses it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from geotrack import lazy_exports

if TYPE_CHECKING:
    from geotrack.world.core import ABSOLUTE_BASE_TOLERANCE_M, World
    from geotrack.world.loading import RASTER_MARGIN_M, raster_window
    from geotrack.world.sight import SEGMENT_EPS_M

#: Public name -> module defining it, imported on first use (PEP 562): the light modules of
#: this package (:mod:`~geotrack.world.open_ground`) must not load Open3D.
_EXPORTS = {
    "ABSOLUTE_BASE_TOLERANCE_M": "geotrack.world.core",
    "RASTER_MARGIN_M": "geotrack.world.loading",
    "SEGMENT_EPS_M": "geotrack.world.sight",
    "World": "geotrack.world.core",
    "raster_window": "geotrack.world.loading",
}

__all__ = [
    "ABSOLUTE_BASE_TOLERANCE_M",
    "RASTER_MARGIN_M",
    "SEGMENT_EPS_M",
    "World",
    "raster_window",
]


__getattr__ = lazy_exports(__name__, _EXPORTS)
