"""Driving the robot: actuator setpoints at the controller rate, feasibility, time scaling.

A motion is a C2 interpolant of the muscle lengths, L(t) with M columns in
metres, whose speed and acceleration come analytically from the interpolant
itself (never from finite differences of the samples):

- ``SplineMotion``: a cubic spline through the samples of a lengths table
  (scipy ``CubicSpline``, not-a-knot ends), C2 between and at the knots;
- ``HarmonicMotion``: the series of ``analysis/harmonics.py``,
  mean + sum_k a_k cos(2 pi k f0 t + phase_k), over N cycles.

Slowing the motion uniformly by k (L_k(tau) = L(tau / k)) leaves the stroke
unchanged and divides the speed by k and the acceleration by k^2, so the
smallest k that respects every speed and acceleration limit is
k = max(1, max_i v_i / v_lim_i, max_i sqrt(a_i / a_lim_i)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.interpolate import CubicSpline

from ..analysis.harmonics import HarmonicFit
from ..columns import MM_PER_M, TIME, accel_columns, length_columns, speed_columns
from ..errors import BadDataError
from ..kinematics.geometry import ActuatorLimits

# A setpoint counts as over a limit only beyond this relative tolerance, so that a
# motion slowed to touch a limit exactly is not flagged for the last bit of rounding.
LIMIT_RTOL = 1e-9
LIMITS = ("length_min", "length_max", "speed", "accel")


class SplineMotion:
    """Cubic-spline interpolant of sampled lengths.

    Parameters
    ----------
    time_s : (T,) float, seconds, strictly increasing, T >= 2
    lengths : (T, M) float, metres, finite
    """

    kind = "cubic spline (scipy CubicSpline, not-a-knot)"

    def __init__(self, time_s: np.ndarray, lengths: np.ndarray):
        self.spline = CubicSpline(np.asarray(time_s, float), np.asarray(lengths, float), axis=0)
        self.start_s, self.end_s = float(time_s[0]), float(time_s[-1])

    def __call__(self, t: np.ndarray, nu: int = 0) -> np.ndarray:
        """Evaluate the nu-th time derivative at t (N,) s: (N, M), m/s^nu."""
        return self.spline(t, nu)

    def peaks(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact peak |speed| (M,) m/s and |acceleration| (M,) m/s^2 of the spline.

        The acceleration is piecewise linear, so its extremes lie on the knots;
        the speed is piecewise quadratic, so its extremes lie on the knots or
        where the acceleration crosses zero inside a piece.
        """
        x, c = self.spline.x, self.spline.c  # c: (4, T-1, M), piece i in powers of (t - x_i)
        accel = np.abs(self.spline(x, 2)).max(0)
        speed = np.abs(self.spline(x, 1)).max(0)
        h = np.diff(x)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            dt = -c[1] / (3 * c[0])  # S''(dt) = 6 c0 dt + 2 c1 = 0
        inside = np.isfinite(dt) & (dt > 0) & (dt < h)
        dt = np.where(inside, dt, 0.0)
        v = 3 * c[0] * dt**2 + 2 * c[1] * dt + c[2]
        speed = np.maximum(speed, np.where(inside, np.abs(v), 0.0).max(0))
        return speed, accel


