"""Synthetic jaw recordings with known truth: the bundled sample tracks.

The mandible rotates about the intercondylar axis while the condyles slide
forward and down the articular eminence (Posselt's envelope); small yaw, roll
and lateral shift make the chewing cycle's lateral component. Literature
ranges: maximal incisal opening 44 +/- 7 mm at about 32 deg, lateral
excursion and protrusion about 9 mm, chewing at 1-1.5 Hz.

Markers sit on skin-like places (forehead for the head, chin and jaw line for
the mandible), the head moves slowly, and the "camera" adds white noise, a
high-frequency jitter above 7 Hz and dropouts. Everything is seeded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .columns import MM_PER_M, POSE_COLUMNS, TIME, pose_from_si
from .errors import GeometryError, UsageError
from .kinematics.geometry import Geometry
from .kinematics.rotation import euler_to_matrix
from .kinematics.workspace import condylar_pose

FPS = 250.0
REST_S = (0.0, 0.4)
# Marker positions on the skin, in {S} at the closed pose, mm.
# Forehead spread across its width, nasion, chin, and the jaw line.
SKULL_MARKERS = {
    "FH1": (10.0, 55.0, 95.0),
    "FH2": (25.0, 0.0, 105.0),
    "FH3": (10.0, -55.0, 95.0),
    "FH4": (22.0, 0.0, 55.0),
}
MANDIBLE_MARKERS = {
    "CH1": (12.0, 0.0, -30.0),
    "CH2": (-30.0, 42.0, -22.0),
    "CH3": (-30.0, -42.0, -22.0),
    "CH4": (4.0, 0.0, -48.0),
}
# Where the IP sits in the lab at the reference pose, mm.
INCISOR_LAB_MM = (150.0, 40.0, 1250.0)
KINDS = ("chewing", "opening")
DURATION_S = {"chewing": 4.0, "opening": 5.5}


@dataclass
class Motion:
    """Condylar motion parameters over time, SI: (T,) arrays and (T, 3) translation."""

    opening: np.ndarray
    yaw: np.ndarray
    roll: np.ndarray
    condyle_shift: np.ndarray


def condyle_midpoint(geometry: Geometry) -> np.ndarray:
    """Return the midpoint of the two condyles, (3,) metres in {S}: the jaw's turning centre."""
    if geometry.condyles is None:
        raise GeometryError(
            f"config {geometry.path}: synth needs a [condyles] table (its jaw motion turns "
            "about the intercondylar axis)"
        )
    return geometry.condyles.mean(axis=0)


