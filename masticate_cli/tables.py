"""Reading and writing the tables of CONTRACT.md: Parquet out, Parquet or CSV in.

Every Parquet file written carries schema metadata under the key ``mastic``
(JSON: tool version, command and options, geometry, settings) and the unit of
each column in its field metadata. Files are written to a temporary name in
the target folder and renamed, so no half-written file is ever left.
"""

from __future__ import annotations

import csv
import datetime as _dt
import json
import os
import platform
import stat
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from . import __version__
from .columns import (
    MM_PER_M,
    POSE_COLUMNS,
    TIME,
    VALID,
    length_columns,
    pose_from_si,
    pose_to_si,
    unit_of,
)
from .errors import BadDataError, UsageError


def read_table(path: str | Path, columns: list[str] | None = None) -> pd.DataFrame:
    """A Parquet or CSV file as a DataFrame; any failure is a BadDataError naming the file.

    ``columns``: read only those of these a Parquet file has (the rest are not loaded).
    """
    path = Path(path)
    if not path.is_file():
        raise BadDataError(f"{path}: no such file")
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            _refuse_duplicates(pq.read_schema(path).names, path)
            if columns is not None:
                present = set(pq.read_schema(path).names)
                columns = [c for c in columns if c in present]
            # split_blocks + self_destruct free the Arrow buffers as pandas takes them
            # over, so reading costs about one copy of the table, not two.
            df = pq.read_table(path, columns=columns).to_pandas(
                split_blocks=True, self_destruct=True
            )
            pa.default_memory_pool().release_unused()  # Arrow's cache back to the system
        elif path.suffix.lower() in (".csv", ".txt"):
            skip = _comment_lines(path)
            _refuse_duplicates(_csv_header(path, skip), path)
            df = pd.read_csv(path, skiprows=skip)
        else:
            raise BadDataError(f"{path}: unknown table type {path.suffix!r} (use .parquet or .csv)")
    except BadDataError:
        raise
    except (
        pa.ArrowException,
        pd.errors.ParserError,
        pd.errors.EmptyDataError,
        OSError,
        UnicodeDecodeError,
        ValueError,
    ) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BadDataError(f"{path}: cannot read table ({first})") from None
    if df.shape[0] == 0:
        raise BadDataError(f"{path}: the table has no rows")
    return df


def table_columns(path: str | Path) -> list[str]:
    """Column names of a Parquet or CSV table without reading its rows."""
    path = Path(path)
    if not path.is_file():
        raise BadDataError(f"{path}: no such file")
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            return list(pq.read_schema(path).names)
        return [str(c) for c in pd.read_csv(path, nrows=0, skiprows=_comment_lines(path)).columns]
    except (
        pa.ArrowException,
        pd.errors.ParserError,
        pd.errors.EmptyDataError,
        OSError,
        UnicodeDecodeError,
        ValueError,
    ) as exc:
        raise BadDataError(f"{path}: cannot read table ({exc})") from None


CSV_META_PREFIX = "# mastic: "


def _csv_header(path: Path, skip: int) -> list[str]:
    """The raw header cells of a CSV, as written (pandas renames a repeat to 'x.1')."""
    with open(path, encoding="utf-8", errors="replace", newline="") as fh:
        for _ in range(skip):
            fh.readline()
        return next(csv.reader(fh), [])


def _refuse_duplicates(names, path: Path) -> None:
    """Two columns of one name are ambiguous: refuse rather than keep one silently."""
    seen = set()
    for name in map(str, names):
        if name in seen:
            raise BadDataError(f"{path}: column {name!r} appears twice; which one is meant?")
        seen.add(name)


def _comment_lines(path: Path) -> int:
    """How many leading '#' lines a CSV has (our provenance line, or a user's notes)."""
    n = 0
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if not line.startswith("#"):
                break
            n += 1
    return n


