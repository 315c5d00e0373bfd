"""The local-level error-state model (course_lib.ins_error_model) against central differences of the
kit's local-level mechanization (course_lib.ins.local_level_step) on the rotating Earth."""
import math

import numpy as np
import pytest
from scipy.linalg import expm

from course_lib import gnss_ins, ins
from course_lib.ins_error_model import ERROR_TERMS, error_state_matrix_earth
from course_lib.rotations import R_from_rpy, quat_from_R, quat_to_R, so3_exp, so3_log

LAT = math.radians(22.3)
STEPS = {"dp": 1.0, "dv": 0.05, "psi": 1e-3, "db_a": 1e-3, "db_g": 1e-5}


def _run(s, f_b, w_b, dx, T, dt=0.01):
    """Mechanize from s perturbed by the error state dx, the IMU readings corrected by the bias
    errors (estimate = truth + db: the corrected reading is f - db)."""
    RN, RE = ins.radii_of_curvature(s.lat_rad)
    lat = s.lat_rad + dx[1] / (RN + s.h_m)
    lon = s.lon_rad + dx[0] / ((RE + s.h_m) * math.cos(s.lat_rad))
    C = so3_exp(dx[6:9]) @ quat_to_R(np.array(s.quat))
    st = ins.LocalLevelState(lat, lon, s.h_m + dx[2], tuple(np.array(s.vel_mps) + dx[3:6]), tuple(quat_from_R(C)))
    for _ in range(int(round(T / dt))):
        st = ins.local_level_step(st, f_b - dx[9:12], w_b - dx[12:15], dt)
    return st


def _error(est, ref):
    RN, RE = ins.radii_of_curvature(ref.lat_rad)
    dp = [(est.lon_rad - ref.lon_rad) * (RE + ref.h_m) * math.cos(ref.lat_rad),
          (est.lat_rad - ref.lat_rad) * (RN + ref.h_m), est.h_m - ref.h_m]
    psi = so3_log(quat_to_R(np.array(est.quat)) @ quat_to_R(np.array(ref.quat)).T)
    return np.r_[dp, np.array(est.vel_mps) - np.array(ref.vel_mps), psi, np.zeros(6)]


def _fd_transition(s, f_b, w_b, T):
    eps = np.repeat([STEPS[k] for k in ("dp", "dv", "psi", "db_a", "db_g")], 3)
    ref = _run(s, f_b, w_b, np.zeros(15), T)
    Phi = np.zeros((15, 15))
    for j in range(15):
        e = np.zeros(15)
        e[j] = eps[j]
        Phi[:, j] = (_error(_run(s, f_b, w_b, e, T), ref) - _error(_run(s, f_b, w_b, -e, T), ref)) / (2 * eps[j])
    Phi[9:, 9:] = np.eye(6)  # bias errors stay constant (random walk)
    return Phi


@pytest.fixture(scope="module")
def moving():
    """A vehicle at 22.3 deg N driving north-east at 14 m/s, level in the local frame (the gyros see
    the Earth and transport rates, the accelerometers gravity and the Coriolis force): F hardly
    changes along the path, so expm(F T) is the model's prediction."""
    R = R_from_rpy([0.02, -0.03, 0.6])
    v = np.array([10.0, 10.0, 0.0])
    RN, RE = ins.radii_of_curvature(LAT)
    w_ie = ins.EARTH_RATE_RADPS * np.array([0.0, math.cos(LAT), math.sin(LAT)])
    w_en = np.array([-v[1] / (RN + 30.0), v[0] / (RE + 30.0), v[0] * math.tan(LAT) / (RE + 30.0)])
    s = ins.LocalLevelState(LAT, math.radians(114.2), 30.0, tuple(v), tuple(quat_from_R(R)))
    g = ins.normal_gravity(math.degrees(LAT), 30.0)
    f_b = R.T @ (np.array([0.0, 0.0, g]) + np.cross(2 * w_ie + w_en, v))
    w_b = R.T @ (w_ie + w_en)
    return s, R, f_b, w_b


