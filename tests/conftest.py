"""Shared fixtures for every test layer: the default geometry, a CLI runner.

The plain helpers (paths, random poses, the one-line error shape) live in
``tests/helpers.py``, importable from ``tests/core``, ``tests/stages`` and
``tests/cli``; they are re-exported here for modules that import them from
``conftest``.
"""

import pytest
from typer.testing import CliRunner

from masticate_cli.cli import app
from masticate_cli.kinematics.geometry import load_geometry

from .helpers import DATA, REPO, one_line_error, random_poses

__all__ = ["DATA", "REPO", "one_line_error", "random_poses"]


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """Compile (or load) the FK kernels once, first: a cold cache's "compiling" line
    then never lands in the output of whichever command test happens to run first."""
    from masticate_cli.kinematics.fk import warm_up

    warm_up(sequential=True, step=True)


@pytest.fixture(scope="session")
def jaw():
    return load_geometry()


@pytest.fixture(scope="session")
def hexapod():
    return load_geometry(REPO / "configs" / "hexapod_generic.toml")


@pytest.fixture(scope="session")
def point_platform():
    """A platform whose six mandible points are one point: every Jacobian is singular
    (rotation about that point leaves every length unchanged)."""
    from masticate_cli.kinematics.geometry import parse_geometry

    skull = ["50, 0, 0", "0, 50, 0", "-50, 0, 0", "0, -50, 0", "30, 30, -20", "-30, 30, -20"]
    text = 'units = "mm"\n' + "".join(
        f'[[muscle]]\nname = "l{i}"\nskull = [{c}]\nmandible = [0.0, 0.0, 10.0]\n'
        for i, c in enumerate(skull)
    )
    return parse_geometry(text)


@pytest.fixture
def run():
    """Invoke the mastic CLI; returns the click Result (exit_code, stdout, stderr)."""
    runner = CliRunner()

    def invoke(*args):
        return runner.invoke(app, [str(a) for a in args])

    return invoke
