"""Trajectories on a time grid: the marker track, the pose table, and their sampling.

The value types the readers return (``MarkerTrack`` from ``ingest`` and ``c3d``,
``PoseTable`` from ``formats.tables`` and ``formats.opensim``) and the time-grid facts they
share: when a time column counts as uniformly sampled, its rate, the grid an
``--fps`` override lays down, the runs of missing frames. A low module: it
imports only the column names and the domain errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .columns import POSE_COLUMNS, TIME, VALID, pose_from_si
from .errors import BadDataError

# Relative spread of the sample intervals still counted as uniform sampling.
UNIFORM_RTOL = 1e-3
# Every command that reads a recording has --fps: the hint for times without one rate.
FPS_HINT = "give --fps to lay the frames on a uniform grid"


@dataclass
class MarkerTrack:
    """A marker recording, SI.

    Attributes
    ----------
    time_s : (T,) float, seconds
        Uniformly spaced.
    names : list of str
        The M marker labels as the file writes them.
    xyz : (T, M, 3) float, metres
        Lab frame; NaN where the marker was not seen.
    rate_hz : float, Hz
        The frame rate.
    source : str
        The file (or ``"<arrays>"``), for messages.
    rate_source : str
        Where the rate came from: ``"time column"``, ``"DataRate"``,
        ``"POINT:RATE"`` or ``"--fps"`` (which always overrides the file's own rate).
    meta : dict
        What the reader found, for the provenance: format, units, first frame, ...
    """

    time_s: np.ndarray
    names: list[str]
    xyz: np.ndarray
    rate_hz: float
    source: str
    rate_source: str = "time column"
    meta: dict = field(default_factory=dict)


@dataclass
class PoseTable:
    """A pose trajectory of the incisor point, SI.

    Attributes
    ----------
    time_s : (T,) float, seconds
    pose : (T, 6) float, m and rad
        x, y, z, gamma, beta, alpha; NaN allowed only where ``valid`` is false.
    valid : (T,) bool, or None
        None when the file had no ``valid`` column (every frame valid).
    source : str
        The file, for messages.
    meta : dict
        The source file's ``mastic`` metadata, if any.
    """

    time_s: np.ndarray
    pose: np.ndarray
    valid: np.ndarray | None
    source: str
    meta: dict

    @property
    def mask(self) -> np.ndarray:
        """(T,) bool: the valid frames (all of them when ``valid`` is None)."""
        return np.ones(len(self.time_s), bool) if self.valid is None else self.valid

    def to_frame(self) -> pd.DataFrame:
        """Return the pose table (docs/formats.md): time_s, x/y/z_mm, the angles in deg, valid."""
        pose = pose_from_si(self.pose)
        cols = {TIME: self.time_s}
        cols.update((c, pose[:, k]) for k, c in enumerate(POSE_COLUMNS))
        cols[VALID] = self.mask
        return pd.DataFrame(cols)


@dataclass
class LengthsTable:
    """A muscle-length trajectory in SI, in a geometry's muscle order.

    Attributes
    ----------
    time_s : (T,) float, seconds
    lengths : (T, 6) float, metres; NaN is a dropout (FK gives it ``invalid_input``)
    valid : (T,) bool, or None when the file had no ``valid`` column
    meta : dict
        The source file's ``mastic`` metadata, if any.
    """

    time_s: np.ndarray
    lengths: np.ndarray
    valid: np.ndarray | None
    meta: dict


def sampling_rate(time_s: np.ndarray, *, source: str, hint: str = "") -> float:
    """Return the rate of a finite, strictly increasing, uniformly spaced time column.

    Parameters
    ----------
    time_s : (T,) float, seconds
    source : str
        The file, for messages.
    hint : str
        What the caller's user can do about uneven times (a flag of the running
        command: ``"give --fps"``), appended to that message.

    Returns
    -------
    float, Hz
        One over the median interval.

    Raises
    ------
    BadDataError
        Fewer than 2 frames, NaN times, times not strictly increasing, or
        intervals that spread by more than ``UNIFORM_RTOL`` of the median.
    """
    if time_s.size < 2:
        raise BadDataError(f"{source}: need at least 2 frames to find the sampling rate")
    if not np.all(np.isfinite(time_s)):
        raise BadDataError(f"{source}: the time column has empty or NaN cells")
    dt = np.diff(time_s)
    if np.any(dt <= 0):
        row = int(np.argmax(dt <= 0)) + 1
        raise BadDataError(f"{source}: time is not strictly increasing at row {row}")
    step = float(np.median(dt))
    if np.max(np.abs(dt - step)) > UNIFORM_RTOL * step:
        raise BadDataError(
            f"{source}: time_s is not uniformly spaced (intervals {dt.min():.6g} to "
            f"{dt.max():.6g} s){'; ' + hint if hint else ''}"
        )
    return 1.0 / step


def fps_grid(start_s: float, n: int, fps: float, source: str) -> np.ndarray:
    """Lay ``n`` frames at ``fps`` from ``start_s``: the time axis when --fps overrides the file.

    Parameters
    ----------
    start_s : float, seconds
        Time of the first frame.
    n : int
        Number of frames.
    fps : float, Hz
    source : str
        The file, for messages.

    Returns
    -------
    (n,) float, seconds
    """
    if not math.isfinite(start_s):
        raise BadDataError(f"{source}: the first time value is empty or not finite")
    time_s = start_s + np.arange(n) / fps
    # Far from zero a float cannot hold the step: the grid would repeat times.
    if n > 1 and not np.all(np.diff(time_s) > 0):
        raise BadDataError(
            f"{source}: a first time of {start_s:g} s is too large for frames 1/{fps:g} s apart "
            "(the times would repeat)"
        )
    return time_s


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Return ``[start, end)`` of each run of True in a (T,) bool mask, in order."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))
