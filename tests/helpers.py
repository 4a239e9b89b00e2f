"""Helpers shared by the test layers (core, stages, cli): paths, random poses, error shape."""

from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"


def random_poses(n, seed=0, *, pos_mm=10.0, ang_deg=15.0, centre=None):
    """Random poses (n, 6), SI, in a box around ``centre`` (default: the closed pose)."""
    rng = np.random.default_rng(seed)
    X = np.column_stack(
        [
            rng.uniform(-pos_mm, pos_mm, (n, 3)) / 1000,
            np.deg2rad(rng.uniform(-ang_deg, ang_deg, (n, 3))),
        ]
    )
    return X if centre is None else X + centre


def one_line_error(result, code):
    """The CONTRACT failure shape: exit code, one stderr line, no traceback."""
    assert result.exit_code == code, (result.exit_code, result.stdout, result.stderr)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    return lines[0]
