"""Finite helical axes (Spoor and Veldpaus 1980), their mean, and the fixed-hinge fit.

The displacement of the mandible from pose 1 to pose 2, both in {S}, is
``x' = R x + t`` with ``R = R2 R1^T`` and ``t = P2 - R P1``: a rotation by the
angle theta about the unit axis n through a point s, and a slide d along n
(Chasles). theta and n come from the skew part of R (``sin theta n``), or from
its symmetric part when theta passes 90 deg, where the skew part fades
(``(R + R^T)/2 - cos theta I = (1 - cos theta) n n^T``), so a rotation beyond
150 deg keeps its axis; at exactly 180 deg the sign of n is not defined.

Woltring et al. (1985) showed that the axis error grows as the angle shrinks
(about as 1/theta for the direction): windows close on the net rotation between
their end poses reaching a minimum angle (``DEFAULT_MIN_ANGLE_DEG``), and
windows below it, or the identity, give no axis.

Pure numpy on SI arrays. The window search is sequential by nature (a window
starts where the previous one closed), a loop over windows; each window's search
and every axis computation are vectorised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import BadDataError
from ..kinematics.rotation import euler_to_matrix

DEFAULT_MIN_ANGLE_DEG = 5.0
# An axis within this angle of parallel to the mid-sagittal plane has no crossing point.
PARALLEL_DEG = 1.0
# Frames looked ahead at once in the window search.
_CHUNK = 4096


@dataclass
class HelicalAxes:
    """One finite helical axis per window, SI.

    Attributes
    ----------
    start, end : (N,) int -- the window's end frames
    start_s, end_s : (N,) float, seconds
    angle : (N,) float, rad -- in (0, pi]
    translation : (N,) float, m -- along the axis
    direction : (N, 3) float -- unit, in {S}, right-hand rule with the rotation
    point : (N, 3) float, m -- where the axis crosses the plane y = 0 (NaN: parallel to it)
    closest : (N, 3) float, m -- the axis point closest to the origin of {S} (the rest IP)
    """

    start: np.ndarray
    end: np.ndarray
    start_s: np.ndarray
    end_s: np.ndarray
    angle: np.ndarray
    translation: np.ndarray
    direction: np.ndarray
    point: np.ndarray
    closest: np.ndarray

    def __len__(self) -> int:
        """Return the number of windows."""
        return len(self.start)


@dataclass
class Axis:
    """A single axis, SI: unit ``direction`` (3,), ``point`` (3,) m on y = 0, RMS residual m."""

    direction: np.ndarray
    point: np.ndarray
    rms_residual: float = float("nan")


def screw(R1, P1, R2, P2):
    """Finite helical axis of each displacement from pose 1 to pose 2 (Spoor and Veldpaus).

    Parameters
    ----------
    R1, R2 : (N, 3, 3) float -- orientations of {M} in {S}
    P1, P2 : (N, 3) float, m -- positions of the IP in {S}

    Returns
    -------
    angle : (N,) rad, in [0, pi]
    translation : (N,) m, along the axis
    direction : (N, 3) unit; NaN where the angle is 0 (no axis)
    closest : (N, 3) m, the axis point closest to the origin; NaN where the angle is 0
    """
    R = np.einsum("nij,nkj->nik", R2, R1)
    t = P2 - np.einsum("nij,nj->ni", R, P1)
    v = 0.5 * np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1
    )
    cos = np.clip(0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
    sin = np.linalg.norm(v, axis=1)
    angle = np.arctan2(sin, cos)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = v / sin[:, None]
        # Past 90 deg the skew part fades: n from the symmetric part, signed by v.
        B = 0.5 * (R + np.transpose(R, (0, 2, 1))) - cos[:, None, None] * np.eye(3)
        k = np.argmax(np.einsum("nii->ni", B), axis=1)
        col = B[np.arange(len(R)), :, k]
        ns = col / np.linalg.norm(col, axis=1)[:, None]
        ns *= np.where(np.einsum("ni,ni->n", ns, v) < 0, -1.0, 1.0)[:, None]
    n = np.where((cos < 0)[:, None], ns, n)
    n[angle == 0] = np.nan
    d = np.einsum("ni,ni->n", n, t)
    t_perp = t - d[:, None] * n
    with np.errstate(invalid="ignore", divide="ignore"):
        # (I - R) s = t_perp on the plane normal to n, where (I - R^T)(I - R) = 2 (1 - cos) I.
        s = (t_perp - np.einsum("nji,nj->ni", R, t_perp)) / (2.0 * (1.0 - cos))[:, None]
    d = np.where(angle == 0, np.linalg.norm(t, axis=1), d)
    return angle, d, n, s


def crossing(direction: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Where lines cross the mid-sagittal plane y = 0.

    Parameters
    ----------
    direction : (..., 3) unit
    point : (..., 3) m, a point of each line

    Returns
    -------
    (..., 3) m -- NaN for a line within ``PARALLEL_DEG`` of parallel to the plane
    """
    ny = direction[..., 1]
    parallel = np.abs(ny) < np.sin(np.deg2rad(PARALLEL_DEG))
    with np.errstate(invalid="ignore", divide="ignore"):
        lam = -point[..., 1] / np.where(parallel, np.nan, ny)
    out = point + lam[..., None] * direction
    out[..., 1] = np.where(np.isfinite(out[..., 1]), 0.0, np.nan)
    return out


