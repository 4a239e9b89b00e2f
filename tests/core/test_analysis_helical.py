"""Finite helical axes and the hinge fit against motions whose screw is known."""

import numpy as np
import pytest

from masticate_cli.analysis.helical import helical_axes, hinge_fit, mean_axis, screw
from masticate_cli.errors import BadDataError
from masticate_cli.kinematics.rotation import matrix_to_euler

AXIS = np.array([0.1, 1.0, 0.2]) / np.linalg.norm([0.1, 1.0, 0.2])
CENTRE = np.array([-0.09, 0.0, 0.02])  # a point of the axis, on y = 0: m
# Just under 5 deg, so that 0.1 deg steps close a window after exactly 50 steps (no tie).
MIN = np.deg2rad(4.95)


def rodrigues(n, angle):
    """Rotations (K, 3, 3) about the unit axis n by angles (K,), written out independently."""
    n = np.asarray(n, float)
    c, s = np.cos(angle)[:, None, None], np.sin(angle)[:, None, None]
    outer = np.outer(n, n)
    cross = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return c * np.eye(3) + s * cross + (1 - c) * outer


def screw_motion(angles, *, pitch=0.0, axis=AXIS, centre=CENTRE, slide=None):
    """Poses (K, 6) of a screw about ``axis`` through ``centre``: the IP starts at the origin."""
    R = rodrigues(axis, angles)
    d = pitch * angles if slide is None else slide
    P = np.einsum("kij,j->ki", R, -centre) + centre + d[:, None] * axis
    return np.column_stack([P, matrix_to_euler(R)]), R, P


def test_a_pure_rotation_gives_its_fixed_axis_its_angle_and_no_translation():
    angles = np.deg2rad(np.linspace(0, 40, 401))
    pose, _, _ = screw_motion(angles)
    h = helical_axes(np.arange(401) / 100, pose, min_angle=MIN)
    assert len(h) == 8  # 0.1 deg steps: each window closes after 50 steps, at 5 deg
    assert (np.diff(h.start) == 50).all() and (h.end == h.start + 50).all()
    np.testing.assert_allclose(h.direction, np.broadcast_to(AXIS, h.direction.shape), atol=1e-9)
    np.testing.assert_allclose(h.angle, angles[h.end] - angles[h.start], atol=1e-12)
    np.testing.assert_allclose(h.translation, 0.0, atol=1e-12)
    np.testing.assert_allclose(h.point, np.broadcast_to(CENTRE, h.point.shape), atol=1e-9)


def test_a_screw_motion_gives_its_pitch():
    pitch = 0.002 / np.deg2rad(10)  # 2 mm per 10 deg
    angles = np.deg2rad(np.linspace(0, 30, 301))
    pose, _, _ = screw_motion(angles, pitch=pitch)
    h = helical_axes(np.arange(301) / 100, pose, min_angle=MIN)
    np.testing.assert_allclose(h.translation / h.angle, pitch, rtol=1e-9)
    np.testing.assert_allclose(h.direction, np.broadcast_to(AXIS, h.direction.shape), atol=1e-9)


