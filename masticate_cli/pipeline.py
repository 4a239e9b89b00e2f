"""The stages as plain functions over files: what each ``mastic`` command calls.

Each takes paths and keyword options, writes its table(s) atomically with
provenance metadata, and returns a small report the CLI formats. Callable
from Python without Typer.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .columns import MM_PER_M, POSE_COLUMNS, TIME, VALID, length_columns, pose_from_si
from .errors import BadDataError, ModelMismatchError, UsageError
from .fk import ORDERS, STATUSES, STOP_RULES, solve_fk, solve_fk_sequential
from .geometry import Geometry, load_geometry
from .ik import inverse_kinematics
from .resources import data_path, default_pose_path
from .tables import (
    LENGTHS_FORMATS,
    MARKER_FORMATS,
    MAX_ABS_MM,
    POSE_FORMATS,
    TABLE_FORMATS,
    PoseTable,
    arrow_table,
    check_output_folder,
    check_outputs,
    numeric_column,
    provenance,
    read_metadata,
    read_pose_table,
    read_table,
    table_columns,
    time_column,
    valid_column,
    write_parquet,
    write_table,
)

GUESSES = ("nn", "rest", "previous")
MAX_ITER = 10_000  # FK iteration cap's upper end (the kernels count in int64)
MAX_REPEATS = 1000  # bench timings
# Longest synthesised series: ten million rows (some 500 MB of table).
MAX_SERIES_ROWS = 10_000_000
MARKER_FRAMES = ("lab", "skull")  # ingest --markers-frame


@dataclass
class Report:
    """What a stage did: the files it wrote, a summary and any warnings."""

    outputs: list[Path]
    summary: dict
    warnings: list[str] = field(default_factory=list)
    table: pd.DataFrame | None = None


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
        formats={"-o": LENGTHS_FORMATS, "--summary": TABLE_FORMATS},
    )
    from .harmonics import muscle_summary

    geometry = load_geometry(config)
    poses = load_poses(input_path, markers=markers)
    result = inverse_kinematics(poses, geometry, rates=rates)
    invalid_frames = int((~poses.mask).sum())
    meta = provenance(
        command,
        {"input": input_path, "output": output_path, "config": config, "rates": rates},
        geometry=geometry,
        ik=result.settings,
        source_metadata=poses.meta or None,
    )
    # The poses, then the SI lengths, are let go as soon as they are used, so the
    # peak memory stays within about twice the input and output tables.
    del poses
    muscles = muscle_summary(result, geometry)
    df = result.to_frame(geometry.muscles)
    rate_hz = result.settings.get("rate_hz")
    del result
    outputs = [write_table(df, output_path, meta)]
    if summary_path is not None:
        outputs.append(write_table(pd.DataFrame(muscles), summary_path, meta))
    summary = {
        "input": str(input_path),
        "frames": len(df),
        "invalid_frames": invalid_frames,
        "rate_hz": rate_hz,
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
    """Read ``<muscle>_mm`` columns (or a .sto's ``<muscle>`` columns, metres) in the
    geometry's order; NaN lengths are allowed (fk)."""
    if Path(path).suffix.lower() == ".sto":
        from .opensim_files import read_sto_lengths

        time_s, lengths, meta = read_sto_lengths(path, geometry.muscles)
        return LengthsTable(time_s, lengths, None, meta)
    source = str(path)
    cols = length_columns(geometry.muscles)
    df = read_table(path, columns=[TIME, *cols, VALID])
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise BadDataError(
            f"{source}: missing length column(s) {', '.join(missing)} for geometry "
            f"{geometry.name!r} (expected {', '.join(cols)})"
        )
    time_s = time_column(df, source=source, increasing=True)
    lengths = np.empty((len(df), len(cols)))
    for k, c in enumerate(cols):
        # NaN is a dropout (a status, CONTRACT.md); inf or 1e300 is bad data.
        lengths[:, k] = numeric_column(df, c, source=source, limit=MAX_ABS_MM)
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
    if not 1 <= max_iter <= MAX_ITER:
        raise UsageError(f"--max-iter must be in 1..{MAX_ITER}, got {max_iter}")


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
    check_fk_options(order=order, tol=tol, stop=stop, guess=guess, max_iter=max_iter)
    check_threads(threads)
    check_outputs(
        {"-o": output_path}, inputs=[input_path, model, config], formats={"-o": POSE_FORMATS}
    )
    geometry = load_geometry(config)
    warnings: list[str] = []
    if input_path is None:
        input_path = default_pose_path()
        table = sample_lengths(geometry)
    else:
        table = read_lengths_table(input_path, geometry)
    src_geometry = table.meta.get("geometry")
    src_fp = src_geometry.get("fingerprint") if isinstance(src_geometry, dict) else None
    if src_geometry is not None and not isinstance(src_fp, str):
        warnings.append(
            f"{input_path}: its metadata has no readable geometry fingerprint; not checked"
        )
        src_fp = None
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
            jump_m=geometry.warm_start_jump_m,
            **kw,
        )
    elapsed = time.perf_counter() - t0
    model_info = net.describe() if net is not None else None
    del lengths
    table.lengths = None  # long tables: free the input before the output is built

    codes = result.status_codes()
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
    columns = result.columns(table.time_s, table.valid, codes=codes, in_place=True)
    del result
    if Path(output_path).suffix.lower() == ".parquet":
        write_parquet(arrow_table(columns), output_path, meta)
    else:
        write_table(pd.DataFrame(columns, copy=False), output_path, meta)
    return Report([Path(output_path)], summary, warnings)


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


