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
