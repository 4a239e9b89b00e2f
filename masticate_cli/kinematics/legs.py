"""Inverse kinematics and the Jacobians of the 6-UPS platform (paper, Eq. 1-4, 8-11).

Pure, vectorised functions. A pose batch X has shape (T, 6): (x, y, z) of the
IP in {S}, metres, then (gamma, beta, alpha) of Eq. 2, radians. Attachments
``skull`` (a_i) and ``mandible`` (b_i) have shape (6, 3), metres.
"""

import numpy as np

from .rotation import angle_rate_matrix, angle_rate_matrix_dot, euler_to_matrix


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Compute the cross product on the last axis of (..., 3) arrays (faster than np.cross)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _legs(X: np.ndarray, skull: np.ndarray, mandible: np.ndarray):
    """Leg vectors by component: s and R b as lists of three (T, 6) arrays.

    The hot path of FK works on this layout: numpy is several times faster on
    (T, 6) arrays than on a trailing axis of length 3.
    """
    R = euler_to_matrix(X[:, 3:])
    b = mandible.T
    Rb = [
        R[:, i, 0, None] * b[0] + R[:, i, 1, None] * b[1] + R[:, i, 2, None] * b[2]
        for i in range(3)
    ]
    s = [X[:, i, None] + Rb[i] - skull[:, i] for i in range(3)]
    return s, Rb


def leg_vectors(X: np.ndarray, skull: np.ndarray, mandible: np.ndarray):
    """Compute the leg vectors s_i = P + R b_i - a_i (Eq. 1, 3).

    Parameters
    ----------
    X : (T, 6) float, m/rad
    skull, mandible : (6, 3) float, metres

    Returns
    -------
    s : (T, 6, 3) float, metres -- leg vectors in {S}
    Rb : (T, 6, 3) float, metres -- R b_i, the mandible points relative to the IP
    """
    s, Rb = _legs(np.atleast_2d(np.asarray(X, dtype=float)), skull, mandible)
    return np.stack(s, axis=-1), np.stack(Rb, axis=-1)


def norm(v: np.ndarray) -> np.ndarray:
    """Compute the Euclidean norm on the last axis (faster than np.linalg.norm on stacks)."""
    return np.sqrt(np.einsum("...i,...i->...", v, v))


def leg_lengths(X: np.ndarray, skull: np.ndarray, mandible: np.ndarray) -> np.ndarray:
    """Compute the muscle lengths S_i = ||s_i|| (Eq. 4).

    Parameters
    ----------
    X : (T, 6) or (6,) float, m/rad
        Poses of the IP in {S}.
    skull, mandible : (6, 3) float, metres
        Attachments a_i in {S} and b_i in {M}.

    Returns
    -------
    (T, 6) float, metres
    """
    s, _ = _legs(np.atleast_2d(np.asarray(X, dtype=float)), skull, mandible)
    return np.sqrt(s[0] ** 2 + s[1] ** 2 + s[2] ** 2)


