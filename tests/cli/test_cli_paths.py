"""``mastic`` on the paths no other CLI test takes (issue 15, item 7).

Through typer's CliRunner (and a subprocess where the process's own exit status
and stderr matter): ``fk --guess previous`` against the true poses, the
geometry-fingerprint warning, the FK option checks, the last-resort error
handler and MASTIC_DEBUG, marker-set validation and the TRC error paths of
``mastic ingest``. Only the flags, the messages and the files are relied on.
"""

import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from masticate_cli.cli import app
from masticate_cli.columns import POSE_COLUMNS, length_columns, pose_to_si
from masticate_cli.formats.tables import read_metadata
from masticate_cli.kinematics.geometry import Geometry, load_geometry
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.resources import default_config_text, default_pose_path

from ..core.test_core_paths import (
    BAD_SETS,
    BAD_TRC,
    HEADER,
    MARKERSET_TOML,
    NO_RATE,
    ROWS,
    true_pose_mm_deg,
    write_trc,
)
from .conftest import REPO, one_line_error

TRUTH = default_pose_path()  # the true pose table of the bundled chewing track


@pytest.fixture(scope="module")
def truth():
    """The true poses as written (mm/deg), read with pandas alone."""
    return pd.read_csv(TRUTH)


@pytest.fixture(scope="module")
def truth_lengths(tmp_path_factory):
    """``mastic ik`` of the true pose table (Parquet with mastic's metadata)."""
    out = tmp_path_factory.mktemp("ik") / "lengths.parquet"
    result = CliRunner().invoke(app, ["ik", str(TRUTH), "-o", str(out), "--no-rates"])
    assert result.exit_code == 0, result.stderr
    return out


def lengths_error_mm(fk: pd.DataFrame, lengths_mm: np.ndarray, geometry) -> np.ndarray:
    """|IK(FK pose) - lengths| per frame, mm: the residual computed here, not read."""
    X = pose_to_si(fk[list(POSE_COLUMNS)].to_numpy())
    return np.abs(leg_lengths(X, geometry.skull, geometry.mandible) * 1000 - lengths_mm).max(1)


# ------------------------------------------------------------- fk --guess previous


def test_fk_guess_previous_gives_back_the_true_pose_table(run, jaw, tmp_path, truth, truth_lengths):
    out = tmp_path / "fk.parquet"
    result = run("fk", truth_lengths, "-o", out, "--guess", "previous")
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""  # same geometry, no NaN: no warning
    fk = pd.read_parquet(out)
    assert len(fk) == len(truth) == 1000
    np.testing.assert_array_equal(fk.time_s, truth.time_s)
    # The truth file is rounded to 1e-6 mm/deg; IK then FK gives it back far below that.
    cols = list(POSE_COLUMNS)
    np.testing.assert_allclose(fk[cols], truth[cols], rtol=0, atol=1e-9)
    assert (fk.status == "converged").all() and fk.converged.all()
    assert (fk.iterations >= 0).all() and (fk.iterations <= 50).all()
    lengths = pd.read_parquet(truth_lengths)[length_columns(jaw.muscles)].to_numpy()
    assert lengths_error_mm(fk, lengths, jaw).max() < 1e-9
    assert "converged 1000/1000" in result.stdout and "guess previous" in result.stdout
    assert read_metadata(out)["solver"]["guess"] == "previous"


def test_fk_guess_previous_restarts_after_dropouts(run, jaw, tmp_path, truth, truth_lengths):
    df = pd.read_parquet(truth_lengths)
    names = length_columns(jaw.muscles)
    dropped = np.zeros(len(df), bool)
    dropped[[300, 301, 302, 303, 304, 700]] = True
    df.loc[300:304, names[2]] = np.nan  # one actuator's log drops out for 5 frames
    df.loc[700, names] = np.nan  # a whole frame lost
    src = tmp_path / "dropouts.parquet"
    df.to_parquet(src)
    out = tmp_path / "fk.parquet"
    result = run("fk", src, "-o", out, "--guess", "previous")
    assert result.exit_code == 0, result.stderr
    warnings = result.stderr.splitlines()
    assert len(warnings) == 1 and "6 frame(s) with NaN lengths" in warnings[0], warnings
    fk = pd.read_parquet(out)
    assert (fk.status[dropped] == "invalid_input").all() and not fk.converged[dropped].any()
    assert fk.loc[dropped, list(POSE_COLUMNS)].isna().all().all()
    # Every other frame, the ones right after a dropout included, is the true pose.
    assert (fk.status[~dropped] == "converged").all()
    cols = list(POSE_COLUMNS)
    np.testing.assert_allclose(fk.loc[~dropped, cols], truth.loc[~dropped, cols], atol=1e-9)


