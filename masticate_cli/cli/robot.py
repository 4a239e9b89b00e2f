"""The ``robot`` and ``osim`` commands: actuator setpoints and the OpenSim model.

Defaults come from the options dataclasses (``options.py``); the stages validate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..options import OsimOptions, RobotOptions
from . import render
from .app import app, command
from .types import Config, Fps, warn

ROBOT = RobotOptions


@command(app, "robot", rich_help_panel="Robot and OpenSim")
def robot_cmd(
    input: Annotated[
        Path | None,
        typer.Argument(
            help="Lengths table from ik (time_s, <muscle>_mm), or a harmonics table with "
            "--cycles. Default: lengths of the bundled chewing track."
        ),
    ] = None,
    output: Annotated[
        Path,
        typer.Option(
            "--output", "-o", help="Setpoints table (.csv or .parquet): mm, mm/s, mm/s^2."
        ),
    ] = Path("setpoints.csv"),
    rate_hz: Annotated[
        float, typer.Option("--rate-hz", help="Controller rate, Hz: one setpoint row per tick.")
    ] = ROBOT.rate_hz,
    fit: Annotated[
        bool,
        typer.Option(
            "--fit",
            help="Slow the motion by the smallest k that respects the speed and "
            "acceleration limits.",
        ),
    ] = ROBOT.fit,
    report_path: Annotated[
        Path | None,
        typer.Option("--report", help="Also write the feasibility report (.csv or .parquet)."),
    ] = None,
    config: Config = None,
    cycles: Annotated[
        int | None,
        typer.Option("--cycles", help="Cycles of the series, for a harmonics table input."),
    ] = None,
    allow_downsample: Annotated[
        bool,
        typer.Option("--allow-downsample", help="Allow --rate-hz below the recording's own rate."),
    ] = ROBOT.allow_downsample,
):
    """Actuator setpoints at the controller rate, feasibility against [actuators] limits."""
    from ..stages import robot

    opts = RobotOptions(
        rate_hz=rate_hz,
        fit=fit,
        report_path=report_path,
        config=config,
        cycles=cycles,
        allow_downsample=allow_downsample,
    )
    result = robot.run(input, output, opts)
    s = result.summary
    typer.echo(
        f"mastic robot: {s['frames']} setpoints at {s['rate_hz']:g} Hz "
        f"({s['duration_s']:.3f} s) from {s['input']} -> "
        + ", ".join(str(p) for p in result.outputs)
    )
    typer.echo(render.robot_report(result.table))
    typer.echo(render.time_scale_line(s, fit))
    warn("mastic robot", result.warnings)


@command(app, "osim", rich_help_panel="Robot and OpenSim")
def osim_cmd(
    output: Annotated[
        Path, typer.Option("--output", "-o", help="OpenSim model file (.osim).")
    ] = Path("jaw.osim"),
    config: Config = None,
    track: Annotated[
        Path | None,
        typer.Option(
            "--track",
            help="Marker track whose rest window places the model's markers (for OpenSim's IK).",
        ),
    ] = None,
    markers: Annotated[
        Path | None, typer.Option("--markers", help="Marker set (TOML) of --track.")
    ] = None,
    fps: Fps = None,
):
    """The platform as an OpenSim model: joint 'jaw' (x y z gamma beta alpha), six PathActuators."""  # noqa: D401 (the --help text)
    from ..stages import osim

    report = osim.run(output, OsimOptions(config=config, track=track, markers=markers, fps=fps))
    s = report.summary
    typer.echo(f"mastic osim: model of {s['geometry']!r} (geometry {s['fingerprint']}) -> {output}")
    for line in render.coordinate_ranges(s["coordinates"]):
        typer.echo(line)
    typer.echo("  actuators: " + ", ".join(s["actuators"]))
    if s["markers"]:
        typer.echo("  markers: " + ", ".join(f"{k} ({v})" for k, v in s["markers"].items()))
