"""Mesh obstacles (OBJ, PLY, glTF/GLB): georeference, axes, round trip, ground."""

from __future__ import annotations

import json

import numpy as np
import pytest
import shapely
import trimesh
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, write_box_city, write_dem
from pyproj import Transformer

from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.export.world_mesh import write_world_mesh
from geotrack.los.samples import sample_target
from geotrack.world import World

OX, OY = DEFAULT_ORIGIN
#: A 10 x 10 x 20 m box with its base centred on the file's (0, 0, 0), z up.
BOX_Z_UP = trimesh.creation.box(extents=(10.0, 10.0, 20.0))
BOX_Z_UP.apply_translation((0.0, 0.0, 10.0))


def _write(mesh: trimesh.Trimesh, path) -> str:
    mesh.export(str(path))
    return str(path)


def _y_up(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The same mesh in glTF axes: (east, north, up) -> (east, up, -north)."""
    out = mesh.copy()
    out.vertices = np.column_stack([mesh.vertices[:, 0], mesh.vertices[:, 2], -mesh.vertices[:, 1]])
    return out


def _box_checks(world: World, cx: float, cy: float, base: float, place=None) -> None:
    """Segments past a 10 x 10 x 20 m box standing at (cx, cy) on ``base``.

    ``place(dx, dy) -> (x, y)`` maps offsets (m) in the box's own frame to the
    World CRS (default: a translation to (cx, cy)).
    """
    place = place or (lambda dx, dy: (cx + np.asarray(dx), cy + np.asarray(dy)))

    def pts(dx, dy, z):
        x, y = place(np.asarray(dx, float), np.asarray(dy, float))
        return np.column_stack([x, y, base + np.asarray(z, float)])

    a = pts([-30, -30, -30], [0, 0, 6], [10, 21, 10])
    b = pts([30, 30, 30], [0, 0, 6], [10, 21, 10])
    assert world.blocked(a, b).tolist() == [True, False, False]
    # Along y through the box at 5 m above its base: blocked only when x is within +-5 m.
    a = pts([4.9, 5.1], [-30, -30], [5, 5])
    b = pts([4.9, 5.1], [30, 30], [5, 5])
    assert world.blocked(a, b).tolist() == [True, False]


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb"])
@pytest.mark.parametrize("up", ["z", "y"])
def test_axes_and_crs_origin_on_a_hand_built_box(tmp_path, suffix, up):
    mesh = BOX_Z_UP if up == "z" else _y_up(BOX_Z_UP)
    path = _write(mesh, tmp_path / f"box{suffix}")
    origin = (OX + 100.0, OY + 50.0, 300.0)
    world = World.from_files(meshes=[path], mesh_crs=DEFAULT_CRS, mesh_origin=origin, mesh_up=up)
    assert world.crs.to_epsg() == 32633 and world.ground_kind == "mesh ground"
    _box_checks(world, OX + 100.0, OY + 50.0, 300.0)
    # Its footprint (from vertical rays, 2 m cells) is in the table, at the box's height.
    fp = world.buildings
    assert len(fp) == 1 and fp["solid"].iloc[0] == "mesh"
    assert fp["top_m"].iloc[0] == pytest.approx(320.0, abs=1e-3)
    assert fp.geometry.iloc[0].contains(shapely.box(OX + 96, OY + 46, OX + 104, OY + 54))
    # The box stands on its own floor: that is the ground there, and no target may stand on it.
    assert world.ground_z(OX + 100.0, OY + 50.0) == pytest.approx(300.0, abs=1e-3)
    assert world.inside_building([OX + 100.0, OX + 120.0], [OY + 50.0, OY + 50.0]).tolist() == [
        True,
        False,
    ]


def test_the_wrong_axes_give_a_lying_box(tmp_path):
    path = _write(_y_up(BOX_Z_UP), tmp_path / "box.glb")  # glTF axes, read as z-up
    world = World.from_files(
        meshes=[path], mesh_crs=DEFAULT_CRS, mesh_origin=(OX, OY, 0.0), mesh_up="z"
    )
    assert world.z_range[1] - world.z_range[0] == pytest.approx(10.0)  # 20 m long, 10 m high


def test_lonlat_origin_is_a_local_east_north_up_frame(tmp_path):
    path = _write(BOX_Z_UP, tmp_path / "box.ply")
    lon, lat = 13.40, 52.52
    world = World.from_files(meshes=[path], mesh_origin=(lon, lat, 35.0), mesh_up="z")
    assert world.crs.to_epsg() == 32633  # the UTM zone of the origin
    # East-north-up at the point: UTM 33N's grid north is 1.1 degrees off true north
    # there (meridian convergence), so the box is turned in the World CRS.
    enu = f"+proj=aeqd +lat_0={lat} +lon_0={lon} +datum=WGS84 +units=m"
    to_world = Transformer.from_crs(enu, world.crs, always_xy=True)
    _box_checks(world, 0.0, 0.0, 35.0, place=to_world.transform)
    xmin, ymin, xmax, ymax = world.layers["mesh"].bounds
    assert world.to_lonlat((xmin + xmax) / 2, (ymin + ymax) / 2) == pytest.approx(
        (lon, lat), abs=1e-7
    )


def test_gltf_scene_graph_transforms_are_applied(tmp_path):
    scene = trimesh.Scene()
    scene.add_geometry(_y_up(BOX_Z_UP), transform=trimesh.transformations.translation_matrix(
        (40.0, 0.0, -30.0)  # glTF: 40 m east, 30 m north
    ))  # fmt: skip
    path = str(tmp_path / "scene.glb")
    scene.export(path)
    world = World.from_files(meshes=[path], mesh_crs=DEFAULT_CRS, mesh_origin=(OX, OY))
    _box_checks(world, OX + 40.0, OY + 30.0, 0.0)


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    d = tmp_path_factory.mktemp("roundtrip")
    rng = np.random.default_rng(4)
    xy = rng.uniform(0, 280, (30, 2))
    size = rng.uniform(8, 20, (30, 2))
    boxes = np.column_stack([xy, xy + size, rng.uniform(6, 40, 30)])
    city = write_box_city(d, boxes)
    dem = write_dem(d, lambda x, y: 50 + 0.05 * x + 3 * np.sin(y / 40), (-60, -60, 360, 360))
    return d, World.from_files(city, dem)


@pytest.mark.parametrize("suffix", [".glb", ".obj", ".ply"])
def test_round_trip_of_geotrack_mesh_gives_identical_line_of_sight(original, suffix):
    folder, world = original
    path = write_world_mesh(world, folder / f"city{suffix}")
    again = World.from_files(meshes=[path])  # georeferenced by the sidecar
    assert again.crs == world.crs and again.n_triangles == world.n_triangles
    np.testing.assert_allclose(again.origin, world.origin)
    rng = np.random.default_rng(5)
    n = 20_000
    x0, y0, x1, y1 = world.bounds
    xy = rng.uniform([x0, y0], [x1, y1], (n, 2))
    a = np.column_stack([xy, world.ground_z(xy[:, 0], xy[:, 1]) + 1.5])
    b = np.column_stack([rng.uniform([x0, y0], [x1, y1], (n, 2)), rng.uniform(60, 150, n)])
    expected = world.blocked(a, b)
    assert 0.1 < expected.mean() < 0.9
    np.testing.assert_array_equal(again.blocked(a, b), expected)
    # Targets drawn on the mesh World stand on the ground, never on a roof.
    target = world.buildings.geometry.iloc[0].centroid.coords[0]
    samples = sample_target(
        again, np.array(target), PlanConfig(n_ground=2000), np.random.default_rng(1)
    )
    xyz = samples.xyz
    on_ground = world.ground_z(xyz[:, 0], xyz[:, 1]) + 1.5
    assert np.abs(xyz[:, 2] - on_ground).max() < 0.2
    assert not world.inside_building(xyz[:, 0], xyz[:, 1]).any()


def test_mesh_with_a_dem_and_footprints(original, tmp_path):
    folder, world = original
    path = _write(BOX_Z_UP, tmp_path / "kiosk.obj")
    to_ll = Transformer.from_crs(DEFAULT_CRS, "EPSG:4326", always_xy=True)
    lon, lat = to_ll.transform(OX + 330.0, OY + 330.0)
    city = folder / "city.geojson"
    dem = folder / "dem.tif"
    both = World.from_files(city, dem, meshes=[path], mesh_origin=(lon, lat, 100.0))
    assert both.ground_kind == "DEM" and set(both.mesh_parts()) == {"buildings", "terrain", "mesh"}
    assert both.n_triangles == world.n_triangles + 12
    enu = f"+proj=aeqd +lat_0={lat} +lon_0={lon} +datum=WGS84 +units=m"
    _box_checks(both, 0, 0, 100.0, Transformer.from_crs(enu, both.crs, always_xy=True).transform)
    assert "mesh" in both.extents and both.extents["mesh"].area == pytest.approx(100.0, rel=1e-3)


def test_mesh_bad_input(tmp_path):
    path = _write(BOX_Z_UP, tmp_path / "box.obj")
    with pytest.raises(InputError, match=r"box\.obj: mesh has no georeference"):
        World.from_files(meshes=[path])
    with pytest.raises(InputError, match="up axis must be"):
        World.from_files(meshes=[path], mesh_origin=(13.4, 52.5), mesh_up="x")
    with pytest.raises(InputError, match="is not lon/lat"):
        World.from_files(meshes=[path], mesh_origin=(500000.0, 4500000.0))
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF not really")
    (tmp_path / "bad.glb.json").write_text(json.dumps({"crs": "EPSG:32633", "origin": [0, 0, 0]}))
    with pytest.raises(InputError, match=r"bad\.glb: not a mesh trimesh can read"):
        World.from_files(meshes=[bad])
    (tmp_path / "box.obj.json").write_text("{broken")
    with pytest.raises(InputError, match=r"box\.obj\.json: not a mesh georeference sidecar"):
        World.from_files(meshes=[path])
    (tmp_path / "box.obj.json").write_text("{}")
    with pytest.raises(InputError, match=r"box\.obj\.json: crs: missing"):
        World.from_files(meshes=[path])
    with pytest.raises(InputError, match="unknown mesh format"):
        World.from_files(meshes=[tmp_path / "box.obj.json"], mesh_origin=(13.4, 52.5))