def test_opening_and_closing_give_opposite_axes_by_the_right_hand_rule():
    angles = np.deg2rad(np.concatenate([np.linspace(0, 20, 201), np.linspace(20, 0, 201)[1:]]))
    pose, _, _ = screw_motion(angles)
    h = helical_axes(np.arange(len(angles)) / 100, pose)
    signs = np.sign(h.direction @ AXIS)
    assert (signs[: len(h) // 2] == 1).all() and (signs[len(h) // 2 :] == -1).all()
    m = mean_axis(h)
    np.testing.assert_allclose(m.direction, AXIS, atol=1e-9)  # turned to point left
    np.testing.assert_allclose(m.point, CENTRE, atol=1e-9)


@pytest.mark.parametrize("deg", [150.0, 170.0, 179.0])
def test_rotations_beyond_150_deg_keep_their_axis(deg):
    pitch = 0.001
    _, R, P = screw_motion(np.deg2rad([0.0, deg]), pitch=pitch)
    angle, d, n, s = screw(R[:1], P[:1], R[1:], P[1:])
    assert np.rad2deg(angle[0]) == pytest.approx(deg, abs=1e-9)
    np.testing.assert_allclose(n[0], AXIS, atol=1e-8)
    assert d[0] == pytest.approx(pitch * np.deg2rad(deg), rel=1e-8)
    # s is on the axis: its offset from CENTRE is along the axis.
    off = s[0] - CENTRE
    np.testing.assert_allclose(off - (off @ AXIS) * AXIS, 0.0, atol=1e-9)


def test_windows_below_the_minimum_angle_give_no_rows_and_never_nan():
    angles = np.deg2rad(np.linspace(0, 23, 231))
    pose, _, _ = screw_motion(angles)
    h = helical_axes(np.arange(231) / 100, pose, min_angle=MIN)
    assert len(h) == 4  # 0-5, 5-10, 10-15, 15-20; the last 3 deg give no axis
    assert np.isfinite(h.direction).all() and np.isfinite(h.angle).all()


def test_a_recording_that_never_reaches_the_minimum_angle_is_refused():
    pose, _, _ = screw_motion(np.deg2rad(np.linspace(0, 3, 100)))
    with pytest.raises(BadDataError, match="never rotates 5 deg"):
        helical_axes(np.arange(100) / 100, pose)
    with pytest.raises(BadDataError, match="never rotates"):
        helical_axes(np.arange(100) / 100, np.zeros((100, 6)))  # the identity


def test_the_identity_has_no_axis():
    eye = np.broadcast_to(np.eye(3), (1, 3, 3))
    angle, d, n, _ = screw(eye, np.zeros((1, 3)), eye, np.array([[0.001, 0, 0]]))
    assert angle[0] == 0 and np.isnan(n).all() and d[0] == pytest.approx(0.001)


def test_a_gap_splits_the_windows():
    angles = np.deg2rad(np.linspace(0, 20, 201))
    pose, _, _ = screw_motion(angles)
    valid = np.ones(201, bool)
    valid[30:40] = False  # inside the first window (0-5 deg is frames 0-50)
    h = helical_axes(np.arange(201) / 100, pose, valid, min_angle=MIN)
    assert h.start[0] == 40 and (h.start >= 40).all()


def kabsch(ref, pts):
    """Rotation and translation with pts ~ R ref + t, per trial (independent SVD fit)."""
    cr, cp = ref.mean(1, keepdims=True), pts.mean(1, keepdims=True)
    H = np.einsum("kmi,kmj->kij", ref - cr, pts - cp)
    U, _, Vt = np.linalg.svd(H)
    D = np.ones((len(H), 3))
    D[:, 2] = np.sign(np.linalg.det(np.einsum("kji,kjl->kil", Vt, U.transpose(0, 2, 1))))
    R = np.einsum("kji,kj,klj->kil", Vt, D, U)
    return R, (cp - np.einsum("kij,kmj->kmi", R, cr))[:, 0]


def test_noise_monte_carlo_axis_error_grows_as_woltring_predicts():
    """Woltring et al. (1985): the direction error goes as 1 / angle for small angles."""
    rng = np.random.default_rng(1)
    markers = np.array([[0.04, 0, 0], [0, 0.04, 0], [0, 0, 0.04], [-0.03, -0.03, 0]])
    sigma, trials = 1e-4, 400  # 0.1 mm per coordinate
    degs = np.array([2.0, 4.0, 8.0, 16.0])
    err = []
    for deg in degs:
        _, R, P = screw_motion(np.deg2rad([0.0, deg]))
        pts = [np.einsum("ij,mj->mi", R[k], markers) + P[k] for k in (0, 1)]
        fits = [
            kabsch(
                np.broadcast_to(markers, (trials, 4, 3)),
                p + rng.normal(0, sigma, (trials, 4, 3)),
            )
            for p in pts
        ]
        _, _, n, _ = screw(fits[0][0], fits[0][1], fits[1][0], fits[1][1])
        err.append(np.sqrt(np.mean(np.arccos(np.clip(n @ AXIS, -1, 1)) ** 2)))
    err = np.array(err)
    assert (np.diff(err) < 0).all()
    product = err * degs  # constant when the error goes as 1 / angle
    assert product.max() / product.min() < 1.3


def test_a_pure_hinge_fits_with_zero_residual():
    angles = np.deg2rad(np.concatenate([np.linspace(0, 25, 150), np.linspace(25, 0, 150)]))
    pose, _, _ = screw_motion(angles)
    hinge = hinge_fit(pose)
    np.testing.assert_allclose(hinge.direction, AXIS, atol=1e-9)
    np.testing.assert_allclose(hinge.point, CENTRE, atol=1e-9)
    assert hinge.rms_residual < 1e-12


def test_a_hinge_with_8_mm_condylar_translation_along_its_axis():
    """A slide d_k along the hinge axis cannot be absorbed: the residual is rms(d) exactly."""
    angles = np.deg2rad(np.concatenate([np.linspace(0, 25, 150), np.linspace(25, 0, 150)]))
    slide = 0.008 * angles / angles.max()
    pose, _, _ = screw_motion(angles, slide=slide)
    hinge = hinge_fit(pose)
    np.testing.assert_allclose(hinge.direction, AXIS, atol=1e-9)
    assert hinge.rms_residual == pytest.approx(np.sqrt(np.mean(slide**2)), rel=1e-9)


def test_a_hinge_then_an_8_mm_protrusive_glide():
    """Frames without rotation add their whole translation to the residual."""
    hinge_part, _, _ = screw_motion(np.deg2rad(np.linspace(0, 25, 200)))
    glide = np.zeros((100, 6))
    glide[:, 0] = 0.008 * np.sin(np.linspace(0, np.pi, 100))
    hinge = hinge_fit(np.vstack([hinge_part, glide]))
    np.testing.assert_allclose(hinge.direction, AXIS, atol=1e-9)
    expected = np.sqrt(np.sum(glide[:, 0] ** 2) / 300)
    assert hinge.rms_residual == pytest.approx(expected, rel=1e-9)
