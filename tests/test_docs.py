"""The README and docs/ stay true: links resolve, runnable blocks run, commands.md is current.

Also the size rule of the package layout: no module over 600 lines but the kernels.
"""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from .helpers import REPO

DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
RUNNABLE = "<!-- runnable -->"  # the line just above a ```sh block that a test runs
MAX_MODULE_LINES = 600
# kernels.py may exceed the limit, for the reason its top docstring is to give once the
# fk branch (which owns kernels.py now) is merged: "This module is longer than the
# package's 600-line limit by design: it is one compiled FK iteration whose helpers are
# inlined into ``_solve_frame``, so they are read and checked together."
# lanes_lu.py and lean.py are generated (tools/lanes_lu.py, tools/lean_frame.py): the
# lane kernel's LU and the warm start's iteration written out.
LONG_BY_DESIGN = {"kernels.py", "lanes_lu.py", "lean.py"}


def _blank(match: re.Match) -> str:
    return re.sub(r"[^\n]", " ", match.group(0))  # same offsets, so line numbers stay


def _without_fences(text: str) -> str:
    return re.sub(r"^(```|~~~).*?^\1[^\n]*$", _blank, text, flags=re.M | re.S)


def _prose(text: str) -> str:
    """Text with fenced code blocks and inline code blanked (links there are not links)."""
    return re.sub(r"`[^`\n]*`", _blank, _without_fences(text))


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: links and code reduced to text, lower case, hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    text = re.sub(r"[^\w\- ]", "", text.replace("`", "").lower())
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    anchors, seen = set(), {}
    text = _without_fences(page.read_text(encoding="utf-8"))
    for heading in re.findall(r"^#{1,6}\s+(.+?)\s*#*\s*$", text, flags=re.M):
        slug = _slug(heading)
        anchors.add(slug if slug not in seen else f"{slug}-{seen[slug]}")
        seen[slug] = seen.get(slug, 0) + 1
    return anchors


def _links(page: Path):
    """(line number, target) of every inline, reference and HTML link of a page."""
    text = page.read_text(encoding="utf-8")
    prose = _prose(text)
    patterns = [
        r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)",
        r"^\s*\[[^\]]+\]:\s*(\S+)",
        r"<(?:a|img)\s[^>]*?(?:href|src)=\"([^\"]+)\"",
    ]
    for pattern in patterns:
        for m in re.finditer(pattern, prose, flags=re.M):
            yield prose.count("\n", 0, m.start()) + 1, m.group(1)


def _relative_links():
    for page in DOCS:
        for line, target in _links(page):
            if re.match(r"[a-z][a-z0-9+.-]*:", target, flags=re.I):  # http:, mailto:, ...
                continue
            yield page, line, target


def _params():
    for page, line, target in _relative_links():
        rel = page.relative_to(REPO).as_posix()
        yield pytest.param(page, target, id=f"{rel}:{line}:{target}")


@pytest.mark.parametrize(("page", "target"), list(_params()))
def test_relative_link_resolves(page, target):
    path, _, anchor = target.partition("#")
    resolved = (page.parent / path).resolve() if path else page
    assert resolved.is_relative_to(REPO), f"{target} leaves the repository"
    assert resolved.exists(), f"{target}: no such file"
    if anchor and resolved.suffix == ".md":
        assert anchor in _anchors(resolved), f"{target}: no heading with anchor #{anchor}"


def test_docs_have_links_to_check():
    assert len(list(_relative_links())) > 20  # the parser found the pages' links


def test_slug_follows_github():
    assert _slug("Open it in OpenSim") == "open-it-in-opensim"
    assert _slug("`mastic plot fk`: FK against the truth") == "mastic-plot-fk-fk-against-the-truth"
    assert _slug("Eq. 13-14 (Darvishi-Barati)") == "eq-13-14-darvishi-barati"


def _named_sources():
    """Every test (``tests/...py::name``) and script (``benchmarks/...py``) a page names."""
    for page in DOCS:
        text = page.read_text(encoding="utf-8")
        for m in re.finditer(r"`((?:tests|benchmarks|tools)/[\w/]+\.py)(?:::(\w+))?", text):
            yield page.relative_to(REPO).as_posix(), m.group(1), m.group(2)


