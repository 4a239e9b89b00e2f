"""Each command's options: a frozen dataclass per stage, its defaults and checks.

The analysis commands' options live in ``analysis/options.py``, on the same
helpers. A leaf module (standard library only): the CLI reads its defaults here without
importing the numeric core, the stages validate with ``validate()`` before any
file is touched, and provenance records ``asdict(options)``. Errors name the
Python parameter (``tol``, ``max_iter``) and carry it in ``UsageError.param``;
the CLI turns that into the flag (``--tol``, ``--max-iter``).
"""

from __future__ import annotations

import math
import numbers
import sys
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TypeVar

from .errors import UsageError

PathLike = str | Path

GUESSES = ("nn", "rest", "previous")  # FK initial guesses
ORDERS = range(2, 9)  # FK convergence orders
STOP_RULES = {  # FK stop rules: what the tolerance bounds
    "step": "Eq. 16: infinity norm of the step in X, metres and radians mixed (the paper's)",
    "scaled": "infinity norm of the step with angles times the platform radius: metres",
    "residual": "largest leg-length error |F(X)|, metres",
}
MARKER_FRAMES = ("lab", "skull")  # ingest markers_frame
MAX_ITER = 10_000  # FK iteration cap's upper end (the kernels count in int64)
MAX_REPEATS = 1000  # bench timings
# Longest synthetic track: an hour at 250 fps is about 900 k frames (some 100 MB).
MAX_DURATION_S = 3600.0  # synth
FPS_RANGE = (1e-3, 1e6)  # Hz: outside it no motion-capture rate


def is_number(value) -> bool:
    """Tell a real number: Python or numpy, not a bool."""
    # Python and numpy reals (np.float32 too); a bool is no number here.
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, *_np_bool_types()))


def is_whole(value) -> bool:
    """Tell an integer: Python or numpy, not a bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, *_np_bool_types()))


def as_whole(value):
    """Return an integral float (3.0) as an int, as the CLI reads ``--order 3.0``; else as given.

    Booleans and non-integral values come back unchanged, for the checks to refuse.
    """
    if isinstance(value, numbers.Real) and not isinstance(value, (bool, *_np_bool_types())):
        if not isinstance(value, numbers.Integral) and float(value).is_integer():
            return int(value)
    return value


def _np_bool_types() -> tuple:
    # numpy's bool type when numpy is loaded (this module does not import it).
    numpy = sys.modules.get("numpy")
    return (numpy.bool_,) if numpy is not None else ()


def check_fps(fps: float | None) -> None:
    """Check a frame-rate override: a positive, finite rate in ``FPS_RANGE`` (Hz), or None.

    Parameters
    ----------
    fps : float or None, Hz
        The frame rate given instead of the file's own.

    Raises
    ------
    UsageError
        Naming ``fps``, when the rate is not a number of Hz within range.
    """
    if fps is None:
        return
    if not (is_number(fps) and math.isfinite(fps) and fps > 0):
        raise UsageError(f"fps must be positive, got {fps}", param="fps")
    if not FPS_RANGE[0] <= fps <= FPS_RANGE[1]:
        raise UsageError(
            f"fps must be in {FPS_RANGE[0]:g}..{FPS_RANGE[1]:g} Hz (a frame rate), got {fps:g}",
            param="fps",
        )


def check_rate_hz(rate_hz, *, param: str = "rate_hz") -> None:
    """Check a controller rate: a positive, finite number of Hz.

    Parameters
    ----------
    rate_hz : float, Hz
        The rate to check.
    param : str
        The parameter's name in the error.
    """
    if not (is_number(rate_hz) and math.isfinite(rate_hz) and rate_hz > 0):
        raise UsageError(f"{param} must be a positive number of Hz, got {rate_hz}", param=param)


def check_threads(threads: int | None) -> None:
    """Check the FK kernel's threads: None (all cores) or a whole number >= 1."""
    if threads is not None and (isinstance(threads, bool) or threads < 1):
        raise UsageError(f"threads must be at least 1, got {threads}", param="threads")


