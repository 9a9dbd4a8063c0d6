"""Issue 26: the newer inputs never crash, never exhaust memory, never overwrite a previous run.

One test (or one parametrized case) per example of the issue's classes, run through the
CLI: malformed files (1) and nonsense (2) are refused with exit 2 and one line naming
the file and the key, or repaired and counted; memory is estimated before it is spent
(3); no command replaces a file it did not write (4); a full disk is one line and
leaves the outputs as they were (5); valid input is accepted and refusals name their
cause (6). Every refusal leaves the inputs byte for byte as they were (SHA-256), the
process's memory bounded (psutil) and no child process behind. The full-disk and
mount-point cases run on a small tmpfs when this machine lets the tests mount one
(root), and by fault injection (an ``OSError(ENOSPC)`` from a writer) everywhere.
"""

from __future__ import annotations

import copy
import errno
import json
import os
import re
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest
import rasterio
from cityjson_fixtures import box, write_cityjson
from click.testing import CliRunner
from conftest import (
    DEFAULT_CRS,
    DEFAULT_ORIGIN,
    one_error_line,
    sha256_of,
    write_box_city,
    write_dem,
)
from geotrack_cli.main import cli
from hostile import MEMORY_BOUND, files_of, watching
from pyproj import Transformer
from rasterio.transform import Affine

from geotrack.errors import NoSpaceError
from geotrack.outputs import OutputFolder, read_manifest

FAST = ["--n-ground", "30", "--n-theta", "12"]
BOXES = [
    [40, -30, 50, 30, 25.0],
    [-60, 20, -40, 40, 15.0],
    [-200, -200, -190, -190, 5.0],
    [190, 190, 200, 200, 5.0],
]
TO_LONLAT = Transformer.from_crs(DEFAULT_CRS, "EPSG:4326", always_xy=True)
OX, OY = DEFAULT_ORIGIN


def lonlat_text(x: float, y: float) -> str:
    lon, lat = TO_LONLAT.transform(OX + x, OY + y)
    return f"{lon:.7f},{lat:.7f}"


TARGET = lonlat_text(0.0, 0.0)


def run(*args: object, **kw: object):
    return CliRunner().invoke(cli, [str(a) for a in args], **kw)


@pytest.fixture
def city(tmp_path: Path) -> dict[str, Path]:
    """A box city and a flat DEM (10 m) in ``tmp_path/in``."""
    folder = tmp_path / "in"
    folder.mkdir()
    return {
        "buildings": write_box_city(folder, np.array(BOXES)),
        "dem": write_dem(folder, lambda x, y: 10.0 + 0 * x * y, (-300, -300, 300, 300)),
    }


def plan_args(city: dict[str, Path]) -> list[object]:
    """``geotrack plan`` of the box city and its DEM around the target."""
    return ["plan", "--buildings", city["buildings"], "--dem", city["dem"], "--target", TARGET]


def map_args(city: dict[str, Path], dem: bool = True) -> list[object]:
    """``geotrack visibility`` of a 100 m orbit at 80 m over the box city (with its DEM)."""
    with_dem = ["--dem", city["dem"]] if dem else []
    return ["visibility", "--buildings", city["buildings"], *with_dem, "--centre", TARGET,
            "--radius", 100, "--altitude", 80]  # fmt: skip


def refused(*args: object, inputs: list[Path], out: Path | None = None, env=None) -> str:
    """The one line of a refused run; inputs unchanged, no output, bounded memory, no child."""
    before = sha256_of(*inputs)
    with watching() as watch:
        result = run(*args, env=env)
    line = one_error_line(result)
    assert sha256_of(*inputs) == before
    assert watch.growth < MEMORY_BOUND, watch.growth
    assert not watch.left
    if out is not None:
        assert not out.exists()
        assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]
    return line


def accepted(*args: object, env=None):
    """A run that must succeed (exit 0, no traceback); its result."""
    with watching() as watch:
        result = run(*args, env=env)
    assert result.exit_code == 0, result.output
    assert watch.growth < MEMORY_BOUND and not watch.left
    return result


# ------------------------------------------------------------------ 1, 2: CityJSON
CITY = [
    ("b1", "Building", [("2.2", box(40, -30, 50, 30, 0, 25))], {}),
    ("b2", "Building", [("2.2", box(-60, 20, -40, 40, 0, 15))], {}),
]


def _geom(d: dict) -> dict:
    return d["CityObjects"]["b1"]["geometry"][0]


def _set(path: tuple, value: object):
    def edit(d: dict) -> None:
        node = d
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return edit


TEMPLATE = {
    "templates": [{"type": "MultiSurface", "lod": "2", "boundaries": [[[0, 1, 2]]]}],
    "vertices-templates": [[0, 0, 0], [1, 0, 0], [0, 1, 5]],
}


def _with_tree(matrix: list) -> object:
    def edit(d: dict) -> None:
        d["geometry-templates"] = copy.deepcopy(TEMPLATE)
        d["CityObjects"]["tree"] = {
            "type": "SolitaryVegetationObject",
            "geometry": [
                {
                    "type": "GeometryInstance",
                    "template": 0,
                    "boundaries": [0],
                    "transformationMatrix": matrix,
                }
            ],
        }

    return edit


