"""The analysis commands' options: ``rom``, ``cycles``, ``helical``, ``precision``, ``harmonics``.

Frozen dataclasses like those of ``options.py`` (defaults, ``validate()``), kept
beside the analyses they configure; standard library and ``options.py`` only, so
the CLI reads their defaults without importing the numeric core.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import UsageError
from ..options import IngestOptions, PathLike, check_fps, is_number, is_whole


@dataclass(frozen=True)
class HarmonicsOptions:
    """``mastic harmonics``: lengths table -> Fourier series of each muscle.

    Attributes
    ----------
    harmonics_k : int
        Number of harmonics K.
    f0_hz : float or None, Hz
        Chewing frequency; None: estimated, shared by all muscles.
    resample_hz : float or None, Hz
        Also write the fitted series sampled at this rate.
    cycles : int
        Cycles of the series to write.
    resampled_path : path or None
        Where to write the series (None: ``<output>_series.parquet``).
    start_s, end_s : float or None, s
        Fit only the frames in this window.
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.
    chewing_only : bool
        Without ``start_s`` and ``end_s``: fit only the detected chewing part
        (``analysis.cycles.chewing_window``), not the rest around it.
    """

    harmonics_k: int = 4
    f0_hz: float | None = None
    resample_hz: float | None = None
    cycles: int = 1
    resampled_path: PathLike | None = None
    start_s: float | None = None
    end_s: float | None = None
    config: PathLike | None = None
    chewing_only: bool = True

    def validate(self) -> None:
        """Refuse a value out of range (UsageError naming the parameter)."""
        if not (is_whole(self.harmonics_k) and self.harmonics_k >= 1):
            raise UsageError(
                f"harmonics_k must be a whole number >= 1, got {self.harmonics_k!r}",
                param="harmonics_k",
            )
        f0 = self.f0_hz
        if f0 is not None and not (is_number(f0) and f0 > 0 and math.isfinite(f0)):
            raise UsageError(f"f0_hz must be a positive number, got {f0!r}", param="f0_hz")
        r = self.resample_hz
        if r is not None and not (is_number(r) and r > 0 and math.isfinite(r)):
            raise UsageError(f"resample_hz must be a positive number, got {r}", param="resample_hz")
        if self.cycles < 1:
            raise UsageError(f"cycles must be at least 1, got {self.cycles}", param="cycles")
        for name in ("start_s", "end_s"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise UsageError(f"{name} must be a finite time in s, got {value}", param=name)
        if self.start_s is not None and self.end_s is not None and not self.start_s < self.end_s:
            raise UsageError(
                f"start_s {self.start_s:g} must be before end_s {self.end_s:g}",
                param=("start_s", "end_s"),
            )


@dataclass(frozen=True)
class RomOptions:
    """``mastic rom``: pose table -> range of motion (and landmark paths).

    Attributes
    ----------
    landmarks : path or None
        Landmarks table (time_s, <name>_x_mm/_y_mm/_z_mm in {S}, valid).
    """

    landmarks: PathLike | None = None

    def validate(self) -> None:
        """Nothing to check before the files are read."""


@dataclass(frozen=True)
class CyclesOptions:
    """``mastic cycles``: pose table -> one row per chewing cycle.

    Attributes
    ----------
    summary_path : path or None
        Also write the summary (cycles, frequency_hz, duration_cv) here.
    """

    summary_path: PathLike | None = None

    def validate(self) -> None:
        """Nothing to check before the files are read."""


@dataclass(frozen=True)
class HelicalOptions:
    """``mastic helical``: pose table -> finite helical axes, their mean and the hinge.

    Attributes
    ----------
    min_angle_deg : float, deg
        Net rotation that closes a window, in (0, 180).
    summary_path : path or None
        Also write the mean axis and the hinge fit here.
    """

    min_angle_deg: float = 5.0
    summary_path: PathLike | None = None

    def validate(self) -> None:
        """Refuse a minimum angle outside (0, 180) deg."""
        a = self.min_angle_deg
        if not (is_number(a) and 0 < a < 180):
            raise UsageError(
                f"min_angle_deg must be in (0, 180) deg, got {a!r}", param="min_angle_deg"
            )


@dataclass(frozen=True)
class PrecisionOptions:
    """``mastic precision``: rest trial -> noise floor; movement trial -> Winter's cutoff.

    Attributes
    ----------
    markers : path or None
        Marker set (TOML); None: the sample tracks' set.
    movement : path or None
        A movement trial for Winter's residual analysis.
    window_s : float, s
        Running-median width.
    cutoff_hz : float, Hz
        The low-pass of the rest trial's poses, as ingest applies it.
    filter : bool
        Low-pass the rest trial (off: the raw poses).
    landmarks : path or None
        LANDMARKS.toml (``mastic calibrate``): the IP is its incisor landmark.
    fps : float or None, Hz
        Frame rate of tracks that have none (a ``frame`` column), or overriding theirs.
    """

    markers: PathLike | None = None
    movement: PathLike | None = None
    window_s: float = 0.4
    cutoff_hz: float = IngestOptions.cutoff_hz
    filter: bool = True
    landmarks: PathLike | None = None
    fps: float | None = None

    def validate(self) -> None:
        """Refuse a window that is not a positive number of seconds, and a bad --fps."""
        w = self.window_s
        if not (is_number(w) and math.isfinite(w) and w > 0):
            raise UsageError(
                f"window_s must be a positive number of s, got {w!r}", param="window_s"
            )
        check_fps(self.fps)