class HarmonicMotion:
    """The harmonic series of a fit, from t = 0 over ``cycles`` periods 1 / f0.

    Parameters
    ----------
    fit : HarmonicFit -- f0 (Hz), mean (M,) m, amplitude and phase (M, K) m, rad
    cycles : int -- how many periods the motion lasts
    """

    kind = "harmonic series (mean + sum_k a_k cos(2 pi k f0 t + phase_k))"

    def __init__(self, fit: HarmonicFit, cycles: int):
        self.fit = fit
        self.start_s, self.end_s = 0.0, cycles / fit.f0_hz

    def __call__(self, t: np.ndarray, nu: int = 0) -> np.ndarray:
        """Evaluate the nu-th time derivative at t (N,) s: (N, M), m/s^nu.

        d^nu/dt^nu cos(w t + phi) = w^nu cos(w t + phi + nu pi / 2).
        """
        t = np.asarray(t, float)[:, None]
        out = np.zeros((t.shape[0], self.fit.mean.size)) + (self.fit.mean if nu == 0 else 0.0)
        # A loop over the K harmonics (a handful), vectorised over frames: memory stays (N, M).
        for k in range(self.fit.amplitude.shape[1]):
            w = 2 * np.pi * self.fit.f0_hz * (k + 1)
            arg = w * t + self.fit.phase[:, k] + nu * np.pi / 2
            out += self.fit.amplitude[:, k] * w**nu * np.cos(arg)
        return out

    def peaks(self) -> tuple[np.ndarray, np.ndarray]:
        """Peak |speed| (M,) m/s and |acceleration| (M,) m/s^2 over one period.

        The series is periodic, so one period holds every peak: a dense grid
        (256 points per period of the highest harmonic) finds each peak, and
        Newton's method on the next derivative polishes it to rounding level.
        """
        K = self.fit.amplitude.shape[1]
        t = np.arange(256 * K) / (256 * K * self.fit.f0_hz)
        out = []
        for nu in (1, 2):
            g = np.abs(self(t, nu))
            best = g.max(0)
            tk = t[np.argmax(g, axis=0)]
            cols = np.arange(g.shape[1])
            for _ in range(6):
                step = self(tk, nu + 1)[cols, cols] / self(tk, nu + 2)[cols, cols]
                tk = tk - np.where(np.isfinite(step), step, 0.0)
            best = np.maximum(best, np.abs(self(tk, nu)[cols, cols]))
            out.append(best)
        return out[0], out[1]


def harmonics_from_table(df: pd.DataFrame, muscles, *, source: str) -> HarmonicFit:
    """Read the HarmonicFit of a harmonics table (docs/formats.md; mm, deg) in muscle order."""
    for col in ("muscle", "f0_hz", "mean_mm", "a1_mm", "phase1_deg"):
        if col not in df.columns:
            raise BadDataError(f"{source}: harmonics table has no column {col!r}")
    names = df["muscle"].astype(str).tolist()
    missing = [m for m in muscles if m not in names]
    if missing:
        raise BadDataError(f"{source}: no harmonics row for muscle(s) {', '.join(missing)}")
    dup = sorted({m for m in names if names.count(m) > 1})
    if dup:
        raise BadDataError(f"{source}: more than one harmonics row for muscle {dup[0]!r}")
    rows = df.set_index(df["muscle"].astype(str)).loc[list(muscles)]
    K = 1
    while f"a{K + 1}_mm" in df.columns and f"phase{K + 1}_deg" in df.columns:
        K += 1
    cols = ["f0_hz", "mean_mm"] + [
        f"{p}{k}_{u}" for k in range(1, K + 1) for p, u in (("a", "mm"), ("phase", "deg"))
    ]
    try:
        values = rows[cols].to_numpy(dtype=float)
    except (ValueError, TypeError):
        raise BadDataError(f"{source}: harmonics table has a non-numeric cell") from None
    if not np.isfinite(values).all():
        raise BadDataError(f"{source}: harmonics table has NaN or infinite values")
    f0 = values[:, 0]
    if not (f0[0] > 0 and np.allclose(f0, f0[0], rtol=1e-12, atol=0)):
        raise BadDataError(f"{source}: f0_hz must be one positive value shared by all muscles")
    amplitude = values[:, 2::2] / MM_PER_M
    phase = np.deg2rad(values[:, 3::2])
    M = len(muscles)
    return HarmonicFit(
        float(f0[0]),
        values[:, 1] / MM_PER_M,
        amplitude,
        phase,
        np.full(M, np.nan),
        np.full(M, np.nan),
        False,
    )


