"""The stages as plain functions over files: what each ``mastic`` command calls.

Each takes paths and keyword options, writes its table(s) atomically with
provenance metadata, and returns a small report the CLI formats. Callable
from Python without Typer.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from .columns import MM_PER_M, POSE_COLUMNS, TIME, VALID, length_columns, pose_from_si
from .errors import BadDataError, UsageError
from .fk import ORDERS, STOP_RULES, solve_fk, solve_fk_sequential
from .geometry import Geometry, load_geometry
from .ik import inverse_kinematics
from .tables import (
    TABLE_FORMATS,
    PoseTable,
    check_outputs,
    numeric_column,
    provenance,
    read_metadata,
    read_pose_table,
    read_table,
    table_columns,
    valid_column,
    write_parquet,
    write_table,
)

GUESSES = ("nn", "rest", "previous")


@dataclass
class Report:
    """What a stage did: the files it wrote, a summary and any warnings."""

    outputs: list[Path]
    summary: dict
    warnings: list[str] = field(default_factory=list)
    table: pd.DataFrame | None = None


def data_path(name: str) -> Path:
    """A file bundled with the package (sample tracks, default marker set)."""
    return Path(str(resources.files("masticate_cli").joinpath("data", name)))


def default_pose_path() -> Path:
    return data_path("sample_tracks/chewing_truth.csv")


def load_poses(path: str | Path, **ingest_options) -> PoseTable:
    """A pose table, or a marker track (CSV/TRC with marker columns) ingested on the fly."""
    from .ingest import looks_like_marker_track, track_to_poses

    path = Path(path)
    if looks_like_marker_track(path):
        return track_to_poses(path, **ingest_options).poses
    return read_pose_table(path)


def ik(
    input_path: str | Path | None,
    output_path: str | Path,
    *,
    config: str | Path | None = None,
    rates: bool = True,
    markers: str | Path | None = None,
    summary_path: str | Path | None = None,
    command: str = "mastic ik",
) -> Report:
    """Pose table (or marker track) -> lengths table (CONTRACT.md).

    The muscle summary (range, peak speed, ranked) goes into the report and, with
    ``summary_path``, into a CSV table.
    """
    input_path = Path(input_path) if input_path is not None else default_pose_path()
    check_outputs(
        {"-o": output_path, "--summary": summary_path},
        inputs=[input_path, markers, config],
        formats={"-o": TABLE_FORMATS, "--summary": (".csv",)},
    )
    geometry = load_geometry(config)
    poses = load_poses(input_path, markers=markers)
    result = inverse_kinematics(poses, geometry, rates=rates)
    df = result.to_frame(geometry.muscles)
    meta = provenance(
        command,
        {"input": input_path, "output": output_path, "config": config, "rates": rates},
        geometry=geometry,
        ik=result.settings,
        source_metadata=poses.meta or None,
    )
    from .harmonics import muscle_summary
    from .tables import write_text

    muscles = muscle_summary(result, geometry)
    outputs = [write_table(df, output_path, meta)]
    if summary_path is not None:
        outputs.append(write_text(pd.DataFrame(muscles).to_csv(index=False), summary_path))
    summary = {
        "input": str(input_path),
        "frames": len(df),
        "invalid_frames": int((~poses.mask).sum()),
        "rate_hz": result.settings.get("rate_hz"),
        "muscles": muscles,
    }
    return Report(outputs, summary)


@dataclass
class LengthsTable:
    time_s: np.ndarray
    lengths: np.ndarray  # (T, 6) metres
    valid: np.ndarray | None
    meta: dict


def read_lengths_table(path: str | Path, geometry: Geometry) -> LengthsTable:
    """Read ``<muscle>_mm`` columns in the geometry's order; NaN lengths are allowed (fk)."""
    source = str(path)
    df = read_table(path)
    cols = length_columns(geometry.muscles)
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise BadDataError(
            f"{source}: missing length column(s) {', '.join(missing)} for geometry "
            f"{geometry.name!r} (expected {', '.join(cols)})"
        )
    time_s = numeric_column(df, TIME, source=source)
    lengths = np.column_stack([numeric_column(df, c, source=source) for c in cols]) / MM_PER_M
    meta = read_metadata(path) if Path(path).suffix.lower() == ".parquet" else {}
    return LengthsTable(time_s, lengths, valid_column(df, source=source), meta)


