"""The examples in the docstrings run (from the repository's root, for the paths of data/).

Every module of ``geotrack/`` whose source holds a ``>>>`` example is collected here, so a
new example runs without being listed; each example is self-contained (its module's
namespace and its own imports only).
"""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def modules_with_examples() -> list[str]:
    """Import names of the library's modules whose source holds a ``>>>`` example."""
    names = []
    for path in sorted((REPO / "geotrack").rglob("*.py")):
        if ">>> " not in path.read_text():
            continue
        parts = path.relative_to(REPO).with_suffix("").parts
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


MODULES = modules_with_examples()


def test_examples_are_collected():
    assert {"geotrack.orbit", "geotrack.sensor", "geotrack.world.sight"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
