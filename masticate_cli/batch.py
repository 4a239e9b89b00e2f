"""Batches of recordings: ``mastic run`` on several inputs, and the cohort table.

Each recording goes through ``stages.run.run`` into its own result folder under
the output folder, in parallel processes; one row per recording (input order)
goes into ``cohort.parquet`` and ``cohort.csv``. A recording that fails leaves
no folder behind (an earlier result of the same name is kept) and gets its
reason in the table; the others still complete.
"""

from __future__ import annotations

import glob
import multiprocessing
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import BadDataError, MasticError, UsageError, flag_of

# What `mastic run` reads: marker tracks (.csv, .trc, .c3d) and pose tables (.csv, .parquet).
INPUT_SUFFIXES = (".csv", ".trc", ".c3d", ".parquet")
# What a folder contributes: its recordings (marker tracks), not tables derived from them.
RECORDING_SUFFIXES = (".c3d", ".trc", ".csv")
COHORT_FILES = ("cohort.parquet", "cohort.csv")
_GLOB_CHARS = set("*?[")


@dataclass
class Discovery:
    """The recordings an input list names, in order, and what was passed over."""

    paths: list[Path]
    notes: list[str] = field(default_factory=list)  # one line per input: what it gave
    batch: bool = False  # a glob, a folder or two or more inputs: one folder per recording


def _is_recording(path: Path) -> bool:
    """Tell whether a file found in a folder is a recording: .c3d, .trc, or a marker CSV."""
    from .motion.ingest import looks_like_marker_track

    suffix = path.suffix.lower()
    if suffix not in RECORDING_SUFFIXES:
        return False
    return suffix != ".csv" or looks_like_marker_track(path)


def discover_inputs(specs: Sequence[str | Path]) -> Discovery:
    """Expand files, glob patterns and folders into the recordings to run.

    Parameters
    ----------
    specs : the inputs as given: a file (any of ``INPUT_SUFFIXES``), a glob
        pattern expanded here (``"data/*.c3d"``, ``**`` recursive), or a folder
        (its ``.c3d`` and ``.trc`` files and marker-track CSVs, not recursive)

    Returns
    -------
    Discovery : the paths in input order (each folder and glob sorted by name;
        a file named twice runs once), a note per input, and whether this is a
        batch (anything but a single file)

    Raises
    ------
    BadDataError : a file that does not exist, a glob or folder that gives no recording
    UsageError : a file given by name whose extension ``mastic run`` does not read
    """
    found: list[Path] = []
    notes: list[str] = []
    for spec in map(str, specs):
        path = Path(spec)
        if path.is_dir():
            files = sorted(p for p in path.iterdir() if p.is_file())
            picked = [p for p in files if _is_recording(p)]
            if not picked:
                raise BadDataError(
                    f"{spec}: no recordings in this folder (looked for .c3d, .trc and "
                    "marker-track .csv files)"
                )
            notes.append(_note(spec, picked, [p for p in files if p not in picked]))
            found += picked
        elif not path.exists() and _GLOB_CHARS & set(spec):
            matches = sorted(Path(p) for p in glob.glob(spec, recursive=True))
            picked = [p for p in matches if p.is_file() and p.suffix.lower() in INPUT_SUFFIXES]
            if not picked:
                raise BadDataError(
                    f"{spec}: the pattern matches no {', '.join(INPUT_SUFFIXES)} file"
                )
            notes.append(_note(spec, picked, [p for p in matches if p not in picked]))
            found += picked
        elif not path.is_file():
            raise BadDataError(f"{spec}: no such file")
        elif path.suffix.lower() not in INPUT_SUFFIXES:
            raise UsageError(
                f"{spec}: mastic run reads {', '.join(INPUT_SUFFIXES)} files, "
                f"not {path.suffix or 'files without extension'}"
            )
        else:
            found.append(path)
    unique: dict[Path, Path] = {}
    for p in found:
        unique.setdefault(p.resolve(), p)
    if len(unique) < len(found):
        notes.append(f"{len(found) - len(unique)} file(s) named twice run once")
    batch = len(specs) > 1 or any(
        Path(s).is_dir() or (not Path(s).exists() and _GLOB_CHARS & set(str(s))) for s in specs
    )
    return Discovery(list(unique.values()), notes, batch)


def _note(spec: str, picked: list[Path], skipped: list[Path]) -> str:
    def names(paths):
        return ", ".join(p.name for p in paths[:6]) + (", ..." if len(paths) > 6 else "")

    extra = f"; skipped {len(skipped)} ({names(skipped)})" if skipped else ""
    return f"{spec}: {len(picked)} recording(s) ({names(picked)}){extra}"


