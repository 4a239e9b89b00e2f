"""mastic run on batches: input discovery, one folder per recording, the cohort table."""

import os
import shutil
import subprocess
import sys
import threading

import numpy as np
import pandas as pd
import pytest

from masticate_cli.batch import COHORT_FILES, cohort_columns, discover_inputs, result_names
from masticate_cli.errors import BadDataError, UsageError
from masticate_cli.stages.synth import run as synth

from .conftest import one_line_error

RUN_FILES = ("pose.parquet", "lengths.parquet", "fk.parquet", "harmonics.parquet")
FIGURES = ("trajectory.png", "lengths.png", "fk.png")


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """Two short synthetic recordings, one broken (a mandible marker renamed), extras."""
    root = tmp_path_factory.mktemp("recordings")
    synth("chewing", root / "s1", seed=3, duration_s=2.0)
    synth("opening", root / "s2", seed=4, duration_s=6.5)  # two periods for harmonics
    rec = root / "rec"
    rec.mkdir()
    shutil.copy(root / "s1" / "chewing.csv", rec / "chew.csv")
    shutil.copy(root / "s2" / "opening.csv", rec / "open.csv")
    shutil.copy(root / "s1" / "chewing_truth.csv", rec / "chew_truth.csv")  # a pose table
    track = pd.read_csv(rec / "chew.csv")
    track.rename(columns={f"CH1_{a}": f"CH9_{a}" for a in "xyz"}).to_csv(
        rec / "broken.csv", index=False
    )
    (rec / "notes.txt").write_text("not a recording\n")
    return rec


def read_cohort(out):
    parquet = pd.read_parquet(out / "cohort.parquet")
    csv = pd.read_csv(out / "cohort.csv", comment="#", keep_default_na=False, na_values=[""])
    assert list(parquet.columns) == list(csv.columns)
    for c in parquet.columns:
        if parquet[c].dtype.kind == "f":
            np.testing.assert_allclose(csv[c], parquet[c], rtol=1e-12, equal_nan=True)
    return parquet


def expected_row(rec_input, folder, muscles):
    """A cohort row computed from the recording's own files, not from the batch."""
    track = pd.read_csv(rec_input)
    pose = pd.read_parquet(folder / "pose.parquet")
    lengths = pd.read_parquet(folder / "lengths.parquet")
    harm = pd.read_parquet(folder / "harmonics.parquet").set_index("muscle")
    ok = lengths["valid"].to_numpy()
    row = {
        "frames": len(track),
        "valid_pct": 100.0 * pose["valid"].sum() / len(pose),
        "rate_hz": 1.0 / np.median(np.diff(track["time_s"])),
        "f0_hz": harm["f0_hz"].iloc[0],
    }
    for m in muscles:
        row[f"{m}_r2"] = harm.loc[m, "r2"]
        col = lengths[f"{m}_mm"].to_numpy()[ok]
        row[f"{m}_range_mm"] = col.max() - col.min()
    row["max_opening_mm"] = -pose["z_mm"][pose["valid"]].min()  # the IP in {S}: rest at z = 0
    status = pd.read_parquet(folder / "fk.parquet")["status"]
    solved = status != "invalid_input"
    row["fk_converged_pct"] = 100.0 * (status[solved] == "converged").mean()
    return row


@pytest.mark.parametrize("jobs,figures", [(2, False), (1, True)])
def test_batch_rows_match_each_recordings_own_tables(run, recordings, tmp_path, jaw, jobs, figures):
    out = tmp_path / "out"
    order = ["open.csv", "broken.csv", "chew.csv"]  # not sorted: rows follow the inputs
    flag = "--figures" if figures else "--no-figures"
    result = run("run", *(recordings / n for n in order), "-o", out, "--jobs", jobs, flag)
    line = one_line_error(result, 1)
    assert "broken.csv" in line and "failed" in line and "CH1" in line

    cohort = read_cohort(out)
    assert list(cohort.columns) == cohort_columns(jaw.muscles)
    assert list(cohort["recording"]) == ["open", "broken", "chew"]
    assert list(cohort["status"]) == ["ok", "failed", "ok"]
    bad = cohort.iloc[1]
    assert "CH1" in bad["reason"] and "\n" not in bad["reason"]
    assert pd.isna(bad["frames"]) and np.isnan(bad["f0_hz"]) and bad["output_dir"] == ""
    assert pd.isna(bad["warnings"])
    assert not (out / "broken").exists()
    sidecar = "cohort.csv-metadata.json"  # the cohort CSV's CSVW sidecar
    assert sorted(p.name for p in out.iterdir()) == sorted(["open", "chew", *COHORT_FILES, sidecar])

    for name in ("open", "chew"):
        row = cohort.set_index("recording").loc[name]
        folder = out / name
        assert row["output_dir"] == str(folder) and row["reason"] == ""
        assert row["warnings"] == 0  # the batch's stderr held the failure's line alone
        for f in RUN_FILES + ("muscle_summary.csv",) + (FIGURES if figures else ()):
            assert (folder / f).is_file(), (name, f)
        assert not [p for p in folder.iterdir() if p.name.startswith(".")]
        want = expected_row(recordings / f"{name}.csv", folder, jaw.muscles)
        assert row["frames"] == want.pop("frames")
        for col, value in want.items():
            assert row[col] == pytest.approx(value, rel=1e-9), col


