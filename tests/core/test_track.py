"""Time grids and the trajectory value types (track.py)."""

import numpy as np
import pytest

from masticate_cli.columns import POSE_COLUMNS
from masticate_cli.errors import BadDataError
from masticate_cli.track import UNIFORM_RTOL, PoseTable, fps_grid, runs, sampling_rate


def test_sampling_rate_is_one_over_the_interval():
    t = 1.25 + np.arange(500) / 240.0
    assert sampling_rate(t, source="x") == pytest.approx(240.0, rel=1e-12)


def test_sampling_rate_accepts_jitter_inside_the_tolerance_only():
    step = 0.01
    t = np.arange(100) * step
    inside = t.copy()
    inside[50] += 0.5 * UNIFORM_RTOL * step
    assert sampling_rate(inside, source="x") == pytest.approx(100.0, rel=1e-9)
    outside = t.copy()
    outside[50] += 3 * UNIFORM_RTOL * step
    with pytest.raises(BadDataError, match="not uniformly spaced"):
        sampling_rate(outside, source="x")


@pytest.mark.parametrize(
    ("time_s", "message"),
    [
        (np.array([0.0]), "at least 2 frames"),
        (np.array([0.0, np.nan, 0.2]), "NaN"),
        (np.array([0.0, 0.1, 0.1, 0.2]), "strictly increasing at row 2"),
    ],
)
def test_sampling_rate_refuses_what_has_no_rate(time_s, message):
    with pytest.raises(BadDataError, match=message):
        sampling_rate(time_s, source="track.csv")


def test_fps_grid_lays_frames_at_the_rate_from_the_start():
    t = fps_grid(-0.5, 4, 200.0, "x")
    np.testing.assert_allclose(t, [-0.5, -0.495, -0.49, -0.485], rtol=0, atol=1e-15)
    with pytest.raises(BadDataError, match="first time value"):
        fps_grid(float("nan"), 4, 200.0, "x")
    # 1e15 s + 1/100 s is 1e15 s again in a float: refused, not a repeated time.
    assert 1e15 + 0.01 == 1e15
    with pytest.raises(BadDataError, match="too large for frames"):
        fps_grid(1e15, 4, 100.0, "x")


def test_runs_are_the_half_open_stretches_of_true():
    mask = np.array([1, 1, 0, 0, 1, 0, 1, 1, 1], bool)
    assert runs(mask) == [(0, 2), (4, 5), (6, 9)]
    assert runs(np.zeros(5, bool)) == []
    # Rebuilding the mask from the runs gives it back.
    rebuilt = np.zeros_like(mask)
    for a, b in runs(mask):
        rebuilt[a:b] = True
    np.testing.assert_array_equal(rebuilt, mask)


def test_pose_table_frame_is_in_mm_and_degrees_with_the_valid_mask():
    pose = np.array([[0.001, -0.002, 0.003, np.pi / 2, -np.pi / 4, np.pi / 180]])
    frame = PoseTable(np.array([0.5]), pose, None, "x", {}).to_frame()
    assert list(frame.columns) == ["time_s", *POSE_COLUMNS, "valid"]
    np.testing.assert_allclose(
        frame[list(POSE_COLUMNS)].to_numpy()[0], [1.0, -2.0, 3.0, 90.0, -45.0, 1.0], atol=1e-12
    )
    assert frame["valid"].tolist() == [True]
    masked = PoseTable(np.arange(2.0), np.vstack([pose, pose]), np.array([True, False]), "x", {})
    assert masked.mask.tolist() == [True, False]
    assert masked.to_frame()["valid"].tolist() == [True, False]
