"""The ``mastic`` command: parse options, call one pipeline function, format.

Exit codes (CONTRACT.md): 0 success, 1 bad data, 2 bad usage. Every failure
is one line on stderr, never a traceback.
"""

from __future__ import annotations

import math
import os
import signal
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from typer.core import TyperGroup

try:  # typer >= 0.24 vendors click
    from typer._click import exceptions as click_exc
except ImportError:  # pragma: no cover - older typer on top of click
    from click import exceptions as click_exc

from . import __version__
from .columns import MM_PER_M
from .errors import MasticError


class Signalled(BaseException):
    """SIGINT or SIGTERM, raised in the main thread so ``finally`` blocks clean up.

    A BaseException that click does not intercept (it turns KeyboardInterrupt
    into Abort after printing an empty line).
    """

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextmanager
def signals_as_exceptions():
    """While the command runs, SIGINT and SIGTERM raise ``Signalled``; restored after."""

    def handler(signum, _frame):
        raise Signalled(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


class OneLineErrors(TyperGroup):
    """Turn usage errors and domain errors into one stderr line and an exit code."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            rv = super().main(
                args=args,
                prog_name=prog_name or "mastic",
                complete_var=complete_var,
                standalone_mode=False,
                **extra,
            )
        except getattr(click_exc, "NoArgsIsHelpError", ()) as exc:
            print(exc.format_message())  # a bare `mastic` or `mastic plot`: the help
            sys.exit(0)
        except click_exc.UsageError as exc:
            cmd = exc.ctx.command_path if exc.ctx is not None else "mastic"
            _fail(f"{cmd}: {exc.format_message()}", 2)
        except Signalled as exc:
            _fail_on_signal(exc.signum)
        except typer.Abort:
            _fail("mastic: interrupted", 130)
        except click_exc.ClickException as exc:
            _fail(f"mastic: {exc.format_message()}", exc.exit_code)
        except MasticError as exc:
            _fail(f"mastic: error: {exc}", exc.exit_code)
        except OSError as exc:
            _fail(f"mastic: error: {exc.filename or ''}: {exc.strerror or exc}", 1)
        except KeyboardInterrupt:
            _fail("mastic: interrupted", 130)
        except Exception as exc:  # a bug, not the input: still one line (MASTIC_DEBUG=1: trace)
            _fail(f"mastic: internal error: {type(exc).__name__}: {exc} (please report it)", 1)
        sys.exit(rv if isinstance(rv, int) else 0)


def _fail_on_signal(signum: int):
    if signum == signal.SIGTERM:
        _fail("mastic: terminated", 128 + signal.SIGTERM)
    _fail("mastic: interrupted", 128 + signal.SIGINT)


def _fail(message: str, code: int):
    if os.environ.get("MASTIC_DEBUG") and sys.exc_info()[0] is not None:
        import traceback

        traceback.print_exc()
    print(" ".join(message.split()), file=sys.stderr)
    sys.exit(code)


app = typer.Typer(
    cls=OneLineErrors,
    name="mastic",
    help="Jaw-motion kinematics: markers -> incisor pose -> muscle lengths -> pose again.",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def _version(value: bool):
    if value:
        typer.echo(f"mastic {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Show the version.")
    ] = False,
):
    """mastic: jaw-motion kinematics for a 6-UPS mastication robot."""


def warn(command: str, messages) -> None:
    for m in messages:
        typer.echo(f"{command}: warning: {m}", err=True)


Config = Annotated[
    Path | None,
    typer.Option("--config", "-c", help="Geometry config (TOML, mm). Default: the built-in jaw."),
]


@app.command("ik")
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
    ] = True,
    summary: Annotated[
        Path | None,
        typer.Option(
            "--summary", help="Also write the muscle summary table here (.csv or .parquet)."
        ),
    ] = None,
):
    """Inverse kinematics: pose -> six muscle lengths (mm), speeds and accelerations."""
    from .pipeline import ik

    report = ik(input, output, config=config, rates=rates, markers=markers, summary_path=summary)
    s = report.summary
    typer.echo(
        f"mastic ik: {s['frames']} frames from {s['input']} "
        f"({s['invalid_frames']} invalid) -> {output}"
    )
    typer.echo(format_muscle_summary(s["muscles"]))


def format_muscle_summary(rows) -> str:
    head = (
        f"{'muscle':<14}{'min mm':>9}{'max mm':>9}{'range mm':>10}{'range %':>9}{'peak mm/s':>11}"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['muscle']:<14}{r['min_mm']:>9.2f}{r['max_mm']:>9.2f}{r['range_mm']:>10.2f}"
            f"{r['range_pct']:>9.1f}{r['peak_speed_mm_s']:>11.1f}"
        )
    return "\n".join(lines)


@app.command("fk")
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
    ] = 3,
    tol: Annotated[
        float,
        typer.Option(
            help="Stop tolerance, in the unit of --stop (metres; 'step' mixes metres and radians)."
        ),
    ] = 1e-10,
    stop: Annotated[
        str,
        typer.Option(
            help="Stop rule: step (Eq. 16, the paper's), "
            "scaled (angles x platform radius, m), "
            "residual (leg-length error, m)."
        ),
    ] = "step",
    guess: Annotated[
        str,
        typer.Option(
            help="Initial guess: nn (network), rest (closed pose), "
            "previous (warm start from the previous frame)."
        ),
    ] = "nn",
    max_iter: Annotated[int, typer.Option("--max-iter", help="Iteration cap per frame.")] = 50,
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
    ] = True,
    threads: Annotated[
        int | None,
        typer.Option(help="Threads of the compiled FK kernel. Default: all cores."),
    ] = None,
):
    """Forward kinematics: muscle lengths -> pose, hybrid network + Newton of order k."""
    from .pipeline import fk

    report = fk(
        input,
        output,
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
    s = report.summary
    typer.echo(f"mastic fk: {s['frames']} frames from {s['input']} -> {output}")
    typer.echo(f"  guess {guess}, order {order}, stop {stop} < {tol:g}, threads {s['threads']}")
    typer.echo(
        f"  converged {s['converged']}/{s['frames']}   statuses: "
        + ", ".join(f"{k} {v}" for k, v in s["statuses"].items())
    )
    typer.echo(
        f"  iterations mean {s['iterations_mean']:.3f}, max {s['iterations_max']}; "
        f"worst residual {s['residual_max_mm']:.3g} mm; fallback {s['fallback_frames']}"
    )
    typer.echo(
        f"  time {s['time_s'] * 1e3:.1f} ms "
        f"({s['time_s'] / max(s['frames'], 1) * 1e6:.1f} us/frame)"
    )
    warn("mastic fk", report.warnings)


@app.command("train")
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
    ] = False,
    samples: Annotated[
        int | None,
        typer.Option(help="Workspace samples (20% held out). [default: 4000; --paper: 500]"),
    ] = None,
    seed: Annotated[
        int, typer.Option(help="Random seed (sampling and initial weights), 0 or more.")
    ] = 0,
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
    from .pipeline import train
    from .progress import progress_bar

    layers = None
    if hidden is not None:
        try:
            layers = tuple(int(h) for h in hidden.split(","))
        except ValueError:
            raise typer.BadParameter(
                f"expected sizes like 15,20, got {hidden!r}", param_hint="--hidden"
            ) from None
    label = "mastic train" + (" --paper" if paper else "")
    with progress_bar(label, None) as update:

        def progress(n, total, mse):
            update(n, total=total, note=f"train MSE {mse:.2e}")

        report = train(
            output,
            config=config,
            paper=paper,
            samples=samples,
            seed=seed,
            algorithm=algorithm,
            hidden=layers,
            max_nfev=max_nfev,
            progress=progress,
        )
    s = report.summary
    typer.echo(
        f"mastic train: {s['algorithm']} {s['hidden']} on {s['train']} samples "
        f"({s['held_out']} held out, dropped {s['dropped']}) in {s['fit_time_s']:.1f} s "
        f"-> {report.outputs[0]}"
    )
    for name, unit in (("position_mm", "mm"), ("angle_deg", "deg")):
        e = s["accuracy"][name]
        typer.echo(
            f"  held-out {name.split('_')[0]} error: median {e['median']:.4f} {unit}, "
            f"95% {e['p95']:.4f} {unit}, max {e['max']:.4f} {unit}"
        )


@app.command("ingest")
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
    ] = 7.0,
    filter_order: Annotated[
        int,
        typer.Option("--filter-order", help="Butterworth order per pass (zero-lag: twice this)."),
    ] = 4,
    max_gap_s: Annotated[
        float,
        typer.Option(
            "--max-gap-s", help="Fill marker gaps up to this long (s); longer ones stay invalid."
        ),
    ] = 0.1,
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
    ] = True,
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
    ] = "lab",
):
    """Marker track -> 7 Hz low-pass -> rigid fits -> incisor-point pose table."""
    from .pipeline import ingest

    report = ingest(
        input,
        output,
        markers=markers,
        cutoff_hz=cutoff_hz,
        filter_order=filter_order,
        max_gap_s=max_gap_s,
        fps=fps,
        filter=filter,
        markers_out=markers_out,
        markers_frame=markers_frame,
    )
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
    typer.echo(f"  filled {s['filled_samples']} marker samples in short gaps")
    typer.echo(
        f"  invalid frames {s['invalid_frames']}; max fit rms mandible "
        f"{s['mandible_rms_mm_max']:.3f} mm, skull {s['skull_rms_mm_max']:.3f} mm"
    )
    if markers_out is not None:
        typer.echo(f"  filtered markers ({markers_frame} frame) -> {markers_out}")


@app.command("markers")
def markers_cmd(
    input: Annotated[
        Path | None,
        typer.Argument(help="Marker track: CSV, TRC or C3D. Default: the bundled chewing track."),
    ] = None,
    template: Annotated[
        Path | None,
        typer.Option(
            "--template",
            help="Also write a marker-set skeleton (.toml) listing every label under "
            "mandible, to sort into skull and mandible.",
        ),
    ] = None,
    fps: Annotated[
        float | None,
        typer.Option("--fps", help="Frame rate, Hz: overrides the file's own rate."),
    ] = None,
):
    """What a recording holds: format, rate, frames, units; per marker % seen, longest gap."""
    from .pipeline import markers

    report = markers(input, template=template, fps=fps)
    s, table = report.summary, report.table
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
    width = max(6, *(len(n) for n in table.marker))
    typer.echo(f"  {'marker':<{width}}  seen %  longest gap s")
    for row in table.itertuples():
        typer.echo(f"  {row.marker:<{width}}  {row.seen_pct:6.1f}  {row.longest_gap_s:13.3f}")
    if report.outputs:
        typer.echo(
            f"  -> {report.outputs[0]}: {s['markers']} labels under mandible; sort them into "
            "skull and mandible, check rest_s and incisor_mm"
        )


@app.command("synth")
def synth_cmd(
    kind: Annotated[str, typer.Argument(help="chewing or opening.")] = "chewing",
    output_dir: Annotated[
        Path, typer.Option("--output-dir", "-o", help="Folder to write to.")
    ] = Path("."),
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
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
    ] = True,
):
    """Synthetic marker track with known truth (how the sample tracks were made)."""
    from .pipeline import synth

    report = synth(kind, output_dir, seed=seed, duration_s=duration_s, config=config, head=head)
    typer.echo(
        f"mastic synth: {report.summary['frames']} frames -> "
        + ", ".join(str(p) for p in report.outputs)
    )


@app.command("bench")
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
    track: Annotated[
        list[Path] | None,
        typer.Option(
            "--track",
            metavar="<path>",
            help="Your own pose table, marker track or lengths table (repeatable; files with "
            "the same name are told apart as folder/name or name-2). "
            "Default: the bundled chewing and opening tracks.",
        ),
    ] = None,
    quick: Annotated[bool, typer.Option(help="Every 10th frame, one repeat: seconds.")] = False,
    repeats: Annotated[int, typer.Option(help="Timing: best of this many runs.")] = 20,
    stop: Annotated[
        str, typer.Option(help="Stop rule for our solvers: step (Eq. 16), scaled, residual.")
    ] = "step",
    model: Annotated[Path | None, typer.Option(help="Network model (.npz).")] = None,
    config: Config = None,
):
    """The paper's Table 1 and 2, and our own comparison, measured on this machine."""
    from .pipeline import bench
    from .progress import progress_bar

    with progress_bar("mastic bench", None) as update:

        def progress(msg, done, total):
            update(done, total=total, note=msg)

        report = bench(
            output_dir,
            tracks=track,
            quick=quick,
            repeats=repeats,
            stop=stop,
            model=model,
            config=config,
            progress=progress,
        )
    typer.echo(report.summary["markdown"])
    if report.outputs:
        typer.echo("mastic bench: wrote " + ", ".join(str(p) for p in report.outputs))


@app.command("harmonics")
def harmonics_cmd(
    input: Annotated[
        Path | None,
        typer.Argument(help="Lengths table. Default: lengths of the bundled chewing track."),
    ] = None,
    output: Annotated[
        Path,
        typer.Option("--output", "-o", help="Harmonics table (.parquet or .csv)."),
    ] = Path("harmonics.parquet"),
    harmonics: Annotated[int, typer.Option("--harmonics", "-k", help="Number of harmonics K.")] = 4,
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
    cycles: Annotated[int, typer.Option(help="Cycles of the series to write.")] = 1,
    series: Annotated[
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
):
    """Fourier series of the muscle lengths: f0, amplitudes and phases, R^2 (mm, deg, Hz)."""
    from .pipeline import harmonics as run_harmonics

    report = run_harmonics(
        input,
        output,
        harmonics_k=harmonics,
        f0_hz=f0_hz,
        resample_hz=resample_hz,
        cycles=cycles,
        resampled_path=series,
        start_s=start_s,
        end_s=end_s,
        config=config,
    )
    s = report.summary
    typer.echo(
        f"mastic harmonics: f0 {s['f0_hz']:.4f} Hz "
        f"({'estimated' if s['estimated'] else 'given'}), K = {harmonics} -> "
        + ", ".join(str(p) for p in report.outputs)
    )
    for _, r in s["rows"].iterrows():
        typer.echo(
            f"  {r['muscle']:<14} mean {r['mean_mm']:8.3f} mm  a1 {r['a1_mm']:7.3f} mm  "
            f"R2 {r['r2']:.4f}  rms {r['rms_mm']:.3f} mm"
        )


@app.command("robot")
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
    ] = 1000.0,
    fit: Annotated[
        bool,
        typer.Option(
            "--fit",
            help="Slow the motion by the smallest k that respects the speed and "
            "acceleration limits.",
        ),
    ] = False,
    report: Annotated[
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
    ] = False,
):
    """Actuator setpoints at the controller rate, feasibility against [actuators] limits."""
    from .pipeline import robot

    result = robot(
        input,
        output,
        rate_hz=rate_hz,
        fit=fit,
        report_path=report,
        config=config,
        cycles=cycles,
        allow_downsample=allow_downsample,
    )
    s = result.summary
    typer.echo(
        f"mastic robot: {s['frames']} setpoints at {s['rate_hz']:g} Hz "
        f"({s['duration_s']:.3f} s) from {s['input']} -> "
        + ", ".join(str(p) for p in result.outputs)
    )
    typer.echo(format_robot_report(result.table))
    b = s["binding"]
    if b is None:
        typer.echo("  time scale k = 1: the config sets no speed or acceleration limit")
    elif s["time_scale"] <= 1:
        typer.echo(
            f"  time scale k = 1: within every speed and acceleration limit (closest: "
            f"{b['muscle']} {b['limit']}, at {b['ratio']:.3f} of it)"
        )
    elif fit:
        typer.echo(f"  slowed by k = {s['time_scale']:.4f}: {b['muscle']} {b['limit']} limit binds")
    else:
        typer.echo(
            f"  time scale needed k = {s['time_scale']:.4f} ({b['muscle']} {b['limit']} "
            "limit binds; not applied, use --fit)"
        )
    warn("mastic robot", result.warnings)


