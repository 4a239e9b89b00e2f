"""The noise floor of a recording: pose noise at rest, marker jitter, Winter's cutoff.

- ``noise_floor``: per pose axis, the RMS about a running median of a rest
  trial (the median follows any slow drift, the RMS is the noise), with a
  chi-square confidence interval on the effective number of independent samples.
- ``marker_jitter``: the same, per marker, on the raw coordinates.
- ``winter_cutoff``: Winter's residual analysis (Winter 2009, Biomechanics and
  Motor Control of Human Movement, section 3.4.4.3) on a movement trial.

Pure numpy and scipy on SI arrays (time on axis 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter
from scipy.stats import chi2

from ..errors import BadDataError

DEFAULT_WINDOW_S = 0.4
CONFIDENCE = 0.95
# A rest trial whose running median moves more than this is not still.
STILL_M = 1.0e-3
STILL_RAD = np.deg2rad(1.0)
# Winter's grid: cutoffs from 0.5 Hz in 0.5 Hz steps up to this fraction of the rate
# (the design frequency of the corrected double pass must stay below Nyquist), and the
# noise line fitted over the upper half of the grid.
WINTER_STEP_HZ = 0.5
WINTER_TOP_FRACTION = 0.35
WINTER_NOISE_FROM = 0.5


@dataclass
class NoiseFloor:
    """Per-quantity noise at rest, SI.

    Attributes
    ----------
    rms : (Q,) float -- RMS about the running median, corrected for the median's own
        noise (m for positions, rad for angles)
    ci : (Q, 2) float -- its confidence interval (``CONFIDENCE``), same units
    n_eff : (Q,) float -- effective number of independent samples
    frames : int -- frames used
    window : int -- running-median width, frames
    """

    rms: np.ndarray
    ci: np.ndarray
    n_eff: np.ndarray
    frames: int
    window: int


@dataclass
class WinterCutoff:
    """Winter's residual analysis: the suggested cutoff and the curve it comes from.

    Attributes
    ----------
    cutoff_hz : float, Hz -- where the residual falls to the noise line's intercept
    intercept : float -- the noise line at 0 Hz (an estimate of the noise RMS), signal units
    cutoffs_hz : (K,) float, Hz
    residuals : (K,) float -- RMS of signal minus filtered signal at each cutoff
    """

    cutoff_hz: float
    intercept: float
    cutoffs_hz: np.ndarray
    residuals: np.ndarray


def _odd_window(window_s: float, rate_hz: float, frames: int) -> int:
    w = round(window_s * rate_hz) | 1
    if w < 3 or 2 * w > frames:
        raise BadDataError(
            f"the running median of {window_s:g} s spans {w} frames; the trial has {frames} "
            "(it needs at least two windows)"
        )
    return w


def _effective_n(residual: np.ndarray) -> np.ndarray:
    """Bartlett's effective sample size n / (1 + 2 sum rho_k), summed up to the first rho <= 0."""
    n = residual.shape[0]
    r = residual - residual.mean(0)
    spec = np.fft.rfft(r, n=2 * n, axis=0)
    acf = np.fft.irfft(np.abs(spec) ** 2, axis=0)[:n]
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = acf / acf[0]
    positive = np.cumprod(rho[1:] > 0, axis=0).astype(bool)
    tau = 1.0 + 2.0 * np.where(positive, rho[1:], 0.0).sum(0)
    return np.clip(n / tau, 2.0, n)


