"""mastic run: the whole pipeline in one command, every table and figure written."""

import pandas as pd
import pytest

from masticate_cli.formats.tables import read_metadata

from .conftest import REPO, one_line_error


def test_run_writes_every_stage(run, tmp_path, jaw):
    out = tmp_path / "out"
    result = run("run", "-o", out)
    assert result.exit_code == 0, result.stderr
    for name in (
        "pose.parquet",
        "lengths.parquet",
        "fk.parquet",
        "harmonics.parquet",
        "muscle_summary.csv",
        "trajectory.png",
        "lengths.png",
        "fk.png",
        "rom.csv",
        "cycles.csv",
        "cycles_summary.csv",
        "helical.parquet",
        "axis.csv",
        "envelope.png",
        "fha.png",
    ):
        assert (out / name).is_file(), name
    # Harmonics fit over the chewing the cycles found, not the rest before it.
    window = read_metadata(out / "harmonics.parquet")["harmonics"]["window"]
    chewing = pd.read_csv(out / "cycles.csv", comment="#")
    assert (
        window["start_s"] == chewing.start_s.iloc[0] and window["end_s"] == chewing.end_s.iloc[-1]
    )
    fk = pd.read_parquet(out / "fk.parquet")
    pose = pd.read_parquet(out / "pose.parquet")
    ok = pose.valid
    assert fk.converged[ok].all() and (fk.status[~ok] == "invalid_input").all()
    assert (fk.x_mm[ok] - pose.x_mm[ok]).abs().max() < 1e-6
    meta = read_metadata(out / "fk.parquet")
    assert meta["solver"]["order"] == 3 and meta["solver"]["guess"] == "nn"
    assert meta["geometry"]["fingerprint"] == jaw.fingerprint


def test_run_without_figures(run, tmp_path):
    out = tmp_path / "out"
    assert run("run", "-o", out, "--no-figures").exit_code == 0
    assert not (out / "trajectory.png").exists() and (out / "fk.parquet").exists()


@pytest.mark.parametrize(
    "args", [("--duration-s", "1e9"), ("--duration-s", "inf"), ("--seed", "-1")]
)
def test_synth_out_of_range_options_are_exit_2_and_write_nothing(run, tmp_path, args):
    one_line_error(run("synth", "-o", tmp_path / "s", *args), 2)
    assert list(tmp_path.iterdir()) == []


def test_synth_on_a_platform_without_condyles_is_exit_1(run, tmp_path):
    line = one_line_error(
        run("synth", "-o", tmp_path / "s", "-c", REPO / "configs" / "hexapod_generic.toml"), 1
    )
    assert "condyles" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args", [("--order", "9"), ("--tol", "0")])
def test_run_checks_fk_options_before_writing_anything(run, tmp_path, args):
    one_line_error(run("run", "-o", tmp_path / "out", *args), 2)
    assert list(tmp_path.iterdir()) == []


def test_ik_summary_in_a_missing_folder_leaves_no_lengths_table(run, tmp_path):
    out = tmp_path / "l.parquet"
    one_line_error(run("ik", "-o", out, "--summary", tmp_path / "missing" / "s.csv"), 1)
    assert list(tmp_path.iterdir()) == []


def test_run_on_a_recording_too_short_for_harmonics_still_writes_the_kinematics(run, tmp_path):
    from masticate_cli.stages.synth import run as synth

    synth("opening", tmp_path / "s", seed=1, duration_s=2.0)  # f0 ~0.3 Hz: under 2 periods
    out = tmp_path / "out"
    result = run("run", tmp_path / "s" / "opening.csv", "-o", out, "--no-figures")
    assert result.exit_code == 0, result.stderr
    assert "harmonics skipped" in result.stderr and "2 periods" in result.stderr
    for name in ("pose.parquet", "lengths.parquet", "fk.parquet"):
        assert (out / name).is_file()
    assert not (out / "harmonics.parquet").exists()
