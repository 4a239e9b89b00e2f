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
from .errors import BadDataError, ModelMismatchError, UsageError
from .fk import ORDERS, STATUSES, STOP_RULES, solve_fk, solve_fk_sequential
from .geometry import Geometry, load_geometry
from .ik import inverse_kinematics
from .tables import (
    PoseTable,
    numeric_column,
    provenance,
    read_metadata,
    read_pose_table,
    read_table,
    table_columns,
    valid_column,
    write_parquet,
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
    geometry = load_geometry(config)
    input_path = Path(input_path) if input_path is not None else default_pose_path()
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
    outputs = [write_parquet(df, output_path, meta)]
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
    cols = length_columns(geometry.muscles)
    df = read_table(path, columns=[TIME, *cols, VALID])
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise BadDataError(
            f"{source}: missing length column(s) {', '.join(missing)} for geometry "
            f"{geometry.name!r} (expected {', '.join(cols)})"
        )
    time_s = numeric_column(df, TIME, source=source)
    lengths = np.empty((len(df), len(cols)))
    for k, c in enumerate(cols):
        lengths[:, k] = numeric_column(df, c, source=source)
        negative = np.flatnonzero(lengths[:, k] < 0)
        if negative.size:
            row = int(negative[0])
            value = float(lengths[row, k])
            raise BadDataError(
                f"{source}: column {c!r} row {row} is a negative length: {value:g} mm"
            )
    valid = valid_column(df, source=source)
    del df
    lengths /= MM_PER_M
    meta = read_metadata(path) if Path(path).suffix.lower() == ".parquet" else {}
    return LengthsTable(time_s, lengths, valid, meta)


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
    threads: int | None = None,
    command: str = "mastic fk",
) -> Report:
    """Lengths table -> FK table (CONTRACT.md) with per-frame diagnostics.

    ``threads``: threads of the compiled FK kernel (None: all cores).
    """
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
    check_threads(threads)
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
    lengths = table.lengths
    if table.valid is not None:
        lengths[~table.valid] = np.nan
    nan_rows = ~np.isfinite(lengths).all(1)
    marked = ~table.valid if table.valid is not None else np.zeros(len(lengths), bool)
    if (nan_rows & ~marked).any():
        warnings.append(
            f"{input_path}: {int((nan_rows & ~marked).sum())} frame(s) with NaN lengths "
            "(status invalid_input)"
        )

    from .fk import set_threads
    from .network import load_model

    threads_used = set_threads(threads)
    t0 = time.perf_counter()
    net = None
    kw = dict(order=order, tol=tol, stop=stop, max_iter=max_iter, fallback=fallback)
    if guess == "nn":
        net = load_model(model, geometry=geometry)
        result = solve_fk(lengths, geometry.skull, geometry.mandible, model=net, **kw)
    elif guess == "rest":
        result = solve_fk(lengths, geometry.skull, geometry.mandible, geometry.rest_pose, **kw)
    else:
        # The kernel of FKSolver.step: the network restarts it where it has one for this
        # geometry; without one, the rest pose starts it.
        try:
            net = load_model(model, geometry=geometry)
        except ModelMismatchError:
            if model is not None:
                raise
        result = solve_fk_sequential(
            lengths,
            geometry.skull,
            geometry.mandible,
            geometry.rest_pose,
            model=net,
            jump_m=geometry.warm_start_jump_mm / MM_PER_M,
            **kw,
        )
    elapsed = time.perf_counter() - t0
    model_info = net.describe() if net is not None else None
    del lengths
    table.lengths = None  # long tables: free the input before the output is built

    codes = status_codes(result.status)
    counts = np.bincount(codes, minlength=len(STATUSES))
    statuses = {STATUSES[k]: int(n) for k, n in enumerate(counts) if n}
    solved = codes != STATUSES.index("invalid_input")
    converged = codes == STATUSES.index("converged")
    not_conv = int((~converged & solved).sum())
    if not_conv:
        warnings.append(
            f"{not_conv} frame(s) did not converge: "
            + ", ".join(f"{k} {v}" for k, v in statuses.items() if k != "converged")
        )
    summary = {
        "input": str(input_path),
        "frames": len(codes),
        "converged": int(converged.sum()),
        "statuses": statuses,
        "iterations_mean": float(result.iterations[solved].mean()) if solved.any() else 0.0,
        "iterations_max": int(result.iterations.max(initial=0)),
        "residual_max_mm": worst_residual_mm(result.residual[solved]),
        "fallback_frames": int(result.fallback.sum()),
        "time_s": elapsed,
        "threads": threads_used,
        "settings": result.settings | {"guess": guess},
    }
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
            "threads": threads,
        },
        geometry=geometry,
        solver=result.settings | {"guess": guess, "threads": threads_used},
        model=model_info,
    )
    # Straight from the result arrays to Arrow (no DataFrame copy): long tables fit.
    columns = fk_columns(table.time_s, result, table.valid, codes=codes, in_place=True)
    del result
    write_parquet(arrow_table(columns), output_path, meta)
    return Report([Path(output_path)], summary, warnings)


