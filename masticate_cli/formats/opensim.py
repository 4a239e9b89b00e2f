"""OpenSim's own file formats: ``.mot`` (poses), ``.sto`` (lengths), ``.trc`` (markers).

These files follow OpenSim's conventions, not our mm columns (docs/formats.md):

- ``.mot``: a Storage file (``version=1``, ``inDegrees=yes``) with the columns
  ``time x y z gamma beta alpha``, named after the coordinates of the model
  ``mastic osim`` writes, so OpenSim maps them onto the joint ``jaw``;
  translations in metres, angles in degrees.
- ``.sto``: a Storage file (``inDegrees=no``) laid out as OpenSim's
  MuscleAnalysis lays out its Length file: ``time``, then one column per
  muscle named after it, in metres. The rates follow in the same file as
  ``<muscle>_speed`` (m/s) and ``<muscle>_accel`` (m/s^2). A row is complete
  or left out: frames next to a gap, where the rates are unknown, are left out
  too (``ik --no-rates`` keeps their lengths).
- ``.trc``: the Motion Analysis marker file OpenSim's IK reads, in mm.

Provenance (the ``mastic`` metadata) goes on one ``mastic={json}`` header line
of a ``.mot``/``.sto`` (OpenSim keeps it as table metadata) and as a fifth
field of a ``.trc``'s first line.

Invalid frames: the formats have no flag column, and OpenSim's Storage reader
(the GUI's Load Motion, its tools) stops at the first row holding NaN. So a
``.mot``/``.sto`` leaves out the frames that are invalid (and, from ``fk``, the
ones that did not converge); reading it back, rows missing from a uniform time
grid are put back as invalid frames. A ``.trc`` keeps every frame, with NaN
for a marker not seen (OpenSim's TRC reader and IK handle that).

No opensim import here: it is a test-only dependency.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..columns import MAX_ABS_DEG, MAX_ABS_MM, MM_PER_M, POSE_COLUMNS, TIME, VALID
from ..errors import BadDataError
from ..outputs import write_text
from ..provenance import json_default
from ..text import read_text
from ..track import UNIFORM_RTOL, PoseTable

# The model's coordinates in the order of our pose X (columns.POSE_COLUMNS).
COORDINATES = ("x", "y", "z", "gamma", "beta", "alpha")
SPEED_SUFFIX = "_speed"
ACCEL_SUFFIX = "_accel"
OSIM_TIME = "time"
META_KEY = "mastic"


def _rows(data: np.ndarray, *, na: str) -> str:
    """Tab-separated rows, shortest exact float repr (values round-trip), pandas' C writer."""
    return pd.DataFrame(data).to_csv(sep="\t", header=False, index=False, na_rep=na)


def metadata_json(meta: dict | None) -> str:
    """Format the provenance as one line of JSON without "=" (escaped), for header lines."""
    text = json.dumps(meta or {}, default=json_default, separators=(",", ":"))
    # OpenSim splits a header line at its last '=': keep '=' out of the value (still JSON).
    return text.replace("=", "\\u003d")


def storage_text(name: str, labels, data: np.ndarray, *, in_degrees: bool, meta) -> str:
    """Format an OpenSim Storage file (version 1) with tab-separated columns.

    Parameters
    ----------
    name : the first header line (OpenSim's table name)
    labels : column labels, the first being ``time``
    data : (T, len(labels)) float, in the file's units
    """
    head = [
        name,
        "version=1",
        f"nRows={data.shape[0]}",
        f"nColumns={data.shape[1]}",
        f"inDegrees={'yes' if in_degrees else 'no'}",
        f"{META_KEY}={metadata_json(meta)}",
        "endheader",
        "\t".join(labels),
    ]
    return "\n".join(head) + "\n" + _rows(data, na="NaN")