def result_names(paths: Sequence[Path]) -> list[str]:
    """One folder name per recording: its stem, made unique when stems collide.

    Colliding stems all become ``<parent folder>_<stem>``; what still collides
    gets ``_2``, ``_3``... in input order. Compared case-blind, so the names
    stay distinct on case-insensitive file systems; the cohort files' names are taken.
    """
    stems = [p.stem for p in paths]
    counts: dict[str, int] = {}
    for s in stems:
        counts[s.lower()] = counts.get(s.lower(), 0) + 1
    names = [
        f"{p.resolve().parent.name}_{p.stem}" if counts[p.stem.lower()] > 1 else p.stem
        for p in paths
    ]
    taken = {n.lower() for n in COHORT_FILES}  # a folder may not take the cohort's names
    unique = []
    for name in names:
        candidate, k = name, 1
        while candidate.lower() in taken:
            k += 1
            candidate = f"{name}_{k}"
        taken.add(candidate.lower())
        unique.append(candidate)
    return unique


def recording_row(name: str, input_path: Path, out: Path, summary: dict, muscles) -> dict:
    """Return the cohort row of a recording that completed, from ``stages.run.run``'s summary."""
    ik = summary["ik"]
    frames = int(ik["frames"])
    rate_hz = (summary.get("ingest") or {}).get("rate_hz") or ik.get("rate_hz")
    fit = summary.get("harmonics")  # absent when the recording has no periodic component
    h = fit["rows"].set_index("muscle") if fit else pd.DataFrame(columns=["r2"])
    ranges = {r["muscle"]: r["range_mm"] for r in ik["muscles"]}
    row = {
        "recording": name,
        "input": str(input_path),
        "status": "ok",
        "reason": "",
        "frames": frames,
        "valid_pct": 100.0 * (frames - int(ik["invalid_frames"])) / frames,
        "fk_converged_pct": _converged_pct(summary.get("fk") or {}),
        "rate_hz": float(rate_hz) if rate_hz is not None else np.nan,
        "f0_hz": float(fit["f0_hz"]) if fit else np.nan,
    }
    for m in muscles:
        row[f"{m}_r2"] = float(h.loc[m, "r2"]) if m in h.index else np.nan
    for m in muscles:
        row[f"{m}_range_mm"] = float(ranges.get(m, np.nan))
    sets = summary.get("sets", {})
    row["markerset"] = sets.get("markers", "")
    row["landmarks"] = sets.get("landmarks", "")
    row.update(analysis_row(summary))
    row["output_dir"] = str(out)
    return row


# Landmarks whose path length the cohort table carries (NaN without a landmarks table).
COHORT_LANDMARKS = ("condyle_l", "condyle_r")


def analysis_row(summary: dict) -> dict:
    """Return the jaw-motion analysis columns of a cohort row (NaN where the data did not allow it).

    Parameters
    ----------
    summary : dict
        ``stages.run.run``'s summary, by stage.

    Returns
    -------
    dict
        ``chewing_frequency_hz``, ``cycles``, ``max_opening_mm``,
        ``hinge_rms_residual_mm`` and ``<landmark>_path_mm`` per ``COHORT_LANDMARKS``.
    """
    cycles = summary.get("cycles") or {}
    rom = summary.get("rom") or {}
    helical = summary.get("helical") or {}
    row = {
        "chewing_frequency_hz": float(cycles.get("frequency_hz", np.nan)),
        "cycles": float(cycles.get("cycles", 0)),
        "max_opening_mm": float(rom.get("max_opening_mm", np.nan)),
        "hinge_rms_residual_mm": float(helical.get("hinge_rms_residual_mm", np.nan)),
    }
    for name in COHORT_LANDMARKS:
        row[f"{name}_path_mm"] = float(rom.get(f"{name}_path_mm", np.nan))
    return row


def failed_row(name: str, input_path: Path, reason: str) -> dict:
    """Return the cohort row of a recording that failed, with the one-line reason."""
    return {
        "recording": name,
        "input": str(input_path),
        "status": "failed",
        "reason": reason,
        "output_dir": "",
    }