def read_metadata(path: str | Path) -> dict:
    """The ``mastic`` metadata of a Parquet or CSV file we wrote ({} if none)."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        with open(path, encoding="utf-8", errors="replace") as fh:
            first = fh.readline()
        raw = first[len(CSV_META_PREFIX) :] if first.startswith(CSV_META_PREFIX) else ""
    else:
        raw = (pq.read_schema(path).metadata or {}).get(b"mastic")
    if not raw:
        return {}
    try:
        meta = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise BadDataError(f"{path}: its 'mastic' metadata is not valid JSON") from None
    if not isinstance(meta, dict):
        raise BadDataError(f"{path}: its 'mastic' metadata is not a JSON object")
    return meta


# Plausibility bounds at the file edge: beyond these a value is bad data (an
# overflow, a unit slip, a sentinel such as 1e300), refused before any numerics.
MAX_ABS_MM = 1e6  # 1 km: coordinates, positions
MAX_ABS_DEG = 1e4  # about 28 turns
MAX_ABS_S = 1e10  # about 300 years: Unix-epoch time stamps still pass


def numeric_column(
    df: pd.DataFrame, column: str, *, source: str, limit: float | None = None
) -> np.ndarray:
    """A column as float, or a BadDataError naming the file, column and bad value.

    Parameters
    ----------
    df : the table as read
    column : its name
    source : the file, for messages
    limit : float, optional, in the column's unit -- values with ``|v| > limit``
        (infinities included) are refused; NaN (a missing value) passes.

    Booleans and date/time columns are refused: read as numbers they would be
    0/1 or nanoseconds since 1970, not the column's unit.
    """
    if column not in df.columns:
        raise BadDataError(f"{source}: missing column {column!r}")
    raw = df[column]
    kind = raw.dtype.kind
    if kind in "mM" or isinstance(raw.dtype, pd.DatetimeTZDtype):
        raise BadDataError(
            f"{source}: column {column!r} holds dates/times ({raw.dtype}), expected numbers"
        )
    inferred = pd.api.types.infer_dtype(raw, skipna=True) if kind == "O" else ""
    if inferred.startswith("mixed"):  # rare: look for a stray True among the values
        inferred = "boolean" if raw.map(lambda v: isinstance(v, bool | np.bool_)).any() else ""
    if kind == "b" or inferred == "boolean":
        raise BadDataError(f"{source}: column {column!r} holds true/false, expected numbers")
    values = pd.to_numeric(raw, errors="coerce")
    bad = values.isna() & raw.notna()
    if bad.any():
        row = int(np.flatnonzero(bad.to_numpy())[0])
        raise BadDataError(
            f"{source}: column {column!r} row {row} is not a number: {raw.iloc[row]!r}"
        )
    out = values.to_numpy(dtype=float)
    if limit is not None:
        with np.errstate(invalid="ignore"):
            huge = np.abs(out) > limit
        if huge.any():
            row = int(np.flatnonzero(huge)[0])
            raise BadDataError(
                f"{source}: column {column!r} row {row} is {out[row]:g}, beyond the "
                f"plausible +-{limit:g} {unit_of(column) or 'limit'}"
            )
    return out


def time_column(df: pd.DataFrame, *, source: str, increasing: bool = False) -> np.ndarray:
    """``time_s`` as float seconds: numbers, finite, within +-MAX_ABS_S.

    increasing: also strictly increasing (tables of frames; a marker track's
    rate check says it its own way).
    """
    time_s = numeric_column(df, TIME, source=source, limit=MAX_ABS_S)
    if not np.all(np.isfinite(time_s)):
        row = int(np.flatnonzero(~np.isfinite(time_s))[0])
        raise BadDataError(f"{source}: column {TIME!r} row {row} is empty or NaN")
    if increasing and time_s.size > 1 and np.any(np.diff(time_s) <= 0):
        row = int(np.flatnonzero(np.diff(time_s) <= 0)[0]) + 1
        raise BadDataError(f"{source}: time_s is not strictly increasing at row {row}")
    return time_s


def valid_column(df: pd.DataFrame, *, source: str) -> np.ndarray | None:
    if VALID not in df.columns:
        return None
    col = df[VALID]
    if col.dtype == bool:
        return col.to_numpy()
    mapped = (
        col.astype(str)
        .str.strip()
        .str.lower()
        .map({"true": True, "false": False, "1": True, "0": False, "1.0": True, "0.0": False})
    )
    if mapped.isna().any():
        row = int(np.flatnonzero(mapped.isna().to_numpy())[0])
        raise BadDataError(
            f"{source}: column 'valid' row {row} is not true/false: {col.iloc[row]!r}"
        )
    return mapped.to_numpy(dtype=bool)


@dataclass
class PoseTable:
    """A pose trajectory in SI.

    time_s : (T,) float, seconds
    pose : (T, 6) float, m/rad; NaN allowed only where ``valid`` is false
    valid : (T,) bool, or None when the file had no ``valid`` column
    meta : dict -- the source file's ``mastic`` metadata, if any
    """

    time_s: np.ndarray
    pose: np.ndarray
    valid: np.ndarray | None
    source: str
    meta: dict

    @property
    def mask(self) -> np.ndarray:
        return np.ones(len(self.time_s), bool) if self.valid is None else self.valid

    def to_frame(self) -> pd.DataFrame:
        """The pose table of CONTRACT.md: time_s, x/y/z_mm, gamma/beta/alpha_deg, valid."""
        pose = pose_from_si(self.pose)
        cols = {TIME: self.time_s}
        cols.update((c, pose[:, k]) for k, c in enumerate(POSE_COLUMNS))
        cols[VALID] = self.mask
        return pd.DataFrame(cols)


def read_pose_table(path: str | Path) -> PoseTable:
    """Read a pose table (CONTRACT.md) or an OpenSim .mot; NaN in a row not marked invalid
    is refused."""
    if Path(path).suffix.lower() == ".mot":
        from .opensim_files import read_mot

        return read_mot(path)
    source = str(path)
    df = read_table(path)
    time_s = time_column(df, source=source, increasing=True)
    pose_mm = np.column_stack(
        [numeric_column(df, c, source=source, limit=_pose_limit(c)) for c in POSE_COLUMNS]
    )
    valid = valid_column(df, source=source)
    check_finite(pose_mm, POSE_COLUMNS, valid, source=source)
    meta = read_metadata(path) if Path(path).suffix.lower() == ".parquet" else {}
    return PoseTable(time_s, pose_to_si(pose_mm), valid, source, meta)


@dataclass
class LengthsTable:
    """A muscle-length trajectory in SI, in a geometry's muscle order.

    Attributes
    ----------
    time_s : (T,) float, seconds
    lengths : (T, 6) float, metres; NaN is a dropout (FK gives it ``invalid_input``)
    valid : (T,) bool, or None when the file had no ``valid`` column
    meta : dict
        The source file's ``mastic`` metadata, if any.
    """

    time_s: np.ndarray
    lengths: np.ndarray
    valid: np.ndarray | None
    meta: dict


def read_lengths_table(path: str | Path, geometry) -> LengthsTable:
    """Read a lengths table (CONTRACT.md) in the geometry's muscle order.

    Parameters
    ----------
    path : path
        ``<muscle>_mm`` columns (Parquet/CSV), or an OpenSim .sto's ``<muscle>`` columns
        in metres.
    geometry : Geometry
        Names the muscles, hence the columns (typed in the docstring only: ``geometry``
        imports this module).

    Returns
    -------
    LengthsTable
        Lengths (T, 6) in metres; NaN lengths are allowed (dropouts), negative or
        huge ones are bad data.
    """
    if Path(path).suffix.lower() == ".sto":
        from .opensim_files import read_sto_lengths

        time_s, lengths, meta = read_sto_lengths(path, geometry.muscles)
        return LengthsTable(time_s, lengths, None, meta)
    source = str(path)
    cols = length_columns(geometry.muscles)
    df = read_table(path, columns=[TIME, *cols, VALID])
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise BadDataError(
            f"{source}: missing length column(s) {', '.join(missing)} for geometry "
            f"{geometry.name!r} (expected {', '.join(cols)})"
        )
    time_s = time_column(df, source=source, increasing=True)
    lengths = np.empty((len(df), len(cols)))
    for k, c in enumerate(cols):
        # NaN is a dropout (a status, CONTRACT.md); inf or 1e300 is bad data.
        lengths[:, k] = numeric_column(df, c, source=source, limit=MAX_ABS_MM)
        negative = np.flatnonzero(lengths[:, k] < 0)
        if negative.size:
            row = int(negative[0])
            value = float(lengths[row, k])
            raise BadDataError(
                f"{source}: column {c!r} row {row} is a negative length: {value:g} mm"
            )
    valid = valid_column(df, source=source)
    del df
    lengths /= MM_PER_M
    meta = read_metadata(path) if Path(path).suffix.lower() == ".parquet" else {}
    return LengthsTable(time_s, lengths, valid, meta)


def _pose_limit(column: str) -> float:
    return MAX_ABS_DEG if unit_of(column) == "deg" else MAX_ABS_MM


# Relative spread of the sample intervals still counted as uniform sampling.
UNIFORM_RTOL = 1e-3


def sampling_rate(time_s: np.ndarray, *, source: str) -> float:
    """The rate (Hz) of a finite, strictly increasing, uniformly spaced time column."""
    if time_s.size < 2:
        raise BadDataError(f"{source}: need at least 2 frames to find the sampling rate")
    if not np.all(np.isfinite(time_s)):
        raise BadDataError(f"{source}: the time column has empty or NaN cells")
    dt = np.diff(time_s)
    if np.any(dt <= 0):
        row = int(np.argmax(dt <= 0)) + 1
        raise BadDataError(f"{source}: time is not strictly increasing at row {row}")
    step = float(np.median(dt))
    if np.max(np.abs(dt - step)) > UNIFORM_RTOL * step:
        raise BadDataError(
            f"{source}: time_s is not uniformly spaced (intervals {dt.min():.6g} to "
            f"{dt.max():.6g} s); resample first, or for IK use --no-rates"
        )
    return 1.0 / step


def check_finite(values: np.ndarray, columns, valid, *, source: str) -> None:
    """Refuse NaN/inf in rows that are not marked invalid (CONTRACT.md: missing values)."""
    rows_ok = np.ones(values.shape[0], bool) if valid is None else valid
    bad = ~np.isfinite(values) & rows_ok[:, None]
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise BadDataError(
            f"{source}: column {columns[col]!r} row {row} is NaN or infinite in a row not "
            "marked valid = false"
        )


def provenance(command: str, options: dict, *, geometry=None, **settings) -> dict:
    """What produced an output: the ``mastic`` metadata of CONTRACT.md."""
    meta = {
        "tool": "mastic",
        "version": __version__,
        "command": command,
        "options": {k: (str(v) if isinstance(v, Path) else v) for k, v in options.items()},
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "numpy": np.__version__,
    }
    if geometry is not None:
        meta["geometry"] = geometry.metadata()
    meta.update(settings)
    return meta


TABLE_FORMATS = (".parquet", ".csv")
# Rows per Parquet row group (and per CSV write): bounds the copies made while writing.
ROW_GROUP_ROWS = 1 << 16
# What each kind of output accepts: OpenSim's own formats beside ours (opensim_files).
POSE_FORMATS = (*TABLE_FORMATS, ".mot")
LENGTHS_FORMATS = (*TABLE_FORMATS, ".sto")
MARKER_FORMATS = (".trc", ".csv")


def output_format(path: str | Path, accepted=TABLE_FORMATS, *, option: str = "-o") -> str:
    """The format of an output, from its extension; any other extension is a UsageError."""
    suffix = Path(path).suffix.lower()
    if suffix not in accepted:
        raise UsageError(
            f"{option} {path}: unknown output extension {suffix or '(none)'!r}; "
            f"use {', '.join(accepted)}"
        )
    return suffix


def check_writable(path: str | Path, *, option: str = "-o") -> None:
    """Refuse an output that could not be replaced safely, before anything is written.

    An existing target must be a regular file: renaming over a device, fifo or
    socket (``-o /dev/null`` as root) would destroy it. The folder must exist.
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot use as output ({exc.strerror})") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise BadDataError(f"{option} {path}: is a folder; give a file name for the output")
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise UsageError(
            f"{option} {path}: exists and is not a regular file (device, fifo or socket); "
            "refusing to write over it"
        )
    if st is not None and not st.st_mode & 0o222:  # the rename would bypass it, even as root
        raise UsageError(f"{option} {path}: exists and is read-only; refusing to replace it")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise BadDataError(f"{option} {path}: folder {parent} does not exist")