def check_fk_options(*, order: int, tol: float, stop: str, guess: str, max_iter: int) -> None:
    """The FK options' ranges, checked before any file is read or written."""
    if order not in ORDERS:
        raise UsageError(f"--order must be in 2..8, got {order}")
    if not (tol > 0 and np.isfinite(tol)):
        raise UsageError(f"--tol must be a positive number, got {tol}")
    if stop not in STOP_RULES:
        raise UsageError(f"--stop must be one of {', '.join(STOP_RULES)}, got {stop!r}")
    if guess not in GUESSES:
        raise UsageError(f"--guess must be one of {', '.join(GUESSES)}, got {guess!r}")
    if max_iter < 1:
        raise UsageError(f"--max-iter must be at least 1, got {max_iter}")


def fk(
    input_path: str | Path | None,
    output_path: str | Path,
    *,
    order: int = 3,
    tol: float = 1e-10,
    stop: str = "step",
    guess: str = "nn",
    max_iter: int = 50,
    model: str | Path | None = None,
    config: str | Path | None = None,
    fallback: bool = True,
    command: str = "mastic fk",
) -> Report:
    """Lengths table -> FK table (CONTRACT.md) with per-frame diagnostics."""
    check_fk_options(order=order, tol=tol, stop=stop, guess=guess, max_iter=max_iter)
    check_outputs(
        {"-o": output_path}, inputs=[input_path, model, config], formats={"-o": TABLE_FORMATS}
    )
    geometry = load_geometry(config)
    warnings: list[str] = []
    if input_path is None:
        input_path = default_pose_path()
        table = sample_lengths(geometry)
    else:
        table = read_lengths_table(input_path, geometry)
    src_fp = (table.meta.get("geometry") or {}).get("fingerprint")
    if src_fp and src_fp != geometry.fingerprint:
        warnings.append(
            f"{input_path}: lengths were computed for geometry {src_fp}, solving with "
            f"{geometry.fingerprint} ({geometry.path})"
        )
    lengths = table.lengths.copy()
    if table.valid is not None:
        lengths[~table.valid] = np.nan
    nan_rows = ~np.isfinite(lengths).all(1)
    marked = ~table.valid if table.valid is not None else np.zeros(len(lengths), bool)
    if (nan_rows & ~marked).any():
        warnings.append(
            f"{input_path}: {int((nan_rows & ~marked).sum())} frame(s) with NaN lengths "
            "(status invalid_input)"
        )

    t0 = time.perf_counter()
    model_info = None
    kw = dict(order=order, tol=tol, stop=stop, max_iter=max_iter, fallback=fallback)
    if guess == "nn":
        from .network import load_model

        net = load_model(model, geometry=geometry)
        start = net.predict(lengths)
        model_info = net.describe()
        result = solve_fk(lengths, geometry.skull, geometry.mandible, start, **kw)
    elif guess == "rest":
        result = solve_fk(lengths, geometry.skull, geometry.mandible, geometry.rest_pose, **kw)
    else:
        result = solve_fk_sequential(
            lengths, geometry.skull, geometry.mandible, geometry.rest_pose, **kw
        )
    elapsed = time.perf_counter() - t0

    df = fk_frame(table.time_s, result, table.valid)
    meta = provenance(
        command,
        {
            "input": input_path,
            "output": output_path,
            "order": order,
            "tol": tol,
            "stop": stop,
            "guess": guess,
            "max_iter": max_iter,
            "model": model,
            "config": config,
            "fallback": fallback,
        },
        geometry=geometry,
        solver=result.settings | {"guess": guess},
        model=model_info,
    )
    write_table(df, output_path, meta)
    statuses = dict(zip(*np.unique(result.status, return_counts=True), strict=True))
    solved = result.status != "invalid_input"
    not_conv = int((~result.converged & solved).sum())
    if not_conv:
        warnings.append(
            f"{not_conv} frame(s) did not converge: "
            + ", ".join(f"{k} {v}" for k, v in statuses.items() if k != "converged")
        )
    summary = {
        "input": str(input_path),
        "frames": len(df),
        "converged": int(result.converged.sum()),
        "statuses": {str(k): int(v) for k, v in statuses.items()},
        "iterations_mean": float(result.iterations[solved].mean()) if solved.any() else 0.0,
        "iterations_max": int(result.iterations.max(initial=0)),
        "residual_max_mm": float(np.nanmax(result.residual * MM_PER_M, initial=0))
        if solved.any()
        else float("nan"),
        "fallback_frames": int(result.fallback.sum()),
        "time_s": elapsed,
        "settings": result.settings | {"guess": guess},
    }
    return Report([Path(output_path)], summary, warnings, df)


