"""Time derivatives of sampled trajectories.

Savitzky-Golay differentiation: a quintic fitted by least squares over a
sliding window, differentiated analytically (scipy.signal.savgol_filter with
``deriv``). At 250 fps the default window of 15 samples (60 ms) keeps the
error on a sine below 0.01 % (first derivative) and 0.4 % (second) up to 7 Hz,
the top of the chewing band after the 7 Hz low-pass (measured; see
tests/test_differentiate.py), and smooths what noise is left rather than
amplifying it as a plain second difference does. Ends use polynomial fits
(mode="interp"): no zero padding, but a larger error over the first and last
half-window.
"""

import numpy as np
from scipy.ndimage import maximum_filter1d
from scipy.signal import savgol_filter

from ..errors import UsageError

DEFAULT_WINDOW_S = 0.06
DEFAULT_POLYORDER = 5


def savgol_settings(rate_hz: float, *, window_s: float = DEFAULT_WINDOW_S) -> dict:
    """Return the Savitzky-Golay settings used at ``rate_hz``: the window in odd samples."""
    # odd, and long enough for the polynomial
    window = max(round(float(window_s * rate_hz)) | 1, DEFAULT_POLYORDER + 2 | 1)
    return {
        "method": "savitzky-golay",
        "window_samples": window,
        "window_s": window / rate_hz,
        "polyorder": DEFAULT_POLYORDER,
    }


def derivatives(values: np.ndarray, rate_hz: float, *, window_s: float = DEFAULT_WINDOW_S):
    """First and second time derivative along axis 0.

    Parameters
    ----------
    values : (T, ...) float -- uniformly sampled signal
    rate_hz : float -- sampling rate

    Returns
    -------
    first, second : (T, ...) float -- per second and per second squared.
        NaN wherever the window touches a NaN sample.
    """
    settings = savgol_settings(rate_hz, window_s=window_s)
    window = settings["window_samples"]
    values = np.asarray(values, dtype=float)
    if values.shape[0] < window:
        raise UsageError(
            f"need at least {window} frames to differentiate at {rate_hz:g} Hz, "
            f"got {values.shape[0]}"
        )
    dt = 1.0 / rate_hz
    kw = dict(window_length=window, polyorder=DEFAULT_POLYORDER, delta=dt, axis=0, mode="interp")
    nan = np.isnan(values)
    if nan.any():
        # savgol_filter would spread a NaN into the whole edge fit; mark the
        # window around each missing sample instead.
        filled = np.where(nan, 0.0, values)
        first = savgol_filter(filled, deriv=1, **kw)
        second = savgol_filter(filled, deriv=2, **kw)
        touched = maximum_filter1d(nan, size=window, axis=0, mode="nearest")
        first[touched] = np.nan
        second[touched] = np.nan
        return first, second
    return savgol_filter(values, deriv=1, **kw), savgol_filter(values, deriv=2, **kw)
