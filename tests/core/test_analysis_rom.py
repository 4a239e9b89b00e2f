"""Range of motion and landmark paths on analytic motions with closed-form answers."""

import numpy as np
import pytest

from masticate_cli.analysis.rom import landmark_paths, path_length, range_of_motion
from masticate_cli.errors import BadDataError

N = 2001  # frames over one period: the extremes at phase 0, pi/2, pi, 3pi/2 are sampled


def ip_motion():
    phi = np.linspace(0, 2 * np.pi, N)
    pose = np.zeros((N, 6))
    pose[:, 0] = (4 * np.sin(phi) - 1) / 1000  # protrusion 3, retrusion 5 mm
    pose[:, 1] = (6 * np.sin(2 * phi + 0.3) - 2) / 1000  # left 4, right 8 mm
    pose[:, 2] = -20 * (1 - np.cos(phi)) / 2 / 1000  # opening up to 20 mm at phi = pi
    return phi, pose


def test_ranges_of_an_analytic_ip_path():
    _, pose = ip_motion()
    r = range_of_motion(pose)
    assert r.max_opening == pytest.approx(0.020, abs=1e-9)
    assert r.protrusion == pytest.approx(0.003, abs=1e-8)
    assert r.retrusion == pytest.approx(0.005, abs=1e-8)
    assert r.laterotrusion_l == pytest.approx(0.004, abs=1e-7)
    assert r.laterotrusion_r == pytest.approx(0.008, abs=1e-7)
    # At max opening phi = pi: y = 6 sin(2 pi + 0.3) - 2.
    assert r.deviation_at_max_opening == pytest.approx((6 * np.sin(0.3) - 2) / 1000, abs=1e-9)


def test_invalid_frames_are_left_out():
    _, pose = ip_motion()
    valid = np.ones(N, bool)
    valid[N // 2] = False  # the frame of largest opening
    pose[N // 2] = np.nan
    r = range_of_motion(pose, valid)
    assert r.max_opening < 0.020
    assert np.isfinite(r.deviation_at_max_opening)


def test_a_table_without_valid_frames_is_refused():
    with pytest.raises(BadDataError, match="no valid frame"):
        range_of_motion(np.zeros((5, 6)), np.zeros(5, bool))


def test_paths_of_a_back_and_forth_glide_and_a_circle():
    phi = np.linspace(0, 4 * np.pi, 2 * (N - 1) + 1)  # two periods
    rest = np.array([-0.09, 0.05, 0.02])
    direction = np.array([0.8, 0.0, -0.6])  # forward and down the eminence
    glide = rest + 0.010 * direction * ((1 - np.cos(phi)) / 2)[:, None]
    theta = phi / 2  # one turn
    circle = np.column_stack([0.004 * np.cos(theta), 0.004 * np.sin(theta), np.zeros_like(theta)])
    paths = landmark_paths({"condyle_l": glide, "mark": circle})
    length, displacement = paths["condyle_l"]
    assert length == pytest.approx(0.040, rel=1e-12)  # 10 mm out and back, twice
    assert displacement == pytest.approx(0.010, rel=1e-12)
    length, displacement = paths["mark"]
    step = theta[1] - theta[0]
    # The sampled circle is a polygon of chords 2 r sin(step / 2).
    assert length == pytest.approx(len(step * theta[1:]) * 2 * 0.004 * np.sin(step / 2), rel=1e-12)
    assert length == pytest.approx(2 * np.pi * 0.004, rel=1e-5)
    assert displacement == pytest.approx(0.008, rel=1e-12)  # the far side of the circle


def test_a_gap_breaks_a_path():
    p = np.column_stack([np.linspace(0, 0.01, 101), np.zeros(101), np.zeros(101)])
    p[40:60] = np.nan
    # Steps 0..39 and 60..100 are counted: 39 + 40 steps of 0.1 mm.
    assert path_length(p) == pytest.approx(79 * 1e-4, rel=1e-12)


def test_landmarks_in_the_rom():
    _, pose = ip_motion()
    cond = np.zeros((N, 3))
    cond[:, 0] = np.linspace(0, 0.012, N)
    r = range_of_motion(pose, landmarks={"condyle_r": cond})
    assert r.paths["condyle_r"] == pytest.approx((0.012, 0.012), rel=1e-12)
