"""The World's record of its inputs (geotrack.world.source) and hand-edited plan.json inputs.

The record round trip: a World built from files records every argument and
file (size and SHA-256 computed here independently), pickles, rebuilds the
same World, and plan.json's ``inputs`` reads back as the same record. Then
issue 26's hand-edited plans for ``replan`` and ``visibility --plan``: each
is exit 2 with one stderr line naming the plan.json key, the inputs and a
previous run's outputs unchanged (SHA-256).
"""

from __future__ import annotations

import hashlib
import inspect
import json
import pickle
from pathlib import Path

import pytest
from conftest import sha256_of, write_box_city, write_dem
from test_cli_plan import BOXES, CRS, GROUND, ORIGIN, _one_line_error, city, plan_args, run

from geotrack.errors import InputError
from geotrack.export.plan_inputs import PlanInputs
from geotrack.world import World
from geotrack.world.loading import from_files
from geotrack.world.source import FILE_ARGUMENTS, OPTIONS, InputFile, WorldSource

__all__ = ["city"]  # the fixture, imported for these tests


def test_the_record_names_every_argument_of_from_files() -> None:
    parameters = set(inspect.signature(from_files).parameters) - {"cls"}
    assert parameters == set(FILE_ARGUMENTS) | set(OPTIONS)


def test_a_world_records_its_files_and_rebuilds_from_them(city: dict[str, Path]) -> None:
    world = World.from_files(city["buildings"], city["dem"], default_height=12.0)
    source = world.source
    assert source is not None and dict(source.options)["default_height"] == 12.0
    for key in ("buildings", "dem"):
        rec = dict(source.files)[key]
        data = city[key].read_bytes()
        assert rec == InputFile(str(city[key]), str(city[key].resolve()), len(data),
                                hashlib.sha256(data).hexdigest())  # fmt: skip
    assert pickle.loads(pickle.dumps(source)) == source and hash(source) == hash(
        pickle.loads(pickle.dumps(source))
    )
    again = World.from_source(source)
    assert again.source == source and again.n_triangles == world.n_triangles
    files, options = source.to_document()
    back = WorldSource.from_document(json.loads(json.dumps(files)),
                                     json.loads(json.dumps(options)), "doc")  # fmt: skip
    assert back == source


def test_a_changed_file_is_refused_by_checked(city: dict[str, Path], tmp_path: Path) -> None:
    dem = tmp_path / "dem.tif"
    dem.write_bytes(city["dem"].read_bytes())
    source = WorldSource.of(buildings=city["buildings"], dem=dem)
    assert source.checked("p") == source
    dem.write_bytes(dem.read_bytes() + b"\0")
    with pytest.raises(InputError, match="has changed since the plan was made"):
        source.checked("p")
    dem.unlink()
    with pytest.raises(InputError, match="not found"):
        source.checked("p")


