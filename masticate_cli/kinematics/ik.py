"""The IK stage: a pose trajectory in, the lengths table of docs/formats.md out."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..columns import MM_PER_M, TIME, VALID, accel_columns, length_columns, speed_columns
from ..errors import BadDataError
from ..track import PoseTable, sampling_rate
from .differentiate import derivatives, savgol_settings
from .geometry import Geometry
from .legs import leg_lengths, length_rates

CHUNK_FRAMES = 1 << 14


@dataclass
class IKResult:
    """Muscle lengths along a trajectory, SI.

    Attributes
    ----------
    time_s : (T,) float, seconds
    lengths : (T, 6) float, metres
        NaN on invalid frames.
    speed, accel : (T, 6) float, m/s and m/s^2, or None
        None when the rates were not asked for.
    valid : (T,) bool, or None
        The pose table's flags (None: every frame valid).
    settings : dict
        What the provenance records: rates, rate_hz, the differentiator.
    muscles : tuple of str, optional
        The column names ``to_frame`` uses.
    """

    time_s: np.ndarray
    lengths: np.ndarray
    speed: np.ndarray | None
    accel: np.ndarray | None
    valid: np.ndarray | None
    settings: dict
    muscles: tuple[str, ...] | None = None

    def to_frame(self, muscles=None) -> pd.DataFrame:
        """Return the lengths table (docs/formats.md; mm, mm/s, mm/s^2), names from the geometry."""
        muscles = self.muscles if muscles is None else muscles
        cols = {TIME: self.time_s}
        parts = [(length_columns(muscles), self.lengths)]
        if self.speed is not None:
            parts += [(speed_columns(muscles), self.speed), (accel_columns(muscles), self.accel)]
        for names, values in parts:
            # One contiguous array a column, taken over by pandas without another copy.
            cols.update((name, values[:, k] * MM_PER_M) for k, name in enumerate(names))
        if self.valid is not None:
            cols[VALID] = self.valid
        return pd.DataFrame(cols, copy=False)


def inverse_kinematics(poses: PoseTable, geometry: Geometry, *, rates: bool = True) -> IKResult:
    """Compute the muscle lengths (Eq. 4) and, optionally, their speed and acceleration.

    Speeds and accelerations come from the Jacobian and the pose rates
    (``kinematics.length_rates``); the pose rates from Savitzky-Golay
    differentiation (``differentiate``). Invalid frames carry NaN throughout.

    Parameters
    ----------
    poses : PoseTable
        Poses (T, 6) in m/rad; with ``rates``, uniformly sampled.
    geometry : Geometry
        The platform (attachments in metres).
    rates : bool
        Also compute the speeds and accelerations.

    Returns
    -------
    IKResult
        ``lengths`` (T, 6) metres; ``speed`` m/s and ``accel`` m/s^2, or None.

    Raises
    ------
    BadDataError
        With ``rates``, a time column that is not uniform, or fewer frames than
        the differentiator's window.
    """
    all_valid = poses.valid is None or bool(poses.valid.all())
    X = poses.pose if all_valid else np.where(poses.valid[:, None], poses.pose, np.nan)
    a, b = geometry.skull, geometry.mandible
    settings: dict = {"rates": rates}
    lengths = np.empty_like(X)
    speed = accel = None
    if rates:
        rate_hz = sampling_rate(poses.time_s, source=poses.source, hint="use --no-rates")
        speed, accel = np.empty_like(X), np.empty_like(X)
        settings["rate_hz"] = rate_hz
        settings["differentiator"] = savgol_settings(rate_hz)
        window = settings["differentiator"]["window_samples"]
        if len(X) < window:
            raise BadDataError(
                f"{poses.source}: {len(X)} frames are too few for the speeds and "
                f"accelerations ({window} at {rate_hz:g} Hz); use --no-rates"
            )
    # Chunks of frames bound the temporaries (leg vectors are (T, 6, 3)), so the peak
    # memory follows the tables, not ten times them; each chunk is vectorised.
    T = len(X)
    for lo in range(0, T, CHUNK_FRAMES):
        hi = min(lo + CHUNK_FRAMES, T)
        lengths[lo:hi] = leg_lengths(X[lo:hi], a, b)
        if rates:
            # Half a window of context each side makes the chunk's derivatives those of
            # the whole trajectory: inside, Savitzky-Golay is a plain convolution.
            c0, c1 = max(0, lo - window // 2), min(T, hi + window // 2)
            c0 = max(0, min(c0, c1 - window))  # at least a window, where T allows
            c1 = min(T, max(c1, c0 + window))
            X_dot, X_ddot = derivatives(X[c0:c1], rate_hz)
            inner = slice(lo - c0, hi - c0)
            speed[lo:hi], accel[lo:hi] = length_rates(X[lo:hi], X_dot[inner], X_ddot[inner], a, b)
    return IKResult(poses.time_s, lengths, speed, accel, poses.valid, settings, geometry.muscles)