# ------------------------------------------------------------- geometry fingerprint


@pytest.fixture(scope="module")
def moved_config(tmp_path_factory):
    """The default jaw with the first skull attachment 0.5 mm further forward."""
    text = default_config_text()
    moved = text.replace("skull = [-58.89, 23.22, 38.08]", "skull = [-58.39, 23.22, 38.08]", 1)
    assert moved != text
    path = tmp_path_factory.mktemp("cfg") / "moved.toml"
    path.write_text(moved)
    return path


def test_lengths_of_another_geometry_warn_once_on_stderr(run, jaw, tmp_path, moved_config):
    moved = load_geometry(moved_config)
    assert moved.fingerprint != jaw.fingerprint
    lengths = tmp_path / "moved_lengths.parquet"
    ik = run("ik", TRUTH, "-o", lengths, "-c", moved_config, "--no-rates")
    assert ik.exit_code == 0, ik.stderr
    out = tmp_path / "fk.parquet"
    result = run("fk", lengths, "-o", out)  # the default geometry and model
    assert result.exit_code == 0, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    line = lines[0]
    assert line.startswith("mastic fk: warning: ") and str(lengths) in line
    assert moved.fingerprint in line and jaw.fingerprint in line
    assert line.index(moved.fingerprint) < line.index(jaw.fingerprint)  # made with, solved with
    assert moved.fingerprint not in result.stdout
    # It solved what it said: the default geometry's poses for these lengths.
    fk = pd.read_parquet(out)
    L = pd.read_parquet(lengths)[length_columns(jaw.muscles)].to_numpy()
    ok = fk.converged.to_numpy()
    assert ok.mean() > 0.99
    assert lengths_error_mm(fk[ok], L[ok], jaw).max() < 1e-9
    assert lengths_error_mm(fk[ok], L[ok], moved).max() > 0.01


@pytest.mark.parametrize("suffix", [".parquet", ".csv", ".sto"])
def test_every_lengths_format_carries_its_geometry_to_the_fk_warning(
    run, jaw, tmp_path, moved_config, suffix
):
    # A CSV's fingerprint is in its CSVW sidecar; Parquet's in its schema, .sto's in its header.
    moved = load_geometry(moved_config)
    lengths = tmp_path / f"lengths{suffix}"
    small = REPO / "tests" / "data" / "pose_small.csv"
    assert run("ik", small, "-o", lengths, "-c", moved_config, "--no-rates").exit_code == 0
    result = run("fk", lengths, "-o", tmp_path / "fk.parquet", "--guess", "rest")
    assert result.exit_code == 0, result.stderr
    line = one_line_error_free(result)
    assert line.startswith("mastic fk: warning: ") and str(lengths) in line
    assert line.index(moved.fingerprint) < line.index(jaw.fingerprint)
    same = run("fk", lengths, "-o", tmp_path / "fk2.parquet", "--guess", "rest", "-c", moved_config)
    assert same.exit_code == 0 and same.stderr == ""


def one_line_error_free(result):
    """The one stderr line of a command that succeeded with a warning."""
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    return lines[0]


