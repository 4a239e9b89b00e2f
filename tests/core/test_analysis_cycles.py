"""Chewing cycles against synthetic chewing whose every cycle is known in closed form."""

import numpy as np
import pytest

from masticate_cli.analysis import cycles as rule
from masticate_cli.analysis.cycles import chewing_window, detect_cycles
from masticate_cli.errors import BadDataError

from .chewing_motion import RATE_HZ, chewing, onset

PERIODS = [0.7, 0.9, 0.8, 1.0, 0.65, 0.85, 0.75]
AMPLITUDES = [15.0, 10.0, 18.0, 12.0, 16.0, 9.0, 14.0]
LATERALS = [3.0, -2.0, 4.0, 2.5, -3.0, 1.5, 3.5]
BAND_MM = rule.OCCLUSAL_BAND_M * 1000
FRAME = 1 / RATE_HZ


@pytest.fixture(scope="module")
def motion():
    return chewing(PERIODS, AMPLITUDES, LATERALS)


def truth(starts):
    on = np.array(
        [onset(tk, T, A, BAND_MM) for tk, T, A in zip(starts, PERIODS, AMPLITUDES, strict=True)]
    )
    # The last cycle ends when the opening falls back into the band: onset mirrored.
    last_end = starts[-1] + PERIODS[-1] - (on[-1] - starts[-1])
    return on, np.append(on[1:], last_end)


def test_counts_every_cycle_of_varying_period_amplitude_and_swing(motion):
    t, pose, _ = motion
    c = detect_cycles(t, pose)
    assert len(c) == len(PERIODS)
    assert c.flags == [""] * len(PERIODS)


def test_durations_come_out_within_one_frame(motion):
    t, pose, starts = motion
    c = detect_cycles(t, pose)
    on, end = truth(starts)
    assert np.abs(c.start_s - on).max() <= FRAME
    assert np.abs(c.duration_s - (end - on)).max() <= FRAME


def test_peak_speeds_within_two_percent(motion):
    t, pose, _ = motion
    c = detect_cycles(t, pose)
    # d/dt of A (1 - cos 2 pi u) / 2 peaks at A pi / T, opening and closing alike.
    expected = np.pi * np.array(AMPLITUDES) / np.array(PERIODS) / 1000
    np.testing.assert_allclose(c.opening_speed, expected, rtol=0.02)
    np.testing.assert_allclose(c.closing_speed, expected, rtol=0.02)


def test_opening_lateral_width_and_frontal_area_in_closed_form(motion):
    t, pose, _ = motion
    c = detect_cycles(t, pose)
    A, L = np.array(AMPLITUDES) / 1000, np.abs(LATERALS) / 1000
    np.testing.assert_allclose(c.opening, A, atol=BAND_MM / 1000 + 1e-5)
    np.testing.assert_allclose(c.lateral, 2 * L, rtol=0.02)
    # The loop (L sin phi, -A (1 - cos phi) / 2) encloses pi A L / 2.
    np.testing.assert_allclose(c.frontal_area, np.pi * A * L / 2, rtol=0.03)


def test_summary_frequency_is_one_over_the_median_duration(motion):
    t, pose, starts = motion
    s = detect_cycles(t, pose).summary()
    on, end = truth(starts)
    assert s["cycles"] == len(PERIODS)
    assert s["frequency_hz"] == pytest.approx(1 / np.median(end - on), rel=FRAME)
    d = end - on
    assert s["duration_cv"] == pytest.approx(np.std(d, ddof=1) / np.mean(d), abs=0.01)


def test_a_gap_flags_its_cycle_only(motion):
    t, pose, starts = motion
    pose = pose.copy()
    valid = np.ones(len(t), bool)
    gap = (t > starts[3] + 0.3) & (t < starts[3] + 0.36)
    valid[gap] = False
    pose[gap] = np.nan
    c = detect_cycles(t, pose, valid)
    assert len(c) == len(PERIODS)
    assert [f for f in c.flags] == ["", "", "", "gap", "", "", ""]


def test_a_small_cycle_is_flagged_low_amplitude():
    amplitudes = [15.0, 14.0, 5.0, 16.0, 13.0]
    t, pose, _ = chewing(PERIODS[:5], amplitudes, LATERALS[:5])
    c = detect_cycles(t, pose)
    assert len(c) == 5
    assert c.flags == ["", "", "low_amplitude", "", ""]


def test_a_recording_that_starts_mid_cycle_flags_that_edge_cycle():
    t, pose, _ = chewing(PERIODS[:4], AMPLITUDES[:4], LATERALS[:4], start_u=0.1)
    c = detect_cycles(t, pose)
    assert c.flags[0] == "edge" and c.flags[1:] == ["", "", ""]


def test_no_chewing_is_refused():
    rng = np.random.default_rng(0)
    t = np.arange(500) / RATE_HZ
    pose = np.zeros((500, 6))
    pose[:, :3] = rng.normal(0, 5e-5, (500, 3))
    with pytest.raises(BadDataError, match="no chewing"):
        detect_cycles(t, pose)


def test_the_chewing_window_of_length_like_signals_brackets_the_chewing(motion):
    t, pose, starts = motion
    on, end = truth(starts)
    # Two signals moving with the opening, one of them upside down, plus an offset.
    signals = np.column_stack([0.05 + 0.4 * pose[:, 2], 0.09 - 0.7 * pose[:, 2]])
    start_s, end_s = chewing_window(t, signals)
    assert on[0] - 0.05 <= start_s <= on[0] + FRAME
    assert end[-1] - FRAME <= end_s <= end[-1] + 0.05


def test_slow_deliberate_openings_are_no_chewing():
    t, pose, _ = chewing([2.5, 2.6], [40.0, 42.0], [1.0, 1.0])
    with pytest.raises(BadDataError, match="slower than chewing"):
        detect_cycles(t, pose)
    assert chewing_window(t, pose[:, 2:3]) is None


def test_the_chewing_part_trims_rest_but_not_chewing(motion):
    t, pose, _ = motion
    c = detect_cycles(t, pose)
    assert c.window_s == (c.start_s[0], c.end_s[-1])  # rest at both ends: trimmed
    t, pose, _ = chewing(PERIODS[:4], AMPLITUDES[:4], LATERALS[:4], start_u=0.3)
    c = detect_cycles(t, pose)
    assert c.window_s == (t[0], c.end_s[-1])  # chewing from the first frame: kept
