"""course_lib.rotations: ZYX attitude C_b^n = R_z(yaw) R_y(pitch) R_x(roll) against scipy and GTSAM,
Euler rates (the slide's matrix) against finite differences, quaternions."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from course_lib import ins, rotations


def _random_att(seed, n=200):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-math.pi, math.pi, n), rng.uniform(-1.55, 1.55, n), rng.uniform(-math.pi, math.pi, n)]


def test_R_from_rpy_is_scipy_ZYX_both_directions():
    att = _random_att(1)
    R = rotations.R_from_rpy(att)
    ref = Rotation.from_euler("ZYX", att[:, ::-1]).as_matrix()        # scipy: [yaw, pitch, roll]
    assert np.abs(R - ref).max() < 1e-12
    assert np.abs(rotations.rpy_from_R(ref) - att).max() < 1e-12
    back = Rotation.from_matrix(R).as_euler("ZYX")[:, ::-1]
    assert np.abs(back - att).max() < 1e-12


def test_R_from_rpy_is_gtsam_Rot3_Ypr_both_directions():
    gtsam = pytest.importorskip("gtsam")
    for roll, pitch, yaw in _random_att(2, 50):
        ref = gtsam.Rot3.Ypr(yaw, pitch, roll)
        assert np.abs(rotations.R_from_rpy([roll, pitch, yaw]) - ref.matrix()).max() < 1e-12
        r, p, y = rotations.rpy_from_R(ref.matrix())
        assert max(abs(r - ref.roll()), abs(p - ref.pitch()), abs(y - ref.yaw())) < 1e-12
        assert abs(r - roll) + abs(p - pitch) + abs(y - yaw) < 1e-12


def test_body_x_is_the_nose_yaw_then_pitch():
    """Yaw 90 deg (nose North in ENU), pitch 10 deg: the nose goes up, not sideways."""
    x_body = rotations.R_from_rpy(np.radians([0.0, -10.0, 90.0]))[:, 0]
    assert np.allclose(x_body, [0.0, math.cos(math.radians(10)), math.sin(math.radians(10))], atol=1e-15)
    # roll does not move the nose
    assert np.allclose(rotations.R_from_rpy(np.radians([30.0, 0.0, 90.0]))[:, 0], [0, 1, 0], atol=1e-15)


def test_quaternions_against_scipy():
    for a in _random_att(3, 30):
        q = rotations.quat_from_rpy(a)
        q_ref = np.roll(Rotation.from_euler("ZYX", a[::-1]).as_quat(), 1)   # scipy is scalar last
        assert min(np.abs(q - q_ref).max(), np.abs(q + q_ref).max()) < 1e-14
        assert np.abs(rotations.quat_to_R(q) - rotations.R_from_rpy(a)).max() < 1e-14
        assert np.abs(rotations.quat_from_R(rotations.R_from_rpy(a)) - q).max() < 1e-12
        assert np.abs(rotations.rpy_from_quat(q) - a).max() < 1e-12
    rv = np.array([0.3, -0.2, 0.5])
    assert np.abs(rotations.quat_to_R(rotations.quat_from_rotvec(rv)) - Rotation.from_rotvec(rv).as_matrix()).max() < 1e-14
    p, q = rotations.quat_from_rotvec([0.1, 0.2, -0.3]), rotations.quat_from_rotvec([-0.4, 0.0, 0.2])
    assert np.abs(rotations.quat_to_R(rotations.quat_multiply(p, q))
                  - rotations.quat_to_R(p) @ rotations.quat_to_R(q)).max() < 1e-14


def test_euler_rates_are_the_slide_matrix_and_match_finite_differences():
    """w_body = vee(R^T dR/dt) must equal the body rate fed to euler_rates (central differences)."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        att = rng.uniform(-1.2, 1.2, 3)
        w = rng.normal(0, 1, 3)
        rates = rotations.euler_rates(att, w)
        ph, th = att[0], att[1]
        slide = np.array([[1, math.sin(ph) * math.tan(th), math.cos(ph) * math.tan(th)],
                          [0, math.cos(ph), -math.sin(ph)],
                          [0, math.sin(ph) / math.cos(th), math.cos(ph) / math.cos(th)]])
        assert np.abs(rates - slide @ w).max() < 1e-14
        h = 1e-6
        Rdot = (rotations.R_from_rpy(att + h * rates) - rotations.R_from_rpy(att - h * rates)) / (2 * h)
        W = rotations.R_from_rpy(att).T @ Rdot
        assert np.abs(np.array([W[2, 1], W[0, 2], W[1, 0]]) - w).max() < 1e-8


def test_euler_rates_gimbal_lock_raises():
    with pytest.raises(rotations.GimbalLockError, match="pitch 90"):
        rotations.euler_rates([0.1, math.pi / 2, 0.2], [0.0, 0.1, 0.0])


def test_ins_reexports_the_rotations():
    assert ins.R_from_rpy is rotations.R_from_rpy and ins.GimbalLockError is rotations.GimbalLockError


@pytest.mark.parametrize("call,words", [
    (lambda: rotations.quat_to_R([0.0, 0.0, 0.0, 0.0]), "zero quaternion"),
    (lambda: rotations.quat_multiply([1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]), "shape (4,) or (M, 4)"),
    (lambda: rotations.rpy_from_quat([[1.0, 0.0], [0.0, 1.0]]), "quaternion [w, x, y, z]"),
    (lambda: rotations.quat_from_rotvec([0.1, 0.2]), "rotvec [rad] must have shape (3)"),
    (lambda: rotations.quat_from_rpy([0.1, 0.2]), "att_rpy_rad [roll, pitch, yaw] must have shape (3)"),
    (lambda: rotations.euler_rates([0.1, 0.2, 0.3], [1.0, 2.0]), "omega_body_radps must have shape (3)"),
    (lambda: rotations.euler_rate_matrix([0.1]), "att_rpy_rad"),
    (lambda: rotations.skew([1.0, 2.0]), "v must have shape (3)"),
    (lambda: rotations.skew([1.0, np.nan, 2.0]), "v contains NaN"),
    (lambda: rotations.rot_x(float("nan")), "finite angle"),
    (lambda: rotations.rot_z([0.1, 0.2]), "one angle in radians"),
    (lambda: rotations.rpy_from_R(np.eye(2)), "R must have shape (3, 3)"),
])
def test_bad_input_names_the_quantity_and_what_was_expected(call, words):
    """A zero quaternion used to give NaN with a warning, a short vector 'not enough values to unpack'."""
    with pytest.raises((ValueError, TypeError), match=re.escape(words)):
        call()


def test_valid_input_still_gives_the_same_numbers():
    q = rotations.quat_from_rpy([0.1, -0.2, 0.3])
    assert np.array_equal(rotations.quat_to_R(q), rotations.quat_to_R(np.array(q)))
    np.testing.assert_allclose(rotations.rpy_from_quat(q), [0.1, -0.2, 0.3], atol=1e-14)
    np.testing.assert_allclose(rotations.skew([1, 2, 3]) @ [4, 5, 6], np.cross([1, 2, 3], [4, 5, 6]), atol=0)
