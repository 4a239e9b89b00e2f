"""What the paper concludes about the muscles, as measurements.

- ``fit_harmonics``: lengths as a Fourier series of K harmonics of one shared
  chewing frequency f0 (the paper: "approximated by harmonic series functions"),
  series(t) = mean + sum_k a_k cos(2 pi k f0 t + phase_k).
- ``muscle_summary``: per-muscle range and peak lengthening speed, ranked as
  measured (the paper reports the temporalis changing most).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from ..columns import MM_PER_M
from ..errors import BadDataError, UsageError
from .options import HarmonicsOptions

DEFAULT_HARMONICS = HarmonicsOptions.harmonics_k
F0_BAND_HZ = (0.3, 5.0)
# Fisher's g test: a periodogram peak counts as periodic below this false-alarm probability.
PERIODIC_ALPHA = 1e-3
MIN_PERIODS = 2.0
# A column whose spread is within this many ulps of its mean is constant (no R^2, no f0).
CONSTANT_ULPS = 1e3


def _varying(Y: np.ndarray) -> np.ndarray:
    """(M,) bool: the columns of Y (T, M) that vary by more than round-off."""
    scale = np.maximum(np.abs(Y).max(0, initial=0), np.finfo(float).tiny)
    return np.ptp(Y, axis=0) > CONSTANT_ULPS * np.finfo(float).eps * scale


@dataclass
class HarmonicFit:
    """Per-muscle harmonic series (SI).

    f0_hz : float -- shared fundamental
    mean : (M,) metres
    amplitude, phase : (M, K) metres, radians
    r2, rms : (M,) -- coefficient of determination, residual RMS (metres)
    """

    f0_hz: float
    mean: np.ndarray
    amplitude: np.ndarray
    phase: np.ndarray
    r2: np.ndarray
    rms: np.ndarray
    f0_estimated: bool

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """Evaluate the series at times t (N,) s: (N, M) metres."""
        k = np.arange(1, self.amplitude.shape[1] + 1)
        arg = 2 * np.pi * self.f0_hz * np.asarray(t)[:, None, None] * k + self.phase[None]
        return self.mean + np.sum(self.amplitude[None] * np.cos(arg), axis=-1)


def _design(t, f0, K):
    k = np.arange(1, K + 1)
    arg = 2 * np.pi * f0 * t[:, None] * k
    return np.column_stack([np.ones_like(t), np.cos(arg), np.sin(arg)])


def _lstsq(t, Y, f0, K):
    A = _design(t, f0, K)
    coef, *_ = np.linalg.lstsq(A, Y, rcond=None)
    return coef, Y - A @ coef


def periodic_in_band(Z: np.ndarray, dt: float) -> bool:
    """Tell whether any column has a periodogram peak in F0_BAND_HZ above white noise.

    Fisher's g test on the unpadded periodogram (DC and Nyquist left out):
    g = max I_k / sum I_k, false-alarm probability about m (1 - g)^(m - 1).
    A constant column has no periodogram at all.

    Parameters
    ----------
    Z : (N, M) float
        Standardised columns (any unit: only the spectrum's shape matters).
    dt : float, seconds
        The sample interval.

    Returns
    -------
    bool
        True when some column's false-alarm probability is below PERIODIC_ALPHA.
    """
    n = Z.shape[0]
    freqs = np.fft.rfftfreq(n, dt)[1 : (n - 1) // 2 + 1]
    power = np.abs(np.fft.rfft(Z, axis=0)[1 : (n - 1) // 2 + 1]) ** 2
    band = (freqs >= F0_BAND_HZ[0]) & (freqs <= F0_BAND_HZ[1])
    total = power.sum(0)
    m = power.shape[0]
    if not band.any() or m < 2:
        return False
    live = total > 0
    g = power[band][:, live].max(0, initial=0) / total[live] if live.any() else np.zeros(0)
    p = m * (1 - g) ** (m - 1)
    return bool(np.any(p < PERIODIC_ALPHA))


def _check_nyquist(K: int, f0_hz: float, nyquist: float) -> None:
    # As with a given f0: no fit of harmonics at or above Nyquist (exit 2, not a warning).
    if K * f0_hz >= nyquist:
        raise UsageError(
            f"harmonics {K} of the estimated f0 {f0_hz:.4g} Hz reach {K * f0_hz:.4g} Hz, "
            f"at or above the Nyquist frequency {nyquist:g} Hz of the data",
            param="harmonics",
        )


def estimate_f0(t: np.ndarray, Y: np.ndarray, K: int) -> float:
    """Estimate the fundamental frequency the columns of Y share.

    The peak of the summed, variance-normalised periodogram in F0_BAND_HZ, then
    refined by maximising the variance the K-harmonic series explains.

    Parameters
    ----------
    t : (N,) float, seconds
        Uniformly spaced.
    Y : (N, M) float
        The signals (any unit; each column is normalised by its spread).
    K : int
        Number of harmonics of the refining fit.

    Returns
    -------
    float, Hz

    Raises
    ------
    BadDataError
        No periodic component in F0_BAND_HZ (Fisher's g test), or a recording
        too short to resolve one.
    """
    varying = _varying(Y)
    Z = np.where(varying, (Y - Y.mean(0)) / np.where(varying, Y.std(0), 1.0), 0.0)
    dt = float(np.median(np.diff(t)))
    if not periodic_in_band(Z, dt):
        raise BadDataError(
            f"no periodic component: no periodogram peak in {F0_BAND_HZ[0]:g}-"
            f"{F0_BAND_HZ[1]:g} Hz stands above noise (Fisher's g test, p < {PERIODIC_ALPHA:g}); "
            "give --f0-hz to fit anyway"
        )
    n = 8 * len(t)
    freqs = np.fft.rfftfreq(n, dt)
    power = (np.abs(np.fft.rfft(Z, n=n, axis=0)) ** 2).sum(1)
    band = (freqs >= F0_BAND_HZ[0]) & (freqs <= F0_BAND_HZ[1])
    if not band.any():
        raise BadDataError(f"the recording is too short to find a frequency in {F0_BAND_HZ} Hz")
    peak = freqs[band][np.argmax(power[band])]
    width = 1.0 / (t[-1] - t[0])
    _check_nyquist(K, max(peak - width, F0_BAND_HZ[0] / 2), 0.5 / dt)  # before the costly fit

    def unexplained(f0):
        return float(np.sum(_lstsq(t, Z, f0, K)[1] ** 2))

    lo, hi = max(peak - width, F0_BAND_HZ[0] / 2), peak + width
    return float(
        minimize_scalar(unexplained, bounds=(lo, hi), method="bounded", options={"xatol": 1e-8}).x
    )


def _checked_inputs(t, lengths, harmonics) -> tuple[np.ndarray, np.ndarray]:
    # Shapes, dtypes and K as UsageErrors naming the parameter, never numpy's own errors.
    if isinstance(harmonics, bool) or not isinstance(harmonics, int | np.integer):
        raise UsageError(f"harmonics must be a whole number, got {harmonics!r}", param="harmonics")
    if harmonics < 1:
        raise UsageError(f"harmonics must be at least 1, got {harmonics}", param="harmonics")
    arrays = []
    for name, value, ndim in (("time_s", t, 1), ("lengths", lengths, 2)):
        arr = np.asarray(value)
        if arr.dtype == bool or np.iscomplexobj(arr) or arr.dtype.kind not in "iuf":
            raise UsageError(f"{name} must be real numbers, got {arr.dtype}", param=name)
        if arr.ndim != ndim:
            want = "(T,)" if ndim == 1 else "(T, M)"
            raise UsageError(f"{name} must be {want}, got shape {arr.shape}", param=name)
        arrays.append(arr.astype(float))
    if arrays[1].shape[0] != arrays[0].shape[0] or arrays[1].shape[1] < 1:
        raise UsageError(
            f"lengths must be (T, M) with T = {arrays[0].shape[0]} times, got shape "
            f"{arrays[1].shape}",
            param="lengths",
        )
    return arrays[0], arrays[1]


def fit_harmonics(
    t: np.ndarray,
    lengths: np.ndarray,
    *,
    harmonics: int = DEFAULT_HARMONICS,
    f0_hz: float | None = None,
) -> HarmonicFit:
    """Least-squares Fourier series of every column; frames with NaN are left out.

    Parameters
    ----------
    t : (T,) float, seconds
    lengths : (T, M) float, metres
    harmonics : int -- K
    f0_hz : float or None -- the fundamental; estimated from the data when None
    """
    t, Y = _checked_inputs(t, lengths, harmonics)
    ok = np.isfinite(Y).all(1)
    t, Y = t[ok], Y[ok]
    if len(t) < 2 * harmonics + 2:
        raise BadDataError(f"need more than {2 * harmonics + 1} valid frames, got {len(t)}")
    estimated = f0_hz is None
    nyquist = 0.5 / float(np.median(np.diff(t)))
    if not estimated and not (f0_hz > 0 and np.isfinite(f0_hz)):
        raise UsageError(f"f0_hz must be a positive number, got {f0_hz}", param="f0_hz")
    if not estimated and harmonics * f0_hz >= nyquist:
        raise UsageError(
            f"f0_hz {f0_hz:g} with {harmonics} harmonics reaches {harmonics * f0_hz:g} Hz, "
            f"at or above the Nyquist frequency {nyquist:g} Hz of the data",
            param="f0_hz",
        )
    if estimated:
        f0_hz = estimate_f0(t, Y, harmonics)
        _check_nyquist(harmonics, f0_hz, nyquist)
    span = float(t[-1] - t[0])
    if span * f0_hz < MIN_PERIODS:
        raise BadDataError(
            f"the window ({span:.3g} s) is shorter than {MIN_PERIODS:g} periods of f0 "
            f"{f0_hz:.4g} Hz ({MIN_PERIODS / f0_hz:.3g} s): amplitudes would be extrapolated"
        )
    coef, resid = _lstsq(t, Y, f0_hz, harmonics)
    c, s = coef[1 : 1 + harmonics].T, coef[1 + harmonics :].T
    ss_tot = np.sum((Y - Y.mean(0)) ** 2, axis=0)
    ss_res = np.sum(resid**2, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        # A constant column has no variance to explain: R^2 is undefined (NaN).
        r2 = np.where(_varying(Y), 1 - ss_res / ss_tot, np.nan)
    return HarmonicFit(
        float(f0_hz),
        coef[0],
        np.hypot(c, s),
        np.arctan2(-s, c),
        r2,
        np.sqrt(ss_res / len(t)),
        estimated,
    )


def harmonics_rows(fit: HarmonicFit, muscles) -> list[dict]:
    """Return the harmonics table of docs/formats.md, one row per muscle (mm, deg)."""
    rows = []
    for m, name in enumerate(muscles):
        row = {
            "muscle": name,
            "f0_hz": fit.f0_hz,
            "mean_mm": fit.mean[m] * MM_PER_M,
            "r2": fit.r2[m],
            "rms_mm": fit.rms[m] * MM_PER_M,
        }
        for k in range(fit.amplitude.shape[1]):
            row[f"a{k + 1}_mm"] = fit.amplitude[m, k] * MM_PER_M
            row[f"phase{k + 1}_deg"] = float(np.rad2deg(fit.phase[m, k]))
        rows.append(row)
    return rows


def muscle_summary(result, geometry) -> list[dict]:
    """Per muscle: min, max, range (mm, % of closed length), peak lengthening speed.

    Ranked by range, largest first, whatever the ranking shows.
    """
    closed = geometry.rest_lengths() * MM_PER_M
    rows = []
    for m, name in enumerate(geometry.muscles):
        col = result.lengths[:, m]
        col = col[np.isfinite(col)] * MM_PER_M
        if col.size == 0:
            continue
        speed = np.nan
        if result.speed is not None and np.isfinite(result.speed[:, m]).any():
            speed = float(np.nanmax(result.speed[:, m]) * MM_PER_M)
        rows.append(
            {
                "muscle": name,
                "min_mm": float(col.min()),
                "max_mm": float(col.max()),
                "range_mm": float(np.ptp(col)),
                "range_pct": float(np.ptp(col) / closed[m] * 100),
                "closed_mm": float(closed[m]),
                "peak_speed_mm_s": speed,
            }
        )
    rows.sort(key=lambda r: r["range_mm"], reverse=True)
    for rank, r in enumerate(rows, start=1):
        r["rank"] = rank
    return rows
