"""A landmark hold's still part: where the pointer's tip rests on the landmark.

``calibrate`` finds it by the rule below when the protocol gives no ``window_s``,
and checks a given one against its trial.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d

from ..columns import MM_PER_M
from ..errors import BadDataError
from ..track import runs

# The still-part rule: the tip, relative to its cluster and averaged over
# SMOOTH_S, moves slower than STILL_MM_S (speed over SMOOTH_S) for at least
# MIN_HOLD_S; the longest such run is the hold. A pointer's tip scatters about
# 1 mm per frame (0.2 mm camera noise on markers 30-40 mm apart, levered 120 mm
# to the tip); 0.2 s of averaging brings that to about 2 mm/s of apparent speed
# at 250 Hz and takes out a hand's 8-12 Hz tremor, while placing and lifting the
# pointer is far faster than 5 mm/s.
SMOOTH_S = 0.2
STILL_MM_S = 5.0
# Spread (MAD, per axis) of the tip over a hold's still part. Digitising with a
# hand-held pointer gives tenths of a mm; more than this is a tip that moved.
MAX_HOLD_MAD_MM = 2.0
MIN_HOLD_S = 0.3


def still_window(
    local: np.ndarray, time_s: np.ndarray, rate_hz: float, *, source: str
) -> np.ndarray:
    """Find a hold's still part: the longest run slower than STILL_MM_S, of MIN_HOLD_S or more.

    Parameters
    ----------
    local : (T, 3) float, metres -- the tip relative to its cluster, NaN unseen
    time_s : (T,) float, seconds
    rate_hz : float, Hz

    Returns
    -------
    (T,) bool -- the still frames

    Raises
    ------
    BadDataError
        When the tip never stays still that long.
    """
    width = max(1, round(SMOOTH_S * rate_hz))
    seen = np.isfinite(local).all(1)
    smooth = np.full_like(local, np.nan)
    for a, b in runs(seen):  # average within each seen run only
        smooth[a:b] = uniform_filter1d(local[a:b], size=min(width, b - a), axis=0, mode="nearest")
    h = max(1, width // 2)
    speed = np.full(len(local), np.inf)
    if len(local) > 2 * h:
        step = np.linalg.norm(smooth[2 * h :] - smooth[: -2 * h], axis=1)
        speed[h:-h] = np.where(np.isfinite(step), step, np.inf) * rate_hz / (2 * h)
    still = speed * MM_PER_M < STILL_MM_S
    best = max(runs(still), key=lambda r: r[1] - r[0], default=(0, 0))
    if (best[1] - best[0]) / rate_hz < MIN_HOLD_S:
        slowest = float(np.min(speed)) * MM_PER_M
        raise BadDataError(
            f"{source}: the pointer tip never stays still for {MIN_HOLD_S:g} s (slower than "
            f"{STILL_MM_S:g} mm/s relative to its cluster; slowest {slowest:.3g} mm/s); "
            "give window_s"
        )
    rows = np.zeros(len(local), dtype=bool)
    rows[best[0] : best[1]] = True
    return rows


def check_window(window, time_s: np.ndarray, source: str) -> None:
    """Refuse a hold's window_s that reaches past its trial (it would be clipped in silence)."""
    step = float(np.median(np.diff(time_s))) if len(time_s) > 1 else 0.0
    start, end = float(time_s[0]), float(time_s[-1])
    if window[0] < start - step or window[1] > end + step:
        raise BadDataError(
            f"{source}: window_s [{window[0]:g}, {window[1]:g}] s reaches outside the trial "
            f"({start:g}-{end:g} s)"
        )
