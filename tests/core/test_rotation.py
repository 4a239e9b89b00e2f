import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from masticate_cli.kinematics.rotation import (
    angle_rate_matrix,
    angle_rate_matrix_dot,
    euler_to_matrix,
    matrix_to_euler,
)


def test_matrix_matches_intrinsic_zyx_of_scipy():
    rng = np.random.default_rng(1)
    angles = rng.uniform(-np.pi, np.pi, (50, 3)) * [1, 0.5, 1]
    expected = Rotation.from_euler("ZYX", angles).as_matrix()
    np.testing.assert_allclose(euler_to_matrix(angles), expected, atol=1e-14)


def test_known_rotations():
    # gamma = 90 deg about z takes x to y.
    np.testing.assert_allclose(
        euler_to_matrix([np.pi / 2, 0, 0]) @ [1, 0, 0], [0, 1, 0], atol=1e-15
    )
    # beta > 0 opens the jaw: the anterior axis tips down (x -> -z component).
    x = euler_to_matrix([0, np.deg2rad(30), 0]) @ [1, 0, 0]
    assert x[2] < 0 and x[0] > 0
    # alpha about x takes y to z.
    np.testing.assert_allclose(
        euler_to_matrix([0, 0, np.pi / 2]) @ [0, 1, 0], [0, 0, 1], atol=1e-15
    )


def test_angles_round_trip_away_from_gimbal_lock():
    rng = np.random.default_rng(2)
    angles = np.column_stack(
        [rng.uniform(-3, 3, 200), rng.uniform(-1.5, 1.5, 200), rng.uniform(-3, 3, 200)]
    )
    np.testing.assert_allclose(matrix_to_euler(euler_to_matrix(angles)), angles, atol=1e-12)


@pytest.mark.parametrize("beta", [np.pi / 2, -np.pi / 2])
def test_gimbal_lock_gives_an_equivalent_rotation(beta):
    angles = np.array([[0.4, beta, -0.9], [-1.2, beta, 0.3]])
    R = euler_to_matrix(angles)
    back = matrix_to_euler(R)
    assert np.all(back[:, 0] == 0)  # gamma is set to zero at the lock
    np.testing.assert_allclose(back[:, 1], beta)
    np.testing.assert_allclose(euler_to_matrix(back), R, atol=1e-12)


def test_angle_rate_matrix_gives_omega_of_finite_difference():
    rng = np.random.default_rng(3)
    q = rng.uniform(-1, 1, 3)
    qd = rng.uniform(-2, 2, 3)
    h = 1e-6
    Rdot = (euler_to_matrix(q + h * qd) - euler_to_matrix(q - h * qd)) / (2 * h)
    W = Rdot @ euler_to_matrix(q).T  # [omega]x
    omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
    np.testing.assert_allclose(angle_rate_matrix(q) @ qd, omega, rtol=1e-8, atol=1e-10)


def test_angle_rate_matrix_dot_is_its_time_derivative():
    rng = np.random.default_rng(4)
    q, qd = rng.uniform(-1, 1, 3), rng.uniform(-2, 2, 3)
    h = 1e-6
    fd = (angle_rate_matrix(q + h * qd) - angle_rate_matrix(q - h * qd)) / (2 * h)
    np.testing.assert_allclose(angle_rate_matrix_dot(q, qd), fd, atol=1e-8)