CITYJSON_CASES = {
    # class 1: the wrong JSON types
    "CityObjects a list": (
        lambda d: d.update(CityObjects=list(d["CityObjects"].values())),
        "CityObjects: expected an object, got an array",
    ),
    "an object a string": (
        _set(("CityObjects", "b1"), "Building"),
        "CityObjects.b1: expected an object",
    ),
    "geometry a string": (
        _set(("CityObjects", "b1", "geometry"), "Solid"),
        "CityObjects.b1.geometry: expected an array",
    ),
    "boundaries a number": (
        lambda d: _geom(d).update(boundaries=5),
        "geometry[0].boundaries: expected an array",
    ),
    "an index a string": (
        lambda d: _geom(d)["boundaries"][0][0][0].__setitem__(1, "7"),
        "boundaries[0][0][0][1]: expected an integer >= 0, got a string",
    ),
    "ragged vertices": (lambda d: d["vertices"][3].pop(), "vertices[3]: expected 3 items, got 2"),
    "4-D vertices": (lambda d: d["vertices"][3].append(1), "vertices[3]: expected 3 items, got 4"),
    "null vertices": (
        _set(("vertices",), None),
        "vertices: expected an array of [x, y, z] integers",
    ),
    "a string vertex": (_set(("vertices", 2), "1,2,3"), "vertices[2]: expected an array"),
    "semantics short": (
        lambda d: _geom(d)["semantics"]["values"][0].pop(),
        "semantics.values[0]: expected 6 items (as in boundaries), got 5",
    ),
    "metadata a list": (_set(("metadata",), []), "metadata: expected an object, got an array"),
    "metadata a string": (
        _set(("metadata",), "EPSG:32633"),
        "metadata: expected an object, got a string",
    ),
    # class 2: nonsense that used to be read as if fine
    "a float index": (
        lambda d: _geom(d)["boundaries"][0][0][0].__setitem__(1, 1.5),
        "expected an integer >= 0, got a number (1.5)",
    ),
    "a negative index": (
        lambda d: _geom(d)["boundaries"][0][0][0].__setitem__(1, -3),
        "expected an integer >= 0, got a number (-3)",
    ),
    "an index past the vertices": (
        lambda d: _geom(d)["boundaries"][0][0][0].__setitem__(1, 99),
        "vertex index 99 refers to a vertex that does not exist",
    ),
    "no transform (2.0)": (lambda d: d.pop("transform"), "transform: missing"),
    "a zero scale": (
        _set(("transform", "scale"), [0, 0, 0]),
        "transform.scale[0]: expected a number > 0",
    ),
    "a zero template matrix": (
        _with_tree([0] * 16),
        "transformationMatrix: expected an affine matrix",
    ),
    "a flat template matrix": (
        _with_tree([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1]),
        "transformationMatrix: singular",
    ),
}
TEXT_CASES = {  # edits of the JSON text itself: numbers JSON does not have
    "a NaN vertex": (
        lambda t: re.sub(r'"vertices": \[\[-?\d+', '"vertices": [[NaN', t, count=1),
        "NaN is not a JSON number",
    ),
    "an infinite vertex": (
        lambda t: re.sub(r'"vertices": \[\[-?\d+', '"vertices": [[1e400', t, count=1),
        "vertices[0][0]: expected an integer, got a non-finite number",
    ),
    "a NaN template matrix": (
        lambda t: t.replace('"transformationMatrix": [1', '"transformationMatrix": [NaN', 1),
        "NaN is not a JSON number",
    ),
}


@pytest.mark.parametrize("case", sorted(CITYJSON_CASES))
def test_a_malformed_or_nonsense_cityjson_is_refused_naming_the_key(tmp_path: Path, case: str):
    edit, expected = CITYJSON_CASES[case]
    path = write_cityjson(tmp_path, CITY, "2.0", name="city.city.json")
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    out = tmp_path / "plan"
    line = refused(
        "plan", "--buildings", path, "--target", TARGET, *FAST, "--out", out, inputs=[path], out=out
    )
    assert f"{path}: " in line and expected in line, line


@pytest.mark.parametrize("case", sorted(TEXT_CASES))
def test_numbers_json_does_not_have_are_refused(tmp_path: Path, case: str) -> None:
    edit, expected = TEXT_CASES[case]
    path = write_cityjson(tmp_path, CITY, "2.0", name="city.city.json")
    doc = json.loads(path.read_text())
    _with_tree([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1])(doc)
    text = edit(json.dumps(doc))
    path.write_text(text)
    line = refused("info", "--buildings", path, inputs=[path])
    assert f"{path}: " in line and expected in line, line


def test_a_cityjsonseq_feature_of_the_wrong_type_is_refused_naming_its_line(tmp_path: Path):
    path = write_cityjson(tmp_path, CITY, "seq")
    lines = path.read_text().splitlines()
    lines[2] = json.dumps([json.loads(lines[2])])  # a feature that is a list
    path.write_text("\n".join(lines))
    line = refused("info", "--buildings", path, inputs=[path])
    assert f"{path}: line 3: expected an object, got an array" in line