def _envelope(t: np.ndarray, start: float, ramp: float = 0.4) -> np.ndarray:
    """0 before ``start``, smooth rise to 1 over ``ramp`` seconds (C1-continuous)."""
    x = np.clip((t - start) / ramp, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def chewing_motion(t: np.ndarray, rng: np.random.Generator, *, f0_hz: float = 1.25) -> Motion:
    """Rhythmic unilateral chewing: opening about 14 deg, lateral swing to one side."""
    env = _envelope(t, REST_S[1] + 0.1)
    ph = 2 * np.pi * f0_hz * t
    jitter = 1 + 0.05 * rng.standard_normal()
    opening = np.deg2rad(14.0 * jitter) * env * (0.5 - 0.5 * np.cos(ph) + 0.08 * np.sin(2 * ph))
    yaw = np.deg2rad(3.0) * env * np.sin(ph + 0.6)
    roll = np.deg2rad(1.2) * env * np.sin(ph + 0.3)
    forward = 3.0e-3 * env * (0.5 - 0.5 * np.cos(ph))
    lateral = 2.0e-3 * env * np.sin(ph + 0.6)
    down = -np.tan(np.deg2rad(35.0)) * forward
    return Motion(opening, yaw, roll, np.column_stack([forward, lateral, down]))


def opening_motion(t: np.ndarray, rng: np.random.Generator, *, period_s: float = 2.5) -> Motion:
    """Maximal opening and closing: up to about 32 deg with 12 mm condylar travel."""
    start = REST_S[1] + 0.1
    phase = np.clip(t - start, 0.0, None) * 2 * np.pi / period_s
    profile = 0.5 - 0.5 * np.cos(phase)
    peak = np.deg2rad(32.0 + rng.uniform(-1.0, 1.0))
    opening = peak * profile
    yaw = np.deg2rad(0.8) * np.sin(phase / 2) * profile
    roll = np.deg2rad(0.5) * profile
    forward = 12.0e-3 * profile**1.5
    lateral = 0.5e-3 * np.sin(phase / 2) * profile
    down = -np.tan(np.deg2rad(35.0)) * forward
    return Motion(opening, yaw, roll, np.column_stack([forward, lateral, down]))


def head_motion(t: np.ndarray, rng: np.random.Generator):
    """Slow head motion in the lab: (T, 3, 3) rotation and (T, 3) translation, m."""
    env = _envelope(t, REST_S[1] + 0.1, ramp=0.8)
    f = rng.uniform(0.15, 0.35, size=6)
    ph = rng.uniform(0, 2 * np.pi, size=6)
    wave = np.sin(2 * np.pi * f[None] * t[:, None] + ph[None]) * env[:, None]
    angles = np.deg2rad(np.array([3.0, 2.5, 2.0])) * wave[:, :3]
    shift = np.array([6.0, 4.0, 3.0]) * 1e-3 * wave[:, 3:]
    return euler_to_matrix(angles), shift


def synth_track(
    kind: str,
    geometry: Geometry,
    *,
    seed: int = 0,
    duration_s: float | None = None,
    fps: float = FPS,
    noise_mm: float = 0.2,
    jitter_mm: float = 0.3,
    dropouts: bool = True,
    head: bool = True,
):
    """Simulate a marker recording and its truth.

    Returns
    -------
    markers : DataFrame -- time_s then <marker>_x/_y/_z in mm, lab frame (docs/formats.md)
    truth : DataFrame -- the pose table (time_s and pose columns, mm/deg)
    markerset : dict -- the marker set (TOML fields) that goes with the recording
    """
    if kind not in KINDS:
        raise UsageError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}", param="kind")
    rng = np.random.default_rng(seed)
    if duration_s is None:
        duration_s = DURATION_S[kind]
    t = np.arange(round(float(duration_s * fps))) / fps
    motion = (chewing_motion if kind == "chewing" else opening_motion)(t, rng)
    X = condylar_pose(
        motion.opening, motion.yaw, motion.roll, motion.condyle_shift, condyle_midpoint(geometry)
    )
    skull_markers = SKULL_MARKERS if head else {}
    columns = _lab_positions(t, X, skull_markers, head=head, rng=rng)
    markers = _measured(columns, t, rng, noise_mm=noise_mm, jitter_mm=jitter_mm)
    if dropouts:
        _drop(markers, "CH4", t, start=1.3, length=0.06)  # short: filled
        if head:
            _drop(markers, "FH4", t, start=2.0, length=0.3)  # long, one of four: still valid
        if kind == "chewing":
            for name in ("CH2", "CH3"):  # two of four at once: frames invalid
                _drop(markers, name, t, start=3.0, length=0.2)

    truth = pd.DataFrame(dict(zip(POSE_COLUMNS, pose_from_si(X).T, strict=True)))
    truth.insert(0, TIME, t)
    markerset = {
        "skull": list(skull_markers),
        "mandible": list(MANDIBLE_MARKERS),
        "rest_s": list(REST_S),
        "incisor_mm": list(INCISOR_LAB_MM),
    }
    return markers, truth, markerset


def _lab_positions(t, X, skull_markers: dict, *, head, rng) -> dict:
    """Move the markers: name -> (T, 3) metres in the lab, through the jaw and head poses.

    ``head``: True (slow head motion), False (head fixed) or a given (R_h, t_h).
    """
    R_m = euler_to_matrix(X[:, 3:])
    if isinstance(head, tuple):
        R_h, t_h = head
    elif head:
        R_h, t_h = head_motion(t, rng)
    else:
        R_h, t_h = np.broadcast_to(np.eye(3), (t.size, 3, 3)), np.zeros((t.size, 3))
    ip_lab = np.asarray(INCISOR_LAB_MM) / MM_PER_M

    def to_lab(points_s):  # (T, 3) points in {S} -> lab, through the head pose
        # Head rotation turns about the IP's rest position in the lab.
        return np.einsum("tij,tj->ti", R_h, points_s) + ip_lab + t_h

    columns = {}
    for name, p in skull_markers.items():
        columns[name] = to_lab(np.broadcast_to(np.asarray(p) / MM_PER_M, (t.size, 3)))
    for name, p in MANDIBLE_MARKERS.items():
        in_s = X[:, :3] + np.einsum("tij,j->ti", R_m, np.asarray(p) / MM_PER_M)
        columns[name] = to_lab(in_s)
    return columns