@pytest.fixture(scope="module")
def planned_city(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """``test_cli_plan``'s city and one plan of it, made once for the module."""
    d = tmp_path_factory.mktemp("planned")
    buildings = write_box_city(d, BOXES, crs=CRS, origin=ORIGIN, out_crs="EPSG:4326")
    dem = write_dem(d, GROUND, (-500, -500, 500, 500), res=10.0, crs=CRS, origin=ORIGIN)
    place = {"buildings": buildings, "dem": dem, "dir": d}
    result = run(*plan_args(place, d / "first"))
    assert result.exit_code == 0, result.output
    return place | {"plan": d / "first" / "plan.json"}


@pytest.fixture
def planned(planned_city: dict[str, Path]) -> Path:
    return planned_city["plan"]


def test_plan_json_inputs_are_the_worlds_record(planned: Path) -> None:
    doc = json.loads(planned.read_text())
    recorded = PlanInputs.from_document(doc, "p")
    world = World.from_source(recorded.world.checked("p"))
    assert dict(recorded.world.files) == dict(world.source.files)
    assert set(doc["inputs"]["world"]) == set(OPTIONS)  # every from_files argument
    assert recorded.files == {}  # no roads, no-fly zones or basemap


EDITS = [
    (lambda d: d["inputs"]["world"].update(height=10), "inputs.world.height"),
    (lambda d: d["inputs"]["world"].update(default_height="10"), "inputs.world.default_height"),
    (lambda d: d["inputs"]["world"].update(storey_height=None), "inputs.world.storey_height"),
    (lambda d: d["inputs"]["world"].update(around="-73.99,40.73"), "inputs.world.around"),
    (lambda d: d["inputs"]["world"].update(around=[1.0]), "inputs.world.around"),
    (lambda d: d["inputs"]["world"].update(bbox=[0, 0, "1", 1]), "inputs.world.bbox"),
    (lambda d: d["inputs"]["world"].update(include_tunnels="no"), "inputs.world.include_tunnels"),
    (lambda d: d["inputs"]["files"]["dem"].update(given=None), "inputs.files.dem.given"),
    (lambda d: d["inputs"]["files"]["dem"].update(resolved=7), "inputs.files.dem.resolved"),
    (lambda d: d["inputs"]["files"]["dem"].update(size="12"), "inputs.files.dem.size"),
    (lambda d: d["inputs"]["files"]["buildings"].update(sha256=None), "inputs.files.buildings"),
    (lambda d: d["inputs"]["files"].update(buildings="city.geojson"), "inputs.files.buildings"),
    (lambda d: d["inputs"]["files"].update(lidar={}), "inputs.files.lidar"),
    (lambda d: d["inputs"].update(world=[]), "inputs.world"),
    (lambda d: d["target"].update(x=float("nan")), "target.x"),
    (lambda d: d["target"].update(y="north"), "the target is not a pair of numbers"),
    (lambda d: d["inputs"]["plan_config"].update(target_height_m="1.5"), "target_height_m"),
]


@pytest.mark.parametrize(("edit", "named"), EDITS)
@pytest.mark.parametrize("command", ["replan", "visibility"])
def test_a_hand_edited_plan_is_exit_2_naming_the_key(
    planned_city: dict[str, Path], tmp_path: Path, edit, named: str, command: str
) -> None:
    """Issue 26 (classes 1 and 2): TypeError / exit 0 before; now one line, nothing changed."""
    if command == "visibility" and ("target" in named or "plan_config" in named):
        pytest.skip("visibility --plan maps the orbit: the target and planner options are replan's")
    city, planned = planned_city, planned_city["plan"]
    doc = json.loads(planned.read_text())
    edit(doc)
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(doc))
    previous = sorted(p for p in planned.parent.iterdir())
    before = sha256_of(city["buildings"], city["dem"], edited, *previous)
    out = planned.parent if command == "replan" else planned.parent / "map.tif"
    args = (["replan", edited, "--out", out] if command == "replan" else
            ["visibility", "--plan", edited, "--around", "40", "--resolution", "10",
             "--n-theta", "4", "--out", out])  # fmt: skip
    line = _one_line_error(run(*args))
    assert str(edited) in line and named in line, line
    assert sha256_of(*before) == before  # inputs and the previous run's outputs
    assert sorted(p for p in planned.parent.iterdir()) == previous


def test_a_missing_file_or_a_dataset_folder_is_recorded_or_refused(tmp_path):
    from geotrack.errors import InputError
    from geotrack.world.source import InputFile

    with pytest.raises(InputError, match=r"nope\.tif: no such file"):
        InputFile.record(tmp_path / "nope.tif")
    gdb = tmp_path / "city.gdb"  # a FileGDB is a folder of files
    gdb.mkdir()
    (gdb / "a.gdbtable").write_bytes(b"abc")
    (gdb / "b.gdbx").write_bytes(b"de")
    first = InputFile.record(gdb)
    assert first.size == 5 and len(first.sha256) == 64
    (gdb / "b.gdbx").write_bytes(b"dE")  # same size, other bytes: another record
    assert InputFile.record(gdb).sha256 != first.sha256