def format_robot_report(df) -> str:
    head = (
        f"{'muscle':<14}{'min mm':>8}{'max mm':>8}{'stroke mm':>14}{'margin':>8}"
        f"{'peak mm/s':>10}{'limit':>7}"
        f"{'margin':>8}{'peak mm/s2':>11}{'limit':>7}{'margin':>8}{'first viol. s':>15}"
    )
    lines = [head]
    for _, r in df.iterrows():
        stroke = (
            f"{r['length_min_mm']:.1f}..{r['length_max_mm']:.1f}"
            if r["length_max_mm"] == r["length_max_mm"]
            else "-"
        )
        viol = (
            f"{r['first_violation_s']:.3f} {r['first_violation_limit']}"
            if r["first_violation_limit"]
            else "-"
        )
        lines.append(
            f"{r['muscle']:<14}{r['min_mm']:>8.2f}{r['max_mm']:>8.2f}{stroke:>14}"
            f"{min(r['length_min_margin_pct'], r['length_max_margin_pct']):>7.0f}%"
            f"{r['peak_speed_mm_s']:>10.1f}{r['speed_limit_mm_s']:>7.0f}"
            f"{r['speed_margin_pct']:>7.0f}%{r['peak_accel_mm_s2']:>11.0f}"
            f"{r['accel_limit_mm_s2']:>7.0f}{r['accel_margin_pct']:>7.0f}%{viol:>15}"
        )
    return "\n".join(lines)