def fk_frame(time_s, result, valid) -> pd.DataFrame:
    pose = pose_from_si(result.pose)
    df = pd.DataFrame({TIME: time_s})
    for k, c in enumerate(POSE_COLUMNS):
        df[c] = pose[:, k]
    df["iterations"] = result.iterations.astype("int64")
    df["residual_mm"] = result.residual * MM_PER_M
    df["converged"] = result.converged
    df["status"] = result.status.astype(str)
    df["fallback"] = result.fallback
    df["jacobian_cond"] = result.cond
    if valid is not None:
        df[VALID] = valid
    return df


def sample_lengths(geometry: Geometry) -> LengthsTable:
    """IK lengths of the bundled chewing pose table: fk's input when none is given."""
    poses = read_pose_table(default_pose_path())
    result = inverse_kinematics(poses, geometry, rates=False)
    return LengthsTable(poses.time_s, result.lengths, poses.valid, {})


def train(
    output_path: str | Path,
    *,
    config: str | Path | None = None,
    samples: int = 500,
    seed: int = 0,
    algorithm: str = "lm",
    hidden=(15, 20),
    max_nfev: int = 400,
    progress=None,
) -> Report:
    """Workspace samples -> initial-guess network, saved as a plain .npz model."""
    from .network import save_model
    from .network import train as train_network

    geometry = load_geometry(config)
    net = train_network(
        geometry,
        samples=samples,
        seed=seed,
        algorithm=algorithm,
        hidden=hidden,
        max_nfev=max_nfev,
        progress=progress,
    )
    net.meta["command"] = provenance(
        "mastic train",
        {
            "output": output_path,
            "config": config,
            "samples": samples,
            "seed": seed,
            "algorithm": algorithm,
            "hidden": list(hidden),
            "max_nfev": max_nfev,
        },
    )
    path = save_model(net, output_path)
    tr = net.meta["training"]
    summary = {
        "algorithm": algorithm,
        "hidden": list(net.hidden),
        "train": tr["train"],
        "held_out": tr["held_out"],
        "dropped": tr["dropped"],
        "fit_time_s": tr["fit_time_s"],
        "accuracy": net.meta["held_out"],
    }
    return Report([path], summary)


def ingest(
    input_path: str | Path | None,
    output_path: str | Path,
    *,
    markers: str | Path | None = None,
    cutoff_hz: float = 7.0,
    filter_order: int = 4,
    max_gap_s: float = 0.1,
    fps: float | None = None,
    filter: bool = True,
    command: str = "mastic ingest",
) -> Report:
    """Marker track -> pose table, with the filter and fit settings in its metadata."""
    from .ingest import check_fps, track_to_poses

    input_path = (
        Path(input_path) if input_path is not None else data_path("sample_tracks/chewing.csv")
    )
    check_fps(fps)
    check_outputs({"-o": output_path}, inputs=[input_path, markers], formats={"-o": TABLE_FORMATS})
    result = track_to_poses(
        input_path,
        markers=markers,
        cutoff_hz=cutoff_hz,
        order=filter_order,
        max_gap_s=max_gap_s,
        fps=fps,
        filter=filter,
    )
    meta = provenance(
        command,
        {
            "input": input_path,
            "output": output_path,
            "markers": markers,
            "cutoff_hz": cutoff_hz,
            "filter_order": filter_order,
            "max_gap_s": max_gap_s,
            "fps": fps,
            "filter": filter,
        },
        ingest=result.settings,
    )
    write_table(result.table, output_path, meta)
    return Report(
        [Path(output_path)],
        {"input": str(input_path), **result.summary, "filter": result.settings["filter"]},
    )


def markers(
    input_path: str | Path | None = None,
    *,
    template: str | Path | None = None,
    fps: float | None = None,
) -> Report:
    """What a marker recording holds (``Report.table``: per marker % seen, longest gap).

    With ``template``, also writes a marker-set skeleton (TOML) listing every
    label, for the user to sort into skull and mandible.
    """
    from .ingest import check_fps, read_track
    from .markers import marker_table, recording_summary, write_template

    input_path = (
        Path(input_path) if input_path is not None else data_path("sample_tracks/chewing.csv")
    )
    check_fps(fps)
    check_outputs({"--template": template}, inputs=[input_path], formats={"--template": (".toml",)})
    track = read_track(input_path, fps=fps)
    outputs = [write_template(track, template)] if template is not None else []
    return Report(outputs, recording_summary(track), table=marker_table(track))


