"""The development commands ``bench`` and ``synth``.

Defaults come from the options dataclasses (``options.py``); the stages validate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..options import BenchOptions, SynthOptions
from .app import app, command
from .types import Config, Fps, Model

SYNTH, BENCH = SynthOptions, BenchOptions


@command(app, "bench", rich_help_panel="Development")
def bench_cmd(
    output_dir: Annotated[
        Path | None,
        typer.Option(
            "--output-dir",
            "-o",
            help="Folder for bench.parquet, bench.csv, bench_frames.parquet, bench.md. "
            "Without -o nothing is written: the tables are only printed.",
        ),
    ] = None,
    tracks: Annotated[
        list[Path] | None,
        typer.Option(
            "--track",
            metavar="<path>",
            help="Your own pose table, marker track or lengths table (repeatable; files with "
            "the same name are told apart as folder/name or name-2). "
            "Default: the bundled chewing and opening tracks.",
        ),
    ] = None,
    quick: Annotated[
        bool, typer.Option(help="Every 10th frame, one repeat: seconds.")
    ] = BENCH.quick,
    repeats: Annotated[int, typer.Option(help="Timing: best of this many runs.")] = BENCH.repeats,
    stop: Annotated[
        str, typer.Option(help="Stop rule for our solvers: step (Eq. 16), scaled, residual.")
    ] = BENCH.stop,
    model: Model = None,
    config: Config = None,
    fps: Fps = None,
):
    """The paper's Table 1 and 2, and our own comparison, measured on this machine."""  # noqa: D401 (the --help text)
    from ..progress import progress_bar
    from ..stages import bench

    opts = BenchOptions(
        tracks=tuple(tracks) if tracks else None,
        quick=quick,
        repeats=repeats,
        stop=stop,
        model=model,
        config=config,
        fps=fps,
    )
    with progress_bar("mastic bench", None) as update:

        def progress(msg, done, total):
            update(done, total=total, note=msg)

        report = bench.run(output_dir, opts, progress=progress)
    typer.echo(report.summary["markdown"])
    if report.outputs:
        typer.echo("mastic bench: wrote " + ", ".join(str(p) for p in report.outputs))


@command(app, "synth", rich_help_panel="Development")
def synth_cmd(
    kind: Annotated[
        str,
        typer.Argument(
            help="chewing, opening, or calibration (a pointer session for mastic calibrate)."
        ),
    ] = "chewing",
    output_dir: Annotated[
        Path, typer.Option("--output-dir", "-o", help="Folder to write to.")
    ] = Path("."),
    seed: Annotated[int, typer.Option(help="Random seed.")] = SYNTH.seed,
    duration_s: Annotated[
        float | None,
        typer.Option(
            "--duration-s",
            help="Length, s, above 1 and up to 3600. Default: 4 s chewing, 5.5 s opening.",
        ),
    ] = None,
    config: Config = None,
    head: Annotated[
        bool,
        typer.Option("--head/--head-fixed", help="Skull markers with head motion, or head-fixed."),
    ] = SYNTH.head,
):
    """Synthetic marker track with known truth (how the sample tracks were made)."""
    from ..stages import synth

    opts = SynthOptions(seed=seed, duration_s=duration_s, config=config, head=head)
    report = synth.run(kind, output_dir, opts)
    typer.echo(
        f"mastic synth: {report.summary['frames']} frames -> "
        + ", ".join(str(p) for p in report.outputs)
    )
