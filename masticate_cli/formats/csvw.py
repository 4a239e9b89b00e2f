"""Plain CSV out, with its provenance and units in a W3C CSVW sidecar.

Every CSV a command writes starts with its header row, so ``pandas.read_csv``,
``numpy.genfromtxt(names=True, delimiter=",")``, the ``csv`` module and
spreadsheets read it with no options. What a Parquet file keeps in its schema
(the ``mastic`` provenance JSON, each column's unit) goes beside the CSV in a
"CSV on the Web" metadata file, ``<name>.csv-metadata.json`` (W3C, *Metadata
Vocabulary for Tabular Data*): ``url`` names the CSV, ``tableSchema.columns``
gives each column's ``name``, ``titles``, ``datatype`` and its unit under
``schema:unitText`` (schema.org, a prefix of CSVW's initial context), and the
provenance is the common property ``mastic:provenance``. The two files are
written as a pair (``outputs.atomic_write_pair``); ``read_csv_provenance`` is
the one reader of that provenance. See docs/formats.md.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from urllib.parse import quote

import pandas as pd

from ..columns import unit_of
from ..errors import BadDataError
from ..outputs import SIDECAR_SUFFIX, atomic_write_pair, sidecar_path
from ..provenance import json_default

CSVW_CONTEXT = "http://www.w3.org/ns/csvw"
PROVENANCE_KEY = "mastic:provenance"
UNIT_KEY = "schema:unitText"
# A dimensionless number (a count, a ratio): UCUM's unity, so every number has a unit.
UNITY = "1"
# Rows per write: bounds the text held in memory for a long table.
CSV_CHUNK_ROWS = 1 << 16
# What a free-text cell may not hold, so that genfromtxt (which knows no quoting)
# splits every row into the same cells; the Parquet table keeps the exact text.
TEXT_REPLACEMENTS = {",": ";", "\r": " ", "\n": " ", '"': "'"}


def _datatype(values: pd.Series) -> str | dict:
    """CSVW datatype of a column as pandas writes it (booleans as True/False)."""
    kind = values.dtype.kind
    if kind == "b" or isinstance(values.dtype, pd.BooleanDtype):
        return {"base": "boolean", "format": "True|False"}
    if pd.api.types.is_integer_dtype(values.dtype):
        return "integer"
    if kind == "f":
        return "number"
    if kind == "M":
        return "datetime"
    return "string"


def csvw_name(title: str) -> str:
    """Return a column's CSVW ``name``: letters, digits and ``_``, anything else %-encoded."""
    name = quote(title, safe="_").replace(".", "%2E").replace("-", "%2D").replace("~", "%7E")
    return "%5F" + name[1:] if name.startswith("_") else name


def csvw_metadata(df: pd.DataFrame, csv_name: str, meta: dict | None) -> dict:
    """Build the CSVW description of a table written as ``csv_name``.

    Parameters
    ----------
    df : DataFrame
        The table, as it will be written.
    csv_name : str
        The CSV's file name; the sidecar lies beside it, so ``url`` is relative.
    meta : dict or None
        The ``mastic`` provenance (the same JSON a Parquet file carries).

    Returns
    -------
    dict
        JSON-ready: ``@context``, ``url``, ``dialect``, ``tableSchema.columns`` and
        ``mastic:provenance``.
    """
    columns = []
    for title in map(str, df.columns):
        datatype = _datatype(df[title])
        column = {"name": csvw_name(title), "titles": title, "datatype": datatype}
        unit = unit_of(title) or (UNITY if datatype in ("number", "integer") else "")
        if unit:
            column[UNIT_KEY] = unit
        if datatype == "string":
            column["dc:description"] = "free text; commas written as ';'"
        columns.append(column)
    doc = {
        "@context": CSVW_CONTEXT,
        "url": csv_name,
        "dialect": {"header": True, "delimiter": ","},
        "null": "",
        "tableSchema": {"columns": columns},
    }
    if meta is not None:
        doc["dc:creator"] = f"{meta.get('tool', 'mastic')} {meta.get('version', '')}".strip()
        doc[PROVENANCE_KEY] = meta
    return doc


def _plain_text(df: pd.DataFrame) -> pd.DataFrame:
    """Return the table with free-text cells free of commas, quotes and line breaks."""
    text = [c for c in df.columns if _datatype(df[c]) == "string"]
    if not text:
        return df
    df = df.copy()
    for c in text:
        cells = df[c].astype("string")
        for old, new in TEXT_REPLACEMENTS.items():
            cells = cells.str.replace(old, new, regex=False)
        df[c] = cells
    return df