def synth(
    kind: str,
    output_dir: str | Path,
    *,
    seed: int = 0,
    duration_s: float | None = None,
    config: str | Path | None = None,
    head: bool = True,
) -> Report:
    """Write a synthetic marker track, its truth pose table and its marker set."""
    from .synth import KINDS, markerset_toml, synth_track
    from .tables import write_text

    if kind not in KINDS:
        raise UsageError(f"KIND must be one of {', '.join(KINDS)}, got {kind!r}")
    if duration_s is not None and not duration_s > 1.0:
        raise UsageError(f"--duration-s must be above 1 s, got {duration_s}")
    out = Path(output_dir)
    if out.exists() and not out.is_dir():
        raise BadDataError(f"{out}: exists and is not a folder")
    geometry = load_geometry(config)
    out.mkdir(parents=True, exist_ok=True)
    markers, truth, markerset = synth_track(
        kind, geometry, seed=seed, duration_s=duration_s, head=head
    )
    paths = [out / f"{kind}.csv", out / f"{kind}_truth.csv", out / f"{kind}_markers.toml"]
    write_text(markers.to_csv(index=False, float_format="%.4f"), paths[0])
    write_text(truth.to_csv(index=False, float_format="%.6f"), paths[1])
    write_text(markerset_toml(markerset), paths[2])
    return Report(paths, {"frames": len(markers), "kind": kind, "seed": seed})


BENCH_TRACKS = ("chewing", "opening")


def bench_inputs(paths, geometry: Geometry, *, quick: bool) -> dict:
    """name -> (lengths m, truth poses m/rad) for the bench; bundled tracks by default.

    A user's pose table or marker track gives its poses as truth; a lengths
    table has no truth (errors against truth are then NaN).
    """
    stride = 10 if quick else 1
    tracks = {}
    if not paths:
        paths = [data_path(f"sample_tracks/{k}_truth.csv") for k in BENCH_TRACKS]
    for p in map(Path, paths):
        name = p.stem.removesuffix("_truth")
        df_cols = set(table_columns(p)) if p.suffix.lower() != ".trc" else set()
        if any(c.endswith("_mm") for c in df_cols) and not set(POSE_COLUMNS) <= df_cols:
            table = read_lengths_table(p, geometry)
            lengths = table.lengths
            truth = np.full_like(lengths, np.nan)
        else:
            poses = load_poses(p)
            truth = np.where(poses.mask[:, None], poses.pose, np.nan)
            lengths = inverse_kinematics(poses, geometry, rates=False).lengths
        keep = np.isfinite(lengths).all(1)
        tracks[name] = (lengths[keep][::stride], truth[keep][::stride])
    return tracks


def bench(
    output_dir: str | Path | None = None,
    *,
    tracks=None,
    quick: bool = False,
    repeats: int = 20,
    stop: str = "step",
    model: str | Path | None = None,
    config: str | Path | None = None,
    progress=None,
) -> Report:
    """The paper's Tables 1 and 2 and the wider comparison, measured; files in output_dir."""
    from . import bench as B
    from .network import load_model
    from .tables import write_text

    if repeats < 1:
        raise UsageError(f"--repeats must be at least 1, got {repeats}")
    geometry = load_geometry(config)
    net = load_model(model, geometry=geometry)
    inputs = bench_inputs(tracks, geometry, quick=quick)
    if quick:
        repeats = 1
    if stop not in STOP_RULES:
        raise UsageError(f"--stop must be one of {', '.join(STOP_RULES)}, got {stop!r}")
    summary, frames = B.run_bench(
        inputs, geometry, net, repeats=repeats, stop=stop, progress=progress
    )
    machine = B.machine_info()
    settings = {
        "quick": quick,
        "repeats": repeats,
        "tolerances": list(B.TOLERANCES),
        "stop": stop,
        "stop_rule": STOP_RULES[stop],
        "max_iter": 50,
        "frames_stride": 10 if quick else 1,
        "tracks": {k: len(v[0]) for k, v in inputs.items()},
    }
    parts = []
    for name in inputs:
        parts += [
            f"## Track `{name}` ({len(inputs[name][0])} frames)",
            "",
            "### Table 1 (ours beside the paper's; paper: MATLAB R2010b, its machine)",
            "",
            B.format_table(B.table1(summary, name)),
            "",
            "### Table 2: improvement over NR, as the paper writes it and as a reduction",
            "",
            B.format_table(
                B.table2(summary, name),
                {c: ".0f" for c in B.table2(summary, name).columns if "%" in c},
            ),
            "",
            "### All methods",
            "",
            B.format_table(B.methods_table(summary, name)),
            "",
        ]
    header = [
        "# mastic bench",
        "",
        f"Machine: {machine.get('cpu', machine['processor'])}, {machine['cpus']} cores, "
        f"{machine['platform']}; numpy {machine['numpy']}, scipy {machine['scipy']}.",
        f"Settings: {'quick (every 10th frame, 1 repeat)' if quick else f'best of {repeats}'}"
        f"; stop rule {stop!r} ({STOP_RULES[stop]}); times for the whole trajectory.",
        "",
    ]
    report_md = "\n".join(header + parts)
    outputs = []
    if output_dir is not None:
        out = Path(output_dir)
        out.mkdir(parents=True, exist_ok=True)
        meta = provenance(
            "mastic bench",
            {
                "stop": stop,
                "output_dir": out,
                "tracks": tracks,
                "quick": quick,
                "repeats": repeats,
                "model": model,
                "config": config,
            },
            geometry=geometry,
            bench=settings,
            machine=machine,
            model=net.describe(),
        )
        outputs = [
            write_parquet(summary, out / "bench.parquet", meta),
            write_text(summary.to_csv(index=False), out / "bench.csv"),
            write_parquet(frames, out / "bench_frames.parquet", meta),
            write_text(report_md + "\n", out / "bench.md"),
        ]
    return Report(outputs, {"markdown": report_md, "settings": settings}, table=summary)