def _measured(columns: dict, t, rng, *, noise_mm: float, jitter_mm: float) -> pd.DataFrame:
    """Measure the markers: white noise and a vibration of 15-40 Hz on each axis, in mm."""
    out = {TIME: t}
    for name, pos in columns.items():
        xyz = pos * MM_PER_M
        xyz = xyz + noise_mm * rng.standard_normal(xyz.shape)
        freqs = rng.uniform(15.0, 40.0, size=3)
        phases = rng.uniform(0, 2 * np.pi, size=3)
        xyz = xyz + jitter_mm * np.sin(2 * np.pi * freqs[None] * t[:, None] + phases[None])
        for k, axis in enumerate("xyz"):
            out[f"{name}_{axis}"] = xyz[:, k]
    return pd.DataFrame(out)


def _drop(markers: pd.DataFrame, name: str, t: np.ndarray, *, start: float, length: float):
    gone = (t >= start) & (t < start + length)
    for axis in "xyz":
        markers.loc[gone, f"{name}_{axis}"] = np.nan


def markerset_toml(markerset: dict) -> str:
    """Format a marker set (dict of lists: labels, seconds, mm) as marker-set TOML text."""

    def fmt(v):
        if isinstance(v, str):
            return f'"{v}"'
        return repr(float(v)) if isinstance(v, float) else str(v)

    lines = ["# marker set for a mastic synthetic track (see sample_tracks/README.md)"]
    for key, value in markerset.items():
        lines.append(f"{key} = [{', '.join(fmt(v) for v in value)}]")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ pointer calibration

# A digitising pointer: its markers in the pointer's own frame, tip at the origin,
# shaft along +z, mm. About 30-40 mm apart, 100-140 mm from the tip, as commercial
# pointers are.
POINTER_MARKERS = {
    "P1": (0.0, 0.0, 100.0),
    "P2": (35.0, 0.0, 125.0),
    "P3": (0.0, 30.0, 140.0),
}
DIVOT_LAB_MM = (300.0, -150.0, 900.0)  # the pivot divot on the lab table
HOLD_S = (1.0, 2.2)  # the still part of each synthetic landmark hold, s


def pivot_trial(
    *,
    seed: int = 0,
    duration_s: float = 4.0,
    fps: float = FPS,
    noise_mm: float = 0.2,
    swing_deg: tuple[float, float] = (25.0, 20.0),
    twist_deg: float = 15.0,
) -> tuple[pd.DataFrame, dict]:
    """Simulate a pivot trial: the pointer's tip in a divot, swung about two axes.

    Parameters
    ----------
    swing_deg : (float, float), degrees -- amplitudes of the swing about x and y
    twist_deg : float, degrees -- amplitude of the turn about the lab's vertical
        (with one swing amplitude 0 as well, the swing is planar)

    Returns
    -------
    markers : DataFrame -- time_s then P*_x/_y/_z in mm, lab frame
    truth : dict -- ``divot_mm`` (3,) in the lab; ``tip_distance_mm`` per marker
    """
    rng = np.random.default_rng(seed)
    t = np.arange(round(float(duration_s * fps))) / fps
    ax, ay = np.deg2rad(swing_deg)
    angles = np.column_stack(
        [
            np.deg2rad(twist_deg) * np.sin(0.7 * t),
            ay * np.sin(2 * np.pi * 0.6 * t),
            ax * np.sin(2 * np.pi * 0.45 * t),
        ]
    )
    R = euler_to_matrix(angles)
    divot = np.asarray(DIVOT_LAB_MM) / MM_PER_M
    columns = {
        name: divot + np.einsum("tij,j->ti", R, np.asarray(p) / MM_PER_M)
        for name, p in POINTER_MARKERS.items()
    }
    markers = _measured(columns, t, rng, noise_mm=noise_mm, jitter_mm=0.0)
    truth = {
        "divot_mm": np.asarray(DIVOT_LAB_MM),
        "tip_distance_mm": {n: float(np.linalg.norm(p)) for n, p in POINTER_MARKERS.items()},
    }
    return markers, truth


