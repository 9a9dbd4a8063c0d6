"""The layers of docs/architecture.md hold: every import points down (or sideways), never up.

The table of layers is read from the document itself, so the check and the
documentation cannot drift apart. Imports under ``if TYPE_CHECKING:`` only
name types for annotations and are not counted; imports inside functions are.
Beyond the direction: no import cycle joins modules (inside a layer too), the
top of ``geotrack/`` holds only the core modules, and every subpackage says in
its ``__init__``'s first line what it is for.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "architecture.md"


def layers() -> dict[str, int]:
    """Module (``geotrack.x``, ``geotrack.planner``, ``geotrack_cli``) -> layer number."""
    table = {}
    for line in DOC.read_text().splitlines():
        m = re.match(r"\| (\d+) \w+ \| (.*?) \| .* \|$", line)
        if m is None:
            continue
        layer = int(m.group(1))
        for package, subs in re.findall(r"`(\w+)`(?: \(([^)]*)\))?", m.group(2)):
            name = "geotrack_cli" if package == "geotrack_cli" else f"geotrack.{package}"
            table[name] = layer
            for sub in re.findall(r"`([\w.]+)`", subs):
                table[f"{name}.{sub}"] = layer
    return table


LAYERS = layers()


def module_files() -> dict[str, Path]:
    """Every module of the library and the CLI, by its import name."""
    files = {}
    for path in sorted((REPO / "geotrack").rglob("*.py")):
        parts = path.relative_to(REPO).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        files[name] = path
    for path in sorted((REPO / "cli").glob("*.py")):
        stem = path.stem
        files["geotrack_cli" if stem == "__init__" else f"geotrack_cli.{stem}"] = path
    return files


def layer_of(module: str) -> int | None:
    """The layer of ``module`` (its longest listed prefix), None for the package root."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in LAYERS:
            return LAYERS[".".join(parts[:n])]
    return LAYERS.get(module)


def _type_checking_nodes(tree: ast.Module) -> set[int]:
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in (
            "TYPE_CHECKING",
            "typing.TYPE_CHECKING",
        ):
            skip |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return skip


def imports(path: Path) -> list[tuple[str, list[str], int]]:
    """``(module, names imported from it, line)`` of every runtime import in ``path``."""
    tree = ast.parse(path.read_text(), str(path))
    skip = _type_checking_nodes(tree)
    found = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            found += [(alias.name, [], node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.module, [a.name for a in node.names], node.lineno))
    return [f for f in found if f[0].split(".")[0] in ("geotrack", "geotrack_cli")]


MODULES = module_files()


def test_the_table_parses_and_every_module_has_a_layer():
    assert {LAYERS[m] for m in ("geotrack.errors", "geotrack.world", "geotrack_cli")} == {0, 2, 9}
    missing = [m for m in MODULES if m != "geotrack" and layer_of(m) is None]
    assert not missing, f"modules in no layer of {DOC.name}: {missing}"
    stale = [m for m in LAYERS if m not in MODULES]
    assert not stale, f"{DOC.name} lists modules that do not exist: {stale}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down(module: str):
    here = 0 if module == "geotrack" else layer_of(module)
    for target, names, line in imports(MODULES[module]):
        where = f"{MODULES[module].relative_to(REPO)}:{line} imports {target}"
        if module.startswith("geotrack_cli"):
            assert not any(p.startswith("_") for p in target.split(".")), where
            assert not [n for n in names if n.startswith("_")], f"{where}: private {names}"
            continue
        assert not target.startswith("geotrack_cli"), f"{where}: the library imports the CLI"
        if module == "geotrack":  # the package's lazy re-exports name every layer
            continue
        there = layer_of(target)
        if target == "geotrack":
            there = 0
        assert there is not None, f"{where}: not in any layer"
        assert there <= here, f"{where} (layer {there} above {here})"


#: The modules that may sit at the top of ``geotrack/``: the package's core types.
TOP_LEVEL = {"errors", "limits", "config", "sensor", "orbit", "crs"}


def test_only_core_modules_at_the_top_of_the_package():
    top = {p.stem for p in (REPO / "geotrack").glob("*.py") if p.stem != "__init__"}
    assert top == TOP_LEVEL, f"top-level modules beyond the core: {sorted(top - TOP_LEVEL)}"


def test_every_subpackage_says_in_one_line_what_it_is_for():
    for init in sorted((REPO / "geotrack").rglob("__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text()), clean=False)
        where = init.relative_to(REPO)
        assert doc, f"{where}: no docstring"
        first = doc.strip().splitlines()[0]
        assert first.endswith("."), f"{where}: the first line is not one sentence: {first!r}"


def import_graph() -> dict[str, set[str]]:
    """Module -> the modules of the library it imports at run time (packages resolved)."""
    graph: dict[str, set[str]] = {}
    for module, path in MODULES.items():
        deps = set()
        for target, names, _ in imports(path):
            # ``from geotrack.pkg import mod`` imports the module geotrack.pkg.mod
            deps |= {f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES}
            deps.add(target)
        graph[module] = {d for d in deps if d in MODULES and d != module}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of ``graph`` with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_check_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def _package_of(module: str) -> str:
    return module.rsplit(".", 1)[0]


def test_no_import_cycles():
    # a package's __init__ re-exporting its own modules is not a cycle of concerns: an edge
    # from a module to its own package's __init__ is left out (the re-export points down)
    graph = {
        m: {d for d in deps if not (d == _package_of(m) and m.startswith(d + "."))}
        for m, deps in import_graph().items()
    }
    found = cycles(graph)
    assert not found, f"import cycles: {found}"
