"""Helpers shared by the test layers (core, stages, cli): paths, random poses, error shape."""

import csv
import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"


def random_poses(n, seed=0, *, pos_mm=10.0, ang_deg=15.0, centre=None):
    """Random poses (n, 6), SI, in a box around ``centre`` (default: the closed pose)."""
    rng = np.random.default_rng(seed)
    X = np.column_stack(
        [
            rng.uniform(-pos_mm, pos_mm, (n, 3)) / 1000,
            np.deg2rad(rng.uniform(-ang_deg, ang_deg, (n, 3))),
        ]
    )
    return X if centre is None else X + centre


def one_line_error(result, code):
    """The failure shape of docs/formats.md: exit code, one stderr line, no traceback."""
    assert result.exit_code == code, (result.exit_code, result.stdout, result.stderr)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    return lines[0]


def check_plain_csv(path):
    """Read ``path`` with the three readers, no options; return its header."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert not header[0].startswith("#"), f"{path}: the first line is not the header"
    assert all(len(r) == len(header) for r in rows), f"{path}: rows of unequal length"
    df = pd.read_csv(path)
    assert list(df.columns) == header and len(df) == len(rows) - 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # genfromtxt warns when a row has other cells
        array = np.genfromtxt(path, names=True, delimiter=",")
    assert len(array.dtype.names) == len(header)
    assert np.atleast_1d(array).shape == (len(rows) - 1,)
    numeric = [c for c in header if df[c].dtype.kind in "fi"]
    for c, name in zip(header, array.dtype.names, strict=True):
        if c in numeric:  # the same numbers whichever reader
            np.testing.assert_array_equal(np.atleast_1d(array)[name], df[c].to_numpy(float))
    return df


def check_sidecar(path, df):
    """The CSVW sidecar: context, url, one column description per column, units, provenance."""
    from masticate_cli.columns import unit_of
    from masticate_cli.formats.csvw import (
        CSVW_CONTEXT,
        PROVENANCE_KEY,
        UNIT_KEY,
        read_csv_provenance,
        sidecar_path,
    )

    doc = json.loads(sidecar_path(path).read_text(encoding="utf-8"))
    assert doc["@context"] == CSVW_CONTEXT
    assert doc["url"] == path.name  # relative: the pair can be moved together
    cols = doc["tableSchema"]["columns"]
    assert [c["titles"] for c in cols] == list(df.columns)
    for c in cols:
        assert {"name", "titles", "datatype"} <= set(c)
        assert all(ch.isalnum() or ch in "_%" for ch in c["name"]), c["name"]
        if c["datatype"] in ("number", "integer"):
            assert c[UNIT_KEY] == (unit_of(c["titles"]) or "1")
    assert doc[PROVENANCE_KEY] == read_csv_provenance(path)
    assert doc[PROVENANCE_KEY]["tool"] == "mastic"
