"""Gap filling and the zero-lag low-pass of marker tracks (ingest's steps 2 and 3).

Short gaps (up to ``max_gap_s``) are filled by a cubic, flagged; longer gaps stay
missing. The zero-lag Butterworth low-pass (scipy ``butter(..., output="sos")`` +
``sosfiltfilt``) runs on each contiguous run of each coordinate. The design
frequency is corrected (Winter) so the -3 dB point of the double pass is the
cutoff asked for: with n the order of one pass,
tan(pi f_design / fs) = tan(pi f_c / fs) / (sqrt(2) - 1)^(1 / (2 n)).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, sosfiltfilt

from ..errors import BadDataError, UsageError
from ..options import IngestOptions
from ..track import runs

DEFAULT_CUTOFF_HZ = IngestOptions.cutoff_hz
DEFAULT_FILTER_ORDER = IngestOptions.filter_order  # per pass; zero-lag: twice this
DEFAULT_MAX_GAP_S = IngestOptions.max_gap_s
# Butterworth designs below this fraction of the frame rate are numerically singular
# (measured: order 4 fails near 1e-10, order 1 near 1e-20); 1e-6 keeps a margin.
MIN_CUTOFF_RATIO = 1e-6
# Each end of a filtered run is extended by a quadratic fitted over EDGE_FIT x the
# filter's padding and carried EDGE_PAD x it out (both 0.12 s at 7 Hz and 250 Hz):
# see ``_filtfilt_run``. Longer fits cannot follow chewing (2 mm at the end of the
# bundled track with 6 x); shorter extensions leave the transient in the run.
EDGE_FIT = 2
EDGE_PAD = 2


def fill_short_gaps(xyz: np.ndarray, time_s: np.ndarray, max_gap_frames: int):
    """Fill NaN runs up to ``max_gap_frames`` long, per marker.

    A cubic is fitted by least squares to the seen samples on both sides of the
    gap (as many as the gap is long, at least 10 a side), so the fill follows
    the motion without threading the measurement noise. Runs at the ends of the
    recording and longer runs stay NaN. Loops over gaps, not frames.

    Parameters
    ----------
    xyz : (T, M, 3) float, metres
        NaN where a marker was not seen.
    time_s : (T,) float, seconds
    max_gap_frames : int
        The longest run filled, in frames.

    Returns
    -------
    filled_xyz : (T, M, 3) float, metres
    filled : (T, M) bool
        The samples that were filled.
    """
    out = xyz.copy()
    filled = np.zeros(xyz.shape[:2], dtype=bool)
    for m in range(xyz.shape[1]):
        seen = np.isfinite(xyz[:, m]).all(1)
        for a, b in runs(~seen):
            if b - a > max_gap_frames or a == 0 or b == len(seen):
                continue
            n = max(10, b - a)
            ctx = np.r_[max(a - n, 0) : a, b : min(b + n, len(seen))]
            ctx = ctx[seen[ctx]]
            if ctx.size < 8:
                continue
            t0 = time_s[a]
            coef = np.polynomial.polynomial.polyfit(time_s[ctx] - t0, xyz[ctx, m], 3)
            out[a:b, m] = np.polynomial.polynomial.polyval(time_s[a:b] - t0, coef).T
            filled[a:b, m] = True
    return out, filled


def butter_design(cutoff_hz: float, rate_hz: float, order: int) -> dict:
    """Design the zero-lag low-pass, with Winter's correction for the double pass.

    Parameters
    ----------
    cutoff_hz : float, Hz
        The -3 dB point wanted of the double (forward-backward) pass.
    rate_hz : float, Hz
        The frame rate.
    order : int
        Butterworth order of one pass.

    Returns
    -------
    dict
        ``design_hz`` (the corrected design frequency, Hz) and the settings the
        provenance records.

    Raises
    ------
    UsageError
        A cutoff outside (0, Nyquist), below ``MIN_CUTOFF_RATIO`` of the rate,
        or whose correction reaches Nyquist.
    """
    nyquist = rate_hz / 2
    if not 0 < cutoff_hz < nyquist:
        raise UsageError(
            f"cutoff_hz must be in (0, {nyquist:g}) at {rate_hz:g} fps, got {cutoff_hz}",
            param="cutoff_hz",
        )
    if cutoff_hz < MIN_CUTOFF_RATIO * rate_hz:  # below this the design is singular
        raise UsageError(
            f"cutoff_hz {cutoff_hz:g} is too low at {rate_hz:g} fps "
            f"(at least {MIN_CUTOFF_RATIO:g} x the frame rate)",
            param="cutoff_hz",
        )
    correction = (np.sqrt(2.0) - 1.0) ** (1.0 / (2 * order))
    warped = np.tan(np.pi * cutoff_hz / rate_hz) / correction
    design_hz = float(np.arctan(warped) * rate_hz / np.pi)
    if design_hz >= nyquist:
        raise UsageError(
            f"cutoff_hz {cutoff_hz} is too close to Nyquist for a corrected design",
            param="cutoff_hz",
        )
    return {
        "type": "butterworth low-pass, zero-lag (sosfiltfilt)",
        "order_per_pass": order,
        "effective_order": 2 * order,
        "cutoff_hz": cutoff_hz,
        "design_hz": design_hz,
        "correction": "Winter: -3 dB of the double pass at cutoff_hz",
    }


def lowpass(
    values: np.ndarray,
    rate_hz: float,
    *,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    order: int = DEFAULT_FILTER_ORDER,
):
    """Zero-lag low-pass along axis 0, each contiguous finite run separately.

    Parameters
    ----------
    values : (T, ...) float; NaN marks missing samples (left NaN)

    Returns
    -------
    filtered : same shape; runs too short to filter (below sosfiltfilt's padding) are NaN
    design : dict -- the settings actually used
    """
    design = butter_design(cutoff_hz, rate_hz, order)
    sos = butter(order, design["design_hz"], btype="low", fs=rate_hz, output="sos")
    flat = values.reshape(values.shape[0], -1)
    out = np.full_like(flat, np.nan)
    padlen = filter_padlen(sos)
    if flat.shape[0] <= padlen:
        raise BadDataError(
            f"{flat.shape[0]} frames are too few for the zero-lag low-pass: order {order} "
            f"needs more than {padlen}; use --no-filter for such a short track"
        )
    finite = np.isfinite(flat)
    if finite.all():
        return _filtfilt_run(sos, flat, padlen).reshape(values.shape), design
    # Columns sharing a pattern of gaps are filtered together.
    patterns: dict[bytes, list[int]] = {}
    for j in range(flat.shape[1]):
        patterns.setdefault(finite[:, j].tobytes(), []).append(j)
    for cols in patterns.values():
        for a, b in runs(finite[:, cols[0]]):
            if b - a > padlen:
                out[a:b, cols] = _filtfilt_run(sos, flat[a:b, cols], padlen)
    return out.reshape(values.shape), design


def _filtfilt_run(sos: np.ndarray, x: np.ndarray, padlen: int) -> np.ndarray:
    """``sosfiltfilt`` of one run (T, K), its ends extended by a least-squares quadratic.

    sosfiltfilt's own odd extension reflects the end sample, noise and all, so
    the last 0.06 s before a gap carried up to 0.51 mm and 0.44 deg of edge
    transient on the bundled track (0.32 mm and 0.25 deg with this extension). A
    quadratic fitted over the last EDGE_FIT x padlen samples (of each end) and
    carried EDGE_PAD x padlen samples out moves the transient outside the run.

    Parameters
    ----------
    sos : (S, 6) float -- the filter
    x : (T, K) float -- one run, every sample finite, T > padlen
    padlen : int -- sosfiltfilt's default padding (``filter_padlen``)

    Returns
    -------
    (T, K) float -- the run, filtered forward and backward
    """
    n = len(x)
    fit = min(n, EDGE_FIT * padlen)
    ext = EDGE_PAD * padlen
    k = np.arange(fit, dtype=float)
    head = np.polynomial.polynomial.polyfit(k, x[:fit], 2)
    tail = np.polynomial.polynomial.polyfit(k, x[n - fit :], 2)
    before = np.polynomial.polynomial.polyval(np.arange(-ext, 0, dtype=float), head).T
    after = np.polynomial.polynomial.polyval(np.arange(fit, fit + ext, dtype=float), tail).T
    y = sosfiltfilt(sos, np.concatenate([before, x, after]), axis=0)
    return y[ext : ext + n]


def filter_padlen(sos: np.ndarray) -> int:
    """Return ``sosfiltfilt``'s default edge padding (samples): a run must be longer."""
    return int(3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum())))