def run_recording(name: str, input_path: Path, output_dir: Path, options: dict) -> dict:
    """``stages.run.run`` into ``output_dir/name``, all or nothing; the outcome as plain data.

    The folder is written under its final name (the provenance records the real
    paths); an earlier folder of that name is moved aside first and put back if
    this recording fails, and removed once it succeeds. Never raises for a bad
    recording: the error becomes ``reason`` and ``exit_code`` (1 bad data, 2 bad usage).
    """
    from .kinematics.geometry import load_geometry
    from .stages.run import run

    out = output_dir / name
    previous = None
    if out.exists() or out.is_symlink():
        previous = Path(tempfile.mkdtemp(prefix=f".{name}.previous-", dir=output_dir))
        os.replace(out, previous / name)
    try:
        report = run(input_path, out, **options)
        muscles = load_geometry(options.get("config")).muscles
        row = recording_row(name, input_path, out, report.summary, muscles)
        row["warnings"] = len(report.warnings)  # "ok" with warnings: a recording to look at
        outcome = {"row": row, "warnings": report.warnings, "files": len(report.outputs)}
    except BaseException as exc:
        shutil.rmtree(out, ignore_errors=True)
        if previous is not None:
            os.replace(previous / name, out)
            previous.rmdir()
        if not isinstance(exc, Exception):
            raise  # Ctrl-C, SystemExit: stop the batch
        reason = _one_line(exc)
        code = exc.exit_code if isinstance(exc, MasticError) else 1
        row = failed_row(name, input_path, reason) | _sets_named(input_path, options)
        return {"row": row, "warnings": [], "exit_code": code}
    if previous is not None:
        shutil.rmtree(previous, ignore_errors=True)
    return outcome | {"exit_code": 0}


def _sets_named(input_path: Path, options: dict) -> dict:
    """Return the cohort's ``markerset`` and ``landmarks`` of a recording: the sets given."""
    from .motion.ingest import looks_like_marker_track
    from .options import RunOptions
    from .stages.run import recording_sets

    if not looks_like_marker_track(input_path):
        return {}
    keys = ("markers", "landmarks")
    sets = recording_sets(input_path, RunOptions(**{k: options.get(k) for k in keys}))
    return {"markerset": str(sets["markers"] or ""), "landmarks": str(sets["landmarks"] or "")}


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, UsageError):  # the reason speaks the command line's language
        text = exc.for_flags({p: flag_of(p) for p in exc.params})
    elif isinstance(exc, MasticError):
        text = str(exc)
    elif isinstance(exc, OSError):
        text = f"{exc.filename or ''}: {exc.strerror or exc}"
    else:  # a bug, not the input: say so, still in one line
        text = f"internal error: {type(exc).__name__}: {exc} (please report it)"
    return " ".join(text.split())


def check_batch_options(jobs: int | None, **options) -> int:
    """Check the batch's option ranges before any input is read; return the number of jobs."""
    from .options import RunOptions

    jobs = (os.cpu_count() or 1) if jobs is None else jobs
    if jobs < 1:
        raise UsageError(f"jobs must be at least 1, got {jobs}", param="jobs")
    RunOptions(**options).validate()
    # The config and model every recording shares: one line now, not one per recording.
    from .kinematics.geometry import load_geometry
    from .kinematics.network import load_model

    load_model(options.get("model"), geometry=load_geometry(options.get("config")))
    return jobs


def check_batch_output(output_dir: Path, inputs: Sequence[Path], **options) -> list[Path]:
    """Refuse an output folder the batch cannot use, before anything is read; the cohort paths."""
    from .outputs import check_output_folder, check_outputs

    out = Path(output_dir)
    check_output_folder(out)
    cohort_paths = [out / name for name in COHORT_FILES]
    if out.is_dir():
        check_outputs(
            {"cohort table": cohort_paths[0], "cohort CSV": cohort_paths[1]},
            inputs=[
                *inputs,
                options.get("markers"),
                options.get("landmarks"),
                options.get("config"),
                options.get("model"),
            ],
        )
    return cohort_paths


@dataclass
class BatchReport:
    """What a batch did: the cohort table (input order), its files, and the outcomes."""

    cohort: pd.DataFrame
    outputs: list[Path]
    warnings: list[str]
    exit_code: int  # 0 all ok; else the worst failure's code (1 bad data, 2 bad usage)


