"""The IK stage: pose tables in, lengths tables out (docs/formats.md)."""

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from masticate_cli.columns import POSE_COLUMNS, length_columns, pose_from_si, pose_to_si
from masticate_cli.errors import BadDataError
from masticate_cli.kinematics.legs import leg_lengths, length_rates
from masticate_cli.stages.ik import run as ik
from masticate_cli.track import PoseTable

from .conftest import DATA, one_line_error
from .test_kinematics import analytic_trajectory


def write_pose_csv(path, t, X, valid=None):
    df = pd.DataFrame(pose_from_si(X), columns=list(POSE_COLUMNS))
    df.insert(0, "time_s", t)
    if valid is not None:
        df["valid"] = valid
    df.to_csv(path, index=False)
    return path


def test_lengths_table_has_contract_columns_units_and_metadata(jaw, tmp_path):
    out = tmp_path / "lengths.parquet"
    ik(DATA / "pose_small.csv", out)
    table = pq.read_table(out)
    names = length_columns(jaw.muscles)
    assert table.column_names[:7] == ["time_s", *names]
    assert table.schema.field(names[0]).metadata[b"unit"] == b"mm"
    assert table.schema.field("pterygoid_l_mm_s").metadata[b"unit"] == b"mm/s"
    meta = json.loads(table.schema.metadata[b"mastic"])
    assert meta["command"] == "mastic ik"
    assert meta["geometry"]["fingerprint"] == jaw.fingerprint
    assert "[[muscle]]" in meta["geometry"]["content"]
    assert meta["ik"]["differentiator"]["window_samples"] == 15


def test_lengths_equal_ik_of_the_file_poses(jaw, tmp_path):
    out = tmp_path / "l.parquet"
    ik(DATA / "pose_small.csv", out)
    poses = pd.read_csv(DATA / "pose_small.csv")
    X = np.column_stack([poses[c] for c in POSE_COLUMNS]) * ([1e-3] * 3 + [np.pi / 180] * 3)
    got = pd.read_parquet(out)[length_columns(jaw.muscles)].to_numpy()
    np.testing.assert_allclose(got, leg_lengths(X, jaw.skull, jaw.mandible) * 1000, atol=1e-9)


def test_speed_and_acceleration_follow_the_analytic_trajectory(jaw, tmp_path):
    fs = 250.0
    t = np.arange(0, 2, 1 / fs)
    X, Xd, Xdd = analytic_trajectory(t)
    out = tmp_path / "l.parquet"
    ik(write_pose_csv(tmp_path / "p.csv", t, X), out)
    df = pd.read_parquet(out)
    speed, accel = length_rates(X, Xd, Xdd, jaw.skull, jaw.mandible)
    inner = slice(10, -10)
    got_v = df[[f"{m}_mm_s" for m in jaw.muscles]].to_numpy()
    got_a = df[[f"{m}_mm_s2" for m in jaw.muscles]].to_numpy()
    # File values are rounded to 1e-6 mm/deg; errors stay well below 0.1 mm/s, 5 mm/s^2.
    assert np.max(np.abs(got_v[inner] - speed[inner] * 1000)) < 0.05
    assert np.max(np.abs(got_a[inner] - accel[inner] * 1000)) < 5.0


def test_invalid_rows_carry_nan_lengths_and_the_valid_column(jaw, tmp_path):
    t = np.arange(60) / 250
    X, _, _ = analytic_trajectory(t)
    valid = np.ones(60, bool)
    valid[30:33] = False
    X[30:33] = np.nan
    out = tmp_path / "l.parquet"
    report = ik(write_pose_csv(tmp_path / "p.csv", t, X, valid), out)
    df = pd.read_parquet(out)
    assert df["valid"].tolist() == valid.tolist()
    assert df.loc[~valid, length_columns(jaw.muscles)].isna().all().all()
    assert df.loc[valid, length_columns(jaw.muscles)].notna().all().all()
    assert report.summary["invalid_frames"] == 3


def test_generic_platform_runs_through_the_same_stage(hexapod, tmp_path):
    t = np.arange(40) / 100
    X = hexapod.rest_pose + 0.01 * np.sin(t)[:, None] * [1, 1, 1, 1, 1, 1]
    out = tmp_path / "l.parquet"
    ik(write_pose_csv(tmp_path / "p.csv", t, X), out, config="configs/hexapod_generic.toml")
    got = pd.read_parquet(out)[length_columns(hexapod.muscles)].to_numpy()
    np.testing.assert_allclose(
        got, leg_lengths(X, hexapod.skull, hexapod.mandible) * 1000, atol=1e-6
    )


def test_ik_with_no_argument_uses_the_bundled_pose_table(run, tmp_path):
    out = tmp_path / "l.parquet"
    result = run("ik", "-o", out)
    assert result.exit_code == 0, result.stderr
    assert str(out) in result.stdout and "temporalis" in result.stdout
    assert len(pd.read_parquet(out)) == 1000


