"""The notebooks: stored with their outputs, and run end to end (nbclient, kernel python3 of
this venv, cwd notebooks/)."""

from __future__ import annotations

import base64
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from geotrack.experiments.scenarios import random_scenario

pytestmark = pytest.mark.slow  # executes every notebook

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = REPO / "notebooks"
SHARED = REPO.parent / "shared" / "data"
BERLIN = SHARED / "berlin_prenzlauer_berg.geojson"
SMALL_PLAN = "N_GROUND = 200\nN_THETA = 24\n"


def _execute(name: str, overrides: str) -> nbformat.NotebookNode:
    """Run notebook ``name`` with ``overrides`` injected after its parameters cell."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    (at,) = [i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", [])]
    injected = nbformat.v4.new_code_cell(overrides)
    injected.metadata["tags"] = ["injected-parameters"]
    nb.cells.insert(at + 1, injected)
    NotebookClient(
        nb,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOKS)}},
    ).execute()  # raises CellExecutionError on the first failing cell
    return nb


def _text(nb: nbformat.NotebookNode) -> str:
    """Everything the cells printed or displayed as text."""
    out = []
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            out.append(o.get("text", ""))
            out.append(o.get("data", {}).get("text/plain", ""))
            out.append(o.get("data", {}).get("text/markdown", ""))
    return "\n".join(out)


def _has_png(nb: nbformat.NotebookNode) -> bool:
    return any("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))


#: Largest stored figure (bytes of PNG) and notebook file (bytes).
MAX_PNG_BYTES = 150_000
MAX_NOTEBOOK_BYTES = 600_000


@pytest.mark.parametrize("path", sorted(NOTEBOOKS.glob("*.ipynb")), ids=lambda p: p.name)
def test_committed_with_their_outputs(path):
    """Stored as ``make notebooks`` writes them: every cell run in order, figures small."""
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and [c.execution_count for c in code] == list(range(1, len(code) + 1))
    assert sum("parameters" in c.metadata.get("tags", []) for c in code) == 1
    outputs = [o for c in code for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    pngs = [
        base64.b64decode(o.data["image/png"]) for o in outputs if "image/png" in o.get("data", {})
    ]
    assert pngs and all(p[:4] == b"\x89PNG" and len(p) <= MAX_PNG_BYTES for p in pngs)
    assert path.stat().st_size <= MAX_NOTEBOOK_BYTES
    text = _text(nb)
    assert str(REPO) not in text and "/tmp/" not in text  # no path of the machine that ran it


def test_quickstart(tmp_path):
    out = tmp_path / "quickstart"
    nb = _execute("01_quickstart.ipynb", SMALL_PLAN + f"OUT = {str(out)!r}\n")
    assert {"plan.json", "orbits.geojson", "plan.png", "report.html"} <= {
        p.name for p in out.iterdir()
    }
    assert len(list(out.glob("*.plan"))) == 2  # one QGroundControl mission per UAV
    assert _has_png(nb)


def test_paper_montecarlo(tmp_path):
    out = tmp_path / "mc"
    overrides = (
        "N_SCENARIOS = 2\nMETHODS = ('paper',)\nLOS = ('exact', 'approx')\n"
        "PLAN_SETTINGS = {'n_ground': 200, 'n_theta': 24, 'n_roof': 400}\n"
        f"OUT = {str(out)!r}\n"
    )
    nb = _execute("02_paper_montecarlo.ipynb", overrides)
    assert (out / "scenarios.parquet").is_file() and (out / "summary.md").is_file()
    text = _text(nb)
    assert "13,470" in text and "geotrack paper / approx" in text
    assert _has_png(nb)


@pytest.mark.parametrize("source", ["shared", "demo", "generated"])
def test_real_city(source, tmp_path):
    """The real-city notebook on Berlin (when present), the demo city, and a map made here."""
    if source == "shared" and not BERLIN.is_file():
        pytest.skip(f"{BERLIN} not available")
    overrides = SMALL_PLAN
    zone = "33N"  # Berlin, and the random scenarios
    if source == "demo":
        zone = "11N"  # the demo city lies in Nevada
        overrides += "BUILDINGS = Path('../data/demo_city.geojson')\n"
        overrides += "DEM = Path('../data/demo_dem.tif')\n"
    elif source == "generated":
        paths = random_scenario(5, 0, terrain=True).write(tmp_path)
        overrides += f"BUILDINGS = Path({str(paths['buildings'])!r})\n"
        overrides += f"DEM = Path({str(paths['dem'])!r})\n"
    nb = _execute("03_real_city.ipynb", overrides)
    text = _text(nb)
    assert "kept" in text and "cost" in text and "sees" in text
    assert f"UTM zone {zone}" in text
    assert _has_png(nb)