plot_app = typer.Typer(
    help="Figures (needs the optional extra: pip install 'masticate_cli[plot]').",
    no_args_is_help=True,
)
app.add_typer(plot_app, name="plot")
Figure = Annotated[Path, typer.Option("--output", "-o", help="Figure file (.png, .pdf, .svg).")]


def _check_figure(output: Path, inputs) -> None:
    from .plot import FIGURE_FORMATS
    from .tables import check_outputs

    check_outputs({"-o": output}, inputs=inputs, formats={"-o": FIGURE_FORMATS})


@plot_app.command("trajectory")
def plot_trajectory(
    pose: Annotated[Path, typer.Argument(help="Pose table (.parquet/.csv, mm/deg).")],
    output: Figure = Path("trajectory.png"),
):
    """3D incisor path with sagittal, frontal and horizontal projections."""
    from . import plot
    from .columns import pose_from_si
    from .tables import read_pose_table

    _check_figure(output, [pose])
    poses = read_pose_table(pose)
    typer.echo(f"mastic plot: {plot.trajectory(poses.time_s, pose_from_si(poses.pose), output)}")


@plot_app.command("lengths")
def plot_lengths(
    lengths: Annotated[Path, typer.Argument(help="Lengths table.")],
    output: Figure = Path("lengths.png"),
    fit: Annotated[bool, typer.Option("--fit/--no-fit", help="Overlay the harmonic fit.")] = True,
    config: Config = None,
):
    """The six muscle lengths against time, grouped by muscle pair."""
    from . import plot
    from .geometry import load_geometry
    from .harmonics import fit_harmonics
    from .pipeline import read_lengths_table

    _check_figure(output, [lengths, config])
    g = load_geometry(config)
    table = read_lengths_table(lengths, g)
    series = fit_harmonics(table.time_s, table.lengths) if fit else None
    typer.echo(
        f"mastic plot: "
        f"{plot.lengths(table.time_s, table.lengths * MM_PER_M, g.muscles, output, fit=series)}"
    )


