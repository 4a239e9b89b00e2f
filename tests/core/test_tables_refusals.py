"""Hostile pose and lengths tables: refused at the reader in one line, nothing written.

Issue 14: duplicate column names, date/time and boolean columns read as
numbers, a time of 1e300, implausible pose values (1e300 gave inf lengths in
rows marked valid and 12 RuntimeWarnings), malformed ``mastic`` metadata.
"""

import json
import warnings

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from masticate_cli.columns import POSE_COLUMNS, length_columns, pose_to_si
from masticate_cli.kinematics.geometry import load_geometry
from masticate_cli.kinematics.legs import leg_lengths

from .conftest import DATA, one_line_error


@pytest.fixture
def pose_df():
    return pd.read_csv(DATA / "pose_small.csv")


@pytest.fixture
def lengths(run, tmp_path):
    """A lengths table written by ``mastic ik`` (Parquet, with provenance)."""
    out = tmp_path / "lengths.parquet"
    assert run("ik", DATA / "pose_small.csv", "-o", out, "--no-rates").exit_code == 0
    return out


def ik_refuses(run, tmp_path, src):
    out = tmp_path / "out.parquet"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a numpy warning would reach the user
        result = run("ik", src, "-o", out)
    line = one_line_error(result, 1)
    assert "internal error" not in line and "Warning" not in line
    assert not out.exists()
    return line


def fk_refuses(run, tmp_path, src):
    out = tmp_path / "fk.parquet"
    line = one_line_error(run("fk", src, "-o", out, "--guess", "rest"), 1)
    assert "internal error" not in line
    assert not out.exists()
    return line


# ------------------------------------------------------------- duplicate columns


def test_a_second_pose_column_of_one_name_in_a_csv_is_refused(run, tmp_path):
    head, body = (DATA / "pose_small.csv").read_text().split("\n", 1)
    src = tmp_path / "pose.csv"
    src.write_text(head.replace("y_mm", "x_mm") + "\n" + body)  # two x_mm, no y_mm
    assert "'x_mm' appears twice" in ik_refuses(run, tmp_path, src)


def test_a_duplicate_column_after_a_comment_line_is_refused(run, tmp_path, pose_df):
    src = tmp_path / "pose.csv"
    df = pose_df.assign(extra=1.0)
    text = df.to_csv(index=False).replace("extra", "x_mm", 1)
    src.write_text('# mastic: {"tool": "mastic"}\n' + text)
    assert "'x_mm' appears twice" in ik_refuses(run, tmp_path, src)


def test_a_duplicate_column_in_parquet_is_refused(run, tmp_path, pose_df):
    arrays = [pa.array(pose_df[c]) for c in pose_df.columns] + [pa.array(pose_df["z_mm"] + 1)]
    src = tmp_path / "pose.parquet"
    pq.write_table(pa.Table.from_arrays(arrays, names=[*pose_df.columns, "z_mm"]), src)
    assert "'z_mm' appears twice" in ik_refuses(run, tmp_path, src)


def test_a_duplicate_length_column_is_refused(run, tmp_path, lengths):
    df = pd.read_parquet(lengths)
    src = tmp_path / "l.csv"
    text = df.to_csv(index=False)
    head, body = text.split("\n", 1)
    src.write_text(head.replace("pterygoid_r_mm", "pterygoid_l_mm") + "\n" + body)
    assert "'pterygoid_l_mm' appears twice" in fk_refuses(run, tmp_path, src)


# ------------------------------------------------------------- time and types


def test_a_timestamp_time_column_is_not_read_as_nanoseconds(run, tmp_path, pose_df):
    df = pose_df.assign(time_s=pd.date_range("2026-01-01", periods=len(pose_df), freq="4ms"))
    src = tmp_path / "pose.parquet"
    df.to_parquet(src)
    line = ik_refuses(run, tmp_path, src)
    assert "'time_s'" in line and "dates/times" in line


def test_date_strings_in_time_s_are_refused(run, tmp_path, pose_df):
    df = pose_df.assign(time_s=[f"2026-01-01 00:00:{k:02d}" for k in range(len(pose_df))])
    src = tmp_path / "pose.csv"
    df.to_csv(src, index=False)
    assert "'time_s'" in ik_refuses(run, tmp_path, src)


def test_a_time_of_1e300_is_refused(run, tmp_path, pose_df):
    df = pose_df.copy()
    df.loc[len(df) - 1, "time_s"] = 1e300
    src = tmp_path / "pose.csv"
    df.to_csv(src, index=False)
    line = ik_refuses(run, tmp_path, src)
    assert "'time_s'" in line and "plausible" in line


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_boolean_length_columns_are_not_read_as_0_and_1_mm(run, tmp_path, lengths, fmt):
    df = pd.read_parquet(lengths)
    df["masseter_l_mm"] = df["masseter_l_mm"] > df["masseter_l_mm"].median()
    src = tmp_path / f"l.{fmt}"
    df.to_csv(src, index=False) if fmt == "csv" else df.to_parquet(src)
    line = fk_refuses(run, tmp_path, src)
    assert "'masseter_l_mm'" in line and "true/false" in line


def test_a_boolean_pose_column_is_refused(run, tmp_path, pose_df):
    src = tmp_path / "pose.csv"
    pose_df.assign(beta_deg=pose_df.beta_deg > 0).to_csv(src, index=False)
    assert "'beta_deg'" in ik_refuses(run, tmp_path, src)


# ------------------------------------------------------------- implausible values