def test_a_template_tree_with_a_valid_matrix_is_read(tmp_path: Path) -> None:
    path = write_cityjson(tmp_path, CITY, "2.0", name="city.city.json")
    doc = json.loads(path.read_text())
    _with_tree([2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1])(doc)
    path.write_text(json.dumps(doc))
    summary = json.loads(accepted("info", "--buildings", path, "--json").stdout)
    assert summary["report"]["vegetation"]  # the instanced plant cover is read


# ------------------------------------------------------------------ 1: tracks and sidecars
def _track(coords: list | None = None) -> dict:
    coords = coords or [[OX - 150, OY - 60], [OX + 150, OY - 60]]
    return {
        "type": "FeatureCollection",
        "crs": {"type": "name", "properties": {"name": DEFAULT_CRS}},
        "features": [
            {
                "type": "Feature",
                "properties": {},
                "geometry": {"type": "LineString", "coordinates": coords},
            }
        ],
    }


TRACK_CASES = {
    "features a number": (
        lambda d: d.update(features=5),
        "features: expected an array, got a number (5)",
    ),
    "a feature a list": (
        lambda d: d["features"].__setitem__(0, [1, 2]),
        "features[0]: expected an object, got an array",
    ),
    "geometry a string": (
        lambda d: d["features"][0].update(geometry="LineString"),
        "features[0].geometry: expected an object",
    ),
    "crs a string": (lambda d: d.update(crs=DEFAULT_CRS), "crs: expected an object, got a string"),
    "one-number coordinates": (
        lambda d: d["features"][0]["geometry"].update(coordinates=[[1.0], [2.0]]),
        "features[0].geometry.coordinates[0]: expected at least 2 items, got 1",
    ),
}


@pytest.mark.parametrize("case", sorted(TRACK_CASES))
def test_a_malformed_target_track_is_refused_naming_the_key(
    city: dict[str, Path], tmp_path: Path, case: str
) -> None:
    edit, expected = TRACK_CASES[case]
    doc = _track()
    edit(doc)
    track = tmp_path / "track.geojson"
    track.write_text(json.dumps(doc))
    out = tmp_path / "sim"
    line = refused(
        "simulate",
        "--buildings",
        city["buildings"],
        "--dem",
        city["dem"],
        "--target-track",
        track,
        "--track-speed",
        5,
        "--strategies",
        "centred",
        "--duration",
        4,
        *FAST,
        "--out",
        out,
        inputs=[city["buildings"], city["dem"], track],
        out=out,
    )
    assert f"{track}: {expected}" in line, line


OBJ = "v 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 0\nv 0 0 8\nv 10 0 8\nv 10 10 8\nv 0 10 8\n" + "".join(
    f"f {a} {b} {c}\n"
    for a, b, c in [
        (1, 3, 2),
        (1, 4, 3),
        (5, 6, 7),
        (5, 7, 8),
        (1, 2, 6),
        (1, 6, 5),
        (2, 3, 7),
        (2, 7, 6),
        (3, 4, 8),
        (3, 8, 7),
        (4, 1, 5),
        (4, 5, 8),
    ]
)


def test_a_mesh_sidecar_that_is_a_list_is_refused_naming_it(tmp_path: Path) -> None:
    mesh = tmp_path / "m.obj"
    mesh.write_text(OBJ)
    sidecar = tmp_path / "m.obj.json"
    sidecar.write_text(json.dumps([{"crs": DEFAULT_CRS, "origin": [OX, OY, 0]}]))
    line = refused("info", "--mesh", mesh, inputs=[mesh, sidecar])
    assert f"{sidecar}: the document: expected an object, got an array" in line


def test_a_nan_mesh_vertex_is_refused_naming_the_mesh(tmp_path: Path) -> None:
    mesh = tmp_path / "m.obj"
    mesh.write_text(OBJ.replace("v 10 10 8", "v nan 10 8"))
    line = refused(
        "info",
        "--mesh",
        mesh,
        "--mesh-crs",
        DEFAULT_CRS,
        "--mesh-origin",
        f"{OX},{OY}",
        inputs=[mesh],
    )
    assert f"{mesh}: 1 mesh vertices of its faces are not finite (NaN or inf)" in line


# ------------------------------------------------------------------ 1, 2: DSM rasters
def write_raster(
    path: Path,
    z: np.ndarray,
    *,
    south_up: bool = False,
    nodata=-9999.0,
    dtype: str = "float32",
    count: int = 1,
    res: float = 5.0,
) -> Path:
    """A DSM over the box city: ``z`` north-up (row 0 north), written as asked."""
    rows, cols = z.shape[-2:]
    x0, y1 = OX - 300.0, OY + 300.0
    transform = Affine(res, 0, x0, 0, -res, y1)
    if south_up:
        z = z[..., ::-1, :]
        transform = Affine(res, 0, x0, 0, res, y1 - rows * res)
    profile = {
        "driver": "GTiff",
        "width": cols,
        "height": rows,
        "count": count,
        "dtype": dtype,
        "crs": DEFAULT_CRS,
        "transform": transform,
    }
    if nodata is not None:
        profile["nodata"] = nodata
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(np.broadcast_to(z, (count, rows, cols)).astype(dtype))
    return path