@plot_app.command("fk")
def plot_fk(
    fk: Annotated[Path, typer.Argument(help="FK table.")],
    truth: Annotated[Path, typer.Option("--truth", help="Recorded pose table to compare with.")],
    output: Figure = Path("fk.png"),
):
    """FK output against the recorded trajectory, with the per-frame error."""
    from . import plot
    from .columns import POSE_COLUMNS, pose_from_si
    from .errors import BadDataError
    from .tables import read_pose_table, read_table

    _check_figure(output, [fk, truth])
    fkdf, poses = read_table(fk), read_pose_table(truth)
    if len(fkdf) != len(poses.time_s):
        raise BadDataError(f"{fk} has {len(fkdf)} frames but {truth} has {len(poses.time_s)}")
    missing = [c for c in POSE_COLUMNS if c not in fkdf.columns]
    if missing:
        raise BadDataError(f"{fk}: missing column {missing[0]!r}")
    path = plot.fk_vs_truth(
        poses.time_s,
        fkdf[list(POSE_COLUMNS)].to_numpy(dtype=float),
        pose_from_si(poses.pose),
        output,
    )
    typer.echo(f"mastic plot: {path}")


@plot_app.command("convergence")
def plot_convergence(
    output: Figure = Path("convergence.png"),
    frame: Annotated[int, typer.Option(help="Frame of the bundled chewing track.")] = 500,
    guess: Annotated[str, typer.Option(help="rest or nn.")] = "rest",
    config: Config = None,
):
    """Error against iteration for orders 2, 3 and 5 on one frame, log scale."""
    from . import plot
    from .pipeline import convergence_errors

    if guess not in ("rest", "nn"):
        raise typer.BadParameter("must be rest or nn", param_hint="--guess")
    _check_figure(output, [config])
    errors = convergence_errors(frame=frame, guess=guess, config=config)
    typer.echo(f"mastic plot: {plot.convergence(errors, output)}")