def mot_from_poses(df: pd.DataFrame) -> tuple[list[str], np.ndarray]:
    """Pose table (mm/deg columns) -> (.mot labels, (T, 7) data in m and deg)."""
    missing = [c for c in (TIME, *POSE_COLUMNS) if c not in df.columns]
    if missing:
        raise BadDataError(f"a .mot holds poses; the table lacks {', '.join(missing)}")
    pose = df[list(POSE_COLUMNS)].to_numpy(dtype=float).copy()
    pose[:, :3] /= MM_PER_M
    keep = _usable(df) & np.isfinite(pose).all(1)
    data = np.column_stack([df[TIME].to_numpy(float), pose])
    return [OSIM_TIME, *COORDINATES], data[keep]


def _usable(df: pd.DataFrame) -> np.ndarray:
    """Rows that are neither marked invalid nor (fk) unconverged."""
    keep = np.ones(len(df), bool)
    for flag in (VALID, "converged"):
        if flag in df.columns:
            keep &= df[flag].to_numpy(dtype=bool)
    return keep


def sto_from_lengths(df: pd.DataFrame) -> tuple[list[str], np.ndarray]:
    """Lengths table (``<m>_mm``, ``_mm_s``, ``_mm_s2``) -> (.sto labels, data in SI)."""
    muscles = [c[: -len("_mm")] for c in df.columns if c.endswith("_mm")]
    if TIME not in df.columns or not muscles or set(POSE_COLUMNS) & set(df.columns):
        raise BadDataError("a .sto holds muscle lengths; the table has no <muscle>_mm columns")
    labels, cols = [OSIM_TIME], [df[TIME].to_numpy(float)]
    for suffix, out in (("_mm", ""), ("_mm_s", SPEED_SUFFIX), ("_mm_s2", ACCEL_SUFFIX)):
        for m in muscles:
            if f"{m}{suffix}" in df.columns:
                labels.append(m + out)
                cols.append(df[f"{m}{suffix}"].to_numpy(float) / MM_PER_M)
    data = np.column_stack(cols)
    return labels, data[_usable(df) & np.isfinite(data).all(1)]


def write_mot(df: pd.DataFrame, path: str | Path, meta: dict | None) -> Path:
    """Write a pose table as an OpenSim motion (m, deg, ``inDegrees=yes``), atomically.

    Parameters
    ----------
    df : DataFrame
        The pose table of docs/formats.md (``time_s``, x/y/z_mm, gamma/beta/alpha_deg);
        rows marked invalid or unconverged are left out.
    path : str or Path
        The ``.mot`` to write.
    meta : dict or None
        The provenance, written on a ``mastic={json}`` header line.

    Returns
    -------
    Path
    """
    labels, data = mot_from_poses(df)
    return write_text(storage_text("mastic_pose", labels, data, in_degrees=True, meta=meta), path)


def write_sto(df: pd.DataFrame, path: str | Path, meta: dict | None) -> Path:
    """Write a lengths table as an OpenSim storage (m, m/s, m/s^2), atomically.

    Parameters
    ----------
    df : DataFrame
        The lengths table of docs/formats.md (``time_s``, ``<muscle>_mm`` and,
        when present, ``_mm_s`` and ``_mm_s2``); incomplete rows are left out.
    path : str or Path
        The ``.sto`` to write.
    meta : dict or None
        The provenance, written on a ``mastic={json}`` header line.

    Returns
    -------
    Path
    """
    labels, data = sto_from_lengths(df)
    text = storage_text("mastic_lengths", labels, data, in_degrees=False, meta=meta)
    return write_text(text, path)


# ------------------------------------------------------------------ reading