def harmonics(
    input_path: str | Path | None,
    output_path: str | Path,
    *,
    harmonics_k: int = 4,
    f0_hz: float | None = None,
    resample_hz: float | None = None,
    cycles: int = 1,
    resampled_path: str | Path | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    config: str | Path | None = None,
    command: str = "mastic harmonics",
) -> Report:
    """Lengths table -> harmonics table (CONTRACT.md); optionally the synthesised series."""
    from .harmonics import fit_harmonics, harmonics_rows

    if resample_hz is not None and not (resample_hz > 0 and np.isfinite(resample_hz)):
        raise UsageError(f"--resample-hz must be a positive number, got {resample_hz}")
    if cycles < 1:
        raise UsageError(f"--cycles must be at least 1, got {cycles}")
    if resample_hz is not None and resampled_path is None:
        resampled_path = Path(output_path).with_name(Path(output_path).stem + "_series.parquet")
    check_outputs(
        {"-o": output_path, "--series": resampled_path if resample_hz is not None else None},
        inputs=[input_path, config],
        formats={"-o": TABLE_FORMATS, "--series": TABLE_FORMATS},
    )
    geometry = load_geometry(config)
    if input_path is None:
        input_path = default_pose_path()
        table = sample_lengths(geometry)
    else:
        table = read_lengths_table(input_path, geometry)
    lengths = table.lengths.copy()
    if table.valid is not None:
        lengths[~table.valid] = np.nan
    # Frames outside [start_s, end_s] (e.g. a rest window before chewing) are left out.
    lengths[table.time_s < (start_s if start_s is not None else -np.inf)] = np.nan
    lengths[table.time_s > (end_s if end_s is not None else np.inf)] = np.nan
    try:
        fit = fit_harmonics(table.time_s, lengths, harmonics=harmonics_k, f0_hz=f0_hz)
    except BadDataError as exc:
        raise BadDataError(f"{input_path}: {exc}") from None
    df = pd.DataFrame(harmonics_rows(fit, geometry.muscles))
    settings = {
        "harmonics": harmonics_k,
        "f0_hz": fit.f0_hz,
        "f0_estimated": fit.f0_estimated,
        "series": "mean + sum_k a_k cos(2 pi k f0 t + phase_k)",
    }
    meta = provenance(
        command,
        {
            "input": input_path,
            "output": output_path,
            "harmonics": harmonics_k,
            "f0_hz": f0_hz,
            "resample_hz": resample_hz,
            "cycles": cycles,
            "start_s": start_s,
            "end_s": end_s,
        },
        geometry=geometry,
        harmonics=settings,
    )
    outputs = [write_table(df, output_path, meta)]
    if resample_hz is not None:
        t = np.arange(int(np.ceil(cycles / fit.f0_hz * resample_hz))) / resample_hz
        synth = pd.DataFrame({TIME: t})
        for name, col in zip(length_columns(geometry.muscles), fit.evaluate(t).T, strict=True):
            synth[name] = col * MM_PER_M
        outputs.append(
            write_table(
                synth, resampled_path, meta | {"resample_hz": resample_hz, "cycles": cycles}
            )
        )
    return Report(
        outputs,
        {"f0_hz": fit.f0_hz, "estimated": fit.f0_estimated, "rows": df, "fit": fit},
        table=df,
    )