@plot_app.command("model")
def plot_model(
    output: Figure = Path("model.png"),
    config: Config = None,
):
    """The six muscle paths at rest and at the workspace's maximal opening."""
    from . import plot
    from .geometry import load_geometry
    from .kinematics import leg_vectors
    from .osim import opening_poses
    from .tables import check_outputs

    check_outputs({"-o": output}, inputs=[config])
    g = load_geometry(config)
    X = opening_poses(g)
    _, Rb = leg_vectors(X, g.skull, g.mandible)
    points_mm = (X[:, None, :3] + Rb) * MM_PER_M
    path = plot.model(g.skull * MM_PER_M, points_mm, X[:, :3] * MM_PER_M, g.muscles, output)
    typer.echo(f"mastic plot: {path}")


@app.command("osim")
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
):
    """The platform as an OpenSim model: joint 'jaw' (x y z gamma beta alpha), six PathActuators."""
    from .pipeline import osim

    report = osim(output, config=config, track=track, markers=markers)
    s = report.summary
    typer.echo(f"mastic osim: model of {s['geometry']!r} (geometry {s['fingerprint']}) -> {output}")
    for name, (lo, hi) in s["coordinates"].items():
        scale, unit = (MM_PER_M, "mm") if name in ("x", "y", "z") else (math.degrees(1), "deg")
        typer.echo(f"  coordinate {name:<6} range {lo * scale:9.3f} .. {hi * scale:9.3f} {unit}")
    typer.echo("  actuators: " + ", ".join(s["actuators"]))
    if s["markers"]:
        typer.echo("  markers: " + ", ".join(f"{k} ({v})" for k, v in s["markers"].items()))