def _cos_to(R: np.ndarray, i: int, lo: int, hi: int) -> np.ndarray:
    """Return the cosine of the net rotation angle from frame i to frames lo..hi-1."""
    return 0.5 * (np.einsum("jab,ab->j", R[lo:hi], R[i]) - 1.0)


def windows(R: np.ndarray, ok: np.ndarray, min_angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive windows that close when the net rotation reaches ``min_angle``.

    A window starts at a usable frame and ends at the first later frame whose
    rotation from it is at least ``min_angle``; the next starts there. A gap
    (an unusable frame) before that ends the search; it restarts after the gap.
    Sequential by nature: a loop over windows, each search vectorised.

    Parameters
    ----------
    R : (T, 3, 3) float -- orientations (anything where ``ok`` is False)
    ok : (T,) bool
    min_angle : float, rad, in (0, pi)

    Returns
    -------
    starts, ends : (N,) int
    """
    threshold = np.cos(min_angle)
    T = len(R)
    starts, ends = [], []
    bad = np.flatnonzero(~ok)
    i = int(np.argmax(ok)) if ok.any() else T
    while i < T:
        gap = bad[np.searchsorted(bad, i) :]
        stop = int(gap[0]) if gap.size else T
        found = None
        for lo in range(i + 1, stop, _CHUNK):
            hi = min(lo + _CHUNK, stop)
            hits = np.flatnonzero(_cos_to(R, i, lo, hi) <= threshold)
            if hits.size:
                found = lo + int(hits[0])
                break
        if found is not None:
            starts.append(i)
            ends.append(found)
            i = found
            continue
        after = np.flatnonzero(ok[stop:])
        i = stop + int(after[0]) if after.size else T
    return np.array(starts, int), np.array(ends, int)


def helical_axes(
    time_s: np.ndarray,
    pose: np.ndarray,
    valid: np.ndarray | None = None,
    *,
    min_angle: float = np.deg2rad(DEFAULT_MIN_ANGLE_DEG),
) -> HelicalAxes:
    """Finite helical axes of consecutive windows that each rotate at least ``min_angle``.

    Parameters
    ----------
    time_s : (T,) float, seconds
    pose : (T, 6) float, m and rad (x, y, z, gamma, beta, alpha)
    valid : (T,) bool, optional -- ``False`` frames are gaps (no window spans one)
    min_angle : float, rad, in (0, pi) -- the net rotation that closes a window

    Returns
    -------
    HelicalAxes

    Raises
    ------
    BadDataError
        No valid frame, or no window reaches the minimum angle.
    """
    X = np.asarray(pose, float)
    ok = np.isfinite(X).all(1) & (True if valid is None else np.asarray(valid, bool))
    if not ok.any():
        raise BadDataError("the pose table has no valid frame")
    R = euler_to_matrix(np.where(ok[:, None], X[:, 3:], 0.0))
    starts, ends = windows(R, ok, min_angle)
    if not starts.size:
        raise BadDataError(
            f"the jaw never rotates {np.rad2deg(min_angle):g} deg between two frames "
            "(the minimum angle of a helical axis); give a smaller --min-angle-deg"
        )
    angle, d, n, s = screw(R[starts], X[starts, :3], R[ends], X[ends, :3])
    t = np.asarray(time_s, float)
    return HelicalAxes(starts, ends, t[starts], t[ends], angle, d, n, crossing(n, s), s)


def _signed_left(n: np.ndarray) -> np.ndarray:
    """Turn axes to point left (+y), so that opening is a positive rotation about them."""
    return n * np.where(n[..., 1] < 0, -1.0, 1.0)[..., None]


def mean_axis(axes: HelicalAxes) -> Axis:
    """Fit the direction that best fits all axes, and the point closest to all of them.

    The direction is the principal eigenvector of ``sum w n n^T`` (weights
    ``w`` the window angles, so opening and closing axes, of opposite sign, agree),
    turned to point left; the point minimises the weighted squared distances
    to the axes, then slides along the mean direction to the plane y = 0.

    Parameters
    ----------
    axes : HelicalAxes

    Returns
    -------
    Axis
    """
    n, s, w = axes.direction, axes.closest, axes.angle
    _, vecs = np.linalg.eigh(np.einsum("k,ki,kj->ij", w, n, n))
    m = _signed_left(vecs[:, -1])
    proj = np.eye(3) - np.einsum("ki,kj->kij", n, n)
    A = np.einsum("k,kij->ij", w, proj)
    b = np.einsum("k,kij,kj->i", w, proj, s)
    x = np.linalg.lstsq(A, b, rcond=1e-9)[0]
    return Axis(m, crossing(m, x))


def _about(n: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (K, 3, 3) about the unit axis n (3,) by angles (K,) rad (Rodrigues)."""
    K = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def hinge_fit(pose: np.ndarray, valid: np.ndarray | None = None) -> Axis:
    """Fit the fixed hinge axis that best explains a recording; its RMS residual at the IP.

    The axis is the line of mandible points that move least over all frames:
    with each frame's rotation R_k and IP position P_k (rest: identity and the
    origin), a mandible point x moves by ``(R_k - I) x + P_k``. Stacking the
    frames, the right singular vector of ``[R_k - I]`` with the smallest singular
    value is the hinge direction n (for a pure hinge that value is 0), and the
    least-squares x in the plane normal to n is a point of the axis. The residual
    is, per frame, the distance between the IP and where a pure hinge about that
    axis, turned by the frame's rotation angle about n, would put it.

    Parameters
    ----------
    pose : (T, 6) float, m and rad
    valid : (T,) bool, optional

    Returns
    -------
    Axis
        Direction (pointing left), crossing point with y = 0, ``rms_residual`` m.

    Raises
    ------
    BadDataError
        No valid frame, or no rotation at all.
    """
    X = np.asarray(pose, float)
    ok = np.isfinite(X).all(1) & (True if valid is None else np.asarray(valid, bool))
    X = X[ok]
    if not len(X):
        raise BadDataError("the pose table has no valid frame")
    R = euler_to_matrix(X[:, 3:])
    A = (R - np.eye(3)).reshape(-1, 3)
    U, sv, Vt = np.linalg.svd(A, full_matrices=False)
    if sv[0] == 0:
        raise BadDataError("the jaw never rotates: no hinge axis")
    n = _signed_left(Vt[2])
    b = -X[:, :3].reshape(-1)
    x = Vt[:2].T @ ((U[:, :2].T @ b) / sv[:2])
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    Ru = R @ u
    phi = np.arctan2(Ru @ w, Ru @ u)
    predicted = x - np.einsum("kij,j->ki", _about(n, phi), x)
    rms = float(np.sqrt(np.mean(np.sum((X[:, :3] - predicted) ** 2, axis=1))))
    return Axis(n, crossing(n, x), rms)
