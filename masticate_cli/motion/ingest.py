"""Markers in, incisor-point pose out: the first stage of the pipeline.

1. Read a marker track: the CSV of docs/formats.md, a TRC as OpenSim, Vicon or
   Qualisys write it, or a C3D (``c3d.py``); mm or m. ``--fps`` overrides the
   file's rate. Marker-set names are matched to the labels in full
   (``Subject:Marker``) or by the part after the colon when that is unique.
2. Rebuild a hidden marker from its cluster's rest shape while 3 or more of the
   cluster's markers are seen (a rigid fit of the seen ones), so every frame's fit
   uses the same markers and a dropout does not step the pose. Then fill the
   remaining short gaps (up to ``max_gap_s``, cubic spline, flagged); longer gaps
   stay missing and their frames invalid, never invented.
3. Zero-lag Butterworth low-pass (scipy ``butter(..., output="sos")`` +
   ``sosfiltfilt``) on each contiguous run of each coordinate. The design
   frequency is corrected (Winter) so the -3 dB point of the double pass is the
   cutoff asked for: with n the order of one pass,
   tan(pi f_design / fs) = tan(pi f_c / fs) / (sqrt(2) - 1)^(1 / (2 n)).
4. Per frame, a least-squares rigid fit (Soderkvist & Wedin; SVD of the
   weighted cross-covariance) of each cluster to its rest-window shape, batched
   over frames, with missing markers weighted 0. Skull fit removes head motion.
5. The mandible pose in {S}, as the IP pose (P, gamma, beta, alpha).
"""

from __future__ import annotations

import csv
import difflib
import io
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.signal import butter, sosfiltfilt

from ..columns import FRAME, MAX_ABS_MM, MM_PER_M, POSE_COLUMNS, TIME, VALID, pose_from_si
from ..errors import BadDataError, UsageError
from ..formats.c3d_track import read_c3d
from ..formats.tables import numeric_column, read_table, table_columns, time_column
from ..formats.text import read_text
from ..kinematics.rotation import matrix_to_euler
from ..options import IngestOptions, check_fps
from ..resources import default_markerset_path
from ..track import MarkerTrack, PoseTable, fps_grid, runs, sampling_rate

DEFAULT_CUTOFF_HZ = IngestOptions.cutoff_hz
DEFAULT_FILTER_ORDER = IngestOptions.filter_order  # per pass; zero-lag: twice this
DEFAULT_MAX_GAP_S = IngestOptions.max_gap_s
# Butterworth designs below this fraction of the frame rate are numerically singular
# (measured: order 4 fails near 1e-10, order 1 near 1e-20); 1e-6 keeps a margin.
MIN_CUTOFF_RATIO = 1e-6
MIN_CLUSTER = 3
# Each end of a filtered run is extended by a quadratic fitted over EDGE_FIT x the
# filter's padding and carried EDGE_PAD x it out (both 0.12 s at 7 Hz and 250 Hz):
# see ``_filtfilt_run``. Longer fits cannot follow chewing (2 mm at the end of the
# bundled track with 6 x); shorter extensions leave the transient in the run.
EDGE_FIT = 2
EDGE_PAD = 2
# Degenerate clusters (checked at the rest pose, and per frame on the markers seen):
# two markers closer than DISTINCT_MM are one marker (a marker ball is >= 4 mm wide);
# a cluster whose centred rest shape (M, 3) has a second singular value below
# MIN_SPREAD_MM is (nearly) collinear, and its rotation about that line is undefined.
DISTINCT_MM = 1.0
MIN_SPREAD_MM = 2.0
# Rigid-fit plausibility. Skin markers on a good cluster fit their rest shape to well
# under 1 mm (soft-tissue motion, camera noise of 0.1-0.5 mm); above WARN_RMS_MM a
# marker is slipping, swapped or mislabelled, and the frames are named. A fit whose
# residual exceeds the cluster's own size (RMS distance of its markers from their
# centroid at rest) explains nothing: those frames are invalid, and a recording where
# most frames are so is refused (the markers are not one rigid body).
WARN_RMS_MM = 2.0
MARKERSET_KEYS = ("skull", "mandible", "rest_s", "incisor_mm", "skull_axes")
AXES = ("x", "y", "z")
_COORD = re.compile(r"^(.+)_([xyzXYZ])$")
# Every command that reads a recording has --fps: the hint for times without one rate.
FPS_HINT = "give --fps to lay the frames on a uniform grid"


@dataclass
class MarkerSet:
    """Which markers are which, and the frame they define (a marker-set TOML, read).

    Attributes
    ----------
    skull, mandible : list of str
        The labels of each cluster (``skull`` may be empty: head fixed).
    rest_s : (float, float), seconds
        The rest window: the clusters' reference shapes are their means over it.
    incisor : (3,) float, metres
        The incisor point in the lab frame at rest.
    axes : (3, 3) float
        Rows are the skull axes x, y, z in lab coordinates.
    source : str
        The file, for messages.
    """

    skull: list[str]
    mandible: list[str]
    rest_s: tuple[float, float]
    incisor: np.ndarray  # (3,) metres, lab frame
    axes: np.ndarray  # (3, 3): rows are the skull axes x, y, z in lab coordinates
    source: str


# ------------------------------------------------------------------ reading


