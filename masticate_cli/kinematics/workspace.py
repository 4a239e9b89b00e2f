"""Where the mandible goes: workspace sampling for the network's training data.

Two kinds, chosen by the config's ``[workspace] kind``:

- ``condylar`` (the jaw): opening rotation about the intercondylar axis, small
  yaw and roll, and condylar translation (forward down the articular eminence,
  lateral, vertical); the IP pose follows, so no sample dislocates the condyles.
- ``box`` (any platform, and the default without a [workspace] table): a box in
  pose space around the rest pose, ``x_mm = [lo, hi]`` ... ``alpha_deg = [lo, hi]``.
"""

from __future__ import annotations

import numpy as np

from ..columns import MM_PER_M, POSE_COLUMNS, pose_to_si
from ..errors import GeometryError
from .geometry import Geometry
from .legs import jacobian_pose, leg_lengths
from .rotation import euler_to_matrix

CONDYLAR_KEYS = (
    "opening_deg",
    "yaw_deg",
    "roll_deg",
    "condyle_forward_mm",
    "condyle_lateral_mm",
    "condyle_vertical_mm",
)
DEFAULT_BOX = {c: [-10.0, 10.0] for c in POSE_COLUMNS}
# A sample whose Jacobian is worse conditioned than this is dropped (near-singular).
SAMPLE_COND_MAX = 1e8


def condylar_pose(opening, yaw, roll, condyle_shift, condyle_mid) -> np.ndarray:
    """IP pose (T, 6), m/rad, of a mandible turning about the condyle midpoint C.

    R = Rz(yaw) Ry(opening) Rx(roll); a mandible point p goes to C + d + R (p - C),
    so the IP (p = 0) goes to C + d - R C.

    Parameters
    ----------
    opening, yaw, roll : (T,) float, radians
    condyle_shift : (T, 3) float, metres -- d
    condyle_mid : (3,) float, metres -- C in {S}
    """
    angles = np.column_stack([yaw, opening, roll])
    R = euler_to_matrix(angles)
    P = condyle_mid + condyle_shift - R @ condyle_mid
    return np.column_stack([P, angles])


def _range(ws: dict, key: str, origin: str) -> tuple[float, float]:
    value = ws.get(key)
    if (
        not isinstance(value, list)
        or len(value) != 2
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        or not value[0] <= value[1]
    ):
        raise GeometryError(f"config {origin}: workspace.{key} must be [lo, hi], got {value!r}")
    return float(value[0]), float(value[1])


def workspace_spec(geometry: Geometry) -> dict:
    """Return the validated workspace of a geometry (mm/deg ranges), defaults filled in."""
    ws = dict(geometry.workspace) or {"kind": "box", **DEFAULT_BOX}
    kind = ws.get("kind", "box")
    if kind == "condylar":
        if geometry.condyles is None:
            raise GeometryError(
                f"config {geometry.path}: workspace kind 'condylar' needs a [condyles] table"
            )
        spec = {"kind": kind, **{k: _range(ws, k, geometry.path) for k in CONDYLAR_KEYS}}
        spec["eminence_slope_deg"] = float(ws.get("eminence_slope_deg", 35.0))
        return spec
    if kind == "box":
        merged = {**DEFAULT_BOX, **{k: v for k, v in ws.items() if k != "kind"}}
        unknown = set(merged) - set(POSE_COLUMNS)
        if unknown:
            raise GeometryError(
                f"config {geometry.path}: unknown workspace key(s) {sorted(unknown)}"
            )
        return {"kind": kind, **{c: _range(merged, c, geometry.path) for c in POSE_COLUMNS}}
    raise GeometryError(
        f"config {geometry.path}: workspace kind must be 'condylar' or 'box', got {kind!r}"
    )