@dataclass
class Setpoints:
    """Sampled actuator commands (SI).

    Attributes
    ----------
    time_s : (N,) float, seconds
        Controller time, k times the motion's time.
    length : (N, M) float, metres
    speed : (N, M) float, m/s
    accel : (N, M) float, m/s^2
    """

    time_s: np.ndarray
    length: np.ndarray
    speed: np.ndarray
    accel: np.ndarray

    def to_frame(self, muscles) -> pd.DataFrame:
        """Return the setpoints table: time_s, <muscle>_mm, <muscle>_mm_s, <muscle>_mm_s2."""
        data = {TIME: self.time_s}
        for names, values in (
            (length_columns(muscles), self.length),
            (speed_columns(muscles), self.speed),
            (accel_columns(muscles), self.accel),
        ):
            data.update(zip(names, (values * MM_PER_M).T, strict=True))
        return pd.DataFrame(data)


def setpoint_count(motion, rate_hz: float, *, time_scale: float = 1.0) -> int:
    """How many setpoints ``sample`` writes: the slowed duration at rate_hz, ends included."""
    rows = np.floor((motion.end_s - motion.start_s) * time_scale * rate_hz + 1e-9) + 1
    # Beyond int64 (e.g. --rate-hz 1e308) the count is only compared with the cap.
    return int(rows) if rows < 2**62 else 2**62


def sample(motion, rate_hz: float, *, time_scale: float = 1.0) -> Setpoints:
    """Sample a motion slowed by ``time_scale`` = k at ``rate_hz`` (Hz).

    Controller time tau runs from k * start to k * end in steps of 1 / rate_hz;
    the commands are L(tau / k), L'(tau / k) / k and L''(tau / k) / k^2.

    Parameters
    ----------
    motion : SplineMotion or HarmonicMotion
        A C2 motion: ``motion(t, nu)`` is the nu-th derivative (N, M) in m/s^nu.
    rate_hz : float, Hz
        The controller rate.
    time_scale : float
        k >= 1; 1 plays the motion at its own speed.

    Returns
    -------
    Setpoints
        ``time_s`` (N,) s, then ``length`` (N, M) m, ``speed`` m/s, ``accel`` m/s^2.
    """
    k = float(time_scale)
    tau = np.arange(setpoint_count(motion, rate_hz, time_scale=k)) / rate_hz
    t = motion.start_s + tau / k
    return Setpoints(k * motion.start_s + tau, motion(t, 0), motion(t, 1) / k, motion(t, 2) / k**2)


@dataclass
class TimeScale:
    """The smallest uniform slow-down that respects the rate limits.

    Attributes
    ----------
    k : float
        The factor (>= 1) by which the motion is slowed.
    muscle : int or None
        Index of the muscle whose limit binds (None: no rate limit).
    limit : str
        ``"speed"`` or ``"accel"`` (``""`` when no rate limit).
    ratio : float
        That muscle's v / v_lim or sqrt(a / a_lim), so k = max(1, ratio).
    """

    k: float
    muscle: int | None
    limit: str
    ratio: float


def time_scale(
    peak_speed: np.ndarray, peak_accel: np.ndarray, limits: ActuatorLimits | None
) -> TimeScale:
    """Return the time-scale factor k = max(1, v / v_lim, sqrt(a / a_lim)) over all limits.

    Parameters
    ----------
    peak_speed : (M,) float, m/s
        Peak lengthening speed of each muscle at the original speed.
    peak_accel : (M,) float, m/s^2
        Peak length acceleration of each muscle at the original speed.
    limits : ActuatorLimits or None
        The actuator limits (NaN: no limit); None: no limits at all.

    Returns
    -------
    TimeScale
    """
    if limits is None or not limits.has_rate_limit:
        return TimeScale(1.0, None, "", float("nan"))
    with np.errstate(invalid="ignore"):
        ratios = np.column_stack([peak_speed / limits.speed, np.sqrt(peak_accel / limits.accel)])
    ratios = np.where(np.isfinite(ratios), ratios, -np.inf)
    m, j = np.unravel_index(int(np.argmax(ratios)), ratios.shape)
    ratio = float(ratios[m, j])
    return TimeScale(max(1.0, ratio), int(m), ("speed", "accel")[j], ratio)


