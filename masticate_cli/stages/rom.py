"""``mastic rom``: pose table (and landmarks table) -> range of motion, one row."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from ..analysis.options import RomOptions
from ..analysis.rom import range_of_motion
from ..columns import MM_PER_M
from ..errors import BadDataError
from ..formats.tables import (
    numeric_column,
    read_table,
    time_column,
    valid_column,
    write_table,
)
from ..options import resolve
from ..provenance import provenance
from .pose_input import read_pose_input
from .report import Report

AXES = ("x", "y", "z")


def landmark_names(columns) -> list[str]:
    """Return the landmarks a table holds: each name with all three ``<name>_x_mm/_y_mm/_z_mm``."""
    cols = set(map(str, columns))
    names = [c[: -len("_x_mm")] for c in map(str, columns) if c.endswith("_x_mm")]
    return [n for n in names if all(f"{n}_{a}_mm" in cols for a in AXES)]


def landmarks_from_frame(df: pd.DataFrame, *, source: str):
    """Read a landmarks table (LM.parquet) as SI arrays.

    Parameters
    ----------
    df : DataFrame
        ``time_s``, ``<landmark>_x_mm``, ``_y_mm``, ``_z_mm`` in {S}, optional ``valid``.
    source : str
        The file, for messages.

    Returns
    -------
    time_s : (T,) float, s
    points : dict of str to (T, 3) float, metres
    valid : (T,) bool or None
    """
    names = landmark_names(df.columns)
    if not names:
        raise BadDataError(f"{source}: no landmark columns (<name>_x_mm, _y_mm, _z_mm)")
    time_s = time_column(df, source=source, increasing=True)
    points = {
        n: np.column_stack([numeric_column(df, f"{n}_{a}_mm", source=source) for a in AXES])
        / MM_PER_M
        for n in names
    }
    return time_s, points, valid_column(df, source=source)


def _check_same_times(lm_time: np.ndarray, pose_time: np.ndarray, source, pose_path) -> None:
    # Paths of another trial (or of this one cut or shifted) would be read against
    # the wrong frames: the landmarks table must be the pose table's own.
    same = len(lm_time) == len(pose_time) and np.allclose(lm_time, pose_time, rtol=0, atol=1e-6)
    if not same:
        raise BadDataError(
            f"{source}: its times ({len(lm_time)} frames, {lm_time[0]:g}-{lm_time[-1]:g} s) are "
            f"not those of {pose_path} ({len(pose_time)} frames, {pose_time[0]:g}-"
            f"{pose_time[-1]:g} s): give the landmarks table ingest wrote with this pose table"
        )


def rom_row(result) -> dict:
    """Return the ROM table's one row (mm) from a ``RangeOfMotion``."""
    row = {
        "max_opening_mm": result.max_opening,
        "protrusion_mm": result.protrusion,
        "retrusion_mm": result.retrusion,
        "laterotrusion_l_mm": result.laterotrusion_l,
        "laterotrusion_r_mm": result.laterotrusion_r,
        "deviation_at_max_opening_mm": result.deviation_at_max_opening,
    }
    row = {k: v * MM_PER_M for k, v in row.items()}
    for name, (length, displacement) in result.paths.items():
        row[f"{name}_path_mm"] = length * MM_PER_M
        row[f"{name}_max_displacement_mm"] = displacement * MM_PER_M
    return row


def run(
    pose_path: str | Path | None,
    output_path: str | Path,
    options: RomOptions | None = None,
    *,
    command: str = "mastic rom",
    landmarks_frame: pd.DataFrame | None = None,
    **changes,
) -> Report:
    """Pose table -> the ROM table (one row, mm; docs/analysis.md).

    Parameters
    ----------
    pose_path : path or None
        Pose table; None: the bundled chewing pose table.
    output_path : path
        ROM table (.csv or .parquet).
    options : RomOptions, optional
        ``landmarks``: a landmarks table whose paths to add.
    command : str
        The command recorded in the provenance.
    landmarks_frame : DataFrame, optional
        A landmarks table already in memory (``mastic run``), instead of ``landmarks``.

    Returns
    -------
    Report
        ``summary``: the row (mm); ``table``: the ROM table.
    """
    opts = resolve(RomOptions, options, changes)
    pose_path, poses = read_pose_input(pose_path, {"-o": output_path}, inputs=[opts.landmarks])
    points = lm_valid = None
    if opts.landmarks is not None:
        landmarks_frame = read_table(opts.landmarks)
    if landmarks_frame is not None:
        source = str(opts.landmarks or "landmarks table")
        lm_time, points, lm_valid = landmarks_from_frame(landmarks_frame, source=source)
        _check_same_times(lm_time, poses.time_s, source, pose_path)
    try:
        result = range_of_motion(poses.pose, poses.mask, landmarks=points, landmarks_valid=lm_valid)
    except BadDataError as exc:
        raise BadDataError(f"{pose_path}: {exc}") from None
    row = rom_row(result)
    df = pd.DataFrame([row])
    meta = provenance(
        command,
        {"input": pose_path, "output": output_path, **asdict(opts)},
        rom={"opening": "-(z - z_rest), z_rest = 0 (the IP in occlusion)", "rest": "first frame"},
    )
    return Report([write_table(df, output_path, meta)], row, table=df)
