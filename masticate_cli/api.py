"""The notebook API: the pipeline on arrays, SI throughout (m, s, rad).

Every function takes and returns arrays or small value types, reads no file
unless given a path, and runs on built-in defaults (the default jaw geometry,
the bundled network). A typical session::

    import masticate_cli as mc

    g = mc.load_geometry()
    poses = mc.markers_to_poses(mc.read_markers("track.c3d"), "markers.toml")
    ik = mc.inverse_kinematics(poses, g, rates=True)
    fk = mc.forward_kinematics(ik, g)
    fk.to_frame()                      # the FK table of docs/formats.md (mm, deg)

Errors are the package's domain exceptions (``errors.BadDataError`` for data,
``errors.UsageError`` for values out of range), each with a message naming the
input and what was wrong.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .analysis.harmonics import DEFAULT_HARMONICS, HarmonicFit
from .analysis.harmonics import fit_harmonics as _fit_harmonics
from .errors import BadDataError, UsageError
from .kinematics.fk import FKResult, solve_fk, solve_fk_sequential
from .kinematics.geometry import Geometry
from .kinematics.geometry import load_geometry as _load_geometry
from .kinematics.ik import IKResult
from .kinematics.ik import inverse_kinematics as _inverse_kinematics
from .kinematics.network import MLP, training_settings
from .kinematics.network import load_model as _load_model
from .kinematics.network import train as _train
from .kinematics.plausibility import (
    MM_FACTOR,
    check_lengths_units,
    check_pose_units,
    trusted_fk,
)
from .motion.filtering import DEFAULT_CUTOFF_HZ, DEFAULT_FILTER_ORDER, DEFAULT_MAX_GAP_S
from .motion.ingest import markers_to_poses as _markers_to_poses
from .motion.ingest import read_track
from .motion.markerset import MarkerSet, read_markerset
from .options import GUESSES, FKOptions, as_whole, check_fps, check_solver_settings
from .track import MarkerTrack, PoseTable, sampling_rate


def load_geometry(path: str | Path | None = None) -> Geometry:
    """Load the platform of a geometry config (TOML, mm); None gives the default jaw.

    Returns
    -------
    Geometry -- ``skull``, ``mandible`` (6, 3) metres, ``muscles`` names, ``rest_pose``
    (6,) m/rad, optional actuator limits.
    """
    return _load_geometry(path)


def _geometry(geometry: Geometry | str | Path | None) -> Geometry:
    return geometry if isinstance(geometry, Geometry) else _load_geometry(geometry)


def read_markers(path: str | Path, fps: float | None = None) -> MarkerTrack:
    """Read a marker recording: CSV (docs/formats.md), TRC or C3D.

    Parameters
    ----------
    path : the recording
    fps : float, Hz, or None -- overrides the file's own rate (and its time column)

    Returns
    -------
    MarkerTrack -- ``time_s`` (T,) s, ``names`` (M,), ``xyz`` (T, M, 3) metres in the
    lab frame (NaN where a marker was not seen), ``rate_hz``.
    """
    check_fps(fps)
    return read_track(path, fps=fps)


def markers_to_poses(
    track: MarkerTrack,
    markerset: MarkerSet | str | Path | None = None,
    *,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    filter: bool = True,
    filter_order: int = DEFAULT_FILTER_ORDER,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    landmarks=None,
) -> PoseTable:
    """Markers -> incisor-point poses: gap filling, zero-lag low-pass, rigid fits.

    Parameters
    ----------
    track : MarkerTrack -- from ``read_markers``, or built from arrays:
        ``MarkerTrack(time_s, names, xyz_m, rate_hz, source)``
    markerset : MarkerSet, a marker-set TOML path, or None (the sample tracks' set)
    cutoff_hz : float, Hz -- -3 dB point of the zero-lag Butterworth low-pass
    filter : bool -- low-pass the markers (False: the raw data)
    filter_order : int -- Butterworth order per pass
    max_gap_s : float, s -- marker gaps up to this long are filled
    landmarks : LandmarkSet, a LANDMARKS.toml path, or None -- with it, the IP is
        the ``incisor`` landmark (``calibrate_landmarks``, ``read_landmarks``)

    Returns
    -------
    PoseTable -- ``time_s`` (T,) s, ``pose`` (T, 6) m/rad (x, y, z, gamma, beta,
    alpha of docs/formats.md), ``valid`` (T,) bool; ``meta["ingest"]`` holds the
    filter and fit settings. ``to_frame()`` gives the pose table in mm/deg.
    """
    _check_track(track)
    mset = markerset if isinstance(markerset, MarkerSet) else read_markerset(markerset)
    if landmarks is not None:
        from .motion.landmarks import with_landmarks

        mset, _ = with_landmarks(_landmark_set(landmarks), track, mset)
    result = _markers_to_poses(
        track, mset, cutoff_hz=cutoff_hz, order=filter_order, max_gap_s=max_gap_s, filter=filter
    )
    return result.poses


def _check_track(track) -> None:
    # A MarkerTrack built from arrays: shapes that agree, and a rate its times have.
    if not isinstance(track, MarkerTrack):
        raise UsageError(
            f"track must be a MarkerTrack (read_markers, or built from arrays), "
            f"got {type(track).__name__}",
            param="track",
        )
    xyz, time_s = np.asarray(track.xyz), np.asarray(track.time_s, dtype=float)
    expected = (len(time_s), len(track.names), 3)
    if xyz.shape != expected:
        raise UsageError(
            f"track.xyz must be (T, M, 3) = {expected} for {len(time_s)} times and "
            f"{len(track.names)} names, got shape {xyz.shape}",
            param="track",
        )
    rate = sampling_rate(time_s, source=str(track.source))
    if not (np.isfinite(track.rate_hz) and abs(rate - track.rate_hz) <= 1e-6 * rate):
        raise BadDataError(
            f"{track.source}: rate_hz {track.rate_hz:g} disagrees with the times "
            f"({rate:g} Hz from their spacing)"
        )


def _as_poses(poses, rate_hz: float | None) -> PoseTable:
    if isinstance(poses, PoseTable):
        return poses
    X = np.atleast_2d(_numbers(poses, "poses"))
    if X.ndim != 2 or X.shape[1] != 6:
        raise UsageError(
            f"poses must be a PoseTable or a (T, 6) array, got shape {X.shape}", param="poses"
        )
    if rate_hz is not None and not (
        isinstance(rate_hz, (int, float, np.number))
        and not isinstance(rate_hz, bool)
        and np.isfinite(rate_hz)
        and rate_hz > 0
    ):
        raise UsageError(f"rate_hz must be a positive number of Hz, got {rate_hz!r}")
    t = np.arange(len(X)) / (rate_hz or 1.0)
    valid = np.isfinite(X).all(1)
    return PoseTable(t, X, None if valid.all() else valid, "<array>", {})


def inverse_kinematics(
    poses: PoseTable | np.ndarray,
    geometry: Geometry | str | Path | None = None,
    *,
    rates: bool = False,
    rate_hz: float | None = None,
) -> IKResult:
    """Muscle lengths of a pose trajectory (Eq. 4), optionally their speed and acceleration.

    Parameters
    ----------
    poses : PoseTable, or (T, 6) float, m/rad -- rows with NaN are invalid frames
    geometry : Geometry, a config path, or None (the default jaw)
    rates : bool -- also the lengthening speed and acceleration (needs uniform
        sampling: a PoseTable's times, or ``rate_hz`` for an array)
    rate_hz : float, Hz -- the sampling rate of an array of poses (without it the
        times are the frame numbers, as if at 1 Hz)

    Returns
    -------
    IKResult -- ``lengths`` (T, 6) metres (NaN on invalid frames), ``speed`` m/s and
    ``accel`` m/s^2 (or None); ``to_frame()`` gives the lengths table of docs/formats.md.

    Raises
    ------
    UsageError
        Positions that look like millimetres or angles that look like degrees (the
        bounds: docs/limits.md), boolean or complex arrays, a shape other than (T, 6).
    """
    if rates and not isinstance(poses, PoseTable) and rate_hz is None:
        raise UsageError("rates=True on an array of poses needs rate_hz (the sampling rate)")
    g = _geometry(geometry)
    table = _as_poses(poses, rate_hz)
    check_pose_units(table.pose, g)
    return _inverse_kinematics(table, g, rates=rates)


def _numbers(values, name: str) -> np.ndarray:
    # Real numbers only: booleans read as 0/1 m and complex numbers lose their imaginary
    # part with a warning; both are slips, never data.
    arr = np.asarray(values)
    if arr.dtype == bool or np.iscomplexobj(arr) or arr.dtype.kind not in "iuf":
        raise UsageError(f"{name} must be real numbers, got an array of {arr.dtype}", param=name)
    return arr.astype(float)


def forward_kinematics(
    lengths: IKResult | np.ndarray,
    geometry: Geometry | str | Path | None = None,
    *,
    guess: str | np.ndarray = FKOptions.guess,
    order: int = FKOptions.order,
    tol: float = FKOptions.tol,
    stop: str = FKOptions.stop,
    max_iter: int = FKOptions.max_iter,
    model: MLP | str | Path | None = None,
) -> FKResult:
    """Poses from muscle lengths: the hybrid method (network guess, Newton-type of order k).

    Parameters
    ----------
    lengths : IKResult, or (T, 6) float, metres -- NaN rows end as ``invalid_input``
    geometry : Geometry, a config path, or None (the default jaw)
    guess : "nn" (the network), "rest" (the rest pose), "previous" (each frame from
        the last converged ones, extrapolated where the lengths move smoothly, the
        network restarting it), or a (6,) or (T, 6) array of poses, m/rad
    order : int, 2..8 -- 2 Newton (Eq. 5), 3 Darvishi-Barati (Eq. 13-14)
    tol : float -- stop tolerance in the unit of ``stop`` (Eq. 16 for "step": m and rad)
    stop : "step", "scaled" or "residual" (options.STOP_RULES)
    max_iter : int -- iteration cap per frame
    model : MLP, a model path, or None (the bundled network) -- for "nn" and "previous"

    Returns
    -------
    FKResult -- ``pose`` (T, 6) m/rad, ``status`` (T,) str, ``iterations`` (T,) int,
    ``residual`` (T,) m, ``flags`` (``restart``, ``in_workspace``, ``pose_jump``,
    ``guess_moved_mm``, ``guess_moved_deg``); ``to_frame()`` gives the FK table of docs/formats.md.
    Frames that fail from their guess are retried from the rest pose and workspace
    samples before they are called unsolved (docs/limits.md).

    Raises
    ------
    UsageError
        Lengths that look like millimetres, an array guess of the wrong shape or
        unit, boolean or complex arrays, settings out of range.
    """
    order, max_iter = as_whole(order), as_whole(max_iter)
    check_solver_settings(order=order, tol=tol, stop=stop, max_iter=max_iter)
    if isinstance(guess, str) and guess not in GUESSES:
        raise UsageError(
            f"guess must be one of {', '.join(GUESSES)} or an array, got {guess!r}", param="guess"
        )
    g = _geometry(geometry)
    time_s = lengths.time_s if isinstance(lengths, IKResult) else None
    L = lengths.lengths if isinstance(lengths, IKResult) else lengths
    L = check_lengths_units(L, g)
    kw = dict(order=order, tol=tol, stop=stop, max_iter=max_iter)
    net = None
    if isinstance(guess, str) and guess in ("nn", "previous"):
        net = model if isinstance(model, MLP) else _load_model(model, geometry=g)
        if guess == "nn":
            result = solve_fk(L, g.skull, g.mandible, model=net, **kw)
        else:
            jump_m = g.warm_start_jump_m
            result = solve_fk_sequential(L, g.skull, g.mandible, model=net, jump_m=jump_m, **kw)
    else:
        start = g.rest_pose if isinstance(guess, str) else _guess_array(guess, g, len(L))
        result = solve_fk(L, g.skull, g.mandible, start, **kw)
    result = trusted_fk(result, L, g, guess=guess, model=net, solver=kw)
    result.time_s = time_s
    return result


def _guess_array(guess, geometry: Geometry, frames: int) -> np.ndarray:
    start = check_pose_units(_numbers(guess, "guess"), geometry, name="guess")
    if start.shape not in ((6,), (1, 6), (frames, 6)):
        raise UsageError(
            f"guess must be a (6,) or ({frames}, 6) array of poses in m/rad, got shape "
            f"{start.shape}",
            param="guess",
        )
    return start


def load_model(
    path: str | Path | None = None, *, geometry: Geometry | str | Path | None = None
) -> MLP:
    """Load a network model (.npz, plain arrays); None gives the bundled default.

    With ``geometry`` the model must have been trained for it (ModelMismatchError).
    ``predict(lengths)`` maps (T, 6) metres to (T, 6) m/rad initial guesses.
    """
    return _load_model(path, geometry=None if geometry is None else _geometry(geometry))


def train_network(
    geometry: Geometry | str | Path | None = None,
    *,
    samples: int | None = None,
    hidden: tuple[int, ...] | None = None,
    algorithm: str | None = None,
    seed: int = 0,
    paper: bool = False,
) -> MLP:
    """Train an initial-guess network on workspace samples (lengths from IK).

    The defaults are those of ``mastic train`` (the bundled network's);
    ``paper=True`` gives the paper's 15-20 network, 500 samples, Levenberg-Marquardt.
    Save it with ``network.save_model(net, path)``.
    """
    settings = training_settings(
        paper=paper, samples=samples, hidden=hidden, algorithm=algorithm, max_nfev=None
    )
    return _train(_geometry(geometry), seed=seed, **settings)


def fit_harmonics(
    time_s: np.ndarray,
    lengths: np.ndarray,
    *,
    harmonics: int = DEFAULT_HARMONICS,
    f0_hz: float | None = None,
) -> HarmonicFit:
    """Muscle lengths as one shared-f0 Fourier series: mean + sum a_k cos(2 pi k f0 t + phase_k).

    Parameters
    ----------
    time_s : (T,) float, s
    lengths : (T, M) float, metres (NaN rows left out)
    harmonics : int -- K
    f0_hz : float, Hz, or None (estimated; refused without a periodic component)

    Returns
    -------
    HarmonicFit -- ``f0_hz``, ``mean`` (M,) m, ``amplitude`` and ``phase`` (M, K) m and
    rad, ``r2``, ``rms`` (M,); ``evaluate(t)`` gives the series (N, M) metres.
    """
    return _fit_harmonics(time_s, lengths, harmonics=harmonics, f0_hz=f0_hz)


def calibrate_pointer(track: MarkerTrack, markers: list[str]):
    """Pivot-calibrate a pointer: where its tip is, from a trial swung about a divot.

    Parameters
    ----------
    track : MarkerTrack -- the pivot trial (``read_markers``), metres
    markers : list of str -- the pointer's 3 or more markers

    Returns
    -------
    PivotFit -- ``tip`` (3,) m in the pointer frame, ``divot`` (3,) m in the lab,
    ``shape`` (M, 3) m, ``rms`` and ``max_residual`` m, ``condition``, ``swing_deg``
    """
    from .motion.markerset import resolve_markers
    from .motion.pivot import pivot_calibrate

    _check_track(track)
    index = resolve_markers(track.names, list(markers), source=track.source, markerset="markers")
    points = np.asarray(track.xyz)[:, [index[n] for n in markers]]
    return pivot_calibrate(points, list(markers), source=str(track.source))


def calibrate_landmarks(protocol: str | Path):
    """Run a calibration protocol (TOML): the pivot fit and every landmark hold.

    Returns
    -------
    LandmarkSet -- per landmark ``position`` (3,) m in its cluster's frame and
    ``noise`` (3,) m; ``pivot`` the PivotFit. Write it with ``motion.landmarks.write_landmarks``.
    """
    from .motion.landmarks import calibrate

    return calibrate(protocol)


def read_landmarks(path: str | Path):
    """Read LANDMARKS.toml (``mastic calibrate``, or landmarks in lab coordinates at rest).

    Returns
    -------
    LandmarkSet -- SI (metres)
    """
    from .motion.landmarks import read_landmarks as _read

    return _read(path)


def landmark_paths(
    poses: PoseTable,
    landmarks,
    track: MarkerTrack,
    markerset: MarkerSet | str | Path | None = None,
) -> dict[str, np.ndarray]:
    """Each landmark's trajectory in {S}, metres, from the poses of ``markers_to_poses``.

    Parameters
    ----------
    poses : PoseTable -- from ``markers_to_poses(track, markerset, landmarks=landmarks)``
    landmarks : LandmarkSet or a LANDMARKS.toml path
    track : MarkerTrack -- the recording (its rest window places the landmarks)
    markerset : MarkerSet, a path, or None (the sample tracks' set)

    Returns
    -------
    dict of str to (T, 3) float, metres -- NaN where the pose is invalid
    """
    from .motion.landmarks import landmark_paths as _paths
    from .motion.landmarks import with_landmarks

    mset = markerset if isinstance(markerset, MarkerSet) else read_markerset(markerset)
    _, at_rest = with_landmarks(_landmark_set(landmarks), track, mset)
    df = _paths(poses, at_rest)
    return {n: df[[f"{n}_{a}_mm" for a in "xyz"]].to_numpy() / 1000.0 for n in at_rest}


def _landmark_set(landmarks):
    from .motion.landmarks import LandmarkSet

    return landmarks if isinstance(landmarks, LandmarkSet) else read_landmarks(landmarks)


def _analysis_poses(poses, rate_hz: float | None) -> PoseTable:
    # The analyses take any 6-DOF jaw motion; the units are checked against the default
    # jaw's size, as inverse_kinematics does (docs/limits.md).
    table = _as_poses(poses, rate_hz)
    check_pose_units(table.pose, _geometry(None))
    return table


def _landmark_arrays(landmarks, frames: int) -> dict | None:
    if landmarks is None:
        return None
    if not isinstance(landmarks, dict):
        raise UsageError(
            "landmarks must be a dict of name -> (T, 3) array, metres", param="landmarks"
        )
    bound = MM_FACTOR * _geometry(None).size()
    arrays = {}
    for name, path in landmarks.items():
        arr = np.asarray(_numbers(path, f"landmarks[{name!r}]"), dtype=float)
        if arr.shape != (frames, 3):
            raise UsageError(
                f"landmarks[{name!r}] must be ({frames}, 3), one row per pose, got {arr.shape}",
                param="landmarks",
            )
        with np.errstate(invalid="ignore"):
            if np.nanmax(np.abs(arr), initial=0.0) > bound:
                raise UsageError(
                    f"landmarks[{name!r}] look like millimetres: the API takes metres",
                    param="landmarks",
                )
        arrays[name] = arr
    return arrays


def range_of_motion(poses: PoseTable | np.ndarray, *, landmarks: dict | None = None):
    """Ranges of motion of the incisor point, and landmark paths (docs/analysis.md).

    Parameters
    ----------
    poses : PoseTable, or (T, 6) float, m/rad -- rows with NaN are invalid frames
    landmarks : dict of str to (T, 3) float, metres in {S}, optional -- e.g. the condyles

    Returns
    -------
    RangeOfMotion -- ``max_opening``, ``protrusion``, ``retrusion``, ``laterotrusion_l``,
    ``laterotrusion_r``, ``deviation_at_max_opening`` (m) and ``paths`` (per landmark:
    path length and largest displacement from rest, m).
    """
    from .analysis.rom import range_of_motion as _range_of_motion

    p = _analysis_poses(poses, None)
    return _range_of_motion(p.pose, p.mask, landmarks=_landmark_arrays(landmarks, len(p.pose)))


def detect_cycles(poses: PoseTable | np.ndarray, *, rate_hz: float | None = None):
    """Chewing cycles of a pose trajectory, by the rule of docs/analysis.md.

    Parameters
    ----------
    poses : PoseTable, or (T, 6) float, m/rad -- rows with NaN are gaps
    rate_hz : float, Hz -- the sampling rate of an array of poses (needed for one)

    Returns
    -------
    Cycles -- per cycle: frames and times (s) of onset, peak and end, opening and
    lateral width (m), peak opening and closing speed (m/s), frontal area (m^2),
    flags; ``summary()`` gives the count, frequency (Hz) and duration CV.
    """
    from .analysis.cycles import detect_cycles as _detect_cycles

    if not isinstance(poses, PoseTable) and rate_hz is None:
        raise UsageError("detect_cycles on an array of poses needs rate_hz (the sampling rate)")
    p = _analysis_poses(poses, rate_hz)
    return _detect_cycles(p.time_s, p.pose, p.mask)


def helical_axes(
    poses: PoseTable | np.ndarray,
    *,
    min_angle: float | None = None,
    rate_hz: float | None = None,
):
    """Finite helical axes of windows of net rotation, their mean axis and the hinge fit.

    Parameters
    ----------
    poses : PoseTable, or (T, 6) float, m/rad -- rows with NaN are gaps
    min_angle : float, rad, in (0, pi) -- the net rotation that closes a window
        (default 5 deg, docs/analysis.md)
    rate_hz : float, Hz -- the sampling rate of an array of poses (times in s; without
        it the times are frame numbers)

    Returns
    -------
    axes : HelicalAxes -- per window: times (s), ``angle`` (rad), ``translation`` (m),
        unit ``direction``, ``point`` (m, the crossing with y = 0)
    mean : Axis -- the mean axis (direction, point on y = 0)
    hinge : Axis -- the fixed-hinge fit, with ``rms_residual`` (m) at the IP
    """
    from .analysis import helical as h

    angle = np.deg2rad(h.DEFAULT_MIN_ANGLE_DEG) if min_angle is None else float(min_angle)
    if not (np.isfinite(angle) and 0 < angle < np.pi):
        raise UsageError(f"min_angle must be in (0, pi) rad, got {min_angle}", param="min_angle")
    p = _analysis_poses(poses, rate_hz)
    axes = h.helical_axes(p.time_s, p.pose, p.mask, min_angle=angle)
    return axes, h.mean_axis(axes), h.hinge_fit(p.pose, p.mask)


def noise_floor(
    poses: PoseTable | np.ndarray, *, rate_hz: float | None = None, window_s: float = 0.4
):
    """Measure the pose noise of a rest (still) trial: RMS about a running median, per axis.

    Parameters
    ----------
    poses : PoseTable, or (T, 6) float, m/rad -- a still trial
    rate_hz : float, Hz -- the sampling rate of an array of poses (needed for one)
    window_s : float, s -- the running median's width

    Returns
    -------
    NoiseFloor -- ``rms`` (6,) m and rad (x, y, z, gamma, beta, alpha), ``ci`` (6, 2) its
    95 % confidence interval, ``n_eff``, ``frames``, ``window``.
    """
    from .analysis.precision import noise_floor as _noise_floor

    if not isinstance(poses, PoseTable) and rate_hz is None:
        raise UsageError("noise_floor on an array of poses needs rate_hz (the sampling rate)")
    if not (isinstance(window_s, (int, float)) and np.isfinite(window_s) and window_s > 0):
        raise UsageError(
            f"window_s must be a positive number of seconds, got {window_s!r}", param="window_s"
        )
    p = _analysis_poses(poses, rate_hz)
    return _noise_floor(p.time_s, p.pose, p.mask, window_s=window_s)