@plot_app.command("robot")
def plot_robot(
    setpoints: Annotated[Path, typer.Argument(help="Setpoints table from mastic robot.")],
    report: Annotated[
        Path | None,
        typer.Option("--report", help="Its feasibility report, for the limits to shade."),
    ] = None,
    output: Figure = Path("robot.png"),
):
    """Actuator setpoints against time (length, speed, acceleration), limits shaded."""
    import numpy as np

    from . import plot
    from .columns import TIME
    from .errors import BadDataError
    from .tables import check_outputs, numeric_column, read_table

    check_outputs(
        {"-o": output}, inputs=[setpoints, report], formats={"-o": (".png", ".pdf", ".svg")}
    )
    df = read_table(setpoints)
    if report is not None:
        rep = read_table(report)
        if "muscle" not in rep.columns:
            raise BadDataError(f"{report}: not a robot report (no 'muscle' column)")
        muscles = rep["muscle"].astype(str).tolist()
    else:
        muscles = [c.removesuffix("_mm_s2") for c in df.columns if c.endswith("_mm_s2")]
    if not muscles:
        raise BadDataError(f"{setpoints}: no <muscle>_mm_s2 columns; not a setpoints table")

    def block(suffix, frame, source):
        cols = [f"{m}{suffix}" for m in muscles]
        return np.column_stack([numeric_column(frame, c, source=str(source)) for c in cols])

    values = {
        k: block(s, df, setpoints)
        for k, s in (("length", "_mm"), ("speed", "_mm_s"), ("accel", "_mm_s2"))
    }
    limits = None
    if report is not None:
        limits = {
            "length": np.column_stack(
                [
                    numeric_column(rep, c, source=str(report))
                    for c in ("length_min_mm", "length_max_mm")
                ]
            ),
            "speed": numeric_column(rep, "speed_limit_mm_s", source=str(report)),
            "accel": numeric_column(rep, "accel_limit_mm_s2", source=str(report)),
        }
    time_s = numeric_column(df, TIME, source=str(setpoints))
    typer.echo(f"mastic plot: {plot.robot(time_s, values, muscles, output, limits=limits)}")


