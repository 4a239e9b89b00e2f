"""Hostile inputs found by a test pass on the whole tool, each refused in one line.

Each case failed before (an internal error, a warning on the terminal, a file
left or replaced, or a silent wrong answer); the commands now refuse it with
one line on stderr, exit 1 (data) or 2 (usage), and write nothing.
"""

import os
import shutil

import numpy as np
import pandas as pd
import pytest

from .conftest import DATA, REPO, one_line_error

SAMPLES = REPO / "sample_tracks"
ROBOT = REPO / "configs" / "robot_linear_actuators.toml"


@pytest.fixture
def lengths(run, tmp_path):
    out = tmp_path / "lengths.parquet"
    assert run("ik", DATA / "pose_small.csv", "-o", out, "--no-rates").exit_code == 0
    return out


def only(tmp_path, *names):
    return sorted(p.name for p in tmp_path.iterdir()) == sorted(names)


def test_a_huge_controller_rate_is_a_usage_error(run, tmp_path, lengths):
    line = one_line_error(
        run("robot", lengths, "-o", tmp_path / "sp.csv", "-c", ROBOT, "--rate-hz", "1e308"), 2
    )
    assert "--rate-hz" in line and "internal error" not in line
    assert only(tmp_path, "lengths.parquet")


def test_run_refuses_a_huge_rate_before_writing(run, tmp_path):
    out = tmp_path / "out"
    args = ("-o", out, "--no-figures", "-c", ROBOT, "--rate-hz", "1e308")
    one_line_error(run("run", SAMPLES / "chewing_truth.csv", *args), 2)
    assert not out.exists()


def test_run_checks_config_and_model_before_writing_anything(run, tmp_path):
    five = tmp_path / "five.toml"
    text = (REPO / "configs" / "jaw_default.toml").read_text()
    five.write_text(text[: text.rindex("[[muscle]]")])
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"PK\x03\x04 not a zip")
    for extra in (("-c", five), ("--model", junk)):
        out = tmp_path / "out"
        one_line_error(run("run", SAMPLES / "chewing.csv", "-o", out, "--no-figures", *extra), 1)
        assert not out.exists()


def test_a_failed_run_into_an_existing_folder_keeps_what_was_there(run, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"\x81\x82 not text")
    one_line_error(run("run", bad, "-o", out, "--no-figures"), 1)
    assert only(out, "notes.txt")


def test_a_junk_model_is_not_described_as_loadable_unsafely(run, tmp_path, lengths):
    junk = tmp_path / "junk.npz"
    np.savez(junk, meta=np.array([{"a": 1}], dtype=object))
    line = one_line_error(run("fk", lengths, "-o", tmp_path / "f.parquet", "--model", junk), 1)
    assert "pickled" in line and "allow_pickle" not in line and "unsafely" not in line


@pytest.mark.parametrize(
    "args",
    [("--max-iter", "9223372036854775807"), ("--max-iter", "100000000")],
)
def test_an_iteration_cap_beyond_range_is_exit_2(run, tmp_path, lengths, args):
    line = one_line_error(run("fk", lengths, "-o", tmp_path / "f.parquet", *args), 2)
    assert "--max-iter" in line


def test_bench_refuses_huge_repeats_and_a_file_as_its_folder_before_timing(run, tmp_path):
    one_line_error(run("bench", "--repeats", "99999999999999999999"), 2)
    f = tmp_path / "f.csv"
    f.write_text("x\n")
    one_line_error(run("bench", "--quick", "-o", f), 2)
    assert f.read_text() == "x\n"


def test_a_marker_never_seen_at_rest_is_one_line_without_a_warning(run, tmp_path):
    df = pd.read_csv(SAMPLES / "chewing.csv")
    df.loc[df["time_s"] <= 0.5, ["CH1_x", "CH1_y", "CH1_z"]] = np.nan
    src = tmp_path / "t.csv"
    df.to_csv(src, index=False)
    line = one_line_error(run("ingest", src, "-o", tmp_path / "p.parquet"), 1)
    assert "CH1" in line and "Warning" not in line
    assert only(tmp_path, "t.csv")