def sample_lengths(geometry: Geometry) -> LengthsTable:
    """IK lengths of the bundled chewing pose table: fk's input when none is given."""
    poses = read_pose_table(default_pose_path())
    result = inverse_kinematics(poses, geometry, rates=False)
    return LengthsTable(poses.time_s, result.lengths, poses.valid, {})


def train(
    output_path: str | Path,
    *,
    config: str | Path | None = None,
    paper: bool = False,
    samples: int | None = None,
    seed: int = 0,
    algorithm: str | None = None,
    hidden=None,
    max_nfev: int | None = None,
    progress=None,
) -> Report:
    """Workspace samples -> initial-guess network, saved as a plain .npz model.

    Options left None take the defaults (``network.DEFAULT_SETTINGS``, what made
    the bundled model) or, with ``paper``, the paper's network
    (``network.PAPER_SETTINGS``); with ``paper``, giving one of them is a usage error.
    """
    from .network import save_model, training_settings
    from .network import train as train_network

    settings = training_settings(
        paper=paper, samples=samples, algorithm=algorithm, hidden=hidden, max_nfev=max_nfev
    )
    # Before minutes of training, not after: a model is a plain .npz, never a config or device.
    check_outputs({"-o": output_path}, inputs=[config], formats={"-o": (".npz",)})
    geometry = load_geometry(config)
    net = train_network(geometry, seed=seed, progress=progress, **settings)
    net.meta["training"]["paper"] = paper
    net.meta["command"] = provenance(
        "mastic train",
        {
            "output": output_path,
            "config": config,
            "paper": paper,
            "samples": settings["samples"],
            "seed": seed,
            "algorithm": settings["algorithm"],
            "hidden": list(settings["hidden"]),
            "max_nfev": settings["max_nfev"],
        },
    )
    path = save_model(net, output_path)
    tr = net.meta["training"]
    summary = {
        "algorithm": settings["algorithm"],
        "hidden": list(net.hidden),
        "train": tr["train"],
        "held_out": tr["held_out"],
        "dropped": tr["dropped"],
        "fit_time_s": tr["fit_time_s"],
        "accuracy": net.meta["held_out"],
        "paper": paper,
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
    markers_out: str | Path | None = None,
    markers_frame: str = "lab",
    command: str = "mastic ingest",
) -> Report:
    """Marker track -> pose table, with the filter and fit settings in its metadata.

    ``markers_out`` (.trc or .csv, mm): also write the gap-filled, filtered markers,
    in the lab frame or (``markers_frame="skull"``) in {S}, the frame of the
    ``mastic osim`` model, where OpenSim's IK can fit them.
    """
    from .ingest import check_fps, read_markerset, skull_frame_markers, track_to_poses

    if markers_frame not in MARKER_FRAMES:
        raise UsageError(
            f"--markers-frame must be one of {', '.join(MARKER_FRAMES)}, got {markers_frame!r}"
        )

    input_path = (
        Path(input_path) if input_path is not None else data_path("sample_tracks/chewing.csv")
    )
    check_fps(fps)
    check_outputs(
        {"-o": output_path, "--markers-out": markers_out},
        inputs=[input_path, markers],
        formats={"-o": POSE_FORMATS, "--markers-out": MARKER_FORMATS},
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
            "markers_out": markers_out,
            "markers_frame": markers_frame,
        },
        ingest=result.settings,
    )
    outputs = [write_table(result.table, output_path, meta)]
    if markers_out is not None:
        from .opensim_files import marker_frame

        track = result.markers
        if markers_frame == "skull":
            track, _ = skull_frame_markers(track, read_markerset(markers))
        frame = marker_frame(track.time_s, track.names, track.xyz)
        content = {"content": "filtered markers", "markers_frame": markers_frame}
        outputs.append(write_table(frame, markers_out, meta | content))
    return Report(
        outputs,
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
    if template is not None and Path(template).exists():
        # A marker set is edited by hand: a skeleton never replaces one.
        raise UsageError(f"--template {template}: exists; give the name of a new file")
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
    from .synth import KINDS, MAX_DURATION_S, markerset_toml, synth_track
    from .tables import write_text

    if kind not in KINDS:
        raise UsageError(f"KIND must be one of {', '.join(KINDS)}, got {kind!r}")
    if duration_s is not None and not 1.0 < duration_s <= MAX_DURATION_S:
        raise UsageError(
            f"--duration-s must be above 1 s and at most {MAX_DURATION_S:g} s, got {duration_s}"
        )
    if seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {seed}")
    out = Path(output_dir)
    if out.exists() and not out.is_dir():
        raise BadDataError(f"{out}: exists and is not a folder")
    geometry = load_geometry(config)
    markers, truth, markerset = synth_track(
        kind, geometry, seed=seed, duration_s=duration_s, head=head
    )
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{kind}.csv", out / f"{kind}_truth.csv", out / f"{kind}_markers.toml"]
    write_text(markers.to_csv(index=False, float_format="%.4f"), paths[0])
    write_text(truth.to_csv(index=False, float_format="%.6f"), paths[1])
    write_text(markerset_toml(markerset), paths[2])
    return Report(paths, {"frames": len(markers), "kind": kind, "seed": seed})


BENCH_TRACKS = ("chewing", "opening")


def track_names(paths) -> list[str]:
    """A distinct bench name per track file: its stem, then parent/stem, then stem-2, -3...

    ``chewing_truth.csv`` is named ``chewing``; two files ``a/t.csv`` and
    ``b/t.csv`` are ``a/t`` and ``b/t``; the same file given twice is ``t`` and ``t-2``.
    """
    paths = [Path(p) for p in paths]
    stems = [p.stem.removesuffix("_truth") for p in paths]
    names = [
        f"{p.parent.name}/{stem}" if stems.count(stem) > 1 and p.parent.name else stem
        for p, stem in zip(paths, stems, strict=True)
    ]
    seen: dict[str, int] = {}
    unique = []
    for name in names:
        seen[name] = seen.get(name, 0) + 1
        unique.append(name if seen[name] == 1 else f"{name}-{seen[name]}")
    return unique


def bench_inputs(paths, geometry: Geometry, *, quick: bool) -> dict:
    """name -> (lengths m, truth poses m/rad) for the bench; bundled tracks by default.

    A user's pose table or marker track gives its poses as truth; a lengths
    table has no truth (errors against truth are then NaN). Names come from
    ``track_names``; a track with no valid frame is bad data.
    """
    stride = 10 if quick else 1
    tracks = {}
    if not paths:
        paths = [data_path(f"sample_tracks/{k}_truth.csv") for k in BENCH_TRACKS]
    paths = [Path(p) for p in paths]
    for p, name in zip(paths, track_names(paths), strict=True):
        df_cols = set(table_columns(p)) if p.suffix.lower() != ".trc" else set()
        if any(c.endswith("_mm") for c in df_cols) and not set(POSE_COLUMNS) <= df_cols:
            table = read_lengths_table(p, geometry)
            lengths = table.lengths
            if table.valid is not None:
                lengths = np.where(table.valid[:, None], lengths, np.nan)
            truth = np.full_like(lengths, np.nan)
        else:
            poses = load_poses(p)
            truth = np.where(poses.mask[:, None], poses.pose, np.nan)
            lengths = inverse_kinematics(poses, geometry, rates=False).lengths
        keep = np.isfinite(lengths).all(1)
        if not keep.any():
            raise BadDataError(f"track {p}: no valid frame to solve ({len(keep)} frames)")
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

    if not 1 <= repeats <= MAX_REPEATS:
        raise UsageError(f"--repeats must be in 1..{MAX_REPEATS}, got {repeats}")
    if stop not in STOP_RULES:
        raise UsageError(f"--stop must be one of {', '.join(STOP_RULES)}, got {stop!r}")
    if output_dir is not None:  # before the minutes of timing, not after
        out = Path(output_dir)
        check_output_folder(out)
        names = ("bench.parquet", "bench.csv", "bench_frames.parquet", "bench.md")
        check_outputs(
            {f"-o {name}": out / name for name in names} if out.is_dir() else {},
            inputs=[*(tracks or []), model, config],
        )
    geometry = load_geometry(config)
    net = load_model(model, geometry=geometry)
    paper_net, paper_note = _paper_network(geometry)
    inputs = bench_inputs(tracks, geometry, quick=quick)
    if quick:
        repeats = 1
    summary, frames = B.run_bench(
        inputs, geometry, net, repeats=repeats, stop=stop, progress=progress, paper_net=paper_net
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
        "track_files": dict(
            zip(inputs, map(str, tracks or [f"bundled {k}" for k in BENCH_TRACKS]), strict=True)
        ),
        "paper_network": paper_net.describe() if paper_net is not None else paper_note,
    }
    parts = []
    for name, source in settings["track_files"].items():
        parts += [
            f"## Track `{name}` ({source}, {len(inputs[name][0])} frames)",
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
        f"Networks: TOH and the other hybrids use {net.meta['path']} "
        f"({'-'.join(map(str, net.hidden))}, {net.meta.get('algorithm')}); "
        + (
            f"TOH-paper uses the paper's {paper_net.meta['path']} "
            f"({'-'.join(map(str, paper_net.hidden))}, {paper_net.meta.get('algorithm')})."
            if paper_net is not None
            else f"TOH-paper left out: {paper_note}."
        ),
        "x_scipy: per-frame speed-up over scipy-root on the same track and level.",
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


def _paper_network(geometry: Geometry):
    """The bundled paper network for TOH-paper, or None and why (another geometry)."""
    from .errors import ModelMismatchError
    from .network import load_model
    from .resources import paper_model_path

    try:
        return load_model(paper_model_path(), geometry=geometry), ""
    except ModelMismatchError:
        return None, "the bundled paper network is for the default jaw, not this geometry"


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
    for option, value in (("--start-s", start_s), ("--end-s", end_s)):
        if value is not None and not np.isfinite(value):
            raise UsageError(f"{option} must be a finite time in s, got {value}")
    if start_s is not None and end_s is not None and not start_s < end_s:
        raise UsageError(f"--start-s {start_s:g} must be before --end-s {end_s:g}")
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
    if resample_hz is not None:
        rows = float(np.ceil(cycles / fit.f0_hz * resample_hz))
        if rows > MAX_SERIES_ROWS:
            raise UsageError(
                f"--cycles {cycles} at --resample-hz {resample_hz:g} (f0 {fit.f0_hz:.4g} Hz) "
                f"gives {rows:.3g} rows, more than {MAX_SERIES_ROWS:,}"
            )
    outputs = [write_table(df, output_path, meta)]
    if resample_hz is not None:
        t = np.arange(int(rows)) / resample_hz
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
    threads: int | None = None,
    figures: bool = True,
    rate_hz: float | None = None,
) -> Report:
    """The whole pipeline on one recording: ingest, IK, FK, harmonics and summaries.

    With ``rate_hz`` and [actuators] limits in the config it ends with ``robot``:
    setpoints.parquet at that rate (slowed to the speed and acceleration limits
    when the config sets any) and robot_report.csv.
    """
    check_fk_options(order=order, tol=tol, stop="step", guess="nn", max_iter=50)
    check_threads(threads)
    input_path = (
        Path(input_path) if input_path is not None else data_path("sample_tracks/chewing.csv")
    )
    out = Path(output_dir)
    check_output_folder(out)
    if not input_path.is_file():
        raise BadDataError(f"{input_path}: no such file")
    from .ingest import looks_like_marker_track, read_markerset
    from .network import load_model

    # What the stages will load, loaded before anything is written.
    actuators = check_run_rate(input_path, rate_hz, config) if rate_hz is not None else None
    load_model(model, geometry=load_geometry(config))
    if looks_like_marker_track(input_path):
        read_markerset(markers)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    reports: dict[str, Report] = {}
    try:
        return _run_stages(
            input_path, out, reports, markers=markers, config=config, model=model,
            order=order, tol=tol, threads=threads, figures=figures, rate_hz=rate_hz,
            actuators=actuators,
        )  # fmt: skip
    except BaseException:
        # All or nothing: a recording that fails leaves none of this run's tables behind
        # (what was in the folder before stays).
        for report in reports.values():
            for path in report.outputs:
                Path(path).unlink(missing_ok=True)
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise


def _run_stages(
    input_path: Path, out: Path, reports: dict, *, markers, config, model, order, tol,
    threads, figures, rate_hz, actuators,
) -> Report:  # fmt: skip
    """The stages of ``run``, in order, into the folder ``out``; ``reports`` fills as they end."""
    from .ingest import looks_like_marker_track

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
    skipped = []
    try:
        reports["harmonics"] = harmonics(
            out / "lengths.parquet", out / "harmonics.parquet", config=config, command="mastic run"
        )
    except BadDataError as exc:  # not periodic, or too short: the kinematics still stand
        skipped.append(f"harmonics skipped: {exc}")
    if actuators is not None:
        reports["robot"] = robot(
            out / "lengths.parquet",
            out / "setpoints.parquet",
            rate_hz=rate_hz,
            fit=actuators.has_rate_limit,
            report_path=out / "robot_report.csv",
            config=config,
            command="mastic run",
        )
    outputs = [p for r in reports.values() for p in r.outputs]
    warnings = [w for r in reports.values() for w in r.warnings] + skipped
    if rate_hz is not None and actuators is None:
        warnings.append(
            "--rate-hz: the config sets no [actuators] limits, so no setpoints were "
            "written (mastic robot writes them without limits)"
        )
    if figures:
        try:
            outputs += run_figures(
                out,
                pose_path,
                fit=reports["harmonics"].summary["fit"] if "harmonics" in reports else None,
                config=config,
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
    if not 0 <= frame < len(poses.time_s):
        raise UsageError(
            f"--frame must be in 0..{len(poses.time_s) - 1} (frames of the sample track), "
            f"got {frame}"
        )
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


def osim(
    output_path: str | Path,
    *,
    config: str | Path | None = None,
    track: str | Path | None = None,
    markers: str | Path | None = None,
) -> Report:
    """Geometry config -> OpenSim model (.osim) of the platform (``osim.model_tree``).

    With ``track`` (a marker track, ingested with the default filter) and its marker
    set, the model also gets the markers at their rest positions in {S}, for
    OpenSim's IK on ``ingest --markers-frame skull --markers-out`` files.
    """
    from .opensim_files import COORDINATES
    from .osim import coordinate_ranges, model_markers, write_osim

    check_outputs({"-o": output_path}, inputs=[config, track, markers], formats={"-o": (".osim",)})
    geometry = load_geometry(config)
    placed = None
    if track is not None:
        from .ingest import read_markerset, skull_frame_markers, track_to_poses

        mset = read_markerset(markers)
        filtered = track_to_poses(track, markers=markers).markers
        _, rest = skull_frame_markers(filtered, mset)
        placed = model_markers(rest, filtered.names, mset.skull, mset.mandible)
    elif markers is not None:
        raise UsageError("--markers needs --track (the recording that places the markers)")
    meta = provenance(
        "mastic osim",
        {"output": output_path, "config": config, "track": track, "markers": markers},
        geometry=geometry,
    )
    path = write_osim(geometry, output_path, meta, markers=placed)
    ranges = coordinate_ranges(geometry)
    summary = {
        "geometry": geometry.name,
        "fingerprint": geometry.fingerprint,
        "coordinates": dict(zip(COORDINATES, ranges.tolist(), strict=True)),
        "actuators": list(geometry.muscles),
        "markers": {k: v[0] for k, v in (placed or {}).items()},
    }
    return Report([path], summary)


def check_rate_hz(rate_hz, *, option: str = "--rate-hz") -> None:
    """A controller rate must be a positive, finite number of Hz."""
    if not (isinstance(rate_hz, (int, float)) and np.isfinite(rate_hz) and rate_hz > 0):
        raise UsageError(f"{option} must be a positive number of Hz, got {rate_hz}")


def robot_motion(input_path, geometry: Geometry, *, cycles: int | None, warnings: list):
    """The C2 motion of a lengths table (spline) or a harmonics table (series, ``cycles``).

    Returns (motion, input_rate_hz or None, settings dict). Frames marked
    ``valid = false`` are left out and the spline bridges them (with a warning);
    a NaN in a frame not so marked is bad data.
    """
    from .robot import HarmonicMotion, SplineMotion, harmonics_from_table
    from .tables import check_finite

    if input_path is None:
        table = sample_lengths(geometry)
        source = str(default_pose_path())
    else:
        source = str(input_path)
        if "f0_hz" in table_columns(input_path):
            if cycles is None:
                raise UsageError(f"{source} is a harmonics table: give --cycles N")
            fit = harmonics_from_table(read_table(input_path), geometry.muscles, source=source)
            return HarmonicMotion(fit, cycles), None, {"input_kind": "harmonics", "cycles": cycles}
        table = read_lengths_table(input_path, geometry)
    if cycles is not None:
        raise UsageError(f"--cycles applies to a harmonics table; {source} is a lengths table")
    t = table.time_s  # finite and strictly increasing: read_lengths_table saw to it
    check_finite(table.lengths, length_columns(geometry.muscles), table.valid, source=source)
    keep = np.ones(t.size, bool) if table.valid is None else table.valid
    if keep.sum() < 2:
        raise BadDataError(f"{source}: need at least 2 valid frames, got {int(keep.sum())}")
    idx = np.flatnonzero(keep)
    bridged = int((~keep[idx[0] : idx[-1] + 1]).sum())
    if bridged:
        gaps = np.diff(t[idx])
        warnings.append(
            f"{source}: {bridged} invalid frame(s) inside the motion bridged by the spline "
            f"(longest gap {gaps.max():.3g} s)"
        )
    trimmed = int(idx[0] + (t.size - 1 - idx[-1]))
    if trimmed:
        warnings.append(f"{source}: {trimmed} invalid frame(s) at the ends left out")
    rate = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else None
    settings = {"input_kind": "lengths", "bridged_frames": bridged, "trimmed_frames": trimmed}
    return SplineMotion(t[keep], table.lengths[keep]), rate, settings


# Setpoint rows one robot call may write (10 million: about 2 GB of CSV).
MAX_SETPOINTS = 10_000_000


def robot(
    input_path: str | Path | None,
    output_path: str | Path,
    *,
    rate_hz: float = 1000.0,
    fit: bool = False,
    report_path: str | Path | None = None,
    config: str | Path | None = None,
    cycles: int | None = None,
    allow_downsample: bool = False,
    command: str = "mastic robot",
) -> Report:
    """Lengths (or harmonics) table -> actuator setpoints at ``rate_hz`` and a feasibility report.

    Resamples with a C2 interpolant, speed and acceleration analytic from it;
    with ``fit`` the motion is slowed by the smallest k that respects every
    speed and acceleration limit of the config's [actuators]. Stroke violations
    cannot be fixed by slowing: they are reported as warnings.
    """
    from .robot import feasibility, first_violations, sample, setpoint_count, time_scale

    check_rate_hz(rate_hz)
    if cycles is not None and not (isinstance(cycles, int) and cycles >= 1):
        raise UsageError(f"--cycles must be a whole number >= 1, got {cycles}")
    check_outputs(
        {"-o": output_path, "--report": report_path},
        inputs=[input_path, config],
        formats={"-o": TABLE_FORMATS, "--report": TABLE_FORMATS},
    )
    geometry = load_geometry(config)
    limits = geometry.actuators
    if fit and (limits is None or not limits.has_rate_limit):
        raise UsageError(
            f"--fit: config {geometry.path} sets no speed_mm_s or accel_mm_s2 in "
            "[actuators], so there is nothing to fit the motion to"
        )
    warnings: list[str] = []
    motion, input_rate, settings = robot_motion(
        input_path, geometry, cycles=cycles, warnings=warnings
    )
    if input_rate is not None and rate_hz < input_rate * (1 - 1e-9) and not allow_downsample:
        raise UsageError(
            f"--rate-hz {rate_hz:g} is below the input's rate {input_rate:.6g} Hz; "
            "give --allow-downsample to sample more coarsely than the recording"
        )
    peak_speed, peak_accel = motion.peaks()
    scale = time_scale(peak_speed, peak_accel, limits)
    k = scale.k if fit else 1.0
    n = setpoint_count(motion, rate_hz, time_scale=k)
    if n > MAX_SETPOINTS:
        raise UsageError(
            f"--rate-hz {rate_hz:g}: {n} setpoints ({(motion.end_s - motion.start_s) * k:.4g} s"
            f"{' slowed' if k > 1 else ''}) is more than {MAX_SETPOINTS}; lower the rate"
        )
    sp = sample(motion, rate_hz, time_scale=k)
    muscles = geometry.muscles
    report = feasibility(sp, limits, muscles, k=scale.k)

    binding = None
    if scale.muscle is not None:
        binding = {"muscle": muscles[scale.muscle], "limit": scale.limit, "ratio": scale.ratio}
    first = first_violations(sp, limits)
    for m, name in enumerate(muscles):
        for limit, side in (("length_min", "below"), ("length_max", "above")):
            if np.isfinite(first[limit][m]):
                r = report.iloc[m]
                warnings.append(
                    f"stroke: {name} goes {side} {limit} at t = {first[limit][m]:.4f} s "
                    f"(range {r['min_mm']:.2f}..{r['max_mm']:.2f} mm, limits "
                    f"{r['length_min_mm']:g}..{r['length_max_mm']:g} mm); "
                    "slowing the motion cannot fix this"
                )
    if not fit and scale.k > 1:
        times = np.fmin(first["speed"], first["accel"])
        where = "between samples"
        if np.isfinite(times).any():
            m = int(np.nanargmin(times))
            where = f"first {muscles[m]}, at t = {times[m]:.4f} s"
        warnings.append(
            f"the motion exceeds a speed or acceleration limit ({where}); "
            f"--fit slows it by k = {scale.k:.4g}"
        )
    options = {
        "input": input_path,
        "output": output_path,
        "rate_hz": rate_hz,
        "fit": fit,
        "report": report_path,
        "config": config,
        "cycles": cycles,
        "allow_downsample": allow_downsample,
    }
    robot_settings = settings | {
        "interpolant": motion.kind,
        "input_rate_hz": input_rate,
        "rate_hz": rate_hz,
        "time_scale": scale.k,
        "time_scale_applied": k,
        "binding": binding,
        "derivatives": "analytic, from the interpolant",
    }
    meta = provenance(command, options, geometry=geometry, robot=robot_settings)
    outputs = [write_table(sp.to_frame(muscles), output_path, meta)]
    if report_path is not None:
        outputs.append(write_table(report, report_path, meta))
    summary = {
        "input": str(input_path if input_path is not None else default_pose_path()),
        "frames": len(sp.time_s),
        "duration_s": float(sp.time_s[-1] - sp.time_s[0]),
        "rate_hz": rate_hz,
        "input_rate_hz": input_rate,
        "time_scale": scale.k,
        "applied_scale": k,
        "binding": binding,
        "has_limits": limits is not None,
    }
    return Report(outputs, summary, warnings, report)


def check_run_rate(input_path: Path, rate_hz: float, config):
    """``run --rate-hz``, checked before anything is written: the config's actuator limits.

    Refuses a rate below the recording's own when its time column is readable
    up front (a CSV or Parquet table with time_s); a rate below a TRC's is
    refused later, by ``robot``.
    """
    check_rate_hz(rate_hz)
    actuators = load_geometry(config).actuators
    if input_path.suffix.lower() in TABLE_FORMATS and TIME in table_columns(input_path):
        t = numeric_column(read_table(input_path), TIME, source=str(input_path))
        t = t[np.isfinite(t)]
        if t.size and (t[-1] - t[0]) > MAX_SETPOINTS / rate_hz:
            raise UsageError(
                f"--rate-hz {rate_hz:g}: {t[-1] - t[0]:.4g} s of recording would take more "
                f"than {MAX_SETPOINTS} setpoints; lower the rate"
            )
        dt = np.diff(t)
        if dt.size and np.median(dt) > 0 and rate_hz < (1 - 1e-9) / np.median(dt):
            raise UsageError(
                f"--rate-hz {rate_hz:g} is below the rate of {input_path} "
                f"({1 / np.median(dt):.6g} Hz); mastic robot --allow-downsample can do that"
            )
    return actuators
