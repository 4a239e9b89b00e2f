"""Chewing cycles on the opening signal: detection, per-cycle parameters, flags.

The rule (docs/analysis.md, "Chewing cycles"):

1. The opening signal is ``-(z - z_rest)`` of the IP; invalid frames are gaps,
   bridged by straight lines for the detection only.
2. Each cycle has one opening peak: a peak of the opening whose prominence is at
   least ``PROMINENCE_FRACTION`` of the recording's own opening range and at least
   ``MIN_PROMINENCE_M``, and at least ``MIN_CYCLE_S`` after the previous peak.
3. A cycle starts at its opening onset: the last frame before its peak at which
   the opening is within ``OCCLUSAL_BAND_M`` of its lowest value since the
   previous peak (the moment the jaw leaves occlusion). It lasts until the next
   cycle's onset; the last cycle ends when the opening first comes back within
   the band of its lowest value after the peak.
4. Flags: ``edge`` (the recording starts or ends inside the cycle, out of
   occlusion, or the cycle touches its first or last frame: it may be
   incomplete), ``gap`` (invalid frames inside it), ``low_amplitude`` (opening
   below ``LOW_AMPLITUDE_FRACTION`` of the median cycle's).
5. Fewer than ``MIN_CYCLES`` cycles, or cycles whose median lasts longer than
   ``MAX_MEDIAN_CYCLE_S``, are no chewing.

Pure numpy on SI arrays; the loops run over cycles (a few per second), never frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks

from ..errors import BadDataError
from ..track import sampling_rate
from .rom import opening

# Peak prominence against the recording's own opening range, and an absolute floor
# far above optical jaw tracking noise (some 0.05 mm): a tremor is no chewing cycle.
PROMINENCE_FRACTION = 0.2
MIN_PROMINENCE_M = 1.0e-3
# Shortest cycle: human chewing runs at about 1-2 Hz (Po et al. 2011), so two peaks
# closer than 0.3 s (above 3.3 Hz) are one cycle's ripple, not two cycles.
MIN_CYCLE_S = 0.3
# Occlusion: within 0.2 mm of the lowest opening (a few times the noise floor).
OCCLUSAL_BAND_M = 0.2e-3
LOW_AMPLITUDE_FRACTION = 0.5
# The occlusal level of a whole recording, for the edge flag: this percentile of the opening.
OCCLUSION_PERCENTILE = 5.0
# What lies before the first cycle or after the last is rest when its range is below
# this fraction of the recording's: less than the prominence a cycle needs.
REST_FRACTION = PROMINENCE_FRACTION
# The band for a signal of no fixed unit (chewing_window): 1% of its range.
SIGNAL_BAND_FRACTION = 0.01
# Fewer opening peaks than this is no chewing.
MIN_CYCLES = 2
# Nor are cycles whose median lasts longer than this (below 0.5 Hz, slower than any
# chewing rate Po et al. 2011 report): those are deliberate openings.
MAX_MEDIAN_CYCLE_S = 2.0
FLAGS = ("edge", "gap", "low_amplitude")


@dataclass
class Cycles:
    """Chewing cycles of a recording, SI; one entry per cycle in each array.

    Attributes
    ----------
    start, peak, end : (N,) int
        Frame indices of onset, opening peak and end.
    start_s, peak_s, end_s, duration_s : (N,) float, seconds
    opening : (N,) float, m -- peak opening minus the opening at onset
    lateral : (N,) float, m -- lateral (y) width of the cycle's path
    opening_speed, closing_speed : (N,) float, m/s -- peak speed of opening and closing
    frontal_area : (N,) float, m^2 -- area the path encloses in the frontal plane (y-z)
    flags : list of N str -- ``FLAGS`` joined by ``;``, '' for a clean cycle
    window_s : (float, float), seconds -- the chewing part (``chewing_part``)
    """

    start: np.ndarray
    peak: np.ndarray
    end: np.ndarray
    start_s: np.ndarray
    peak_s: np.ndarray
    end_s: np.ndarray
    duration_s: np.ndarray
    opening: np.ndarray
    lateral: np.ndarray
    opening_speed: np.ndarray
    closing_speed: np.ndarray
    frontal_area: np.ndarray
    flags: list[str]
    window_s: tuple[float, float]

    def __len__(self) -> int:
        """Return the number of cycles."""
        return len(self.start)

    @property
    def clean(self) -> np.ndarray:
        """(N,) bool: the cycles without flags."""
        return np.array([f == "" for f in self.flags], bool)

    def summary(self) -> dict:
        """Cycle count, frequency (1 / median duration, Hz) and duration CV of the clean cycles.

        With no clean cycle, all cycles count; ``flagged`` says how many carry a flag.
        """
        use = self.clean if self.clean.any() else np.ones(len(self), bool)
        d = self.duration_s[use]
        cv = float(np.std(d, ddof=1) / np.mean(d)) if d.size > 1 else float("nan")
        return {
            "cycles": len(self),
            "flagged": int((~self.clean).sum()),
            "frequency_hz": float(1.0 / np.median(d)),
            "duration_cv": cv,
        }


def _max(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(x.max()) if x.size else float("nan")


def _bridged(signal: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Bridge the gaps of a signal by straight lines (for peak finding only)."""
    idx = np.arange(len(signal))
    return np.interp(idx, idx[ok], signal[ok])