def write_csv(
    df: pd.DataFrame, path: str | Path, meta: dict | None, *, float_format: str | None = None
) -> Path:
    """Write a table as a plain CSV and its CSVW sidecar, atomically and as a pair.

    The one writer of every CSV a command writes: header row first, full float
    precision (values round-trip exactly) unless ``float_format`` says less,
    empty cells for NaN, ``True``/``False`` for booleans.

    Parameters
    ----------
    df : DataFrame
        The table; its column names carry their units (``columns.unit_of``).
    path : str or Path
        The CSV; the sidecar is ``sidecar_path(path)``.
    meta : dict or None
        The ``mastic`` provenance (``provenance.provenance``); None: the sidecar
        holds the columns only.
    float_format : str, optional
        A printf format for floats (``"%.4f"``), for tables meant to be read by eye.

    Returns
    -------
    Path
        The CSV.
    """
    path = Path(path)
    doc = csvw_metadata(df, path.name, meta)
    plain = _plain_text(df)
    with atomic_write_pair([path, sidecar_path(path)]) as (tmp_csv, tmp_json):
        with open(tmp_csv, "w", newline="", encoding="utf-8") as fh:
            plain.to_csv(fh, index=False, chunksize=CSV_CHUNK_ROWS, float_format=float_format)
        tmp_json.write_text(
            json.dumps(doc, default=json_default, indent=1) + "\n", encoding="utf-8"
        )
    return path


def read_csv_provenance(path: str | Path) -> dict | None:
    """Return the ``mastic`` provenance of a CSV from its CSVW sidecar (None: no sidecar).

    Parameters
    ----------
    path : str or Path
        The CSV.

    Returns
    -------
    dict or None
        The JSON that a Parquet file of the same table carries under ``mastic``;
        None when the CSV has no sidecar or the sidecar holds no provenance.

    Raises
    ------
    BadDataError
        A sidecar that is not JSON, or that describes other columns than the
        CSV's header (the sidecar of another table). Its ``url`` may name another
        file: a pair renamed together still belongs together.
    """
    path = Path(path)
    side = sidecar_path(path)
    if not side.is_file():
        return None
    try:
        doc = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or type(exc).__name__
        raise BadDataError(f"{side}: not a readable CSVW metadata file ({reason})") from None
    if not isinstance(doc, dict):
        raise BadDataError(f"{side}: not a CSVW metadata file (not a JSON object)")
    _check_columns(doc, path, side)
    meta = doc.get(PROVENANCE_KEY)
    if meta is None:
        return None
    if not isinstance(meta, dict):
        raise BadDataError(f"{side}: its {PROVENANCE_KEY!r} is not a JSON object")
    return meta


def _check_columns(doc: dict, path: Path, side: Path) -> None:
    """Refuse a sidecar whose column titles are not the CSV's header, in order."""
    columns = (doc.get("tableSchema") or {}).get("columns")
    if not isinstance(columns, list):
        return  # a hand-written sidecar without a schema: nothing to compare
    titles = [c.get("titles") if isinstance(c, dict) else None for c in columns]
    try:
        with open(path, newline="", encoding="utf-8", errors="replace") as fh:
            header = next(csv.reader(fh), [])
    except OSError as exc:
        raise BadDataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if titles != header:
        raise BadDataError(
            f"{side}: describes other columns than {path.name} has (the sidecar of "
            f"{doc.get('url', 'another table')!r}?); remove it or write the table again"
        )


def csv_units(path: str | Path) -> dict[str, str]:
    """Return each column's unit from a CSV's sidecar ({} without one); for readers and tests."""
    side = sidecar_path(path)
    if not side.is_file():
        return {}
    doc = json.loads(side.read_text(encoding="utf-8"))
    cols = doc.get("tableSchema", {}).get("columns", [])
    return {c["titles"]: c.get(UNIT_KEY, "") for c in cols if isinstance(c, dict)}


__all__ = [
    "CSVW_CONTEXT",
    "PROVENANCE_KEY",
    "SIDECAR_SUFFIX",
    "UNIT_KEY",
    "csv_units",
    "csvw_metadata",
    "read_csv_provenance",
    "sidecar_path",
    "write_csv",
]