def test_the_same_geometry_on_both_sides_gives_no_warning(run, tmp_path, truth, moved_config):
    lengths = tmp_path / "moved_lengths.parquet"
    assert run("ik", TRUTH, "-o", lengths, "-c", moved_config, "--no-rates").exit_code == 0
    out = tmp_path / "fk.parquet"
    result = run("fk", lengths, "-o", out, "-c", moved_config, "--guess", "rest")
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    fk, cols = pd.read_parquet(out), list(POSE_COLUMNS)
    assert fk.converged.all()
    np.testing.assert_allclose(fk[cols], truth[cols], rtol=0, atol=1e-9)


# ------------------------------------------------------------- FK option checks

# (flag, value, what the line must show besides the flag: the value as echoed back)
BAD_FK_OPTIONS = [
    ("--tol", "0", "got 0"),
    ("--tol", "-1e-10", "got -1e-10"),
    ("--tol", "nan", "got nan"),
    ("--tol", "inf", "got inf"),
    ("--tol", "-inf", "got -inf"),
    ("--tol", "1e-10x", "valid number"),
    ("--stop", "bogus", "'bogus'"),
    ("--stop", "Step", "'Step'"),
    ("--stop", "", "''"),
    ("--guess", "bogus", "'bogus'"),
    ("--guess", "NN", "'NN'"),
    ("--guess", "", "''"),
    ("--max-iter", "0", "got 0"),
    ("--max-iter", "-3", "got -3"),
    ("--max-iter", "10001", "got 10001"),
    ("--max-iter", "2.5", "valid integer"),
]
ACCEPTED = {"--stop": ("step", "scaled", "residual"), "--guess": ("nn", "rest", "previous")}


@pytest.mark.parametrize(("flag", "value", "shown"), BAD_FK_OPTIONS)
def test_a_bad_fk_option_is_exit_2_naming_it_and_writes_nothing(
    run, tmp_path, truth_lengths, flag, value, shown
):
    out = tmp_path / "fk.parquet"
    line = one_line_error(run("fk", truth_lengths, "-o", out, f"{flag}={value}"), 2)
    assert line.startswith("mastic") and flag in line and shown in line, line
    for word in ACCEPTED.get(flag, ()):
        assert word in line, line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("flag", "value"), [("--tol", "0"), ("--stop", "x"), ("--guess", "x")])
def test_fk_options_are_checked_before_the_input_is_read(run, tmp_path, flag, value):
    line = one_line_error(
        run("fk", tmp_path / "absent.parquet", "-o", tmp_path / "f.parquet", flag, value), 2
    )
    assert flag in line and "absent.parquet" not in line


def test_max_iter_1_caps_every_frame_at_one_iteration(run, tmp_path, truth, truth_lengths):
    out = tmp_path / "fk.parquet"
    result = run("fk", truth_lengths, "-o", out, "--max-iter", "1", "--guess", "rest")
    assert result.exit_code == 0, result.stderr
    fk = pd.read_parquet(out)
    # One step from the rest pose solves only the frames where the jaw is at rest
    # (the others are 1e-6 mm or deg away at least, the truth file's resolution).
    at_rest = (truth[list(POSE_COLUMNS)] == 0).all(axis=1).to_numpy()
    assert 0 < at_rest.sum() < 200
    assert (fk.iterations <= 1).all() and (fk.iterations[~at_rest] == 1).all()
    np.testing.assert_array_equal(fk.status == "converged", at_rest)
    assert (fk.status[~at_rest] == "max_iterations").all()
    assert result.stderr.splitlines() == [
        f"mastic fk: warning: {(~at_rest).sum()} frame(s) did not converge (written valid "
        f"= false): max_iterations {(~at_rest).sum()}"
    ]


# ------------------------------------------------------------- the last-resort handler

INTERNAL = "mastic: internal error: RuntimeError: fingerprint exploded (please report it)"


@pytest.fixture
def broken_geometry(monkeypatch):
    """A bug in the code (not the input): reading a geometry's fingerprint raises.

    Every output's metadata records the fingerprint (docs/formats.md), so every
    command reaches it.
    """

    def explode(self):
        raise RuntimeError("fingerprint exploded")

    monkeypatch.setattr(Geometry, "fingerprint", property(explode))


