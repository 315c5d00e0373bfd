"""course_lib.camera against independent references: stereo geometry by projection, a 50-digit mpmath
solve of the distortion inverse, finite-difference Jacobians, and round-trip properties (hypothesis)."""
from __future__ import annotations

import mpmath
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from course_lib import camera

# Assignment 2 data (pinhole camera, Q2)
K_A2 = camera.intrinsic_matrix(264.9, 264.7, 334.39, 183.39)
K_COEF = (-0.046, 0.013, 0.012)
P_COEF = (-0.03, 0.02)


# ----------------------------------------------------------------------------- stereo
def test_stereo_depth_matches_projection_into_two_cameras():
    """Project points into a left camera at the origin and a right one at (b, 0, 0): d = f b / Z."""
    rng = np.random.default_rng(7)
    f_px, b_m = 460.0, 0.12
    K = camera.intrinsic_matrix(f_px, f_px, 320.0, 240.0)
    P = np.column_stack([rng.uniform(-2, 2, 50), rng.uniform(-1, 1, 50), rng.uniform(0.5, 30, 50)])
    uv_left = camera.project(P, K)
    uv_right = camera.project(P - [b_m, 0.0, 0.0], K)
    np.testing.assert_allclose(uv_left[:, 1], uv_right[:, 1], rtol=0, atol=1e-9)  # rectified: same row
    d = camera.disparity(uv_left[:, 0], uv_right[:, 0])
    np.testing.assert_allclose(camera.stereo_depth(d, f_px, b_m), P[:, 2], rtol=1e-12)


def test_assignment_stereo_numbers():
    assert camera.stereo_depth(200.0, 460.0, 0.01) == pytest.approx(0.023, rel=1e-12)
    assert camera.max_depth(460.0, 0.01) == pytest.approx(4.6, rel=1e-12)
    assert camera.min_depth(460.0, 0.01, 460.0) == pytest.approx(0.01, rel=1e-12)


def test_depth_resolution_is_the_derivative_of_depth():
    """dZ = Z^2/(f b) dd against a central finite difference of Z(d) = f b / d."""
    f_px, b_m = 700.0, 0.3
    Z = np.array([1.0, 5.0, 20.0, 60.0])
    d = f_px * b_m / Z
    h = 1e-6
    fd = np.abs(camera.stereo_depth(d + h, f_px, b_m) - camera.stereo_depth(d - h, f_px, b_m)) / (2 * h)
    np.testing.assert_allclose(camera.depth_resolution(Z, f_px, b_m), fd, rtol=1e-6)
    assert camera.depth_resolution(10.0, f_px, b_m, 0.25) == pytest.approx(100 / 210 * 0.25)


@pytest.mark.parametrize("d", [0.0, -200.0, [10.0, 0.0]])
def test_stereo_depth_rejects_non_positive_disparity(d):
    with pytest.raises(ValueError, match="disparity_px must be > 0"):
        camera.stereo_depth(d, 460.0, 0.01)


def test_stereo_bad_parameters():
    with pytest.raises(ValueError, match="baseline_m"):
        camera.stereo_depth(10.0, 460.0, 0.0)
    with pytest.raises(ValueError, match="focal_px"):
        camera.stereo_depth(10.0, -1.0, 0.1)
    with pytest.raises(ValueError, match="same shape"):
        camera.disparity([1.0, 2.0], [1.0, 2.0, 3.0])


