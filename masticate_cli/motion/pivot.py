"""Pivot calibration of a digitising pointer: where its tip is in its own frame.

The tip rests in a divot while the pointer is swung about it. In every frame i
the pointer's rigid fit gives its pose (R_i, t_i) in the lab, and the tip d (in
the pointer frame) sits on the fixed divot c (in the lab): R_i d + t_i = c. Over
the trial that is the linear least-squares problem

    [R_i  -I] [d; c] = -t_i,   i = 1..N,

solved here in one ``lstsq`` over the (3N, 6) stack. The tip is determined only
when the pointer turns about two axes: a swing in one plane leaves d undetermined
along the swing's axis, and a small swing amplifies the marker noise by about
1 / angle. Both are refused (``MIN_SWING_DEG``, ``MAX_CONDITION``), and so is a fit
whose tip strays from the divot by more than ``MAX_RMS_MM`` RMS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..columns import MM_PER_M
from ..errors import BadDataError
from .rigid import MIN_CLUSTER, MIN_SPREAD_MM, check_cluster_shape, rigid_fit

# The weaker of the swing's two principal axes must carry at least this RMS angle.
# Below it the tip's error grows as noise / angle: with 0.2 mm marker noise and a
# 100 mm pointer, 5 deg RMS keeps one frame's tip estimate within about 2 mm and the
# whole trial's within a few tenths; pivot protocols swing 20-30 deg each way.
MIN_SWING_DEG = 5.0
# Condition number of the stacked [R_i -I]: about 2 / swing angle (rad) for a good
# two-axis swing (20-40 for 5-10 deg); above this the solve is numerically unsafe
# whatever the swing statistics say.
MAX_CONDITION = 100.0
# RMS distance of the per-frame tip from the divot. A rigid pointer about a fixed
# divot gives about 1 mm (0.2 mm camera noise levered to the tip, above); several mm
# mean markers that are not one rigid body with the tip, or a tip that slid.
MAX_RMS_MM = 5.0


@dataclass
class PivotFit:
    """The result of a pivot calibration, SI.

    Attributes
    ----------
    shape : (M, 3) float, metres
        The pointer's markers in the pointer frame (centroid at the origin).
    tip : (3,) float, metres
        The tip in the pointer frame.
    divot : (3,) float, metres
        The divot in the lab frame of the pivot trial.
    rms, max_residual : float, metres
        RMS and largest distance of the per-frame tip R_i d + t_i from the divot.
    condition : float
        Condition number of the stacked system.
    swing_deg : (2,) float, degrees
        RMS rotation about the swing's two strongest principal axes.
    frames : int
        Frames used (pointer seen with 3 or more markers).
    """

    shape: np.ndarray
    tip: np.ndarray
    divot: np.ndarray
    rms: float
    max_residual: float
    condition: float
    swing_deg: np.ndarray
    frames: int


def pointer_shape(points: np.ndarray, names: list[str], *, source: str) -> np.ndarray:
    """Return a rigid body's marker shape from a trial: the mean of its aligned frames.

    Parameters
    ----------
    points : (T, M, 3) float, metres -- the markers per frame, NaN where unseen
    names : list of str -- the M marker names, for messages
    source : str -- the trial, for messages

    Returns
    -------
    (M, 3) float, metres -- centred at its centroid, axes those of the first frame
    where every marker is seen (one Procrustes pass: fit to that frame, average).
    """
    complete = np.flatnonzero(np.isfinite(points).all((1, 2)))
    if complete.size == 0:
        raise BadDataError(
            f"{source}: the pointer markers {', '.join(names)} are never all seen in one frame"
        )
    first = points[complete[0]]
    check_cluster_shape(first * MM_PER_M, names, source=source)
    R, t, _, _ = rigid_fit(first, points[complete])
    ok = np.isfinite(t).all(1)
    aligned = np.einsum("tji,tmj->tmi", R[ok], points[complete][ok] - t[ok][:, None])
    shape = aligned.mean(0)
    return shape - shape.mean(0)


def pointer_poses(points: np.ndarray, shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fit the pointer's shape to each frame: (T, 3, 3) rotations and (T, 3) translations.

    Frames with fewer than 3 markers seen, or degenerate ones, are NaN (``rigid_fit``).
    """
    R, t, _, _ = rigid_fit(shape, points, min_spread=MIN_SPREAD_MM / MM_PER_M)
    return R, t


