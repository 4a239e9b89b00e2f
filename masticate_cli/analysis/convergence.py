"""How fast the FK orders converge: the error after each iteration on one sample frame.

An analysis on top of the solver (IK of the sample pose table, then ``solve_fk``
with every iterate recorded), for ``mastic plot convergence``.
"""

from __future__ import annotations

import numpy as np

from ..columns import pose_from_si
from ..errors import UsageError
from ..formats.tables import read_pose_table
from ..kinematics.fk import solve_fk
from ..kinematics.geometry import load_geometry
from ..kinematics.ik import inverse_kinematics
from ..resources import default_pose_path
from ..track import PoseTable


def convergence_errors(
    *, frame: int, guess: str, orders=(2, 3, 5), config=None, max_iter: int = 12
) -> dict[int, np.ndarray]:
    """Error after each iteration, for several orders, on one frame of the sample track.

    Parameters
    ----------
    frame : int
        Frame of the bundled chewing pose table, 0..T-1.
    guess : str
        Start of every order: "rest" (the rest pose) or "nn" (the bundled network).
    orders : sequence of int
        Convergence orders to compare (2..8).
    config : path or None
        Geometry config (TOML, mm); None: the default jaw.
    max_iter : int
        Iterations recorded (no stop rule: tol 0).

    Returns
    -------
    dict of int to (max_iter + 1,) float
        Per order, the error of each iterate against the true pose: the larger of the
        worst position error (mm) and the worst angle error (deg).
    """
    geometry = load_geometry(config)
    poses = read_pose_table(default_pose_path())
    if not 0 <= frame < len(poses.time_s):
        raise UsageError(
            f"frame must be in 0..{len(poses.time_s) - 1} (frames of the sample track), "
            f"got {frame}",
            param="frame",
        )
    X = poses.pose[frame : frame + 1]
    L = inverse_kinematics(
        PoseTable(poses.time_s[:1], X, None, "", {}), geometry, rates=False
    ).lengths
    if guess == "nn":
        from ..kinematics.network import load_model  # only for "nn": the model loads lazily

        start = load_model(geometry=geometry).predict(L)
    else:
        start = geometry.rest_pose[None]
    errors = {}
    for order in orders:
        r = solve_fk(
            L,
            geometry.skull,
            geometry.mandible,
            start,
            order=order,
            tol=0.0,
            max_iter=max_iter,
            fallback=False,
            record=True,
        )
        hist = np.stack(r.history)[:, 0]
        d = pose_from_si(hist - X)
        errors[order] = np.maximum(np.abs(d[:, :3]).max(1), np.abs(d[:, 3:]).max(1))
    return errors