def check_output_folder(path: str | Path, *, option: str = "-o") -> None:
    """An output folder may exist already, but as a folder (exit 2 otherwise)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path}: exists and is not a folder")


def check_outputs(outputs: dict, *, inputs=(), formats: dict | None = None) -> None:
    """Validate every output path of a command before any input is read.

    Parameters
    ----------
    outputs : dict option -> path (None: not requested), e.g. {"-o": p, "--summary": s}
    inputs : paths the command reads; an output may not be one of them
    formats : dict option -> accepted extensions, for the outputs whose format
        follows the extension

    Paths are compared resolved, so symlinks and ``./`` spellings count.
    """
    ins = {Path(p).resolve(): str(p) for p in inputs if p is not None}
    seen: dict[Path, str] = {}
    for option, path in outputs.items():
        if path is None:
            continue
        check_writable(path, option=option)
        if formats and option in formats:
            output_format(path, formats[option], option=option)
        resolved = Path(path).resolve()
        if resolved in ins:
            raise UsageError(
                f"{option} {path} is the input {ins[resolved]}; refusing to overwrite an input"
            )
        if resolved in seen:
            raise UsageError(f"{option} {path} is the same file as {seen[resolved]}")
        seen[resolved] = f"{option} {path}"


@contextmanager
def atomic_write(path: str | Path, *, option: str = "-o"):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On any failure (and on SIGINT/SIGTERM, which the CLI turns into exceptions)
    the temporary file is removed, so no half-written output is ever left.
    """
    path = Path(path)
    check_writable(path, option=option)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        # mkstemp makes the file private; give it the permissions a plain open() would.
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        check_writable(path, option=option)  # again: the target may have changed meanwhile
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def arrow_table(columns: dict) -> pa.Table:
    """Columns of arrays (Categorical as dictionary strings) as a pyarrow Table.

    Takes the columns out of ``columns`` one by one, so a long table is never
    held twice.
    """
    arrays = {}
    for name in list(columns):
        col = columns.pop(name)
        if isinstance(col, pd.Categorical):
            arrays[name] = pa.DictionaryArray.from_arrays(
                pa.array(col.codes), pa.array(list(col.categories), pa.string())
            )
        else:
            arrays[name] = pa.array(np.ascontiguousarray(col))
    return pa.table(arrays)