def surface(height: float = 10.0) -> np.ndarray:
    """The box city's surface on a 120 x 120 grid of 5 m cells: ground ``height``, the boxes."""
    z = np.full((120, 120), height)
    for x0, y0, x1, y1, h in BOXES:
        z[int((300 - y1) / 5) : int((300 - y0) / 5), int((x0 + 300) / 5) : int((x1 + 300) / 5)] += h
    return z


def test_a_south_up_dsm_is_read_as_the_north_up_one(tmp_path: Path) -> None:
    north = write_raster(tmp_path / "north.tif", surface())
    south = write_raster(tmp_path / "south.tif", surface(), south_up=True)
    a = json.loads(accepted("info", "--dsm", north, "--json").stdout)
    b = json.loads(accepted("info", "--dsm", south, "--json").stdout)
    for key in ("n_triangles", "n_buildings", "extent_lonlat"):
        assert a[key] == b[key]


def test_a_truncated_dsm_is_refused_in_one_line(tmp_path: Path) -> None:
    full = write_raster(tmp_path / "full.tif", surface())
    data = full.read_bytes()
    cut = tmp_path / "cut.tif"
    cut.write_bytes(data[: len(data) // 2])
    line = refused("info", "--dsm", cut, inputs=[cut])
    assert f"{cut}: DSM cannot be read (truncated or corrupt?)" in line


@pytest.mark.parametrize(
    ("cells", "nodata", "dtype", "reason", "n"),
    [
        (np.inf, -9999.0, "float32", "cells infinite taken as no-data", 40),
        (
            -32768,
            None,
            "int16",
            "cells beyond -1000 .. 9000 m taken as no-data (no no-data value declared)",
            40,
        ),
        (
            1e30,
            None,
            "float32",
            "cells beyond -1000 .. 9000 m taken as no-data (no no-data value declared)",
            40,
        ),
    ],
)
def test_odd_dsm_cells_are_taken_as_no_data_and_counted(
    city: dict[str, Path], tmp_path: Path, cells, nodata, dtype: str, reason: str, n: int
) -> None:
    z = surface()
    z[60:64, 100:110] = cells  # 40 cells in the open, filled from their neighbours
    dsm = write_raster(tmp_path / "dsm.tif", z, nodata=nodata, dtype=dtype)
    result = accepted(
        "info", "--buildings", city["buildings"], "--dem", city["dem"], "--dsm", dsm, "--json"
    )
    assert json.loads(result.stdout)["report"]["repaired"] == {f"DSM {dsm}: {reason}": n}


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (
            lambda p: write_raster(p, np.full((120, 120), 1e30), nodata=None),
            "DSM has fewer than 2 x 2 valid cells (no-data, or heights beyond -1000 .. 9000 m)",
        ),
        (
            lambda p: write_raster(
                p, np.stack([np.clip(surface(), 0, 255)] * 3), dtype="uint8", count=3, nodata=None
            ),
            "DSM has 3 bands (an image?)",
        ),
        (lambda p: write_raster(p, surface(10.0 - 500.0)), "the DSM lies 500 m below the DEM"),
    ],
    ids=["all 1e30", "an RGB image", "500 m below the DEM"],
)
def test_a_dsm_that_is_no_surface_is_refused_saying_why(
    city: dict[str, Path], tmp_path: Path, make, expected: str
) -> None:
    dsm = make(tmp_path / "dsm.tif")
    out = tmp_path / "plan"
    line = refused(
        "plan",
        "--buildings",
        city["buildings"],
        "--dem",
        city["dem"],
        "--dsm",
        dsm,
        "--target",
        TARGET,
        *FAST,
        "--out",
        out,
        inputs=[city["buildings"], city["dem"], dsm],
        out=out,
    )
    assert f"{dsm}: " in line and expected in line, line


def test_a_raster_resolution_finer_than_the_file_is_said(city: dict[str, Path]) -> None:
    result = accepted("info", "--dem", city["dem"], "--raster-resolution", "0.01")
    assert result.stderr.splitlines() == [
        f"geotrack: warning: {city['dem']}: --raster-resolution 0.01 m is finer than the DEM's "
        "10 m cells; read at its own cells"
    ]


# ------------------------------------------------------------------ 1, 2: options
@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (
            ["--resolution", "1e300"],
            "at --resolution 1e+300 is 1 x 1 cells; a map needs at least 2 x 2",
        ),
        (["--around", "1e-9"], "is 1 x 1 cells; a map needs at least 2 x 2"),
        (["--uavs", "10", "--n-theta", "4"], "--uavs 10 is more than the --n-theta 4 waypoints"),
        (
            ["--area", "10,10,10.01,10.01"],
            "--area 10,10,10.01,10.01 does not overlap the map (lon ",
        ),
    ],
)
def test_visibility_refuses_maps_that_are_no_map(
    city: dict[str, Path], tmp_path: Path, args: list[str], expected: str
) -> None:
    out = tmp_path / "v.tif"
    line = refused(
        *map_args(city),
        "--resolution",
        10,
        *args,
        "--out",
        out,
        inputs=[city["buildings"], city["dem"]],
    )
    assert expected in line, line
    assert not out.exists()


