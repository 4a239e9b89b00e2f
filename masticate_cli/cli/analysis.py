"""The analysis commands: ``rom``, ``cycles``, ``helical``, ``precision`` and ``harmonics``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..analysis.options import HarmonicsOptions, HelicalOptions, PrecisionOptions
from . import render
from .app import MasticCommand, app, command
from .types import Config, Fps, warn

PANEL = "Analysis"
HARMONICS = HarmonicsOptions
POSE_HELP = "Pose table (.parquet/.csv, mm/deg). Default: the bundled chewing pose table."
Pose = Annotated[Path | None, typer.Argument(help=POSE_HELP)]


def _command(name: str):
    return app.command(name, cls=MasticCommand, rich_help_panel=PANEL)


def _wrote(name: str, report) -> None:
    typer.echo(f"mastic {name}: -> " + ", ".join(str(p) for p in report.outputs))


@_command("rom")
def rom_cmd(
    pose: Pose = None,
    output: Annotated[
        Path, typer.Option("--output", "-o", help="ROM table (.csv or .parquet), mm.")
    ] = Path("rom.csv"),
    landmarks: Annotated[
        Path | None,
        typer.Option(
            "--landmarks",
            help="Landmarks table (time_s, <name>_x_mm/_y_mm/_z_mm in the skull frame): "
            "adds each landmark's path length and largest displacement.",
        ),
    ] = None,
):
    """Range of motion: max opening, protrusion, retrusion, laterotrusion, deviation (mm)."""
    from ..stages import rom

    report = rom.run(pose, output, landmarks=landmarks)
    for key, value in report.summary.items():
        typer.echo(f"  {key:32s} {value:9.3f}")
    _wrote("rom", report)


@_command("cycles")
def cycles_cmd(
    pose: Pose = None,
    output: Annotated[
        Path, typer.Option("--output", "-o", help="Cycles table (.csv or .parquet).")
    ] = Path("cycles.csv"),
    summary_path: Annotated[
        Path | None,
        typer.Option("--summary", help="Also write cycles, frequency_hz, duration_cv here."),
    ] = None,
):
    """Chewing cycles: one row each (duration, opening, speeds, lateral swing, area, flags)."""
    from ..stages import cycles

    report = cycles.run(pose, output, summary_path=summary_path)
    s = report.summary
    typer.echo(
        f"mastic cycles: {s['cycles']} cycles ({s['flagged']} flagged), "
        f"{s['frequency_hz']:.3f} Hz, duration CV {render.cv_text(s['duration_cv'])}, chewing "
        f"{s['window_s'][0]:.3f}-{s['window_s'][1]:.3f} s"
    )
    _wrote("cycles", report)


@_command("helical")
def helical_cmd(
    pose: Pose = None,
    output: Annotated[
        Path, typer.Option("--output", "-o", help="FHA table (.parquet or .csv).")
    ] = Path("fha.parquet"),
    min_angle_deg: Annotated[
        float,
        typer.Option(
            "--min-angle-deg",
            help="Net rotation that closes a window, deg (smaller: noisier axes, Woltring).",
        ),
    ] = HelicalOptions.min_angle_deg,
    summary_path: Annotated[
        Path | None,
        typer.Option("--summary", help="Also write the mean axis and the fixed-hinge fit here."),
    ] = None,
):
    """Finite helical axes of windows of net rotation, their mean axis and the hinge fit."""
    from ..stages import helical

    report = helical.run(pose, output, min_angle_deg=min_angle_deg, summary_path=summary_path)
    s = report.summary
    typer.echo(
        f"mastic helical: {s['windows']} windows of {min_angle_deg:g} deg; hinge RMS "
        f"residual at the IP {s['hinge_rms_residual_mm']:.3f} mm"
    )
    _wrote("helical", report)


@_command("precision")
def precision_cmd(
    rest: Annotated[Path, typer.Argument(help="Marker track of a still (rest) trial.")],
    output: Annotated[
        Path, typer.Option("--output", "-o", help="Noise table (.csv or .parquet).")
    ] = Path("noise.csv"),
    markers: Annotated[
        Path | None,
        typer.Option("--markers", help="Marker set (TOML). Default: the sample tracks' set."),
    ] = None,
    movement: Annotated[
        Path | None,
        typer.Option("--movement", help="A movement trial: suggest a low-pass cutoff (Winter)."),
    ] = None,
    window_s: Annotated[
        float, typer.Option("--window-s", help="Running-median width, s.")
    ] = PrecisionOptions.window_s,
    cutoff_hz: Annotated[
        float, typer.Option("--cutoff-hz", help="Low-pass of the rest trial's poses, Hz.")
    ] = PrecisionOptions.cutoff_hz,
    filter: Annotated[
        bool, typer.Option("--filter/--no-filter", help="Low-pass the rest trial as ingest does.")
    ] = PrecisionOptions.filter,
    landmarks: Annotated[
        Path | None,
        typer.Option(
            "--landmarks",
            help="LANDMARKS.toml from `mastic calibrate`: the IP is its incisor landmark.",
        ),
    ] = None,
    fps: Fps = None,
):
    """Noise floor at rest (pose RMS per axis, marker jitter) and Winter's cutoff."""
    from ..stages import precision

    report = precision.run(
        rest,
        output,
        PrecisionOptions(
            markers=markers,
            movement=movement,
            window_s=window_s,
            cutoff_hz=cutoff_hz,
            filter=filter,
            landmarks=landmarks,
            fps=fps,
        ),
    )
    for _, r in report.table.iterrows():
        typer.echo(f"  {r['quantity']:24s} {r['value']:10.4g} {r['unit']}")
    _wrote("precision", report)


