"""World mesh export: triangle counts, coordinates, georeference, glTF axes and layout.

The World: two box buildings on a DEM sloping as z = 0.1 x (local metres,
DEM nodes every 10 m from -45 to 95 m), so the mesh spans x, y in [-45, 95]
and z from -4.5 m (terrain at x = -45) to 30 m (the 30 m building standing on
ground z = 0 at its west wall; the lowest terrain under a footprint is its base).
"""

from __future__ import annotations

import hashlib
import json
import struct
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from click.testing import CliRunner
from conftest import DEFAULT_ORIGIN, write_box_city, write_dem
from geotrack_cli.main import cli

from geotrack.errors import InputError
from geotrack.export.world_mesh import write_world_mesh
from geotrack.world import World

E0, N0 = DEFAULT_ORIGIN
LO = np.array([E0 - 45, N0 - 45, -4.5])
HI = np.array([E0 + 95, N0 + 95, 30.0])


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> World:
    d = tmp_path_factory.mktemp("city")
    city = write_box_city(d, [[0, 0, 20, 20, 30.0], [40, 0, 60, 10, 12.0]])
    dem = write_dem(d, lambda x, y: 0.1 * x + 0.0 * y, (-50, -50, 100, 100))
    return World.from_files(city, dem)


def sidecar(path: Path) -> dict:
    return json.loads(path.with_name(path.name + ".json").read_text())


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".glb"])
def test_file_has_the_worlds_triangles(tmp_path: Path, world: World, suffix: str) -> None:
    path = write_world_mesh(world, tmp_path / f"city{suffix}")
    mesh = o3d.io.read_triangle_mesh(str(path))
    assert len(mesh.triangles) == world.n_triangles
    meta = sidecar(path)
    assert meta["crs"] == "EPSG:32633" and meta["frame"] == "local"
    assert meta["n_triangles"] == world.n_triangles
    np.testing.assert_array_equal(meta["origin"], world.origin)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([path.name, path.name + ".json"])
    for key, given in world.source.file_paths().items():  # the map it was made of
        digest = hashlib.sha256(Path(given).read_bytes()).hexdigest()
        assert meta["inputs"]["files"][key]["sha256"] == digest


def test_ply_local_and_absolute_coordinates(tmp_path: Path, world: World) -> None:
    local = np.asarray(
        o3d.io.read_triangle_mesh(str(write_world_mesh(world, tmp_path / "l.ply"))).vertices
    )
    absolute = np.asarray(
        o3d.io.read_triangle_mesh(
            str(write_world_mesh(world, tmp_path / "a.ply", frame="absolute"))
        ).vertices
    )  # fmt: skip
    np.testing.assert_allclose(absolute.min(axis=0), LO, atol=1e-6)
    np.testing.assert_allclose(absolute.max(axis=0), HI, atol=1e-6)
    np.testing.assert_allclose(local + sidecar(tmp_path / "l.ply")["origin"], absolute, atol=1e-6)
    header = (tmp_path / "l.ply").read_bytes().split(b"end_header")[0].decode()
    assert "comment geotrack mesh, CRS EPSG:32633" in header
    assert "origin " + " ".join(f"{v:.4f}" for v in world.origin) in header


def test_obj_absolute_keeps_centimetres(tmp_path: Path, world: World) -> None:
    path = write_world_mesh(world, tmp_path / "a.obj", frame="absolute")
    lines = path.read_text().splitlines()
    v = np.array([ln.split()[1:4] for ln in lines if ln.startswith("v ")], float)
    f = np.array([ln.split()[1:] for ln in lines if ln.startswith("f ")], int)
    assert len(f) == world.n_triangles and f.min() == 1 and f.max() == len(v)
    np.testing.assert_allclose(v[f.ravel() - 1].min(axis=0), LO, atol=1e-4)
    np.testing.assert_allclose(v[f.ravel() - 1].max(axis=0), HI, atol=1e-4)
    assert lines[0].startswith("# geotrack mesh, CRS EPSG:32633, frame absolute")


