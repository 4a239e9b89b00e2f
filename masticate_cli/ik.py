"""The IK stage: a pose trajectory in, the lengths table of CONTRACT.md out."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .columns import MM_PER_M, TIME, VALID, accel_columns, length_columns, speed_columns
from .differentiate import derivatives, savgol_settings
from .geometry import Geometry
from .kinematics import leg_lengths, length_rates
from .tables import PoseTable, sampling_rate

CHUNK_FRAMES = 1 << 16


@dataclass
class IKResult:
    """Muscle lengths along a trajectory, SI.

    lengths : (T, 6) float, metres (NaN on invalid frames)
    speed, accel : (T, 6) float, m/s and m/s^2, or None
    """

    time_s: np.ndarray
    lengths: np.ndarray
    speed: np.ndarray | None
    accel: np.ndarray | None
    valid: np.ndarray | None
    settings: dict

    def to_frame(self, muscles) -> pd.DataFrame:
        """The lengths table of CONTRACT.md (mm, mm/s, mm/s^2)."""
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
    """Muscle lengths (Eq. 4) and, optionally, their speed and acceleration.

    Speeds and accelerations come from the Jacobian and the pose rates
    (``kinematics.length_rates``); the pose rates from Savitzky-Golay
    differentiation (``differentiate``). Invalid frames carry NaN throughout.
    """
    X = np.where(poses.mask[:, None], poses.pose, np.nan)
    a, b = geometry.skull, geometry.mandible
    settings: dict = {"rates": rates}
    lengths = np.empty_like(X)
    speed = accel = None
    if rates:
        rate_hz = sampling_rate(poses.time_s, source=poses.source)
        X_dot, X_ddot = derivatives(X, rate_hz)
        speed, accel = np.empty_like(X), np.empty_like(X)
        settings["rate_hz"] = rate_hz
        settings["differentiator"] = savgol_settings(rate_hz)
    # Chunks of frames bound the (T, 6, 3) temporaries of the leg vectors, so the
    # peak memory follows the tables, not ten times them; each chunk is vectorised.
    for lo in range(0, len(X), CHUNK_FRAMES):
        part = slice(lo, lo + CHUNK_FRAMES)
        lengths[part] = leg_lengths(X[part], a, b)
        if rates:
            speed[part], accel[part] = length_rates(X[part], X_dot[part], X_ddot[part], a, b)
    return IKResult(poses.time_s, lengths, speed, accel, poses.valid, settings)
