"""``mastic helical``: pose table -> finite helical axes, their mean axis and the hinge fit."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from ..analysis.helical import helical_axes, hinge_fit, mean_axis
from ..analysis.options import HelicalOptions
from ..columns import MM_PER_M
from ..errors import BadDataError
from ..formats.tables import write_table
from ..options import resolve
from ..provenance import provenance
from .pose_input import read_pose_input
from .report import Report

AXIS_COLUMNS = ("n_x", "n_y", "n_z", "p_x_mm", "p_y_mm", "p_z_mm")


def axes_frame(h) -> pd.DataFrame:
    """Return the FHA table (one row per window; deg, mm) of a ``HelicalAxes``."""
    df = pd.DataFrame(
        {
            "start_s": h.start_s,
            "end_s": h.end_s,
            "angle_deg": np.rad2deg(h.angle),
            "translation_mm": h.translation * MM_PER_M,
        }
    )
    for k, a in enumerate("xyz"):
        df[f"n_{a}"] = h.direction[:, k]
    for k, a in enumerate("xyz"):
        df[f"p_{a}_mm"] = h.point[:, k] * MM_PER_M
    return df


def summary_frame(mean, hinge) -> pd.DataFrame:
    """Return the two-row summary: ``axis`` = mean and hinge (mm); the hinge's RMS residual."""
    rows = []
    for name, a in (("mean", mean), ("hinge", hinge)):
        row = {"axis": name}
        row.update(zip(AXIS_COLUMNS, [*a.direction, *(a.point * MM_PER_M)], strict=True))
        row["rms_residual_mm"] = a.rms_residual * MM_PER_M
        rows.append(row)
    return pd.DataFrame(rows)


def run(
    pose_path: str | Path | None,
    output_path: str | Path,
    options: HelicalOptions | None = None,
    *,
    command: str = "mastic helical",
    **changes,
) -> Report:
    """Pose table -> FHA table, and with ``summary_path`` the mean axis and the hinge.

    Parameters
    ----------
    pose_path : path or None
        Pose table; None: the bundled chewing pose table.
    output_path : path
        FHA table (.parquet or .csv).
    options : HelicalOptions, optional
        ``min_angle_deg`` (the net rotation that closes a window), ``summary_path``.
    command : str
        The command recorded in the provenance.

    Returns
    -------
    Report
        ``summary``: ``windows``, ``hinge_rms_residual_mm``, ``mean`` and ``hinge``
        (``Axis``, SI); ``table``: the FHA table.
    """
    opts = resolve(HelicalOptions, options, changes)
    tables = {"-o": output_path, "--summary": opts.summary_path}
    pose_path, poses = read_pose_input(pose_path, tables)
    try:
        h = helical_axes(
            poses.time_s, poses.pose, poses.mask, min_angle=np.deg2rad(opts.min_angle_deg)
        )
        mean, hinge = mean_axis(h), hinge_fit(poses.pose, poses.mask)
    except BadDataError as exc:
        raise BadDataError(f"{pose_path}: {exc}") from None
    df = axes_frame(h)
    meta = provenance(
        command,
        {"input": pose_path, "output": output_path, **asdict(opts)},
        helical={
            "method": "Spoor and Veldpaus (1980), exact from each window's end poses",
            "window": "closes when the net rotation reaches min_angle_deg",
            "hinge": "least-moving mandible line over all frames (SVD of [R_k - I])",
        },
    )
    outputs = [write_table(df, output_path, meta)]
    if opts.summary_path is not None:
        outputs.append(write_table(summary_frame(mean, hinge), opts.summary_path, meta))
    summary = {
        "windows": len(h),
        "hinge_rms_residual_mm": hinge.rms_residual * MM_PER_M,
        "mean": mean,
        "hinge": hinge,
    }
    return Report(outputs, summary, table=df)
