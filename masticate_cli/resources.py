"""Files bundled with the package: sample tracks, marker set, config and networks.

A leaf module: it imports nothing from the package, and every module that needs
a bundled file asks here.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

DEFAULT_CONFIG = "data/jaw_default.toml"
DEFAULT_MARKERSET = "data/sample_tracks/markers.toml"
DEFAULT_MODEL = "models/jaw_default.npz"
PAPER_MODEL = "models/jaw_paper.npz"
SAMPLE_TRACKS = ("chewing", "opening")


def bundled(name: str) -> Path:
    """Path of a file bundled with the package, ``name`` relative to ``masticate_cli/``."""
    return Path(str(resources.files("masticate_cli").joinpath(name)))


def data_path(name: str) -> Path:
    """Path of a file under ``masticate_cli/data/`` (``"sample_tracks/chewing.csv"``)."""
    return bundled(f"data/{name}")


def sample_track(name: str = "chewing", *, truth: bool = False) -> Path:
    """Return a bundled recording: the marker track, or with ``truth`` its true pose table."""
    return data_path(f"sample_tracks/{name}{'_truth' if truth else ''}.csv")


def default_pose_path() -> Path:
    """Return the true pose table of the bundled chewing track (the default IK input)."""
    return sample_track("chewing", truth=True)


def default_markerset_path() -> Path:
    """Return the marker set of the bundled tracks."""
    return bundled(DEFAULT_MARKERSET)


def default_config_path() -> Path:
    """Return the default jaw geometry (``configs/`` holds a copy for editing)."""
    return bundled(DEFAULT_CONFIG)


def default_config_text() -> str:
    """Return the default geometry config as TOML text."""
    return default_config_path().read_text()


def default_model_path() -> Path:
    """Return the bundled default network (``make model``; DEFAULT_SETTINGS)."""
    return bundled(DEFAULT_MODEL)


def paper_model_path() -> Path:
    """Return the bundled paper network (``make model-paper``; PAPER_SETTINGS)."""
    return bundled(PAPER_MODEL)