def read_storage(path: str | Path) -> tuple[dict, list[str], np.ndarray]:
    """Read an OpenSim Storage file (.mot/.sto): header keys, column labels, (T, C) data.

    The header is every line before ``endheader``; ``key=value`` lines become
    keys (lower-cased), others (the name line, notes) are kept under ''.
    Cells may be tab- or space-separated; 'nan' cells are NaN.
    """
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise BadDataError(f"{source}: no such file")
    try:
        lines = read_text(path)[0].splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise BadDataError(f"{source}: cannot read ({exc})") from None
    try:
        end = next(k for k, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    except StopIteration:
        raise BadDataError(f"{source}: not an OpenSim storage file (no 'endheader' line)") from None
    header = _storage_header(lines[:end])
    rows = [ln for ln in lines[end + 1 :] if ln.strip()]
    if not rows:
        raise BadDataError(f"{source}: no column labels after 'endheader'")
    labels, data = _storage_table(rows, source)
    declared = header.get("nrows")
    if declared is not None and declared.strip() != str(len(data)):
        raise BadDataError(
            f"{source}: the header says nRows={declared.strip()} but the file has "
            f"{len(data)} data rows (truncated file?)"
        )
    return header, labels, data


def _storage_header(lines: list[str]) -> dict:
    """Split header lines into ``key=value`` keys (lower-cased) and the rest under ''."""
    header: dict = {"": []}
    for ln in lines:
        key, eq, value = ln.partition("=")
        if eq and key.strip():
            header[key.strip().lower()] = value.strip()
        else:
            header[""].append(ln)
    return header


def _storage_table(rows: list[str], source: str) -> tuple[list[str], np.ndarray]:
    """Parse the column labels and the (T, C) numbers of the lines after ``endheader``."""
    split = (lambda s: s.rstrip("\n").split("\t")) if "\t" in rows[0] else str.split
    labels = [c.strip() for c in split(rows[0])]
    data = []
    for k, ln in enumerate(rows[1:], start=1):
        cells = split(ln)
        if len(cells) != len(labels):
            raise BadDataError(
                f"{source}: data row {k} has {len(cells)} cells for {len(labels)} columns"
            )
        try:
            data.append([float(c) for c in cells])
        except ValueError:
            raise BadDataError(f"{source}: data row {k} has a cell that is not a number") from None
    if not data:
        raise BadDataError(f"{source}: the table has no rows")
    return labels, np.asarray(data, dtype=float)


def _metadata(header: dict, source: str) -> dict:
    raw = header.get(META_KEY)
    if not raw:
        return {}
    try:
        meta = json.loads(raw)
    except json.JSONDecodeError:
        raise BadDataError(f"{source}: its 'mastic' header line is not valid JSON") from None
    return meta if isinstance(meta, dict) else {}


def _column(labels: list[str], name: str) -> int | None:
    """Index of a coordinate column: its name or its full path (``/jointset/jaw/x/value``)."""
    for k, label in enumerate(labels):
        parts = [p for p in label.split("/") if p]
        if label == name or (len(parts) >= 2 and parts[-1] == "value" and parts[-2] == name):
            return k
    return None


def _time(labels, data, source) -> np.ndarray:
    if not labels or labels[0].lower() != OSIM_TIME:
        raise BadDataError(f"{source}: the first column must be 'time', got {labels[:1]}")
    time_s = data[:, 0]
    if not np.all(np.isfinite(time_s)):
        raise BadDataError(f"{source}: column 'time' has NaN or infinite values")
    if time_s.size > 1 and np.any(np.diff(time_s) <= 0):
        row = int(np.flatnonzero(np.diff(time_s) <= 0)[0]) + 1
        raise BadDataError(f"{source}: time is not strictly increasing at row {row}")
    return time_s


# A grid is put back only when whole frames are missing from a mostly uniform one: the
# smallest spacing is also the median one, and the grid has at most this many times the
# rows written. Anything else is kept as written (never expanded onto its smallest step).
REGRID_MAX_FACTOR = 2


def _regrid(time_s: np.ndarray, values: np.ndarray):
    """Put back the frames left out of a uniform time grid, as NaN rows.

    Returns (time_s, values, valid): valid is None when no frame was missing.
    Times that are not a uniform grid with whole frames missing (most spacings
    equal the smallest, at most ``REGRID_MAX_FACTOR`` x the rows) are kept as they are.
    """
    if time_s.size < 3:
        return time_s, values, None
    diffs = np.diff(time_s)
    step = float(np.min(diffs))
    if abs(float(np.median(diffs)) - step) > UNIFORM_RTOL * step:
        return time_s, values, None  # irregular, not a grid with gaps: as written
    index = (time_s - time_s[0]) / step
    whole = np.round(index)
    if whole[-1] == len(time_s) - 1 or np.max(np.abs(index - whole)) > UNIFORM_RTOL:
        return time_s, values, None
    if whole[-1] + 1 > REGRID_MAX_FACTOR * len(time_s):
        return time_s, values, None
    whole = whole.astype(int)
    full_time = np.interp(np.arange(whole[-1] + 1), whole, time_s)
    full = np.full((len(full_time), values.shape[1]), np.nan)
    full[whole] = values
    valid = np.zeros(len(full_time), bool)
    valid[whole] = True
    return full_time, full, valid


def _one_column(labels: list[str], name: str, source: str) -> int | None:
    # A coordinate or muscle given twice is ambiguous: which one is the data?
    hits = [k for k, label in enumerate(labels) if _column([label], name) is not None]
    if len(hits) > 1:
        raise BadDataError(f"{source}: column {name!r} appears {len(hits)} times")
    return hits[0] if hits else None


def _check_range(values: np.ndarray, names, limits, units, source: str) -> None:
    # The CSV's plausibility limits (columns.MAX_ABS_*), in the file's own units.
    with np.errstate(invalid="ignore"):
        huge = np.abs(values) > np.asarray(limits)
    if huge.any():
        row, col = (int(v[0]) for v in np.nonzero(huge))
        raise BadDataError(
            f"{source}: column {names[col]!r} row {row} is {values[row, col]:g}, beyond "
            f"the plausible +-{limits[col]:g} {units[col]}"
        )


def read_mot(path: str | Path):
    """Read an OpenSim motion of the jaw model as a PoseTable (SI).

    Needs the six coordinates (``x y z gamma beta alpha``, or their
    ``/jointset/jaw/<c>/value`` paths) and an ``inDegrees`` header line.
    Rows that are NaN in all six coordinates, and frames missing from a uniform
    time grid, are invalid frames; NaN in some coordinates of a row is bad data.
    """
    source = str(path)
    header, labels, data = read_storage(path)
    cols = {c: _one_column(labels, c, source) for c in COORDINATES}
    missing = [c for c in COORDINATES if cols[c] is None]
    if missing:
        raise BadDataError(
            f"{source}: missing coordinate column(s) {', '.join(missing)} "
            f"(a pose .mot needs {' '.join(COORDINATES)})"
        )
    degrees = header.get("indegrees", "").lower()
    if degrees not in ("yes", "no"):
        raise BadDataError(
            f"{source}: missing 'inDegrees=yes' (or 'no') header line: the angle unit is unknown"
        )
    time_s = _time(labels, data, source)
    pose = data[:, [cols[c] for c in COORDINATES]].copy()
    angle = (MAX_ABS_DEG, "deg") if degrees == "yes" else (np.deg2rad(MAX_ABS_DEG), "rad")
    _check_range(
        pose, COORDINATES, [MAX_ABS_MM / MM_PER_M] * 3 + [angle[0]] * 3,
        ["m"] * 3 + [angle[1]] * 3, source,
    )  # fmt: skip
    if degrees == "yes":
        pose[:, 3:] = np.deg2rad(pose[:, 3:])
    finite = np.isfinite(pose)
    partial = finite.any(1) & ~finite.all(1)
    if partial.any():
        row = int(np.flatnonzero(partial)[0])
        col = COORDINATES[int(np.flatnonzero(~finite[row])[0])]
        raise BadDataError(f"{source}: coordinate {col!r} row {row} is NaN in a row with values")
    valid = finite.all(1)
    time_s, pose, regridded = _regrid(time_s, pose)
    if regridded is not None:
        valid = regridded & np.isfinite(pose).all(1)
    return PoseTable(
        time_s, pose, None if valid.all() else valid, source, _metadata(header, source)
    )


def read_sto_lengths(path: str | Path, muscles) -> tuple[np.ndarray, np.ndarray, dict]:
    """Muscle lengths of a .sto (one column per muscle, metres) in the given order.

    Returns
    -------
    time_s : (T,) float, s
    lengths : (T, 6) float, metres; NaN on frames left out of a uniform grid, or NaN
        in the file (fk reports those frames)
    meta : dict -- our provenance, if the file has it
    """
    source = str(path)
    header, labels, data = read_storage(path)
    missing = [m for m in muscles if m not in labels]
    if missing:
        raise BadDataError(
            f"{source}: missing length column(s) {', '.join(missing)} "
            f"(a lengths .sto has one column per muscle, in metres: {', '.join(muscles)})"
        )
    for m in muscles:
        if labels.count(m) > 1:
            raise BadDataError(f"{source}: column {m!r} appears {labels.count(m)} times")
    time_s = _time(labels, data, source)
    lengths = data[:, [labels.index(m) for m in muscles]]
    _check_range(lengths, muscles, [MAX_ABS_MM / MM_PER_M] * len(muscles), ["m"] * 6, source)
    negative = np.argwhere(lengths < 0)
    if negative.size:
        row, col = (int(v) for v in negative[0])
        raise BadDataError(
            f"{source}: column {muscles[col]!r} row {row} is a negative length: "
            f"{lengths[row, col]:g} m"
        )
    time_s, lengths, _ = _regrid(time_s, lengths)
    return time_s, lengths, _metadata(header, source)


# ------------------------------------------------------------------ markers


def marker_frame(time_s: np.ndarray, names, xyz_m: np.ndarray) -> pd.DataFrame:
    """Build the marker-track table of docs/formats.md from arrays.

    Parameters
    ----------
    time_s : (T,) float, seconds
    names : sequence of M str
        Marker labels.
    xyz_m : (T, M, 3) float, metres

    Returns
    -------
    DataFrame
        ``time_s`` then ``<name>_x/_y/_z`` in mm.
    """
    df = pd.DataFrame({TIME: time_s})
    for k, name in enumerate(names):
        for a, axis in enumerate("xyz"):
            df[f"{name}_{axis}"] = xyz_m[:, k, a] * MM_PER_M
    return df


def trc_text(df: pd.DataFrame, *, file_name: str, meta: dict | None) -> str:
    """Format a marker-track table (time_s, <marker>_x/_y/_z in mm) as TRC text (mm)."""
    cols = [c for c in df.columns if c != TIME and c[-2:] in ("_x", "_y", "_z")]
    names = list(dict.fromkeys(c[:-2] for c in cols))
    time_s = df[TIME].to_numpy(float)
    xyz = np.column_stack([df[f"{n}_{a}"].to_numpy(float) for n in names for a in "xyz"])
    rate = 1.0 / float(np.median(np.diff(time_s))) if len(time_s) > 1 else 0.0
    n, m = len(time_s), len(names)
    keys = ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units"]
    keys += ["OrigDataRate", "OrigDataStartFrame", "OrigNumFrames"]
    values = [f"{rate:.10g}", f"{rate:.10g}", str(n), str(m), "mm"]
    values += [f"{rate:.10g}", "1", str(n)]
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{file_name}\t{META_KEY}={metadata_json(meta)}",
        "\t".join(keys),
        "\t".join(values),
        "\t".join(["Frame#", "Time"] + [f"{name}\t\t" for name in names]).rstrip("\t"),
        "\t\t" + "\t".join(f"{a}{k}" for k in range(1, m + 1) for a in "XYZ"),
        "",
    ]
    body = pd.DataFrame(xyz)
    body.insert(0, "time", time_s)
    body.insert(0, "frame", np.arange(1, n + 1))
    # Unseen markers are NaN cells: OpenSim's TRC reader drops trailing empty cells.
    return "\n".join(lines) + "\n" + _rows(body, na="NaN")


def write_trc(df: pd.DataFrame, path: str | Path, meta: dict | None) -> Path:
    """Write a marker-track table as TRC (mm), atomically."""
    if TIME not in df.columns or not any(c.endswith("_x") for c in df.columns):
        raise BadDataError("a .trc holds markers; the table has no <marker>_x/_y/_z columns")
    return write_text(trc_text(df, file_name=Path(path).name, meta=meta), path)