def run(
    input_path: str | Path | None,
    output_dir: str | Path,
    *,
    markers: str | Path | None = None,
    config: str | Path | None = None,
    model: str | Path | None = None,
    order: int = 3,
    tol: float = 1e-10,
    figures: bool = True,
) -> Report:
    """The whole pipeline on one recording: ingest, IK, FK, harmonics and summaries."""
    check_fk_options(order=order, tol=tol, stop="step", guess="nn", max_iter=50)
    input_path = (
        Path(input_path) if input_path is not None else data_path("sample_tracks/chewing.csv")
    )
    out = Path(output_dir)
    if out.exists() and not out.is_dir():
        raise UsageError(f"-o {out}: exists and is not a folder")
    if not input_path.is_file():
        raise BadDataError(f"{input_path}: no such file")
    out.mkdir(parents=True, exist_ok=True)
    from .ingest import looks_like_marker_track

    reports = {}
    if looks_like_marker_track(input_path):
        reports["ingest"] = ingest(
            input_path, out / "pose.parquet", markers=markers, command="mastic run"
        )
        pose_path = out / "pose.parquet"
    else:
        pose_path = input_path
    reports["ik"] = ik(
        pose_path,
        out / "lengths.parquet",
        config=config,
        summary_path=out / "muscle_summary.csv",
        command="mastic run",
    )
    reports["fk"] = fk(
        out / "lengths.parquet",
        out / "fk.parquet",
        order=order,
        tol=tol,
        guess="nn",
        model=model,
        config=config,
        command="mastic run",
    )
    reports["harmonics"] = harmonics(
        out / "lengths.parquet", out / "harmonics.parquet", config=config, command="mastic run"
    )
    outputs = [p for r in reports.values() for p in r.outputs]
    warnings = [w for r in reports.values() for w in r.warnings]
    if figures:
        try:
            outputs += run_figures(
                out, pose_path, fit=reports["harmonics"].summary["fit"], config=config
            )
        except BadDataError as exc:  # matplotlib missing: tables are still complete
            warnings.append(str(exc))
    return Report(outputs, {k: r.summary for k, r in reports.items()}, warnings)


def run_figures(out: Path, pose_path: Path, *, fit, config=None) -> list[Path]:
    """The figures of ``run``, from the tables it wrote and its harmonic fit."""
    from . import plot

    geometry = load_geometry(config)
    poses = read_pose_table(pose_path)
    lengths = read_lengths_table(out / "lengths.parquet", geometry)
    fkdf = read_table(out / "fk.parquet")
    L = lengths.lengths.copy()
    if lengths.valid is not None:
        L[~lengths.valid] = np.nan
    return [
        plot.trajectory(poses.time_s, pose_from_si(poses.pose), out / "trajectory.png"),
        plot.lengths(lengths.time_s, L * MM_PER_M, geometry.muscles, out / "lengths.png", fit=fit),
        plot.fk_vs_truth(
            poses.time_s,
            fkdf[list(POSE_COLUMNS)].to_numpy(),
            pose_from_si(poses.pose),
            out / "fk.png",
        ),
    ]


def convergence_errors(
    *, orders=(2, 3, 5), config=None, frame: int = 500, guess: str = "rest", max_iter: int = 12
) -> dict[int, np.ndarray]:
    """Error after each iteration, for several orders, on one frame of the sample track."""
    geometry = load_geometry(config)
    poses = read_pose_table(default_pose_path())
    X = poses.pose[frame : frame + 1]
    L = inverse_kinematics(
        PoseTable(poses.time_s[:1], X, None, "", {}), geometry, rates=False
    ).lengths
    if guess == "nn":
        from .network import load_model

        start = load_model(geometry=geometry).predict(L)
    else:
        start = geometry.rest_pose[None]
    errors = {}
    for order in orders:
        r = solve_fk(
            L,
            geometry.skull,
            geometry.mandible,
            start,
            order=order,
            tol=0.0,
            max_iter=max_iter,
            fallback=False,
            record=True,
        )
        hist = np.stack(r.history)[:, 0]
        d = pose_from_si(hist - X)
        errors[order] = np.maximum(np.abs(d[:, :3]).max(1), np.abs(d[:, 3:]).max(1))
    return errors