def test_a_basemap_far_from_the_data_is_refused(city: dict[str, Path], tmp_path: Path) -> None:
    basemap = tmp_path / "far.tif"
    with rasterio.open(
        basemap,
        "w",
        driver="GTiff",
        width=4,
        height=4,
        count=3,
        dtype="uint8",
        crs="EPSG:4326",
        transform=Affine(0.01, 0, 10, 0, -0.01, 10),
    ) as dst:
        dst.write(np.zeros((3, 4, 4), "uint8"))
    line = refused(
        *map_args(city),
        "--resolution",
        10,
        "--basemap",
        basemap,
        "--out",
        tmp_path / "v.tif",
        inputs=[city["buildings"], city["dem"], basemap],
    )
    assert f"{basemap}: the --basemap does not overlap the map's area" in line


def test_an_altitude_step_beyond_the_altitude_limit_is_refused(
    city: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "plan"
    line = refused(
        *plan_args(city),
        "--uavs",
        3,
        "--altitude-step",
        15000,
        *FAST,
        "--out",
        out,
        inputs=[city["buildings"], city["dem"]],
        out=out,
    )
    assert "--altitude-step 15000 puts UAV 2 30" in line and "more than 20000 m" in line


# ------------------------------------------------------------------ 3: memory
def _tree_row(path: Path, length_m: float, crown_m: float) -> Path:
    doc = {
        "type": "FeatureCollection",
        "crs": {"type": "name", "properties": {"name": DEFAULT_CRS}},
        "features": [
            {
                "type": "Feature",
                "properties": {"natural": "tree_row", "diameter_crown": crown_m},
                "geometry": {
                    "type": "LineString",
                    "coordinates": [[OX - 100, OY - 80], [OX - 100 + length_m, OY - 80]],
                },
            }
        ],
    }
    path.write_text(json.dumps(doc))
    return path


def test_a_tree_row_of_micron_crowns_plants_one_tree_a_metre(city: dict[str, Path], tmp_path):
    row = _tree_row(tmp_path / "row.geojson", 200.0, 1e-6)
    result = accepted("info", "--buildings", city["buildings"], "--vegetation", row, "--json")
    assert json.loads(result.stdout)["report"]["vegetation"] == {"row.geojson: tree_row": 200}


@pytest.mark.parametrize(("budget", "fit"), [(None, 76_695), ("1G", 19_173)])
def test_trees_beyond_the_memory_budget_are_refused_before_any_is_made(
    city: dict[str, Path], tmp_path: Path, budget: str | None, fit: int
) -> None:
    row = _tree_row(tmp_path / "row.geojson", 2_000_000.0, 1.0)  # 2,000,000 crowns
    env = {"GEOTRACK_MEMORY_BUDGET": budget}
    line = refused(
        "info",
        "--buildings",
        city["buildings"],
        "--vegetation",
        row,
        inputs=[city["buildings"], row],
        env=env,
    )
    assert f"{row.name}: 2,000,000 trees" in line and "that fit in the memory budget" in line
    shown = int(line.split("more than the ")[1].split(" that fit")[0].replace(",", ""))
    assert 0.95 * fit < shown <= fit  # the budget, less the rasters', over 56 kB a crown


@pytest.mark.parametrize(
    ("budget", "resolution", "bound"),
    [
        (None, 2, "1.3e+11 cell-position pairs, more than 1e+10"),  # 100 x 100 cells
        ("1G", 10, "needs about 2.41 GiB of memory, more than the budget of 1 GiB"),
    ],  # 200 B each
)
def test_a_visibility_fleet_beyond_bounds_is_refused_before_its_waypoints(
    city: dict[str, Path], tmp_path: Path, budget: str | None, resolution: int, bound: str
) -> None:
    line = refused(
        *map_args(city, dem=False),
        "--uavs",
        3600,
        "--n-theta",
        3600,
        "--resolution",
        resolution,
        "--out",
        tmp_path / "v.tif",
        inputs=[city["buildings"]],
        env={"GEOTRACK_MEMORY_BUDGET": budget},
    )
    assert "12,960,000 UAV positions" in line and bound in line, line


def _budget_under(limit: int) -> int:
    """memory_budget() of a fresh interpreter whose address space is limited to ``limit``."""
    code = (
        "import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (int(sys.argv[1]),) * 2); "
        "from geotrack.limits import memory_budget, budget_note; print(memory_budget()); "
        "print(budget_note())"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(limit)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    budget, note = done.stdout.splitlines()
    assert "ulimit -v" in note
    return int(budget)


def test_an_address_space_limit_bounds_the_memory_budget() -> None:
    limit = 3 * 2**30
    budget = _budget_under(limit)
    assert 0 < budget < limit  # less what the interpreter has mapped already


# ------------------------------------------------------------------ 4: never another run's file
@pytest.fixture
def plan_folder(city: dict[str, Path], tmp_path: Path) -> Path:
    out = tmp_path / "p"
    accepted(
        *plan_args(city),
        *FAST,
        "--out",
        out,
    )
    return out


def test_a_map_written_into_a_plan_folder_leaves_the_plan_s_files(plan_folder: Path) -> None:
    before = sha256_of(*files_of(plan_folder))
    accepted(
        "visibility",
        "--plan",
        plan_folder / "plan.json",
        "--resolution",
        10,
        "--out",
        plan_folder / "plan.tif",
    )
    assert sha256_of(*before) == before  # plan.png and the manifest untouched
    listed = {f["name"] for f in read_manifest(plan_folder)["files"]}
    assert {"plan.png", "plan.json"} <= listed
    assert (plan_folder / "plan.tif.png").is_file() and (plan_folder / "plan.tif").is_file()


def test_a_file_of_another_output_set_is_never_replaced(plan_folder: Path, city) -> None:
    manifest = plan_folder / "manifest.json"
    doc = json.loads(manifest.read_text())
    doc["files"].append({"name": "v.tif", "size": 0, "sha256": ""})
    manifest.write_text(json.dumps(doc))
    (plan_folder / "v.tif").write_bytes(b"")
    line = refused(
        *map_args(city, dem=False),
        "--resolution",
        10,
        "--out",
        plan_folder / "v.tif",
        inputs=[manifest, plan_folder / "v.tif"],
    )
    assert f"{plan_folder / 'v.tif'}: belongs to the output set of {plan_folder}" in line


def test_a_user_s_file_where_the_mesh_sidecar_goes_is_never_replaced(city, tmp_path) -> None:
    mesh, sidecar = tmp_path / "m.glb", tmp_path / "m.glb.json"
    sidecar.write_text('{"mine": true}')
    line = refused(
        "mesh", "--buildings", city["buildings"], "--out", mesh, inputs=[city["buildings"], sidecar]
    )
    assert f"{sidecar}: exists and is not the file geotrack writes beside m.glb" in line
    assert not mesh.exists()
    sidecar.unlink()
    for _ in range(2):  # its own sidecar a rerun replaces
        accepted("mesh", "--buildings", city["buildings"], "--out", mesh)
    assert json.loads(sidecar.read_text())["file"] == "m.glb"


def test_a_user_s_png_where_the_preview_goes_is_never_replaced(city, tmp_path) -> None:
    tif, png = tmp_path / "v.tif", tmp_path / "v.tif.png"
    png.write_bytes(b"not ours")
    args = [
        *map_args(city, dem=False),
        "--resolution",
        10,
        "--out",
        tif,
    ]
    line = refused(*args, inputs=[png])
    assert f"{png}: exists and is not the file geotrack writes beside v.tif" in line
    png.unlink()
    for _ in range(2):
        accepted(*args)
    assert png.read_bytes()[:4] == b"\x89PNG"


@pytest.fixture
def tmpfs(tmp_path: Path):
    """A mounted tmpfs of 400 kB (skips where this process may not mount one)."""
    mount = tmp_path / f"tmpfs-{uuid.uuid4().hex[:6]}"
    mount.mkdir()
    if shutil.which("mount") is None or os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=400k", "tmpfs", str(mount)],
        capture_output=True,
        timeout=30,
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {done.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True, timeout=30)


def test_an_out_folder_that_is_a_mount_point_is_refused(city, tmpfs: Path) -> None:
    line = refused(
        "plan",
        "--buildings",
        city["buildings"],
        "--target",
        TARGET,
        *FAST,
        "--out",
        tmpfs,
        inputs=[city["buildings"]],
    )
    assert f"{tmpfs}: is a mount point" in line and "write into a folder inside it" in line
    assert sorted(tmpfs.iterdir()) == []


# ------------------------------------------------------------------ 5: a full disk
def _fill(folder: Path, free: int) -> None:
    st = os.statvfs(folder)
    room = st.f_bavail * st.f_frsize - free
    if room > 0:
        (folder / "ballast").write_bytes(b"\0" * room)


FULL_DISK = {
    "plan": lambda city, out: [
        *plan_args(city),
        *FAST,
        "--out",
        out / "p",
    ],
    "visibility": lambda city, out: [
        *map_args(city),
        "--resolution",
        2,
        "--out",
        out / "v.tif",
    ],
    "mesh": lambda city, out: [
        "mesh",
        "--buildings",
        city["buildings"],
        "--dem",
        city["dem"],
        "--out",
        out / "m.ply",
    ],
    "simulate": lambda city, out: [
        "simulate",
        "--buildings",
        city["buildings"],
        "--dem",
        city["dem"],
        "--target",
        TARGET,
        "--strategies",
        "centred",
        "--duration",
        6,
        *FAST,
        "--out",
        out / "s",
    ],
}


@pytest.mark.parametrize("free", [0, 60_000])
@pytest.mark.parametrize("command", sorted(FULL_DISK))
def test_a_full_disk_is_one_line_and_leaves_nothing(city, tmpfs: Path, command: str, free: int):
    _fill(tmpfs, free)
    line = refused(*FULL_DISK[command](city, tmpfs), inputs=[city["buildings"], city["dem"]])
    assert line.startswith(f"geotrack: error: no space left on {tmpfs}/"), line
    assert sorted(p.name for p in tmpfs.iterdir()) == ["ballast"]


@pytest.mark.slow
def test_a_montecarlo_on_a_full_disk_leaves_no_partial_folder(tmpfs: Path) -> None:
    _fill(tmpfs, 40_000)
    out = tmpfs / "mc"
    result = run("montecarlo", "--scenarios", 6, "--chunk", 1, "--workers", 2, "--out", out)
    line = one_error_line(result)
    assert line == f"geotrack: error: no space left on {out}"
    assert sorted(p.name for p in tmpfs.iterdir()) == ["ballast"]


def _enospc(path: Path) -> None:
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_write_cut_by_a_full_disk_leaves_the_folder_as_it_was(tmp_path: Path) -> None:
    """Fault injection: a writer raising ENOSPC, as any of them would on a full disk."""
    out = tmp_path / "out"
    with OutputFolder(out) as folder:
        folder.write({"a.txt": lambda p: p.write_text("first")})
    before = sha256_of(*files_of(out))
    with pytest.raises(NoSpaceError, match=f"^no space left on {out / 'b.png'}$"):
        with OutputFolder(out) as folder:
            folder.write({"a.txt": lambda p: p.write_text("second"), "b.png": _enospc})
    assert sha256_of(*files_of(out)) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging, no lock


def test_checkpoints_written_before_a_full_disk_are_removed(tmp_path: Path) -> None:
    """A run resumed into a folder of checkpoints: the parts and the run description it
    wrote go when the disk fills; the earlier ones stay as they were."""
    out = tmp_path / "mc"
    keep = lambda name: name == "run.json" or name.startswith("parts/")  # noqa: E731
    (out / "parts").mkdir(parents=True)
    (out / "run.json").write_text('{"n": 4}')
    (out / "parts" / "part-0.parquet").write_bytes(b"earlier")
    before = sha256_of(*files_of(out))
    with pytest.raises(NoSpaceError, match=f"^no space left on {out}$"):
        with OutputFolder(out, keep=keep):
            (out / "run.json").write_text('{"n": 8}')
            (out / "parts" / "part-4.parquet").write_bytes(b"this run")
            _enospc(out / "parts" / "part-5.parquet")
    assert sha256_of(*files_of(out)) == before
    fresh = tmp_path / "new"
    with pytest.raises(NoSpaceError), OutputFolder(fresh, keep=keep):
        (fresh / "parts").mkdir(parents=True)
        (fresh / "parts" / "part-0.parquet").write_bytes(b"this run")
        _enospc(fresh)
    assert not fresh.exists()


def test_a_full_disk_met_anywhere_else_is_one_line(city, tmp_path, monkeypatch) -> None:
    """Fault injection at the CLI boundary: an ENOSPC outside the output writers."""
    from geotrack.world import World

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "cache"))

    monkeypatch.setattr(World, "from_files", classmethod(full))
    line = refused("info", "--buildings", city["buildings"], inputs=[city["buildings"]])
    assert line == f"geotrack: error: no space left on {tmp_path / 'cache'}"


