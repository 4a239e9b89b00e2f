"""The analysis part of ``mastic run``, called on a pose table and a landmarks table."""

import numpy as np
import pandas as pd
import pytest

from masticate_cli.batch import analysis_row
from masticate_cli.stages.run import analysis_figures, analysis_stages

from ..core.chewing_motion import chewing, write_pose

PERIODS = [0.7, 0.9, 0.8, 1.0, 0.65]
AMPLITUDES = [15.0, 10.0, 18.0, 12.0, 16.0]
LATERALS = [3.0, -2.0, 4.0, 2.5, -3.0]


def landmarks(t):
    """Condyles gliding 5 mm forward and back along x once: paths 10 mm, reach 5 mm."""
    x = 5.0 * (1 - np.cos(2 * np.pi * t / t[-1])) / 2
    lm = pd.DataFrame({"time_s": t})
    for name, y in (("condyle_l", 50.0), ("condyle_r", -50.0)):
        lm[f"{name}_x_mm"], lm[f"{name}_y_mm"], lm[f"{name}_z_mm"] = -90.0 + x, y, 20.0
    lm["valid"] = True
    return lm, x


def test_analysis_stages_with_a_landmarks_table(tmp_path):
    t, pose, _ = chewing(PERIODS, AMPLITUDES, LATERALS)
    pose_path = write_pose(tmp_path / "p.csv", t, pose)
    lm, x = landmarks(t)
    reports, notes = {}, []
    analysis_stages(pose_path, tmp_path, reports, notes, landmarks=lm)
    assert notes == [] and {"rom", "cycles", "helical"} <= set(reports)
    summary = {k: r.summary for k, r in reports.items()}
    row = analysis_row(summary)
    assert row["cycles"] == len(PERIODS)
    assert row["max_opening_mm"] == pytest.approx(max(AMPLITUDES), abs=1e-6)
    for side in ("l", "r"):
        assert row[f"condyle_{side}_path_mm"] == pytest.approx(2 * x.max(), rel=1e-9)
    pytest.importorskip("matplotlib")
    names = {p.name for p in analysis_figures(tmp_path, pose_path, reports)}
    assert names == {"envelope.png", "fha.png", "condyles.png"}


def test_without_chewing_or_rotation_the_run_notes_why(tmp_path):
    t = np.arange(600) / 250.0
    pose_path = write_pose(tmp_path / "still.csv", t, np.zeros((600, 6)))
    reports, notes = {}, []
    analysis_stages(pose_path, tmp_path, reports, notes)
    assert set(reports) == {"rom"}
    assert [n.split(":")[0] for n in notes] == ["no cycles table", "no helical axes"]
    row = analysis_row({k: r.summary for k, r in reports.items()})
    assert row["cycles"] == 0 and np.isnan(row["chewing_frequency_hz"])
    assert np.isnan(row["condyle_l_path_mm"])