def test_an_unexpected_exception_is_one_line_exit_1_no_traceback(
    run, tmp_path, monkeypatch, broken_geometry
):
    monkeypatch.delenv("MASTIC_DEBUG", raising=False)
    out = tmp_path / "lengths.parquet"
    result = run("ik", "-o", out)
    assert result.exit_code == 1
    assert result.stderr == INTERNAL + "\n"
    assert result.stdout == "" and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("value", ["0", "", "no", "false"])
def test_mastic_debug_off_values_show_no_traceback(
    run, tmp_path, monkeypatch, broken_geometry, value
):
    monkeypatch.setenv("MASTIC_DEBUG", value)
    result = run("ik", "-o", tmp_path / "lengths.parquet")
    assert result.exit_code == 1 and result.stderr == INTERNAL + "\n"


def test_mastic_debug_shows_the_traceback_then_the_same_line(
    run, tmp_path, monkeypatch, broken_geometry
):
    monkeypatch.setenv("MASTIC_DEBUG", "1")
    result = run("ik", "-o", tmp_path / "lengths.parquet")
    assert result.exit_code == 1
    lines = result.stderr.splitlines()
    assert lines[0] == "Traceback (most recent call last):"
    assert "RuntimeError: fingerprint exploded" in lines
    assert lines[-1] == INTERNAL
    assert list(tmp_path.iterdir()) == []


def test_mastic_debug_shows_the_traceback_of_a_bad_input_too(run, tmp_path, monkeypatch):
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,x_mm\n0,0\n")
    monkeypatch.setenv("MASTIC_DEBUG", "1")
    result = run("ik", bad, "-o", tmp_path / "l.parquet")
    assert result.exit_code == 1
    lines = result.stderr.splitlines()
    assert lines[0] == "Traceback (most recent call last):"
    assert lines[-1].startswith(f"mastic: error: {bad}: ") and "missing column" in lines[-1]
    monkeypatch.delenv("MASTIC_DEBUG")
    line = one_line_error(run("ik", bad, "-o", tmp_path / "l.parquet"), 1)
    assert line == lines[-1]


# The real process: its exit status and stderr, not CliRunner's view of them.
BROKEN_MAIN = (
    "import runpy, sys\n"
    "from masticate_cli.kinematics.geometry import Geometry\n"
    "def explode(self):\n"
    "    raise RuntimeError('fingerprint exploded')\n"
    "Geometry.fingerprint = property(explode)\n"
    "sys.argv = ['mastic', *sys.argv[1:]]\n"
    "runpy.run_module('masticate_cli', run_name='__main__')\n"
)


@pytest.mark.parametrize("debug", [False, True])
def test_the_process_exits_1_with_one_line_or_the_traceback(tmp_path, debug):
    env = {k: v for k, v in os.environ.items() if k != "MASTIC_DEBUG"}
    if debug:
        env["MASTIC_DEBUG"] = "1"
    out = tmp_path / "lengths.parquet"
    proc = subprocess.run(
        [sys.executable, "-c", BROKEN_MAIN, "ik", "-o", str(out)],
        capture_output=True,
        text=True,
        env=env,
        stdin=subprocess.DEVNULL,
        timeout=120,
    )
    assert proc.returncode == 1, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert lines[-1] == INTERNAL
    assert ("Traceback (most recent call last):" in lines) is debug
    assert len(lines) > 1 if debug else len(lines) == 1
    assert not out.exists()


# ------------------------------------------------------------- ingest: marker sets and TRCs


@pytest.fixture
def good_trc(tmp_path):
    path = tmp_path / "jaw.trc"
    write_trc(path, [*HEADER, *ROWS])
    return path


@pytest.fixture
def markerset(tmp_path):
    path = tmp_path / "markers.toml"
    path.write_text(MARKERSET_TOML)
    return path


def ingest(run, track, markers, out):
    return run("ingest", track, "--markers", markers, "-o", out, "--no-filter")


