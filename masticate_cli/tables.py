"""Reading and writing the tables of CONTRACT.md: Parquet out, Parquet or CSV in.

Every Parquet file written carries schema metadata under the key ``mastic``
(JSON: tool version, command and options, geometry, settings) and the unit of
each column in its field metadata. Files are written to a temporary name in
the target folder and renamed, so no half-written file is ever left.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from . import __version__
from .columns import POSE_COLUMNS, TIME, VALID, pose_to_si, unit_of
from .errors import BadDataError


def read_table(path: str | Path, columns: list[str] | None = None) -> pd.DataFrame:
    """A Parquet or CSV file as a DataFrame; any failure is a BadDataError naming the file.

    ``columns``: read only those of these a Parquet file has (the rest are not loaded).
    """
    path = Path(path)
    if not path.is_file():
        raise BadDataError(f"{path}: no such file")
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            if columns is not None:
                present = set(pq.read_schema(path).names)
                columns = [c for c in columns if c in present]
            df = pq.read_table(path, columns=columns).to_pandas(
                split_blocks=True, self_destruct=True
            )
        elif path.suffix.lower() in (".csv", ".txt"):
            df = pd.read_csv(path)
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
        return [str(c) for c in pd.read_csv(path, nrows=0).columns]
    except (
        pa.ArrowException,
        pd.errors.ParserError,
        pd.errors.EmptyDataError,
        OSError,
        UnicodeDecodeError,
        ValueError,
    ) as exc:
        raise BadDataError(f"{path}: cannot read table ({exc})") from None


def read_metadata(path: str | Path) -> dict:
    """The ``mastic`` metadata of a Parquet file we wrote ({} if none)."""
    meta = pq.read_schema(path).metadata or {}
    raw = meta.get(b"mastic")
    return json.loads(raw) if raw else {}


def numeric_column(df: pd.DataFrame, column: str, *, source: str) -> np.ndarray:
    """A column as float, or a BadDataError naming the file, column and bad value."""
    if column not in df.columns:
        raise BadDataError(f"{source}: missing column {column!r}")
    values = pd.to_numeric(df[column], errors="coerce")
    bad = values.isna() & df[column].notna()
    if bad.any():
        row = int(np.flatnonzero(bad.to_numpy())[0])
        raise BadDataError(
            f"{source}: column {column!r} row {row} is not a number: {df[column].iloc[row]!r}"
        )
    return values.to_numpy(dtype=float)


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


def read_pose_table(path: str | Path) -> PoseTable:
    """Read a pose table (CONTRACT.md); NaN in a row not marked invalid is refused."""
    source = str(path)
    df = read_table(path)
    time_s = numeric_column(df, TIME, source=source)
    pose_mm = np.column_stack([numeric_column(df, c, source=source) for c in POSE_COLUMNS])
    valid = valid_column(df, source=source)
    check_finite(pose_mm, POSE_COLUMNS, valid, source=source)
    if not np.all(np.isfinite(time_s)):
        raise BadDataError(f"{source}: column 'time_s' has NaN or infinite values")
    if time_s.size > 1 and np.any(np.diff(time_s) <= 0):
        row = int(np.flatnonzero(np.diff(time_s) <= 0)[0]) + 1
        raise BadDataError(f"{source}: time_s is not strictly increasing at row {row}")
    meta = read_metadata(path) if Path(path).suffix.lower() == ".parquet" else {}
    return PoseTable(time_s, pose_to_si(pose_mm), valid, source, meta)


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


def atomic_path(path: str | Path):
    """A temporary path beside ``path``, to be renamed onto it when complete."""
    path = Path(path)
    if path.is_dir():
        raise BadDataError(f"{path}: is a folder; give a file name for the output")
    if path.parent and not path.parent.exists():
        raise BadDataError(f"{path}: folder {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    os.close(fd)
    return Path(tmp)


def commit_file(tmp: Path, path: str | Path) -> None:
    # mkstemp makes the file private; give it the permissions a plain open() would.
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)
    os.replace(tmp, path)


def write_parquet(df: pd.DataFrame | pa.Table, path: str | Path, meta: dict) -> Path:
    """Write ``df`` (a DataFrame or an Arrow table) with column units and metadata, atomically."""
    path = Path(path)
    table = df if isinstance(df, pa.Table) else pa.Table.from_pandas(df, preserve_index=False)
    fields = [
        f.with_metadata({"unit": unit_of(f.name)}) if unit_of(f.name) else f for f in table.schema
    ]
    schema_meta = dict(table.schema.metadata or {})
    schema_meta[b"mastic"] = json.dumps(meta, default=_json_default).encode()
    table = table.cast(pa.schema(fields, metadata=schema_meta))
    tmp = atomic_path(path)
    try:
        pq.write_table(table, tmp)
        commit_file(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_text(text: str, path: str | Path) -> Path:
    tmp = atomic_path(path)
    try:
        tmp.write_text(text)
        commit_file(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return Path(path)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
