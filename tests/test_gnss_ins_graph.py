"""The GNSS/INS factor graph (course_lib.gnss_ins_graph) against GTSAM's CombinedImuFactor and
LevenbergMarquardtOptimizer on the same factors, finite differences, and the KITTI files of the
gtsam wheel (course_lib.datasets.kitti)."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from course_lib import optim
from course_lib import gnss_ins_graph as gig
from course_lib import preintegration as pre
from course_lib.datasets import kitti
from course_lib.rotations import R_from_rpy

gtsam = pytest.importorskip("gtsam")
from gtsam.symbol_shorthand import B, V, X  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_gnss_ins", ROOT / "benchmarks" / "gnss_ins.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _params():
    return pre.PreintegrationParams.from_densities(sigma_accel_mps2_rthz=0.01, sigma_gyro_radps_rthz=1.75e-4,
                                                   sigma_accel_bias_rw=1.67e-4, sigma_gyro_bias_rw=2.91e-6, g_mps2=9.8)


def _two_states(seed=0):
    rng = np.random.default_rng(seed)
    K, dt = 100, 0.01
    f = np.array([0.5, -0.3, 9.7]) + rng.normal(0, 0.5, (K, 3))
    w = np.array([0.1, -0.2, 0.4]) + rng.normal(0, 0.3, (K, 3))
    bh = np.r_[0.01, 0.02, -0.01, 1e-3, 2e-3, 0.0]
    P = _params()
    m = pre.Preintegrated(P, bh[:3], bh[3:], combined=True).integrate_many(f, w, dt)
    G = gtsam.PreintegratedCombinedMeasurements(_bench().gtsam_params(P), gtsam.imuBias.ConstantBias(bh[:3], bh[3:]))
    for k in range(K):
        G.integrateMeasurement(f[k], w[k], dt)
    R_ref = np.stack([R_from_rpy([0.1, 0.05, 0.3]), R_from_rpy([0.12, 0.0, 0.7])])
    x = np.zeros((2, 15))
    x[0, :6], x[1, :6] = [1, 2, 3, 5, 4, 0.3], [6, 7, 3, 5.5, 4.5, 0.2]
    x[:, 6:9] = rng.normal(0, 0.1, (2, 3))
    x[0, 9:15] = bh + rng.normal(0, [0.02] * 3 + [1e-3] * 3)
    x[1, 9:15] = x[0, 9:15] + 1e-3
    return m, G, R_ref, x


def test_imu_factor_equals_gtsam_combined_imu_factor():
    """Residual (unwhitened) and cost of one IMU factor against GTSAM 4.3's CombinedImuFactor at a
    state far from the measurement (0.35 rad of rotation residual): two implementations of one
    formula, asserted to 1e-9."""
    m, G, R_ref, x = _two_states()
    np.testing.assert_allclose(m.residual_covariance(), G.residualCovariance(), rtol=0, atol=1e-9 * np.abs(m.Sigma).max())
    cols = np.repeat(np.arange(30)[None], 15, axis=0)
    r, _ = gig.eval_imu(x.ravel(), cols, gig._imu_data([m], R_ref, m.params.gravity_n_mps2))
    fac = gtsam.CombinedImuFactor(X(0), V(0), X(1), V(1), B(0), B(1), G)
    vals = gtsam.Values()
    R = gig.attitudes(x, R_ref)
    for k in range(2):
        vals.insert(X(k), gtsam.Pose3(gtsam.Rot3(R[k]), x[k, :3]))
        vals.insert(V(k), x[k, 3:6])
        vals.insert(B(k), gtsam.imuBias.ConstantBias(x[k, 9:12], x[k, 12:15]))
    e = fac.unwhitenedError(vals)
    np.testing.assert_allclose(np.linalg.cholesky(m.residual_covariance()) @ r, e, rtol=1e-9, atol=1e-12)
    assert 0.5 * r @ r == pytest.approx(fac.error(vals), rel=1e-9)


def test_imu_factor_jacobian_matches_finite_differences():
    """optim.check_jacobian (central differences, every column, rtol 1e-5) on the 30 columns of one factor."""
    m, _, R_ref, x = _two_states(1)
    cols = np.repeat(np.arange(30)[None], 15, axis=0)
    data = gig._imu_data([m], R_ref, m.params.gravity_n_mps2)
    check = optim.check_jacobian(lambda z: gig.eval_imu(z, cols, data)[0],
                                 lambda z: gig.eval_imu(z, cols, data)[1], x.ravel(), rtol=1e-5)
    assert check is not None


@pytest.fixture(scope="module")
def kitti_slice():
    b = _bench()
    d, params, te, z, edges = b.kitti_problem(30)
    pims = gig.preintegrate_epochs(d.t_imu_s, d.dt_imu_s, d.f_body_mps2, d.omega_body_radps, te, params)
    return b, d, params, te, z, edges, pims


@pytest.mark.parametrize("outage", [False, True])
def test_batch_graph_equals_gtsam_lm_on_kitti(kitti_slice, outage):
    """The first 30 s of the KITTI drive, the same factors on both sides (benchmarks/gnss_ins.py):
    positions agree to 1e-4 m and attitudes to 1e-5 rad (both stop at their own tolerances, far
    below the 0.26 m of a fix); ours reports convergence by the gradient test. With a 10 s outage
    the drift over the held-out fixes is the same on both sides."""
    b, d, params, te, z, edges, pims = kitti_slice
    mask = np.ones(te.size, bool)
    if outage:
        mask[12:22] = False
    x0, R_ref = gig.initial_guess(te, z, mask)
    res, _ = b.ours(pims, z, mask, R_ref, x0)
    assert res.converged, res.message
    pos_g, R_g, _, _ = b.gtsam_batch(b.gtsam_preintegrate(d, params, edges), z, mask, x0, R_ref)
    np.testing.assert_allclose(res.pos_ecef_m, pos_g, atol=1e-4)
    np.testing.assert_allclose(res.R_nb, R_g, atol=1e-5)


def test_window_over_all_epochs_ends_at_the_batch_solution(kitti_slice):
    """A window as long as the drive marginalizes nothing: its newest estimate is the batch
    solution's last state (the same problem solved twice, to the solvers' tolerance)."""
    b, d, params, te, z, edges, pims = kitti_slice
    x0, R_ref = gig.initial_guess(te, z)
    batch, _ = b.ours(pims, z, np.ones(te.size, bool), R_ref, x0)
    win, _ = b.ours(pims[:11], z[:12], np.ones(12, bool), R_ref[:12], x0[:12], window=12, max_iter=30)
    short, _ = b.ours(pims[:11], z[:12], np.ones(12, bool), R_ref[:12], x0[:12])
    assert win.x.shape == (12, 15) and np.isfinite(win.x).all()
    np.testing.assert_allclose(win.pos_ecef_m[-1], short.pos_ecef_m[-1], atol=1e-5)
    assert batch.converged and short.converged


def test_ekf_on_the_same_factors_drifts_more_than_the_smoother_in_an_outage(kitti_slice):
    """Held-out fixes of a 10 s outage: the causal EKF (window 1, one Gauss-Newton step) only
    predicts through it, the batch smoother also uses the fixes after it: the smoother's drift is
    smaller (a property of smoothing, not a tuned figure)."""
    b, d, params, te, z, edges, pims = kitti_slice
    mask = np.ones(te.size, bool)
    mask[12:22] = False
    x0, R_ref = gig.initial_guess(te, z, mask)
    ekf, _ = b.ours(pims, z, mask, R_ref, x0, window=1, max_iter=1)
    batch, _ = b.ours(pims, z, mask, R_ref, x0)
    e_ekf = b.horizontal_errors(ekf.pos_ecef_m, z, ~mask)
    e_batch = b.horizontal_errors(batch.pos_ecef_m, z, ~mask)
    assert e_batch.max() < e_ekf.max()


def test_bad_input_is_refused_with_the_quantity_named(kitti_slice):
    b, d, params, te, z, edges, pims = kitti_slice
    x0, R_ref = gig.initial_guess(te, z)
    earth = pre.PreintegrationParams(accel_cov=1e-4, gyro_cov=1e-8, omega_coriolis_n_radps=[0, 5e-5, 6e-5])
    with pytest.raises(ValueError, match="Earth-rate"):
        gig.build_lc_graph([pre.Preintegrated(earth, combined=True).integrate_many(np.zeros((2, 3)), np.zeros((2, 3)), 0.01)],
                           R_ref[:2], z[:2], 1.0)
    G = gig.build_lc_graph(pims, R_ref, z, 0.3, prior_sigmas=b.PRIOR_SIGMAS)
    with pytest.raises(ValueError, match="window"):
        gig.sliding_window_lc(G, pims, x0[0], R_ref, 0)
    with pytest.raises(ValueError, match="t_epoch_s"):
        gig.preintegrate_epochs(d.t_imu_s, d.dt_imu_s, d.f_body_mps2, d.omega_body_radps, te[::-1], params)
    with pytest.raises(ValueError, match="R_ref"):
        gig.build_lc_graph(pims, R_ref[:-1], z, 0.3)


def test_kitti_files_are_verified_against_their_hashes(monkeypatch):
    path = kitti.kitti_file("KittiGps_converted.txt")
    assert path.name == "KittiGps_converted.txt" and path.parent.name == "Data"
    monkeypatch.setitem(kitti.KITTI_FILES, "KittiGps_converted.txt", ("0" * 64, 1))
    with pytest.raises(kitti.DataIntegrityError, match="SHA-256"):
        kitti.kitti_file("KittiGps_converted.txt")
    with pytest.raises(kitti.DataNotFoundError, match="not one of"):
        kitti.kitti_file("KittiOdometry.txt")