def test_folder_gives_its_recordings_and_says_what_was_skipped(recordings, tmp_path):
    found = discover_inputs([recordings])
    assert [p.name for p in found.paths] == ["broken.csv", "chew.csv", "open.csv"]
    assert found.batch
    assert "chew_truth.csv" in found.notes[0] and "notes.txt" in found.notes[0]
    formats = tmp_path / "formats"
    formats.mkdir()
    for name in ("b.c3d", "a.TRC", "c.parquet", "d.txt"):
        (formats / name).write_text("")
    assert [p.name for p in discover_inputs([formats]).paths] == ["a.TRC", "b.c3d"]


def test_glob_is_expanded_in_name_order_and_keeps_pose_tables(recordings):
    found = discover_inputs([str(recordings / "ch*")])
    assert [p.name for p in found.paths] == ["chew.csv", "chew_truth.csv"]
    assert found.batch
    # A file named twice (by a glob and by name) runs once.
    twice = discover_inputs([recordings / "open.csv", str(recordings / "o*.csv")])
    assert [p.name for p in twice.paths] == ["open.csv"]


def test_one_file_by_name_is_not_a_batch(recordings):
    found = discover_inputs([recordings / "chew.csv"])
    assert not found.batch and [p.name for p in found.paths] == ["chew.csv"]
    assert not discover_inputs([]).batch


def test_inputs_that_name_nothing_are_refused(recordings, tmp_path):
    with pytest.raises(BadDataError, match="no such file"):
        discover_inputs([tmp_path / "absent.csv"])
    with pytest.raises(BadDataError, match="matches no"):
        discover_inputs([str(tmp_path / "*.c3d")])
    with pytest.raises(BadDataError, match="no recordings"):
        discover_inputs([tmp_path])
    with pytest.raises(UsageError, match=r"notes\.txt"):
        discover_inputs([recordings / "notes.txt"])


def test_colliding_stems_get_their_folder_name_then_a_number(tmp_path):
    paths = [tmp_path / "a" / "x.csv", tmp_path / "b" / "x.csv", tmp_path / "a_x.csv"]
    assert result_names(paths) == ["a_x", "b_x", "a_x_2"]
    assert result_names([tmp_path / "cohort.csv.trc"]) == ["cohort.csv_2"]
    assert result_names([tmp_path / "A.csv", tmp_path / "d" / "a.trc"]) == [
        f"{tmp_path.name}_A",
        "d_a",
    ]


def test_batch_with_colliding_stems_writes_one_folder_each(run, recordings, tmp_path):
    for sub in ("left", "right"):
        (tmp_path / sub).mkdir()
        shutil.copy(recordings / "chew.csv", tmp_path / sub / "chew.csv")
    out = tmp_path / "out"
    result = run("run", str(tmp_path / "*" / "chew.csv"), "-o", out, "--jobs", 1, "--no-figures")
    assert result.exit_code == 0, result.stderr
    cohort = read_cohort(out)
    assert list(cohort["recording"]) == ["left_chew", "right_chew"]
    for name in ("left_chew", "right_chew"):
        assert all((out / name / f).is_file() for f in RUN_FILES)
    left = pd.read_parquet(out / "left_chew" / "pose.parquet")
    right = pd.read_parquet(out / "right_chew" / "pose.parquet")
    pd.testing.assert_frame_equal(left, right)  # same data, two folders