def looks_like_marker_track(path: Path) -> bool:
    """Tell a marker track: a .trc or .c3d, or a CSV with <marker>_x/_y/_z and no pose columns."""
    if path.suffix.lower() in (".trc", ".c3d"):
        return True
    if path.suffix.lower() != ".csv" or not path.is_file():
        return False
    try:
        header = table_columns(path)  # skips leading '#' lines (older CSVs' provenance)
    except BadDataError:
        return False
    return not set(POSE_COLUMNS) & set(header) and any(_COORD.match(c) for c in header)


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
        m = _COORD.match(str(c))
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


def read_track(path: str | Path, *, fps: float | None = None) -> MarkerTrack:
    """Read a marker track by its extension: ``.trc``, ``.c3d``, else a CSV/Parquet table.

    Parameters
    ----------
    path : the file
    fps : Hz, or None; when given it overrides the file's own rate (time column,
        TRC DataRate, C3D POINT:RATE) and the track's ``rate_source`` says "--fps"

    Returns
    -------
    MarkerTrack, with ``rate_source`` and the reader's findings in ``meta``
    (format, units, and for C3D the first frame number and the analog channels ignored).
    """
    check_fps(fps)
    path = Path(path)
    if not path.is_file():
        raise BadDataError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".trc":
        return read_trc(path, fps=fps)
    if suffix == ".c3d":
        return read_c3d(path, fps=fps)
    return read_csv_track(path, fps=fps)


def label_text(label: str) -> str:
    """Write a marker label for a message: quoted when a space or comma would hide it."""
    return (
        repr(label)
        if (not label or label != label.strip() or any(c in label for c in " ,\t"))
        else label
    )


def resolve_markers(
    labels: list[str], wanted: list[str], *, source: str, markerset: str
) -> dict[str, int]:
    """Find the column of each marker-set name among a track's labels.

    A name matches a label in full, or the part of a label after its last
    colon (Vicon and C3D write ``Subject:Marker``) when exactly one label has
    it. A name not found is refused with the closest labels (difflib); two
    names that land on the same label are refused too.
    """
    full: dict[str, list[int]] = {}
    short: dict[str, list[int]] = {}
    for k, label in enumerate(labels):
        full.setdefault(label, []).append(k)
        short.setdefault(label.rsplit(":", 1)[-1], []).append(k)
    index: dict[str, int] = {}
    taken: dict[int, str] = {}
    for name in wanted:
        hits = full.get(name) or short.get(name) or []
        if len(hits) > 1 and name in full:
            raise BadDataError(
                f"{source}: label {name!r} of marker set {markerset} appears "
                f"{len(hits)} times in the file: ambiguous"
            )
        if len(hits) > 1:
            raise BadDataError(
                f"{source}: marker {name!r} of marker set {markerset} matches "
                f"{', '.join(label_text(labels[k]) for k in hits)}; name it in full"
            )
        if not hits:
            close = difflib.get_close_matches(name, labels, n=3, cutoff=0.5)
            close += [
                labels[short[s][0]]
                for s in difflib.get_close_matches(name, list(short), n=3, cutoff=0.5)
                if len(short[s]) == 1 and labels[short[s][0]] not in close
            ]
            hint = (
                f"closest labels: {', '.join(map(label_text, close[:3]))}"
                if close
                else f"it has {', '.join(map(label_text, labels[:8]))}"
                + (", ..." if len(labels) > 8 else "")
            )
            raise BadDataError(
                f"{source}: marker {name!r} of marker set {markerset} is not in the track; {hint}"
            )
        k = hits[0]
        if k in taken and taken[k] != name:
            raise BadDataError(
                f"{source}: marker set {markerset} names label {labels[k]!r} twice "
                f"({taken[k]!r} and {name!r})"
            )
        index[name], taken[k] = k, name
    return index


def read_markerset(path: str | Path | None = None) -> MarkerSet:
    """Read a marker set (TOML, docs/formats.md); None gives the bundled sample tracks' set.

    Every key is checked (type, shape, finiteness); an unknown key is refused,
    since a typo (``skul =``) would otherwise silently mean head-fixed data.
    """
    path = Path(path) if path is not None else default_markerset_path()
    source = str(path)
    doc = _markerset_document(path, source)
    skull = _marker_names(doc, "skull", source, required=False)
    mandible = _marker_names(doc, "mandible", source, required=True)
    if len(mandible) < MIN_CLUSTER or (skull and len(skull) < MIN_CLUSTER):
        raise BadDataError(
            f"marker set {source}: each cluster needs at least {MIN_CLUSTER} markers "
            f"(skull {len(skull)}, mandible {len(mandible)})"
        )
    both = [n for n in mandible if n in skull]
    if both:
        raise _markerset_error(
            source, "skull/mandible", f"share marker {both[0]!r}: a marker belongs to one body"
        )
    rest = _marker_numbers(doc, "rest_s", (2,), None, source)
    if not rest[0] < rest[1]:
        raise _markerset_error(
            source,
            "rest_s",
            f"must be [start, end] seconds with start < end, got {doc['rest_s']!r}",
        )
    incisor = _marker_numbers(doc, "incisor_mm", (3,), [0.0, 0.0, 0.0], source)
    if np.abs(incisor).max() > MAX_ABS_MM:
        raise _markerset_error(
            source,
            "incisor_mm",
            f"is beyond the plausible +-{MAX_ABS_MM:g} mm: {doc['incisor_mm']!r}",
        )
    axes = _skull_axes(doc, source)
    return MarkerSet(
        skull,
        mandible,
        (float(rest[0]), float(rest[1])),
        incisor / MM_PER_M,
        axes,
        source,
    )


