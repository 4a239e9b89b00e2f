"""mastic run: the whole pipeline in one command, every table and figure written."""

import pandas as pd

from masticate_cli.tables import read_metadata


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
    ):
        assert (out / name).is_file(), name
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
