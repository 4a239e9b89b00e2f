"""Synthetic chewing with known cycles: raised-cosine openings of given periods and amplitudes.

Every quantity the cycle rule reports has a closed form here: the opening of
cycle k is ``A_k (1 - cos 2 pi u) / 2`` with ``u = (t - t_k) / T_k``, its lateral
swing ``L_k sin 2 pi u``, with rest (occlusion) before and after.
"""

import numpy as np
import pandas as pd

from masticate_cli.columns import POSE_COLUMNS

RATE_HZ = 250.0


def chewing(periods, amplitudes_mm, laterals_mm, *, rest_s=(0.6, 0.7), start_u=0.0):
    """Poses (T, 6) m/rad, times (T,) s and the cycle start times t_k (s).

    ``start_u`` > 0 starts the recording that far into the first cycle (no rest before).
    """
    dt = 1.0 / RATE_HZ
    t0 = rest_s[0] if start_u == 0 else -start_u * periods[0]
    starts = t0 + np.concatenate([[0.0], np.cumsum(periods)[:-1]])
    end = starts[-1] + periods[-1] + rest_s[1]
    t = np.arange(0.0, end + dt / 2, dt)
    opening = np.zeros_like(t)
    lateral = np.zeros_like(t)
    for tk, T, A, L in zip(starts, periods, amplitudes_mm, laterals_mm, strict=True):
        u = (t - tk) / T
        inside = (u >= 0) & (u < 1)
        opening[inside] = A * (1 - np.cos(2 * np.pi * u[inside])) / 2
        lateral[inside] = L * np.sin(2 * np.pi * u[inside])
    pose = np.zeros((len(t), 6))
    pose[:, 0] = -0.3 * opening / 1000  # the IP moves back as the jaw opens
    pose[:, 1] = lateral / 1000
    pose[:, 2] = -opening / 1000
    pose[:, 4] = opening / 1000 / 0.1  # the jaw turns as it opens: 15 mm is 8.6 deg
    return t, pose, starts


def onset(tk, T, A_mm, band_mm):
    """Time the opening of a raised-cosine cycle passes ``band_mm``: its onset, s."""
    return tk + T / (2 * np.pi) * np.arccos(1 - 2 * band_mm / A_mm)


def write_pose(path, t, pose, valid=None):
    """Write poses (T, 6) m/rad as a pose-table CSV (mm, deg); returns the path."""
    df = pd.DataFrame({"time_s": t})
    scale = np.array([1000.0] * 3 + [np.rad2deg(1.0)] * 3)
    for k, c in enumerate(POSE_COLUMNS):
        df[c] = pose[:, k] * scale[k]
    if valid is not None:
        df["valid"] = valid
    df.to_csv(path, index=False)
    return path