# ----------------------------------------------------------------------------- pinhole
def test_intrinsics_and_normalization_round_trip():
    K = camera.intrinsic_matrix(500.0, 480.0, 320.0, 240.0, skew=0.7)
    uv = np.array([[0.0, 0.0], [639.0, 479.0], [200.0, 300.0]])
    xy = camera.pixel_to_normalized(uv, K)
    # independent: K^-1 by numpy
    ref = (np.linalg.inv(K) @ np.column_stack([uv, np.ones(3)]).T).T[:, :2]
    np.testing.assert_allclose(xy, ref, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(camera.normalized_to_pixel(xy, K), uv, atol=1e-10)


def test_back_project_then_project_is_identity_and_keeps_depth():
    uv = np.array([[186.5, 313.7], [10.0, 20.0]])
    P = camera.back_project(uv, [10.0, 2.0], K_A2)
    np.testing.assert_allclose(P[:, 2], [10.0, 2.0])
    np.testing.assert_allclose(camera.project(P, K_A2), uv, atol=1e-10)
    assert camera.back_project([334.39, 183.39], 10.0, K_A2) == pytest.approx([0.0, 0.0, 10.0])


def test_bad_intrinsics_are_named():
    with pytest.raises(ValueError, match="transposed"):
        camera.pixel_to_normalized([1.0, 2.0], K_A2.T)
    with pytest.raises(ValueError, match=r"uv_px must have shape \(2,\) or \(N, 2\)"):
        camera.pixel_to_normalized([1.0, 2.0, 3.0], K_A2)
    with pytest.raises(ValueError, match="depth_m must be > 0"):
        camera.back_project([1.0, 2.0], -1.0, K_A2)
    with pytest.raises(ValueError, match="fu_px"):
        camera.intrinsic_matrix(0.0, 1.0, 0.0, 0.0)


# ----------------------------------------------------------------------------- distortion
def test_distortion_jacobian_against_finite_differences():
    rng = np.random.default_rng(3)
    xy = rng.uniform(-0.6, 0.6, (20, 2))
    J = camera.distortion_jacobian(xy, K_COEF, P_COEF)
    h = 1e-7
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = (camera.distort(xy + e, K_COEF, P_COEF) - camera.distort(xy - e, K_COEF, P_COEF)) / (2 * h)
        np.testing.assert_allclose(J[:, :, j], fd, rtol=1e-7, atol=1e-9)


def _mp_undistort(xd, yd, k, p, digits=50):
    """Independent inverse: mpmath.findroot (multidimensional Newton in 50-digit arithmetic)."""
    k1, k2, k3 = (mpmath.mpf(v) for v in k)
    p1, p2 = (mpmath.mpf(v) for v in p)
    with mpmath.workdps(digits):
        def f(x, y):
            r2 = x * x + y * y
            rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
            return [x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xd,
                    y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yd]
        x, y = mpmath.findroot(f, (mpmath.mpf(xd), mpmath.mpf(yd)))
        return float(x), float(y)


def test_undistort_matches_a_50_digit_solve():
    xy_obs = camera.pixel_to_normalized([[200.0, 300.0], [20.0, 20.0], [600.0, 350.0]], K_A2)
    ours = camera.undistort(xy_obs, K_COEF, P_COEF)
    ref = np.array([_mp_undistort(*map(float, row), K_COEF, P_COEF) for row in xy_obs])
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)  # the documented convergence threshold


def test_assignment_undistorted_pixel_both_conventions():
    exact = camera.undistort_pixels([200.0, 300.0], K_A2, K_COEF, P_COEF)
    once = camera.undistort_pixels([200.0, 300.0], K_A2, K_COEF, P_COEF, method="once")
    np.testing.assert_allclose(camera.distort_pixels(exact, K_A2, K_COEF, P_COEF), [200.0, 300.0], atol=1e-9)
    # "once" is the formula evaluated at the observed point, written out by hand
    x, y = (200 - 334.39) / 264.9, (300 - 183.39) / 264.7
    r2 = x * x + y * y
    rad = 1 - 0.046 * r2 + 0.013 * r2**2 + 0.012 * r2**3
    xc = x * rad + 2 * -0.03 * x * y + 0.02 * (r2 + 2 * x * x)
    yc = y * rad + -0.03 * (r2 + 2 * y * y) + 2 * 0.02 * x * y
    np.testing.assert_allclose(once, [264.9 * xc + 334.39, 264.7 * yc + 183.39], atol=1e-9)
    assert np.linalg.norm(exact - once) > 5.0  # the conventions are far apart: a checker can tell them


