"""Option types shared by several commands, and the warning printer."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

Config = Annotated[
    Path | None,
    typer.Option("--config", "-c", help="Geometry config (TOML, mm). Default: the built-in jaw."),
]
Model = Annotated[Path | None, typer.Option(help="Network model (.npz).")]
Figure = Annotated[Path, typer.Option("--output", "-o", help="Figure file (.png, .pdf, .svg).")]


def warn(command: str, messages) -> None:
    """Print each warning of a stage as ``<command>: warning: <message>`` on stderr."""
    for m in messages:
        typer.echo(f"{command}: warning: {m}", err=True)
