"""``mastic run``: the whole pipeline on one recording, all or nothing."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from .. import plot
from ..analysis.options import HarmonicsOptions
from ..columns import MM_PER_M, POSE_COLUMNS, pose_from_si
from ..errors import BadDataError
from ..formats.csvw import sidecar_path
from ..formats.tables import read_lengths_table, read_pose_table, read_table
from ..kinematics.geometry import load_geometry
from ..kinematics.network import load_model
from ..motion.ingest import looks_like_marker_track
from ..motion.markerset import read_markerset
from ..options import IKOptions, IngestOptions, RobotOptions, RunOptions, resolve
from ..outputs import check_output_folder
from ..resources import sample_track
from . import cycles, fk, harmonics, helical, ik, ingest, robot, rom
from .report import Report

COMMAND = "mastic run"
SIDECARS = {"markers": ".markers.toml", "landmarks": ".landmarks.toml"}


def recording_sets(input_path: Path, opts: RunOptions) -> dict:
    """Return the marker set and landmarks a recording uses: its sidecars, else the options.

    ``<stem>.markers.toml`` and ``<stem>.landmarks.toml`` beside the recording
    (``trial3.c3d`` -> ``trial3.markers.toml``) hold that session's own lab
    coordinates; without them the recording uses ``markers`` / ``landmarks``.

    Returns
    -------
    dict -- ``markers`` and ``landmarks``: a path, or None (the default set; no landmarks)
    """
    chosen = {}
    for key, suffix in SIDECARS.items():
        sidecar = input_path.with_name(input_path.stem + suffix)
        chosen[key] = sidecar if sidecar.is_file() else getattr(opts, key)
    return chosen


def run(
    input_path: str | Path | None,
    output_dir: str | Path,
    options: RunOptions | None = None,
    **changes,
) -> Report:
    """Run the whole pipeline on one recording: ingest, IK, FK, harmonics and summaries.

    With ``rate_hz`` and [actuators] limits in the config it ends with ``robot``:
    setpoints.parquet at that rate (slowed to the speed and acceleration limits
    when the config sets any) and robot_report.csv. A recording that fails leaves
    none of this run's files behind.

    Parameters
    ----------
    input_path : path or None
        Marker track (CSV/TRC/C3D) or pose table; None: the bundled chewing track.
    output_dir : path
        Folder for every table and figure.
    options : RunOptions, optional
        The settings; ``changes`` override them.

    Returns
    -------
    Report
        ``summary``: each stage's summary, by stage name; ``outputs``: every file.
    """
    opts = resolve(RunOptions, options, changes)
    input_path = Path(input_path) if input_path is not None else sample_track("chewing")
    out = Path(output_dir)
    check_output_folder(out)
    if not input_path.is_file():
        raise BadDataError(f"{input_path}: no such file")
    # What the stages will load, loaded before anything is written.
    actuators = None
    if opts.rate_hz is not None:
        actuators = robot.check_run_rate(input_path, opts.rate_hz, opts.config)
    load_model(opts.model, geometry=load_geometry(opts.config))
    sets = {"markers": None, "landmarks": None}
    if looks_like_marker_track(input_path):
        sets = recording_sets(input_path, opts)
        read_markerset(sets["markers"])
        if sets["landmarks"] is not None:
            from ..motion.landmarks import read_landmarks

            read_landmarks(sets["landmarks"])
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    reports: dict[str, Report] = {}
    try:
        return _run_stages(input_path, out, reports, opts, actuators, sets)
    except BaseException:
        # All or nothing: a recording that fails leaves none of this run's tables behind
        # (what was in the folder before stays).
        for report in reports.values():
            for path in report.outputs:
                Path(path).unlink(missing_ok=True)
                if Path(path).suffix.lower() == ".csv":  # and its CSVW sidecar
                    sidecar_path(path).unlink(missing_ok=True)
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise


def _run_stages(
    input_path: Path, out: Path, reports: dict, opts: RunOptions, actuators, sets: dict
) -> Report:
    """Run the stages of ``run`` in order into the folder ``out``; ``reports`` fills as they end."""
    landmarks_path = None
    if looks_like_marker_track(input_path):
        pose_path = out / "pose.parquet"
        if sets["landmarks"] is not None:
            landmarks_path = out / "landmarks.parquet"
        reports["ingest"] = ingest.run(
            input_path,
            pose_path,
            IngestOptions(
                markers=sets["markers"],
                landmarks=sets["landmarks"],
                fps=opts.fps,
                landmarks_out=landmarks_path,
            ),
            command=COMMAND,
        )
    else:
        pose_path = input_path
    lengths_path = out / "lengths.parquet"
    reports["ik"] = ik.run(
        pose_path,
        lengths_path,
        IKOptions(config=opts.config, summary_path=out / "muscle_summary.csv"),
        command=COMMAND,
    )
    reports["fk"] = fk.run(lengths_path, out / "fk.parquet", opts.fk_options(), command=COMMAND)
    skipped = []
    # With landmarks, ingest wrote their paths in {S}: ROM reports the condylar paths.
    landmarks = None if landmarks_path is None else read_table(landmarks_path)
    notes: list[str] = []
    analysis_stages(pose_path, out, reports, notes, landmarks=landmarks)
    window = reports["cycles"].summary["window_s"] if "cycles" in reports else (None, None)
    try:
        reports["harmonics"] = harmonics.run(
            lengths_path,
            out / "harmonics.parquet",
            HarmonicsOptions(config=opts.config, start_s=window[0], end_s=window[1]),
            command=COMMAND,
        )
    except BadDataError as exc:  # not periodic, or too short: the kinematics still stand
        skipped.append(f"harmonics skipped: {exc}")
    if actuators is not None:
        reports["robot"] = robot.run(
            lengths_path,
            out / "setpoints.parquet",
            RobotOptions(
                rate_hz=opts.rate_hz,
                fit=actuators.has_rate_limit,
                report_path=out / "robot_report.csv",
                config=opts.config,
            ),
            command=COMMAND,
        )
    outputs = [p for r in reports.values() for p in r.outputs]
    warnings = [w for r in reports.values() for w in r.warnings] + skipped
    if opts.landmarks is not None and "ingest" not in reports:
        warnings.append(
            f"--landmarks: {input_path} is a pose table, and landmarks place their paths "
            "from a marker track: give the recording itself (mastic rom POSE --landmarks "
            "LM.parquet takes paths ingest wrote)"
        )
    if opts.rate_hz is not None and actuators is None:
        warnings.append(
            "--rate-hz: the config sets no [actuators] limits, so no setpoints were "
            "written (mastic robot writes them without limits)"
        )
    if opts.figures:
        try:
            outputs += run_figures(
                out,
                pose_path,
                fit=reports["harmonics"].summary["fit"] if "harmonics" in reports else None,
                config=opts.config,
            )
            outputs += analysis_figures(out, pose_path, reports)
        except BadDataError as exc:  # matplotlib missing: tables are still complete
            warnings.append(str(exc))
    summary = {k: r.summary for k, r in reports.items()} | {"notes": notes}
    summary["sets"] = {k: "" if v is None else str(v) for k, v in sets.items()}
    return Report(outputs, summary, warnings)


def analysis_stages(
    pose_path: Path, out: Path, reports: dict, notes: list, *, landmarks=None
) -> None:
    """ROM, chewing cycles and helical axes of one recording, as far as the data allow.

    Writes rom.csv; cycles.csv and cycles_summary.csv when there is chewing;
    helical.parquet and axis.csv when the jaw rotates past the minimum angle.
    What the data do not allow goes into ``notes`` as one line each: information
    about the recording (no chewing, too little rotation), not a warning.

    Parameters
    ----------
    pose_path : Path
        The recording's pose table.
    out : Path
        The run's folder.
    reports : dict
        The run's reports by stage; ``rom``, ``cycles``, ``helical`` are added.
    notes : list of str
        Filled with what was not computed and why.
    landmarks : DataFrame or None
        A landmarks table (time_s, <name>_x_mm/_y_mm/_z_mm, valid): condylar paths in ROM.
    """
    reports["rom"] = rom.run(pose_path, out / "rom.csv", landmarks_frame=landmarks, command=COMMAND)
    if landmarks is not None:
        reports["rom"].summary["landmarks"] = landmarks
    try:
        reports["cycles"] = cycles.run(
            pose_path, out / "cycles.csv", summary_path=out / "cycles_summary.csv", command=COMMAND
        )
    except BadDataError as exc:
        notes.append(f"no cycles table: {exc}")
    try:
        reports["helical"] = helical.run(
            pose_path, out / "helical.parquet", summary_path=out / "axis.csv", command=COMMAND
        )
    except BadDataError as exc:
        notes.append(f"no helical axes: {exc}")


def analysis_figures(out: Path, pose_path: Path, reports: dict) -> list[Path]:
    """Draw the analysis figures the run's tables allow: envelope, FHA, condyles.

    Parameters
    ----------
    out : Path
        The run's folder (the figures go there).
    pose_path : Path
        The pose table.
    reports : dict
        The run's reports by stage.

    Returns
    -------
    list of Path
        envelope.png (chewing found), fha.png (helical axes found), condyles.png
        (a landmarks table given).
    """
    from . import plot as figures

    paths = []
    if "cycles" in reports:
        paths += figures.envelope(pose_path, out / "envelope.png").outputs
    if "helical" in reports:
        paths += figures.fha(
            out / "helical.parquet", out / "fha.png", summary_path=out / "axis.csv"
        ).outputs
    landmarks = reports["rom"].summary.get("landmarks") if "rom" in reports else None
    if landmarks is not None:
        _, points, valid = rom.landmarks_from_frame(landmarks, source="landmarks table")
        paths.append(plot.condyles(figures.landmarks_mm(points, valid), out / "condyles.png"))
    return paths


def run_figures(out: Path, pose_path: Path, *, fit, config=None) -> list[Path]:
    """Draw the figures of ``run`` from the tables it wrote and its harmonic fit.

    Parameters
    ----------
    out : Path
        The run's folder (lengths.parquet, fk.parquet; the figures go there).
    pose_path : Path
        The pose table (ingested, or the input).
    fit : HarmonicFit or None
        The harmonic fit to overlay on the lengths.
    config : path or None
        Geometry config (TOML, mm).

    Returns
    -------
    list of Path
        trajectory.png, lengths.png, fk.png.
    """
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