coef = st.floats(-0.05, 0.05)


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-0.7, 0.7), y=st.floats(-0.7, 0.7), k1=st.floats(-0.3, 0.3), k2=coef, k3=coef,
       p1=st.floats(-0.01, 0.01), p2=st.floats(-0.01, 0.01))
def test_undistort_inverts_distort(x, y, k1, k2, k3, p1, p2):
    xy = np.array([x, y])
    # inside the region where the model is one-to-one (det J > 0): elsewhere there is no physical inverse
    assume(np.linalg.det(camera.distortion_jacobian(xy, (k1, k2, k3), (p1, p2))) > 0.05)
    xd = camera.distort(xy, (k1, k2, k3), (p1, p2))
    back = camera.undistort(xd, (k1, k2, k3), (p1, p2))
    np.testing.assert_allclose(camera.distort(back, (k1, k2, k3), (p1, p2)), xd, rtol=0, atol=1e-12)
    # the map is one-to-one here, so the pre-image is the original point
    np.testing.assert_allclose(back, xy, rtol=0, atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 668), st.floats(0, 366)), min_size=1, max_size=30))
def test_pixel_round_trip_vectorized(points):
    uv = np.array(points, dtype=float)
    back = camera.distort_pixels(camera.undistort_pixels(uv, K_A2, K_COEF, P_COEF), K_A2, K_COEF, P_COEF)
    np.testing.assert_allclose(back, uv, atol=1e-8)
    assert camera.undistort_pixels(uv, K_A2, K_COEF, P_COEF).shape == uv.shape


def test_undistort_reports_non_convergence_clearly():
    with pytest.raises(camera.UndistortionError, match=r"did not converge for 1 of 2 point\(s\).*index 1"):
        camera.undistort([[0.1, 0.1], [3.0, 3.0]], (-0.5, 0.0, 0.0))
    # converges to a root on the far side of the fold (radial factor < 0): not a physical inverse
    with pytest.raises(camera.UndistortionError, match="beyond the fold"):
        camera.undistort([[2.0, 1.5]], (-0.28, 0.0, 0.0))
    with pytest.raises(ValueError, match="at most 3 radial"):
        camera.distort([0.1, 0.1], (0.1, 0.1, 0.1, 0.1))
    with pytest.raises(ValueError, match="method must be"):
        camera.undistort_pixels([1.0, 1.0], K_A2, method="twice")


def test_no_distortion_is_identity():
    xy = np.array([[0.3, -0.2], [0.0, 0.0]])
    np.testing.assert_array_equal(camera.distort(xy), xy)
    np.testing.assert_array_equal(camera.undistort(xy), xy)


# ----------------------------------------------------------------------------- frames
R_A2 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def test_transform_and_its_inverse():
    P = np.array([[-5.58, 4.92, 10.0], [1.0, 2.0, 3.0]])
    t = np.array([2.0, 5.0, 7.0])
    out = camera.transform(P, R_A2, t)
    np.testing.assert_allclose(out[0], [-4.92 + 2, -5.58 + 5, 17.0])  # by hand: R(x,y,z) = (-y, x, z)
    Ri, ti = camera.invert_transform(R_A2, t)
    np.testing.assert_allclose(camera.transform(out, Ri, ti), P, atol=1e-12)


def test_rotation_check():
    with pytest.raises(ValueError, match="not a rotation matrix"):
        camera.transform([1.0, 2.0, 3.0], 2 * R_A2, [0, 0, 0])
    with pytest.raises(ValueError, match="reflection"):
        camera.as_rotation(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match=r"t_m must have shape \(3\)"):
        camera.transform([1.0, 2.0, 3.0], R_A2, [0, 0])