def landmark_hold(
    position_mm,
    body: str,
    *,
    seed: int = 0,
    duration_s: float = 3.2,
    fps: float = FPS,
    noise_mm: float = 0.2,
    still: bool = True,
) -> pd.DataFrame:
    """Simulate a landmark hold: head and jaw markers, the pointer brought to a landmark.

    The jaw is closed (the mandible at rest in {S}) and the head sits elsewhere in
    the lab than in the chewing trial, and moves; the pointer comes in, rests its tip
    on the landmark over ``HOLD_S`` (turning a little in the hand), and leaves.

    Parameters
    ----------
    position_mm : (3,) float, mm -- the landmark in {S} at rest (also in {M})
    body : str -- "mandible" or "skull" (at rest the same place; kept for the record)
    still : bool -- False: the tip keeps sliding over the surface, never still

    Returns
    -------
    DataFrame -- time_s, then FH*, CH* and P* _x/_y/_z in mm, lab frame
    """
    rng = np.random.default_rng(seed)
    t = np.arange(round(float(duration_s * fps))) / fps
    X = np.zeros((t.size, 6))
    # The head elsewhere than in the chewing trial: 10 deg turned, 30 mm along.
    R_off = euler_to_matrix(np.deg2rad([10.0, -5.0, 4.0]))
    R_h, t_h = head_motion(t + 1.0, rng)
    R_h = np.einsum("ij,tjk->tik", R_off, R_h)
    t_h = t_h + np.array([30.0, -20.0, 10.0]) / MM_PER_M
    columns = _lab_positions(t, X, SKULL_MARKERS, head=(R_h, t_h), rng=rng)
    come = _envelope(t, HOLD_S[0] - 0.5, ramp=0.5)
    leave = _envelope(t, HOLD_S[1], ramp=0.5)
    away = np.array([60.0, 0.0, 40.0]) / MM_PER_M
    tip_s = np.asarray(position_mm) / MM_PER_M + np.outer(1 - come + leave, away)
    if not still:
        tip_s = tip_s + np.outer(np.sin(2 * np.pi * 0.4 * t), [8e-3, 6e-3, 0.0])
    wobble = np.deg2rad(2.0) * np.column_stack([np.sin(3.0 * t), np.cos(2.3 * t), np.sin(1.7 * t)])
    R_tilt = euler_to_matrix(wobble + np.deg2rad([0.0, 120.0, 20.0]))
    ip_lab = np.asarray(INCISOR_LAB_MM) / MM_PER_M
    tip_lab = np.einsum("tij,tj->ti", R_h, tip_s) + ip_lab + t_h
    R_p = np.einsum("tij,tjk->tik", R_h, R_tilt)
    for name, p in POINTER_MARKERS.items():
        columns[name] = tip_lab + np.einsum("tij,j->ti", R_p, np.asarray(p) / MM_PER_M)
    return _measured(columns, t, rng, noise_mm=noise_mm, jitter_mm=0.0)


LANDMARK_NAMES = ("incisor", "condyle_l", "condyle_r")


def calibration_session(geometry: Geometry, *, seed: int = 0) -> dict:
    """Simulate a whole landmark session: pivot, holds on the incisor and condyles, chewing.

    The files a lab has after such a session, as text: ``set.toml`` (the marker
    set, its ``incisor_mm`` left at 0: the pointer finds the IP), ``protocol.toml``,
    ``pivot.csv``, ``incisor.csv``, ``condyle_l.csv``, ``condyle_r.csv``,
    ``chewing.csv`` and ``chewing_truth.csv`` (its IP poses, mm/deg).

    Returns
    -------
    dict of str to str -- file name -> content
    """
    markers, truth, mset = synth_track("chewing", geometry, seed=seed)
    at = {"incisor": np.zeros(3)}
    at.update(zip(LANDMARK_NAMES[1:], geometry.condyles * MM_PER_M, strict=True))
    files = {
        "set.toml": markerset_toml(mset | {"incisor_mm": [0.0, 0.0, 0.0]}),
        "pivot.csv": pivot_trial(seed=seed + 1)[0].to_csv(index=False, float_format="%.4f"),
        "chewing.csv": markers.to_csv(index=False, float_format="%.4f"),
        "chewing_truth.csv": truth.to_csv(index=False, float_format="%.6f"),
    }
    lines = [
        "# calibration protocol of a mastic synthetic session (docs/recording.md)",
        'markers = "set.toml"',
        "[pointer]",
        "markers = [" + ", ".join(f'"{n}"' for n in POINTER_MARKERS) + "]",
        'pivot = "pivot.csv"',
    ]
    for k, (name, q) in enumerate(at.items()):
        hold = landmark_hold(q, "mandible", seed=seed + 10 + k)
        files[f"{name}.csv"] = hold.to_csv(index=False, float_format="%.4f")
        lines += ["[[landmark]]", f'name = "{name}"', 'body = "mandible"', f'trial = "{name}.csv"']
    files["protocol.toml"] = "\n".join(lines) + "\n"
    return files
