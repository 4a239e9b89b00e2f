"""The analysis API: SI in and out, the same answers as the analysis modules' closed forms."""

import numpy as np
import pytest

import masticate_cli as mc
from masticate_cli.errors import UsageError
from masticate_cli.track import PoseTable

from .chewing_motion import RATE_HZ, chewing

PERIODS = [0.7, 0.9, 0.8, 1.0]
AMPLITUDES = [15.0, 10.0, 18.0, 12.0]


@pytest.fixture(scope="module")
def motion():
    return chewing(PERIODS, AMPLITUDES, [3.0, -2.0, 4.0, 2.5])


def test_arrays_need_their_rate_and_give_seconds(motion):
    t, pose, _ = motion
    with pytest.raises(UsageError, match="rate_hz"):
        mc.detect_cycles(pose)
    c = mc.detect_cycles(pose, rate_hz=RATE_HZ)
    table = mc.detect_cycles(PoseTable(t, pose, None, "<test>", {}))
    assert len(c) == len(PERIODS) and np.array_equal(c.start_s, table.start_s)
    assert c.summary()["frequency_hz"] == pytest.approx(1 / np.median(PERIODS), rel=0.02)


def test_range_of_motion_is_in_metres(motion):
    _, pose, _ = motion
    assert mc.range_of_motion(pose).max_opening == pytest.approx(max(AMPLITUDES) / 1000, abs=1e-9)


def test_helical_axes_and_hinge_in_si(motion):
    _, pose, _ = motion
    axes, mean, hinge = mc.helical_axes(pose, rate_hz=RATE_HZ)
    # The synthetic jaw turns about y (beta) as it opens: the mean axis is +y.
    np.testing.assert_allclose(mean.direction, [0.0, 1.0, 0.0], atol=1e-9)
    assert (axes.angle >= np.deg2rad(5) - 1e-12).all() and hinge.rms_residual >= 0
    with pytest.raises(UsageError, match="min_angle"):
        mc.helical_axes(pose, min_angle=4.0)


def test_noise_floor_of_an_array(motion):
    rng = np.random.default_rng(2)
    pose = rng.normal(0, 1e-5, (1000, 6))
    with pytest.raises(UsageError, match="rate_hz"):
        mc.noise_floor(pose)
    floor = mc.noise_floor(pose, rate_hz=RATE_HZ)
    np.testing.assert_allclose(floor.rms, 1e-5, rtol=0.07)


def test_millimetres_and_degrees_are_refused_as_in_the_rest_of_the_api(motion):
    _, pose, _ = motion
    mm = pose.copy()
    mm[:, :3] *= 1000.0
    deg = np.degrees(pose)
    deg[:, :3] = pose[:, :3]
    deg[:, 3:] *= 100.0  # 100x: some angle beyond one turn, whatever the motion
    for call in (
        lambda p: mc.range_of_motion(p),
        lambda p: mc.detect_cycles(p, rate_hz=RATE_HZ),
        lambda p: mc.helical_axes(p, rate_hz=RATE_HZ),
        lambda p: mc.noise_floor(p, rate_hz=RATE_HZ),
    ):
        with pytest.raises(UsageError, match="look like millimetres"):
            call(mm)
        with pytest.raises(UsageError, match="look like degrees"):
            call(deg)


def test_landmark_paths_must_be_metres_and_one_row_per_pose(motion):
    _, pose, _ = motion
    path = np.zeros((len(pose), 3))
    assert "c" in mc.range_of_motion(pose, landmarks={"c": path}).paths
    with pytest.raises(UsageError, match="look like millimetres"):
        mc.range_of_motion(pose, landmarks={"c": path + 10000.0})
    with pytest.raises(UsageError, match=r"must be \(\d+, 3\), one row per pose"):
        mc.range_of_motion(pose, landmarks={"c": path[:-5]})


@pytest.mark.parametrize(
    ("call", "fragment"),
    [
        (lambda p: mc.noise_floor(p, rate_hz=RATE_HZ, window_s=float("nan")), "window_s"),
        (lambda p: mc.noise_floor(p, rate_hz=RATE_HZ, window_s=-1.0), "window_s"),
        (lambda p: mc.detect_cycles(p, rate_hz="250"), "rate_hz"),
        (lambda p: mc.helical_axes(p, rate_hz=True), "rate_hz"),
    ],
)
def test_bad_settings_are_usage_errors_naming_them(motion, call, fragment):
    _, pose, _ = motion
    with pytest.raises(UsageError, match=fragment):
        call(pose)


def test_fk_solver_takes_a_model_file_as_forward_kinematics_does():
    from masticate_cli.resources import default_model_path

    solver = mc.FKSolver(model=default_model_path())
    assert type(solver.model).__name__ == "MLP"