def _markerset_error(source: str, key: str, message: str) -> BadDataError:
    """Build the error for a bad marker-set key."""
    return BadDataError(f"marker set {source}: {key} {message}")


def _markerset_document(path: Path, source: str) -> dict:
    """Read a marker-set TOML; refuse an unknown key."""
    try:
        doc = tomllib.loads(read_text(path)[0])  # UTF-8, else Latin-1 ("# Müller")
    except OSError as exc:
        raise BadDataError(f"marker set {source}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise BadDataError(f"marker set {source}: not a text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise BadDataError(f"marker set {source}: not valid TOML ({exc})") from None
    unknown = [k for k in doc if k not in MARKERSET_KEYS]
    if unknown:
        raise _markerset_error(
            source,
            repr(unknown[0]),
            f"is not a marker-set key (known: {', '.join(MARKERSET_KEYS)})",
        )
    return doc


def _marker_names(doc: dict, key: str, source: str, *, required: bool) -> list[str]:
    """Read a cluster's list of marker names: non-empty strings, each once."""
    if key not in doc and required:
        raise _markerset_error(source, key, "is missing (a list of marker names)")
    v = doc.get(key, [])
    if not isinstance(v, list) or not all(isinstance(s, str) and s.strip() for s in v):
        raise _markerset_error(source, key, f"must be a list of marker names, got {_short(v)}")
    twice = [n for k, n in enumerate(v) if n in v[:k]]
    if twice:
        raise _markerset_error(source, key, f"lists marker {twice[0]!r} more than once")
    return v


def _marker_numbers(doc: dict, key: str, shape: tuple, default, source: str) -> np.ndarray:
    """Read a key holding finite numbers of ``shape`` (``default`` when absent)."""
    v = doc.get(key, default)
    if v is None:
        raise _markerset_error(source, key, "is missing")
    if not _is_array(v, shape):
        raise _markerset_error(
            source, key, f"must be {' x '.join(map(str, shape))} numbers, got {_short(v)}"
        )
    arr = np.asarray(v, dtype=float)
    if not np.isfinite(arr).all():
        raise _markerset_error(source, key, f"must be finite numbers, got {_short(v)}")
    return arr


def _skull_axes(doc: dict, source: str) -> np.ndarray:
    """Read ``skull_axes`` (3, 3): orthonormal, right-handed rows (identity by default)."""
    axes = _marker_numbers(doc, "skull_axes", (3, 3), np.eye(3).tolist(), source)
    # Entries of an orthonormal matrix are within [-1, 1]; checked first, so the
    # product below cannot overflow.
    if np.abs(axes).max() > 1 + 1e-6 or not np.allclose(axes @ axes.T, np.eye(3), atol=1e-6):
        raise _markerset_error(
            source, "skull_axes", "must be 3 orthonormal rows (x, y, z of the skull in the lab)"
        )
    if np.linalg.det(axes) < 0:
        raise _markerset_error(
            source, "skull_axes", "is left-handed (det -1); the skull frame must be right-handed"
        )
    return axes


def _short(value, width: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def _is_array(value, shape) -> bool:
    """Tell whether a TOML value is a nested list of numbers (not booleans) of ``shape``."""
    if not shape:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return (
        isinstance(value, list)
        and len(value) == shape[0]
        and all(_is_array(v, shape[1:]) for v in value)
    )


# ------------------------------------------------------------------ signal


def fill_short_gaps(xyz: np.ndarray, time_s: np.ndarray, max_gap_frames: int):
    """Fill NaN runs up to ``max_gap_frames`` long, per marker.

    A cubic is fitted by least squares to the seen samples on both sides of the
    gap (as many as the gap is long, at least 10 a side), so the fill follows
    the motion without threading the measurement noise. Runs at the ends of the
    recording and longer runs stay NaN. Loops over gaps, not frames.

    Parameters
    ----------
    xyz : (T, M, 3) float, metres
        NaN where a marker was not seen.
    time_s : (T,) float, seconds
    max_gap_frames : int
        The longest run filled, in frames.

    Returns
    -------
    filled_xyz : (T, M, 3) float, metres
    filled : (T, M) bool
        The samples that were filled.
    """
    out = xyz.copy()
    filled = np.zeros(xyz.shape[:2], dtype=bool)
    for m in range(xyz.shape[1]):
        seen = np.isfinite(xyz[:, m]).all(1)
        for a, b in runs(~seen):
            if b - a > max_gap_frames or a == 0 or b == len(seen):
                continue
            n = max(10, b - a)
            ctx = np.r_[max(a - n, 0) : a, b : min(b + n, len(seen))]
            ctx = ctx[seen[ctx]]
            if ctx.size < 8:
                continue
            t0 = time_s[a]
            coef = np.polynomial.polynomial.polyfit(time_s[ctx] - t0, xyz[ctx, m], 3)
            out[a:b, m] = np.polynomial.polynomial.polyval(time_s[a:b] - t0, coef).T
            filled[a:b, m] = True
    return out, filled


def butter_design(cutoff_hz: float, rate_hz: float, order: int) -> dict:
    """Design the zero-lag low-pass, with Winter's correction for the double pass.

    Parameters
    ----------
    cutoff_hz : float, Hz
        The -3 dB point wanted of the double (forward-backward) pass.
    rate_hz : float, Hz
        The frame rate.
    order : int
        Butterworth order of one pass.

    Returns
    -------
    dict
        ``design_hz`` (the corrected design frequency, Hz) and the settings the
        provenance records.

    Raises
    ------
    UsageError
        A cutoff outside (0, Nyquist), below ``MIN_CUTOFF_RATIO`` of the rate,
        or whose correction reaches Nyquist.
    """
    nyquist = rate_hz / 2
    if not 0 < cutoff_hz < nyquist:
        raise UsageError(
            f"cutoff_hz must be in (0, {nyquist:g}) at {rate_hz:g} fps, got {cutoff_hz}",
            param="cutoff_hz",
        )
    if cutoff_hz < MIN_CUTOFF_RATIO * rate_hz:  # below this the design is singular
        raise UsageError(
            f"cutoff_hz {cutoff_hz:g} is too low at {rate_hz:g} fps "
            f"(at least {MIN_CUTOFF_RATIO:g} x the frame rate)",
            param="cutoff_hz",
        )
    correction = (np.sqrt(2.0) - 1.0) ** (1.0 / (2 * order))
    warped = np.tan(np.pi * cutoff_hz / rate_hz) / correction
    design_hz = float(np.arctan(warped) * rate_hz / np.pi)
    if design_hz >= nyquist:
        raise UsageError(
            f"cutoff_hz {cutoff_hz} is too close to Nyquist for a corrected design",
            param="cutoff_hz",
        )
    return {
        "type": "butterworth low-pass, zero-lag (sosfiltfilt)",
        "order_per_pass": order,
        "effective_order": 2 * order,
        "cutoff_hz": cutoff_hz,
        "design_hz": design_hz,
        "correction": "Winter: -3 dB of the double pass at cutoff_hz",
    }


def lowpass(
    values: np.ndarray,
    rate_hz: float,
    *,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    order: int = DEFAULT_FILTER_ORDER,
):
    """Zero-lag low-pass along axis 0, each contiguous finite run separately.

    Parameters
    ----------
    values : (T, ...) float; NaN marks missing samples (left NaN)

    Returns
    -------
    filtered : same shape; runs too short to filter (below sosfiltfilt's padding) are NaN
    design : dict -- the settings actually used
    """
    design = butter_design(cutoff_hz, rate_hz, order)
    sos = butter(order, design["design_hz"], btype="low", fs=rate_hz, output="sos")
    flat = values.reshape(values.shape[0], -1)
    out = np.full_like(flat, np.nan)
    padlen = filter_padlen(sos)
    if flat.shape[0] <= padlen:
        raise BadDataError(
            f"{flat.shape[0]} frames are too few for the zero-lag low-pass: order {order} "
            f"needs more than {padlen}; use --no-filter for such a short track"
        )
    finite = np.isfinite(flat)
    if finite.all():
        return _filtfilt_run(sos, flat, padlen).reshape(values.shape), design
    # Columns sharing a pattern of gaps are filtered together.
    patterns: dict[bytes, list[int]] = {}
    for j in range(flat.shape[1]):
        patterns.setdefault(finite[:, j].tobytes(), []).append(j)
    for cols in patterns.values():
        for a, b in runs(finite[:, cols[0]]):
            if b - a > padlen:
                out[a:b, cols] = _filtfilt_run(sos, flat[a:b, cols], padlen)
    return out.reshape(values.shape), design


def _filtfilt_run(sos: np.ndarray, x: np.ndarray, padlen: int) -> np.ndarray:
    """``sosfiltfilt`` of one run (T, K), its ends extended by a least-squares quadratic.

    sosfiltfilt's own odd extension reflects the end sample, noise and all, so
    the last 0.06 s before a gap carried up to 0.51 mm and 0.44 deg of edge
    transient on the bundled track (0.32 mm and 0.25 deg with this extension). A
    quadratic fitted over the last EDGE_FIT x padlen samples (of each end) and
    carried EDGE_PAD x padlen samples out moves the transient outside the run.

    Parameters
    ----------
    sos : (S, 6) float -- the filter
    x : (T, K) float -- one run, every sample finite, T > padlen
    padlen : int -- sosfiltfilt's default padding (``filter_padlen``)

    Returns
    -------
    (T, K) float -- the run, filtered forward and backward
    """
    n = len(x)
    fit = min(n, EDGE_FIT * padlen)
    ext = EDGE_PAD * padlen
    k = np.arange(fit, dtype=float)
    head = np.polynomial.polynomial.polyfit(k, x[:fit], 2)
    tail = np.polynomial.polynomial.polyfit(k, x[n - fit :], 2)
    before = np.polynomial.polynomial.polyval(np.arange(-ext, 0, dtype=float), head).T
    after = np.polynomial.polynomial.polyval(np.arange(fit, fit + ext, dtype=float), tail).T
    y = sosfiltfilt(sos, np.concatenate([before, x, after]), axis=0)
    return y[ext : ext + n]


def filter_padlen(sos: np.ndarray) -> int:
    """Return ``sosfiltfilt``'s default edge padding (samples): a run must be longer."""
    return int(3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum())))


