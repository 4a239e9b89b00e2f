"""The set-up commands ``markers``, ``calibrate`` and ``train``.

Defaults come from the options dataclasses (``options.py``); the stages validate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..options import MarkersOptions, TrainOptions
from . import render
from .app import MasticCommand, app, command
from .types import Config, Fps

TRAIN = TrainOptions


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
    fps: Fps = None,
):
    """Pivot-calibrate the pointer, digitise the landmarks (incisor, condyles): LANDMARKS.toml."""
    from ..stages import calibrate

    report = calibrate.run(protocol, output, fps=fps)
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
