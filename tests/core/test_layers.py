"""Layers: no import cycle in the package, counting imports inside functions.

Every module of ``masticate_cli`` (subpackages too: a module is its dotted path)
is parsed with ``ast``, not imported, so an import hidden in a function body
counts as much as one at the top. Relative imports (``from .x import y``,
``from . import x``, ``from ..x import y``) and absolute ones
(``import masticate_cli.x``, ``from masticate_cli.x import y``) are all edges.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import masticate_cli

PACKAGE_DIR = Path(masticate_cli.__file__).parent


def package_modules(pkg_dir: Path) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package's ``__init__``), for every .py under pkg_dir."""
    modules = {}
    for path in sorted(pkg_dir.rglob("*.py")):
        parts = list(path.relative_to(pkg_dir.parent).with_suffix("").parts)
        is_init = parts[-1] == "__init__"
        if is_init:
            parts = parts[:-1]
        modules[".".join(parts)] = (path, is_init)
    return modules


def _resolve(node: ast.ImportFrom, name: str, is_init: bool) -> str:
    """The absolute module a ``from ... import`` names, as Python resolves it."""
    if not node.level:
        return node.module or ""
    package = name.split(".") if is_init else name.split(".")[:-1]
    if node.level - 1 > len(package) - 1:
        raise AssertionError(f"{name}: relative import beyond the top-level package")
    base = package[: len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(name: str, path: Path, is_init: bool, modules) -> set[str]:
    """The package's modules that ``name`` imports, at any depth of its code."""
    top = name.split(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == top or alias.name.startswith(top + "."):
                    found.add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(node, name, is_init)
            if target != top and not target.startswith(top + "."):
                continue
            for alias in node.names:
                # ``from P import a``: the submodule P.a if there is one, else a name of P.
                sub = f"{target}.{alias.name}"
                found.add(sub if sub in modules else target)
    unknown = {m for m in found if m not in modules}
    assert not unknown, f"{name} imports modules that do not exist: {sorted(unknown)}"
    return found - {name}


def import_graph(pkg_dir: Path) -> dict[str, set[str]]:
    """Module -> the package modules it imports."""
    modules = package_modules(pkg_dir)
    return {n: imports_of(n, p, init, modules) for n, (p, init) in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a path ``[a, b, ..., a]``, or None (depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


@pytest.fixture(scope="module")
def graph():
    return import_graph(PACKAGE_DIR)


def test_the_package_has_no_import_cycle(graph):
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_resources_imports_nothing_from_the_package(graph):
    assert graph["masticate_cli.resources"] == set()


def test_the_scan_sees_imports_at_every_depth_and_spelling(graph):
    # Known edges of the real package, one per spelling the scan must understand.
    ingest, c3d = "masticate_cli.motion.ingest", "masticate_cli.formats.c3d_track"
    assert c3d in graph[ingest]  # from ..formats.c3d_track import ...
    assert "masticate_cli.track" in graph[c3d]  # from ..track import ...
    assert "masticate_cli" in graph["masticate_cli.provenance"]  # from . import __version__
    assert "masticate_cli.cli" in graph["masticate_cli.__main__"]


def _write_package(root: Path, files: dict[str, str]) -> Path:
    pkg = root / "masticate_cli"
    for rel, text in files.items():
        path = pkg / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return pkg


def test_a_cycle_through_an_import_inside_a_function_is_found(tmp_path):
    pkg = _write_package(
        tmp_path,
        {
            "__init__.py": "",
            "a.py": "from .b import f\n",
            "b.py": "def f():\n    from .a import g\n    return g\n",
        },
    )
    cycle = find_cycle(import_graph(pkg))
    assert cycle == ["masticate_cli.a", "masticate_cli.b", "masticate_cli.a"]


def test_a_cycle_across_subpackages_and_spellings_is_found(tmp_path):
    pkg = _write_package(
        tmp_path,
        {
            "__init__.py": "",
            "tables.py": "import masticate_cli.stages.fk\n",
            "stages/__init__.py": "",
            "stages/fk.py": "from . import ik\n",
            "stages/ik.py": "def run():\n    from ..tables import x\n",
        },
    )
    graph = import_graph(pkg)
    assert graph["masticate_cli.stages.fk"] == {"masticate_cli.stages.ik"}
    assert graph["masticate_cli.stages.ik"] == {"masticate_cli.tables"}
    cycle = find_cycle(graph)
    assert cycle is not None and set(cycle) == {
        "masticate_cli.tables",
        "masticate_cli.stages.fk",
        "masticate_cli.stages.ik",
    }


def test_a_layered_package_has_no_cycle(tmp_path):
    pkg = _write_package(
        tmp_path,
        {
            "__init__.py": "",
            "stages/__init__.py": "from .fk import run\n",
            "stages/fk.py": "from masticate_cli.core import solve\nfrom .. import core\n",
            "core.py": "import numpy\n",
        },
    )
    graph = import_graph(pkg)
    assert graph["masticate_cli.stages"] == {"masticate_cli.stages.fk"}
    assert graph["masticate_cli.stages.fk"] == {"masticate_cli.core"}
    assert find_cycle(graph) is None
