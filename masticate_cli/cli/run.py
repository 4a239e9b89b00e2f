"""``mastic run``: one recording through every stage, or a batch of them and the cohort."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..options import RunOptions
from . import render
from .app import app, command, name_flags
from .types import Config, Fps, Model, get_current_context, warn

RUN = RunOptions


@command(app, "run", rich_help_panel="Pipeline")
def run_cmd(
    inputs: Annotated[
        list[Path] | None,
        typer.Argument(
            help="Recordings: marker tracks (CSV/TRC/C3D) or pose tables; files, quoted "
            "globs ('data/*.c3d') or folders. Default: the bundled chewing track.",
            metavar="INPUT",
            show_default=False,
        ),
    ] = None,
    output_dir: Annotated[
        Path,
        typer.Option(
            "--output-dir",
            "-o",
            help="Folder for all outputs. One input file: its tables and figures; several, "
            "a glob or a folder: one folder per recording and cohort.parquet/.csv.",
        ),
    ] = Path("mastic_out"),
    markers: Annotated[
        Path | None,
        typer.Option(
            "--markers",
            help="Marker set (TOML), for recordings without their own <stem>.markers.toml.",
        ),
    ] = None,
    landmarks: Annotated[
        Path | None,
        typer.Option(
            "--landmarks",
            help="LANDMARKS.toml (mastic calibrate), for recordings without their own "
            "<stem>.landmarks.toml; adds landmarks.parquet.",
        ),
    ] = None,
    config: Config = None,
    model: Model = None,
    order: Annotated[int, typer.Option(help="FK order (2..8).")] = RUN.order,
    tol: Annotated[float, typer.Option(help="FK stop tolerance (Eq. 16, m/rad).")] = RUN.tol,
    threads: Annotated[
        int | None, typer.Option(help="Threads of the FK kernel. Default: all cores.")
    ] = None,
    figures: Annotated[
        bool,
        typer.Option("--figures/--no-figures", help="Also draw the figures (needs matplotlib)."),
    ] = RUN.figures,
    rate_hz: Annotated[
        float | None,
        typer.Option(
            "--rate-hz",
            help="End with actuator setpoints at this controller rate, Hz (needs "
            "[actuators] in the config; slowed to its speed/acceleration limits).",
        ),
    ] = None,
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs",
            "-j",
            help="Recordings run at once, in parallel processes. Default: the number of cores.",
            show_default=False,
        ),
    ] = None,
    fps: Fps = None,
):
    """The whole pipeline: ingest, IK, FK (network + order 3), harmonics, summaries, figures."""  # noqa: D401 (the --help text)
    from ..batch import check_batch_options, discover_inputs

    options = dict(
        markers=markers, config=config, model=model, order=order, tol=tol, rate_hz=rate_hz, fps=fps
    )
    if landmarks is not None:
        options["landmarks"] = landmarks
    jobs = check_batch_options(jobs, **options)
    found = discover_inputs(inputs or [])
    if found.batch:
        run_batch_cmd(found, output_dir, jobs=jobs, **options, figures=figures)
        return
    from ..stages import run

    input = found.paths[0] if found.paths else None
    report = run.run(input, output_dir, RunOptions(**options, threads=threads, figures=figures))
    for line in render.run_summary(report.summary):
        typer.echo(line)
    typer.echo(f"mastic run: wrote {len(report.outputs)} files to {output_dir}/")
    for p in report.outputs:
        typer.echo(f"  {p}")
    warn("mastic run", report.warnings)


def run_batch_cmd(found, output_dir: Path, *, jobs: int, **options) -> None:
    """``mastic run`` on a batch: the picked files, a progress bar, the cohort."""
    from ..batch import check_batch_output, run_batch
    from ..progress import progress_bar

    check_batch_output(output_dir, found.paths, **options)
    for note in found.notes:
        typer.echo(f"mastic run: {note}")
    total = len(found.paths)
    typer.echo(f"mastic run: {total} recording(s), {min(jobs, total)} at a time -> {output_dir}/")

    with progress_bar("recordings", total) as update:

        def progress(done, total, outcome):
            row = outcome["row"]
            if row["status"] != "ok":
                reason = row["reason"].removeprefix(f"{row['input']}: ")
                ctx = get_current_context()
                reason = name_flags(reason, ctx.command, ctx.find_root().command)
                update(message=f"mastic run: {row['input']}: failed: {reason}")
            update(advance=1)

        report = run_batch(found.paths, output_dir, jobs=jobs, progress=progress, **options)
    c = report.cohort
    for line in render.cohort_table(c):
        typer.echo(line)
    failed = int((c["status"] != "ok").sum())
    typer.echo(
        f"mastic run: {total - failed} of {total} recording(s) ok, {failed} failed -> "
        + ", ".join(str(p) for p in report.outputs)
    )
    warn("mastic run", report.warnings)
    if report.exit_code:
        raise typer.Exit(report.exit_code)
