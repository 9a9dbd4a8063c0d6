"""CityJSON 3-D city models: reading, triangulation, footprints, ground, line of sight."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cityjson_fixtures import box, gable, prism, winding_number, write_cityjson
from conftest import DEFAULT_ORIGIN, shared_file, write_dem

from geotrack.errors import InputError
from geotrack.io.cityjson import is_cityjson_path, read_cityjson
from geotrack.io.report import LoadReport
from geotrack.world import World

OX, OY = DEFAULT_ORIGIN


def P(x, y, z):
    """Absolute point from local metres."""
    return [x + OX, y + OY, z]


def _closed(model, obj: int, inside, outside) -> bool:
    """The object's triangles enclose ``inside`` once and ``outside`` not at all."""
    tri = model.triangles[model.triangle_object == obj]
    w = winding_number(model.vertices, tri, np.array([P(*p) for p in inside + outside]))
    return bool(
        np.allclose(w[: len(inside)], 1.0, atol=1e-9) and np.allclose(w[len(inside) :], 0.0)
    )


def test_gable_roof_blocks_only_under_the_ridge_side(tmp_path):
    # 10 m wide (x 0..10), 20 m long, eaves at 6 m, ridge at 10 m along x = 5.
    house = ("house", "Building", [("2.2", gable(0, 0, 10, 20, 6, 10))], {})
    path = write_cityjson(tmp_path, [house])
    model = read_cityjson(path)
    assert _closed(model, 0, [(5, 10, 3), (5, 10, 9.5), (1, 1, 6.5)], [(1, 10, 8), (5, 10, 11)])
    world = World.from_files(path)
    assert world.ground_kind == "model ground"
    np.testing.assert_allclose(world.buildings[["ground_m", "top_m"]].to_numpy(), [[0.0, 10.0]])

    # Segments along the ridge (y from -10 to 30) at 8 m: the roof is 6 + 4 (1 - |x - 5| / 5)
    # high, so above the eave (6 m) but below the ridge they are blocked only for
    # |x - 5| < 2.5 (the ridge's side), clear nearer the eaves.
    xs = np.array([0.5, 1.5, 2.4, 2.6, 4.0, 5.0, 6.0, 7.4, 7.6, 9.0])
    a = np.array([P(x, -10, 8.0) for x in xs])
    b = np.array([P(x, 30, 8.0) for x in xs])
    roof = 6 + 4 * (1 - np.abs(xs - 5) / 5)
    np.testing.assert_array_equal(world.blocked(a, b), roof > 8.0)
    # A segment across the house above the ridge is clear, one below it blocked.
    assert world.blocked([P(-5, 10, 10.2)], [P(15, 10, 10.2)]).tolist() == [False]
    assert world.blocked([P(-5, 10, 9.8)], [P(15, 10, 9.8)]).tolist() == [True]


def test_courtyard_is_open_and_a_target_may_stand_in_it(tmp_path):
    outer = [(0, 0), (40, 0), (40, 40), (0, 40)]
    hole = [(10, 10), (10, 30), (30, 30), (30, 10)]  # clockwise
    path = write_cityjson(
        tmp_path, [("block", "Building", [("2.2", prism([outer, hole], 0.0, 15.0))], {})]
    )
    model = read_cityjson(path)
    assert _closed(model, 0, [(5, 20, 7), (35, 35, 1)], [(20, 20, 7), (50, 20, 7)])
    world = World.from_files(path)
    fp = world.buildings.geometry.iloc[0]
    assert len(fp.interiors) == 1 and fp.area == pytest.approx(1600 - 400)
    assert world.inside_building([20.0 + OX, 5.0 + OX], [20.0 + OY, 5.0 + OY]).tolist() == [
        False,
        True,
    ]
    ground = P(20, 20, 1.5)
    # Straight up out of the courtyard: clear; out through the block at a low angle: blocked.
    assert world.blocked([ground, ground], [P(20, 20, 100), P(80, 20, 20)]).tolist() == [
        False,
        True,
    ]
    # Steeply out over the inner wall (at x = 30 the line is at 1.5 + 10 * 3 = 31.5 m): clear.
    assert world.blocked([ground], [P(40, 20, 61.5)]).tolist() == [False]