def run_batch(
    inputs: Sequence[Path],
    output_dir: str | Path,
    *,
    jobs: int | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
    **options,
) -> BatchReport:
    """Run ``stages.run.run`` on each recording, ``jobs`` at a time, and write the cohort.

    Parameters
    ----------
    inputs : recordings (from ``discover_inputs``), in the order of the cohort's rows
    output_dir : the folder for one result folder per recording and the cohort table
    jobs : parallel processes (default ``os.cpu_count()``); 1 runs in this process
    progress : called as ``progress(done, total, outcome)`` after each recording
    **options : forwarded to ``stages.run.run`` for every recording (markers, config,
        model, order, tol, figures, ...)
    """
    from .formats.tables import write_table
    from .kinematics.geometry import load_geometry
    from .provenance import provenance

    jobs = check_batch_options(jobs, **options)
    inputs = [Path(p) for p in inputs]
    if not inputs:
        raise BadDataError("mastic run: no recordings to run")
    out = Path(output_dir)
    cohort_paths = check_batch_output(out, inputs, **options)
    geometry = load_geometry(options.get("config"))
    out.mkdir(parents=True, exist_ok=True)

    names = result_names(inputs)
    outcomes: list[dict | None] = [None] * len(inputs)
    total = len(inputs)
    if jobs == 1 or total == 1:
        for k, (name, path) in enumerate(zip(names, inputs, strict=True)):
            outcomes[k] = run_recording(name, path, out, options)
            if progress is not None:
                progress(k + 1, total, outcomes[k])
    else:
        # spawn, not fork: the parent holds pyarrow's and BLAS's threads, and fork copies locks.
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(jobs, total), mp_context=context) as pool:
            futures = {
                pool.submit(run_recording, name, path, out, options): k
                for k, (name, path) in enumerate(zip(names, inputs, strict=True))
            }
            try:
                for done, future in enumerate(as_completed(futures), start=1):
                    k = futures[future]
                    try:
                        outcomes[k] = future.result()
                    except Exception as exc:  # the worker process died (killed, out of memory)
                        reason = f"worker process failed: {_one_line(exc)}"
                        row = failed_row(names[k], inputs[k], reason)
                        outcomes[k] = {"row": row, "warnings": [], "exit_code": 1}
                    if progress is not None:
                        progress(done, total, outcomes[k])
            except BaseException:
                pool.shutdown(wait=True, cancel_futures=True)
                raise

    rows = [o["row"] for o in outcomes]
    cohort = cohort_frame(rows, geometry.muscles)
    meta = provenance(
        "mastic run",
        {"inputs": [str(p) for p in inputs], "output_dir": out, "jobs": jobs}
        | {k: (str(v) if isinstance(v, Path) else v) for k, v in options.items()},
        geometry=geometry,
        cohort={"recordings": total, "failed": int((cohort["status"] == "failed").sum())},
    )
    outputs = [write_table(cohort, p, meta) for p in cohort_paths]
    warnings = [f"{o['row']['recording']}: {w}" for o in outcomes for w in o["warnings"]]
    code = max(o["exit_code"] for o in outcomes)
    return BatchReport(cohort, outputs, warnings, code)


def _converged_pct(fk: dict) -> float:
    # FK of the recording's own IK lengths: the share of solved frames it gets back.
    solved = fk.get("solved", 0)
    return 100.0 * fk["converged"] / solved if solved else np.nan


def cohort_columns(muscles) -> list[str]:
    """Return the cohort table's columns, in order."""
    return [
        "recording",
        "input",
        "status",
        "reason",
        "warnings",
        "frames",
        "valid_pct",
        "fk_converged_pct",
        "rate_hz",
        "f0_hz",
        *(f"{m}_r2" for m in muscles),
        *(f"{m}_range_mm" for m in muscles),
        "markerset",  # the marker set used: the recording's sidecar, --markers, or "" (default)
        "landmarks",  # LANDMARKS.toml used, or ""
        "chewing_frequency_hz",
        "cycles",
        "max_opening_mm",
        "hinge_rms_residual_mm",
        *(f"{n}_path_mm" for n in COHORT_LANDMARKS),
        "output_dir",
    ]


def cohort_frame(rows: list[dict], muscles) -> pd.DataFrame:
    """Rows -> the cohort table: fixed columns and types, NaN/empty for failed recordings."""
    df = pd.DataFrame(rows).reindex(columns=cohort_columns(muscles))
    text = ("recording", "input", "status", "reason", "markerset", "landmarks")
    for c in (*text, "output_dir"):
        df[c] = df[c].astype(object).fillna("").astype(str)
    df["frames"] = df["frames"].astype("Int64")
    df["cycles"] = df["cycles"].astype("Int64")
    df["warnings"] = df["warnings"].astype("Int64")
    numeric = [c for c in df.columns if c not in text]
    for c in numeric:
        if c not in ("frames", "cycles", "warnings", "output_dir"):
            df[c] = df[c].astype(float)
    # A rate from a time column is 1 / median interval: 249.99999999999977 for 250 Hz.
    # Twelve significant digits give the rate as people read it and keep any real one.
    df["rate_hz"] = [float(f"{r:.12g}") for r in df["rate_hz"]]
    return df