def test_the_good_trc_and_marker_set_ingest_to_the_true_motion(run, tmp_path, good_trc, markerset):
    out = tmp_path / "pose.csv"
    result = ingest(run, good_trc, markerset, out)
    assert result.exit_code == 0, result.stderr
    assert "24 frames at 100 Hz (DataRate)" in result.stdout
    got = pd.read_csv(out, comment="#")
    assert got.valid.all()
    np.testing.assert_allclose(got[list(POSE_COLUMNS)], true_pose_mm_deg(), rtol=0, atol=1e-6)


def test_a_trc_without_data_rate_takes_the_rate_of_its_time_column(run, tmp_path, markerset):
    track = tmp_path / "norate.trc"
    write_trc(track, [*NO_RATE, *ROWS])
    out = tmp_path / "pose.csv"
    result = ingest(run, track, markerset, out)
    assert result.exit_code == 0, result.stderr
    assert "at 100 Hz (time column)" in result.stdout
    got = pd.read_csv(out, comment="#")
    np.testing.assert_allclose(got[list(POSE_COLUMNS)], true_pose_mm_deg(), rtol=0, atol=1e-6)


def with_cell(row: str, cell: int, value: str) -> str:
    cells = row.split("\t")
    cells[cell] = value
    return "\t".join(cells)


CLI_BAD_TRC = {
    **BAD_TRC,
    "a row with a cell too many": (
        [*HEADER, *ROWS[:7], ROWS[7] + "\t1.0", *ROWS[8:]],
        "line 14 has 12 cells, more than its header's 11",
    ),
    "a cell that is a word": (
        [*HEADER, *ROWS[:3], with_cell(ROWS[3], 4, "abc"), *ROWS[4:]],
        "line 10 cell 5 is not a number: 'abc'",
    ),
    "NumMarkers not a number": (
        [*HEADER[:2], HEADER[2].replace("\t3\tmm", "\tthree\tmm"), *HEADER[3:], *ROWS],
        "NumMarkers is not a whole number: 'three'",
    ),
    "no Units": (
        [
            HEADER[0],
            HEADER[1].removesuffix("\tUnits"),
            HEADER[2].removesuffix("\tmm"),
            *HEADER[3:],
            *ROWS,
        ],
        "no Units",
    ),
    "an empty Time cell": (
        [*HEADER, *ROWS[:3], with_cell(ROWS[3], 1, ""), *ROWS[4:]],
        "the Time column has empty cells (row 3)",
    ),
}


@pytest.mark.parametrize("case", list(CLI_BAD_TRC))
def test_a_bad_trc_is_exit_1_one_line_naming_file_and_problem(run, tmp_path, markerset, case):
    lines, words = CLI_BAD_TRC[case]
    track = tmp_path / "bad.trc"
    write_trc(track, lines)
    out = tmp_path / "pose.parquet"
    line = one_line_error(ingest(run, track, markerset, out), 1)
    assert line.startswith(f"mastic: error: {track}: ") and words in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.trc", "markers.toml"]


CLI_BAD_SETS = {
    **BAD_SETS,
    "not a text file": (b"\xff\xfe\x00skull", "not a text file"),
    "an empty file": ("", "mandible is missing"),
}


@pytest.mark.parametrize("case", list(CLI_BAD_SETS))
def test_a_bad_marker_set_is_exit_1_one_line_naming_it(run, tmp_path, good_trc, case):
    content, words = CLI_BAD_SETS[case]
    markers = tmp_path / "set.toml"
    if isinstance(content, bytes):
        markers.write_bytes(content)
    else:
        markers.write_text(content)
    out = tmp_path / "pose.parquet"
    line = one_line_error(ingest(run, good_trc, markers, out), 1)
    assert line.startswith(f"mastic: error: marker set {markers}: ") and words in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["jaw.trc", "set.toml"]


def test_a_marker_set_that_is_not_there_is_exit_1(run, tmp_path, good_trc):
    absent = tmp_path / "absent.toml"
    line = one_line_error(ingest(run, good_trc, absent, tmp_path / "p.parquet"), 1)
    assert f"marker set {absent}" in line and "cannot read" in line
    assert [p.name for p in tmp_path.iterdir()] == ["jaw.trc"]
