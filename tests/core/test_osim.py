"""The OpenSim model of ``mastic osim``, judged by the opensim package itself."""

import itertools
import json
import re

import numpy as np
import opensim
import pytest

from masticate_cli.formats.opensim import COORDINATES
from masticate_cli.formats.osim import coordinate_ranges, opening_poses
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.kinematics.rotation import euler_to_matrix
from masticate_cli.kinematics.workspace import (
    CONDYLAR_KEYS,
    condylar_pose,
    sample_poses,
    training_samples,
    workspace_spec,
)
from masticate_cli.stages.osim import run as osim

from .conftest import REPO, one_line_error

# OpenSim logs to ./opensim.log by default: keep the suite from writing into the tree.
opensim.Logger.removeFileSink()
opensim.Logger.setLevelString("warn")

TOL_M = 1e-12  # 1e-9 mm


def load(path):
    model = opensim.Model(str(path))
    state = model.initSystem()
    return model, state


def set_pose(model, state, X):
    """Set the six coordinates of joint 'jaw' to the pose X (m, rad) and realise positions."""
    coords = model.getCoordinateSet()
    for name, value in zip(COORDINATES, X, strict=True):
        coords.get(name).setValue(state, float(value), False)
    model.realizePosition(state)


def opensim_lengths(model, state, muscles, poses):
    actuators = [opensim.PathActuator.safeDownCast(model.getForceSet().get(m)) for m in muscles]
    out = np.empty((len(poses), len(muscles)))
    for k, X in enumerate(poses):  # OpenSim's API works one state at a time
        set_pose(model, state, X)
        out[k] = [a.getLength(state) for a in actuators]
    return out


@pytest.fixture(scope="module")
def jaw_model(tmp_path_factory, jaw):
    path = tmp_path_factory.mktemp("osim") / "jaw.osim"
    osim(path)
    return path


def test_model_loads_with_the_contract_names(jaw_model, jaw):
    model, _ = load(jaw_model)
    assert model.getNumBodies() == 1 and model.getBodySet().get(0).getName() == "mandible"
    joint = model.getJointSet().get("jaw")
    assert joint.getConcreteClassName() == "CustomJoint"
    assert joint.getParentFrame().getName() == "ground"
    coords = model.getCoordinateSet()
    names = [coords.get(i).getName() for i in range(coords.getSize())]
    assert names == ["gamma", "beta", "alpha", "x", "y", "z"]  # the transform's order
    assert [coords.get(n).getMotionType() for n in names] == [1, 1, 1, 2, 2, 2]  # rot, transl
    forces = model.getForceSet()
    assert [forces.get(i).getName() for i in range(forces.getSize())] == list(jaw.muscles)
    for m in jaw.muscles:
        assert opensim.PathActuator.safeDownCast(forces.get(m)) is not None
    assert jaw.fingerprint in model.get_credits()
    g = model.getGravity()
    assert [g[0], g[1], g[2]] == [0.0, 0.0, -9.80665]  # z superior


def test_coordinate_ranges_are_the_workspace(jaw_model, jaw):
    model, _ = load(jaw_model)
    coords = model.getCoordinateSet()
    ranges = coordinate_ranges(jaw)
    for k, name in enumerate(COORDINATES):
        c = coords.get(name)
        assert (c.getRangeMin(), c.getRangeMax()) == pytest.approx(tuple(ranges[k]), abs=1e-15)
        assert not c.getDefaultClamped()
    # The workspace's angle ranges directly (yaw, opening, roll), and every sample inside.
    np.testing.assert_allclose(np.rad2deg(ranges[3:]), [[-6, 6], [-2, 35], [-3, 3]])
    X = sample_poses(jaw, 20000, np.random.default_rng(3))
    assert np.all(X >= ranges[:, 0] - 1e-12) and np.all(X <= ranges[:, 1] + 1e-12)
    # ... and tight: workspace poses reach each bound within 0.02 mm (angles on a grid
    # of 21 levels, as the extremes of the IP position may lie inside the angle ranges;
    # condylar travel at its corners).
    spec = workspace_spec(jaw)
    levels = [list(np.linspace(*spec[k], 21)) for k in CONDYLAR_KEYS[:3]]
    levels += [list(spec[k]) for k in CONDYLAR_KEYS[3:]]
    corners = np.array(list(itertools.product(*levels)))
    deg, mm = np.deg2rad(1.0), 1e-3
    forward = corners[:, 3] * mm
    shift = np.column_stack(
        [forward, corners[:, 4] * mm, -np.tan(np.deg2rad(35)) * forward + corners[:, 5] * mm]
    )
    C = condylar_pose(
        corners[:, 0] * deg,
        corners[:, 1] * deg,
        corners[:, 2] * deg,
        shift,
        jaw.condyles.mean(axis=0),
    )
    np.testing.assert_allclose(C.min(0), ranges[:, 0], rtol=0, atol=2e-5)
    np.testing.assert_allclose(C.max(0), ranges[:, 1], rtol=0, atol=2e-5)


