"""``mastic cycles``: pose table -> one row per chewing cycle, and their summary."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import pandas as pd

from ..analysis import cycles as rule
from ..analysis.cycles import detect_cycles
from ..analysis.options import CyclesOptions
from ..columns import MM_PER_M
from ..errors import BadDataError
from ..formats.tables import write_table
from ..options import resolve
from ..provenance import provenance
from .pose_input import read_pose_input
from .report import Report


def cycles_frame(c) -> pd.DataFrame:
    """Return the cycles table (mm, s; docs/analysis.md) of a ``Cycles``."""
    return pd.DataFrame(
        {
            "cycle": range(1, len(c) + 1),
            "start_s": c.start_s,
            "peak_s": c.peak_s,
            "end_s": c.end_s,
            "duration_s": c.duration_s,
            "opening_mm": c.opening * MM_PER_M,
            "lateral_mm": c.lateral * MM_PER_M,
            "opening_speed_mm_s": c.opening_speed * MM_PER_M,
            "closing_speed_mm_s": c.closing_speed * MM_PER_M,
            "frontal_area_mm2": c.frontal_area * MM_PER_M**2,
            "flags": c.flags,
        }
    )


def settings() -> dict:
    """Return the detection rule's numbers, for the provenance."""
    return {
        "signal": "opening = -(z - z_rest) of the IP",
        "prominence_fraction": rule.PROMINENCE_FRACTION,
        "min_prominence_mm": rule.MIN_PROMINENCE_M * MM_PER_M,
        "min_cycle_s": rule.MIN_CYCLE_S,
        "occlusal_band_mm": rule.OCCLUSAL_BAND_M * MM_PER_M,
        "low_amplitude_fraction": rule.LOW_AMPLITUDE_FRACTION,
    }


def run(
    pose_path: str | Path | None,
    output_path: str | Path,
    options: CyclesOptions | None = None,
    *,
    command: str = "mastic cycles",
    **changes,
) -> Report:
    """Pose table -> cycles table, and the summary with ``summary_path``.

    Parameters
    ----------
    pose_path : path or None
        Pose table; None: the bundled chewing pose table.
    output_path : path
        Cycles table (.csv or .parquet).
    options : CyclesOptions, optional
        ``summary_path``: also the summary (cycles, frequency_hz, duration_cv).
    command : str
        The command recorded in the provenance.

    Returns
    -------
    Report
        ``summary``: the summary's numbers, ``window_s`` (the chewing part) and
        ``cycles`` (the ``Cycles``, SI); ``table``: the cycles table.
    """
    opts = resolve(CyclesOptions, options, changes)
    tables = {"-o": output_path, "--summary": opts.summary_path}
    pose_path, poses = read_pose_input(pose_path, tables)
    try:
        found = detect_cycles(poses.time_s, poses.pose, poses.mask)
    except BadDataError as exc:
        raise BadDataError(f"{pose_path}: {exc}") from None
    df = cycles_frame(found)
    summary = found.summary()
    meta = provenance(
        command,
        {"input": pose_path, "output": output_path, **asdict(opts)},
        cycles=settings(),
    )
    outputs = [write_table(df, output_path, meta)]
    if opts.summary_path is not None:
        outputs.append(write_table(pd.DataFrame([summary]), opts.summary_path, meta))
    return Report(outputs, summary | {"window_s": found.window_s, "cycles_found": found}, table=df)
