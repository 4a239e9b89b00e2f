"""The CSV (or Parquet) marker-track reader: ``time_s``, ``<marker>_x/_y/_z`` in mm.

The table of docs/formats.md; a ``frame`` column instead of ``time_s`` needs ``--fps``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from ..columns import FRAME, MAX_ABS_MM, MM_PER_M, TIME
from ..errors import BadDataError, UsageError
from ..track import FPS_HINT, MarkerTrack, fps_grid, sampling_rate
from .tables import numeric_column, read_table, time_column

AXES = ("x", "y", "z")

# A marker coordinate column: <marker>_x, _y or _z (either case).
COORD = re.compile(r"^(.+)_([xyzXYZ])$")


def _numeric(df: pd.DataFrame, columns, source: str, limit: float | None = None) -> np.ndarray:
    return np.column_stack([numeric_column(df, c, source=source, limit=limit) for c in columns])


def read_csv_track(path: Path, *, fps: float | None = None) -> MarkerTrack:
    """Read a marker-track table (docs/formats.md: ``time_s``, ``<marker>_x/_y/_z`` in mm).

    Parameters
    ----------
    path : Path
        A .csv (or .parquet) table.
    fps : float, Hz, optional
        Overrides the rate of the time column (and replaces a ``frame`` column).

    Returns
    -------
    MarkerTrack
        Positions in metres, NaN where a marker was not seen.
    """
    source = str(path)
    df = read_table(path)
    markers: dict[str, dict[str, str]] = {}
    for c in df.columns:
        m = COORD.match(str(c))
        if m:
            axes = markers.setdefault(m.group(1), {})
            if m.group(2).lower() in axes:  # CH1_x and CH1_X
                raise BadDataError(
                    f"{source}: marker {m.group(1)!r} has two {m.group(2).lower()} columns "
                    f"({axes[m.group(2).lower()]!r}, {c!r}); which one is meant?"
                )
            axes[m.group(2).lower()] = c
    incomplete = [n for n, axes in markers.items() if set(axes) != set(AXES)]
    if incomplete:
        raise BadDataError(f"{source}: marker {incomplete[0]!r} lacks one of its _x/_y/_z columns")
    if not markers:
        raise BadDataError(f"{source}: no marker columns (<marker>_x, _y, _z) found")
    names = list(markers)
    xyz = _numeric(df, [markers[n][a] for n in names for a in AXES], source, MAX_ABS_MM)
    rate_source = "time column" if fps is None else "--fps"
    if TIME in df.columns:
        time_s = time_column(df, source=source)
        if fps is None:
            rate = sampling_rate(time_s, source=source, hint=FPS_HINT)
        else:  # --fps overrides the time column; only its start is kept
            time_s, rate = fps_grid(time_s[0], len(df), fps, source), fps
    elif FRAME in df.columns:
        if fps is None:
            raise UsageError(f"{source} has a 'frame' column but no 'time_s': give --fps")
        frames = _numeric(df, [FRAME], source)[:, 0]
        time_s = (frames - frames[0]) / fps
        rate = sampling_rate(time_s, source=source)
    else:
        raise BadDataError(f"{source}: missing column 'time_s' (or 'frame' with --fps)")
    xyz = xyz.reshape(len(df), len(names), 3) / MM_PER_M
    meta = {"format": "CSV", "units": "mm"}
    return MarkerTrack(time_s, names, xyz, rate, source, rate_source, meta)
