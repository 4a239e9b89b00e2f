"""Range of motion of the incisor point and the paths of landmarks (condyles).

Directions in {S}: opening is the IP moving down, ``opening = -(z - z_rest)``;
protrusion is +x, retrusion -x, laterotrusion left +y and right -y. The rest
position of the IP is the origin of {S} (its place with the teeth in occlusion).
Pure numpy on SI arrays (time on axis 0); the files' mm are the stage's business.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import BadDataError


@dataclass
class RangeOfMotion:
    """Ranges of the incisor point, metres (all but the deviation are >= 0).

    Attributes
    ----------
    max_opening : float, m
        Largest opening, ``max(-(z - z_rest))``.
    protrusion, retrusion : float, m
        Largest forward (+x) and backward (-x) displacement; 0 if never reached.
    laterotrusion_l, laterotrusion_r : float, m
        Largest displacement to the left (+y) and to the right (-y); 0 if never reached.
    deviation_at_max_opening : float, m
        The lateral position y of the IP at the frame of largest opening (left positive).
    paths : dict of str to (path length m, largest displacement m)
        Per landmark, when landmarks were given.
    """

    max_opening: float
    protrusion: float
    retrusion: float
    laterotrusion_l: float
    laterotrusion_r: float
    deviation_at_max_opening: float
    paths: dict[str, tuple[float, float]]


def opening(position: np.ndarray, rest: np.ndarray | None = None) -> np.ndarray:
    """Return the opening of the IP: how far it is below its rest height.

    Parameters
    ----------
    position : (T, 3) float, metres
        IP position in {S}.
    rest : (3,) float, metres, optional
        The rest (occlusion) position; default the origin of {S}.

    Returns
    -------
    (T,) float, metres
        ``-(z - z_rest)``; NaN where the position is.
    """
    z_rest = 0.0 if rest is None else float(rest[2])
    return -(np.asarray(position, float)[:, 2] - z_rest)


def path_length(points: np.ndarray) -> float:
    """Length of a sampled path, summed over steps between consecutive finite samples.

    A gap (NaN samples) breaks the path: the step across it is not counted, since
    the route taken during the gap is unknown.

    Parameters
    ----------
    points : (T, 3) float, any length unit

    Returns
    -------
    float, in the unit of ``points``
    """
    steps = np.linalg.norm(np.diff(np.asarray(points, float), axis=0), axis=1)
    return float(steps[np.isfinite(steps)].sum())


def landmark_paths(
    landmarks: dict[str, np.ndarray], valid: np.ndarray | None = None
) -> dict[str, tuple[float, float]]:
    """Path length and largest displacement from rest of each landmark.

    Parameters
    ----------
    landmarks : dict of str to (T, 3) float, metres
        Landmark positions in {S} (a landmarks table's columns), NaN where unknown.
    valid : (T,) bool, optional
        Frames to use; the others are gaps.

    Returns
    -------
    dict of str to (float, float), metres
        ``(path length, largest distance from the rest position)``; the rest
        position is the landmark's place at the first usable frame (recordings
        start at rest, as the marker set's rest window).
    """
    out = {}
    for name, xyz in landmarks.items():
        xyz = np.array(xyz, float)
        if valid is not None:
            xyz[~np.asarray(valid, bool)] = np.nan
        ok = np.isfinite(xyz).all(1)
        if not ok.any():
            raise BadDataError(f"landmark {name!r} has no valid frame")
        xyz[~ok] = np.nan
        rest = xyz[np.argmax(ok)]
        displacement = np.linalg.norm(xyz[ok] - rest, axis=1)
        out[name] = (path_length(xyz), float(displacement.max()))
    return out


def range_of_motion(
    pose: np.ndarray,
    valid: np.ndarray | None = None,
    *,
    landmarks: dict[str, np.ndarray] | None = None,
    landmarks_valid: np.ndarray | None = None,
) -> RangeOfMotion:
    """Ranges of motion of the incisor point, and landmark paths when given.

    Parameters
    ----------
    pose : (T, 6) float, m and rad
        x, y, z, gamma, beta, alpha (only the position is used).
    valid : (T,) bool, optional
        Frames to use (``valid == False`` frames are gaps); default all finite frames.
    landmarks : dict of str to (T', 3) float, metres, optional
        Landmark paths in {S} (e.g. ``condyle_l``, ``condyle_r``).
    landmarks_valid : (T',) bool, optional
        The landmarks' usable frames.

    Returns
    -------
    RangeOfMotion
        Metres.

    Raises
    ------
    BadDataError
        No valid frame.
    """
    P = np.asarray(pose, float)[:, :3]
    ok = np.isfinite(P).all(1)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    if not ok.any():
        raise BadDataError("the pose table has no valid frame")
    P = P[ok]
    o = opening(P)
    k = int(np.argmax(o))
    paths = landmark_paths(landmarks, landmarks_valid) if landmarks else {}
    return RangeOfMotion(
        max_opening=float(max(o[k], 0.0)),
        protrusion=float(max(P[:, 0].max(), 0.0)),
        retrusion=float(max(-P[:, 0].min(), 0.0)),
        laterotrusion_l=float(max(P[:, 1].max(), 0.0)),
        laterotrusion_r=float(max(-P[:, 1].min(), 0.0)),
        deviation_at_max_opening=float(P[k, 1]),
        paths=paths,
    )