def check_stop(stop: str) -> None:
    """Refuse a stop rule that is not one of ``STOP_RULES``."""
    if not isinstance(stop, str) or stop not in STOP_RULES:
        raise UsageError(f"stop must be one of {', '.join(STOP_RULES)}, got {stop!r}", param="stop")


def check_solver_settings(
    *, order: int, tol: float, stop: str, max_iter: int, zero_tol: bool = False
) -> None:
    """Check the FK iteration's settings: order 2..8, tol > 0, stop rule, iteration cap.

    Parameters
    ----------
    order, tol, stop, max_iter
        As ``FKOptions``.
    zero_tol : bool
        Accept tol = 0 (every iteration up to ``max_iter``, for convergence plots).

    Raises
    ------
    UsageError
        Naming the parameter out of range.
    """
    if not (is_whole(order) and order in ORDERS):
        raise UsageError(f"order must be a whole number in 2..8, got {order!r}", param="order")
    positive = is_number(tol) and math.isfinite(tol) and (tol > 0 or (zero_tol and tol == 0))
    if not positive:
        raise UsageError(f"tol must be a positive number, got {tol!r}", param="tol")
    check_stop(stop)
    if not (is_whole(max_iter) and 1 <= max_iter <= MAX_ITER):
        raise UsageError(
            f"max_iter must be a whole number in 1..{MAX_ITER}, got {max_iter!r}", param="max_iter"
        )


def check_kernel_inputs(*, fallback, radius, jump_m) -> None:
    """Check what ``check_solver_settings`` leaves: the fallback flag, the radius, the jump.

    Refused (UsageError, naming the parameter), not turned into floats the kernels take
    silently: a NaN radius drops the angles from the "scaled" rule, a NaN jump turns the
    warm start's network restarts off. ``jump_m`` may be inf (never restart).
    """
    if not isinstance(fallback, (bool, *_np_bool_types())):
        raise UsageError(f"fallback must be True or False, got {fallback!r}", param="fallback")
    if not (is_number(radius) and math.isfinite(radius) and radius > 0):
        raise UsageError(f"radius must be a positive length in metres, got {radius!r}",
                         param="radius")  # fmt: skip
    if not (is_number(jump_m) and jump_m >= 0):  # inf: never restart from the network
        raise UsageError(f"jump_m must be a length >= 0 in metres, got {jump_m!r}", param="jump_m")


def check_fk_settings(*, order: int, tol: float, stop: str, guess: str, max_iter: int) -> None:
    """Check the FK settings' ranges: the iteration's (``check_solver_settings``) and the guess."""
    check_solver_settings(order=order, tol=tol, stop=stop, max_iter=max_iter)
    if guess not in GUESSES:
        raise UsageError(f"guess must be one of {', '.join(GUESSES)}, got {guess!r}", param="guess")