def test_a_failed_rerun_keeps_the_earlier_result(run, recordings, tmp_path):
    out = tmp_path / "out"
    first = run("run", recordings, "-o", out, "--jobs", 1, "--no-figures")
    assert first.exit_code == 1
    before = (out / "chew" / "pose.parquet").read_bytes()
    again = tmp_path / "again"
    again.mkdir()
    shutil.copy(recordings / "broken.csv", again / "chew.csv")  # same name, now broken
    result = run("run", again, "-o", out, "--jobs", 1, "--no-figures")
    assert "failed" in one_line_error(result, 1)
    assert (out / "chew" / "pose.parquet").read_bytes() == before
    assert all((out / "chew" / f).is_file() for f in RUN_FILES)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    assert list(read_cohort(out)["status"]) == ["failed"]
    # Succeeding again replaces the folder as a whole, with nothing left aside.
    shutil.copy(recordings / "chew.csv", again / "chew.csv")
    (out / "chew" / "stale.txt").write_text("from an earlier run\n")
    assert run("run", again, "-o", out, "--jobs", 1, "--no-figures").exit_code == 0
    assert not (out / "chew" / "stale.txt").exists()
    assert all((out / "chew" / f).is_file() for f in RUN_FILES)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_jobs_below_one_is_usage_error_and_writes_nothing(run, recordings, tmp_path):
    out = tmp_path / "out"
    for jobs in ("0", "-3"):
        line = one_line_error(run("run", recordings, "-o", out, "--jobs", jobs), 2)
        assert "--jobs" in line
    assert not out.exists()


def test_single_file_writes_flat_and_a_folder_of_one_writes_a_cohort(run, recordings, tmp_path):
    flat = tmp_path / "flat"
    assert run("run", recordings / "chew.csv", "-o", flat, "--no-figures").exit_code == 0
    assert all((flat / f).is_file() for f in RUN_FILES)
    assert not any((flat / f).exists() for f in COHORT_FILES)
    one = tmp_path / "one"
    (one / "in").mkdir(parents=True)
    shutil.copy(recordings / "chew.csv", one / "in" / "chew.csv")
    result = run("run", one / "in", "-o", one / "out", "--no-figures")
    assert result.exit_code == 0, result.stderr
    assert all((one / "out" / "chew" / f).is_file() for f in RUN_FILES)
    assert list(read_cohort(one / "out")["status"]) == ["ok"]


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
def test_progress_bar_only_on_a_terminal(recordings, tmp_path):
    """stderr on a pseudo-terminal shows the bar; under CliRunner (above) stderr is one line."""
    main, tty = os.openpty()
    chunks = []

    def drain():  # read while the command runs: a full terminal buffer would block it
        while True:
            try:
                chunk = os.read(main, 65536)
            except OSError:  # the other end is closed
                return
            if not chunk:
                return
            chunks.append(chunk)

    reader = threading.Thread(target=drain)
    reader.start()
    files = [str(recordings / "chew.csv"), str(recordings / "open.csv")]
    out = str(tmp_path / "out")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "masticate_cli",
            "run",
            *files,
            "-o",
            out,
            "--no-figures",
            "-j",
            "1",
        ],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=tty,
        env=os.environ | {"COLUMNS": "100", "TERM": "xterm"},
        timeout=300,
    )
    os.close(tty)
    reader.join(timeout=30)
    os.close(main)
    shown = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0
    assert "recordings" in shown and "2/2" in shown
    assert "2/2" not in proc.stdout.decode()


def test_the_cohort_csv_writes_a_rate_as_people_read_it(tmp_path, jaw):
    from masticate_cli.batch import cohort_frame
    from masticate_cli.formats.tables import write_table

    rate = 1 / np.median(np.diff(np.arange(500) / 250))  # what a 250 Hz time column gives
    assert rate != 250.0  # 249.99999999999977
    row = {"recording": "a", "input": "a.csv", "status": "ok", "reason": "", "frames": 500}
    row |= {"rate_hz": rate, "output_dir": "a"}
    write_table(cohort_frame([row], jaw.muscles), tmp_path / "cohort.csv", {})
    cells = (tmp_path / "cohort.csv").read_text().splitlines()
    header, values = cells[0].split(","), cells[1].split(",")
    assert values[header.index("rate_hz")] == "250.0"