def sample_poses(geometry: Geometry, n: int, rng: np.random.Generator) -> np.ndarray:
    """Draw n poses uniformly in the workspace's parameters.

    Parameters
    ----------
    geometry : Geometry
        Its [workspace] table (``workspace_spec``) sets the ranges.
    n : int
        Number of poses.
    rng : numpy.random.Generator

    Returns
    -------
    (n, 6) float, m/rad
        Condylar workspaces draw opening, yaw, roll and condyle shift; box
        workspaces draw each pose coordinate about the rest pose.
    """
    spec = workspace_spec(geometry)

    def u(key, scale):
        lo, hi = spec[key]
        return rng.uniform(lo, hi, size=n) * scale

    if spec["kind"] == "condylar":
        deg, mm = np.deg2rad(1.0), 1 / MM_PER_M
        forward = u("condyle_forward_mm", mm)
        down = -np.tan(np.deg2rad(spec["eminence_slope_deg"])) * forward
        shift = np.column_stack(
            [forward, u("condyle_lateral_mm", mm), down + u("condyle_vertical_mm", mm)]
        )
        return condylar_pose(
            u("opening_deg", deg),
            u("yaw_deg", deg),
            u("roll_deg", deg),
            shift,
            geometry.condyles.mean(axis=0),
        )
    return geometry.rest_pose + pose_to_si(np.column_stack([u(c, 1.0) for c in POSE_COLUMNS]))


def training_samples(geometry: Geometry, n: int, *, seed: int = 0):
    """Draw n usable (pose, lengths) pairs from the workspace; count those dropped.

    Samples that are near-singular (Jacobian condition above SAMPLE_COND_MAX) or
    have a length outside the config's ``length_mm`` limits are dropped and
    replaced by new draws.

    Parameters
    ----------
    geometry : Geometry
    n : int
        Number of pairs wanted.
    seed : int
        Seed of the random generator (same seed, same samples).

    Returns
    -------
    poses : (n, 6) float, m/rad
    lengths : (n, 6) float, metres
    dropped : dict -- counts by reason
    """
    rng = np.random.default_rng(seed)
    poses, lengths = [], []
    dropped = {"singular": 0, "length_limits": 0}
    have = 0
    for _attempt in range(100):
        X = sample_poses(geometry, max(n - have, 16) * 2, rng)
        L = leg_lengths(X, geometry.skull, geometry.mandible)
        cond = np.linalg.cond(jacobian_pose(X, geometry.skull, geometry.mandible))
        singular = ~(cond < SAMPLE_COND_MAX)
        out = np.zeros(len(X), bool)
        if geometry.length_limits is not None:
            lo, hi = geometry.length_limits[:, 0], geometry.length_limits[:, 1]
            out = ((L < lo) | (L > hi)).any(1) & ~singular
        keep = ~(singular | out)
        take = np.flatnonzero(keep)[: n - have]
        # Only what was examined before the last kept sample counts as dropped.
        examined = take[-1] + 1 if take.size and have + take.size == n else len(X)
        dropped["singular"] += int(singular[:examined].sum())
        dropped["length_limits"] += int(out[:examined].sum())
        poses.append(X[take])
        lengths.append(L[take])
        have += take.size
        if have == n:
            return np.concatenate(poses), np.concatenate(lengths), dropped
    raise GeometryError(
        f"config {geometry.path}: fewer than {n} usable workspace samples in 100 rounds "
        f"(dropped {dropped}); check the workspace ranges and length limits"
    )


# Workspace envelope: a box in pose space around ENVELOPE_SAMPLES workspace samples,
# widened by ENVELOPE_MARGIN of each coordinate's range on each side (the samples'
# extremes fall short of the workspace's own, and a pose at the edge is no branch).
ENVELOPE_SAMPLES = 4000
ENVELOPE_MARGIN = 0.10
RESTART_SAMPLES = 16


def workspace_box(geometry: Geometry) -> tuple[np.ndarray, np.ndarray]:
    """Return the pose-space envelope of the geometry's workspace: (lo, hi), (6,) m/rad.

    The box around ``ENVELOPE_SAMPLES`` poses drawn with a fixed seed (the same box
    every run), widened by ``ENVELOPE_MARGIN`` of each range on each side. For a
    condylar workspace it is the box around the curved set, so a pose inside the
    box may still be outside the set: it flags far-off poses, not marginal ones.
    """
    X = sample_poses(geometry, ENVELOPE_SAMPLES, np.random.default_rng(0))
    lo, hi = X.min(axis=0), X.max(axis=0)
    pad = ENVELOPE_MARGIN * (hi - lo)
    return lo - pad, hi + pad


def restart_poses(geometry: Geometry, n: int = RESTART_SAMPLES) -> np.ndarray:
    """Return the starts FK retries a failed frame from: the rest pose, then n samples.

    Parameters
    ----------
    geometry : Geometry
    n : int
        Workspace samples (fixed seed: the same starts every run).

    Returns
    -------
    (n + 1, 6) float, m/rad
    """
    samples = sample_poses(geometry, n, np.random.default_rng(1))
    return np.vstack([geometry.rest_pose, samples])
