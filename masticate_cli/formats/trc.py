"""The TRC marker-track reader, as OpenSim, Vicon, Qualisys and Motion Analysis write it.

mm or m; the time axis from the Time column, the header's DataRate or ``--fps``
(``read_trc``). Frames the written times skip are NaN, for the gap rules.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..columns import MM_PER_M
from ..errors import BadDataError
from ..text import read_text
from ..track import FPS_HINT, MarkerTrack, fps_grid, sampling_rate

TRC_UNITS = {"mm": 1.0 / MM_PER_M, "m": 1.0}


def read_trc(path: Path, *, fps: float | None = None) -> MarkerTrack:
    """Read a TRC marker file as OpenSim, Vicon, Qualisys and Motion Analysis write it.

    Five header lines (PathFileType; the keys; their values; Frame#, Time and
    the marker names; X1 Y1 Z1 ...), then one row per frame. Header lines are
    split on any run of whitespace (some writers put double tabs between the
    values); the names on tabs when there are tabs, since a name may hold a
    space. Data rows are tab-separated, where an empty cell is a coordinate not
    seen and a row that stops early has its trailing markers absent; or
    space-separated, where no cell can be empty, so a row with another cell
    count than the header is refused rather than read with shifted columns.

    The rate is the header's DataRate when every written time lies within a
    quarter period of the grid t0 + k / DataRate (exporters round: OpenSim
    writes 60 Hz as 0.017000, steps of 0.016 and 0.017 s); times are then the
    exact grid from the first time as written (negative or late starts are
    kept), and ``meta["time_deviation_s"]`` is the largest deviation. A time
    that skips whole periods marks frames the file does not hold: they are
    NaN (``meta["missing_frames"]``), for the gap rules. Without times, frames
    follow DataRate from t = 0. ``fps`` overrides both.
    """
    source = str(path)
    lines = _trc_lines(path, source)
    header, units, names = _trc_header(lines, source)
    line_no, cells = _trc_rows(lines, 2 + 3 * len(names), source)
    if len(cells) < 2:
        raise BadDataError(f"{source}: need at least 2 frames, the TRC has {len(cells)}")
    data = _trc_numbers(cells, line_no, source)
    grid = _trc_time(data[:, 0], data[:, 1], header, fps, source)
    frames_declared = _header_int(header, "NumFrames", source)
    # NumFrames may count the rows or the frames of the grid (with those not exported).
    if frames_declared is not None and len(grid.time_s) < frames_declared:
        raise BadDataError(
            f"{source}: {len(cells)} data rows but NumFrames is {frames_declared} (truncated file?)"
        )
    stored = data[:, 2:].reshape(len(data), len(names), 3) * TRC_UNITS[units.lower()]
    if grid.rows is None:
        xyz = stored
    else:  # frames the times skip: not seen (NaN), for the gap rules
        xyz = np.full((len(grid.time_s), len(names), 3), np.nan)
        xyz[grid.rows] = stored
    meta = {
        "format": "TRC",
        "units": units,
        "separator": "tab" if "\t" in lines[line_no[0] - 1] else "space",
        "data_rate": header.get("DataRate"),
        "first_frame": float(data[0, 0]) if np.isfinite(data[0, 0]) else None,
        **grid.meta,
    }
    return MarkerTrack(grid.time_s, names, xyz, grid.rate_hz, source, grid.rate_source, meta)


def _trc_lines(path: Path, source: str) -> list[str]:
    """Read a TRC's lines: UTF-8 (with or without BOM), else Latin-1."""
    try:
        text, _ = read_text(path)  # Windows exports: names in a legacy code page
    except OSError as exc:
        raise BadDataError(f"{source}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise BadDataError(f"{source}: not a TRC file (not text: it holds a NUL byte)") from None
    return text.splitlines()


def _trc_header(lines: list[str], source: str) -> tuple[dict, str, list[str]]:
    """Check a TRC's five header lines; return its keys, its units and the marker names."""
    if not lines or not lines[0].startswith("PathFileType"):
        raise BadDataError(f"{source}: not a TRC file (line 1 does not start with PathFileType)")
    if len(lines) < 5:
        raise BadDataError(f"{source}: TRC header incomplete ({len(lines)} of its 5 lines)")
    keys, values = lines[1].split(), lines[2].split()
    if len(keys) != len(values):
        raise BadDataError(
            f"{source}: TRC line 3 has {len(values)} values for the {len(keys)} keys of line 2"
        )
    header = dict(zip(keys, values, strict=True))
    units = header.get("Units")
    if units is None:
        raise BadDataError(f"{source}: TRC header has no Units (mm or m)")
    if units.lower() not in TRC_UNITS:
        raise BadDataError(f"{source}: TRC Units must be mm or m, got {units!r}")
    names = _trc_names(lines[3], source)
    declared = _header_int(header, "NumMarkers", source)
    if declared is not None and declared != len(names):
        raise BadDataError(
            f"{source}: NumMarkers is {declared} but line 4 names {len(names)} markers"
        )
    labels = lines[4].split()
    if labels and len(labels) != 3 * len(names):
        raise BadDataError(
            f"{source}: TRC line 5 has {len(labels)} coordinate labels for {len(names)} "
            f"markers (expected {3 * len(names)})"
        )
    return header, units, names


def _trc_names(line: str, source: str) -> list[str]:
    head = [c.strip() for c in (line.split("\t") if "\t" in line else line.split())]
    if len(head) < 2 or not head[0].lower().startswith("frame") or head[1].lower() != "time":
        raise BadDataError(f"{source}: TRC line 4 must start with Frame# and Time")
    names = [c for c in head[2:] if c]
    if not names:
        raise BadDataError(f"{source}: TRC has no marker names on line 4")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise BadDataError(f"{source}: marker {twice[0]!r} is named twice on TRC line 4")
    return names


def _header_int(header: dict, key: str, source: str) -> int | None:
    if key not in header:
        return None
    try:
        return int(header[key])
    except ValueError:
        raise BadDataError(f"{source}: TRC {key} is not a whole number: {header[key]!r}") from None


def _trc_rows(lines: list[str], width: int, source: str) -> tuple[list[int], list[list[str]]]:
    """Split the data rows into ``width`` cells each (text parsing: one pass over the lines)."""
    body = [(k, line) for k, line in enumerate(lines[5:], start=6) if line.strip()]
    if not body:
        raise BadDataError(f"{source}: TRC has no data rows")
    tabbed = "\t" in body[0][1]
    what = f"Frame#, Time and 3 x {(width - 2) // 3} coordinates"
    rows = []
    for k, line in body:
        row = line.split("\t") if tabbed else line.split()
        if tabbed:
            while len(row) > width and not row[-1].strip():
                row.pop()
            if len(row) > width:
                raise BadDataError(
                    f"{source}: line {k} has {len(row)} cells, more than its header's {width} "
                    f"({what})"
                )
            row += [""] * (width - len(row))
        elif len(row) != width:
            raise BadDataError(
                f"{source}: line {k} has {len(row)} cells, its header {width} ({what}); a "
                "space-separated TRC cannot leave a cell empty, so its columns would shift"
            )
        rows.append(row)
    return [k for k, _ in body], rows


def _trc_numbers(cells: list[list[str]], line_no: list[int], source: str) -> np.ndarray:
    """(rows, width) floats; empty cells NaN; any other non-number is refused."""
    width = len(cells[0])
    try:  # pandas' C parser on the normalised rows; the slow path finds a bad cell
        values = pd.read_csv(
            io.StringIO("\n".join("\t".join(row) for row in cells)),
            sep="\t",
            header=None,
            names=range(width),
            dtype=float,
            keep_default_na=False,
            na_values=["", "nan", "NaN"],
            quoting=csv.QUOTE_NONE,
            skip_blank_lines=False,
            engine="c",
        ).to_numpy()
        if values.shape == (len(cells), width):
            return values
    except (ValueError, pd.errors.ParserError):
        pass
    text = pd.Series(np.asarray(cells, dtype=object).ravel()).str.strip()
    empty = text == ""
    values = pd.to_numeric(text.mask(empty), errors="coerce").astype(float)
    bad = values.isna() & ~empty & (text.str.lower() != "nan")
    if bad.any():
        k = int(np.flatnonzero(bad.to_numpy())[0])
        row, col = divmod(k, len(cells[0]))
        raise BadDataError(
            f"{source}: line {line_no[row]} cell {col + 1} is not a number: {text.iloc[k]!r}"
        )
    return values.to_numpy().reshape(len(cells), len(cells[0]))


def _positive(text: str | None) -> float | None:
    """Parse a header rate as a positive finite float, or None."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) and value > 0 else None


def _frame_time(frame: np.ndarray, rate_hz: float) -> np.ndarray:
    """Time the frames from t = 0: by Frame# when it counts up, else by row."""
    if np.isfinite(frame).all() and np.all(np.diff(frame) > 0):
        return (frame - frame[0]) / rate_hz
    return np.arange(len(frame)) / rate_hz


# A written time within this fraction of a period of the DataRate grid is that grid's
# frame: exporters round times (60 Hz written as 0.017000), never by a quarter period.
GRID_TOLERANCE = 0.25
# Frames a TRC's times may skip, as a multiple of the rows it stores: beyond it the
# times are not a recording with dropouts but a wrong DataRate (or a wrong Time column).
MAX_GRID_EXPANSION = 4


@dataclass
class TrcTime:
    """The time axis a TRC's rows lie on (``read_trc``).

    Attributes
    ----------
    time_s : (F,) float, seconds -- every frame of the grid, F >= the rows stored
    rate_hz : float, Hz
    rate_source : str -- "DataRate", "time column" or "--fps"
    rows : (R,) int or None -- the grid frame of each stored row (None: row k is frame k)
    meta : dict -- what the provenance records (largest deviation, missing frames)
    """

    time_s: np.ndarray
    rate_hz: float
    rate_source: str
    rows: np.ndarray | None = None
    meta: dict = field(default_factory=dict)


def _trc_time(frame, time_s, header, fps, source) -> TrcTime:
    """Return the time axis of a TRC: see ``read_trc``."""
    data_rate = _positive(header.get("DataRate"))
    seen = np.isfinite(time_s)
    if fps is not None:
        if seen.any():
            return TrcTime(fps_grid(time_s[0], len(time_s), fps, source), fps, "--fps")
        time = _frame_time(frame, fps)
        return TrcTime(time, sampling_rate(time, source=source), "--fps")
    if not seen.any():
        if data_rate is None:
            given = header.get("DataRate")
            what = "no DataRate" if given is None else f"DataRate {given!r} is not positive"
            raise BadDataError(f"{source}: no Time values and {what}; give --fps")
        time = _frame_time(frame, data_rate)
        sampling_rate(time, source=source)  # Frame# with holes: not uniform
        return TrcTime(time, data_rate, "DataRate")
    if not seen.all():
        raise BadDataError(f"{source}: the Time column has empty cells (row {np.argmin(seen)})")
    if data_rate is None:
        return TrcTime(time_s, sampling_rate(time_s, source=source, hint=FPS_HINT), "time column")
    return _data_rate_grid(time_s, data_rate, header["DataRate"], source)


def _data_rate_grid(time_s: np.ndarray, rate_hz: float, written: str, source: str) -> TrcTime:
    """Put written times on the DataRate grid t0 + k / rate, or refuse them.

    Every time must lie within ``GRID_TOLERANCE`` of a period of a grid frame, on
    frames that count up; a step of several periods is frames the exporter did
    not write (missing, NaN), which the gap rules then fill or flag.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        k = np.rint((time_s - time_s[0]) * rate_hz)
        deviation = np.abs(time_s - (time_s[0] + k / rate_hz))
    steps = np.diff(k)
    if not (np.all(deviation <= GRID_TOLERANCE / rate_hz) and np.all(steps >= 1)):
        dt = np.diff(time_s)
        found = f"{1 / np.median(dt):.6g} Hz" if np.median(dt) > 0 else "not increasing"
        raise BadDataError(
            f"{source}: DataRate {written} Hz disagrees with the Time column ({found}); "
            "give --fps to choose the rate"
        )
    frames = int(k[-1]) + 1
    if frames > MAX_GRID_EXPANSION * len(time_s):
        raise BadDataError(
            f"{source}: its times skip {frames - len(time_s)} of {frames} frames of the "
            f"DataRate {written} Hz grid; is DataRate right? give --fps to choose the rate"
        )
    meta = {"time_deviation_s": float(deviation.max()), "missing_frames": frames - len(time_s)}
    rows = k.astype(int) if frames > len(time_s) else None
    return TrcTime(time_s[0] + np.arange(frames) / rate_hz, rate_hz, "DataRate", rows, meta)