@dataclass(frozen=True)
class IngestOptions:
    """``mastic ingest``: marker track -> pose table.

    Attributes
    ----------
    markers : path or None
        Marker set (TOML); None: the sample tracks' set.
    cutoff_hz : float, Hz
        -3 dB point of the zero-lag Butterworth low-pass.
    filter_order : int
        Butterworth order per pass (the zero-lag double pass doubles it).
    max_gap_s : float, s
        Marker gaps up to this long are filled.
    fps : float or None, Hz
        Frame rate overriding the file's own.
    filter : bool
        Low-pass the markers (False: the raw data).
    markers_out : path or None
        Also write the filtered markers here (.trc or .csv, mm).
    markers_frame : str
        Frame of ``markers_out``: "lab" or "skull" ({S}).
    landmarks : path or None
        LANDMARKS.toml (``mastic calibrate``): the IP from its ``incisor`` landmark.
    landmarks_out : path or None
        Also write every landmark's trajectory in {S} here (.parquet or .csv, mm).
    """

    markers: PathLike | None = None
    cutoff_hz: float = 7.0
    filter_order: int = 4
    max_gap_s: float = 0.1
    fps: float | None = None
    filter: bool = True
    markers_out: PathLike | None = None
    markers_frame: str = "lab"
    landmarks: PathLike | None = None
    landmarks_out: PathLike | None = None

    def validate(self) -> None:
        """Refuse a value out of range (UsageError naming the parameter)."""
        if self.landmarks_out is not None and self.landmarks is None:
            raise UsageError(
                "landmarks_out needs landmarks (a LANDMARKS.toml from mastic calibrate)",
                param=("landmarks_out", "landmarks"),
            )
        if self.markers_frame not in MARKER_FRAMES:
            raise UsageError(
                f"markers_frame must be one of {', '.join(MARKER_FRAMES)}, "
                f"got {self.markers_frame!r}",
                param="markers_frame",
            )
        check_fps(self.fps)


@dataclass(frozen=True)
class MarkersOptions:
    """``mastic markers``: what a recording holds.

    Attributes
    ----------
    template : path or None
        Also write a marker-set skeleton (.toml) here; never replaces a file.
    fps : float or None, Hz
        Frame rate overriding the file's own.
    """

    template: PathLike | None = None
    fps: float | None = None

    def validate(self) -> None:
        """Refuse a value out of range (UsageError naming the parameter)."""
        check_fps(self.fps)


@dataclass(frozen=True)
class IKOptions:
    """``mastic ik``: pose table (or marker track) -> lengths table.

    Attributes
    ----------
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.
    rates : bool
        Also the lengthening speed (mm/s) and acceleration (mm/s^2).
    markers : path or None
        Marker set (TOML) when the input is a marker track.
    summary_path : path or None
        Also write the muscle summary table here.
    fps : float or None, Hz
        Frame rate overriding a marker track's own (ignored for a pose table).
    """

    config: PathLike | None = None
    rates: bool = True
    markers: PathLike | None = None
    summary_path: PathLike | None = None
    fps: float | None = None

    def validate(self) -> None:
        """Refuse a frame rate out of range (the paths are checked by the stage)."""
        check_fps(self.fps)


@dataclass(frozen=True)
class FKOptions:
    """``mastic fk``: lengths table -> FK table.

    Attributes
    ----------
    order : int
        Convergence order 2..8: 2 Newton (Eq. 5), 3 Darvishi-Barati (Eq. 13-14).
    tol : float
        Stop tolerance in the unit of ``stop`` (metres; "step" mixes metres and radians).
    stop : str
        Stop rule, a key of ``STOP_RULES``.
    guess : str
        Initial guess: "nn", "rest" or "previous" (warm start).
    max_iter : int
        Iteration cap per frame, 1..``MAX_ITER``.
    model : path or None
        Network model (.npz); None: the bundled one.
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.
    fallback : bool
        Levenberg-Marquardt for frames whose residual grows.
    threads : int or None
        Threads of the compiled FK kernel; None: all cores.
    """

    order: int = 3
    tol: float = 1e-10
    stop: str = "step"
    guess: str = "nn"
    max_iter: int = 50
    model: PathLike | None = None
    config: PathLike | None = None
    fallback: bool = True
    threads: int | None = None

    def validate(self) -> None:
        """Refuse a value out of range (UsageError naming the parameter)."""
        check_fk_settings(
            order=self.order, tol=self.tol, stop=self.stop, guess=self.guess, max_iter=self.max_iter
        )
        check_threads(self.threads)


