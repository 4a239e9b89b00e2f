"""Tables: output format by extension, safe output paths, atomic writes."""

import os
import stat

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from masticate_cli.errors import BadDataError, UsageError
from masticate_cli.formats.tables import read_metadata, read_pose_table, read_table
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.outputs import atomic_write, check_outputs, check_writable

from .conftest import DATA, one_line_error


def test_csv_output_is_csv_with_the_contract_columns_and_provenance(run, jaw, tmp_path):
    out = tmp_path / "lengths.csv"
    result = run("ik", DATA / "pose_small.csv", "-o", out, "--no-rates")
    assert result.exit_code == 0, result.stderr
    assert not out.read_bytes().startswith(b"PAR1")
    df = pd.read_csv(out, comment="#")
    poses = read_pose_table(DATA / "pose_small.csv")
    expected = leg_lengths(poses.pose, jaw.skull, jaw.mandible) * 1000
    got = df[[f"{m}_mm" for m in jaw.muscles]].to_numpy()
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    assert read_metadata(out)["command"] == "mastic ik"
    assert list(read_table(out).columns) == list(df.columns)


def test_parquet_output_is_parquet(run, tmp_path):
    out = tmp_path / "lengths.parquet"
    assert run("ik", DATA / "pose_small.csv", "-o", out).exit_code == 0
    data = out.read_bytes()
    assert data[:4] == b"PAR1" and data[-4:] == b"PAR1"  # the Parquet magic, both ends
    rows = len((DATA / "pose_small.csv").read_text().splitlines()) - 1
    assert pq.read_table(out).num_rows == rows


@pytest.mark.parametrize("name", ["lengths.txt", "lengths", "lengths.parq"])
def test_unknown_output_extension_is_exit_2_and_writes_nothing(run, tmp_path, name):
    out = tmp_path / name
    line = one_line_error(run("ik", DATA / "pose_small.csv", "-o", out), 2)
    assert ".parquet" in line and ".csv" in line
    assert list(tmp_path.iterdir()) == []


def test_a_fifo_output_is_refused_and_left_a_fifo(run, tmp_path):
    fifo = tmp_path / "out.parquet"
    os.mkfifo(fifo)
    one_line_error(run("ik", DATA / "pose_small.csv", "-o", fifo), 2)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.parquet"]


@pytest.mark.parametrize("device", ["/dev/null", "/dev/full"])
def test_device_files_are_not_writable_outputs(device):
    if not os.path.exists(device):
        pytest.skip(f"{device} absent")
    with pytest.raises(UsageError, match="not a regular file"):
        check_writable(device)
    assert stat.S_ISCHR(os.stat(device).st_mode)


def test_output_equal_to_the_input_is_refused_before_reading(run, tmp_path):
    src = tmp_path / "truth.csv"
    src.write_bytes((DATA / "pose_small.csv").read_bytes())
    before = src.read_bytes()
    os.symlink(src, tmp_path / "alias.csv")
    for spelling in (src, tmp_path / "." / "truth.csv", tmp_path / "alias.csv"):
        line = one_line_error(run("ik", src, "-o", spelling), 2)
        assert "input" in line
    assert src.read_bytes() == before


def test_two_outputs_of_one_command_may_not_be_the_same_file(run, tmp_path):
    out = tmp_path / "l.csv"
    one_line_error(run("ik", DATA / "pose_small.csv", "-o", out, "--summary", out), 2)
    assert not out.exists()


def test_check_outputs_names_the_option():
    with pytest.raises(UsageError, match="--series"):
        check_outputs({"-o": "a.parquet", "--series": "a.parquet"})


def test_a_failed_write_leaves_neither_target_nor_temporary(tmp_path):
    target = tmp_path / "t.csv"
    with pytest.raises(RuntimeError), atomic_write(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_an_existing_output_is_replaced_only_on_success(tmp_path):
    target = tmp_path / "t.csv"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_write(target) as tmp:
        tmp.write_text("new")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    with atomic_write(target) as tmp:
        tmp.write_text("new")
    assert target.read_text() == "new"


def test_metadata_that_is_not_a_json_object_is_bad_data(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("# mastic: [1, 2]\ntime_s\n0\n")
    with pytest.raises(BadDataError, match="not a JSON object"):
        read_metadata(p)
    p.write_text("# mastic: {nope\ntime_s\n0\n")
    with pytest.raises(BadDataError, match="not valid JSON"):
        read_metadata(p)
    p.write_text('# mastic: {"a": 1}\ntime_s\n0\n')
    assert read_metadata(p) == {"a": 1}
