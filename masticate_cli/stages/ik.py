"""``mastic ik``: pose table (or marker track) -> lengths table and muscle summary."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import pandas as pd

from ..analysis.harmonics import muscle_summary
from ..formats.tables import read_pose_table, write_table
from ..kinematics.geometry import Geometry, load_geometry
from ..kinematics.ik import inverse_kinematics
from ..kinematics.plausibility import length_warnings
from ..motion.ingest import looks_like_marker_track, track_to_poses
from ..options import IKOptions, resolve
from ..outputs import LENGTHS_FORMATS, TABLE_FORMATS, check_outputs
from ..provenance import provenance
from ..resources import default_pose_path
from ..track import LengthsTable, PoseTable
from .report import Report


def load_poses(path: str | Path, **ingest_options) -> PoseTable:
    """Read a pose table, or ingest a marker track (CSV/TRC/C3D) on the fly.

    Parameters
    ----------
    path : path
        Pose table (.parquet/.csv/.mot, mm/deg) or marker track.
    **ingest_options
        Forwarded to ``ingest.track_to_poses`` for a marker track (e.g. ``markers``).

    Returns
    -------
    PoseTable
        Poses (T, 6) in m/rad.
    """
    path = Path(path)
    if looks_like_marker_track(path):
        return track_to_poses(path, **ingest_options).poses
    return read_pose_table(path)


def sample_lengths(geometry: Geometry) -> LengthsTable:
    """Compute the IK lengths of the bundled chewing pose table.

    The input of fk, harmonics and robot when none is given.

    Parameters
    ----------
    geometry : Geometry
        The platform whose muscle lengths to compute.

    Returns
    -------
    LengthsTable
        Lengths (T, 6) in metres, the pose table's times and valid flags.
    """
    poses = read_pose_table(default_pose_path())
    result = inverse_kinematics(poses, geometry, rates=False)
    return LengthsTable(poses.time_s, result.lengths, poses.valid, {})


def run(
    input_path: str | Path | None,
    output_path: str | Path,
    options: IKOptions | None = None,
    *,
    command: str = "mastic ik",
    **changes,
) -> Report:
    """Pose table (or marker track) -> lengths table (docs/formats.md).

    Parameters
    ----------
    input_path : path or None
        Pose table or marker track; None: the bundled chewing pose table.
    output_path : path
        Lengths table: .parquet, .csv or OpenSim .sto (m).
    options : IKOptions, optional
        The settings; ``changes`` override them. The muscle summary (range, peak
        speed, ranked) goes into the report and, with ``summary_path``, into a table.
    command : str
        The command recorded in the provenance.

    Returns
    -------
    Report
        ``summary``: frames, invalid frames, rate (Hz) and the muscle summary (mm, mm/s);
        ``warnings``: one line per muscle outside its plausible band or actuator stroke
        (``kinematics.plausibility.length_warnings``).
    """
    opts = resolve(IKOptions, options, changes)
    input_path = Path(input_path) if input_path is not None else default_pose_path()
    check_outputs(
        {"-o": output_path, "--summary": opts.summary_path},
        inputs=[input_path, opts.markers, opts.config],
        formats={"-o": LENGTHS_FORMATS, "--summary": TABLE_FORMATS},
    )
    geometry = load_geometry(opts.config)
    poses = load_poses(input_path, markers=opts.markers, fps=opts.fps)
    result = inverse_kinematics(poses, geometry, rates=opts.rates)
    invalid_frames = int((~poses.mask).sum())
    meta = provenance(
        command,
        {"input": input_path, "output": output_path, **asdict(opts)},
        geometry=geometry,
        ik=result.settings,
        source_metadata=poses.meta or None,
    )
    # The poses, then the SI lengths, are let go as soon as they are used, so the
    # peak memory stays within about twice the input and output tables.
    del poses
    warnings = length_warnings(result.lengths, geometry, result.valid, result.time_s)
    muscles = muscle_summary(result, geometry)
    df = result.to_frame(geometry.muscles)
    rate_hz = result.settings.get("rate_hz")
    del result
    outputs = [write_table(df, output_path, meta)]
    if opts.summary_path is not None:
        outputs.append(write_table(pd.DataFrame(muscles), opts.summary_path, meta))
    summary = {
        "input": str(input_path),
        "frames": len(df),
        "invalid_frames": invalid_frames,
        "rate_hz": rate_hz,
        "muscles": muscles,
    }
    return Report(outputs, summary, warnings)
