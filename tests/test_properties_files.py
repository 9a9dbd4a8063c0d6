"""Issue 26: the property-based boundary suite, extended to the files geotrack reads.

Hypothesis edits valid documents (CityJSON 1.0 / 1.1 / 2.0 and CityJSONSeq, GeoJSON
target tracks, mesh sidecars: :mod:`hostile`) and draws DSM rasters (random dtype,
orientation, declared or undeclared no-data, infinite and implausible cells, band
count). The properties, whatever the input:

- the reader returns a consistent result (finite vertices, indices in range, a track
  with increasing times) or refuses it with one :class:`~geotrack.errors.InputError`
  naming the file; the CLI answers (exit 0) or refuses in exactly one line (exit 2);
- a repair is counted: every DSM cell that is infinite or beyond the plausible heights
  and not declared no-data is counted in the load report, exactly;
- the input file is unchanged (SHA-256), this process's memory grows by less than
  :data:`hostile.MEMORY_BOUND` while it is read (psutil), and no child process is left.

Kept fast: small documents, in-process CliRunner calls, small ``max_examples`` (the
repeatable profile of ``conftest.py``); the longer fuzzing runs of the issue used the
same strategies with ``HYPOTHESIS_PROFILE=explore`` and more examples (:data:`SCALE`).
"""

from __future__ import annotations

import functools
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import rasterio
from cityjson_fixtures import box, write_cityjson
from click.testing import CliRunner
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, sha256_of
from geotrack_cli.main import cli
from hostile import MEMORY_BOUND, apply, mutations, one_line_or_success, watching
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from pyproj import CRS
from rasterio.transform import Affine

from geotrack.errors import InputError
from geotrack.io.cityjson import read_cityjson
from geotrack.io.mesh_files import georeference
from geotrack.io.rasters import PLAUSIBLE_HEIGHT_M
from geotrack.io.tracks import read_track

