"""Results you can trust: FK branch and workspace flags, IK length bands, unit guards.

Each check compares a result with what the geometry allows and says so in a
column or one warning line; none changes a number. ``docs/limits.md`` gives the
thresholds and their reasons.
"""

from __future__ import annotations

import numpy as np

from ..columns import MM_PER_M
from ..errors import UsageError
from . import kernels
from .fk import CODE, FKResult, _lengths_array, retry_failed, wrap_angles
from .geometry import Geometry
from .legs import leg_lengths
from .workspace import restart_poses, workspace_box

# A pose change between consecutive converged frames larger than this fraction of the
# workspace envelope's range, in any coordinate: a jump to another branch of the FK.
JUMP_FRACTION = 0.5
# Muscle lengths outside [LENGTH_BAND[0], LENGTH_BAND[1]] x the closed length warn.
LENGTH_BAND = (0.5, 2.0)
# Unit guards of the Python API (metres and radians).
MM_FACTOR = 20.0  # lengths or positions this many times the platform's size: mm
ANGLE_MAX_RAD = 2 * np.pi  # an angle beyond one turn: degrees


def first_guesses(result: FKResult, lengths, geometry: Geometry, guess, model) -> np.ndarray:
    """Return where each frame's iteration started: (T, 6) m/rad.

    Parameters
    ----------
    result : FKResult -- as the kernels left it (before ``retry_failed``)
    lengths : (T, 6) float, metres
    geometry : Geometry
    guess : "nn", "rest", "previous", or an array (6,) or (T, 6) m/rad
    model : network.MLP or None -- the network that gave the "nn"/"previous" guesses

    Returns
    -------
    (T, 6) float, m/rad
        For "previous", the pose extrapolated from the last two converged frames, or
        the last one's, or the network's guess (the rest pose without one) where the
        kernel restarted: the first frame, after a failure (with a network), and
        after a jump of the lengths (see ``kernels._guess``).
    """
    L = np.asarray(lengths, dtype=float)
    T = len(L)
    if isinstance(guess, str) and guess == "rest":
        return np.broadcast_to(geometry.rest_pose, (T, 6)).copy()
    if not isinstance(guess, str):
        return np.broadcast_to(np.asarray(guess, dtype=float).reshape(-1, 6), (T, 6)).copy()
    fresh = _network_guess(L, model, geometry)
    if guess == "nn" or T == 0:
        return fresh
    return _warm_starts(L, result, fresh, model is not None, geometry.warm_start_jump_m)


def _network_guess(L: np.ndarray, model, geometry: Geometry) -> np.ndarray:
    if model is None:
        return np.broadcast_to(geometry.rest_pose, L.shape).copy()
    # The kernels' own network pass: the very guesses the iteration started from, and
    # several times faster than the numpy MLP on long tables.
    out = np.empty(L.shape)
    kernels.net_predict(np.ascontiguousarray(L), *kernels.net_arrays(model), out,
                        frames=16 * kernels.CHUNK)  # fmt: skip
    return out