def test_lifted_building_part_is_an_overhang(tmp_path):
    objects = [
        ("b", "Building", [], {"children": ["b-low", "b-high"]}),
        ("b-low", "BuildingPart", [("2.2", box(0, 0, 10, 10, 0, 10))], {"parents": ["b"]}),
        # 6 .. 10 m above the ground, reaching 8 m beyond the lower part.
        ("b-high", "BuildingPart", [("2.2", box(10, 0, 18, 10, 6, 10))], {"parents": ["b"]}),
    ]
    path = write_cityjson(tmp_path, objects)
    report = LoadReport()
    model = read_cityjson(path, report=report)
    assert report.read == 3 and report.skipped == {
        "CityJSON Building: no geometry (drawn by its parts)": 1
    }
    fp = model.footprints.set_index("id")
    assert fp.loc["b-high", ["ground_m", "min_height_m", "height_m"]].tolist() == [0.0, 6.0, 10.0]
    world = World.from_files(path)
    # Under the overhang (3 m up) a line of sight passes; at 8 m it is blocked.
    a, b = [P(14, -20, 3.0), P(14, -20, 8.0)], [P(14, 30, 3.0), P(14, 30, 8.0)]
    assert world.blocked(a, b).tolist() == [False, True]


def test_transform_and_template_instances(tmp_path):
    # One template (a 2 x 2 x 4 m box at the template origin), two instances:
    # the second scaled x 2 and rotated 90 degrees about z.
    faces, kinds = box(-1, -1, 1, 1, 0, 4)
    template_vertices, tidx = [], {}

    def index(p):
        key = tuple(float(c) for c in p)
        if key not in tidx:
            tidx[key] = len(template_vertices)
            template_vertices.append(list(key))
        return tidx[key]

    template = {
        "type": "Solid",
        "lod": "2",
        "boundaries": [[[[index(p) for p in ring] for ring in face] for face in faces]],
    }
    rot = [0, -2, 0, 0, 2, 0, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1]
    doc = {
        "type": "CityJSON",
        "version": "2.0",
        "metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/32633"},
        "transform": {"scale": [0.01, 0.01, 0.01], "translate": [OX, OY, 100.0]},
        "vertices": [[1000, 2000, 0], [5000, 2000, 0]],  # (10, 20, 100), (50, 20, 100)
        "geometry-templates": {"templates": [template], "vertices-templates": template_vertices},
        "CityObjects": {
            "kiosk1": {
                "type": "CityFurniture",
                "geometry": [
                    {
                        "type": "GeometryInstance",
                        "template": 0,
                        "boundaries": [0],
                        "transformationMatrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
                    }
                ],
            },
            "kiosk2": {
                "type": "CityFurniture",
                "geometry": [
                    {
                        "type": "GeometryInstance",
                        "template": 0,
                        "boundaries": [1],
                        "transformationMatrix": rot,
                    }
                ],
            },
        },
    }
    path = tmp_path / "templates.json"  # a plain .json: recognised by its content
    path.write_text(json.dumps(doc))
    assert is_cityjson_path(path)
    model = read_cityjson(path)
    fp = model.footprints.set_index("id")
    bounds = np.array([fp.loc[k].geometry.bounds for k in ("kiosk1", "kiosk2")]) - [OX, OY] * 2
    np.testing.assert_allclose(bounds, [(9, 19, 11, 21), (48, 18, 52, 22)], atol=1e-6)
    np.testing.assert_allclose(fp["top_m"], [104.0, 108.0])
    world = World.from_files(path)
    a = [P(10, 0, 103), P(10, 0, 105), P(51.5, 0, 107), P(52.5, 0, 107)]
    b = [P(10, 40, 103), P(10, 40, 105), P(51.5, 40, 107), P(52.5, 40, 107)]
    assert world.blocked(a, b).tolist() == [True, False, True, False]


CITY = [
    ("house", "Building", [("2.2", gable(0, 0, 10, 20, 6, 10))], {}),
    ("block", "Building", [("2.2", box(30, 0, 50, 15, 0, 25))], {}),
    ("tower", "Building", [("2.2", box(15, 30, 25, 40, 0, 60))], {}),
]


@pytest.mark.parametrize("version", ["1.0", "1.1", "2.0", "seq"])
def test_every_version_gives_the_same_world(tmp_path, version):
    reference = World.from_files(write_cityjson(tmp_path, CITY, "2.0", name="ref.city.json"))
    path = write_cityjson(tmp_path, CITY, version)
    assert is_cityjson_path(path)
    world = World.from_files(path)
    assert world.crs.to_epsg() == 32633 and len(world.buildings) == 3
    assert world.report.read == 3
    rng = np.random.default_rng(2)
    xy = rng.uniform(-20, 70, (2, 3000, 2)) + DEFAULT_ORIGIN
    a = np.column_stack([xy[0], np.full(3000, 1.5)])
    b = np.column_stack([xy[1], rng.uniform(5, 80, 3000)])
    blocked = world.blocked(a, b)
    assert 0.05 < blocked.mean() < 0.95
    np.testing.assert_array_equal(blocked, reference.blocked(a, b))