#: Examples per property: a few dozen in ``make test``; ``GEOTRACK_FUZZ_SCALE=20`` (with
#: ``HYPOTHESIS_PROFILE=explore``) for a longer fuzzing run of the same strategies.
SCALE = int(os.environ.get("GEOTRACK_FUZZ_SCALE", "1"))
PROFILE = settings(
    max_examples=30 * SCALE,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
CLI_PROFILE = settings(PROFILE, max_examples=12 * SCALE)
OBJECTS = [
    ("b1", "Building", [("2.2", box(30, -40, 60, 40, 0, 35))], {}),
    ("b2", "BuildingPart", [("1.2", box(-70, 20, -30, 50, 0, 20))], {"parents": ["b1"]}),
]


@functools.cache
def base_cityjson(version: str) -> dict:
    """A valid two-object model of ``version`` as a parsed document."""
    folder = Path(tempfile.mkdtemp())
    return json.loads(write_cityjson(folder, OBJECTS, version).read_text())


@functools.cache
def base_seq() -> list[dict]:
    """The lines of a valid CityJSONSeq model, parsed."""
    folder = Path(tempfile.mkdtemp())
    return [
        json.loads(line) for line in write_cityjson(folder, OBJECTS, "seq").read_text().splitlines()
    ]


def check_model(model, path: Path) -> None:
    """What a model read from any file must hold."""
    assert np.isfinite(model.vertices).all()
    if len(model.triangles):
        assert model.triangles.min() >= 0 and model.triangles.max() < len(model.vertices)
    assert len(model.triangle_object) == len(model.triangles)
    assert np.isfinite(model.footprints[["base_m", "top_m"]].to_numpy(float)).all()


def read_or_refuse(read, path: Path):
    """``read(path)``, or None when refused with an InputError naming ``path``; the file
    unchanged and the memory growth bounded either way."""
    before = sha256_of(path)
    with watching() as watch:
        try:
            result = read(path)
        except InputError as exc:
            assert str(exc).startswith(str(path)), str(exc)
            assert "\n" not in str(exc)
            event("refused")
            result = None
        else:
            event("read")
    assert sha256_of(path) == before
    assert watch.growth < MEMORY_BOUND and not watch.left
    return result


@PROFILE
@given(st.sampled_from(["1.0", "1.1", "2.0"]).flatmap(
    lambda v: st.tuples(st.just(v), mutations(base_cityjson(v)))))  # fmt: skip
def test_edited_cityjson_is_read_consistently_or_refused_naming_the_file(case) -> None:
    version, edits = case
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.city.json"
        path.write_text(apply(base_cityjson(version), edits))
        model = read_or_refuse(lambda p: read_cityjson(p, crs=DEFAULT_CRS), path)
        if model is not None:
            check_model(model, path)


@PROFILE
@given(st.integers(0, 2).flatmap(lambda i: st.tuples(st.just(i), mutations(base_seq()[i]))))
def test_edited_cityjsonseq_is_read_consistently_or_refused_naming_the_line(case) -> None:
    line, edits = case
    lines = [json.dumps(doc) for doc in base_seq()]
    lines[line] = apply(base_seq()[line], edits)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.city.jsonl"
        path.write_text("\n".join(lines) + "\n")
        model = read_or_refuse(read_cityjson, path)
        if model is not None:
            check_model(model, path)


@CLI_PROFILE
@given(mutations(base_cityjson("2.0")))
def test_cli_answers_or_refuses_an_edited_cityjson_in_one_line(edits) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.city.json"
        path.write_text(apply(base_cityjson("2.0"), edits))
        before = sha256_of(path)
        with watching() as watch:
            result = CliRunner().invoke(cli, ["info", "--buildings", str(path), "--json"])
        line = one_line_or_success(result)
        event("refused" if line else "answered")
        if line is None:
            summary = json.loads(result.stdout)
            assert summary["n_triangles"] >= 0
            assert all(np.isfinite(list(summary["extent_lonlat"].values())))
        else:
            assert str(path) in line
        assert sha256_of(path) == before
        assert watch.growth < MEMORY_BOUND and not watch.left


TRACK = {
    "type": "FeatureCollection",
    "crs": {"type": "name", "properties": {"name": DEFAULT_CRS}},
    "features": [
        {
            "type": "Feature",
            "properties": {"vehicle": "target", "times_s": [0.0, 10.0, 25.0]},
            "geometry": {
                "type": "LineString",
                "coordinates": [
                    [DEFAULT_ORIGIN[0] + x, DEFAULT_ORIGIN[1] + y]
                    for x, y in [(-100.0, -60.0), (0.0, -60.0), (100.0, -50.0)]
                ],
            },  # fmt: skip
        }
    ],
}


@PROFILE
@given(mutations(TRACK), st.sampled_from([None, 5.0]))
def test_edited_geojson_track_is_read_consistently_or_refused_naming_the_file(edits, speed):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "track.geojson"
        path.write_text(apply(TRACK, edits))
        crs = CRS.from_user_input(DEFAULT_CRS)
        track = read_or_refuse(lambda p: read_track(p, crs, speed_mps=speed), path)
        if track is not None:
            assert np.isfinite(track.xy).all() and np.isfinite(track.times_s).all()
            assert track.times_s[0] == 0.0 and (np.diff(track.times_s) > 0).all()


SIDECAR = {
    "file": "m.glb",
    "crs": DEFAULT_CRS,
    "crs_wkt": CRS.from_user_input(DEFAULT_CRS).to_wkt(),
    "frame": "local",
    "origin": [DEFAULT_ORIGIN[0], DEFAULT_ORIGIN[1], 0.0],
    "axes": "glTF Y-up: x = east, y = up, z = -north (metres)",
}


@PROFILE
@given(mutations(SIDECAR))
def test_edited_mesh_sidecar_is_read_or_refused_naming_the_sidecar(edits) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        mesh = Path(tmp) / "m.glb"
        mesh.write_bytes(b"")  # georeference() reads only the sidecar
        sidecar = Path(tmp) / "m.glb.json"
        sidecar.write_text(apply(SIDECAR, edits))
        before = sha256_of(sidecar)
        try:
            ref = georeference(mesh)
        except InputError as exc:
            assert str(exc).startswith(str(sidecar)) and "\n" not in str(exc), str(exc)
            event("refused")
        else:
            event("read")
            assert ref.crs.is_projected and np.isfinite(ref.origin).all()
            assert ref.origin.shape == (3,) and ref.up in ("y", "z")
        assert sha256_of(sidecar) == before


#: Values put into DSM cells: no-data values files often leave undeclared, infinities, NaN.
ODD_VALUES = [np.nan, np.inf, -np.inf, -32768.0, -9999.0, 1e30, 3.4e38, -3.4e38]


@st.composite
def dsm_rasters(draw) -> dict:
    """A small DSM: dtype, orientation, declared no-data, odd cells, band count."""
    dtype = draw(st.sampled_from(["float32", "float64", "int16", "int32"]))
    rows, cols = draw(st.integers(6, 14)), draw(st.integers(6, 14))
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    z = 100.0 + rng.uniform(0, 3, (rows, cols))
    z[2:4, 2:5] += 25.0  # a building
    values = ODD_VALUES if dtype.startswith("float") else [-32768.0, -9999.0]
    odd = draw(st.lists(st.tuples(st.integers(0, rows - 1), st.integers(0, cols - 1),
                                  st.sampled_from(values)), max_size=12))  # fmt: skip
    for r, c, v in odd:
        z[r, c] = v
    nodata = draw(
        st.sampled_from([None, -9999.0] + ([np.nan] if dtype.startswith("float") else []))
    )
    return {
        "z": z.astype(dtype),
        "dtype": dtype,
        "south_up": draw(st.booleans()),
        "nodata": nodata,
        "bands": draw(st.sampled_from([1, 1, 1, 3])),
    }


def write_dsm_raster(path: Path, spec: dict, res: float = 5.0) -> None:
    z = spec["z"]
    rows, cols = z.shape
    x0, y1 = DEFAULT_ORIGIN[0] - 30.0, DEFAULT_ORIGIN[1] + 30.0
    transform = Affine(res, 0.0, x0, 0.0, -res, y1)
    if spec["south_up"]:
        z = z[::-1]
        transform = Affine(res, 0.0, x0, 0.0, res, y1 - rows * res)
    data = np.repeat(z[None], spec["bands"], axis=0)
    profile = {"driver": "GTiff", "width": cols, "height": rows, "count": spec["bands"],
               "dtype": spec["dtype"], "crs": DEFAULT_CRS, "transform": transform}  # fmt: skip
    if spec["nodata"] is not None:
        profile["nodata"] = spec["nodata"]
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(data)


def undeclared_odd_cells(spec: dict) -> int:
    """The cells the reader must take as no-data and count: infinite or beyond
    :data:`PLAUSIBLE_HEIGHT_M`, and not the declared no-data value (by NumPy, here)."""
    z = spec["z"].astype(float)
    declared = np.zeros(z.shape, bool)
    if spec["nodata"] is not None:
        nd = float(np.asarray(spec["nodata"], dtype=spec["dtype"]))
        declared = np.isnan(z) if np.isnan(nd) else z == nd
    lo, hi = PLAUSIBLE_HEIGHT_M
    with np.errstate(invalid="ignore"):
        odd = np.isinf(z) | (np.isfinite(z) & ((z < lo) | (z > hi)))
    return int((odd & ~declared).sum())


@CLI_PROFILE
@given(dsm_rasters())
def test_dsm_rasters_are_read_with_every_repair_counted_or_refused_in_one_line(spec) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "dsm.tif"
        write_dsm_raster(path, spec)
        before = sha256_of(path)
        with watching() as watch:
            result = CliRunner().invoke(cli, ["info", "--dsm", str(path), "--json"])
        line = one_line_or_success(result)
        assert sha256_of(path) == before
        assert watch.growth < MEMORY_BOUND and not watch.left
    if spec["bands"] != 1:
        assert line is not None and "bands" in line
        return
    if line is not None:
        event("refused")
        assert str(path) in line
        return
    event("read")
    repaired = json.loads(result.stdout)["report"]["repaired"]
    counted = sum(n for reason, n in repaired.items() if "taken as no-data" in reason)
    assert counted == undeclared_odd_cells(spec), repaired


#: Columns of a checkpoint part in the property below (an item number and a value).
PART_COLUMNS = ["item", "value"]


@st.composite
def damaged_parts(draw) -> tuple[str, object]:
    """How a checkpoint part is damaged: cut at a byte, bytes overwritten, or replaced by a
    readable table of other columns or types."""
    how = draw(st.sampled_from(["cut", "overwrite", "table"]))
    if how == "cut":
        return how, draw(st.floats(0.0, 0.999))
    if how == "overwrite":
        return how, draw(st.lists(st.tuples(st.floats(0.0, 0.999), st.binary(min_size=1,
                                                                              max_size=8)),
                                  min_size=1, max_size=4))  # fmt: skip
    columns = draw(st.lists(st.sampled_from(["item", "value", "other"]), min_size=1,
                            max_size=3, unique=True))  # fmt: skip
    kinds = {c: draw(st.sampled_from(["int", "float", "text", "nan"])) for c in columns}
    return how, kinds


@PROFILE
@given(damaged_parts())
def test_a_damaged_checkpoint_part_is_used_whole_or_named_never_raised(damage) -> None:
    import pandas as pd

    from geotrack.batch.checkpoints import PARTS, Checkpoints

    how, what = damage
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        store = Checkpoints(out, "item", {"part": PART_COLUMNS}, "test run")
        good = pd.DataFrame({"item": [0, 1, 2], "value": [0.5, 1.5, 2.5]})
        (out / PARTS).mkdir()
        good.iloc[:1].to_parquet(out / PARTS / "part-0000000.parquet", index=False)
        part = out / PARTS / "part-0000001.parquet"
        good.iloc[1:].to_parquet(part, index=False)
        data = bytearray(part.read_bytes())
        if how == "cut":
            data = data[: int(what * len(data))]
        elif how == "overwrite":
            for at, chunk in what:
                i = int(at * len(data))
                data[i : i + len(chunk)] = chunk
        else:
            values = {"int": [1, 2], "float": [1.5, 2.5], "text": ["1", "2"], "nan": [np.nan] * 2}
            data = bytearray()
            pd.DataFrame({c: values[k] for c, k in what.items()}).to_parquet(part, index=False)
        if data:
            part.write_bytes(bytes(data))
        elif how != "table":
            part.write_bytes(b"")
        before = sha256_of(part)
        rows = store.read()
        assert sha256_of(part) == before
        assert list(rows.columns) == PART_COLUMNS
        if store.bad:
            event("named")
            assert list(store.bad) == [f"{PARTS}/{part.name}"]
            assert rows["item"].tolist() == [0]  # the good part only: its chunk is redone
        else:
            event("used")
            assert pd.api.types.is_integer_dtype(rows["item"]) and (rows["item"] >= 0).all()


@functools.cache
def planned_city() -> tuple[Path, dict]:
    """A plan of the box city (small: 30 ground samples, 12 waypoints): its folder, plan.json."""
    from conftest import write_box_city, write_dem
    from pyproj import Transformer

    folder = Path(tempfile.mkdtemp())
    boxes = np.array([[40, -30, 50, 30, 25.0], [-60, 20, -40, 40, 15.0]])
    city = write_box_city(folder, boxes)
    dem = write_dem(folder, lambda x, y: 10.0 + 0 * x * y, (-300, -300, 300, 300))
    lon, lat = Transformer.from_crs(DEFAULT_CRS, "EPSG:4326", always_xy=True).transform(
        *DEFAULT_ORIGIN
    )
    result = CliRunner().invoke(cli, ["plan", "--buildings", str(city), "--dem", str(dem),
                                      "--target", f"{lon},{lat}", "--n-ground", "30",
                                      "--n-theta", "12", "--out", str(folder / "p")])  # fmt: skip
    assert result.exit_code == 0, result.output
    return folder, json.loads((folder / "p" / "plan.json").read_text())


#: The parts of plan.json that ``visibility --plan`` and ``replan`` read.
PLAN_READ = ("target", "crs", "n_uavs", "radius_m", "altitude_m", "phases_deg", "direction",
             "shape", "n_theta", "target_height_m", "centre", "sensor", "inputs",
             "format_version")  # fmt: skip


@settings(PROFILE, max_examples=8 * SCALE)
@given(st.data())
def test_cli_maps_or_refuses_a_hand_edited_plan_json_in_one_line(data) -> None:
    folder, doc = planned_city()
    edits = data.draw(mutations({k: doc[k] for k in PLAN_READ if k in doc}))
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        edited = Path(tmp) / "plan.json"
        edited.write_text(apply(doc, edits))
        inputs = [edited, *(Path(f["resolved"]) for f in doc["inputs"]["files"].values())]
        before = sha256_of(*inputs)
        out = Path(tmp) / "map.tif"
        with watching() as watch:
            result = CliRunner().invoke(cli, ["visibility", "--plan", str(edited), "--around",
                                              "30", "--resolution", "15", "--n-theta", "6",
                                              "--out", str(out)])  # fmt: skip
        line = one_line_or_success(result)
        event("refused" if line else "mapped")
        if line is not None:
            assert not out.exists()
        assert sha256_of(*inputs) == before
        assert watch.growth < MEMORY_BOUND and not watch.left