def test_path_lengths_equal_our_ik_at_500_workspace_poses(jaw_model, jaw):
    model, state = load(jaw_model)
    X, _L, _ = training_samples(jaw, 500, seed=11)
    ranges = coordinate_ranges(jaw)
    assert np.all((X >= ranges[:, 0] - 1e-12) & (X <= ranges[:, 1] + 1e-12))
    got = opensim_lengths(model, state, jaw.muscles, X)
    err = np.abs(got - leg_lengths(X, jaw.skull, jaw.mandible))
    print(f"max |getLength - IK| over 500 poses: {err.max() * 1e3:.3g} mm")
    assert err.max() < TOL_M
    # Not trivially equal: the poses move the lengths by centimetres.
    assert np.ptp(got, axis=0).min() > 5e-3


def test_mandible_frame_is_the_contract_pose(jaw_model, jaw):
    """R = Rz(gamma) Ry(beta) Rx(alpha) and P, from OpenSim's own frame transform."""
    model, state = load(jaw_model)
    mandible = model.getBodySet().get("mandible")
    X, _, _ = training_samples(jaw, 20, seed=5)
    X[:, 3:] = np.random.default_rng(5).uniform(-1.2, 1.2, (20, 3))  # large, distinct angles
    for pose in X:
        set_pose(model, state, pose)
        T = mandible.getTransformInGround(state)
        R = np.array([[T.R().get(i, j) for j in range(3)] for i in range(3)])
        p = np.array([T.p().get(i) for i in range(3)])
        np.testing.assert_allclose(R, euler_to_matrix(pose[3:]), atol=1e-14)
        np.testing.assert_allclose(p, pose[:3], atol=1e-15)


def test_box_workspace_platform_model(tmp_path, hexapod):
    path = tmp_path / "hexapod.osim"
    osim(path, config=REPO / "configs" / "hexapod_generic.toml")
    model, state = load(path)
    ranges = coordinate_ranges(hexapod)
    coords = model.getCoordinateSet()
    for k, name in enumerate(COORDINATES):
        assert coords.get(name).getRangeMax() == pytest.approx(ranges[k, 1], abs=1e-15)
    X, L, _ = training_samples(hexapod, 50, seed=2)
    got = opensim_lengths(model, state, hexapod.muscles, X)
    assert np.abs(got - L).max() < TOL_M


def test_model_carries_provenance(jaw_model, jaw):
    text = jaw_model.read_text()
    line = re.search(r"<!-- mastic: (\{.*\}) -->", text).group(1)
    meta = json.loads(line)
    assert meta["command"] == "mastic osim"
    assert meta["geometry"]["fingerprint"] == jaw.fingerprint
    assert meta["geometry"]["content"] == jaw.source


def test_opening_poses_rest_and_maximal_opening(jaw):
    rest, opened = opening_poses(jaw)
    np.testing.assert_array_equal(rest, jaw.rest_pose)
    assert opened[4] == pytest.approx(np.deg2rad(35.0))
    # The IP goes down and back as the jaw opens; the condyle midpoint moves by the
    # configured travel only (15 mm forward, down the 35 deg eminence).
    assert opened[2] < -0.03 and opened[0] < 0
    C = jaw.condyles.mean(axis=0)
    moved = opened[:3] + euler_to_matrix(opened[3:]) @ C - C
    np.testing.assert_allclose(moved, [0.015, 0, -0.015 * np.tan(np.deg2rad(35))], atol=1e-15)


def test_osim_command(run, tmp_path):
    out = tmp_path / "jaw.osim"
    result = run("osim", "-o", out)
    assert result.exit_code == 0, result.stderr
    for word in ("gamma", "beta", "alpha", "pterygoid_l", "masseter_r"):
        assert word in result.stdout
    assert opensim.Model(str(out)).getName() == "human-jaw"


def test_osim_bad_extension_is_exit_2_and_missing_config_exit_1(run, tmp_path):
    assert "unknown output extension" in one_line_error(run("osim", "-o", tmp_path / "j.xml"), 2)
    line = one_line_error(run("osim", "-o", tmp_path / "j.osim", "--config", tmp_path / "no"), 1)
    assert "config" in line
    assert not (tmp_path / "j.osim").exists()