def test_lod_choice(tmp_path):
    lod12 = ("1.2", box(0, 0, 10, 20, 0, 10))  # a flat-roofed block up to the ridge
    lod22 = ("2.2", gable(0, 0, 10, 20, 6, 10))
    objects = [
        ("house", "Building", [lod12, lod22], {}),
        ("shed", "Building", [("1.2", box(30, 0, 34, 4, 0, 3))], {}),
    ]
    path = write_cityjson(tmp_path, objects)
    a, b = [P(1, -10, 8)], [P(1, 30, 8)]  # near the eave: only the LoD1.2 block is there
    assert World.from_files(path).blocked(a, b).tolist() == [False]  # highest = 2.2
    assert World.from_files(path, lod="1.2").blocked(a, b).tolist() == [True]
    world = World.from_files(path, lod="2.2")
    assert world.report.skipped == {"CityJSON Building: no LoD 2.2 geometry": 1}
    assert world.blocked(a, b).tolist() == [False]
    with pytest.raises(InputError, match="lod: expected"):
        World.from_files(path, lod="best")


def test_types_tunnels_and_counts(tmp_path):
    objects = [
        ("house", "Building", [("2", box(0, 0, 10, 10, 0, 10))], {}),
        ("tube", "Tunnel", [("2", box(20, 0, 30, 10, 0, 5))], {}),
        ("road", "Road", [("2", box(0, 20, 40, 25, 0, 0.1))], {}),
        ("bridge", "Bridge", [("2", box(40, 0, 45, 30, 8, 9))], {}),
    ]
    path = write_cityjson(tmp_path, objects)
    world = World.from_files(path)
    assert world.report.read == 4
    assert world.report.skipped == {
        "CityJSON Tunnel: tunnel (not an obstacle unless asked)": 1,
        "CityJSON Road: not an obstacle": 1,
    }
    assert sorted(world.buildings["type"]) == ["Bridge", "Building"]
    assert len(World.from_files(path, include_tunnels=True).buildings) == 3
    # The bridge deck (8-9 m) blocks at 8.5 m, not at 4 m (ground is the model's, 0 m).
    a, b = [P(42, -10, 8.5), P(42, -10, 4.0)], [P(42, 40, 8.5), P(42, 40, 4.0)]
    assert world.blocked(a, b).tolist() == [True, False]


def test_heights_absolute_and_dem_disagreement_counted(tmp_path):
    objects = [
        ("low", "Building", [("2", box(0, 0, 10, 10, 400, 410))], {}),
        ("high", "Building", [("2", box(30, 0, 40, 10, 412, 420))], {}),
    ]
    path = write_cityjson(tmp_path, objects)
    # Without a DEM the ground comes from the model: 400 m, not 0.
    world = World.from_files(path)
    assert world.ground_z(OX + 20, OY + 5) == pytest.approx(406.0, abs=0.01)  # between them
    assert world.ground_z(OX + 5, OY - 50) == pytest.approx(400.0, abs=0.01)
    dem = write_dem(tmp_path, lambda x, y: 400.0 + 0 * x + 0 * y, (-100, -100, 200, 200))
    on_dem = World.from_files(path, dem)
    np.testing.assert_allclose(on_dem.buildings["ground_m"], [400.0, 412.0])  # not re-based
    assert on_dem.report.warnings == {
        f"building base and {dem} disagree by more than 3 m (heights kept as given)": 1
    }


def test_bad_cityjson(tmp_path):
    bad = tmp_path / "bad.city.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match=r"bad\.city\.json: not a CityJSON file"):
        World.from_files(bad)
    v3 = tmp_path / "v3.city.json"
    v3.write_text(json.dumps({"type": "CityJSON", "version": "3.0", "CityObjects": {}}))
    with pytest.raises(InputError, match=r"version 3\.0 is not supported"):
        read_cityjson(v3)
    path = write_cityjson(tmp_path, CITY, "2.0", name="nocrs.city.json")
    doc = json.loads(path.read_text())
    del doc["metadata"]
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="no metadata.referenceSystem"):
        World.from_files(path)
    assert len(World.from_files(path, crs="EPSG:32633").buildings) == 3
    doc["CityObjects"]["house"]["geometry"][0]["boundaries"][0][0][0][0] = 10_000
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="refers to a vertex that does not exist"):
        read_cityjson(path, crs="EPSG:32633")