def _warm_starts(L, result, fresh, use_net: bool, jump_m: float) -> np.ndarray:
    # The kernel's warm start (kernels._guess, _settle), vectorised: from the last
    # converged frame p before t, unless (with a network) a failure came after it or the
    # lengths jumped since; extrapolated from p = t - 1 and t - 2 when both converged,
    # with no jump between them, and the lengths' second difference at t is below
    # their first (max over the legs).
    codes = result.status_codes()
    t = np.arange(len(L))
    conv = codes == CODE["converged"]
    failed = ~conv & (codes != CODE["invalid_input"])
    last_conv = np.maximum.accumulate(np.where(conv, t, -1))
    prev = np.r_[-1, last_conv[:-1]]
    p = np.maximum(prev, 0)
    warm = prev >= 0
    if use_net:
        last_fail = np.maximum.accumulate(np.where(failed, t, -1))
        warm &= np.r_[-1, last_fail[:-1]] < prev
        with np.errstate(invalid="ignore"):
            warm &= (np.abs(L - L[p]) <= jump_m).all(axis=1)
    before = np.maximum(t - 2, 0)
    with np.errstate(invalid="ignore"):
        run = (prev == t - 1) & np.r_[False, False, conv][: len(L)]  # t - 2 converged
        run &= (np.abs(L[p] - L[before]) <= jump_m).all(axis=1)
        first = np.abs(L - L[p]).max(axis=1)
        second = np.abs((L - L[p]) - (L[p] - L[before])).max(axis=1)  # as the kernel
    extrapolated = warm & run & (second < first)
    last = result.pose[p]
    change = last - result.pose[before]
    turned = np.abs(change[:, 3:]) > np.pi  # wrapped only then, as kernels._wrap
    change[:, 3:][turned] = wrap_angles(change)[:, 3:][turned]
    start = np.where(extrapolated[:, None], last + change, last)
    return np.where(warm[:, None], start, fresh)


def trusted_fk(
    result: FKResult, lengths, geometry: Geometry, *, guess, model, solver: dict, announce=None
) -> FKResult:
    """Retry the failed frames from other starts, then flag branch and workspace.

    Parameters
    ----------
    result : FKResult -- straight from the kernels; updated in place
    lengths : (T, 6) float, metres
    geometry : Geometry
    guess : "nn", "rest", "previous" or an array -- the first guesses used
    model : network.MLP or None
    solver : dict -- order, tol, stop, max_iter, fallback (as solved)
    announce : callable(str) or None -- for a kernel the retries compile (fk.solve_fk);
        the time is added to ``result.compile_s``

    Returns
    -------
    FKResult
        With ``flags``: ``restart``, ``in_workspace``, ``pose_jump``,
        ``guess_moved_mm``, ``guess_moved_deg`` (see ``flag_fk``).
    """
    lengths = np.asarray(lengths, dtype=float).reshape(-1, 6)  # solve_fk checked the shape
    first = first_guesses(result, lengths, geometry, guess, model)
    kw = {k: solver[k] for k in ("order", "tol", "stop", "max_iter", "fallback") if k in solver}
    starts = restart_poses(geometry)
    retry_failed(result, lengths, geometry.skull, geometry.mandible, starts, first,
                 announce=announce, **kw)  # fmt: skip
    return flag_fk(result, first, geometry)


def flag_fk(result: FKResult, first: np.ndarray, geometry: Geometry) -> FKResult:
    """Add the workspace and branch columns to ``result.flags``.

    ``in_workspace`` (bool): converged, with the pose (angles wrapped) inside the
    envelope of the geometry's workspace (``workspace.workspace_box``), the one the
    network is trained on. ``pose_jump`` (bool): converged, and some coordinate
    moved more than ``JUMP_FRACTION`` of the envelope's range since the previous
    converged frame. ``guess_moved_mm`` (IP distance, mm) and ``guess_moved_deg``
    (largest angle change, deg): how far the solution lies from the first guess.

    Parameters
    ----------
    result : FKResult
    first : (T, 6) float, m/rad -- the first guesses
    geometry : Geometry

    Returns
    -------
    FKResult -- the same, updated
    """
    lo, hi = workspace_box(geometry)
    conv = result.converged
    X = np.where(conv[:, None], result.pose, np.nan)
    Xw = wrap_angles(X)
    with np.errstate(invalid="ignore"):
        inside = conv & ((Xw >= lo) & (Xw <= hi)).all(axis=1)
    jump = np.zeros(len(X), bool)
    idx = np.flatnonzero(conv)
    if idx.size > 1:
        step = np.abs(np.diff(X[idx], axis=0))
        step[:, 3:] = np.abs(wrap_angles(np.diff(X[idx], axis=0)))[:, 3:]
        jump[idx[1:]] = (step > JUMP_FRACTION * (hi - lo)).any(axis=1)
    d = result.pose - first
    result.flags.update(
        in_workspace=inside,
        pose_jump=jump,
        guess_moved_mm=np.linalg.norm(d[:, :3], axis=1) * MM_PER_M,
        guess_moved_deg=np.rad2deg(np.abs(wrap_angles(d)[:, 3:]).max(axis=1)),
    )
    return result


