"""The examples in the docstrings run (from the repository's root, for the paths of data/)."""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: Modules whose docstrings hold examples.
MODULES = [
    "geotrack.world.loading",
    "geotrack.world.sight",
    "geotrack.planner.planning",
    "geotrack.orbit",
    "geotrack.outputs.folder",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
