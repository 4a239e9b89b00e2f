"""Reading and writing the tables of docs/formats.md: Parquet or CSV, out and in.

Every Parquet file written carries schema metadata under the key ``mastic``
(JSON: tool version, command and options, geometry, settings) and the unit of
each column in its field metadata; a CSV is plain, with the same metadata in its
CSVW sidecar (``formats.csvw``, whose ``write_csv`` this module re-exports).
Files are written to a temporary name in the target folder and renamed, so no
half-written file is ever left.

Layers: the value types and time grid come from ``track``, the output checks
and atomic writes from ``outputs``, the metadata from ``provenance``, and the
OpenSim formats from ``formats.opensim``; none of them imports this module.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..columns import (
    MAX_ABS_DEG,
    MAX_ABS_MM,
    MAX_ABS_S,
    MM_PER_M,
    POSE_COLUMNS,
    TIME,
    VALID,
    length_columns,
    pose_to_si,
    unit_of,
)
from ..errors import BadDataError
from ..outputs import (
    atomic_write,
    output_format,
)
from ..provenance import json_default
from ..track import LengthsTable, PoseTable
from .csvw import read_csv_provenance, write_csv
from .opensim import read_mot, read_sto_lengths, write_mot, write_sto, write_trc


def read_table(path: str | Path, columns: list[str] | None = None) -> pd.DataFrame:
    """Read a Parquet or CSV file as a DataFrame; any failure is a BadDataError naming it.

    Parameters
    ----------
    path : str or Path
        A ``.parquet``/``.pq`` or ``.csv``/``.txt`` table; leading ``#`` lines of
        a CSV (our provenance, a user's notes) are skipped.
    columns : list of str, optional
        Read only those of these a Parquet file has (the rest are not loaded).

    Returns
    -------
    DataFrame
        At least one row; no column name twice.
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


# Before the CSVW sidecars, a CSV carried its provenance on a first line like this.
CSV_META_PREFIX = "# mastic: "


def _csv_header(path: Path, skip: int) -> list[str]:
    """Return the raw header cells of a CSV, as written (pandas renames a repeat to 'x.1')."""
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
    """Return the ``mastic`` metadata of a Parquet or CSV file we wrote ({} if none).

    A CSV's is in its CSVW sidecar (``formats.csvw.read_csv_provenance``); a CSV
    from before the sidecars carries it on a leading ``# mastic:`` line.
    """
    path = Path(path)
    if path.suffix.lower() == ".csv":
        meta = read_csv_provenance(path)
        if meta is not None:
            return meta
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


def numeric_column(
    df: pd.DataFrame, column: str, *, source: str, limit: float | None = None
) -> np.ndarray:
    """Return a column as float, or raise a BadDataError naming the file, column and value.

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
    """Return ``time_s`` as float seconds: numbers, finite, within +-MAX_ABS_S.

    Parameters
    ----------
    df : DataFrame
        The table as read.
    source : str
        The file, for messages.
    increasing : bool
        Also require strictly increasing times (tables of frames; a marker
        track's rate check says it its own way).

    Returns
    -------
    (T,) float, seconds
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
    """Return the ``valid`` column as (T,) bool, or None when the table has none.

    Accepts booleans and the spellings true/false, 1/0, 1.0/0.0 (any case); any
    other cell is a BadDataError naming its row.
    """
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


def read_pose_table(path: str | Path) -> PoseTable:
    """Read a pose table (docs/formats.md) or an OpenSim .mot into SI.

    NaN in a row not marked invalid is refused (BadDataError).
    """
    if Path(path).suffix.lower() == ".mot":
        return read_mot(path)
    source = str(path)
    df = read_table(path)
    time_s = time_column(df, source=source, increasing=True)
    pose_mm = np.column_stack(
        [numeric_column(df, c, source=source, limit=_pose_limit(c)) for c in POSE_COLUMNS]
    )
    valid = valid_column(df, source=source)
    check_finite(pose_mm, POSE_COLUMNS, valid, source=source)
    meta = read_metadata(path)
    return PoseTable(time_s, pose_to_si(pose_mm), valid, source, meta)


def read_lengths_table(path: str | Path, geometry) -> LengthsTable:
    """Read a lengths table (docs/formats.md) in the geometry's muscle order.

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
        # NaN is a dropout (a status, docs/formats.md); inf or 1e300 is bad data.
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
    meta = read_metadata(path)
    return LengthsTable(time_s, lengths, valid, meta)


def _pose_limit(column: str) -> float:
    return MAX_ABS_DEG if unit_of(column) == "deg" else MAX_ABS_MM


def check_finite(values: np.ndarray, columns, valid, *, source: str) -> None:
    """Refuse NaN/inf in rows that are not marked invalid (docs/formats.md: missing values).

    Parameters
    ----------
    values : (T, C) float
        The numbers read, in the file's units.
    columns : sequence of C str
        Their column names, for the message.
    valid : (T,) bool or None
        The rows marked valid (None: all of them).
    source : str
        The file, for the message.
    """
    rows_ok = np.ones(values.shape[0], bool) if valid is None else valid
    bad = ~np.isfinite(values) & rows_ok[:, None]
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise BadDataError(
            f"{source}: column {columns[col]!r} row {row} is NaN or infinite in a row not "
            "marked valid = false"
        )


# Rows per Parquet row group (and per CSV write): bounds the copies made while writing.
ROW_GROUP_ROWS = 1 << 16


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
    schema_meta[b"mastic"] = json.dumps(meta, default=json_default).encode()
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


def write_table(df: pd.DataFrame, path: str | Path, meta: dict) -> Path:
    """Write a table in the format its extension names.

    ``.parquet`` and ``.csv`` take any table; ``.mot`` a pose table, ``.sto`` a
    lengths table and ``.trc`` a marker track, converted to OpenSim's units
    (``formats.opensim``). Which command accepts which is checked up front
    (``check_outputs`` with ``POSE_FORMATS``, ``LENGTHS_FORMATS``, ``MARKER_FORMATS``).
    """
    writers = {
        ".parquet": write_parquet,
        ".csv": write_csv,
        ".mot": write_mot,
        ".sto": write_sto,
        ".trc": write_trc,
    }
    return writers[output_format(path, tuple(writers))](df, path, meta)