def test_transition_matches_finite_differences_of_the_mechanization(moving):
    """Over T = 20 s: expm(F T) against central differences of the round-Earth mechanization, column by
    column in the scale of each state's perturbation. The Earth-rate, transport-rate, Coriolis and
    gravity terms bring the error below the flat-Earth model's by more than ten times (what they are
    for); what remains is below 1e-3 of each column's change."""
    s, R, f_b, w_b = moving
    T = 20.0
    Phi = _fd_transition(s, f_b, w_b, T)
    scale = np.repeat([STEPS[k] for k in ("dp", "dv", "psi", "db_a", "db_g")], 3)
    Fe = error_state_matrix_earth(s.lat_rad, s.h_m, s.vel_mps, R, f_b)
    Ff = gnss_ins.error_state_matrix(R, R @ f_b)

    def err(F):  # in units of each output's perturbation size: how far the prediction is off
        D = (expm(F * T) - Phi)[:9] * scale[None, :] / scale[:9, None]
        return np.abs(D).max(axis=1)

    e_earth, e_flat = err(Fe), err(Ff)
    ref = np.abs((Phi - np.eye(15))[:9] * scale[None, :] / scale[:9, None]).max(axis=1)
    assert np.all(e_earth <= 1e-3 * ref), (e_earth, ref)
    assert e_flat.max() > 10 * e_earth.max()


def test_static_heading_error_grows_as_the_mechanization_says():
    """The reviewer's case: static INS, 0.1 rad heading error. The Earth rate, resolved through the
    wrong heading, drives a velocity error of about 0.12 m/s in 60 s; the flat-Earth model predicts
    none. In the linear regime (0.01 rad) the model's velocity error after 60 s agrees with the
    mechanization's to 1 %; at 0.1 rad the mechanization adds a second-order east error of about
    5 % (1 - cos psi tilts the platform), which no linear model has."""
    R = R_from_rpy([0.0, 0.0, 0.3])
    g = ins.normal_gravity(math.degrees(LAT), 0.0)
    w_ie = ins.EARTH_RATE_RADPS * np.array([0.0, math.cos(LAT), math.sin(LAT)])
    s = ins.LocalLevelState(LAT, 2.0, 0.0, (0.0, 0.0, 0.0), tuple(quat_from_R(R)))
    f_b, w_b = R.T @ np.array([0.0, 0.0, g]), R.T @ w_ie
    T = 60.0
    ref = _run(s, f_b, w_b, np.zeros(15), T, dt=0.05)
    Fe = error_state_matrix_earth(LAT, 0.0, (0, 0, 0), R, f_b)
    Ff = gnss_ins.error_state_matrix(R, R @ f_b)
    for psi, tol in ((0.1, 0.06), (0.01, 0.01)):
        dx0 = np.zeros(15)
        dx0[8] = psi
        true = _error(_run(s, f_b, w_b, dx0, T, dt=0.05), ref)
        dv_true = np.linalg.norm(true[3:5])
        assert 0.8 < dv_true / (1.2 * psi) < 1.2  # about 0.12 m/s per 0.1 rad
        model = expm(Fe * T) @ dx0
        assert np.linalg.norm(model[3:5] - true[3:5]) < tol * dv_true
        assert np.linalg.norm((expm(Ff * T) @ dx0)[3:5]) < 1e-12


def test_flat_limit_and_gauss_markov_and_bad_input():
    R = R_from_rpy([0.1, 0.2, 0.3])
    f_b = np.array([0.3, 0.1, 9.8])
    flat = error_state_matrix_earth(LAT, 0.0, (0, 0, 0), R, f_b, terms=())
    np.testing.assert_array_equal(flat, gnss_ins.error_state_matrix(R, R @ f_b))
    F = error_state_matrix_earth(LAT, 0.0, (1, 2, 0), R, f_b, tau_accel_s=300.0, tau_gyro_s=600.0)
    np.testing.assert_allclose(np.diag(F)[9:], [-1 / 300] * 3 + [-1 / 600] * 3)
    with pytest.raises(ValueError, match="tau_gyro_s"):
        error_state_matrix_earth(LAT, 0.0, (0, 0, 0), R, f_b, tau_gyro_s=0.0)
    with pytest.raises(ValueError, match="unknown error-model terms"):
        error_state_matrix_earth(LAT, 0.0, (0, 0, 0), R, f_b, terms=("earth rate",))
    with pytest.raises(ValueError, match="vel_enu_mps"):
        error_state_matrix_earth(LAT, 0.0, (0, 0), R, f_b)
    assert set(ERROR_TERMS) == {"earth_rate", "transport_rate", "coriolis", "gravity"}