def test_every_named_test_and_script_exists():
    # A number is only as good as the test or script named beside it: they must exist.
    missing = []
    for page, path, name in _named_sources():
        source = REPO / path
        if not source.exists():
            missing.append(f"{page}: {path}")
        elif name and not re.search(rf"^def {name}\(", source.read_text(encoding="utf-8"), re.M):
            missing.append(f"{page}: {path}::{name}")
    assert not missing, missing
    assert len(list(_named_sources())) > 30


def _runnable_blocks() -> list[str]:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    pattern = re.escape(RUNNABLE) + r"\n```sh\n(.*?)^```"
    return re.findall(pattern, text, flags=re.M | re.S)


def test_readme_marks_runnable_blocks():
    blocks = _runnable_blocks()
    assert len(blocks) >= 2
    assert all("mastic " in b for b in blocks)


@pytest.mark.parametrize("block", _runnable_blocks())
def test_readme_runnable_block_runs(block, tmp_path):
    # As a user runs them: from the clone's root (its sample_tracks/ and configs/
    # linked into an empty folder), with the installed mastic on PATH.
    for name in ("sample_tracks", "configs"):
        (tmp_path / name).symlink_to(REPO / name)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    done = subprocess.run(
        ["bash", "-euo", "pipefail", "-c", block],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, (block, done.stdout[-2000:], done.stderr[-2000:])


def _commands_md():
    spec = importlib.util.spec_from_file_location("commands_md", REPO / "tools" / "commands_md.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_commands_md_is_current():
    page = (REPO / "docs" / "commands.md").read_text(encoding="utf-8")
    assert page == _commands_md().render(), "docs/commands.md is stale: python tools/commands_md.py"


def test_commands_md_documents_every_option():
    # Independent of the renderer: every flag the app declares is on the page.
    import typer

    from masticate_cli.cli import app

    page = (REPO / "docs" / "commands.md").read_text(encoding="utf-8")
    root = typer.main.get_command(app)
    groups = [root.commands["plot"], root]
    for group in groups:
        for name, cmd in group.commands.items():
            assert f"\n### mastic {'plot ' if group is not root else ''}{name}\n" in page
            for param in cmd.params:
                for flag in (*param.opts, *param.secondary_opts):
                    if flag.startswith("-"):
                        assert flag in page, (name, flag)


def test_no_module_over_600_lines():
    too_long = {}
    for module in sorted((REPO / "masticate_cli").rglob("*.py")):
        lines = module.read_text(encoding="utf-8").count("\n")
        if lines > MAX_MODULE_LINES and module.name not in LONG_BY_DESIGN:
            too_long[module.relative_to(REPO).as_posix()] = lines
    assert not too_long, too_long


def test_readme_fits_one_screen_to_start():
    # The README starts a newcomer; the rest lives in docs/ (issue 24: under 250 lines).
    lines = (REPO / "README.md").read_text(encoding="utf-8").count("\n")
    assert lines < 250, lines
    for page in DOCS:  # users never see the team's contract: the docs stand on their own
        assert "CONTRACT" not in page.read_text(encoding="utf-8"), page


def test_readme_command_table_lists_every_command():
    import typer

    from masticate_cli.cli import app

    readme = (REPO / "README.md").read_text(encoding="utf-8")
    table = [ln for ln in readme.splitlines() if ln.startswith("| `mastic ")]
    for name in typer.main.get_command(app).commands:
        assert any(
            ln.startswith(f"| `mastic {name} ") or ln.startswith(f"| `mastic {name}`")
            for ln in table
        ), name


def test_the_makefiles_python_snippets_import_what_exists():
    # `make demo` runs Python one-liners; a module that moved must not break them.
    import importlib

    snippets = re.findall(
        r"from (masticate_cli[\w.]*) import (\w+)", (REPO / "Makefile").read_text()
    )
    assert snippets
    for module, name in snippets:
        assert hasattr(importlib.import_module(module), name), f"Makefile: {module}.{name}"
