"""The input step the analysis stages share: a pose table, checked outputs first."""

from __future__ import annotations

from pathlib import Path

from ..formats.tables import read_pose_table
from ..outputs import TABLE_FORMATS, check_outputs
from ..resources import default_pose_path
from ..track import PoseTable


def read_pose_input(
    pose_path: str | Path | None, outputs: dict, *, inputs=()
) -> tuple[str | Path, PoseTable]:
    """Check every output before any work, then read the pose table.

    Parameters
    ----------
    pose_path : path or None
        Pose table; None: the bundled chewing pose table.
    outputs : dict of option -> path or None
        The stage's tables (each .csv or .parquet); None entries are not written.
    inputs : sequence of path
        Further inputs an output must not overwrite.

    Returns
    -------
    pose_path : path -- as given, or the bundled table's
    poses : PoseTable
    """
    pose_path = default_pose_path() if pose_path is None else pose_path
    check_outputs(
        outputs,
        inputs=[pose_path, *inputs],
        formats={option: TABLE_FORMATS for option in outputs},
    )
    return pose_path, read_pose_table(pose_path)
