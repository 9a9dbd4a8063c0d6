"""Separation between the orbits of a several-target plan's groups: lateral, at one altitude.

The rule is the missions' (:data:`geotrack.orbit.MIN_SEPARATION_M`, 50 m:
two UAVs at one altitude must not come closer): the UAVs of two groups *share
airspace* when their orbits come within ``separation_m`` of each other
horizontally (the smallest distance between the two loops, whatever the
UAVs' phases: orbits of different radii drift in phase) and fly less than
``separation_m`` apart in height (:func:`share_airspace`).

Groups are kept apart *laterally*, at the configured altitude (taken to be
the highest allowed, as the paper's UAVs fly at the maximum allowed
altitude): a group whose orbit shares airspace with the groups planned before
it is planned again with their loops, widened by ``separation_m`` on each
side (:func:`keep_clear_zones`), as no-fly zones, so its loop stays at least
``separation_m`` from theirs (or inside them, that far from every one).

>>> import numpy as np
>>> from geotrack.orbit import Orbit
>>> a = Orbit(np.array([0.0, 0.0]), 150.0, 100.0)
>>> round(horizontal_gap_m(a, a.replace(centre_xy=np.array([400.0, 0.0]))), 1)
100.0
>>> share_airspace(a, a.replace(centre_xy=np.array([320.0, 0.0])), 50.0)
True
>>> share_airspace(a, a.replace(centre_xy=np.array([320.0, 0.0]), altitude_m=150.0), 50.0)
False
"""

from __future__ import annotations

from collections.abc import Sequence

import shapely

from geotrack.orbit import Orbit

#: Vertices of the loops whose distance :func:`horizontal_gap_m` measures.
GAP_VERTICES = 721


def _loop(orbit: Orbit) -> shapely.LineString:
    return shapely.LineString(orbit.outline(GAP_VERTICES)[:, :2])


def horizontal_gap_m(a: Orbit, b: Orbit) -> float:
    """Smallest horizontal distance (m) between two orbits' loops (0 when they cross).

    Circles: ``d - (r_a + r_b)`` apart when outside each other,
    ``|r_a - r_b| - d`` when one encloses the other. Measured between the
    loops' outlines (:meth:`Orbit.outline`, :data:`GAP_VERTICES` vertices:
    within 1 mm of the circles' distance for radii up to 1 km), so any loop
    shape measures the same way.
    """
    return float(shapely.distance(_loop(a), _loop(b)))


def share_airspace(a: Orbit, b: Orbit, separation_m: float) -> bool:
    """Whether two orbits' UAVs could come within ``separation_m``: their loops
    closer than that horizontally and their altitudes closer than that vertically."""
    if abs(a.altitude_m - b.altitude_m) >= separation_m:
        return False
    return horizontal_gap_m(a, b) < separation_m


def conflicts(orbit: Orbit, placed: Sequence[Orbit], separation_m: float) -> list[int]:
    """Indices of the ``placed`` orbits that ``orbit`` shares airspace with."""
    return [i for i, other in enumerate(placed) if share_airspace(orbit, other, separation_m)]


def keep_clear_zones(orbits: Sequence[Orbit], separation_m: float) -> tuple[shapely.Geometry, ...]:
    """No-fly zones that keep another loop at least ``separation_m`` from each of ``orbits``.

    Each loop widened by ``separation_m`` on both sides: a band (an annulus
    for a circle). A loop that does not cross the band is at least
    ``separation_m`` from the loop, outside it or inside it.

    >>> import numpy as np
    >>> (band,) = keep_clear_zones([Orbit(np.array([0.0, 0.0]), 150.0, 100.0)], 50.0)
    >>> bool(band.contains(shapely.Point(190.0, 0.0))), bool(band.contains(shapely.Point(0.0, 0.0)))
    (True, False)
    """
    return tuple(_loop(o).buffer(separation_m, quad_segs=16) for o in orbits)
