import numpy as np
import pytest

from masticate_cli.errors import UsageError
from masticate_cli.kinematics.differentiate import derivatives, savgol_settings


@pytest.mark.parametrize("f_hz", [1.0, 3.0, 7.0])
def test_savitzky_golay_derivatives_of_a_sine_at_250_fps(f_hz):
    fs = 250.0
    t = np.arange(0, 3, 1 / fs)
    w = 2 * np.pi * f_hz
    d1, d2 = derivatives(np.sin(w * t), fs)
    inner = slice(20, -20)
    # The accuracy the module docstring states: 0.01 % and 0.4 % up to 7 Hz.
    assert np.max(np.abs(d1[inner] - w * np.cos(w * t[inner]))) < 1e-4 * w
    assert np.max(np.abs(d2[inner] + w**2 * np.sin(w * t[inner]))) < 4e-3 * w**2


def test_window_is_odd_and_about_60_ms_at_250_fps():
    s = savgol_settings(250.0)
    assert s["window_samples"] % 2 == 1 and s["window_samples"] == 15


def test_nan_poisons_only_the_window_around_it():
    fs = 250.0
    x = np.sin(np.arange(200) / fs * 6.0)
    x[100] = np.nan
    d1, _ = derivatives(x, fs)
    assert np.isnan(d1[93:108]).all()
    assert np.isfinite(d1[:90]).all() and np.isfinite(d1[111:]).all()


def test_too_short_a_series_is_refused():
    with pytest.raises(UsageError, match="at least 15 frames"):
        derivatives(np.zeros(5), 250.0)