# ------------------------------------------------------------------ 5, 6: batch runs
#: A Monte-Carlo of small plans (the machinery is under test), on one local worker.
MC = ["montecarlo", "--seed", "1", "--set", "n_ground=300", "--set", "n_theta=36",
      "--workers", "1", "--chunk", "1"]  # fmt: skip


def _sim_runs(city: dict[str, Path], n: int, out: Path) -> list[object]:
    return ["simulate", "--buildings", city["buildings"], "--dem", city["dem"], "--target",
            TARGET, "--runs", n, "--duration", 8, "--strategies", "centred", "--n-ground", 60,
            "--n-theta", 12, "--workers", 1, "--out", out]  # fmt: skip


def _disk_full_after(monkeypatch, n_written: int) -> list[str]:
    """Fault injection: every Parquet file after the first ``n_written`` fails as on a full
    disk (checkpoints and results are written by pandas in this process); the paths tried."""
    import pandas as pd

    real, tried = pd.DataFrame.to_parquet, []

    def to_parquet(self, path, *args, **kwargs):
        tried.append(str(path))
        if len(tried) > n_written:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(self, path, *args, **kwargs)

    monkeypatch.setattr(pd.DataFrame, "to_parquet", to_parquet)
    return tried


def _fake_mc_checkpoint(out: Path) -> dict[str, str]:
    """run.json and one part of scenario 0 of ``MC`` run for 3 scenarios (rows made up:
    nothing planned); the SHA-256 of every file."""
    import pandas as pd

    from geotrack.experiments.montecarlo import COLUMNS, RunSpec, scenario_checkpoints

    spec = RunSpec(n_scenarios=3, seed=1, config={"n_ground": 300, "n_theta": 36})
    row = {c: np.nan for c in COLUMNS} | {"index": 0, "method": "paper", "los": "exact",
                                          "n_uavs": 1, "status": "ok", "error": ""}  # fmt: skip
    scenario_checkpoints(out).write(spec, {"part": pd.DataFrame([row])})
    return sha256_of(*files_of(out))