@dataclass(frozen=True)
class TrainOptions:
    """``mastic train``: workspace samples -> initial-guess network.

    Left None, ``samples``, ``algorithm``, ``hidden`` and ``max_nfev`` take
    ``network.DEFAULT_SETTINGS`` (or, with ``paper``, ``network.PAPER_SETTINGS``).

    Attributes
    ----------
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.
    paper : bool
        The paper's network (15-20 hidden, 500 samples, MINPACK LM).
    samples : int or None
        Workspace samples (20 % held out).
    seed : int
        Random seed of the sampling and the initial weights.
    algorithm : str or None
        "lm-normal", "lm" or "lbfgs".
    hidden : tuple of int or None
        Hidden layer sizes.
    max_nfev : int or None
        Cap on evaluations (lm) or iterations (lm-normal).
    """

    config: PathLike | None = None
    paper: bool = False
    samples: int | None = None
    seed: int = 0
    algorithm: str | None = None
    hidden: tuple[int, ...] | None = None
    max_nfev: int | None = None

    def validate(self) -> None:
        """Ranges are checked by ``network.training_settings`` and ``network.train``."""


@dataclass(frozen=True)
class BenchOptions:
    """``mastic bench``: the paper's Tables 1 and 2, measured.

    Attributes
    ----------
    tracks : tuple of paths or None
        Pose tables, marker tracks or lengths tables; None: the bundled tracks.
    quick : bool
        Every 10th frame, one repeat.
    repeats : int
        Timing: best of this many runs, 1..``MAX_REPEATS``.
    stop : str
        Stop rule of our solvers, a key of ``STOP_RULES``.
    max_iter : int
        Iteration cap per frame of every method.
    model : path or None
        Network model (.npz); None: the bundled one.
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.
    fps : float or None, Hz
        Frame rate overriding a marker track's own (ignored for a pose table).
    """

    tracks: tuple[PathLike, ...] | None = None
    quick: bool = False
    repeats: int = 20
    stop: str = FKOptions.stop
    max_iter: int = FKOptions.max_iter
    model: PathLike | None = None
    config: PathLike | None = None
    fps: float | None = None

    def validate(self) -> None:
        """Refuse a value out of range (UsageError naming the parameter)."""
        check_fps(self.fps)
        if not 1 <= self.repeats <= MAX_REPEATS:
            raise UsageError(
                f"repeats must be in 1..{MAX_REPEATS}, got {self.repeats}", param="repeats"
            )
        check_stop(self.stop)


@dataclass(frozen=True)
class SynthOptions:
    """``mastic synth``: a synthetic marker track with known truth.

    Attributes
    ----------
    seed : int
        Random seed, 0 or more.
    duration_s : float or None, s
        Length, above 1 s and up to ``MAX_DURATION_S``; None: the kind's own.
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.
    head : bool
        Skull markers with head motion (False: head-fixed).
    """

    seed: int = 0
    duration_s: float | None = None
    config: PathLike | None = None
    head: bool = True

    def validate(self) -> None:
        """Refuse a value out of range (UsageError naming the parameter)."""
        d = self.duration_s
        if d is not None and not 1.0 < d <= MAX_DURATION_S:
            raise UsageError(
                f"duration_s must be above 1 s and at most {MAX_DURATION_S:g} s, got {d}",
                param="duration_s",
            )
        if self.seed < 0:
            raise UsageError(f"seed must be a non-negative integer, got {self.seed}", param="seed")


@dataclass(frozen=True)
class RobotOptions:
    """``mastic robot``: lengths (or harmonics) table -> actuator setpoints.

    Attributes
    ----------
    rate_hz : float, Hz
        Controller rate: one setpoint row per tick.
    fit : bool
        Slow the motion by the smallest k that respects the speed and acceleration limits.
    report_path : path or None
        Also write the feasibility report here.
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.
    cycles : int or None
        Cycles of the series, for a harmonics table input.
    allow_downsample : bool
        Allow ``rate_hz`` below the recording's own rate.
    """

    rate_hz: float = 1000.0
    fit: bool = False
    report_path: PathLike | None = None
    config: PathLike | None = None
    cycles: int | None = None
    allow_downsample: bool = False

    def validate(self) -> None:
        """Refuse a value out of range (UsageError naming the parameter)."""
        check_rate_hz(self.rate_hz)
        c = self.cycles
        if c is not None and not (isinstance(c, int) and not isinstance(c, bool) and c >= 1):
            raise UsageError(f"cycles must be a whole number >= 1, got {c}", param="cycles")