def _face_areas(path) -> float:
    """Total area (m²) of every surface of every object, by Newell's formula on the input."""
    doc = json.loads(path.read_text())
    t = doc["transform"]
    v = np.asarray(doc["vertices"], float) * t["scale"] + t["translate"]
    total = 0.0
    for obj in doc["CityObjects"].values():
        for g in obj.get("geometry", []):
            for face in g["boundaries"]:
                for k, ring in enumerate(face):
                    p = v[ring] - v[ring].mean(axis=0)
                    area = np.linalg.norm(np.cross(p, np.roll(p, -1, axis=0)).sum(axis=0)) / 2
                    total += area if k == 0 else -area
    return total


@pytest.mark.parametrize(
    ("name", "crs", "objects", "used"),
    [
        ("zurich_lod2_subset.city.json", None, 210, {"BuildingPart": 161}),
        ("rotterdam_lod2_subset.city.json", "EPSG:7415", 16, {"Building": 16}),
    ],
)
def test_shared_city_models(name, crs, objects, used):
    path = shared_file(name)
    report = LoadReport()
    model = read_cityjson(path, crs=crs, report=report)
    assert report.read == objects
    assert sum(model.counts.values()) == objects
    assert dict(model.footprints["type"].value_counts()) == used
    assert report.read == len(model.footprints) + sum(report.skipped.values())
    # Faithful triangulation: the triangles cover exactly the area of the input faces.
    v = model.vertices
    tri_area = np.linalg.norm(
        np.cross(v[model.triangles[:, 1]] - v[model.triangles[:, 0]],
                 v[model.triangles[:, 2]] - v[model.triangles[:, 0]]), axis=1
    ).sum() / 2  # fmt: skip
    assert tri_area == pytest.approx(_face_areas(path), rel=1e-6)  # faces nearly planar
    world = World.from_files(path, crs=crs)
    assert len(world.buildings) >= len(used) and world.ground_kind == "model ground"
    # The ground under each building is its lowest vertex, never z = 0 under a raised city.
    b = world.buildings
    centre = b.geometry.representative_point()
    z0 = world.ground_z(centre.x.to_numpy(), centre.y.to_numpy())
    assert np.all(np.abs(z0 - b["ground_m"].to_numpy()) < 15.0)
    if name.startswith("zurich"):
        assert world.buildings["ground_m"].min() > 390.0
        assert "EPSG:2056" in " ".join(world.report.notes)
    else:
        assert world.crs.to_epsg() == 28992
        with pytest.raises(InputError, match="no metadata.referenceSystem"):
            World.from_files(path)


def _closed_inputs(path) -> dict[str, bool]:
    """Per object: are its input faces a closed shell (every edge used twice, vertices
    merged by position)? An independent reading of the file's boundaries."""
    doc = json.loads(path.read_text())
    t = doc["transform"]
    v = np.round(np.asarray(doc["vertices"], float) * t["scale"] + t["translate"], 3)
    _, same = np.unique(v, axis=0, return_inverse=True)
    out = {}
    for oid, obj in doc["CityObjects"].items():
        edges = []
        for g in obj.get("geometry", []):
            for face in g["boundaries"]:
                for ring in face:
                    r = same.ravel()[ring]
                    edges += [tuple(sorted(e)) for e in zip(r, np.roll(r, -1), strict=True)]
        if edges:
            _, count = np.unique(np.array(edges), axis=0, return_counts=True)
            out[oid] = bool(np.all(count == 2))
    return out


@pytest.mark.parametrize(
    ("name", "crs"),
    [("zurich_lod2_subset.city.json", None), ("rotterdam_lod2_subset.city.json", "EPSG:7415")],
)
def test_closed_inputs_triangulate_to_closed_surfaces(name, crs):
    path = shared_file(name)
    model = read_cityjson(path, crs=crs)
    closed = _closed_inputs(path)
    rng = np.random.default_rng(0)
    checked = 0
    for row, oid in enumerate(model.footprints["id"]):
        if not closed.get(oid):
            continue
        tri = model.triangles[model.triangle_object == row]
        v = model.vertices[np.unique(tri)]
        w = winding_number(model.vertices, tri, rng.uniform(v.min(0), v.max(0), (40, 3)))
        np.testing.assert_allclose(w, np.round(w), atol=1e-6)  # closed: 0 outside, 1 inside
        assert set(np.round(w)) <= {0.0, 1.0}
        checked += 1
    assert checked == sum(closed.values())  # (Zurich: a few parts; Rotterdam's are open)