def _frames(mask: np.ndarray, time_s) -> str:
    # "frames 3-41" or "3.00-4.10 s": where a flag is, for a warning line.
    idx = np.flatnonzero(mask)
    if time_s is None:
        return f"frames {idx[0]}-{idx[-1]}"
    return f"{time_s[idx[0]]:.3f}-{time_s[idx[-1]]:.3f} s"


def fk_warnings(result: FKResult, time_s=None) -> list[str]:
    """Return one line for converged frames outside the workspace or jumping, or none.

    Parameters
    ----------
    result : FKResult -- with ``flags`` from ``flag_fk``
    time_s : (T,) float, s, or None -- for where the flagged frames are

    Returns
    -------
    list of str
    """
    if "in_workspace" not in result.flags:
        return []
    outside = result.converged & ~result.flags["in_workspace"]
    jump = result.flags["pose_jump"]
    if not (outside.any() or jump.any()):
        return []
    parts = []
    if outside.any():
        parts.append(
            f"{int(outside.sum())} converged frame(s) outside the workspace the network "
            f"is trained on ({_frames(outside, time_s)})"
        )
    if jump.any():
        parts.append(
            f"{int(jump.sum())} pose jump(s) between consecutive frames larger than "
            f"{JUMP_FRACTION:g} x the workspace ({_frames(jump, time_s)})"
        )
    return [
        " and ".join(parts) + ": the lengths are met but possibly by another assembly "
        "mode of the platform (columns in_workspace, pose_jump)"
    ]


def length_warnings(lengths, geometry: Geometry, valid=None, time_s=None) -> list[str]:
    """One line per muscle whose length leaves its band or its actuator stroke.

    The band is ``LENGTH_BAND`` times the muscle's closed length (its length at the
    rest pose); with ``[actuators] length_mm`` (or the muscles' ``length_mm``) in the
    config, the stroke too.

    Parameters
    ----------
    lengths : (T, 6) float, metres
    geometry : Geometry
    valid : (T,) bool or None -- frames to look at (None: all)
    time_s : (T,) float, s, or None

    Returns
    -------
    list of str
        e.g. "pterygoid_l: 9.7-271.5 mm (29-808 % of its closed 33.6 mm; band
        50-200 %) in 420 frame(s), 0.100-4.300 s".
    """
    L = np.asarray(lengths, dtype=float)
    ok = np.isfinite(L).all(axis=1) if valid is None else (valid & np.isfinite(L).all(axis=1))
    if not ok.any():
        return []
    closed = leg_lengths(geometry.rest_pose[None], geometry.skull, geometry.mandible)[0]
    lo, hi = LENGTH_BAND[0] * closed, LENGTH_BAND[1] * closed
    limits = _stroke(geometry)
    lines = []
    for k, name in enumerate(geometry.muscles):
        col = np.where(ok, L[:, k], np.nan)
        with np.errstate(invalid="ignore"):
            off_band = (col < lo[k]) | (col > hi[k])
            off_stroke = (
                np.zeros_like(off_band)
                if limits is None
                else (col < limits[k, 0]) | (col > limits[k, 1])
            )
        bad = off_band | off_stroke
        if not bad.any():
            continue
        mn, mx = np.nanmin(col) * MM_PER_M, np.nanmax(col) * MM_PER_M
        c = closed[k] * MM_PER_M
        where = f"in {int(bad.sum())} frame(s), {_frames(bad, time_s)}"
        text = f"{name}: {mn:.1f}-{mx:.1f} mm ({100 * mn / c:.0f}-{100 * mx / c:.0f} % of "
        text += f"its closed {c:.1f} mm; band {100 * LENGTH_BAND[0]:.0f}-"
        text += f"{100 * LENGTH_BAND[1]:.0f} %"
        if off_stroke.any():
            text += f"; actuator stroke {limits[k, 0] * MM_PER_M:g}-{limits[k, 1] * MM_PER_M:g} mm"
        lines.append(text + f") {where}")
    return lines