def read_glb(path: Path) -> tuple[dict, np.ndarray, np.ndarray]:
    """A minimal glTF 2.0 binary reader (spec § GLB File Format)."""
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    json_len, json_type = struct.unpack_from("<I4s", data, 12)
    assert json_type == b"JSON" and json_len % 4 == 0
    doc = json.loads(data[20 : 20 + json_len])
    bin_len, bin_type = struct.unpack_from("<I4s", data, 20 + json_len)
    assert bin_type == b"BIN\x00" and bin_len == doc["buffers"][0]["byteLength"]
    blob = data[28 + json_len : 28 + json_len + bin_len]

    def accessor(i: int, dtype: str, per_item: int) -> np.ndarray:
        acc = doc["accessors"][i]
        view = doc["bufferViews"][acc["bufferView"]]
        raw = np.frombuffer(
            blob[view["byteOffset"] : view["byteOffset"] + view["byteLength"]], dtype
        )
        assert raw.size == acc["count"] * per_item
        return raw.reshape(-1, 3)

    prim = doc["meshes"][0]["primitives"][0]
    positions = accessor(prim["attributes"]["POSITION"], "<f4", 3)  # VEC3
    return doc, positions, accessor(prim["indices"], "<u4", 1)  # SCALAR, 3 per triangle


def test_glb_is_y_up_with_outward_roofs(tmp_path: Path, world: World) -> None:
    path = write_world_mesh(world, tmp_path / "city.glb")
    doc, pos, tri = read_glb(path)
    assert len(tri) == world.n_triangles and tri.max() < len(pos)
    acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    np.testing.assert_allclose(acc["min"], pos.min(axis=0))
    np.testing.assert_allclose(acc["max"], pos.max(axis=0))
    # glTF axes (east, up, -north) of the local frame.
    o = world.origin
    np.testing.assert_allclose(
        pos.min(axis=0), [LO[0] - o[0], LO[2] - o[2], -(HI[1] - o[1])], atol=1e-3
    )
    np.testing.assert_allclose(
        pos.max(axis=0), [HI[0] - o[0], HI[2] - o[2], -(LO[1] - o[1])], atol=1e-3
    )
    # The rotation keeps the winding: the 30 m roof's normals point up (+y).
    a, b, c = (pos[tri[:, k]].astype(float) for k in range(3))
    normal = np.cross(b - a, c - a)
    roof = np.all(np.isclose(np.stack([a, b, c])[..., 1], 30.0 - o[2], atol=1e-3), axis=0)
    assert roof.sum() >= 2
    assert (normal[roof, 1] > 0).all()
    assert doc["asset"]["extras"]["axes"].startswith("glTF Y-up")


@pytest.mark.parametrize(
    ("name", "frame", "message"),
    [("city.stl", "local", "unknown mesh format"), ("city.glb", "absolute", "float32")],
)
def test_bad_requests_raise_and_write_nothing(
    tmp_path: Path, world: World, name: str, frame: str, message: str
) -> None:
    with pytest.raises(InputError, match=message):
        write_world_mesh(world, tmp_path / name, frame=frame)
    assert list(tmp_path.iterdir()) == []


def test_cli_mesh_writes_the_world(tmp_path: Path) -> None:
    city = write_box_city(tmp_path, [[0, 0, 20, 20, 30.0], [40, 0, 60, 10, 12.0]])
    out = tmp_path / "out" / "city.ply"
    result = CliRunner().invoke(
        cli, ["mesh", "--buildings", str(city), "--out", str(out), "--json"]
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    # Two boxes: 2 x (4 walls x 2 + roof 2 + floor 2) = 24 triangles.
    assert summary["n_triangles"] == 24 == len(o3d.io.read_triangle_mesh(str(out)).triangles)
    assert sidecar(out)["origin"] == summary["origin"]
    with pytest.MonkeyPatch.context() as mp:  # the one listing of outputs (issue 25)
        mp.chdir(tmp_path)
        text = CliRunner().invoke(cli, ["mesh", "--buildings", str(city), "--out", "out/city.ply"])
    assert text.output.splitlines()[-1] == "wrote    out/city.ply, out/city.ply.json"
    bad = CliRunner().invoke(
        cli, ["mesh", "--buildings", str(city), "--out", str(tmp_path / "c.stl")]
    )
    assert bad.exit_code == 2 and "unknown mesh format" in bad.output