@pytest.mark.parametrize("resume", [pytest.param(False, marks=pytest.mark.slow), True])
def test_a_full_disk_during_a_montecarlo_is_one_line_and_changes_nothing(
    tmp_path: Path, monkeypatch, resume: bool
) -> None:
    out = tmp_path / "mc"
    before = _fake_mc_checkpoint(out) if resume else {}
    tried = _disk_full_after(monkeypatch, 1)
    line = refused(*MC, "--scenarios", 3, *(["--resume"] if resume else []), "--out", out,
                   inputs=[])  # fmt: skip
    assert line == f"geotrack: error: no space left on {out}"
    assert len(tried) == 2 and all("/parts/" in p for p in tried)  # a part written, one cut
    assert (sha256_of(*files_of(out)) if out.exists() else {}) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == (["mc"] if resume else [])


def test_a_full_disk_during_simulate_runs_is_one_line_and_changes_nothing(
    city: dict[str, Path], tmp_path: Path, monkeypatch
) -> None:
    out = tmp_path / "sim"
    _disk_full_after(monkeypatch, 1)  # a chunk's tracks written, its rows cut
    line = refused(*_sim_runs(city, 2, out), inputs=[city["buildings"], city["dem"]], out=out)
    assert line == f"geotrack: error: no space left on {out}"