@pytest.mark.parametrize(
    "content, message",
    [
        ("time_s,x_mm,y_mm,z_mm,gamma_deg,beta_deg\n0,0,0,0,0,0\n", "missing column 'alpha_deg'"),
        (
            "time_s,x_mm,y_mm,z_mm,gamma_deg,beta_deg,alpha_deg\n0,0,0,0,0,0,0\n0.004,0,,0,0,0,0\n",
            "NaN",
        ),
        ("time_s,x_mm,y_mm,z_mm,gamma_deg,beta_deg,alpha_deg\n0,0,0,0,abc,0,0\n", "not a number"),
        ("", "cannot read table"),
        ("time_s,x_mm,y_mm,z_mm,gamma_deg,beta_deg,alpha_deg\n", "no rows"),
        (
            "time_s,x_mm,y_mm,z_mm,gamma_deg,beta_deg,alpha_deg\n0.1,0,0,0,0,0,0\n0.0,0,0,0,0,0,0\n",
            "not strictly increasing",
        ),
    ],
)
def test_bad_pose_tables_exit_1_with_one_line_and_no_output(run, tmp_path, content, message):
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    out = tmp_path / "l.parquet"
    line = one_line_error(run("ik", bad, "-o", out), 1)
    assert message in line and "bad.csv" in line
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [bad]  # no temporary file left either


def test_nan_in_a_row_marked_invalid_is_accepted(jaw, tmp_path):
    p = tmp_path / "p.csv"
    p.write_text(
        "time_s,x_mm,y_mm,z_mm,gamma_deg,beta_deg,alpha_deg,valid\n"
        "0,0,0,0,0,0,0,true\n0.004,,,,,,,false\n"
    )
    report = ik(p, tmp_path / "l.parquet", rates=False)
    df = pd.read_parquet(tmp_path / "l.parquet")
    got = df[length_columns(jaw.muscles)].to_numpy()
    # Row 0 is the closed pose: each length is the distance between the attachments.
    closed_mm = np.linalg.norm(jaw.mandible - jaw.skull, axis=1) * 1000
    np.testing.assert_allclose(got[0], closed_mm, rtol=1e-12)
    assert np.isnan(got[1]).all()
    assert df["valid"].tolist() == [True, False]
    assert report.summary["invalid_frames"] == 1


def test_irregular_time_is_refused_for_rates_but_fine_without(jaw, tmp_path):
    p = tmp_path / "p.csv"
    rows = ["time_s,x_mm,y_mm,z_mm,gamma_deg,beta_deg,alpha_deg"]
    rows += [
        f"{t},0,0,0,0,{t},0"
        for t in (0, 0.004, 0.01, 0.02, *(0.02 + 0.004 * k for k in range(1, 20)))
    ]
    p.write_text("\n".join(rows) + "\n")
    with pytest.raises(BadDataError, match="not uniformly spaced"):
        ik(p, tmp_path / "l.parquet")
    assert not (tmp_path / "l.parquet").exists()
    ik(p, tmp_path / "l.parquet", rates=False)
    df = pd.read_parquet(tmp_path / "l.parquet")
    X = pose_to_si(pd.read_csv(p)[list(POSE_COLUMNS)].to_numpy())
    np.testing.assert_allclose(
        df[length_columns(jaw.muscles)].to_numpy(),
        leg_lengths(X, jaw.skull, jaw.mandible) * 1000,
        rtol=1e-12,
    )
    assert df["time_s"].tolist() == pd.read_csv(p)["time_s"].tolist()
    assert not any(c.endswith("_mm_s") for c in df.columns)


def test_unwritable_output_folder_is_one_line(run, tmp_path):
    line = one_line_error(
        run("ik", DATA / "pose_small.csv", "-o", tmp_path / "nope" / "l.parquet"), 1
    )
    assert "does not exist" in line


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_muscle_summary_is_written_as_a_table(run, jaw, tmp_path, suffix):
    out, table = tmp_path / "l.parquet", tmp_path / f"summary{suffix}"
    result = run("ik", "-o", out, "--summary", table)
    assert result.exit_code == 0, result.stderr
    df = pd.read_csv(table, comment="#") if suffix == ".csv" else pd.read_parquet(table)
    assert set(df.muscle) == set(jaw.muscles) and list(df["rank"]) == list(range(1, 7))
    lengths = pd.read_parquet(out)
    top = df.iloc[0]
    assert top.range_mm == pytest.approx(np.ptp(lengths[f"{top.muscle}_mm"]))
    assert top.muscle in result.stdout


def test_output_that_is_a_folder_is_refused_cleanly(run, tmp_path):
    line = one_line_error(run("ik", "-o", tmp_path), 1)
    assert "is a folder" in line
    assert list(tmp_path.iterdir()) == []


def test_chunked_rates_equal_those_of_the_whole_trajectory(jaw, monkeypatch):
    import masticate_cli.kinematics.ik as ik_module
    from masticate_cli.kinematics.differentiate import derivatives

    t = np.arange(1003) / 250.0
    X = analytic_trajectory(t)[0]
    valid = np.ones(len(t), bool)
    valid[[3, 400, 401, 402, 999]] = False  # gaps near chunk edges and the ends
    poses = PoseTable(t, np.where(valid[:, None], X, np.nan), valid, "test", {})
    Xn = np.where(valid[:, None], X, np.nan)
    X_dot, X_ddot = derivatives(Xn, 1 / (t[1] - t[0]))
    speed, accel = length_rates(Xn, X_dot, X_ddot, jaw.skull, jaw.mandible)
    for chunk in (50, 7, 1003, 4096):
        monkeypatch.setattr(ik_module, "CHUNK_FRAMES", chunk)
        r = ik_module.inverse_kinematics(poses, jaw, rates=True)
        np.testing.assert_array_equal(np.isnan(r.speed), np.isnan(speed))
        np.testing.assert_allclose(r.speed, speed, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(r.accel, accel, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(r.lengths, leg_lengths(Xn, jaw.skull, jaw.mandible), rtol=0)
