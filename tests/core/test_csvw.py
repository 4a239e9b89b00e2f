"""Plain CSV with a CSVW sidecar: the pair written together, the provenance read back."""

import json

import numpy as np
import pandas as pd
import pytest

from masticate_cli import outputs
from masticate_cli.errors import BadDataError
from masticate_cli.formats.csvw import (
    csv_units,
    csvw_name,
    read_csv_provenance,
    sidecar_path,
    write_csv,
)
from masticate_cli.formats.tables import read_metadata, read_table

from ..helpers import check_plain_csv, check_sidecar, one_line_error

META = {
    "tool": "mastic",
    "version": "0",
    "command": "mastic test",
    "geometry": {"fingerprint": "ab"},
}


def _table():
    return pd.DataFrame(
        {
            "time_s": [0.0, 0.004],
            "x_mm": [1.0, np.nan],
            "margin_pct": [10.0, 20.0],
            "frames": np.array([3, 4], dtype=np.int64),
            "valid": [True, False],
            "reason": ["a, b", 'said "no"\nthen'],
        }
    )


def test_the_csv_is_plain_and_the_sidecar_says_units_types_and_provenance(tmp_path):
    path = write_csv(_table(), tmp_path / "t.csv", META)
    df = check_plain_csv(path)
    check_sidecar(path, df)
    assert read_csv_provenance(path) == META
    assert read_metadata(path) == META
    units = csv_units(path)
    assert units == {
        "time_s": "s",
        "x_mm": "mm",
        "margin_pct": "%",
        "frames": "1",
        "valid": "",
        "reason": "",
    }
    doc = json.loads(sidecar_path(path).read_text())
    types = {c["titles"]: c["datatype"] for c in doc["tableSchema"]["columns"]}
    assert types["valid"] == {"base": "boolean", "format": "True|False"}
    assert types["frames"] == "integer" and types["reason"] == "string"


def test_numbers_round_trip_exactly_and_text_keeps_one_cell(tmp_path):
    table = _table()
    table["time_s"] = [1 / 3, np.pi]
    path = write_csv(table, tmp_path / "t.csv", META)
    back = read_table(path)
    np.testing.assert_array_equal(back["time_s"], table["time_s"])
    assert list(back["reason"]) == ["a; b", "said 'no' then"]  # the Parquet keeps the exact text


def test_a_pair_renamed_together_keeps_its_provenance(tmp_path):
    path = write_csv(_table(), tmp_path / "t.csv", META)
    moved = tmp_path / "renamed.csv"
    path.rename(moved)
    sidecar_path(path).rename(sidecar_path(moved))  # its url still says t.csv
    assert read_csv_provenance(moved) == META


def test_column_names_are_csvw_names_percent_encoded():
    assert csvw_name("Jaw:CH1_x") == "Jaw%3ACH1_x"
    assert csvw_name("_a.b-c") == "%5Fa%2Eb%2Dc"


def test_a_failure_while_writing_leaves_neither_file(tmp_path, monkeypatch):
    path = tmp_path / "t.csv"

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pd.DataFrame, "to_csv", broken)
    with pytest.raises(OSError):
        write_csv(_table(), path, META)
    assert list(tmp_path.iterdir()) == []


def test_a_failed_second_rename_removes_the_first_file(tmp_path, monkeypatch):
    path = tmp_path / "t.csv"
    real = outputs.os.replace
    calls = []

    def replace(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(13, "Permission denied")
        real(src, dst)

    monkeypatch.setattr(outputs.os, "replace", replace)
    with pytest.raises(OSError):
        write_csv(_table(), path, META)
    assert list(tmp_path.iterdir()) == []  # not the CSV without its sidecar


def test_no_sidecar_is_no_provenance_and_a_foreign_sidecar_is_refused(tmp_path):
    path = tmp_path / "t.csv"
    _table().to_csv(path, index=False)
    assert read_csv_provenance(path) is None and read_metadata(path) == {}
    other = write_csv(_table().drop(columns="reason"), tmp_path / "other.csv", META)
    sidecar_path(other).rename(sidecar_path(path))  # the sidecar of another table
    with pytest.raises(BadDataError, match=r"describes other columns than t\.csv"):
        read_csv_provenance(path)
    sidecar_path(path).write_text("{not json")
    with pytest.raises(BadDataError, match="not a readable CSVW metadata file"):
        read_csv_provenance(path)


def test_a_csv_whose_sidecar_cannot_be_written_is_refused_before_any_work(run, tmp_path):
    long_name = tmp_path / ("a" * 244 + ".csv")  # fits; its sidecar's name does not
    line = one_line_error(run("ik", "-o", long_name), 2)
    assert "too long for its sidecar" in line
    blocked = tmp_path / "l.csv"
    sidecar_path(blocked).mkdir()  # a folder in the sidecar's place
    line = one_line_error(run("ik", "-o", blocked), 1)
    assert "l.csv-metadata.json: is a folder" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.csv-metadata.json"]
