import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from masticate_cli.kinematics.legs import (
    jacobian_pose,
    jacobian_twist,
    leg_lengths,
    length_rates,
    residual_and_jacobian,
)
from masticate_cli.kinematics.rotation import skew

from .conftest import random_poses


def independent_lengths(X, a, b):
    """Eq. 1-4 written out leg by leg with scipy's rotation, in mm."""
    out = np.empty((len(X), 6))
    for t, pose in enumerate(X):
        R = Rotation.from_euler("ZYX", pose[3:]).as_matrix()
        for i in range(6):
            out[t, i] = np.sqrt(np.sum((pose[:3] + R @ b[i] - a[i]) ** 2))
    return out * 1000


@pytest.mark.parametrize("which", ["jaw", "hexapod"])
def test_ik_matches_an_independent_computation(which, request):
    g = request.getfixturevalue(which)
    X = random_poses(300, seed=5, centre=g.rest_pose)
    np.testing.assert_allclose(
        leg_lengths(X, g.skull, g.mandible) * 1000,
        independent_lengths(X, g.skull, g.mandible),
        rtol=0,
        atol=1e-9,
    )


def test_ik_at_rest_gives_the_distance_between_attachments(jaw):
    np.testing.assert_allclose(
        leg_lengths(np.zeros(6), jaw.skull, jaw.mandible)[0],
        np.linalg.norm(jaw.mandible - jaw.skull, axis=1),
    )


@pytest.mark.parametrize("which", ["jaw", "hexapod"])
def test_pose_jacobian_matches_central_differences(which, request):
    g = request.getfixturevalue(which)
    X = random_poses(20, seed=6, centre=g.rest_pose)
    J = jacobian_pose(X, g.skull, g.mandible)
    h = 1e-6
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        fd = (leg_lengths(X + e, g.skull, g.mandible) - leg_lengths(X - e, g.skull, g.mandible)) / (
            2 * h
        )
        np.testing.assert_allclose(J[:, :, k], fd, rtol=1e-6, atol=1e-9 * np.abs(J).max())


def test_twist_jacobian_matches_finite_motion_along_the_twist(jaw):
    X = random_poses(10, seed=7)
    J = jacobian_twist(X, jaw.skull, jaw.mandible)
    rng = np.random.default_rng(8)
    h = 1e-6
    for t, pose in enumerate(X):
        v, w = rng.standard_normal(3) * 0.01, rng.standard_normal(3)
        R = Rotation.from_euler("ZYX", pose[3:]).as_matrix()

        def lengths(sign, pose=pose, R=R, v=v, w=w):
            Rm = expm(skew(sign * h * w)) @ R  # omega in {S}: R(t) = exp([w]x t) R
            s = pose[:3] + sign * h * v + jaw.mandible @ Rm.T - jaw.skull
            return np.linalg.norm(s, axis=1)

        fd = (lengths(1) - lengths(-1)) / (2 * h)
        np.testing.assert_allclose(J[t] @ np.r_[v, w], fd, rtol=1e-6, atol=1e-12)


def test_residual_and_jacobian_share_one_computation(jaw):
    X = random_poses(5, seed=9)
    L = leg_lengths(X, jaw.skull, jaw.mandible) + 1e-3
    F, J = residual_and_jacobian(X, L, jaw.skull, jaw.mandible)
    np.testing.assert_allclose(F, -1e-3, atol=1e-15)
    np.testing.assert_allclose(J, jacobian_pose(X, jaw.skull, jaw.mandible))


def analytic_trajectory(t):
    """A smooth chewing-like pose trajectory with exact first and second derivatives."""
    w = 2 * np.pi * 1.3
    amp = np.array([2e-3, 1.5e-3, -8e-3, 0.05, 0.2, 0.03])
    phase = np.array([0.0, 0.7, 0.2, 1.1, 0.0, 2.0])
    X = amp * np.sin(w * t[:, None] + phase)
    return X, amp * w * np.cos(w * t[:, None] + phase), -amp * w**2 * np.sin(w * t[:, None] + phase)


def test_length_rates_match_derivatives_of_ik_along_the_trajectory(jaw):
    t = np.linspace(0, 1, 40)
    X, Xd, Xdd = analytic_trajectory(t)
    speed, accel = length_rates(X, Xd, Xdd, jaw.skull, jaw.mandible)

    def ik_at(dt):
        return leg_lengths(analytic_trajectory(t + dt)[0], jaw.skull, jaw.mandible)

    h = 1e-5
    np.testing.assert_allclose(speed, (ik_at(h) - ik_at(-h)) / (2 * h), rtol=1e-6, atol=1e-10)
    h = 1e-4
    fd2 = (ik_at(h) - 2 * ik_at(0) + ik_at(-h)) / h**2
    np.testing.assert_allclose(accel, fd2, rtol=1e-4, atol=1e-6)