# ------------------------------------------------------------------ rigid fit


def rigid_fit(reference: np.ndarray, points: np.ndarray, *, min_spread: float = 0.0):
    """Least-squares rotation and translation with points ~ R reference + t, per frame.

    Soderkvist & Wedin (1993): SVD of the weighted cross-covariance of the centred
    clusters, with a sign fix so det R = +1. Missing markers (NaN) get weight 0.

    Parameters
    ----------
    reference : (M, 3) float -- the cluster's reference shape
    points : (T, M, 3) float -- the cluster per frame, NaN where unseen
    min_spread : float, unit of ``reference`` -- a frame whose seen markers have a
        centred reference shape with second singular value <= this (collinear or
        coincident markers: the rotation is undefined) gets NaN

    Returns
    -------
    R : (T, 3, 3); t : (T, 3); rms : (T,) fit residual; n_seen : (T,) int.
    Frames with fewer than 3 markers seen, degenerate ones (``min_spread``) and
    frames whose sums or residual overflow get NaN; LAPACK only ever sees finite
    matrices.
    """
    reference = np.asarray(reference, dtype=float)
    points = np.asarray(points, dtype=float)
    T = points.shape[0]
    ref_ok = np.isfinite(reference).all(-1)
    w = (np.isfinite(points).all(-1) & ref_ok).astype(float)
    n_seen = w.sum(1).astype(int)
    wsum = np.where(n_seen > 0, w.sum(1), 1.0)
    ref = np.where(ref_ok[:, None], reference, 0.0)
    P = np.where(w[..., None] > 0, points, 0.0)
    R = np.full((T, 3, 3), np.nan)
    t = np.full((T, 3), np.nan)
    rms = np.full(T, np.nan)
    with np.errstate(over="ignore", invalid="ignore"):  # huge points: caught as non-finite H
        ref_c = np.einsum("tm,mi->ti", w, ref) / wsum[:, None]
        pts_c = np.einsum("tm,tmi->ti", w, P) / wsum[:, None]
        A = ref[None] - ref_c[:, None]
        B = P - pts_c[:, None]
        H = np.einsum("tm,tmi,tmj->tij", w, A, B)
    ok = (n_seen >= MIN_CLUSTER) & np.isfinite(H).all((1, 2)) & np.isfinite(pts_c).all(1)
    # Second singular value of the seen, centred reference markers: 0 when collinear.
    cov = np.einsum("tm,tmi,tmj->tij", w, A, A)
    spread = np.zeros(T)
    spread[ok] = np.sqrt(np.clip(np.linalg.eigvalsh(cov[ok])[:, 1], 0.0, None))
    ok &= spread > min_spread
    if not ok.any():
        return R, t, rms, n_seen
    U, _, Vt = np.linalg.svd(H[ok])
    d = np.sign(np.linalg.det(np.einsum("tji,tkj->tik", Vt, U)))
    D = np.zeros_like(U)
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = np.where(d == 0, 1.0, d)
    R[ok] = np.einsum("tji,tjk,tlk->til", Vt, D, U)
    t[ok] = pts_c[ok] - np.einsum("tij,tj->ti", R[ok], ref_c[ok])
    fitted = np.einsum("tij,mj->tmi", R[ok], ref) + t[ok][:, None]
    with np.errstate(over="ignore"):
        err2 = np.where(w[ok] > 0, np.sum((fitted - P[ok]) ** 2, axis=-1), 0.0)
    rms[ok] = np.sqrt(err2.sum(1) / wsum[ok])
    lost = ~np.isfinite(rms)  # a residual that overflows: the frame is not a fit
    R[lost], t[lost], rms[lost] = np.nan, np.nan, np.nan
    return R, t, rms, n_seen


