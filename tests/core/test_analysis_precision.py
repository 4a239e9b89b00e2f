"""Noise floor, marker jitter and Winter's cutoff against noise of known size."""

import numpy as np
import pytest

from masticate_cli.analysis.precision import marker_jitter, noise_floor, winter_cutoff
from masticate_cli.errors import BadDataError

RATE = 250.0
SIGMA = np.array([5e-5, 5e-5, 8e-5, *np.deg2rad([0.02, 0.03, 0.02])])  # m and rad


def still(n, rng, sigma=SIGMA):
    pose = np.array([0.001, -0.002, -0.0005, 0.01, 0.02, -0.01]) + rng.normal(0, sigma, (n, 6))
    return np.arange(n) / RATE, pose


def test_white_noise_of_known_sigma_is_recovered():
    t, pose = still(2000, np.random.default_rng(3))
    floor = noise_floor(t, pose)
    np.testing.assert_allclose(floor.rms, SIGMA, rtol=0.05)  # 3 standard errors at n ~ 1900
    assert (floor.ci[:, 0] < floor.rms).all() and (floor.rms < floor.ci[:, 1]).all()


def test_its_95_percent_interval_covers_sigma_95_percent_of_the_time():
    """Six axes per draw, 100 draws: 600 intervals, each a 95 % interval for its sigma."""
    rng = np.random.default_rng(4)
    hits = np.zeros(6)
    for _ in range(100):
        t, pose = still(600, rng)
        floor = noise_floor(t, pose)
        hits += (floor.ci[:, 0] < SIGMA) & (SIGMA < floor.ci[:, 1])
    # Binomial(600, 0.95): 570 +- 5.3; the bounds are about 3.5 standard deviations out.
    assert 551 <= hits.sum() <= 589


def test_a_slow_drift_is_not_counted_as_noise():
    t, pose = still(2000, np.random.default_rng(5))
    pose[:, 0] += 0.0008 * t / t[-1]  # 0.8 mm over the trial: still, but drifting
    floor = noise_floor(t, pose)
    assert floor.rms[0] == pytest.approx(SIGMA[0], rel=0.06)


def test_a_noisy_first_and_last_sample_do_not_make_a_still_trial_move():
    # At the ends the running median sees padded copies of the first and last sample
    # and collapses to them: two samples of 0.8 mm noise there are not a 1.6 mm drift.
    t, pose = still(750, np.random.default_rng(8))
    pose[0, 0] += 0.0008
    pose[-1, 0] -= 0.0008
    floor = noise_floor(t, pose)
    assert floor.rms[0] == pytest.approx(SIGMA[0], rel=0.1)


def test_a_rest_trial_that_moves_is_refused():
    t, pose = still(1000, np.random.default_rng(6))
    pose[:, 2] -= 0.005 * np.sin(np.pi * t / t[-1])  # opens 5 mm
    with pytest.raises(BadDataError, match="not still"):
        noise_floor(t, pose)


def test_marker_jitter_of_white_noise():
    rng = np.random.default_rng(7)
    xyz = np.array([[0.1, 0.2, 1.2], [0.15, 0.2, 1.25]]) + rng.normal(0, 1e-4, (3000, 2, 3))
    xyz[100:200, 1] = np.nan  # a dropout
    jitter = marker_jitter(xyz, RATE)
    np.testing.assert_allclose(jitter, np.sqrt(3) * 1e-4, rtol=0.04)


def test_winter_residual_line_meets_the_noise_and_the_cutoff_lies_above_the_signal():
    rng = np.random.default_rng(8)
    t = np.arange(1500) / RATE
    signal = 0.010 * np.sin(2 * np.pi * 1.5 * t) + 0.004 * np.sin(2 * np.pi * 3.0 * t)
    sigma = 5e-4
    x = np.column_stack([signal, 0.5 * signal]) + rng.normal(0, sigma, (1500, 2))
    w = winter_cutoff(x, RATE)
    # White noise left above fc has RMS sigma sqrt(1 - 2 fc / rate): the line's 0 Hz value is sigma.
    assert w.intercept == pytest.approx(sigma, rel=0.1)
    assert 3.0 < w.cutoff_hz < 15.0