@pytest.mark.slow
def test_simulate_runs_resumed_over_damaged_parts_computes_them_again(
    city: dict[str, Path], tmp_path: Path
) -> None:
    """A truncated tracks part and a rows part of the wrong schema: each named in one
    warning line, its run flown again; the table is the uninterrupted run's."""
    import pandas as pd

    out = tmp_path / "sim"
    accepted(*_sim_runs(city, 3, out))
    first = pd.read_parquet(out / "runs.parquet")
    tracks, rows = out / "parts" / "tracks-0000001.parquet", out / "parts" / "part-0000002.parquet"
    tracks.write_bytes(tracks.read_bytes()[:200])
    pd.DataFrame({"run": [2.5], "strategy": ["centred"]}).to_parquet(rows, index=False)
    result = accepted(*_sim_runs(city, 3, out), "--resume")
    warnings_ = result.stderr.splitlines()
    assert len(warnings_) == 2, result.stderr
    assert any(f"{tracks}: unreadable, corrupted or truncated" in w for w in warnings_)
    assert any(f"{rows}: wrong schema (missing" in w for w in warnings_)
    assert all("its chunk of the evaluation is computed again" in w for w in warnings_)
    from geotrack.experiments.evaluation.spec import TIMING_COLUMNS

    again = pd.read_parquet(out / "runs.parquet")
    pd.testing.assert_frame_equal(again.drop(columns=list(TIMING_COLUMNS)),
                                  first.drop(columns=list(TIMING_COLUMNS)))  # fmt: skip


# ------------------------------------------------------------------ 6: valid input accepted
@pytest.mark.parametrize("foliage", ["OPAQUE", "BEER-LAMBERT", "Opaque", "beer-lambert", "0.3"])
def test_foliage_is_accepted_as_help_shows_it(city, tmp_path: Path, foliage: str) -> None:
    row = _tree_row(tmp_path / "row.geojson", 30.0, 6.0)
    summary = json.loads(
        accepted(
            "info",
            "--buildings",
            city["buildings"],
            "--vegetation",
            row,
            "--foliage",
            foliage,
            "--json",
        ).stdout
    )
    assert summary["foliage"] == (
        "opaque" if foliage.lower() == "opaque" else {"beer-lambert": 0.5}.get(foliage.lower(), 0.3)
    )


def test_a_coverage_over_the_whole_earth_is_accepted(city, tmp_path: Path) -> None:
    world = tmp_path / "world.geojson"
    world.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "properties": {},
                        "geometry": {
                            "type": "Polygon",
                            "coordinates": [
                                [[-180, -90], [180, -90], [180, 90], [-180, 90], [-180, -90]]
                            ],
                        },
                    }
                ],
            }
        )
    )
    summary = json.loads(
        accepted("info", "--buildings", city["buildings"], "--coverage", world, "--json").stdout
    )
    west, south, east, north = (
        summary["coverage"]["extent_lonlat"][k] for k in ("west", "south", "east", "north")
    )
    lon, lat = TO_LONLAT.transform(OX, OY)
    assert west < lon - 1 and east > lon + 1 and south < lat - 1 and north > lat + 1


def test_a_home_inside_a_no_fly_zone_is_said_to_be(city, tmp_path: Path) -> None:
    zone = tmp_path / "zone.geojson"
    ring = [[OX - 250, OY - 250], [OX - 150, OY - 250], [OX - 150, OY - 150], [OX - 250, OY - 150]]
    zone.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "crs": {"type": "name", "properties": {"name": DEFAULT_CRS}},
                "features": [
                    {
                        "type": "Feature",
                        "properties": {},
                        "geometry": {"type": "Polygon", "coordinates": [[*ring, ring[0]]]},
                    }
                ],
            }
        )
    )
    out = tmp_path / "plan"
    home = lonlat_text(-170.0, -170.0)
    line = refused(
        *plan_args(city),
        "--no-fly",
        zone,
        "--home",
        home,
        *FAST,
        "--out",
        out,
        inputs=[city["buildings"], city["dem"], zone],
        out=out,
    )
    assert f"--home {home[:-1]}" in line or "home " in line
    assert "is inside a no-fly zone" in line and "building" not in line
