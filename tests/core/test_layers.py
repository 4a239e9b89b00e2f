"""Layers: no import cycle in the package, and a lower layer never imports a higher one.

Every module of ``masticate_cli`` (subpackages too: a module is its dotted path)
is parsed with ``ast``, not imported, so an import hidden in a function body
counts as much as one at the top. Relative imports (``from .x import y``,
``from . import x``, ``from ..x import y``) and absolute ones
(``import masticate_cli.x``, ``from masticate_cli.x import y``) are all edges.
The layers, low to high, are the table ``LAYERS`` below.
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


# The layers, low to high. A module may import its own layer and those below it,
# never one above. A module's layer is that of its first name under the package
# (``masticate_cli.motion.rigid`` -> ``motion``); "" is the package's __init__.
LAYERS = """
layer  modules
0      "" (the package __init__), columns, errors, resources, text, track,
       outputs, provenance, progress, options
1      kinematics
2      formats, motion
3      analysis, robot, synth, plot
4      stages, batch
5      cli, api, __main__
"""


def layer_of() -> dict[str, int]:
    """First name under the package -> its layer, read from the LAYERS table."""
    rank, number = {}, None
    for line in LAYERS.strip().splitlines()[1:]:
        head, _, rest = line.strip().partition(" ")
        if head.isdigit():
            number, line = int(head), rest
        for word in line.replace('"" (the package __init__)', '""').split(","):
            if word.strip():
                rank[word.strip().strip('"')] = number
    return rank


def layer(module: str, rank: dict[str, int]) -> int:
    """The layer of a dotted module of the package."""
    parts = module.split(".")
    return rank[parts[1] if len(parts) > 1 else ""]


def upward_edges(graph: dict[str, set[str]], rank: dict[str, int]) -> set[tuple[str, str]]:
    """Every (importer, imported) pair where the imported module sits in a higher layer."""
    return {(a, b) for a in graph for b in graph[a] if layer(b, rank) > layer(a, rank)}


def test_the_layer_table_reads_as_written():
    rank = layer_of()
    assert rank[""] == 0 and rank["options"] == 0 and rank["kinematics"] == 1
    assert rank["formats"] == rank["motion"] == 2 and rank["synth"] == 3
    assert rank["batch"] == 4 and rank["__main__"] == rank["api"] == rank["cli"] == 5


def test_every_module_has_a_layer(graph):
    rank = layer_of()
    unplaced = sorted({m.split(".")[1] for m in graph if "." in m} - set(rank))
    assert not unplaced, f"add {unplaced} to LAYERS"


def test_a_lower_layer_never_imports_a_higher_one(graph):
    rank = layer_of()
    up = upward_edges(graph, rank)
    assert not up, "upward imports: " + ", ".join(
        f"{a} ({layer(a, rank)}) -> {b} ({layer(b, rank)})" for a, b in sorted(up)
    )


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


def test_an_upward_import_inside_a_function_is_found(tmp_path):
    pkg = _write_package(
        tmp_path,
        {
            "__init__.py": "",
            "columns.py": "",
            "kinematics/__init__.py": "",
            "kinematics/fk.py": "def f():\n    from ..formats.tables import read\n",
            "formats/__init__.py": "",
            "formats/tables.py": "from ..kinematics import fk\nfrom .. import columns\n",
        },
    )
    up = upward_edges(import_graph(pkg), layer_of())
    assert up == {("masticate_cli.kinematics.fk", "masticate_cli.formats.tables")}
