"""Every obstacle source beyond footprints + DEM sends a map to rays: the same map either way.

``orbit_map(method="shadows")`` may use building shadows only when the
World's scene is extruded footprints and a DEM (``shadows.footprint_scene``).
A DSM, CityJSON solids, meshes, opaque canopies and Beer–Lambert foliage each
block (or thin) lines of sight that the shadows do not model: with each of
them the map must be the ray map, cell for cell, and say so.
"""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
import shapely
import trimesh
from cityjson_fixtures import box, write_cityjson
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, orbit_map, whole_map, write_box_city, write_dem

from geotrack.maps._shadows.grid import footprint_scene
from geotrack.world import World

OX, OY = DEFAULT_ORIGIN
BOXES = [[-30, 5, -10, 40, 25.0], [10, -35, 35, -10, 30.0]]


def _trees(directory) -> str:
    rows = [{"height": 12.0, "diameter_crown": 8.0}, {"height": 9.0, "diameter_crown": 6.0}]
    points = [shapely.Point(OX - 5.0, OY - 20.0), shapely.Point(OX + 20.0, OY + 15.0)]
    path = directory / "trees.geojson"
    gpd.GeoDataFrame(rows, geometry=points, crs=DEFAULT_CRS).to_file(path)
    return str(path)


def _mesh(directory) -> str:
    solid = trimesh.creation.box(extents=(12.0, 12.0, 22.0))
    solid.apply_translation((0.0, 25.0, 11.0))  # x east, y north, z up; base on z = 0
    path = directory / "tower.ply"
    solid.export(str(path))
    return str(path)


def _layered_worlds(d) -> dict[str, World]:
    city = write_box_city(d, BOXES)
    flat = write_dem(d, lambda x, y: 0.0 * x, (-120, -120, 120, 120), res=4.0, name="flat.tif")
    dsm = write_dem(
        d,
        lambda x, y: np.where((np.abs(x - 5.0) < 12.0) & (np.abs(y - 20.0) < 8.0), 18.0, 0.0),
        (-120, -120, 120, 120),
        res=2.0,
        name="dsm.tif",
    )
    cj = write_cityjson(d, [("tower", "Building", [("1.2", box(-5, 15, 10, 30, 0, 24))], {})])
    trees = _trees(d)
    known = {"coverage": whole_map()}  # a few objects on an empty square
    return {
        "dsm": World.from_files(city, flat, dsm=dsm, **known),
        "cityjson": World.from_files(cj, flat, **known),
        "mesh": World.from_files(
            city,
            flat,
            meshes=[_mesh(d)],
            mesh_crs=DEFAULT_CRS,
            mesh_origin=(OX, OY, 0.0),
            **known,
        ),  # fmt: skip
        "opaque canopy": World.from_files(city, flat, vegetation=[trees], **known),
        "beer-lambert foliage": World.from_files(
            city, flat, vegetation=[trees], foliage=0.4, **known
        ),
    }


@pytest.fixture(scope="module")
def worlds(tmp_path_factory) -> dict[str, World]:
    return _layered_worlds(tmp_path_factory.mktemp("layers"))


def test_footprints_and_a_dem_alone_use_shadows(tmp_path) -> None:
    city = write_box_city(tmp_path, BOXES)
    flat = write_dem(tmp_path, lambda x, y: 0.0 * x, (-120, -120, 120, 120), res=4.0)
    assert footprint_scene(World.from_files(city, flat))


@pytest.mark.parametrize(
    "kind", ["dsm", "cityjson", "mesh", "opaque canopy", "beer-lambert foliage"]
)
def test_every_other_layer_maps_by_rays(worlds: dict[str, World], kind: str) -> None:
    world = worlds[kind]
    assert not footprint_scene(world)
    cx, cy = OX + 2.0, OY + 3.0
    ground = float(world.ground_z(cx, cy))
    orbit = {"radius_m": 70.0, "altitude_m": ground + 45.0, "phases_rad": (0.0, 2.5)}
    area = (cx - 60.0, cy - 60.0, cx + 60.0, cy + 60.0)
    maps, infos = {}, {}
    for method in ("shadows", "rays"):
        infos[method] = {}
        maps[method], _ = orbit_map(
            world, (cx, cy), **orbit, area=area, n_theta=10, resolution_m=4.0,
            method=method, info=infos[method],
        )  # fmt: skip
    assert infos["shadows"]["method"] == "rays"
    assert infos["shadows"]["rays"] == infos["rays"]["rays"] > 0
    np.testing.assert_array_equal(maps["shadows"], maps["rays"])
    seen = maps["rays"][np.isfinite(maps["rays"])]
    assert 0.0 < seen.mean() < 1.0  # the layer hides something, and not everything