def _no_limits(M: int) -> ActuatorLimits:
    return ActuatorLimits(np.full((M, 2), np.nan), np.full(M, np.nan), np.full(M, np.nan))


def first_violations(sp: Setpoints, limits: ActuatorLimits | None) -> dict[str, np.ndarray]:
    """Map each limit name to (M,) times (s) of the first sample over it, NaN when none."""
    M = sp.length.shape[1]
    limits = _no_limits(M) if limits is None else limits
    lo, hi = limits.length[:, 0], limits.length[:, 1]
    slack = LIMIT_RTOL * np.where(np.isfinite(hi), hi, 0.0)
    with np.errstate(invalid="ignore"):
        over = {  # (N, M) bool each; comparisons with NaN limits are False
            "length_min": sp.length < lo - slack,
            "length_max": sp.length > hi + slack,
            "speed": np.abs(sp.speed) > limits.speed * (1 + LIMIT_RTOL),
            "accel": np.abs(sp.accel) > limits.accel * (1 + LIMIT_RTOL),
        }
    return {
        name: np.where(hit.any(0), sp.time_s[np.argmax(hit, axis=0)], np.nan)
        for name, hit in over.items()
    }


def feasibility(sp: Setpoints, limits: ActuatorLimits | None, muscles, *, k: float) -> pd.DataFrame:
    """Return the feasibility report of the setpoints as written: one row per muscle (mm units).

    Margins are percent headroom: for speed and acceleration (lim - peak) / lim;
    for the stroke (min - length_min) / stroke and (length_max - max) / stroke.
    Negative means violated; NaN where no limit is set.
    ``first_violation_s`` is the first sample over any limit (NaN when none),
    ``first_violation_limit`` which limit that was; ``time_scale`` is k.
    """
    limits = _no_limits(len(muscles)) if limits is None else limits
    first = first_violations(sp, limits)
    times = np.column_stack([first[name] for name in LIMITS])  # (M, 4)
    lo, hi = limits.length[:, 0], limits.length[:, 1]
    stroke = hi - lo
    L_min, L_max = sp.length.min(0), sp.length.max(0)
    peak_v, peak_a = np.abs(sp.speed).max(0), np.abs(sp.accel).max(0)
    rows = []
    for m, name in enumerate(muscles):
        hit = np.isfinite(times[m])
        j = int(np.nanargmin(times[m])) if hit.any() else -1
        rows.append(
            {
                "muscle": name,
                "min_mm": L_min[m] * MM_PER_M,
                "max_mm": L_max[m] * MM_PER_M,
                "peak_speed_mm_s": peak_v[m] * MM_PER_M,
                "peak_accel_mm_s2": peak_a[m] * MM_PER_M,
                "length_min_mm": lo[m] * MM_PER_M,
                "length_max_mm": hi[m] * MM_PER_M,
                "speed_limit_mm_s": limits.speed[m] * MM_PER_M,
                "accel_limit_mm_s2": limits.accel[m] * MM_PER_M,
                "length_min_margin_pct": (L_min[m] - lo[m]) / stroke[m] * 100,
                "length_max_margin_pct": (hi[m] - L_max[m]) / stroke[m] * 100,
                "speed_margin_pct": (1 - peak_v[m] / limits.speed[m]) * 100,
                "accel_margin_pct": (1 - peak_a[m] / limits.accel[m]) * 100,
                "first_violation_s": float(times[m, j]) if hit.any() else np.nan,
                "first_violation_limit": LIMITS[j] if hit.any() else "",
                "time_scale": float(k),
            }
        )
    return pd.DataFrame(rows)