def _stroke(geometry: Geometry) -> np.ndarray | None:
    # (6, 2) metres: the [actuators] stroke (NaN where unset), else the muscles' length_mm.
    if geometry.actuators is not None and np.isfinite(geometry.actuators.length).any():
        return geometry.actuators.length
    return geometry.length_limits


def _real_array(values, name: str) -> np.ndarray:
    arr = np.asarray(values)
    if arr.dtype == bool or np.iscomplexobj(arr) or arr.dtype.kind not in "iuf":
        raise UsageError(f"{name} must be real numbers, got an array of {arr.dtype}", param=name)
    return arr.astype(float, copy=False)


def check_lengths_units(lengths, geometry: Geometry, name: str = "lengths") -> np.ndarray:
    """Refuse lengths that are not real numbers or look like millimetres; return them.

    Parameters
    ----------
    lengths : (T, 6) float, metres
    geometry : Geometry -- its size sets the bound
    name : str -- the parameter, for the message

    Returns
    -------
    (T, 6) float, metres

    Raises
    ------
    UsageError
        Boolean, complex or non-numeric arrays, a shape other than (T, 6) or (6,);
        a finite length above ``MM_FACTOR``
        times the longest closed length ("lengths look like millimetres: the API
        takes metres").
    """
    L = _lengths_array(lengths)  # real numbers, (T, 6): refused by shape first
    closed = leg_lengths(geometry.rest_pose[None], geometry.skull, geometry.mandible)[0]
    bound = MM_FACTOR * float(closed.max())
    finite = L[np.isfinite(L)]
    if finite.size and np.abs(finite).max() > bound:
        raise UsageError(
            f"{name} look like millimetres: the API takes metres (largest "
            f"{np.abs(finite).max():g}, more than {bound:.3g} m = {MM_FACTOR:g} x the "
            "longest closed length)",
            param=name,
        )
    return L


def check_pose_units(poses, geometry: Geometry, name: str = "poses") -> np.ndarray:
    """Refuse poses whose positions look like mm or whose angles look like degrees.

    Parameters
    ----------
    poses : (T, 6) float, m/rad
    geometry : Geometry -- its size (mean |b_i|) sets the position bound
    name : str -- the parameter, for the message

    Returns
    -------
    ndarray, float

    Raises
    ------
    UsageError
        Boolean, complex or non-numeric arrays; an IP farther than ``MM_FACTOR``
        times the platform's size from its rest position (mm), or an angle beyond
        ``ANGLE_MAX_RAD`` (degrees).
    """
    arr = _real_array(poses, name)
    if arr.size % 6:
        return arr  # the shape check comes after, with its own message
    X = arr.reshape(-1, 6)
    with np.errstate(invalid="ignore"):
        dist = np.linalg.norm(X[:, :3] - geometry.rest_pose[:3], axis=1)
        far = np.nanmax(dist, initial=0.0)
        turn = np.nanmax(np.abs(X[:, 3:]), initial=0.0)
    bound = MM_FACTOR * geometry.size()
    if far > bound:
        raise UsageError(
            f"{name}: positions look like millimetres: the API takes metres (the IP "
            f"{far:g} from rest, more than {bound:.3g} m = {MM_FACTOR:g} x the platform's size)",
            param=name,
        )
    if turn > ANGLE_MAX_RAD:
        raise UsageError(
            f"{name}: angles look like degrees: the API takes radians (largest "
            f"{turn:g}, more than 2 pi)",
            param=name,
        )
    return arr