# ------------------------------------------------------------------ the stage


def check_ingest_options(*, max_gap_s: float, order: int, cutoff_hz: float, filter: bool) -> None:
    """Check the ingest options' ranges before any file is read."""
    if not (np.isfinite(max_gap_s) and max_gap_s >= 0):
        raise UsageError(
            f"max_gap_s must be a finite number >= 0 s, got {max_gap_s}", param="max_gap_s"
        )
    if order < 1 or order > 10:
        raise UsageError(f"filter_order must be in 1..10, got {order}", param="filter_order")
    if filter and not (np.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise UsageError(f"cutoff_hz must be a positive number, got {cutoff_hz}", param="cutoff_hz")


def check_marker_values(track: MarkerTrack) -> None:
    """Refuse infinite or implausible coordinates (beyond +-MAX_ABS_MM) from any reader.

    NaN means "not seen" and passes; 1e300 or inf is bad data, named by marker and row.
    """
    with np.errstate(invalid="ignore"):
        bad = ~(np.abs(track.xyz) <= MAX_ABS_MM / MM_PER_M) & ~np.isnan(track.xyz)
    if bad.any():
        row, m, a = np.argwhere(bad)[0]
        raise BadDataError(
            f"{track.source}: marker {track.names[m]!r} row {row} has {AXES[a]} = "
            f"{track.xyz[row, m, a] * MM_PER_M:g} mm, beyond the plausible +-{MAX_ABS_MM:g} mm"
        )


def check_cluster_shape(ref_mm: np.ndarray, names: list[str], *, source: str) -> None:
    """Refuse a cluster whose rest shape cannot define a rigid body.

    ref_mm : (M, 3) float, mm -- the rest-window mean position of each marker.
    Two markers closer than DISTINCT_MM are refused as coincident; a cluster whose
    centred shape has a second singular value below MIN_SPREAD_MM as collinear.
    """
    gap = np.linalg.norm(ref_mm[:, None] - ref_mm[None], axis=-1)
    i, j = np.triu_indices(len(names), 1)
    close = np.flatnonzero(gap[i, j] < DISTINCT_MM)
    if close.size:
        a, b = i[close[0]], j[close[0]]
        raise BadDataError(
            f"{source}: markers {names[a]!r} and {names[b]!r} coincide at the rest pose "
            f"({gap[a, b]:.3g} mm apart, less than {DISTINCT_MM:g} mm)"
        )
    spread = np.linalg.svd(ref_mm - ref_mm.mean(0), compute_uv=False)[1]
    if spread < MIN_SPREAD_MM:
        raise BadDataError(
            f"{source}: markers {', '.join(names)} are collinear at the rest pose "
            f"(second singular value of the centred cluster {spread:.3g} mm, "
            f"less than {MIN_SPREAD_MM:g} mm): their rotation is undefined"
        )


def cluster_reference(rest_points: np.ndarray, names: list[str], *, source: str) -> np.ndarray:
    """Return a cluster's reference shape: its markers' mean over the rest window.

    Parameters
    ----------
    rest_points : (T_rest, M, 3) float, metres -- the cluster in the rest frames, NaN unseen
    names : list of str -- the M marker names, for messages
    source : str -- the track, for messages

    Returns
    -------
    (M, 3) float, metres -- refused (BadDataError) when a marker is unseen at rest or
    the shape cannot define a rigid body (``check_cluster_shape``)
    """
    ref = rest_mean(rest_points)
    if not np.isfinite(ref).all():
        lost = [n for n, ok in zip(names, np.isfinite(ref).all(1), strict=True) if not ok]
        raise BadDataError(f"{source}: marker {lost[0]!r} is not seen in the rest window")
    check_cluster_shape(ref * MM_PER_M, names, source=source)
    return ref


def rebuild_hidden(points: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rebuild hidden markers of a cluster from its rest shape, where 3 or more are seen.

    In each such frame the seen markers are fitted to the reference shape
    (``rigid_fit``) and a hidden marker is put where that fit carries its
    reference position. The fit then uses the same markers in every frame, so a
    dropout changes the noise a little instead of stepping the pose.

    Parameters
    ----------
    points : (T, M, 3) float, metres -- the cluster per frame, NaN where unseen
    reference : (M, 3) float, metres -- its rest shape

    Returns
    -------
    points : (T, M, 3) float, metres -- a copy with the rebuilt markers filled in
    rebuilt : (T, M) bool -- the samples rebuilt
    """
    seen = np.isfinite(points).all(-1)
    hidden = ~seen & (seen.sum(1) >= MIN_CLUSTER)[:, None]
    out = points.copy()
    rows = np.flatnonzero(hidden.any(1))
    if rows.size == 0:
        return out, hidden
    R, t, _, _ = rigid_fit(reference, points[rows], min_spread=MIN_SPREAD_MM / MM_PER_M)
    model = np.einsum("tij,mj->tmi", R, reference) + t[:, None]
    out[rows] = np.where(hidden[rows][..., None], model, points[rows])
    return out, hidden & np.isfinite(out).all(-1)


def check_fit_rms(
    body: str, rms: np.ndarray, reference: np.ndarray, time_s: np.ndarray, *, source: str
) -> tuple[list[str], np.ndarray]:
    """Judge a cluster's rigid-fit residuals: warn above WARN_RMS_MM, refuse the absurd.

    Parameters
    ----------
    body : str -- "mandible" or "skull", for messages
    rms : (T,) float, metres -- the fit residual per frame (NaN where no fit)
    reference : (M, 3) float, metres -- the cluster's rest shape (its size is the RMS
        distance of its markers from their centroid)
    time_s : (T,) float, seconds

    Returns
    -------
    warnings : list of str -- one line when frames exceed WARN_RMS_MM
    absurd : (T,) bool -- frames whose residual exceeds the cluster's size (invalid)

    Raises
    ------
    BadDataError
        When most fitted frames are absurd: the markers are not one rigid body.
    """
    size_mm = float(np.sqrt(np.mean(np.sum((reference - reference.mean(0)) ** 2, -1)))) * MM_PER_M
    rms_mm = np.where(np.isfinite(rms), rms, 0.0) * MM_PER_M
    fitted = int(np.isfinite(rms).sum())
    absurd = rms_mm > size_mm
    if fitted and absurd.sum() > fitted / 2:
        raise BadDataError(
            f"{source}: the {body} markers do not move as one rigid body: fit residual "
            f"{np.median(rms_mm[np.isfinite(rms)]):.3g} mm (median) exceeds the cluster's own size "
            f"{size_mm:.3g} mm in {int(absurd.sum())} of {fitted} frames; check the marker set"
        )
    high = rms_mm > WARN_RMS_MM
    if not high.any():
        return [], absurd
    k = np.flatnonzero(high)
    line = (
        f"{body} rigid fit residual above {WARN_RMS_MM:g} mm in {k.size} frame(s) "
        f"(max {rms_mm.max():.3g} mm at t = {time_s[np.argmax(rms_mm)]:.3f} s, first "
        f"t = {time_s[k[0]]:.3f} s): a marker slipping or swapped, or head and jaw "
        "markers in one cluster?"
    )
    if absurd.any():
        line += (
            f"; {int(absurd.sum())} frame(s) beyond the cluster's size {size_mm:.3g} mm are invalid"
        )
    return [line], absurd


def rest_mean(values: np.ndarray) -> np.ndarray:
    """Mean over axis 0 of the seen (finite) samples; NaN where none was seen.

    np.nanmean would say "Mean of empty slice" on the terminal for a marker
    never seen at rest; here that marker is NaN, and the caller names it.
    """
    seen = np.isfinite(values)
    n = seen.sum(axis=0)
    total = np.where(seen, values, 0.0).sum(axis=0)
    return np.where(n > 0, total / np.maximum(n, 1), np.nan)


@dataclass
class IngestResult:
    """What ingest produces: the poses, their table, and how they were made.

    Attributes
    ----------
    poses : PoseTable
        The IP poses (T, 6) in m/rad.
    table : DataFrame
        The pose table of docs/formats.md (mm, deg, valid, fit diagnostics).
    settings : dict
        What the provenance records: filter design, gap filling, marker set.
    summary : dict
        Counts for the report: frames, valid frames, filled samples, fit residuals.
    markers : MarkerTrack, optional
        The track after gap filling and low-pass (xyz (T, M, 3) metres).
    warnings : list of str
        One line each: rigid fits beyond the plausible residual, naming the cluster.
    """

    poses: PoseTable
    table: pd.DataFrame
    settings: dict
    summary: dict
    markers: MarkerTrack | None = None
    warnings: list[str] = field(default_factory=list)


def track_to_poses(
    path: str | Path,
    *,
    markers: str | Path | None = None,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    order: int = DEFAULT_FILTER_ORDER,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    fps: float | None = None,
    filter: bool = True,
) -> IngestResult:
    """Turn a marker-track file into the IP pose table (docs/formats.md), with fit diagnostics.

    Reads the track and the marker set, then ``markers_to_poses``.

    Parameters
    ----------
    path : str or Path
        The track: .csv (docs/formats.md), .trc or .c3d; mm or m.
    markers : str or Path, optional
        The marker-set TOML; None gives the bundled sample tracks' set.
    cutoff_hz, order, max_gap_s, filter
        As in ``markers_to_poses`` (Hz; per-pass order; seconds; on/off).
    fps : float, Hz, optional
        Overrides the file's frame rate.

    Returns
    -------
    IngestResult
    """
    check_ingest_options(max_gap_s=max_gap_s, order=order, cutoff_hz=cutoff_hz, filter=filter)
    check_fps(fps)
    track = read_track(path, fps=fps)
    if not track.names:  # an analog-only C3D: nothing to fit (`mastic markers` shows it)
        raise BadDataError(
            f"{path}: the recording holds no 3D points ({track.meta.get('analog', '')})"
        )
    mset = read_markerset(markers)
    return markers_to_poses(
        track, mset, cutoff_hz=cutoff_hz, order=order, max_gap_s=max_gap_s, filter=filter
    )


def markers_to_poses(
    track: MarkerTrack,
    markerset: MarkerSet,
    *,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    order: int = DEFAULT_FILTER_ORDER,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    filter: bool = True,
) -> IngestResult:
    """Markers in memory -> IP poses: gap filling, zero-lag low-pass, rigid fits.

    Parameters
    ----------
    track : MarkerTrack -- time_s (T,) s, xyz (T, M, 3) metres in the lab, NaN unseen
    markerset : MarkerSet -- which markers are skull and mandible, rest window, IP
    cutoff_hz : float, Hz -- the -3 dB point of the zero-lag Butterworth low-pass
    order : int -- Butterworth order per pass (the double pass has twice it)
    max_gap_s : float, s -- gaps up to this long are filled; longer ones stay missing
    filter : bool -- low-pass the markers (False: the raw data)

    Returns
    -------
    IngestResult -- ``poses`` (PoseTable, SI), ``table`` (the pose table of
    docs/formats.md, mm/deg), settings, summary and the filtered ``markers``.
    """
    check_ingest_options(max_gap_s=max_gap_s, order=order, cutoff_hz=cutoff_hz, filter=filter)
    mset = markerset
    source = track.source
    check_marker_values(track)
    index = resolve_markers(
        track.names, mset.skull + mset.mandible, source=source, markerset=mset.source
    )
    rest = (track.time_s >= mset.rest_s[0]) & (track.time_s <= mset.rest_s[1])
    if rest.sum() < 1:
        raise BadDataError(f"{source}: no frames in the rest window {list(mset.rest_s)} s")
    columns = {
        "mandible": [index[n] for n in mset.mandible],
        "skull": [index[n] for n in mset.skull],
    }
    xyz, rebuilt = track.xyz.copy(), np.zeros(track.xyz.shape[:2], dtype=bool)
    for body, names in (("mandible", mset.mandible), ("skull", mset.skull)):
        if names:
            cols = columns[body]
            ref = cluster_reference(xyz[rest][:, cols], names, source=source)
            xyz[:, cols], rebuilt[:, cols] = rebuild_hidden(xyz[:, cols], ref)
    # A gap cannot be longer than the recording: the cap keeps a huge --max-gap-s finite.
    max_gap = round(float(min(max_gap_s, len(track.time_s) / track.rate_hz) * track.rate_hz))
    xyz, filled = fill_short_gaps(xyz, track.time_s, max_gap)
    design = None
    if filter:
        try:
            xyz, design = lowpass(xyz, track.rate_hz, cutoff_hz=cutoff_hz, order=order)
        except BadDataError as exc:
            raise BadDataError(f"{source}: {exc}") from None

    fits, warnings = {}, []
    absurd = np.zeros(len(track.time_s), dtype=bool)
    for body, names in (("mandible", mset.mandible), ("skull", mset.skull)):
        if names:
            pts = xyz[:, columns[body]]
            ref = cluster_reference(pts[rest], names, source=source)
            fits[body] = rigid_fit(ref, pts, min_spread=MIN_SPREAD_MM / MM_PER_M)
            lines, beyond = check_fit_rms(body, fits[body][2], ref, track.time_s, source=source)
            warnings += lines
            absurd |= beyond
    R_m, t_m, rms_m, seen_m = fits["mandible"]
    if mset.skull:
        R_s, t_s, rms_s, seen_s = fits["skull"]
    else:  # head-fixed data: the lab is the skull frame
        R_s = np.broadcast_to(np.eye(3), R_m.shape)
        t_s = np.zeros_like(t_m)
        rms_s = np.zeros(len(t_m))
        seen_s = np.full(len(t_m), MIN_CLUSTER)

    # Mandible relative to the skull, both from their rest shapes (lab axes).
    R_rel = np.einsum("tji,tjk->tik", R_s, R_m)
    t_rel = np.einsum("tji,tj->ti", R_s, t_m - t_s)
    # The IP: origin of {S} and {M} at the rest pose; skull axes = rows of mset.axes.
    ip = mset.incisor
    P_lab = np.einsum("tij,j->ti", R_rel, ip) + t_rel - ip
    A = mset.axes
    P = P_lab @ A.T
    R = np.einsum("ij,tjk,lk->til", A, R_rel, A)
    valid = np.isfinite(P).all(1) & np.isfinite(R).all((1, 2)) & ~absurd
    X = np.full((len(P), 6), np.nan)
    X[valid, :3] = P[valid]
    X[valid, 3:] = matrix_to_euler(R[valid])

    pose = pose_from_si(X)
    df = pd.DataFrame({TIME: track.time_s, FRAME: np.arange(len(P))})
    for k, c in enumerate(POSE_COLUMNS):
        df[c] = pose[:, k]
    df[VALID] = valid
    df["skull_rms_mm"] = rms_s * MM_PER_M
    df["mandible_rms_mm"] = rms_m * MM_PER_M
    df["skull_markers_seen"] = seen_s
    df["mandible_markers_seen"] = seen_m
    df["gap_filled"] = filled.any(1) | rebuilt.any(1)  # any marker sample not measured
    df["skull_markers_rebuilt"] = rebuilt[:, columns["skull"]].sum(1)
    df["mandible_markers_rebuilt"] = rebuilt[:, columns["mandible"]].sum(1)
    settings = {
        "rate_hz": track.rate_hz,
        "rate_source": track.rate_source,
        "track": track.meta,
        "labels": {n: track.names[k] for n, k in index.items()},
        "filter": design,
        "max_gap_s": max_gap_s,
        "max_gap_frames": max_gap,
        "markerset": {
            "path": mset.source,
            "skull": mset.skull,
            "mandible": mset.mandible,
            "rest_s": list(mset.rest_s),
            "incisor_mm": (mset.incisor * MM_PER_M).tolist(),
            "skull_axes": mset.axes.tolist(),
        },
        "rigid_fit": "Soderkvist & Wedin least squares (SVD), rest-window mean shapes",
        "gap_fill": "hidden markers rebuilt from the cluster's rest shape while 3 or more "
        "are seen; then cubic fill of gaps up to max_gap_s",
        "rms_warn_mm": WARN_RMS_MM,
    }
    summary = {
        "frames": len(df),
        "rate_hz": track.rate_hz,
        "rate_source": track.rate_source,
        "invalid_frames": int((~valid).sum()),
        "filled_samples": int(filled.sum()),
        "rebuilt_samples": int(rebuilt.sum()),
        "mandible_rms_mm_max": float(np.nanmax(df["mandible_rms_mm"], initial=0)),
        "skull_rms_mm_max": float(np.nanmax(df["skull_rms_mm"], initial=0)),
    }
    poses = PoseTable(track.time_s, X, valid, source, {"ingest": settings})
    filtered = MarkerTrack(track.time_s, track.names, xyz, track.rate_hz, source)
    return IngestResult(poses, df, settings, summary, markers=filtered, warnings=warnings)


def skull_frame_markers(track: MarkerTrack, mset: MarkerSet):
    """Express a marker track in the skull frame {S}; also each marker's rest position.

    The skull cluster's rigid fit to its rest-window shape (as in
    ``track_to_poses``) takes out head motion; the IP and the skull axes of the
    marker set then give {S}. So skull markers stay near their rest positions
    and mandible markers move with the mandible: the frame of the OpenSim model
    (ground = {S}), where OpenSim's IK can fit them.

    Returns
    -------
    track : MarkerTrack -- xyz (T, M, 3) metres in {S}; NaN where unseen or where the
        skull fit failed
    rest : (M, 3) float, metres -- each marker's rest-window mean in {S}, the
        reference shape the rigid fits use (NaN for a marker unseen at rest)
    """
    index = resolve_markers(track.names, mset.skull, source=track.source, markerset=mset.source)
    rest_rows = (track.time_s >= mset.rest_s[0]) & (track.time_s <= mset.rest_s[1])
    if not rest_rows.any():
        raise BadDataError(f"{track.source}: no frames in the rest window {list(mset.rest_s)} s")
    ref = rest_mean(track.xyz[rest_rows])  # (M, 3), lab frame at rest
    if mset.skull:
        cols = [index[n] for n in mset.skull]
        R_s, t_s, _, _ = rigid_fit(ref[cols], track.xyz[:, cols])
        xyz_rest = np.einsum("tji,tmj->tmi", R_s, track.xyz - t_s[:, None])
    else:  # head-fixed data: the lab is the skull frame
        xyz_rest = track.xyz
    A, ip = mset.axes, mset.incisor
    xyz = (xyz_rest - ip) @ A.T
    rest = (ref - ip) @ A.T
    return MarkerTrack(track.time_s, track.names, xyz, track.rate_hz, track.source), rest