@command(app, "harmonics", rich_help_panel="Analysis")
def harmonics_cmd(
    input: Annotated[
        Path | None,
        typer.Argument(help="Lengths table. Default: lengths of the bundled chewing track."),
    ] = None,
    output: Annotated[
        Path,
        typer.Option("--output", "-o", help="Harmonics table (.parquet or .csv)."),
    ] = Path("harmonics.parquet"),
    harmonics_k: Annotated[
        int, typer.Option("--harmonics", "-k", help="Number of harmonics K.")
    ] = HARMONICS.harmonics_k,
    f0_hz: Annotated[
        float | None,
        typer.Option(
            "--f0-hz", help="Chewing frequency, Hz (default: estimated, shared by all muscles)."
        ),
    ] = None,
    resample_hz: Annotated[
        float | None,
        typer.Option(
            "--resample-hz", help="Also write the fitted series sampled at this rate, Hz."
        ),
    ] = None,
    cycles: Annotated[int, typer.Option(help="Cycles of the series to write.")] = HARMONICS.cycles,
    resampled_path: Annotated[
        Path | None,
        typer.Option(
            "--series", help="Where to write the series (default: <output>_series.parquet)."
        ),
    ] = None,
    start_s: Annotated[
        float | None,
        typer.Option("--start-s", help="Fit only from this time, s (e.g. after a rest window)."),
    ] = None,
    end_s: Annotated[
        float | None, typer.Option("--end-s", help="Fit only up to this time, s.")
    ] = None,
    config: Config = None,
    chewing_only: Annotated[
        bool,
        typer.Option(
            "--chewing-only/--whole-recording",
            help="Without --start-s/--end-s: fit only the detected chewing part "
            "(docs/analysis.md), not the rest around it.",
        ),
    ] = HARMONICS.chewing_only,
):
    """Fourier series of the muscle lengths: f0, amplitudes and phases, R^2 (mm, deg, Hz)."""
    from ..stages import harmonics

    opts = HarmonicsOptions(
        harmonics_k=harmonics_k,
        f0_hz=f0_hz,
        resample_hz=resample_hz,
        cycles=cycles,
        resampled_path=resampled_path,
        start_s=start_s,
        end_s=end_s,
        config=config,
        chewing_only=chewing_only,
    )
    report = harmonics.run(input, output, opts)
    warn("mastic harmonics", report.warnings)
    s = report.summary
    typer.echo(
        f"mastic harmonics: f0 {s['f0_hz']:.4f} Hz "
        f"({'estimated' if s['estimated'] else 'given'}), K = {harmonics_k} -> "
        + ", ".join(str(p) for p in report.outputs)
    )
    for line in render.harmonics_rows(s["rows"]):
        typer.echo(line)
