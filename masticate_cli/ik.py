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
        cols = {TIME: self.time_s}
        cols.update(zip(length_columns(muscles), (self.lengths * MM_PER_M).T, strict=True))
        if self.speed is not None:
            cols.update(zip(speed_columns(muscles), (self.speed * MM_PER_M).T, strict=True))
            cols.update(zip(accel_columns(muscles), (self.accel * MM_PER_M).T, strict=True))
        if self.valid is not None:
            cols[VALID] = self.valid
        return pd.DataFrame(cols)


def inverse_kinematics(poses: PoseTable, geometry: Geometry, *, rates: bool = True) -> IKResult:
    """Muscle lengths (Eq. 4) and, optionally, their speed and acceleration.

    Speeds and accelerations come from the Jacobian and the pose rates
    (``kinematics.length_rates``); the pose rates from Savitzky-Golay
    differentiation (``differentiate``). Invalid frames carry NaN throughout.
    """
    X = np.where(poses.mask[:, None], poses.pose, np.nan)
    lengths = leg_lengths(X, geometry.skull, geometry.mandible)
    settings: dict = {"rates": rates}
    speed = accel = None
    if rates:
        rate_hz = sampling_rate(poses.time_s, source=poses.source)
        X_dot, X_ddot = derivatives(X, rate_hz)
        speed, accel = length_rates(X, X_dot, X_ddot, geometry.skull, geometry.mandible)
        settings["rate_hz"] = rate_hz
        settings["differentiator"] = savgol_settings(rate_hz)
    return IKResult(poses.time_s, lengths, speed, accel, poses.valid, settings)