def rms_about_median(values: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """RMS about a running median, and the median itself.

    The median of w white samples has variance pi sigma^2 / (2 w) and covariance
    sigma^2 / w with its centre sample, so the residual's mean square is
    ``sigma^2 (1 - (2 - pi/2) / w)``; the RMS returned is divided by its root.

    Parameters
    ----------
    values : (T, Q) float
    window : int, odd

    Returns
    -------
    rms : (Q,) float -- corrected noise RMS, over the frames half a window from either end
    median : (T, Q) float
    """
    med = median_filter(values, size=(window, 1), mode="nearest")
    # Half a window at each end has a median of padded samples: left out of the RMS.
    inner = slice(window // 2, len(values) - window // 2)
    resid = (values - med)[inner]
    rms = np.sqrt(np.mean(resid**2, axis=0) / (1.0 - (2.0 - np.pi / 2) / window))
    return rms, med


def noise_floor(
    time_s: np.ndarray,
    pose: np.ndarray,
    valid: np.ndarray | None = None,
    *,
    window_s: float = DEFAULT_WINDOW_S,
) -> NoiseFloor:
    """Pose noise at rest: RMS about a running median per axis, with its confidence interval.

    Parameters
    ----------
    time_s : (T,) float, seconds, uniformly spaced
    pose : (T, 6) float, m and rad -- a rest (still) trial
    valid : (T,) bool, optional -- invalid frames are left out
    window_s : float, s -- running-median width

    Returns
    -------
    NoiseFloor
        Six quantities: x, y, z (m), gamma, beta, alpha (rad).

    Raises
    ------
    BadDataError
        No valid frame, a trial shorter than the window, or a trial that is not
        still (its running median moves more than ``STILL_M`` or ``STILL_RAD``).
    """
    X = np.asarray(pose, float)
    ok = np.isfinite(X).all(1) & (True if valid is None else np.asarray(valid, bool))
    if ok.sum() < 3:
        raise BadDataError("the rest trial has fewer than 3 valid frames")
    t, X = np.asarray(time_s, float)[ok], X[ok]
    rate = 1.0 / float(np.median(np.diff(t)))
    w = _odd_window(window_s, rate, len(X))
    rms, med = rms_about_median(X, w)
    h = w // 2
    # Over the inner frames only: at the ends the median is of padded samples, and
    # collapses towards the first or last raw sample (its noise, not a drift).
    drift = np.ptp(med[h : len(X) - h], axis=0)
    if drift[:3].max() > STILL_M or drift[3:].max() > STILL_RAD:
        raise BadDataError(
            f"the rest trial is not still: its running median moves {drift[:3].max() * 1e3:.3g} mm "
            f"and {np.rad2deg(drift[3:].max()):.3g} deg (allowed {STILL_M * 1e3:g} mm, "
            f"{np.rad2deg(STILL_RAD):g} deg)"
        )
    n_eff = _effective_n((X - med)[h : len(X) - h])
    lo, hi = chi2.ppf([(1 + CONFIDENCE) / 2, (1 - CONFIDENCE) / 2], (n_eff - 1)[:, None]).T
    ci = np.column_stack([rms * np.sqrt((n_eff - 1) / lo), rms * np.sqrt((n_eff - 1) / hi)])
    return NoiseFloor(rms, ci, n_eff, len(X), w)


def marker_jitter(xyz: np.ndarray, rate_hz: float, *, window_s: float = DEFAULT_WINDOW_S):
    """Each marker's jitter: RMS distance from its running median, over its seen frames.

    Parameters
    ----------
    xyz : (T, M, 3) float, metres -- raw marker positions (NaN: not seen)
    rate_hz : float, Hz
    window_s : float, s

    Returns
    -------
    (M,) float, metres -- ``sqrt(mean |p - median|^2)``, corrected as ``rms_about_median``;
    NaN for a marker seen in fewer frames than the window
    """
    T, M, _ = xyz.shape
    out = np.full(M, np.nan)
    w = _odd_window(window_s, rate_hz, T)
    for m in range(M):  # a loop over markers: each has its own frames seen
        seen = np.isfinite(xyz[:, m]).all(1)
        if seen.sum() >= w:
            rms, _ = rms_about_median(xyz[seen, m], w)
            out[m] = float(np.sqrt(np.sum(rms**2)))
    return out


def winter_cutoff(values: np.ndarray, rate_hz: float, *, order: int = 2) -> WinterCutoff:
    """Winter's residual analysis: the cutoff where signal distortion meets the noise passed.

    For each cutoff fc the residual R(fc) = RMS(x - lowpass(x, fc)) is computed
    over all columns; over the upper half of the grid R is the filtered-out noise
    alone, a straight line in fc whose value at 0 Hz estimates the noise RMS.
    The suggested cutoff is the lowest fc whose residual is at or below it.

    Parameters
    ----------
    values : (T, C) float -- raw coordinates of a movement trial (NaN: gaps)
    rate_hz : float, Hz
    order : int -- Butterworth order per pass, as in ingest

    Returns
    -------
    WinterCutoff
    """
    from ..motion.filtering import lowpass  # the pipeline's own zero-lag filter

    x = np.asarray(values, float).reshape(len(values), -1)
    top = WINTER_TOP_FRACTION * rate_hz
    cutoffs = np.arange(WINTER_STEP_HZ, top + 1e-9, WINTER_STEP_HZ)
    if cutoffs.size < 4:
        raise BadDataError(f"a rate of {rate_hz:g} Hz is too low for Winter's residual analysis")
    residuals = np.empty(len(cutoffs))
    for k, fc in enumerate(cutoffs):  # a loop over cutoffs: each filters the whole trial
        filtered, _ = lowpass(x, rate_hz, cutoff_hz=float(fc), order=order)
        diff = (x - filtered)[np.isfinite(filtered) & np.isfinite(x)]
        residuals[k] = np.sqrt(np.mean(diff**2)) if diff.size else np.nan
    noise = cutoffs >= WINTER_NOISE_FROM * cutoffs[-1]
    _, intercept = np.polyfit(cutoffs[noise], residuals[noise], 1)
    below = np.flatnonzero(residuals <= intercept)
    cutoff = float(cutoffs[below[0]]) if below.size else float(cutoffs[-1])
    return WinterCutoff(cutoff, float(intercept), cutoffs, residuals)