@pytest.mark.parametrize(
    "column, value",
    [("x_mm", 1e300), ("z_mm", -2e6), ("beta_deg", 1e300), ("alpha_deg", 2e4), ("y_mm", np.inf)],
)
def test_implausible_pose_values_are_refused_naming_column_and_row(
    run, tmp_path, pose_df, column, value
):
    df = pose_df.copy()
    df.loc[7, column] = value
    src = tmp_path / "pose.csv"
    df.to_csv(src, index=False)
    line = ik_refuses(run, tmp_path, src)  # one line: no RuntimeWarning either
    assert f"'{column}'" in line and "row 7" in line and "plausible" in line


def test_an_implausible_value_is_refused_even_in_a_row_marked_invalid(run, tmp_path, pose_df):
    df = pose_df.assign(valid=True)
    df.loc[3, "valid"] = False
    df.loc[3, "x_mm"] = 1e300
    src = tmp_path / "pose.csv"
    df.to_csv(src, index=False)
    assert "row 3" in ik_refuses(run, tmp_path, src)
    df.loc[3, "x_mm"] = np.nan  # NaN there is the contract's missing value
    df.to_csv(src, index=False)
    assert run("ik", src, "-o", tmp_path / "ok.parquet").exit_code == 0
    got = pd.read_parquet(tmp_path / "ok.parquet")
    assert got["valid"].tolist() == df["valid"].tolist()
    assert got.filter(regex=r"_mm$").iloc[3].isna().all()
    assert got.filter(regex=r"_mm$").drop(index=3).notna().all().all()


def test_the_bounds_leave_large_but_plausible_values_alone(run, tmp_path, pose_df):
    df = pose_df.copy()
    df["time_s"] += 1.7e9  # Unix-epoch seconds
    src = tmp_path / "pose.csv"
    df.to_csv(src, index=False)
    result = run("ik", src, "-o", tmp_path / "ok.parquet")
    assert result.exit_code == 0, result.stderr
    got = pd.read_parquet(tmp_path / "ok.parquet")
    np.testing.assert_array_equal(got["time_s"], df["time_s"])  # not rounded or shifted
    X = pose_to_si(df[list(POSE_COLUMNS)].to_numpy())
    jaw = load_geometry()
    np.testing.assert_allclose(
        got[length_columns(jaw.muscles)],
        leg_lengths(X, jaw.skull, jaw.mandible) * 1000,
        rtol=1e-12,
    )


# ------------------------------------------------------------- metadata


def _with_metadata(src, dst, raw: bytes):
    table = pq.read_table(src)
    meta = dict(table.schema.metadata or {})
    meta[b"mastic"] = raw
    pq.write_table(table.replace_schema_metadata(meta), dst)


@pytest.mark.parametrize("geometry", ['"abc"', "[1, 2]", "3", '{"fingerprint": 5}'])
def test_fk_warns_about_an_unreadable_geometry_in_metadata_and_solves(
    run, tmp_path, lengths, geometry
):
    src = tmp_path / "odd.parquet"
    _with_metadata(lengths, src, f'{{"geometry": {geometry}}}'.encode())
    out = tmp_path / "fk.parquet"
    result = run("fk", src, "-o", out, "--guess", "rest")
    assert result.exit_code == 0, result.stderr
    assert "no readable geometry fingerprint" in result.stderr
    assert "internal error" not in result.stderr
    fk = pd.read_parquet(out)
    truth = pd.read_csv(DATA / "pose_small.csv")
    np.testing.assert_allclose(fk[list(POSE_COLUMNS)], truth[list(POSE_COLUMNS)], atol=1e-6)


@pytest.mark.parametrize("raw", [b"[1, 2]", b'"text"', b"{nope", b"\xff\xfe"])
def test_metadata_that_is_not_a_json_object_is_one_line(run, tmp_path, lengths, raw):
    src = tmp_path / "odd.parquet"
    _with_metadata(lengths, src, raw)
    line = fk_refuses(run, tmp_path, src)
    assert "'mastic' metadata" in line


def test_a_well_formed_fingerprint_mismatch_still_warns(run, tmp_path, lengths):
    src = tmp_path / "other.parquet"
    _with_metadata(lengths, src, json.dumps({"geometry": {"fingerprint": "0" * 16}}).encode())
    result = run("fk", src, "-o", tmp_path / "fk.parquet", "--guess", "rest")
    assert result.exit_code == 0 and "computed for geometry 0000" in result.stderr


@pytest.mark.parametrize("command", ["fk", "harmonics"])
def test_a_time_of_1e300_in_a_lengths_table_is_refused(run, tmp_path, lengths, command):
    df = pd.read_parquet(lengths)
    df.loc[10, "time_s"] = 1e300
    src = tmp_path / "l.csv"
    df.to_csv(src, index=False)
    out = tmp_path / "out.parquet"
    line = one_line_error(run(command, src, "-o", out), 1)
    assert "'time_s' row 10" in line and "plausible" in line
    assert not out.exists()


def test_fk_of_a_csv_without_its_sidecar_says_the_geometry_is_unchecked(run, tmp_path, lengths):
    df = pd.read_parquet(lengths)
    bare = tmp_path / "bare.csv"
    df.to_csv(bare, index=False)  # a CSV written by hand: no .csv-metadata.json beside it
    result = run("fk", bare, "-o", tmp_path / "fk.parquet", "--guess", "rest")
    assert result.exit_code == 0, result.stderr
    assert "bare.csv-metadata.json beside it" in result.stderr and "not checked" in result.stderr