def status_codes(status: np.ndarray) -> np.ndarray:
    """Per-frame status names -> their indices in fk.STATUSES (int8)."""
    return pd.Categorical(status, categories=STATUSES).codes.astype(np.int8)


def fk_columns(time_s, result, valid, *, codes=None, in_place=False) -> dict:
    """The FK table's columns (CONTRACT.md) as arrays; ``status`` as pandas Categorical.

    in_place converts result.pose to mm/deg in place (no copy; the result is spent).
    """
    pose = result.pose if in_place else result.pose.copy()
    pose[:, :3] *= MM_PER_M
    np.rad2deg(pose[:, 3:], out=pose[:, 3:])
    codes = status_codes(result.status) if codes is None else codes
    solved = codes != STATUSES.index("invalid_input")
    cols = {TIME: time_s}
    for k, c in enumerate(POSE_COLUMNS):
        cols[c] = pose[:, k]
    cols["iterations"] = result.iterations.astype("int64", copy=False)
    cols["residual_mm"] = result.residual * MM_PER_M
    cols["converged"] = codes == STATUSES.index("converged")
    cols["status"] = pd.Categorical.from_codes(codes, categories=STATUSES)
    cols["fallback"] = result.fallback
    cols["jacobian_cond"] = result.cond
    # Always a valid column, so readers of ik-style tables accept fk's output.
    cols[VALID] = solved if valid is None else (np.asarray(valid, dtype=bool) & solved)
    return cols


def arrow_table(columns: dict):
    """Columns of arrays (Categorical as dictionary strings) as a pyarrow Table."""
    import pyarrow as pa

    arrays = {}
    for name in list(columns):
        col = columns.pop(name)
        if isinstance(col, pd.Categorical):
            arrays[name] = pa.DictionaryArray.from_arrays(
                pa.array(col.codes), pa.array(list(col.categories), pa.string())
            )
        else:
            arrays[name] = pa.array(np.ascontiguousarray(col))
    return pa.table(arrays)


def check_threads(threads) -> None:
    if threads is not None and (isinstance(threads, bool) or threads < 1):
        raise UsageError(f"--threads must be at least 1, got {threads}")


def worst_residual_mm(residual_m: np.ndarray) -> float:
    """Largest residual of the solved frames, mm; a non-finite one makes it inf (NaN: none)."""
    if residual_m.size == 0:
        return float("nan")
    if not np.isfinite(residual_m).all():
        return float("inf")
    return float(residual_m.max() * MM_PER_M)


def fk_frame(time_s, result, valid) -> pd.DataFrame:
    """The FK table as a DataFrame (``fk_columns``)."""
    return pd.DataFrame(fk_columns(time_s, result, valid))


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
    from .ingest import track_to_poses

    input_path = (
        Path(input_path) if input_path is not None else data_path("sample_tracks/chewing.csv")
    )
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
    write_parquet(result.table, output_path, meta)
    return Report(
        [Path(output_path)],
        {"input": str(input_path), **result.summary, "filter": result.settings["filter"]},
    )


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
    outputs = [write_parquet(df, output_path, meta)]
    if resample_hz is not None:
        if not resample_hz > 0 or cycles < 1:
            raise UsageError("--resample-hz must be positive and --cycles at least 1")
        t = np.arange(int(np.ceil(cycles / fit.f0_hz * resample_hz))) / resample_hz
        synth = pd.DataFrame({TIME: t})
        for name, col in zip(length_columns(geometry.muscles), fit.evaluate(t).T, strict=True):
            synth[name] = col * MM_PER_M
        path = (
            Path(resampled_path)
            if resampled_path
            else Path(output_path).with_name(Path(output_path).stem + "_series.parquet")
        )
        outputs.append(
            write_parquet(synth, path, meta | {"resample_hz": resample_hz, "cycles": cycles})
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
    threads: int | None = None,
    figures: bool = True,
) -> Report:
    """The whole pipeline on one recording: ingest, IK, FK, harmonics and summaries."""
    check_threads(threads)
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    input_path = (
        Path(input_path) if input_path is not None else data_path("sample_tracks/chewing.csv")
    )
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
        threads=threads,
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
