"""Footprint extrusion: closed, outward-oriented prisms with open courtyards."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely import Polygon, box

from geotrack.world.extrusion import extrude_footprints

SQUARE_WITH_COURTYARD = Polygon(
    [(0, 0), (30, 0), (30, 30), (0, 30)], [[(10, 10), (10, 20), (20, 20), (20, 10)]]
)
L_SHAPE_CW = Polygon([(0, 0), (0, 20), (10, 20), (10, 10), (20, 10), (20, 0)])  # clockwise


def signed_volume(v: np.ndarray, t: np.ndarray) -> float:
    """Divergence theorem: positive for a closed mesh with outward normals."""
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def assert_closed_and_oriented(v: np.ndarray, t: np.ndarray) -> None:
    """Every directed edge (by exact end coordinates) appears once and its reverse once.

    That is a closed 2-manifold with consistent orientation; caps do not share
    vertex indices with walls, so edges are compared by coordinates. Zero-length
    edges of degenerate triangles are ignored.
    """
    p = v[t]  # (T, 3, 3)
    fwd = np.concatenate([p[:, [0, 1]], p[:, [1, 2]], p[:, [2, 0]]]).reshape(-1, 6)
    fwd = fwd[(fwd[:, :3] != fwd[:, 3:]).any(axis=1)]
    _, counts = np.unique(fwd, axis=0, return_counts=True)
    assert (counts == 1).all()
    rev = np.hstack([fwd[:, 3:], fwd[:, :3]])
    _, counts = np.unique(np.vstack([fwd, rev]), axis=0, return_counts=True)
    assert (counts == 2).all()


def test_box_volume_and_orientation():
    v, t = extrude_footprints([box(0, 0, 4, 5)], [2.0], [5.0], origin=(0, 0, 0))
    assert t.dtype == np.int32 and v.dtype == np.float64
    assert signed_volume(v, t) == pytest.approx(4 * 5 * 3)
    assert v[:, 2].min() == 2.0 and v[:, 2].max() == 5.0


@pytest.mark.parametrize(
    ("poly", "area"),
    [(SQUARE_WITH_COURTYARD, 900 - 100), (L_SHAPE_CW, 300), (box(0, 0, 1, 1), 1)],
)
def test_closed_and_consistently_oriented(poly, area):
    v, t = extrude_footprints([poly], [1.0], [8.0], origin=(0, 0, 0))
    assert signed_volume(v, t) == pytest.approx(area * 7.0)
    assert_closed_and_oriented(v, t)


def test_courtyard_is_open_and_caps_cover_the_footprint():
    v, t = extrude_footprints([SQUARE_WITH_COURTYARD], [0.0], [20.0], origin=(0, 0, 0))
    tri = v[t]
    flat = np.ptp(tri[:, :, 2], axis=1) == 0
    roof = tri[flat & (tri[:, 0, 2] == 20.0)]
    e1, e2 = roof[:, 1] - roof[:, 0], roof[:, 2] - roof[:, 0]
    normal_z = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    assert (normal_z > 0).all()  # roof faces up
    assert normal_z.sum() / 2 == pytest.approx(800.0)
    centroids = roof.mean(axis=1)
    assert not shapely.contains_xy(box(10, 10, 20, 20), centroids[:, 0], centroids[:, 1]).any()


def test_origin_is_subtracted_and_buildings_are_vectorised():
    polys = [box(500000, 4500000, 500010, 4500010), SQUARE_WITH_COURTYARD]
    origin = np.array([500000.0, 4500000.0, 100.0])
    v, t = extrude_footprints(polys, [100.0, 100.0], [110.0, 130.0], origin)
    assert v[:, 0].min() == pytest.approx(-500000.0)
    tri = v[t]
    first = tri[(tri[:, :, 0] >= 0).all(axis=1) & (tri[:, :, 1] >= 0).all(axis=1)]
    assert first[:, :, :2].max() == 10.0 and first[:, :, 2].max() == 10.0
    assert signed_volume(v, t) == pytest.approx(100 * 10 + 800 * 30)


def test_empty_input():
    v, t = extrude_footprints([], [], [], origin=(0, 0, 0))
    assert v.shape == (0, 3) and t.shape == (0, 3)


def roof_area_per_building(polys, top):
    """Sum of the up-facing roof triangle areas (m²) attributed back to each footprint."""
    v, t = extrude_footprints(polys, np.zeros(len(polys)), top, origin=(0, 0, 0))
    tri = v[t]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    up = (np.ptp(tri[:, :, 2], axis=1) == 0) & (tri[:, 0, 2] > 0)
    area2 = (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])[up]
    assert (area2 >= 0).all()  # every roof triangle faces up
    # Roof heights are distinct per building, which maps triangles back.
    owner = np.searchsorted(top, tri[up, 0, 2])
    return np.bincount(owner, weights=area2 / 2, minlength=len(polys))


@pytest.mark.shared_data
@pytest.mark.parametrize(
    "name",
    ["nyc_union_square.geojson", "berlin_prenzlauer_berg.geojson", "finland_small_town.osm.pbf"],
)
def test_caps_cover_real_footprints_exactly(shared_data, name):
    from geotrack.io.vector import read_buildings

    gdf = read_buildings(shared_data / name)
    polys = gdf.geometry.values
    top = 1.0 + np.arange(len(polys)) * 1e-3  # distinct, sorted
    np.testing.assert_allclose(roof_area_per_building(polys, top), shapely.area(polys), rtol=1e-9)
    # Roofs, floors and walls meet exactly: closed, consistently oriented solids.
    # Each building on its own storey (base 10 k m) so that touching neighbours
    # share no edge coordinates.
    base = 10.0 * np.arange(len(polys))
    assert_closed_and_oriented(*extrude_footprints(polys, base, base + 5.0, (0, 0, 0)))