@app.command("run")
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
    markers: Annotated[Path | None, typer.Option("--markers", help="Marker set (TOML).")] = None,
    config: Config = None,
    model: Annotated[Path | None, typer.Option(help="Network model (.npz).")] = None,
    order: Annotated[int, typer.Option(help="FK order (2..8).")] = 3,
    tol: Annotated[float, typer.Option(help="FK stop tolerance (Eq. 16, m/rad).")] = 1e-10,
    threads: Annotated[
        int | None, typer.Option(help="Threads of the FK kernel. Default: all cores.")
    ] = None,
    figures: Annotated[
        bool,
        typer.Option("--figures/--no-figures", help="Also draw the figures (needs matplotlib)."),
    ] = True,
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
):
    """The whole pipeline: ingest, IK, FK (network + order 3), harmonics, summaries, figures."""
    from .batch import check_batch_options, discover_inputs
    from .pipeline import run

    options = dict(
        markers=markers, config=config, model=model, order=order, tol=tol, rate_hz=rate_hz
    )
    jobs = check_batch_options(jobs, **options)
    found = discover_inputs(inputs or [])
    if found.batch:
        run_batch_cmd(found, output_dir, jobs=jobs, **options, figures=figures)
        return
    input = found.paths[0] if found.paths else None
    report = run(
        input,
        output_dir,
        markers=markers,
        config=config,
        model=model,
        order=order,
        tol=tol,
        threads=threads,
        figures=figures,
        rate_hz=rate_hz,
    )
    s = report.summary
    if "ingest" in s:
        typer.echo(
            f"ingest: {s['ingest']['frames']} frames, {s['ingest']['invalid_frames']} "
            f"invalid, low-pass {s['ingest']['filter']['cutoff_hz']:g} Hz"
        )
    typer.echo(f"ik:     {s['ik']['frames']} frames")
    typer.echo(format_muscle_summary(s["ik"]["muscles"]))
    f = s["fk"]
    invalid = f["statuses"].get("invalid_input", 0)
    typer.echo(
        f"fk:     converged {f['converged']} of {f['frames'] - invalid} valid frames "
        f"({invalid} invalid), iterations mean "
        f"{f['iterations_mean']:.3f} max {f['iterations_max']}, worst residual "
        f"{f['residual_max_mm']:.2g} mm, {f['time_s'] * 1e3:.1f} ms"
    )
    if "harmonics" in s:
        typer.echo(f"harmonics: f0 {s['harmonics']['f0_hz']:.3f} Hz")
    if "robot" in s:
        b = s["robot"]["binding"]
        typer.echo(
            f"robot:  {s['robot']['frames']} setpoints at {s['robot']['rate_hz']:g} Hz, "
            f"time scale k = {s['robot']['applied_scale']:.4f}"
            + (f" ({b['muscle']} {b['limit']} limit binds)" if b else "")
        )
    typer.echo(f"mastic run: wrote {len(report.outputs)} files to {output_dir}/")
    for p in report.outputs:
        typer.echo(f"  {p}")
    warn("mastic run", report.warnings)


def run_batch_cmd(found, output_dir: Path, *, jobs: int, **options) -> None:
    """``mastic run`` on a batch: the picked files, a progress bar, the cohort."""
    from .batch import check_batch_output, run_batch

    check_batch_output(output_dir, found.paths, **options)
    for note in found.notes:
        typer.echo(f"mastic run: {note}")
    total = len(found.paths)
    typer.echo(f"mastic run: {total} recording(s), {min(jobs, total)} at a time -> {output_dir}/")
    from .progress import progress_bar

    with progress_bar("recordings", total) as update:

        def progress(done, total, outcome):
            row = outcome["row"]
            if row["status"] != "ok":
                reason = row["reason"].removeprefix(f"{row['input']}: ")
                update(message=f"mastic run: {row['input']}: failed: {reason}")
            update(advance=1)

        report = run_batch(found.paths, output_dir, jobs=jobs, progress=progress, **options)
    c = report.cohort
    width = max(12, *(len(n) + 2 for n in c["recording"]))
    typer.echo(f"{'recording':<{width}}{'status':<8}{'frames':>8}{'valid %':>9}{'f0 Hz':>8}")
    for _, r in c.iterrows():
        numbers = (
            f"{r['frames']:>8}{r['valid_pct']:>9.1f}{r['f0_hz']:>8.3f}"
            if r["status"] == "ok"
            else f"{'-':>8}{'-':>9}{'-':>8}"
        )
        typer.echo(f"{r['recording']:<{width}}{r['status']:<8}{numbers}")
    failed = int((c["status"] != "ok").sum())
    typer.echo(
        f"mastic run: {total - failed} of {total} recording(s) ok, {failed} failed -> "
        + ", ".join(str(p) for p in report.outputs)
    )
    warn("mastic run", report.warnings)
    if report.exit_code:
        raise typer.Exit(report.exit_code)


def main():
    with signals_as_exceptions():
        try:
            app()
        except Signalled as exc:  # while typer builds the command, before OneLineErrors
            _fail_on_signal(exc.signum)