def _twist_rows(s: np.ndarray, Rb: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    # Eq. 10-11: dS_i/dt = u_i . v + (R b_i x u_i) . omega, with u_i = s_i / S_i.
    # (R b_i x s_i equals the paper's R b_i x (P - a_i), since R b_i x R b_i = 0.)
    u = s / lengths[..., None]
    return np.concatenate([u, cross(Rb, u)], axis=-1)


def jacobian_twist(X: np.ndarray, skull: np.ndarray, mandible: np.ndarray) -> np.ndarray:
    """Compute the Jacobian of Eq. 11: leg rates per twist [v, omega] of {M} in {S}.

    Parameters
    ----------
    X : (T, 6) float, m/rad
    skull, mandible : (6, 3) float, metres

    Returns
    -------
    (T, 6, 6) float -- rows legs, columns (v_x, v_y, v_z, w_x, w_y, w_z);
    v is the velocity of the IP (m/s), omega in rad/s.
    """
    s, Rb = leg_vectors(X, skull, mandible)
    return _twist_rows(s, Rb, norm(s))


def _pose_jacobian(X, s, Rb, lengths):
    u = s / lengths[..., None]
    return np.concatenate([u, cross(Rb, u) @ angle_rate_matrix(X[:, 3:])], axis=-1)


def jacobian_pose(X: np.ndarray, skull: np.ndarray, mandible: np.ndarray) -> np.ndarray:
    """Compute the Jacobian dS/dX with respect to the pose parameters (Eq. 8), as Newton uses it.

    The omega columns of Eq. 11 times the map E from angle rates to omega.

    Parameters
    ----------
    X : (T, 6) float, m/rad
    skull, mandible : (6, 3) float, metres

    Returns
    -------
    (T, 6, 6) float -- rows legs, columns (x, y, z, gamma, beta, alpha)
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    s, Rb = leg_vectors(X, skull, mandible)
    return _pose_jacobian(X, s, Rb, norm(s))


def residual(X, lengths, skull, mandible) -> np.ndarray:
    """Compute F(X) of Eq. 7: lengths at X (T, 6) m/rad minus ``lengths`` (T, 6), metres."""
    return leg_lengths(X, skull, mandible) - lengths


def residual_and_jacobian(X, lengths, skull, mandible):
    """Compute F(X) (Eq. 7) and F'(X) (Eq. 8) from the same leg vectors.

    The rows of ``jacobian_pose``, computed by component for speed.

    Parameters
    ----------
    X : (T, 6) float, m/rad
    lengths : (T, 6) float, metres
        The lengths to reach.
    skull, mandible : (6, 3) float, metres

    Returns
    -------
    F : (T, 6) float, metres
    J : (T, 6, 6) float
        Rows legs, columns (x, y, z, gamma, beta, alpha): m/m and m/rad.
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    s, Rb = _legs(X, skull, mandible)
    S = np.sqrt(s[0] ** 2 + s[1] ** 2 + s[2] ** 2)
    u = [c / S for c in s]
    w = [Rb[1] * u[2] - Rb[2] * u[1], Rb[2] * u[0] - Rb[0] * u[2], Rb[0] * u[1] - Rb[1] * u[0]]
    E = angle_rate_matrix(X[:, 3:])
    cols = u + [
        w[0] * E[:, 0, j, None] + w[1] * E[:, 1, j, None] + w[2] * E[:, 2, j, None]
        for j in range(3)
    ]
    return S - lengths, np.stack(cols, axis=-1)


def length_rates(X, X_dot, X_ddot, skull, mandible):
    """Compute the lengthening speed and acceleration of each leg along a trajectory.

    speed = J(X) X_dot. For the acceleration, with s_dot = P_dot + omega x Rb and
    s_ddot = P_ddot + omega_dot x Rb + omega x (omega x Rb):
    S_ddot = (|s_dot|^2 + s . s_ddot - S_dot^2) / S.

    Parameters
    ----------
    X, X_dot, X_ddot : (T, 6) float -- pose (m, rad) and its first and second
        time derivatives (m/s, rad/s; m/s^2, rad/s^2)

    Returns
    -------
    speed : (T, 6) float, m/s
    accel : (T, 6) float, m/s^2
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    X_dot = np.atleast_2d(np.asarray(X_dot, dtype=float))
    X_ddot = np.atleast_2d(np.asarray(X_ddot, dtype=float))
    s, Rb = leg_vectors(X, skull, mandible)
    S = norm(s)
    E = angle_rate_matrix(X[:, 3:])
    omega = np.einsum("tij,tj->ti", E, X_dot[:, 3:])
    omega_dot = np.einsum("tij,tj->ti", E, X_ddot[:, 3:]) + np.einsum(
        "tij,tj->ti", angle_rate_matrix_dot(X[:, 3:], X_dot[:, 3:]), X_dot[:, 3:]
    )
    wRb = cross(omega[:, None], Rb)
    s_dot = X_dot[:, None, :3] + wRb
    s_ddot = X_ddot[:, None, :3] + cross(omega_dot[:, None], Rb) + cross(omega[:, None], wRb)
    speed = np.einsum("tki,tki->tk", s, s_dot) / S
    accel = (np.einsum("tki,tki->tk", s_dot, s_dot) + np.einsum("tki,tki->tk", s, s_ddot)) / S
    accel -= speed**2 / S
    return speed, accel