@pytest.mark.parametrize("fps", ["1e300", "1e-300"])
def test_frame_rates_no_camera_has_are_refused(run, tmp_path, fps):
    line = one_line_error(run("ingest", SAMPLES / "chewing.csv", "-o", tmp_path / "p.parquet",
                              "--fps", fps), 2)  # fmt: skip
    assert "--fps" in line and "Warning" not in line
    assert list(tmp_path.iterdir()) == []


def test_a_truncated_mot_is_refused(run, tmp_path):
    mot = tmp_path / "p.mot"
    assert run("ingest", SAMPLES / "chewing.csv", "-o", mot).exit_code == 0
    lines = mot.read_text().splitlines()
    cut = tmp_path / "cut.mot"
    cut.write_text("\n".join(lines[:300]) + "\n")
    line = one_line_error(run("ik", cut, "-o", tmp_path / "l.parquet"), 1)
    assert "nRows" in line


@pytest.mark.parametrize(
    "args", [("--start-s", "nan"), ("--end-s", "nan"), ("--start-s", "2", "--end-s", "1")]
)
def test_harmonics_window_bounds_are_checked(run, tmp_path, lengths, args):
    one_line_error(run("harmonics", lengths, "-o", tmp_path / "h.parquet", *args), 2)
    assert only(tmp_path, "lengths.parquet")


@pytest.mark.parametrize("change", ["nan", "reverse", "duplicate"])
def test_fk_refuses_a_broken_time_column(run, tmp_path, lengths, change):
    df = pd.read_parquet(lengths)
    t = df["time_s"].to_numpy().copy()
    if change == "nan":
        t[3] = np.nan
    elif change == "reverse":
        t = t[::-1].copy()
    else:
        t[4] = t[3]
    df["time_s"] = t
    bad = tmp_path / "bad.parquet"
    df.to_parquet(bad)
    line = one_line_error(run("fk", bad, "-o", tmp_path / "f.parquet"), 1)
    assert "time_s" in line
    assert not (tmp_path / "f.parquet").exists()


def test_a_read_only_output_is_not_replaced(run, tmp_path):
    out = tmp_path / "ro.parquet"
    out.write_text("keep")
    os.chmod(out, 0o444)
    one_line_error(run("ik", DATA / "pose_small.csv", "-o", out), 2)
    assert out.read_text() == "keep"


def test_a_marker_set_is_never_overwritten_by_a_template(run, tmp_path):
    mine = tmp_path / "markers.toml"
    shutil.copy(SAMPLES / "markers.toml", mine)
    before = mine.read_text()
    one_line_error(run("markers", SAMPLES / "chewing.csv", "--template", mine), 2)
    assert mine.read_text() == before


def test_an_unknown_top_level_config_key_is_named(run, tmp_path):
    cfg = tmp_path / "typo.toml"
    cfg.write_text((REPO / "configs" / "robot_linear_actuators.toml").read_text().replace(
        "[actuators]", "[actuator]", 1))  # fmt: skip
    line = one_line_error(run("ik", DATA / "pose_small.csv", "-o", tmp_path / "l.parquet",
                              "-c", cfg), 1)  # fmt: skip
    assert "'actuator'" in line


def test_too_few_frames_for_rates_is_bad_data_naming_the_file(run, tmp_path):
    two = tmp_path / "two.csv"
    pd.read_csv(DATA / "pose_small.csv").head(2).to_csv(two, index=False)
    line = one_line_error(run("ik", two, "-o", tmp_path / "l.parquet"), 1)
    assert "two.csv" in line and "--no-rates" in line


def test_a_batch_with_a_bad_model_fails_once_up_front(run, tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a model")
    out = tmp_path / "out"
    tracks = (SAMPLES / "chewing.csv", SAMPLES / "opening.csv")
    one_line_error(run("run", *tracks, "-o", out, "--model", junk, "--jobs", "1"), 1)
    assert not out.exists()