def find_peaks_rule(time_s: np.ndarray, signal: np.ndarray, ok: np.ndarray, *, min_prominence):
    """Find the opening peaks by the module's rule (step 2), on a gap-bridged signal.

    Parameters
    ----------
    time_s : (T,) float, seconds, uniformly spaced
    signal : (T,) float -- an opening-like signal (up = open)
    ok : (T,) bool -- usable frames
    min_prominence : float -- the absolute floor, in the unit of ``signal``

    Returns
    -------
    peaks : (N,) int
    bridged : (T,) float -- the signal with gaps bridged
    """
    rate = sampling_rate(time_s, source="the pose table")
    bridged = _bridged(signal, ok)
    prominence = max(PROMINENCE_FRACTION * float(np.ptp(signal[ok])), min_prominence)
    distance = max(1, int(np.ceil(MIN_CYCLE_S * rate)))
    peaks, _ = find_peaks(bridged, prominence=prominence, distance=distance)
    return peaks, bridged


def _bounds(o: np.ndarray, peaks: np.ndarray, band: float) -> tuple[np.ndarray, np.ndarray]:
    """Onset and end frame of each cycle (step 3); a loop over cycles."""
    onsets = np.empty(len(peaks), int)
    lo = 0
    for k, p in enumerate(peaks):
        seg = o[lo : p + 1]
        onsets[k] = lo + int(np.flatnonzero(seg <= seg.min() + band)[-1])
        lo = p
    tail = o[peaks[-1] :]
    last_end = peaks[-1] + int(np.flatnonzero(tail <= tail.min() + band)[0])
    return onsets, np.append(onsets[1:], last_end)


def _frontal_area(y: np.ndarray, z: np.ndarray) -> float:
    """Area enclosed by the closed polygon (y, z), shoelace formula; NaN samples skipped."""
    ok = np.isfinite(y) & np.isfinite(z)
    y, z = y[ok], z[ok]
    if y.size < 3:
        return float("nan")
    return float(0.5 * abs(np.dot(y, np.roll(z, -1)) - np.dot(np.roll(y, -1), z)))


def detect_cycles(time_s: np.ndarray, pose: np.ndarray, valid: np.ndarray | None = None) -> Cycles:
    """Detect chewing cycles and measure each one (the module's rule).

    Parameters
    ----------
    time_s : (T,) float, seconds, uniformly spaced
    pose : (T, 6) float, m and rad -- only the IP position is used
    valid : (T,) bool, optional -- ``False`` frames are gaps

    Returns
    -------
    Cycles
        SI; flagged cycles are kept, with their flags.

    Raises
    ------
    BadDataError
        No valid frame, or fewer than ``MIN_CYCLES`` opening peaks (no chewing).
    """
    time_s = np.asarray(time_s, float)
    P = np.asarray(pose, float)[:, :3]
    ok = np.isfinite(P).all(1) & (True if valid is None else np.asarray(valid, bool))
    if not ok.any():
        raise BadDataError("the pose table has no valid frame")
    P = np.where(ok[:, None], P, np.nan)
    o = opening(P)
    peaks, bridged = find_peaks_rule(time_s, o, ok, min_prominence=MIN_PROMINENCE_M)
    if len(peaks) < MIN_CYCLES:
        raise BadDataError(
            f"no chewing: {len(peaks)} opening peak(s) stand out by "
            f"{PROMINENCE_FRACTION:.0%} of the opening range and {MIN_PROMINENCE_M * 1e3:g} mm, "
            f"{MIN_CYCLE_S:g} s apart; chewing needs at least {MIN_CYCLES}"
        )
    start, end = _bounds(bridged, peaks, OCCLUSAL_BAND_M)
    median_s = float(np.median(time_s[end] - time_s[start]))
    if median_s > MAX_MEDIAN_CYCLE_S:
        raise BadDataError(
            f"no chewing: the {len(peaks)} opening cycles last {median_s:.3g} s (median), "
            f"slower than chewing (at most {MAX_MEDIAN_CYCLE_S:g} s)"
        )
    speed = np.gradient(o, time_s)  # central differences; NaN next to a gap
    amplitude = bridged[peaks] - bridged[start]
    rows = [_one_cycle(P, speed, ok, s, p, e) for s, p, e in zip(start, peaks, end, strict=True)]
    lateral, up, down, area, gap = (np.array(c) for c in zip(*rows, strict=True))
    low = amplitude < LOW_AMPLITUDE_FRACTION * np.median(amplitude)
    # Occlusion is the lowest 5 % of the opening; a recording that starts or ends above
    # its band (or on a cycle's bound) cut that cycle: it may be incomplete.
    occlusion = float(np.percentile(o[ok], OCCLUSION_PERCENTILE)) + OCCLUSAL_BAND_M
    first, last = np.flatnonzero(ok)[[0, -1]]
    edge = (start <= first) | (end >= last)
    edge[0] |= bool(o[first] > occlusion)
    edge[-1] |= bool(o[last] > occlusion)
    flags = [
        ";".join(n for n, f in zip(FLAGS, fl, strict=True) if f)
        for fl in zip(edge, gap, low, strict=True)
    ]
    return Cycles(
        start=start,
        peak=peaks,
        end=end,
        start_s=time_s[start],
        peak_s=time_s[peaks],
        end_s=time_s[end],
        duration_s=time_s[end] - time_s[start],
        opening=amplitude,
        lateral=lateral.astype(float),
        opening_speed=up.astype(float),
        closing_speed=down.astype(float),
        frontal_area=area.astype(float),
        flags=flags,
        window_s=chewing_part(time_s, bridged, ok, start[0], end[-1]),
    )


