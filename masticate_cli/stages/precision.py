"""``mastic precision``: rest trial -> noise floor (and Winter's cutoff from a movement trial)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from ..analysis.options import PrecisionOptions
from ..analysis.precision import marker_jitter, noise_floor, winter_cutoff
from ..columns import MM_PER_M, POSE_COLUMNS
from ..errors import BadDataError
from ..formats.tables import write_table
from ..motion.ingest import markers_to_poses, read_track
from ..motion.markerset import read_markerset, resolve_markers
from ..options import resolve
from ..outputs import TABLE_FORMATS, check_outputs
from ..provenance import provenance
from .report import Report

NOISE_METHOD = "RMS about a running median ({w} frames), chi-square CI on the effective n"


def _scale(column: str) -> float:
    return MM_PER_M if column.endswith("_mm") else float(np.rad2deg(1.0))


def _marker_xyz(track, mset) -> tuple[list[str], np.ndarray]:
    """Return the marker set's markers of a track: names and (T, M, 3) metres."""
    names = mset.skull + mset.mandible
    index = resolve_markers(track.names, names, source=track.source, markerset=mset.source)
    return names, track.xyz[:, [index[n] for n in names]]


def noise_rows(floor, names, jitter, window: int) -> list[dict]:
    """Rows of the noise table: the six pose axes, then each marker's jitter."""
    rows = []
    for k, col in enumerate(POSE_COLUMNS):
        unit = col.rsplit("_", 1)[1]
        s = _scale(col)
        rows.append(
            {
                "quantity": f"noise_{col.rsplit('_', 1)[0]}",
                "value": floor.rms[k] * s,
                "unit": unit,
                "ci_low": floor.ci[k, 0] * s,
                "ci_high": floor.ci[k, 1] * s,
                "method": NOISE_METHOD.format(w=window),
            }
        )
    for name, j in zip(names, jitter, strict=True):
        rows.append(
            {
                "quantity": f"jitter_{name}",
                "value": j * MM_PER_M,
                "unit": "mm",
                "ci_low": np.nan,
                "ci_high": np.nan,
                "method": "raw marker: RMS distance from its running median (lab frame)",
            }
        )
    return rows


def run(
    rest_path: str | Path,
    output_path: str | Path,
    options: PrecisionOptions | None = None,
    *,
    command: str = "mastic precision",
    **changes,
) -> Report:
    """Rest trial -> noise table; with ``movement``, Winter's suggested cutoff too.

    Parameters
    ----------
    rest_path : path
        A marker track of a still (rest) trial.
    output_path : path
        Noise table (.csv or .parquet): one row per quantity.
    options : PrecisionOptions, optional
        ``markers``, ``movement``, ``window_s``, ``cutoff_hz``, ``filter``,
        ``landmarks``, ``fps``.
    command : str
        The command recorded in the provenance.

    Returns
    -------
    Report
        ``summary``: ``floor`` (NoiseFloor, SI), ``cutoff_hz`` (or None); ``table``.
    """
    opts = resolve(PrecisionOptions, options, changes)
    check_outputs(
        {"-o": output_path},
        inputs=[rest_path, opts.markers, opts.movement, opts.landmarks],
        formats={"-o": TABLE_FORMATS},
    )
    mset = read_markerset(opts.markers)
    track = read_track(rest_path, fps=opts.fps)
    if opts.landmarks is not None:  # the IP from the incisor landmark, as ingest takes it
        from ..motion.landmarks import read_landmarks, with_landmarks

        mset, _ = with_landmarks(read_landmarks(opts.landmarks), track, mset)
    poses = markers_to_poses(track, mset, cutoff_hz=opts.cutoff_hz, filter=opts.filter).poses
    try:
        floor = noise_floor(poses.time_s, poses.pose, poses.valid, window_s=opts.window_s)
        names, xyz = _marker_xyz(track, mset)
        jitter = marker_jitter(xyz, track.rate_hz, window_s=opts.window_s)
    except BadDataError as exc:
        raise BadDataError(f"{rest_path}: {exc}") from None
    rows = noise_rows(floor, names, jitter, floor.window)
    winter = None
    if opts.movement is not None:
        moving = read_track(opts.movement, fps=opts.fps)
        _, mxyz = _marker_xyz(moving, mset)
        try:
            winter = winter_cutoff(mxyz.reshape(len(mxyz), -1), moving.rate_hz)
        except BadDataError as exc:
            raise BadDataError(f"{opts.movement}: {exc}") from None
        rows.append(
            {
                "quantity": "cutoff",
                "value": winter.cutoff_hz,
                "unit": "Hz",
                "ci_low": np.nan,
                "ci_high": np.nan,
                "method": f"Winter's residual analysis on {opts.movement} (noise line "
                f"intercept {winter.intercept * MM_PER_M:.4g} mm)",
            }
        )
    df = pd.DataFrame(rows)
    meta = provenance(
        command,
        {"input": rest_path, "output": output_path, **asdict(opts)},
        precision={"frames": floor.frames, "window_frames": floor.window},
    )
    summary = {"floor": floor, "cutoff_hz": None if winter is None else winter.cutoff_hz}
    return Report([write_table(df, output_path, meta)], summary, table=df)
