"""``mastic plot``: each figure from its tables (needs the ``plot`` extra, matplotlib).

One function per figure; each checks its output first, reads and checks its
inputs, draws, and returns a ``Report`` whose only output is the figure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import plot
from ..analysis.convergence import convergence_errors
from ..analysis.harmonics import fit_harmonics
from ..columns import MM_PER_M, POSE_COLUMNS, TIME, pose_from_si
from ..errors import BadDataError
from ..formats.osim import opening_poses
from ..formats.tables import (
    numeric_column,
    read_lengths_table,
    read_pose_table,
    read_table,
    valid_column,
)
from ..kinematics.geometry import load_geometry
from ..kinematics.legs import leg_vectors
from ..outputs import check_outputs
from .report import Report


def _check_figure(output, inputs) -> None:
    check_outputs({"-o": output}, inputs=inputs, formats={"-o": plot.FIGURE_FORMATS})


def trajectory(pose_path: str | Path, output: str | Path) -> Report:
    """3D incisor path with sagittal, frontal and horizontal projections.

    Parameters
    ----------
    pose_path : path
        Pose table (.parquet/.csv/.mot, mm/deg).
    output : path
        Figure file (.png, .pdf, .svg).

    Returns
    -------
    Report
        The figure in ``outputs``.
    """
    _check_figure(output, [pose_path])
    poses = read_pose_table(pose_path)
    return Report([plot.trajectory(poses.time_s, pose_from_si(poses.pose), output)], {})


def lengths(lengths_path: str | Path, output: str | Path, *, fit: bool, config=None) -> Report:
    """Draw the six muscle lengths against time, grouped by muscle pair, with the harmonic fit.

    Parameters
    ----------
    lengths_path : path
        Lengths table.
    output : path
        Figure file (.png, .pdf, .svg).
    fit : bool
        Overlay the harmonic fit (``harmonics.fit_harmonics`` with its defaults).
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.

    Returns
    -------
    Report
        The figure in ``outputs``.
    """
    _check_figure(output, [lengths_path, config])
    g = load_geometry(config)
    table = read_lengths_table(lengths_path, g)
    series = fit_harmonics(table.time_s, table.lengths) if fit else None
    path = plot.lengths(table.time_s, table.lengths * MM_PER_M, g.muscles, output, fit=series)
    return Report([path], {})


def fk(fk_path: str | Path, truth_path: str | Path, output: str | Path) -> Report:
    """FK output against the recorded trajectory, with the per-frame error.

    Parameters
    ----------
    fk_path : path
        FK table.
    truth_path : path
        Recorded pose table, frame for frame.
    output : path
        Figure file (.png, .pdf, .svg).

    Returns
    -------
    Report
        The figure in ``outputs``.
    """
    _check_figure(output, [fk_path, truth_path])
    fkdf, poses = read_table(fk_path), read_pose_table(truth_path)
    if len(fkdf) != len(poses.time_s):
        raise BadDataError(
            f"{fk_path} has {len(fkdf)} frames but {truth_path} has {len(poses.time_s)}"
        )
    missing = [c for c in POSE_COLUMNS if c not in fkdf.columns]
    if missing:
        raise BadDataError(f"{fk_path}: missing column {missing[0]!r}")
    fk_pose = fkdf[list(POSE_COLUMNS)].to_numpy(dtype=float)
    # Frames that did not converge hold a failed iterate, not a pose: never drawn.
    valid = valid_column(fkdf, source=str(fk_path))
    invalid = 0 if valid is None else int((~valid).sum())
    if valid is not None:
        fk_pose[~valid] = np.nan
    path = plot.fk_vs_truth(poses.time_s, fk_pose, pose_from_si(poses.pose), output)
    warnings = [f"{fk_path}: {invalid} invalid frame(s) not drawn"] if invalid else []
    return Report([path], {"invalid_frames": invalid}, warnings)


def convergence(output: str | Path, *, frame: int, guess: str, config=None) -> Report:
    """Error against iteration for orders 2, 3 and 5 on one frame, log scale.

    Parameters
    ----------
    output : path
        Figure file (.png, .pdf, .svg).
    frame : int
        Frame of the bundled chewing pose table.
    guess : str
        "rest" or "nn".
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.

    Returns
    -------
    Report
        The figure in ``outputs``; ``summary["errors"]``: order -> error per iterate
        (``analysis.convergence.convergence_errors``).
    """
    _check_figure(output, [config])
    errors = convergence_errors(frame=frame, guess=guess, config=config)
    return Report([plot.convergence(errors, output)], {"errors": errors})


def model(output: str | Path, *, config=None) -> Report:
    """Draw the six muscle paths at rest and at the workspace's maximal opening.

    Parameters
    ----------
    output : path
        Figure file.
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.

    Returns
    -------
    Report
        The figure in ``outputs``.
    """
    check_outputs({"-o": output}, inputs=[config])
    g = load_geometry(config)
    X = opening_poses(g)
    _, Rb = leg_vectors(X, g.skull, g.mandible)
    points_mm = (X[:, None, :3] + Rb) * MM_PER_M
    path = plot.model(g.skull * MM_PER_M, points_mm, X[:, :3] * MM_PER_M, g.muscles, output)
    return Report([path], {})


def _block(frame, muscles, suffix: str, source) -> np.ndarray:
    cols = [f"{m}{suffix}" for m in muscles]
    return np.column_stack([numeric_column(frame, c, source=str(source)) for c in cols])


def robot(setpoints_path: str | Path, output: str | Path, *, report_path=None) -> Report:
    """Actuator setpoints against time (length, speed, acceleration), limits shaded.

    Parameters
    ----------
    setpoints_path : path
        Setpoints table from ``mastic robot`` (mm, mm/s, mm/s^2).
    output : path
        Figure file (.png, .pdf, .svg).
    report_path : path or None
        Its feasibility report, for the limits to shade.

    Returns
    -------
    Report
        The figure in ``outputs``.
    """
    check_outputs(
        {"-o": output}, inputs=[setpoints_path, report_path], formats={"-o": plot.FIGURE_FORMATS}
    )
    df = read_table(setpoints_path)
    if report_path is not None:
        rep = read_table(report_path)
        if "muscle" not in rep.columns:
            raise BadDataError(f"{report_path}: not a robot report (no 'muscle' column)")
        muscles = rep["muscle"].astype(str).tolist()
    else:
        muscles = [c.removesuffix("_mm_s2") for c in df.columns if c.endswith("_mm_s2")]
    if not muscles:
        raise BadDataError(f"{setpoints_path}: no <muscle>_mm_s2 columns; not a setpoints table")
    values = {
        k: _block(df, muscles, s, setpoints_path)
        for k, s in (("length", "_mm"), ("speed", "_mm_s"), ("accel", "_mm_s2"))
    }
    limits = None
    if report_path is not None:
        src = str(report_path)
        limits = {
            "length": np.column_stack(
                [numeric_column(rep, c, source=src) for c in ("length_min_mm", "length_max_mm")]
            ),
            "speed": numeric_column(rep, "speed_limit_mm_s", source=src),
            "accel": numeric_column(rep, "accel_limit_mm_s2", source=src),
        }
    time_s = numeric_column(df, TIME, source=str(setpoints_path))
    path = plot.robot(time_s, values, muscles, output, limits=limits)
    return Report([path], {})


def condyles(landmarks_path: str | Path, output: str | Path) -> Report:
    """Draw the landmark (condylar) paths, sagittal and horizontal.

    Parameters
    ----------
    landmarks_path : path
        Landmarks table (time_s, <name>_x_mm/_y_mm/_z_mm in {S}, valid).
    output : path
        Figure file (.png, .pdf, .svg).

    Returns
    -------
    Report
        The figure in ``outputs``.
    """
    from .rom import landmarks_from_frame

    _check_figure(output, [landmarks_path])
    _, points, valid = landmarks_from_frame(read_table(landmarks_path), source=str(landmarks_path))
    paths = landmarks_mm(points, valid)
    if not any(np.isfinite(p).all(axis=1).any() for p in paths.values()):
        raise BadDataError(f"{landmarks_path}: no valid frame of any landmark to draw")
    return Report([plot.condyles(paths, output)], {})


def landmarks_mm(points: dict, valid) -> dict:
    """Landmark paths in mm, NaN on invalid frames (gaps in the lines)."""
    out = {}
    for name, p in points.items():
        p = p * MM_PER_M
        if valid is not None:
            p[~valid] = np.nan
        out[name] = p
    return out


def envelope(pose_path: str | Path, output: str | Path) -> Report:
    """Draw the chewing envelope: every detected cycle in the frontal plane, overlaid.

    Parameters
    ----------
    pose_path : path
        Pose table (.parquet/.csv, mm/deg).
    output : path
        Figure file (.png, .pdf, .svg).

    Returns
    -------
    Report
        The figure in ``outputs``.
    """
    from ..analysis.cycles import detect_cycles

    _check_figure(output, [pose_path])
    poses = read_pose_table(pose_path)
    try:
        c = detect_cycles(poses.time_s, poses.pose, poses.mask)
    except BadDataError as exc:
        raise BadDataError(f"{pose_path}: {exc}") from None
    pose = pose_from_si(poses.pose)
    pose[~poses.mask] = np.nan
    bounds = list(zip(c.start, c.end, strict=True))
    return Report([plot.envelope(pose, bounds, c.flags, output)], {})


def fha(fha_path: str | Path, output: str | Path, *, summary_path=None) -> Report:
    """Draw where the finite helical axes cross the mid-sagittal plane.

    Parameters
    ----------
    fha_path : path
        FHA table from ``mastic helical``.
    output : path
        Figure file (.png, .pdf, .svg).
    summary_path : path or None
        Its summary (mean and hinge axes), to mark their points.

    Returns
    -------
    Report
        The figure in ``outputs``.
    """
    _check_figure(output, [fha_path, summary_path])
    df, src = read_table(fha_path), str(fha_path)
    points = np.column_stack([numeric_column(df, f"p_{a}_mm", source=src) for a in "xyz"])
    angle = numeric_column(df, "angle_deg", source=src)
    summary = None
    if summary_path is not None:
        s = read_table(summary_path)
        if "axis" not in s.columns:
            raise BadDataError(f"{summary_path}: not an axis summary (no 'axis' column)")
        cols = [numeric_column(s, f"p_{a}_mm", source=str(summary_path)) for a in "xyz"]
        summary = dict(zip(s["axis"].astype(str), np.column_stack(cols), strict=True))
    return Report([plot.fha(points, angle, output, summary=summary)], {})
