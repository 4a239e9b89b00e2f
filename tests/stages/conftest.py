"""The shared helpers (``tests/helpers.py``), importable here as ``from .conftest import``."""

from ..helpers import DATA, REPO, one_line_error, random_poses

__all__ = ["DATA", "REPO", "one_line_error", "random_poses"]
