"""The commands: each parses its options, calls one stage and formats its report.

Defaults come from the options dataclasses (``options.py``); the stages validate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..options import (
    BenchOptions,
    FKOptions,
    HarmonicsOptions,
    IKOptions,
    IngestOptions,
    MarkersOptions,
    OsimOptions,
    RobotOptions,
    SynthOptions,
    TrainOptions,
)
from . import render
from .app import MasticCommand, app, command
from .types import Config, Fps, Model, warn

IK, FK, TRAIN, INGEST = IKOptions, FKOptions, TrainOptions, IngestOptions
SYNTH, BENCH, HARMONICS, ROBOT = SynthOptions, BenchOptions, HarmonicsOptions, RobotOptions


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
            "previous (warm start from the previous frame)."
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


def _layers(hidden: str | None) -> tuple[int, ...] | None:
    """Parse ``--hidden 15,20`` into (15, 20); the network checks the ranges."""
    if hidden is None:
        return None
    try:
        return tuple(int(h) for h in hidden.split(","))
    except ValueError:
        raise typer.BadParameter(
            f"expected sizes like 15,20, got {hidden!r}", param_hint="--hidden"
        ) from None


@command(app, "train", rich_help_panel="Setup")
def train_cmd(
    output: Annotated[Path, typer.Option("--output", "-o", help="Model file (.npz).")] = Path(
        "model.npz"
    ),
    config: Config = None,
    paper: Annotated[
        bool,
        typer.Option(
            "--paper",
            help="The paper's network: 15,20 hidden, 500 samples, lm (MINPACK), --max-nfev 400. "
            "Giving --samples, --hidden, --algorithm or --max-nfev with it is exit 2.",
        ),
    ] = TRAIN.paper,
    samples: Annotated[
        int | None,
        typer.Option(help="Workspace samples (20% held out). [default: 4000; --paper: 500]"),
    ] = None,
    seed: Annotated[
        int, typer.Option(help="Random seed (sampling and initial weights), 0 or more.")
    ] = TRAIN.seed,
    algorithm: Annotated[
        str | None,
        typer.Option(
            help="lm-normal (Levenberg-Marquardt on the normal equations, as MATLAB's trainlm), "
            "lm (MINPACK's Levenberg-Marquardt) or lbfgs (scikit-learn). "
            "[default: lm-normal; --paper: lm]"
        ),
    ] = None,
    hidden: Annotated[
        str | None,
        typer.Option(help="Hidden layer sizes, comma-separated. [default: 30,30; --paper: 15,20]"),
    ] = None,
    max_nfev: Annotated[
        int | None,
        typer.Option(
            "--max-nfev",
            help="lm: cap on evaluations; lm-normal: cap on iterations. "
            "[default: 150; --paper: 400]",
        ),
    ] = None,
):
    """Train the initial-guess network on workspace samples (lengths from IK).

    With no option: the bundled default network (make model). With --paper: the
    paper's network (make model-paper).
    """
    from ..progress import progress_bar
    from ..stages import train

    opts = TrainOptions(
        config=config,
        paper=paper,
        samples=samples,
        seed=seed,
        algorithm=algorithm,
        hidden=_layers(hidden),
        max_nfev=max_nfev,
    )
    label = "mastic train" + (" --paper" if paper else "")
    with progress_bar(label, None) as update:

        def progress(n, total, mse):
            update(n, total=total, note=f"train MSE {mse:.2e}")

        report = train.run(output, opts, progress=progress)
    s = report.summary
    typer.echo(
        f"mastic train: {s['algorithm']} {'-'.join(map(str, s['hidden']))} on {s['train']} "
        f"samples ({s['held_out']} held out; dropped "
        + ", ".join(f"{n} {why.replace('_', ' ')}" for why, n in s["dropped"].items())
        + f") in {s['fit_time_s']:.1f} s "
        f"-> {report.outputs[0]}"
    )
    for name, unit in (("position_mm", "mm"), ("angle_deg", "deg")):
        e = s["accuracy"][name]
        typer.echo(
            f"  held-out {name.split('_')[0]} error: median {e['median']:.4f} {unit}, "
            f"95% {e['p95']:.4f} {unit}, max {e['max']:.4f} {unit}"
        )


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


@command(app, "markers", rich_help_panel="Setup")
def markers_cmd(
    input: Annotated[
        Path | None,
        typer.Argument(help="Marker track: CSV, TRC or C3D. Default: the bundled chewing track."),
    ] = None,
    template: Annotated[
        Path | None,
        typer.Option(
            "--template",
            help="Also write a commented marker set (.toml): every label under mandible "
            "to sort into skull and mandible, a rest window where every marker is seen.",
        ),
    ] = None,
    fps: Annotated[
        float | None,
        typer.Option("--fps", help="Frame rate, Hz: overrides the file's own rate."),
    ] = None,
):
    """What a recording holds: format, rate, units; per marker % seen, longest gap, position."""  # noqa: D401 (the --help text)
    from ..stages import markers

    report = markers.run(input, MarkersOptions(template=template, fps=fps))
    s = report.summary
    typer.echo(f"mastic markers: {s['input']}")
    typer.echo(
        f"  {s['format']}, units {s['units']}, {s['rate_hz']:.6g} Hz ({s['rate_source']}), "
        f"{s['frames']} frames, {s['duration_s']:.3f} s from t = {s['start_s']:.6g} s"
    )
    reader = s["reader"]
    if "first_frame" in reader and reader["first_frame"] is not None:
        typer.echo(f"  first frame in the file: {reader['first_frame']:g}")
    if "analog" in reader:
        typer.echo(f"  {reader['analog']}")
    if reader.get("time_deviation_s") is not None:  # a TRC's times against its DataRate
        typer.echo(
            f"  times within {reader['time_deviation_s'] * 1e3:.3g} ms of the DataRate grid; "
            f"{reader['missing_frames']} frame(s) missing"
        )
    for line in render.marker_table(report.table):
        typer.echo(line)
    for line in render.complete_windows(s["complete_windows_s"], s["rest_window_s"]):
        typer.echo(line)
    if report.outputs:
        typer.echo(
            f"  -> {report.outputs[0]}: {s['markers']} labels under mandible; sort them into "
            "skull and mandible, check rest_s, incisor_mm and skull_axes"
        )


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


@app.command("calibrate", cls=MasticCommand, rich_help_panel="Setup")
def calibrate_cmd(
    protocol: Annotated[
        Path,
        typer.Argument(
            help="Protocol (TOML): the marker set, the pointer's markers and pivot trial, "
            "one hold per landmark (docs/recording.md)."
        ),
    ],
    output: Annotated[
        Path,
        typer.Option(
            "--output", "-o", help="LANDMARKS.toml to write (mm, per landmark's cluster)."
        ),
    ] = Path("landmarks.toml"),
):
    """Pivot-calibrate the pointer, digitise the landmarks (incisor, condyles): LANDMARKS.toml."""
    from ..stages import calibrate

    report = calibrate.run(protocol, output)
    s, p = report.summary, report.summary["pivot"]
    typer.echo(f"mastic calibrate: {s['protocol']} -> {output}")
    typer.echo(
        f"  pivot {p['trial']}: {p['frames']} frames, tip rms {p['rms_mm']:.3f} mm, largest "
        f"{p['max_residual_mm']:.3f} mm, condition {p['condition']:.3g}, swing "
        f"{p['swing_deg'][0]:.1f} / {p['swing_deg'][1]:.1f} deg RMS"
    )
    for lm in s["landmarks"]:
        a, b = lm["window_s"]
        noise = ", ".join(f"{v:.3f}" for v in lm["noise_mm"])
        typer.echo(
            f"  {lm['name']} ({lm['body']}): still {a:.3f}-{b:.3f} s ({lm['frames']} frames), "
            f"noise (MAD) {noise} mm"
        )
