"""IMU preintegration (course_lib.preintegration) against GTSAM's PreintegratedImuMeasurements and
PreintegratedCombinedMeasurements on the same samples, finite differences and a Monte Carlo."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from course_lib import preintegration as pre
from course_lib.rotations import R_from_rpy, so3_exp, so3_log, so3_right_jacobian, so3_right_jacobian_inv

gtsam = pytest.importorskip("gtsam")

K, DT = 150, 0.01
BA, BG = np.array([0.05, -0.02, 0.03]), np.array([0.002, -0.001, 0.003])
OMEGA_EARTH = 7.292115e-5 * np.array([0.0, np.cos(0.39), np.sin(0.39)])  # ENU at latitude 22.3 deg


def _samples(seed=1, K=K):
    rng = np.random.default_rng(seed)
    f = np.array([0.5, -0.3, 9.7]) + rng.normal(0.0, 0.5, (K, 3))
    w = np.array([0.1, -0.2, 0.4]) + rng.normal(0.0, 0.3, (K, 3))
    return f, w


def _params(omega=OMEGA_EARTH):
    return pre.PreintegrationParams.from_densities(
        sigma_accel_mps2_rthz=0.01, sigma_gyro_radps_rthz=1.75e-4, sigma_integration_m=0.01,
        sigma_accel_bias_rw=1.67e-4, sigma_gyro_bias_rw=2.91e-6, g_mps2=9.8, omega_coriolis_n_radps=omega)


def _gtsam_params(P, combined=False):
    gp = (gtsam.PreintegrationCombinedParams if combined else gtsam.PreintegrationParams).MakeSharedU(9.8)
    gp.setAccelerometerCovariance(P.accel_cov)
    gp.setGyroscopeCovariance(P.gyro_cov)
    gp.setIntegrationCovariance(P.integration_cov)
    gp.setOmegaCoriolis(P.omega_coriolis_n_radps)
    if combined:
        gp.setBiasAccCovariance(P.accel_bias_rw_cov)
        gp.setBiasOmegaCovariance(P.gyro_bias_rw_cov)
    return gp


def _ours(P, f, w, ba=BA, bg=BG, **kw):
    return pre.Preintegrated(P, ba, bg, **kw).integrate_many(f, w, DT)


@pytest.mark.parametrize("combined", [False, True])
def test_increments_and_covariance_equal_gtsam(combined):
    """Two implementations of one recursion (GTSAM's tangent form): equal to rounding, asserted at 1e-9."""
    f, w = _samples()
    P = _params()
    G = (gtsam.PreintegratedCombinedMeasurements if combined else gtsam.PreintegratedImuMeasurements)(
        _gtsam_params(P, combined), gtsam.imuBias.ConstantBias(BA, BG))
    for k in range(K):
        G.integrateMeasurement(f[k], w[k], DT)
    m = _ours(P, f, w, combined=combined)
    assert m.dt_s == pytest.approx(G.deltaTij(), abs=1e-12)
    np.testing.assert_allclose(m.delta_R, G.deltaRij().matrix(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(m.delta_p_m, G.deltaPij(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(m.delta_v_mps, G.deltaVij(), rtol=0, atol=1e-9)
    if not combined:
        np.testing.assert_allclose(np.r_[m.theta, m.delta_p_m, m.delta_v_mps], G.preintegrated(), atol=1e-9)
    S = G.preintMeasCov()
    assert S.shape == m.Sigma.shape == ((15, 15) if combined else (9, 9))
    np.testing.assert_allclose(m.Sigma, S, rtol=1e-9, atol=1e-9 * np.abs(S).max())


@pytest.mark.parametrize("omega", [np.zeros(3), OMEGA_EARTH, 1e3 * OMEGA_EARTH])
def test_prediction_with_bias_change_and_earth_rate_equals_gtsam(omega):
    """predict: first-order bias correction, gravity and the rotating frame as GTSAM's predict."""
    f, w = _samples(2)
    P = _params(omega)
    G = gtsam.PreintegratedImuMeasurements(_gtsam_params(P), gtsam.imuBias.ConstantBias(BA, BG))
    for k in range(K):
        G.integrateMeasurement(f[k], w[k], DT)
    m = _ours(P, f, w)
    R_i = R_from_rpy([-0.05, 0.1, 0.3])
    p_i, v_i = np.array([100.0, -50.0, 3.0]), np.array([4.0, 5.0, 0.5])
    ba2, bg2 = BA + [0.01, -0.02, 0.005], BG + [1e-3, 2e-3, -1e-3]
    st = G.predict(gtsam.NavState(gtsam.Rot3(R_i), p_i, v_i), gtsam.imuBias.ConstantBias(ba2, bg2))
    R_j, p_j, v_j = m.predict(R_i, p_i, v_i, ba2, bg2)
    np.testing.assert_allclose(R_j, st.attitude().matrix(), atol=1e-9)
    np.testing.assert_allclose(p_j, st.position(), atol=1e-9)
    np.testing.assert_allclose(v_j, st.velocity(), atol=1e-9)


def _increment_error(m, m0):
    """[Log(Delta R0^T Delta R), Delta p - Delta p0, Delta v - Delta v0]: the error the covariance describes."""
    return np.r_[so3_log(m0.delta_R.T @ m.delta_R), m.delta_p_m - m0.delta_p_m, m.delta_v_mps - m0.delta_v_mps]


@pytest.mark.parametrize("form", pre.FORMS)
def test_bias_jacobians_match_finite_differences(form):
    """d Delta / d b against central differences of re-integrating with a shifted bias (step 1e-6:
    truncation ~ step^2 |d2 Delta / db2| and rounding ~ eps / step both below the 1e-6 tolerance)."""
    f, w = _samples(3, K=100)
    P = _params()
    m0 = _ours(P, f, w, form=form)
    h = 1e-6
    for which, H in (("accel", m0.H_bias_accel), ("gyro", m0.H_bias_gyro)):
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            kw = dict(ba=BA + e, bg=BG) if which == "accel" else dict(ba=BA, bg=BG + e)
            kw2 = dict(ba=BA - e, bg=BG) if which == "accel" else dict(ba=BA, bg=BG - e)
            plus, minus = _ours(P, f, w, form=form, **kw), _ours(P, f, w, form=form, **kw2)
            if form == "tangent":  # the tangent form is linear in its own coordinates
                col = (np.r_[plus.theta, plus.delta_p_m, plus.delta_v_mps]
                       - np.r_[minus.theta, minus.delta_p_m, minus.delta_v_mps]) / (2 * h)
            else:  # Forster's: the rotation Jacobian is a right perturbation of Delta R
                col = (_increment_error(plus, m0) - _increment_error(minus, m0)) / (2 * h)
            np.testing.assert_allclose(H[:, j], col, rtol=1e-5, atol=1e-6 * np.abs(H).max(),
                                       err_msg=f"{form}: d Delta / d b_{which}[{j}]")


def test_bias_corrected_increment_is_first_order_accurate():
    """Correcting for a bias change is exact to first order: the error of the correction shrinks as
    the square of the change (halving the change quarters the error)."""
    f, w = _samples(4, K=100)
    P = _params()
    m0 = _ours(P, f, w)
    errs = []
    for s in (1.0, 0.5):
        dba, dbg = s * np.array([0.02, -0.01, 0.03]), s * np.array([0.01, 0.02, -0.01])
        exact = _ours(P, f, w, ba=BA + dba, bg=BG + dbg)
        xi = m0.bias_corrected_tangent(BA + dba, BG + dbg)
        errs.append(np.abs(xi - np.r_[exact.theta, exact.delta_p_m, exact.delta_v_mps]).max())
    assert errs[0] > 0
    assert 3.0 < errs[0] / errs[1] < 5.0


@pytest.mark.parametrize("form", pre.FORMS)
def test_covariance_matches_monte_carlo_of_the_imu_model(form):
    """Sigma against the sample covariance of N seeded runs of the IMU model (white noise of density
    Q, i.e. variance Q / dt per sample). Whitened by Sigma, the sample covariance is I with element
    standard deviation <= sqrt(2 / N) (Wishart): asserted within 5 of those."""
    K_mc, N = 60, 3000
    f, w = _samples(5, K=K_mc)
    P = pre.PreintegrationParams(accel_cov=0.05 ** 2, gyro_cov=0.01 ** 2)
    m0 = pre.Preintegrated(P, form=form).integrate_many(f, w, DT)
    rng = np.random.default_rng(7)
    na = rng.normal(0.0, np.sqrt(0.05 ** 2 / DT), (K_mc, N, 3))
    ng = rng.normal(0.0, np.sqrt(0.01 ** 2 / DT), (K_mc, N, 3))
    R = Rotation.identity(N)
    p, v = np.zeros((N, 3)), np.zeros((N, 3))
    for k in range(K_mc):  # Forster's recursion, vectorised over the runs with scipy's rotations
        a_n = R.apply(f[k] + na[k])
        p += v * DT + 0.5 * a_n * DT ** 2
        v += a_n * DT
        R = R * Rotation.from_rotvec((w[k] + ng[k]) * DT)
    # the error each form's Sigma describes: theta coordinates (tangent), a right perturbation (manifold)
    rot_err = R.as_rotvec() - m0.theta if form == "tangent" else (Rotation.from_matrix(m0.delta_R).inv() * R).as_rotvec()
    err = np.hstack([rot_err, p - m0.delta_p_m, v - m0.delta_v_mps])
    C = np.cov(err.T)
    L = np.linalg.cholesky(m0.Sigma)
    Cw = np.linalg.solve(L, np.linalg.solve(L, C).T)
    assert np.abs(Cw - np.eye(9)).max() < 5 * np.sqrt(2.0 / N)


def test_forms_agree_to_first_order_in_dt():
    """Tangent and manifold increments differ by O(dt) per unit time: halving dt halves the gap."""
    f, w = _samples(6, K=100)
    P = _params()
    gaps = []
    for d in (DT, DT / 2):
        ff, ww = np.repeat(f, round(DT / d), axis=0), np.repeat(w, round(DT / d), axis=0)
        a = pre.Preintegrated(P, BA, BG, form="tangent").integrate_many(ff, ww, d)
        b = pre.Preintegrated(P, BA, BG, form="manifold").integrate_many(ff, ww, d)
        gaps.append(np.abs(_increment_error(a, b)).max())
    assert 1.6 < gaps[0] / gaps[1] < 2.4


def test_so3_maps_against_scipy_and_finite_differences():
    rng = np.random.default_rng(0)
    for phi in [rng.normal(size=3), 1e-9 * rng.normal(size=3), np.array([0.0, 0.0, np.pi - 1e-7]), 3 * rng.normal(size=3)]:
        R = Rotation.from_rotvec(phi).as_matrix()
        np.testing.assert_allclose(so3_exp(phi), R, atol=1e-12)
        np.testing.assert_allclose(so3_exp(so3_log(R)), R, atol=1e-9)
        if np.linalg.norm(phi) < 3.0:
            J = so3_right_jacobian(phi)
            np.testing.assert_allclose(so3_right_jacobian_inv(phi) @ J, np.eye(3), atol=1e-10)
            h = 1e-6  # Exp(phi + d) = Exp(phi) Exp(J_r d): central differences of Log(Exp(phi)^T Exp(phi + d))
            Jfd = np.column_stack([(so3_log(R.T @ so3_exp(phi + h * e)) - so3_log(R.T @ so3_exp(phi - h * e))) / (2 * h)
                                   for e in np.eye(3)])
            np.testing.assert_allclose(J, Jfd, atol=1e-8)


def test_bad_input_names_the_quantity():
    P = _params()
    m = pre.Preintegrated(P)
    with pytest.raises(ValueError, match="dt_s"):
        m.integrate([0, 0, 9.8], [0, 0, 0], 0.0)
    with pytest.raises(ValueError, match="form"):
        pre.Preintegrated(P, form="euler")
    with pytest.raises(TypeError, match="PreintegrationParams"):
        pre.Preintegrated({"accel_cov": 1.0})
    with pytest.raises(ValueError, match="accel_cov"):
        pre.PreintegrationParams(accel_cov=-1.0, gyro_cov=1.0)
    with pytest.raises(ValueError, match="omega_body_radps"):
        m.integrate_many(np.zeros((4, 3)), np.zeros((3, 3)), 0.01)


def test_so3_maps_on_stacks_equal_the_single_vector_path():
    phis = np.random.default_rng(3).normal(size=(6, 3)) * np.array([[1.0], [1e-6], [2.0], [0.1], [3.0], [1e-10]])
    for fn in (so3_exp, so3_right_jacobian, so3_right_jacobian_inv):
        np.testing.assert_allclose(fn(phis), np.stack([fn(p) for p in phis]), atol=1e-14)
    np.testing.assert_allclose(so3_log(so3_exp(phis)), np.stack([so3_log(so3_exp(p)) for p in phis]), atol=1e-14)


def test_tangent_terms_on_stacks_equal_the_single_sample_path():
    rng = np.random.default_rng(0)
    th = rng.normal(size=(5, 3)) * np.array([[1.0], [1e-3], [0.3], [1e-7], [2.0]])
    w = rng.normal(size=(5, 3))
    stacked = pre.tangent_terms(th, w)
    for k in range(5):
        for a, b in zip(stacked, pre.tangent_terms(th[k], w[k])):
            np.testing.assert_allclose(a[k], b, rtol=1e-12, atol=1e-14)