def chewing_part(time_s, signal, ok, first: int, last: int) -> tuple[float, float]:
    """Find the chewing part: first onset to last end, where what lies outside is rest.

    An end of the recording outside the cycles counts as rest when the signal's
    range there is below ``REST_FRACTION`` of its whole range (less than a cycle's
    prominence); otherwise (a recording that starts or ends chewing) that end is kept.

    Parameters
    ----------
    time_s : (T,) float, s
    signal : (T,) float -- the opening-like signal, gaps bridged
    ok : (T,) bool -- usable frames
    first, last : int -- the first cycle's onset and the last cycle's end

    Returns
    -------
    (start_s, end_s) : float, seconds
    """
    whole = float(np.ptp(signal[ok]))
    frames = np.flatnonzero(ok)
    head, tail = signal[: first + 1][ok[: first + 1]], signal[last:][ok[last:]]
    start = first if np.ptp(head) <= REST_FRACTION * whole else frames[0]
    end = last if np.ptp(tail) <= REST_FRACTION * whole else frames[-1]
    return float(time_s[start]), float(time_s[end])


def _one_cycle(P, speed, ok, s: int, p: int, e: int):
    """Lateral width, peak opening and closing speed, frontal area and gap of one cycle."""
    y = P[s : e + 1, 1]
    lateral = float(np.ptp(y[np.isfinite(y)])) if np.isfinite(y).any() else float("nan")
    return (
        lateral,
        _max(speed[s : p + 1]),
        _max(-speed[p : e + 1]),
        _frontal_area(P[s : e + 1, 1], P[s : e + 1, 2]),
        bool((~ok[s : e + 1]).any()),
    )


def chewing_window(time_s: np.ndarray, signals: np.ndarray) -> tuple[float, float] | None:
    """Find the chewing part of a recording from any signals that move with the jaw.

    The signals' first principal component, turned so that the first valid frame
    lies below its median (recordings start closed), takes the place of the
    opening in the cycle rule; the chewing part runs from the first cycle's onset
    to the last one's end (``chewing_part``).

    Parameters
    ----------
    time_s : (T,) float, seconds, uniformly spaced
    signals : (T, M) float -- e.g. muscle lengths, metres; NaN rows are gaps

    Returns
    -------
    (start_s, end_s) or None
        None when fewer than ``MIN_CYCLES`` cycles are found.
    """
    Y = np.asarray(signals, float)
    ok = np.isfinite(Y).all(1)
    if ok.sum() < 3:
        return None
    Yc = Y[ok] - Y[ok].mean(0)
    _, _, vt = np.linalg.svd(Yc, full_matrices=False)
    score = np.full(len(Y), np.nan)
    score[ok] = Yc @ vt[0]
    if score[ok][0] > np.median(score[ok]):
        score = -score
    peaks, bridged = find_peaks_rule(time_s, score, ok, min_prominence=0.0)
    if len(peaks) < MIN_CYCLES:
        return None
    start, end = _bounds(bridged, peaks, SIGNAL_BAND_FRACTION * float(np.ptp(score[ok])))
    if np.median(time_s[end] - time_s[start]) > MAX_MEDIAN_CYCLE_S:
        return None
    return chewing_part(time_s, bridged, ok, start[0], end[-1])