def pivot_calibrate(points: np.ndarray, names: list[str], *, source: str) -> PivotFit:
    """Pivot-calibrate a pointer from its markers over a pivot trial.

    Parameters
    ----------
    points : (T, M, 3) float, metres
        The pointer's M >= 3 markers in the lab, NaN where unseen.
    names : list of str
        The marker names, for messages.
    source : str
        The trial, for messages.

    Returns
    -------
    PivotFit

    Raises
    ------
    BadDataError
        Fewer than 3 markers, the pointer never seen, a swing in one plane or under
        ``MIN_SWING_DEG``, a condition number above ``MAX_CONDITION``, or a tip
        RMS above ``MAX_RMS_MM``; each
        message names the number.
    """
    if len(names) < MIN_CLUSTER:
        raise BadDataError(f"{source}: the pointer needs {MIN_CLUSTER} or more markers")
    shape = pointer_shape(points, names, source=source)
    R, t = pointer_poses(points, shape)
    ok = np.isfinite(t).all(1)
    R, t = R[ok], t[ok]
    if len(t) < 10:
        raise BadDataError(f"{source}: the pointer is seen in {len(t)} frames; a pivot needs 10+")
    swing = swing_angles(R)
    if swing[1] < MIN_SWING_DEG:
        raise BadDataError(
            f"{source}: the pivot swing turns {swing[0]:.1f} deg and {swing[1]:.1f} deg RMS "
            f"about its two main axes; both must reach {MIN_SWING_DEG:g} deg (swing the "
            "pointer in two directions, not in one plane)"
        )
    A = np.concatenate([R, np.broadcast_to(-np.eye(3), R.shape)], axis=2).reshape(-1, 6)
    condition = float(np.linalg.cond(A))
    if not condition <= MAX_CONDITION:
        raise BadDataError(
            f"{source}: the pivot system is ill-conditioned (condition number {condition:.3g}, "
            f"more than {MAX_CONDITION:g}); swing the pointer further"
        )
    x = np.linalg.lstsq(A, -t.reshape(-1), rcond=None)[0]
    tip, divot = x[:3], x[3:]
    residual = np.linalg.norm(np.einsum("tij,j->ti", R, tip) + t - divot, axis=1)
    rms_mm = float(np.sqrt(np.mean(residual**2))) * MM_PER_M
    if not rms_mm <= MAX_RMS_MM:
        raise BadDataError(
            f"{source}: the pivot fit leaves the tip {rms_mm:.3g} mm RMS from the divot "
            f"(more than {MAX_RMS_MM:g} mm): the pointer markers are not rigid with a tip "
            "resting in one divot (check the pointer's markers, and that the tip did not slide)"
        )
    return PivotFit(
        shape,
        tip,
        divot,
        float(np.sqrt(np.mean(residual**2))),
        float(residual.max()),
        condition,
        swing,
        len(t),
    )


def swing_angles(R: np.ndarray) -> np.ndarray:
    """RMS rotation (deg) about the two strongest principal axes of a set of rotations.

    Each rotation is taken relative to their chordal mean and written as a
    rotation vector; the square roots of the two largest eigenvalues of the
    vectors' second moment are the RMS angles about those axes. A swing in one
    plane (about one axis) has a second value near 0.

    Parameters
    ----------
    R : (T, 3, 3) float -- rotations

    Returns
    -------
    (2,) float, degrees -- largest first
    """
    U, _, Vt = np.linalg.svd(R.mean(0))
    mean = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    rel = Rotation.from_matrix(np.einsum("tij,kj->tik", R, mean)).as_rotvec()
    moment = rel.T @ rel / len(rel)
    values = np.sort(np.clip(np.linalg.eigvalsh(moment), 0.0, None))[::-1]
    return np.rad2deg(np.sqrt(values[:2]))


def tip_positions(points: np.ndarray, fit: PivotFit) -> np.ndarray:
    """Return the tip in the lab per frame, (T, 3) metres (NaN where the pointer is not fitted)."""
    R, t = pointer_poses(points, fit.shape)
    return np.einsum("tij,j->ti", R, fit.tip) + t
