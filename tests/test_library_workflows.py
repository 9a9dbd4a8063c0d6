"""The CLI's workflows as library calls, and the README's Python API lines, run as written.

The README's lines are read from README.md itself (its "Python API" section),
so they cannot drift from what is tested; they run in a scratch folder that
sees the bundled ``data/``. Their results are checked against independent
ways to the same numbers: the files written, the plan.json the command writes,
the map of ``geotrack visibility --plan``.
"""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import numpy as np
import pytest
import rasterio
from conftest import DEMO_CITY, REPO_ROOT

from geotrack.export.plan_json import read_plan_json
from geotrack.maps.orbits import MapOrbit
from geotrack.maps.steps import MapSteps

README = REPO_ROOT / "README.md"
CLI = REPO_ROOT / "cli"


def python_api_blocks() -> list[str]:
    """The ```python blocks of the README's "Python API" section, in order."""
    text = README.read_text(encoding="utf-8")
    section = text[text.index("### Python API") :]
    section = section[: section.index("\n### ", 5)]
    return re.findall(r"```python\n(.*?)```", section, re.S)


@pytest.fixture(scope="module")
def namespace(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The README's World, planning and mapping lines, run in a scratch folder."""
    if not DEMO_CITY.is_file():
        pytest.skip("no demo data")
    blocks = python_api_blocks()
    assert len(blocks) == 4, "the README's Python API: World, planning, mapping, simulating"
    work = tmp_path_factory.mktemp("readme")
    (work / "data").symlink_to(REPO_ROOT / "data")
    names: dict = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(work)
        for block in blocks[:3]:
            exec(compile(block, str(README), "exec"), names)
    return names | {"__work__": work}


def test_the_readme_plans_as_geotrack_plan_does(namespace: dict) -> None:
    work, run = namespace["__work__"], namespace["run"]
    doc = read_plan_json(work / "my-plan" / "plan.json")
    assert doc == json.loads(json.dumps(run.document()))  # the file is the run's document
    assert doc["n_uavs"] == 2 and doc["radius_m"] == 150.0 and doc["seed"] == 1
    assert set(doc["inputs"]["files"]) == {"buildings", "dem"}
    assert run.summary.splitlines()[-1].startswith("wrote    ")
    assert sorted(Path(p).name for p in run.files.values()) == sorted(
        f["name"] for f in json.loads((work / "my-plan" / "manifest.json").read_text())["files"]
    )


def test_the_readme_map_is_the_map_of_the_plan_json(namespace: dict) -> None:
    """The map of a Plan object is the map of its plan.json (visibility --plan)."""
    work, world, values = namespace["__work__"], namespace["world"], namespace["values"]
    doc = read_plan_json(work / "my-plan" / "plan.json")
    from_file = MapSteps.of_orbits([MapOrbit.from_plan(doc, world, "plan.json")])
    steps = namespace["steps"]
    np.testing.assert_allclose(steps.waypoints, from_file.waypoints, atol=1e-6)
    assert steps.seen == from_file.seen and steps.tags.keys() == from_file.tags.keys()
    with rasterio.open(work / "my-map.tif") as ds:
        np.testing.assert_array_equal(ds.read(1), values)
    finite = values[np.isfinite(values)]
    assert namespace["summary"]["mean"] == pytest.approx(float(finite.mean()), rel=1e-6)


@pytest.mark.slow  # a local Dask cluster of two processes and two missions per strategy
def test_the_readme_simulates_and_evaluates(namespace: dict) -> None:
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(namespace["__work__"])
        exec(compile(python_api_blocks()[3], str(README), "exec"), namespace)
    result, sim = namespace["result"], namespace["sim"]
    assert len(result.table) == 4 and (result.table["status"] == "ok").all()
    seen = sim.metrics()["strategies"]["horizon"]["fraction_seen"]
    assert 0.0 <= seen <= 1.0
    assert (namespace["__work__"] / "my-evaluation" / "metrics.json").is_file()


def test_no_numpy_in_the_cli() -> None:
    """The CLI only parses, calls one library function and prints (docs/architecture.md)."""
    for path in sorted(CLI.glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            assert not any(n.split(".")[0] == "numpy" for n in names), path.name