@dataclass(frozen=True)
class OsimOptions:
    """``mastic osim``: geometry config -> OpenSim model.

    Attributes
    ----------
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.
    track : path or None
        Marker track whose rest window places the model's markers.
    markers : path or None
        Marker set (TOML) of ``track``.
    fps : float or None, Hz
        Frame rate overriding the track's own.
    """

    config: PathLike | None = None
    track: PathLike | None = None
    markers: PathLike | None = None
    fps: float | None = None

    def validate(self) -> None:
        """Refuse a marker set without the track that places it, or a bad frame rate."""
        check_fps(self.fps)
        if self.markers is not None and self.track is None:
            raise UsageError(
                "markers needs track (the recording that places the markers)",
                param=("markers", "track"),
            )


@dataclass(frozen=True)
class RunOptions:
    """``mastic run``: the whole pipeline on one recording.

    Attributes
    ----------
    markers : path or None
        Marker set (TOML) of a marker track.
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.
    model : path or None
        Network model (.npz); None: the bundled one.
    order : int
        FK order 2..8.
    tol : float, m/rad
        FK stop tolerance (Eq. 16).
    threads : int or None
        Threads of the FK kernel; None: all cores.
    figures : bool
        Also draw the figures (needs matplotlib).
    rate_hz : float or None, Hz
        End with actuator setpoints at this controller rate.
    fps : float or None, Hz
        Frame rate overriding a marker track's own (ignored for a pose table).
    landmarks : path or None
        LANDMARKS.toml of a marker track (``mastic calibrate``).

    A ``<stem>.markers.toml`` or ``<stem>.landmarks.toml`` beside a recording is
    used for it instead of ``markers`` / ``landmarks``.
    """

    markers: PathLike | None = None
    config: PathLike | None = None
    model: PathLike | None = None
    order: int = FKOptions.order
    tol: float = FKOptions.tol
    threads: int | None = None
    figures: bool = True
    rate_hz: float | None = None
    fps: float | None = None
    landmarks: PathLike | None = None

    def fk_options(self) -> FKOptions:
        """Return the options of the run's FK stage (network guess, the default stop rule)."""
        return FKOptions(
            order=self.order,
            tol=self.tol,
            model=self.model,
            config=self.config,
            threads=self.threads,
        )

    def validate(self) -> None:
        """Refuse a value out of range (UsageError naming the parameter)."""
        self.fk_options().validate()
        check_fps(self.fps)
        if self.rate_hz is not None:
            check_rate_hz(self.rate_hz)


Options = TypeVar("Options")


def resolve(cls: type[Options], options: Options | None, changes: dict) -> Options:
    """Return the options a stage runs with: ``options`` (or the defaults) with ``changes``.

    Parameters
    ----------
    cls : type
        The stage's options dataclass.
    options : cls or None
        Options given as one value; None: the defaults.
    changes : dict
        Fields given one by one (keyword arguments of the stage).

    Returns
    -------
    cls
        The options, checked by their ``validate()``.
    """
    if options is not None and not isinstance(options, cls):
        raise UsageError(
            f"options must be a {cls.__name__}, got {type(options).__name__}", param="options"
        )
    unknown = sorted(set(changes) - {f.name for f in fields(cls)})
    if unknown:
        raise UsageError(
            f"unknown option(s) {', '.join(unknown)}; {cls.__name__} has "
            f"{', '.join(f.name for f in fields(cls))}",
            param=tuple(unknown),
        )
    opts = cls(**changes) if options is None else replace(options, **changes)
    opts.validate()
    return opts
