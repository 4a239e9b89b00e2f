"""The rotation convention of the paper's Eq. 2, in one place.

R = Rz(gamma) @ Ry(beta) @ Rx(alpha); angles are ordered (gamma, beta, alpha)
on the last axis, radians. beta > 0 opens the jaw (the IP moves down).
"""

import numpy as np

# |cos(beta)| below this counts as the gimbal-lock singularity beta = +/-90 deg.
GIMBAL_EPS = 1e-9


def euler_to_matrix(angles: np.ndarray) -> np.ndarray:
    """Rotation matrices of Eq. 2.

    Parameters
    ----------
    angles : (..., 3) float, radians
        (gamma, beta, alpha).

    Returns
    -------
    (..., 3, 3) float
    """
    angles = np.asarray(angles, dtype=float)
    cg, cb, ca = np.cos(angles[..., 0]), np.cos(angles[..., 1]), np.cos(angles[..., 2])
    sg, sb, sa = np.sin(angles[..., 0]), np.sin(angles[..., 1]), np.sin(angles[..., 2])
    R = np.empty((*angles.shape[:-1], 3, 3))
    R[..., 0, 0] = cg * cb
    R[..., 0, 1] = cg * sb * sa - sg * ca
    R[..., 0, 2] = cg * sb * ca + sg * sa
    R[..., 1, 0] = sg * cb
    R[..., 1, 1] = sg * sb * sa + cg * ca
    R[..., 1, 2] = sg * sb * ca - cg * sa
    R[..., 2, 0] = -sb
    R[..., 2, 1] = cb * sa
    R[..., 2, 2] = cb * ca
    return R


def matrix_to_euler(R: np.ndarray) -> np.ndarray:
    """Angles (gamma, beta, alpha) of Eq. 2 from rotation matrices.

    beta is taken in [-90, 90] deg. At the singularity beta = +/-90 deg only
    alpha - gamma (beta = +90) or alpha + gamma (beta = -90) is defined; there
    gamma is set to 0 and alpha carries the whole rotation about x.

    Parameters
    ----------
    R : (..., 3, 3) float

    Returns
    -------
    (..., 3) float, radians
    """
    R = np.asarray(R, dtype=float)
    cb = np.hypot(R[..., 0, 0], R[..., 1, 0])
    beta = np.arctan2(-R[..., 2, 0], cb)
    gamma = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    alpha = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    lock = cb < GIMBAL_EPS
    if np.any(lock):
        up = R[..., 2, 0] < 0  # beta = +90 deg
        # beta = +90: R01 = sin(alpha - gamma), R02 = cos(alpha - gamma);
        # beta = -90: R01 = -sin(alpha + gamma), R02 = -cos(alpha + gamma).
        sign = np.where(up, 1.0, -1.0)
        locked_alpha = np.arctan2(sign * R[..., 0, 1], sign * R[..., 0, 2])
        gamma = np.where(lock, 0.0, gamma)
        alpha = np.where(lock, locked_alpha, alpha)
        beta = np.where(lock, np.where(up, np.pi / 2, -np.pi / 2), beta)
    return np.stack([gamma, beta, alpha], axis=-1)


def angle_rate_matrix(angles: np.ndarray) -> np.ndarray:
    """E such that omega = E @ (gamma_dot, beta_dot, alpha_dot), omega in {S}.

    omega = gamma_dot z + beta_dot Rz(gamma) y + alpha_dot Rz(gamma) Ry(beta) x.

    Parameters
    ----------
    angles : (..., 3) float, radians

    Returns
    -------
    (..., 3, 3) float
    """
    angles = np.asarray(angles, dtype=float)
    cg, sg = np.cos(angles[..., 0]), np.sin(angles[..., 0])
    cb, sb = np.cos(angles[..., 1]), np.sin(angles[..., 1])
    E = np.zeros((*angles.shape[:-1], 3, 3))
    E[..., 2, 0] = 1.0
    E[..., 0, 1] = -sg
    E[..., 1, 1] = cg
    E[..., 0, 2] = cg * cb
    E[..., 1, 2] = sg * cb
    E[..., 2, 2] = -sb
    return E


def angle_rate_matrix_dot(angles: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """Time derivative of ``angle_rate_matrix`` along angle rates (..., 3), rad/s."""
    angles = np.asarray(angles, dtype=float)
    rates = np.asarray(rates, dtype=float)
    cg, sg = np.cos(angles[..., 0]), np.sin(angles[..., 0])
    cb, sb = np.cos(angles[..., 1]), np.sin(angles[..., 1])
    gd, bd = rates[..., 0], rates[..., 1]
    Ed = np.zeros((*angles.shape[:-1], 3, 3))
    Ed[..., 0, 1] = -cg * gd
    Ed[..., 1, 1] = -sg * gd
    Ed[..., 0, 2] = -sg * cb * gd - cg * sb * bd
    Ed[..., 1, 2] = cg * cb * gd - sg * sb * bd
    Ed[..., 2, 2] = -cb * bd
    return Ed


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    v = np.asarray(v, dtype=float)
    S = np.zeros((*v.shape[:-1], 3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S
