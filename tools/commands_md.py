"""Write docs/commands.md from the ``mastic`` Typer app, so that the page cannot drift.

Run ``python tools/commands_md.py`` after changing a command (its help, an option,
a default, its panel); ``tests/test_docs.py`` fails while the page is out of date.
``python tools/commands_md.py --check`` exits 1 instead of writing when it differs.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import typer

from masticate_cli.cli import app

try:  # typer >= 0.24 vendors click
    from typer import _click as click
except ImportError:  # pragma: no cover - older typer on top of click
    import click

PAGE = Path(__file__).resolve().parents[1] / "docs" / "commands.md"
HEADER = """\
# Commands

Every `mastic` command with its usage, arguments, options and defaults, as
`mastic COMMAND --help` prints them, grouped as in `mastic --help`.
This page is generated from the command line itself by `tools/commands_md.py`;
do not edit it by hand (a test fails when it is out of date).

Exit codes: 0 success, 1 bad data, 2 bad usage; a failure is one line on
stderr. The file formats and columns are in [formats.md](formats.md).
"""


def _md(text: str) -> str:
    """Help text as Markdown: ``<name>`` (an HTML tag) and ``*`` would otherwise be markup."""
    text = text.replace("<", "&lt;")
    return re.sub(r"(?<!\\)\*", r"\\*", text)


def _help(cmd) -> str:
    # click shows a docstring up to a form feed; the rest is for Python readers.
    return (cmd.help or cmd.short_help or "").split("\f")[0].strip()


def _slug(heading: str) -> str:
    # GitHub's anchor for a heading of plain words: lower case, spaces to hyphens.
    return re.sub(r"[^a-z0-9 _-]", "", heading.lower()).replace(" ", "-")


def _command_section(cmd, ctx, path: str) -> list[str]:
    """One command: its heading, help, usage and a list of its parameters.

    Parameters
    ----------
    cmd : click.Command
        The command.
    ctx : click.Context
        Its context (a child of its group's).
    path : str
        The command line that calls it, e.g. ``"mastic plot fk"``.

    Returns
    -------
    list of str
        Markdown lines.
    """
    usage = " ".join([path, *cmd.collect_usage_pieces(ctx)])
    lines = [f"### {path}", "", _md(_help(cmd)), "", "```", usage, "```", ""]
    records = [p.get_help_record(ctx) for p in cmd.get_params(ctx)]
    for flags, text in (r for r in records if r is not None):
        text = " ".join(text.split())
        lines.append(f"- `{flags}`" + (f": {_md(text)}" if text else ""))
    return [*lines, ""]


def _commands(group, ctx, prefix: str):
    """Yield (panel, path, command, context) for every command under ``group``, in help order."""
    for name in group.list_commands(ctx):
        cmd = group.get_command(ctx, name)
        if cmd is None or cmd.hidden:
            continue
        sub = click.Context(cmd, info_name=name, parent=ctx)
        panel = getattr(cmd, "rich_help_panel", None) or "Commands"
        if hasattr(cmd, "list_commands"):  # a group (plot): its own commands follow it
            yield panel, f"{prefix} {name}", cmd, sub
            for _, path, inner, inner_ctx in _commands(cmd, sub, f"{prefix} {name}"):
                yield panel, path, inner, inner_ctx
        else:
            yield panel, f"{prefix} {name}", cmd, sub


def render() -> str:
    """Return docs/commands.md for the app as it is now.

    Returns
    -------
    str
        The whole page: header, contents by panel, one section per command.
    """
    root = typer.main.get_command(app)
    ctx = click.Context(root, info_name="mastic")
    found = list(_commands(root, ctx, "mastic"))
    panels: dict[str, list] = {}
    for panel, path, cmd, sub in found:
        panels.setdefault(panel, []).append((path, cmd, sub))
    lines = [HEADER, "## Contents", ""]
    for panel, entries in panels.items():
        links = ", ".join(f"[`{p.removeprefix('mastic ')}`](#{_slug(p)})" for p, _, _ in entries)
        lines.append(f"- {panel}: {links}")
    lines += ["", "## mastic", "", *_command_section(root, ctx, "mastic")[2:]]
    for panel, entries in panels.items():
        lines += [f"## {panel}", ""]
        for path, cmd, sub in entries:
            lines += _command_section(cmd, sub, path)
    return "\n".join(lines).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write the page, or with ``--check`` only compare it.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 when written or current, 1 when ``--check`` finds it out of date.
    """
    argv = sys.argv[1:] if argv is None else argv
    text = render()
    if "--check" in argv:
        current = PAGE.read_text(encoding="utf-8") if PAGE.exists() else ""
        if current != text:
            print(f"{PAGE} is out of date: run python tools/commands_md.py", file=sys.stderr)
            return 1
        return 0
    tmp = PAGE.with_name(PAGE.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(PAGE)  # atomic: a reader never sees half a page
    print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
