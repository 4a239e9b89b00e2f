"""Option types shared by several commands, and the warning printer."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

try:  # typer >= 0.24 vendors click
    from typer._click.globals import get_current_context
except ImportError:  # pragma: no cover - older typer on top of click
    from click import get_current_context

Config = Annotated[
    Path | None,
    typer.Option("--config", "-c", help="Geometry config (TOML, mm). Default: the built-in jaw."),
]
Model = Annotated[Path | None, typer.Option(help="Network model (.npz).")]
Fps = Annotated[
    float | None,
    typer.Option("--fps", help="Frame rate, Hz, of a marker track: overrides the file's own rate."),
]
Figure = Annotated[Path, typer.Option("--output", "-o", help="Figure file (.png, .pdf, .svg).")]


def warn(command: str, messages) -> None:
    """Print each warning of a stage as ``<command>: warning: <message>`` on stderr.

    Flags a warning suggests are named as the running command can take them
    (``app.name_flags``).
    """
    from .app import name_flags

    ctx = get_current_context(silent=True)
    for m in messages:
        if ctx is not None:
            m = name_flags(str(m), ctx.command, ctx.find_root().command)
        typer.echo(f"{command}: warning: {m}", err=True)
