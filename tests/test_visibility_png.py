"""The visibility preview (geotrack.maps.preview): plan.png's frame, the marks, the underlay.

A hand-made 100 m x 100 m map in UTM 33N (10 m cells) with a known target
and UAVs: every mark must land where it is, in metres east and north of the
target, with the hillshade of a DEM under the map and a basemap under both.
"""

from __future__ import annotations

import numpy as np
import pytest
from affine import Affine
from conftest import DEFAULT_ORIGIN, write_box_city, write_dem
from matplotlib.collections import PathCollection
from matplotlib.image import AxesImage

from geotrack.io.basemap import Basemap
from geotrack.maps.orbits import MapOrbit
from geotrack.maps.preview import PreviewMarks, visibility_figure
from geotrack.maps.steps import MapSteps
from geotrack.orbit import Orbit
from geotrack.world import World

E0, N0 = DEFAULT_ORIGIN
TRANSFORM = Affine(10.0, 0.0, E0 - 50.0, 0.0, -10.0, N0 + 50.0)  # 10 x 10 cells of 10 m
VALUES = np.linspace(0.0, 1.0, 100).reshape(10, 10)


def images(fig) -> list[AxesImage]:
    (ax, _) = fig.axes  # the map and its colour bar
    return sorted(
        (a for a in ax.get_children() if isinstance(a, AxesImage)), key=lambda a: a.zorder
    )


def test_marks_in_metres_from_the_target_over_a_hillshade_and_a_basemap() -> None:
    target = np.array([E0 + 20.0, N0 - 10.0])
    uavs = np.array([[E0 + 40.0, N0], [E0 - 30.0, N0 + 20.0]])
    ground = np.add.outer(np.arange(10.0), np.arange(10.0))  # a slope down to the north-west
    basemap = Basemap(np.ones((5, 5, 4)), (E0 - 100, E0 + 100, N0 - 100, N0 + 100))
    marks = PreviewMarks(target, uavs, ground=ground, basemap=basemap)
    fig = visibility_figure(VALUES, TRANSFORM, orbit=((E0, N0), 40.0), marks=marks)
    ax = fig.axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("east of target (m)", "north of target (m)")
    assert ax.get_xlim() == pytest.approx((-70.0, 30.0))  # the map, shifted by the target
    assert ax.get_ylim() == pytest.approx((-40.0, 60.0))
    base, shade, vis = images(fig)
    assert base.get_extent() == pytest.approx([-120, 80, -90, 110])
    assert shade.get_extent() == vis.get_extent() == pytest.approx([-70, 30, -40, 60])
    assert vis.get_alpha() < 1.0  # the relief shows through
    points = {
        c.get_label(): c.get_offsets() for c in ax.collections if isinstance(c, PathCollection)
    }
    np.testing.assert_allclose(points["target"], [[0.0, 0.0]])
    np.testing.assert_allclose(points["UAVs"], uavs - target)
    assert "over the relief" in ax.get_title()


def test_without_marks_the_plain_map_in_crs_metres() -> None:
    fig = visibility_figure(VALUES, TRANSFORM)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "easting (m)"
    assert ax.get_xlim() == pytest.approx((E0 - 50.0, E0 + 50.0))
    (vis,) = images(fig)
    assert vis.get_alpha() in (None, 1.0)


def test_preview_marks_of_an_orbit(tmp_path) -> None:
    city = write_box_city(tmp_path, np.array([[40, -5, 60, 5, 20.0]]))
    dem = write_dem(tmp_path, lambda x, y: 100.0 + 0.1 * x, (-300, -300, 300, 300))
    world = World.from_files(city, dem)
    orbit = Orbit(np.array([E0 + 10.0, N0]), 80.0, 220.0, np.radians([0.0, 90.0]))
    steps = MapSteps.of_orbits([MapOrbit(orbit, np.array([E0, N0]))])
    marks = steps.preview_marks(world, (10, 10), TRANSFORM)
    np.testing.assert_allclose(marks.uav_xy, [[E0 + 90.0, N0], [E0 + 10.0, N0 + 80.0]])
    # the ground at the cell centres: 100 + 0.1 x, x from -45 to 45 m
    np.testing.assert_allclose(marks.ground[0], 100.0 + 0.1 * np.arange(-45.0, 50.0, 10.0))
    assert marks.basemap is None
    flat = World.from_files(city)
    assert steps.preview_marks(flat, (10, 10), TRANSFORM).ground is None
