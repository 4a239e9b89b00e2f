"""``mastic plot``: one command per figure (needs the ``plot`` extra)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .app import app, command
from .types import Config, Figure, warn

plot_app = typer.Typer(
    help="Figures (needs the optional extra: pip install 'masticate_cli[plot]').",
    no_args_is_help=True,
)
app.add_typer(plot_app, name="plot", rich_help_panel="Figures")
CONVERGENCE_GUESSES = ("rest", "nn")


def _done(report) -> None:
    warn("mastic plot", report.warnings)
    typer.echo(f"mastic plot: {report.outputs[0]}")


@command(plot_app, "trajectory")
def plot_trajectory(
    pose: Annotated[Path, typer.Argument(help="Pose table (.parquet/.csv, mm/deg).")],
    output: Figure = Path("trajectory.png"),
):
    """3D incisor path with sagittal, frontal and horizontal projections."""
    from ..stages import plot

    _done(plot.trajectory(pose, output))


@command(plot_app, "lengths")
def plot_lengths(
    lengths: Annotated[Path, typer.Argument(help="Lengths table.")],
    output: Figure = Path("lengths.png"),
    fit: Annotated[bool, typer.Option("--fit/--no-fit", help="Overlay the harmonic fit.")] = True,
    config: Config = None,
):
    """The six muscle lengths against time, grouped by muscle pair."""  # noqa: D401 (the --help text)
    from ..stages import plot

    _done(plot.lengths(lengths, output, fit=fit, config=config))


@command(plot_app, "fk")
def plot_fk(
    fk: Annotated[Path, typer.Argument(help="FK table.")],
    truth: Annotated[Path, typer.Option("--truth", help="Recorded pose table to compare with.")],
    output: Figure = Path("fk.png"),
):
    """FK output against the recorded trajectory, with the per-frame error."""
    from ..stages import plot

    _done(plot.fk(fk, truth, output))


@command(plot_app, "convergence")
def plot_convergence(
    output: Figure = Path("convergence.png"),
    frame: Annotated[int, typer.Option(help="Frame of the bundled chewing track.")] = 500,
    guess: Annotated[str, typer.Option(help="rest or nn.")] = "rest",
    config: Config = None,
):
    """Error against iteration for orders 2, 3 and 5 on one frame, log scale."""
    from ..stages import plot

    if guess not in CONVERGENCE_GUESSES:  # parsing a choice: click's own message
        raise typer.BadParameter("must be rest or nn", param_hint="--guess")
    _done(plot.convergence(output, frame=frame, guess=guess, config=config))


@command(plot_app, "model")
def plot_model(
    output: Figure = Path("model.png"),
    config: Config = None,
):
    """The six muscle paths at rest and at the workspace's maximal opening."""  # noqa: D401 (the --help text)
    from ..stages import plot

    _done(plot.model(output, config=config))


@command(plot_app, "robot")
def plot_robot(
    setpoints: Annotated[Path, typer.Argument(help="Setpoints table from mastic robot.")],
    report: Annotated[
        Path | None,
        typer.Option("--report", help="Its feasibility report, for the limits to shade."),
    ] = None,
    output: Figure = Path("robot.png"),
):
    """Actuator setpoints against time (length, speed, acceleration), limits shaded."""
    from ..stages import plot

    _done(plot.robot(setpoints, output, report_path=report))


@command(plot_app, "condyles")
def plot_condyles(
    landmarks: Annotated[
        Path, typer.Argument(help="Landmarks table (time_s, <name>_x_mm/_y_mm/_z_mm, valid).")
    ],
    output: Figure = Path("condyles.png"),
):
    """Condylar (landmark) paths in the sagittal and horizontal planes."""
    from ..stages import plot

    _done(plot.condyles(landmarks, output))


@command(plot_app, "envelope")
def plot_envelope(
    pose: Annotated[Path, typer.Argument(help="Pose table (.parquet/.csv, mm/deg).")],
    output: Figure = Path("envelope.png"),
):
    """Chewing envelope: the detected cycles overlaid in the frontal plane."""
    from ..stages import plot

    _done(plot.envelope(pose, output))


@command(plot_app, "fha")
def plot_fha(
    fha: Annotated[Path, typer.Argument(help="FHA table from mastic helical.")],
    summary: Annotated[
        Path | None,
        typer.Option("--summary", help="Its axis summary: mark the mean and hinge axes."),
    ] = None,
    output: Figure = Path("fha.png"),
):
    """Where the finite helical axes cross the mid-sagittal plane (x-z)."""
    from ..stages import plot

    _done(plot.fha(fha, output, summary_path=summary))