def write_parquet(df: pd.DataFrame | pa.Table, path: str | Path, meta: dict) -> Path:
    """Write ``df`` (a DataFrame or an Arrow table) with column units and metadata, atomically."""
    path = Path(path)
    is_arrow = isinstance(df, pa.Table)
    table = df.slice(0, 0) if is_arrow else pa.Table.from_pandas(df.iloc[:0], preserve_index=False)
    fields = [
        f.with_metadata({"unit": unit_of(f.name)}) if unit_of(f.name) else f for f in table.schema
    ]
    schema_meta = dict(table.schema.metadata or {})
    schema_meta[b"mastic"] = json.dumps(meta, default=_json_default).encode()
    schema = pa.schema(fields, metadata=schema_meta)
    # Row groups converted one at a time: the Arrow copy of the table never exists whole.
    with atomic_write(path) as tmp, pq.ParquetWriter(tmp, schema) as writer:
        for lo in range(0, max(len(df), 1), ROW_GROUP_ROWS):
            part = (
                df.slice(lo, ROW_GROUP_ROWS)
                if is_arrow
                else pa.Table.from_pandas(df.iloc[lo : lo + ROW_GROUP_ROWS], preserve_index=False)
            )
            writer.write_table(part.cast(schema))
    return path


def write_csv(df: pd.DataFrame, path: str | Path, meta: dict | None) -> Path:
    """Write ``df`` as CSV with the contract columns, atomically.

    The provenance goes on one leading comment line (``# mastic: {json}``); our
    readers skip it, and pandas does with ``pd.read_csv(path, comment="#")``.
    Floats are written at full precision, so values round-trip exactly.
    """
    with atomic_write(path) as tmp, open(tmp, "w", newline="") as fh:
        if meta is not None:
            fh.write(CSV_META_PREFIX + json.dumps(meta, default=_json_default) + "\n")
        df.to_csv(fh, index=False, chunksize=ROW_GROUP_ROWS)
    return Path(path)


def write_table(df: pd.DataFrame, path: str | Path, meta: dict) -> Path:
    """Write a table in the format its extension names.

    ``.parquet`` and ``.csv`` take any table; ``.mot`` a pose table, ``.sto`` a
    lengths table and ``.trc`` a marker track, converted to OpenSim's units
    (``opensim_files``). Which command accepts which is checked up front
    (``check_outputs`` with ``POSE_FORMATS``, ``LENGTHS_FORMATS``, ``MARKER_FORMATS``).
    """
    from .opensim_files import write_mot, write_sto, write_trc

    writers = {
        ".parquet": write_parquet,
        ".csv": write_csv,
        ".mot": write_mot,
        ".sto": write_sto,
        ".trc": write_trc,
    }
    return writers[output_format(path, tuple(writers))](df, path, meta)


def write_text(text: str, path: str | Path) -> Path:
    with atomic_write(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
