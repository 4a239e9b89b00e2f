"""``mastic --help`` groups the commands by panel, in pipeline order (issue 24)."""

import re

import typer

from masticate_cli.cli import app

# The grouping of issue 24, written out here rather than read from the app: the
# help must match it whatever order the commands were registered in.
EXPECTED = {
    "Pipeline": ["ingest", "ik", "fk", "run"],
    "Analysis": ["rom", "cycles", "helical", "precision", "harmonics"],
    "Setup": ["markers", "calibrate", "train"],
    "Robot and OpenSim": ["robot", "osim"],
    "Figures": ["plot"],
    "Development": ["bench", "synth"],
}
# Commands of this branch; the others (rom, calibrate, ...) come with their own.
PRESENT = {"ingest", "ik", "fk", "run", "harmonics", "markers", "train", "robot", "osim"}
PRESENT |= {"plot", "bench", "synth"}


def _sections(help_text: str) -> dict[str, list[str]]:
    """The help's sections (a title line ending in ':') and the first word of each row."""
    sections: dict[str, list[str]] = {}
    current = None
    for line in help_text.splitlines():
        title = re.fullmatch(r"(\S.*):", line)
        if title:
            current = sections.setdefault(title.group(1), [])
        elif current is not None and line.startswith("  ") and line.strip():
            current.append(line.split()[0])
    return sections


def test_help_lists_commands_by_panel_in_pipeline_order(run):
    result = run("--help")
    assert result.exit_code == 0, result.stderr
    sections = _sections(result.stdout)
    registered = set(typer.main.get_command(app).commands)
    assert registered >= PRESENT
    panels = [s for s in sections if s != "Options"]
    expected = {p: [c for c in cmds if c in registered] for p, cmds in EXPECTED.items()}
    expected = {p: cmds for p, cmds in expected.items() if cmds}
    assert panels == list(expected), panels  # the panels themselves in this order
    for panel, commands in expected.items():
        assert sections[panel] == commands, (panel, sections[panel])


def test_every_command_has_one_of_the_panels():
    known = {c for cmds in EXPECTED.values() for c in cmds}
    for name, cmd in typer.main.get_command(app).commands.items():
        assert cmd.rich_help_panel in EXPECTED, (name, cmd.rich_help_panel)
        assert name in known, f"{name}: add it to EXPECTED and to cli/app.py COMMAND_ORDER"


def test_ingest_comes_before_ik_in_the_help(run):
    text = run("--help").stdout
    assert text.index("\n  ingest ") < text.index("\n  ik ") < text.index("\n  fk ")
