"""The README's first example of every section runs verbatim on the bundled data (issue 25).

Each section (``##`` / ``###`` heading) whose first code block holds ``geotrack``
commands has them run, in order, by the CLI in a fresh folder holding a copy of
``data/`` (what a fresh clone has): every command must exit 0. Sections whose
first block is ``make`` targets or ``pytest`` (the install and the suite: run by CI
itself)
and the Python API (its blocks run in ``tests/test_library_workflows.py``) are
not run here. Every output the README's commands name is ignored by git and
removed by ``make clean``.
"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import DEMO_CITY
from geotrack_cli.main import cli

REPO_ROOT = Path(__file__).resolve().parent.parent
README = REPO_ROOT / "README.md"
#: Sections whose first example runs a closed loop or a Dask cluster: marked slow.
SLOW = ("simulate", "montecarlo", "demo")


def sections() -> dict[str, list[list[str]]]:
    """Each section's title -> the commands of its first code block (continuations joined)."""
    found: dict[str, list[list[str]]] = {}
    title, block, in_code = None, None, False
    lines = README.read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if line.startswith("#"):
            title, block, in_code = line.lstrip("# ").strip(), None, False
        elif line.startswith("```"):
            in_code = not in_code
            if title is not None and title not in found and block is None:
                found[title] = []  # a fenced (Python) block first: nothing to run here
        elif not in_code and title is not None and title not in found:
            if line.startswith("    ") and (block is not None or not lines[i - 1].strip()):
                block = [*(block or []), line[4:]]
            elif block is not None:
                found[title] = commands(block)
    return found


def commands(block: list[str]) -> list[list[str]]:
    """The argument lists of a code block's commands (``\\`` continuations, comments dropped)."""
    text = "\n".join(block).replace("\\\n", " ")
    return [shlex.split(line, comments=True) for line in text.splitlines() if line.strip()]


FIRST = sections()
RUNNABLE = {
    title: cmds for title, cmds in FIRST.items() if cmds and all(c[0] == "geotrack" for c in cmds)
}


def test_every_section_with_a_command_has_a_runnable_first_example() -> None:
    skipped = {t for t, c in FIRST.items() if c and t not in RUNNABLE}
    suite = ("make", ".venv/bin/pytest")  # the install and the test suite
    assert all(all(c[0] in suite for c in FIRST[t]) for t in skipped), skipped
    assert len(RUNNABLE) >= 9, sorted(RUNNABLE)
    assert any(c[1] == "replan" for cmds in RUNNABLE.values() for c in cmds)
    for cmds in RUNNABLE.values():  # on the bundled data, not the user's or ../shared
        files = [a for c in cmds for a in c if re.search(r"\.(geojson|tif|gpkg|pbf|json)$", a)]
        assert all(not f.startswith(("../", "/")) for f in files), files


@pytest.mark.parametrize(
    "title",
    [
        pytest.param(t, marks=pytest.mark.slow) if any(c[1] in SLOW for c in cmds) else t
        for t, cmds in RUNNABLE.items()
    ],
)
def test_the_first_example_runs_verbatim(title: str, tmp_path: Path) -> None:
    if not DEMO_CITY.is_file():
        pytest.skip("no bundled data")
    shutil.copytree(REPO_ROOT / "data", tmp_path / "data")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp_path)
        for cmd in RUNNABLE[title]:
            result = CliRunner().invoke(cli, cmd[1:])
            assert result.exit_code == 0, f"{shlex.join(cmd)}:\n{result.output}"


def readme_outputs() -> set[str]:
    """Every output a README command or Python example names (``--out X``, ``"my-..."``),
    with what single files write beside them (``X.tif.png`` of a map, ``X.glb.json`` of a
    mesh)."""
    text = README.read_text(encoding="utf-8")
    outs = set(re.findall(r"--out ([\w./-]+)", text)) - {"DIR"}
    outs |= set(re.findall(r'"(my-[\w.-]+)"', text))
    outs = {o.rstrip("/") for o in outs}
    beside = {o + ".png" for o in outs if o.endswith(".tif")}
    beside |= {o + ".json" for o in outs if o.endswith(".glb")}
    return outs | beside


def test_the_readme_outputs_are_ignored_by_git_and_removed_by_make_clean() -> None:
    outs = sorted(readme_outputs())
    assert {"sim", "city.glb", "city.glb.json", "mc-1000", "demo-plan", "my-plan"} <= set(outs)
    if shutil.which("git") and (REPO_ROOT / ".git").exists():
        check = subprocess.run(["git", "check-ignore", "--no-index", *outs], cwd=REPO_ROOT,
                               capture_output=True, text=True)  # fmt: skip
        assert sorted(check.stdout.split()) == outs
    makefile = (REPO_ROOT / "Makefile").read_text()
    listed = re.search(r"^README_OUTPUTS := ((?:.*\\\n)*.*)$", makefile, re.M)
    clean = re.search(r"^clean:\n((?:\t.*\n)+)", makefile, re.M)
    assert listed is not None and clean is not None and "rm -rf $(README_OUTPUTS)" in clean.group(1)
    assert set(outs) <= set(listed.group(1).replace("\\", " ").split())
