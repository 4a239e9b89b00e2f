"""The pipeline commands ``ingest``, ``ik`` and ``fk``: each parses, calls one stage, formats.

Defaults come from the options dataclasses (``options.py``); the stages validate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..options import FKOptions, IKOptions, IngestOptions
from . import render
from .app import app, command
from .types import Config, Fps, warn

IK, FK, INGEST = IKOptions, FKOptions, IngestOptions


@command(app, "ingest", rich_help_panel="Pipeline")
def ingest_cmd(
    input: Annotated[
        Path | None,
        typer.Argument(
            help="Marker track: CSV (time_s or frame, <marker>_x/_y/_z in mm), "
            "TRC (OpenSim, Vicon, Qualisys) or C3D. Default: the bundled chewing track."
        ),
    ] = None,
    output: Annotated[
        Path,
        typer.Option("--output", "-o", help="Pose table: .parquet, .csv or OpenSim .mot."),
    ] = Path("pose.parquet"),
    markers: Annotated[
        Path | None,
        typer.Option("--markers", help="Marker set (TOML). Default: the sample tracks' set."),
    ] = None,
    cutoff_hz: Annotated[
        float,
        typer.Option(
            "--cutoff-hz", help="Low-pass cutoff, Hz: the -3 dB point of the zero-lag filter."
        ),
    ] = INGEST.cutoff_hz,
    filter_order: Annotated[
        int,
        typer.Option("--filter-order", help="Butterworth order per pass (zero-lag: twice this)."),
    ] = INGEST.filter_order,
    max_gap_s: Annotated[
        float,
        typer.Option(
            "--max-gap-s", help="Fill marker gaps up to this long (s); longer ones stay invalid."
        ),
    ] = INGEST.max_gap_s,
    fps: Annotated[
        float | None,
        typer.Option(
            "--fps",
            help="Frame rate, Hz: overrides the file's own rate (time column, TRC DataRate, "
            "C3D POINT:RATE); needed for a CSV with a frame column instead of time_s.",
        ),
    ] = None,
    filter: Annotated[
        bool, typer.Option("--filter/--no-filter", help="Low-pass the markers (off: raw data).")
    ] = INGEST.filter,
    markers_out: Annotated[
        Path | None,
        typer.Option(
            "--markers-out",
            help="Also write the gap-filled, filtered markers, mm: .trc (OpenSim's IK) or .csv.",
        ),
    ] = None,
    markers_frame: Annotated[
        str,
        typer.Option(
            "--markers-frame",
            help="Frame of --markers-out: lab (as recorded) or skull ({S}, head motion "
            "taken out: the frame of the `mastic osim` model, for OpenSim's IK).",
        ),
    ] = INGEST.markers_frame,
    landmarks: Annotated[
        Path | None,
        typer.Option(
            "--landmarks",
            help="LANDMARKS.toml from `mastic calibrate`: the IP is its incisor landmark "
            "(incisor_mm of the marker set is not used).",
        ),
    ] = None,
    landmarks_out: Annotated[
        Path | None,
        typer.Option(
            "--landmarks-out",
            help="Also write every landmark's path in {S}, mm (.parquet or .csv); needs "
            "--landmarks.",
        ),
    ] = None,
):
    """Marker track -> 7 Hz low-pass -> rigid fits -> incisor-point pose table."""
    from ..stages import ingest

    opts = IngestOptions(
        markers=markers,
        cutoff_hz=cutoff_hz,
        filter_order=filter_order,
        max_gap_s=max_gap_s,
        fps=fps,
        filter=filter,
        markers_out=markers_out,
        markers_frame=markers_frame,
        landmarks=landmarks,
        landmarks_out=landmarks_out,
    )
    report = ingest.run(input, output, opts)
    s, f = report.summary, report.summary["filter"]
    typer.echo(
        f"mastic ingest: {s['frames']} frames at {s['rate_hz']:.6g} Hz ({s['rate_source']}) "
        f"from {s['input']} -> {output}"
    )
    if f:
        typer.echo(
            f"  low-pass {f['cutoff_hz']:g} Hz (-3 dB, zero-lag order "
            f"{f['effective_order']}, design {f['design_hz']:.3f} Hz)"
        )
    else:
        typer.echo("  no low-pass (--no-filter)")
    typer.echo(
        f"  rebuilt {s['rebuilt_samples']} hidden marker samples from their cluster; "
        f"filled {s['filled_samples']} in short gaps"
    )
    typer.echo(
        f"  invalid frames {s['invalid_frames']}; max fit rms mandible "
        f"{s['mandible_rms_mm_max']:.3f} mm, skull {s['skull_rms_mm_max']:.3f} mm"
    )
    if markers_out is not None:
        typer.echo(f"  filtered markers ({markers_frame} frame) -> {markers_out}")
    if landmarks_out is not None:
        typer.echo(f"  landmark paths in {{S}} -> {landmarks_out}")
    warn("mastic ingest", report.warnings)


@command(app, "ik", rich_help_panel="Pipeline")
def ik_cmd(
    input: Annotated[
        Path | None,
        typer.Argument(
            help="Pose table (.parquet/.csv, mm/deg; OpenSim .mot), or marker track "
            "(.csv/.trc). Default: the bundled chewing pose table."
        ),
    ] = None,
    output: Annotated[
        Path,
        typer.Option(
            "--output",
            "-o",
            help="Lengths table: .parquet, .csv or OpenSim .sto (m), by extension.",
        ),
    ] = Path("lengths.parquet"),
    config: Config = None,
    markers: Annotated[
        Path | None, typer.Option("--markers", help="Marker set (TOML) when INPUT is a track.")
    ] = None,
    rates: Annotated[
        bool,
        typer.Option(
            "--rates/--no-rates",
            help="Also write lengthening speed (mm/s) and acceleration (mm/s^2).",
        ),
    ] = IK.rates,
    summary_path: Annotated[
        Path | None,
        typer.Option(
            "--summary", help="Also write the muscle summary table here (.csv or .parquet)."
        ),
    ] = None,
    fps: Fps = None,
):
    """Inverse kinematics: pose -> six muscle lengths (mm), speeds and accelerations."""
    from ..stages import ik

    opts = IKOptions(
        config=config, rates=rates, markers=markers, summary_path=summary_path, fps=fps
    )
    report = ik.run(input, output, opts)
    warn("mastic ik", report.warnings)
    s = report.summary
    typer.echo(
        f"mastic ik: {s['frames']} frames from {s['input']} "
        f"({s['invalid_frames']} invalid) -> {output}"
    )
    typer.echo(render.muscle_summary(s["muscles"]))


@command(app, "fk", rich_help_panel="Pipeline")
def fk_cmd(
    input: Annotated[
        Path | None,
        typer.Argument(
            help="Lengths table (Parquet/CSV, <muscle>_mm columns; OpenSim .sto, <muscle> in m). "
            "Default: lengths of the bundled chewing track."
        ),
    ] = None,
    output: Annotated[
        Path,
        typer.Option(
            "--output", "-o", help="FK table: .parquet, .csv or OpenSim .mot (poses only)."
        ),
    ] = Path("fk.parquet"),
    order: Annotated[
        int,
        typer.Option(
            help="Convergence order 2..8: 2 Newton (Eq. 5), "
            "3 Darvishi-Barati (Eq. 13-14), k: k-1 substeps."
        ),
    ] = FK.order,
    tol: Annotated[
        float,
        typer.Option(
            help="Stop tolerance, in the unit of --stop (metres; 'step' mixes metres and radians)."
        ),
    ] = FK.tol,
    stop: Annotated[
        str,
        typer.Option(
            help="Stop rule: step (Eq. 16, the paper's), "
            "scaled (angles x platform radius, m), "
            "residual (leg-length error, m)."
        ),
    ] = FK.stop,
    guess: Annotated[
        str,
        typer.Option(
            help="Initial guess: nn (network), rest (closed pose), "
            "previous (warm start from the frames before: their pose, extrapolated)."
        ),
    ] = FK.guess,
    max_iter: Annotated[
        int, typer.Option("--max-iter", help="Iteration cap per frame.")
    ] = FK.max_iter,
    model: Annotated[
        Path | None,
        typer.Option(help="Network model (.npz) for --guess nn. Default: the bundled model."),
    ] = None,
    config: Config = None,
    fallback: Annotated[
        bool,
        typer.Option(
            "--fallback/--no-fallback", help="Levenberg-Marquardt for frames whose residual grows."
        ),
    ] = FK.fallback,
    threads: Annotated[
        int | None,
        typer.Option(help="Threads of the compiled FK kernel. Default: all cores."),
    ] = None,
):
    """Forward kinematics: muscle lengths -> pose, hybrid network + Newton of order k."""
    from ..stages import fk

    opts = FKOptions(
        order=order,
        tol=tol,
        stop=stop,
        guess=guess,
        max_iter=max_iter,
        model=model,
        config=config,
        fallback=fallback,
        threads=threads,
    )
    report = fk.run(input, output, opts)
    for line in render.fk_summary(report.summary, output, opts):
        typer.echo(line)
    warn("mastic fk", report.warnings)
