"""course_lib.kalman against independent references.

- filterpy.kalman.KalmanFilter / ExtendedKalmanFilter: the same recursion written independently;
  both use the Joseph form, so state and covariance must agree to rounding (1e-9 relative).
- RTS smoother against the batch least-squares (MAP) solution of the same linear-Gaussian problem,
  solved with numpy.linalg.lstsq on the whitened stacked system: the smoother is exact, so the
  agreement is to rounding (1e-8 on states whose scale is ~1-10).
- Process-noise matrices against Van Loan's matrix-exponential discretisation (scipy.linalg.expm).
- Properties: a KF with huge R is pure prediction; gating equals an update without the gated rows.
"""
from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter as FpEKF
from filterpy.kalman import KalmanFilter as FpKF
from filterpy.kalman import rts_smoother as fp_rts
from scipy.linalg import expm

from course_lib import kalman

TOL = 1e-9  # two implementations of the same recursion in double precision


def random_spd(rng, n, scale=1.0):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T / n + 0.5 * np.eye(n))


def random_linear_system(rng, n, m):
    F = np.eye(n) + 0.1 * rng.normal(size=(n, n))
    H = rng.normal(size=(m, n))
    return F, random_spd(rng, n, 0.1), H, random_spd(rng, m, 0.5)


def assert_close(a, b, what):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(1.0, float(np.abs(b).max()))
    np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL * scale, err_msg=what)


# ---- linear KF vs filterpy ----------------------------------------------------------------------

@pytest.mark.parametrize("seed,n,m", [(0, 2, 1), (1, 4, 2), (2, 6, 3), (3, 5, 7)])
def test_kf_matches_filterpy_every_step(seed, n, m):
    rng = np.random.default_rng(seed)
    F, Q, H, R = random_linear_system(rng, n, m)
    x0, P0 = rng.normal(size=n), random_spd(rng, n)
    ours = kalman.KalmanFilter(x0, P0, F=F, Q=Q, H=H, R=R)
    ref = FpKF(dim_x=n, dim_z=m)
    ref.x, ref.P, ref.F, ref.Q, ref.H, ref.R = x0.reshape(n, 1).copy(), P0.copy(), F, Q, H, R
    x_true = x0.copy()
    for k in range(40):
        x_true = F @ x_true + rng.multivariate_normal(np.zeros(n), Q)
        z = H @ x_true + rng.multivariate_normal(np.zeros(m), R)
        ours.predict()
        ref.predict()
        assert_close(ours.x, ref.x.ravel(), f"x after predict {k}")
        assert_close(ours.P, ref.P, f"P after predict {k}")
        ours.update(z)
        ref.update(z.reshape(m, 1))
        assert_close(ours.x, ref.x.ravel(), f"x after update {k}")
        assert_close(ours.P, ref.P, f"P after update {k}")
        assert_close(ours.K, ref.K, f"K at {k}")
        assert_close(ours.y, ref.y.ravel(), f"y at {k}")
        assert_close(ours.S, ref.S, f"S at {k}")


def test_kf_control_input_matches_filterpy():
    rng = np.random.default_rng(7)
    n, m = 3, 2
    F, Q, H, R = random_linear_system(rng, n, m)
    B = rng.normal(size=(n, 1))
    ours = kalman.KalmanFilter(np.zeros(n), np.eye(n), F=F, Q=Q, H=H, R=R, B=B)
    ref = FpKF(dim_x=n, dim_z=m, dim_u=1)
    ref.x, ref.P, ref.F, ref.Q, ref.H, ref.R, ref.B = np.zeros((n, 1)), np.eye(n), F, Q, H, R, B
    for k in range(10):
        u = np.array([np.sin(k)])
        ours.predict(u=u)
        ref.predict(u=u.reshape(1, 1))
        z = rng.normal(size=m)
        ours.update(z)
        ref.update(z.reshape(m, 1))
        assert_close(ours.x, ref.x.ravel(), f"x at {k}")
        assert_close(ours.P, ref.P, f"P at {k}")


# ---- EKF vs filterpy on a nonlinear system ------------------------------------------------------

def turn_f(x, dt=0.5):
    """Planar body [px, py, speed, heading, turn rate] moving on a circle (coordinated turn)."""
    px, py, s, th, w = x
    return np.array([px + s * np.cos(th) * dt, py + s * np.sin(th) * dt, s, th + w * dt, w])


def turn_F(x, dt=0.5):
    px, py, s, th, w = x
    F = np.eye(5)
    F[0, 2], F[0, 3] = np.cos(th) * dt, -s * np.sin(th) * dt
    F[1, 2], F[1, 3] = np.sin(th) * dt, s * np.cos(th) * dt
    F[3, 4] = dt
    return F


LANDMARKS = np.array([[10.0, 0.0], [0.0, 15.0], [-8.0, -6.0]])


def range_h(x):
    d = x[:2] - LANDMARKS
    return np.sqrt((d**2).sum(axis=1))


def range_H(x):
    d = x[:2] - LANDMARKS
    r = np.sqrt((d**2).sum(axis=1))
    H = np.zeros((len(LANDMARKS), 5))
    H[:, :2] = d / r[:, None]
    return H


class _FpTurnEKF(FpEKF):
    def predict_x(self, u=0):  # filterpy's documented way to give a nonlinear f
        self.x = turn_f(self.x.ravel()).reshape(-1, 1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ekf_matches_filterpy_every_step(seed):
    rng = np.random.default_rng(seed)
    Q = np.diag([1e-3, 1e-3, 1e-2, 1e-3, 1e-3])
    R = np.diag([0.04, 0.09, 0.01])
    x_true = np.array([1.0, 2.0, 2.0, 0.3, 0.2])
    x0 = x_true + rng.normal(scale=[0.5, 0.5, 0.3, 0.1, 0.05])
    P0 = np.diag([0.5, 0.5, 0.3, 0.1, 0.05]) ** 2
    ours = kalman.ExtendedKalmanFilter(x0, P0, Q=Q, R=R)
    ref = _FpTurnEKF(dim_x=5, dim_z=3)
    ref.x, ref.P, ref.Q, ref.R = x0.reshape(5, 1).copy(), P0.copy(), Q, R
    for k in range(50):
        x_true = turn_f(x_true) + rng.multivariate_normal(np.zeros(5), Q)
        z = range_h(x_true) + rng.multivariate_normal(np.zeros(3), R)
        ref.F = turn_F(ref.x.ravel())      # Jacobian at the posterior, before predict_x moves x
        ours.predict(f=turn_f, F=turn_F)
        ref.predict()
        assert_close(ours.x, ref.x.ravel(), f"x after predict {k}")
        assert_close(ours.P, ref.P, f"P after predict {k}")
        ours.update(z, h=range_h, H=range_H)
        ref.update(z.reshape(3, 1), lambda x: range_H(x.ravel()), lambda x: range_h(x.ravel()).reshape(3, 1))
        assert_close(ours.x, ref.x.ravel(), f"x after update {k}")
        assert_close(ours.P, ref.P, f"P after update {k}")
        assert_close(ours.y, ref.y.ravel(), f"y at {k}")


def test_ekf_model_returning_its_jacobian_is_the_same_update():
    rng = np.random.default_rng(4)
    x0, P0 = np.array([1.0, 2.0, 2.0, 0.3, 0.2]), np.eye(5) * 0.1
    z = range_h(x0) + rng.normal(scale=0.1, size=3)
    a = kalman.ExtendedKalmanFilter(x0, P0, R=np.eye(3) * 0.01)
    b = kalman.ExtendedKalmanFilter(x0, P0, R=np.eye(3) * 0.01)
    a.update(z, h=range_h, H=range_H)
    b.update(z, h=lambda x: (range_h(x), range_H(x)))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)


# ---- properties ---------------------------------------------------------------------------------

def test_huge_R_is_pure_prediction():
    rng = np.random.default_rng(5)
    n, m = 4, 2
    F, Q, H, _ = random_linear_system(rng, n, m)
    x0, P0 = rng.normal(size=n), random_spd(rng, n)
    kf = kalman.KalmanFilter(x0, P0, F=F, Q=Q, H=H, R=np.eye(m) * 1e14)
    x, P = x0.copy(), P0.copy()
    for _ in range(20):
        kf.predict()
        kf.update(H @ x + rng.normal(scale=10.0, size=m))
        x, P = F @ x, F @ P @ F.T + Q
    # K ~ P H^T / 1e14 and |y| ~ 10: the update moves x by ~1e-13 relative, P by ~1e-14
    np.testing.assert_allclose(kf.x, x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(kf.P, P, rtol=1e-9, atol=1e-9)


def test_gate_rejects_outlier_like_update_without_it():
    rng = np.random.default_rng(6)
    n, m = 4, 3
    F, Q, H, R = random_linear_system(rng, n, m)
    R = np.diag(np.diag(R))
    x0, P0 = rng.normal(size=n), random_spd(rng, n, 0.1)
    z = H @ x0 + rng.normal(scale=0.1, size=m)
    z[1] += 100.0                                        # gross outlier on component 1
    gated = kalman.KalmanFilter(x0, P0, H=H, R=R)
    gated.update(z, gate=kalman.chi2_gate(0.999))
    assert gated.accepted.tolist() == [True, False, True]
    keep = [0, 2]
    ref = FpKF(dim_x=n, dim_z=2)
    ref.x, ref.P = x0.reshape(n, 1).copy(), P0.copy()
    ref.update(z[keep].reshape(2, 1), R=R[np.ix_(keep, keep)], H=H[keep])
    assert_close(gated.x, ref.x.ravel(), "x after gated update")
    assert_close(gated.P, ref.P, "P after gated update")


def test_inflating_gate_is_an_update_with_scaled_R():
    """gate_mode="inflate" = filterpy's update with R_ii scaled by y_i^2 / (g S_ii) where that is > 1."""
    rng = np.random.default_rng(8)
    n, m = 4, 3
    F, Q, H, R = random_linear_system(rng, n, m)
    x0, P0 = rng.normal(size=n), random_spd(rng, n, 0.1)
    z = H @ x0 + rng.normal(scale=0.1, size=m)
    z[2] -= 30.0
    g = kalman.chi2_gate(0.95)
    kf = kalman.KalmanFilter(x0, P0, H=H, R=R)
    kf.update(z, gate=g, gate_mode="inflate")
    y = z - H @ x0
    S = H @ P0 @ H.T + R
    f = np.maximum(1.0, y**2 / (g * np.diag(S)))
    assert kf.accepted.tolist() == (f == 1.0).tolist() and not kf.accepted[2]
    ref = FpKF(dim_x=n, dim_z=m)
    ref.x, ref.P = x0.reshape(n, 1).copy(), P0.copy()
    ref.update(z.reshape(m, 1), R=R * np.sqrt(np.outer(f, f)), H=H)
    assert_close(kf.x, ref.x.ravel(), "x after inflating gate")
    assert_close(kf.P, ref.P, "P after inflating gate")
    # the flagged measurement still pulls, less than without a gate
    plain = kalman.KalmanFilter(x0, P0, H=H, R=R)
    plain.update(z)
    assert 0 < np.linalg.norm(kf.x - x0) < np.linalg.norm(plain.x - x0)


def test_chi2_gate_value():
    # chi-square quantiles with 1 and 2 dof (tables): 0.999 -> 10.828, 0.95 (2 dof) -> 5.991
    assert kalman.chi2_gate(0.999) == pytest.approx(10.8276, abs=1e-4)
    assert kalman.chi2_gate(0.95, dof=2) == pytest.approx(5.9915, abs=1e-4)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="dof .* whole number >= 1"):
            kalman.chi2_gate(0.95, dof=bad)


# ---- robust and iterated updates ----------------------------------------------------------------

def _scalar_correction(y, loss, P=1.0, R=1.0):
    """Correction x+ - x- of a scalar KF update with innovation y and the given loss."""
    kf = kalman.KalmanFilter([0.0], [[P]], H=[[1.0]], R=[[R]])
    kf.update([y], loss=loss)
    return float(kf.x[0])


def test_huber_update_is_an_update_with_R_scaled_by_u_over_k():
    """Huber: R_i scaled by max(1, |u_i|/k), u_i = y_i / sqrt(S_ii) (filterpy with that R is the reference)."""
    rng = np.random.default_rng(11)
    n, m = 4, 3
    F, Q, H, R = random_linear_system(rng, n, m)
    x0, P0 = rng.normal(size=n), random_spd(rng, n, 0.1)
    z = H @ x0 + rng.normal(scale=0.1, size=m)
    z[0] += 25.0
    kf = kalman.KalmanFilter(x0, P0, H=H, R=R)
    kf.update(z, loss="huber", loss_k=1.345)
    y, S = z - H @ x0, H @ P0 @ H.T + R
    f = np.maximum(1.0, np.abs(y / np.sqrt(np.diag(S))) / 1.345)
    ref = FpKF(dim_x=n, dim_z=m)
    ref.x, ref.P = x0.reshape(n, 1).copy(), P0.copy()
    ref.update(z.reshape(m, 1), R=R * np.sqrt(np.outer(f, f)), H=H)
    assert_close(kf.x, ref.x.ravel(), "x after Huber update")
    assert_close(kf.P, ref.P, "P after Huber update")
    np.testing.assert_allclose(kf.scales, f, rtol=1e-12)


def test_huber_influence_is_bounded_and_cauchy_redescends():
    """Influence function of the scalar update, prior as certain as the measurement (P = R = 1,
    sqrt(S) = sqrt(2)), correction against innovation:
    L2 grows without bound; Huber grows linearly up to k sigma, then tends to a constant (bounded,
    never decreasing); Cauchy and the CauchyLike gate peak near k sigma and fall as 1/u: at 40 sigma
    below a quarter of their peak."""
    from course_lib import robust

    sig = np.sqrt(2.0)
    u = np.linspace(0.0, 40.0, 801)
    l2 = np.array([_scalar_correction(v * sig, None) for v in u])
    hub = np.array([_scalar_correction(v * sig, robust.Huber(1.345)) for v in u])
    np.testing.assert_allclose(l2, 0.5 * u * sig, rtol=1e-12)
    bound = 1.345 * sig                              # P k sqrt(S) / R: the limit of P y / (P + R |u| / k)
    assert np.all(hub <= bound + 1e-12) and np.all(np.diff(hub) >= -1e-12)
    assert hub[-1] > 0.95 * bound                     # 40 sqrt(2) / (1 + 40 / 1.345) = 0.97 bound
    for loss in (robust.Cauchy(2.3849), robust.CauchyLike(1.96)):
        inf = np.array([_scalar_correction(v * sig, loss) for v in u])
        peak = inf.max()
        assert 0.5 < u[np.argmax(inf)] < 8.0, (loss, u[np.argmax(inf)])   # Cauchy: k sqrt(1 + P/R) = 3.4
        assert inf[-1] < 0.25 * peak, (loss, inf[-1], peak)
        assert np.all(np.diff(inf[u > 5]) < 0)        # redescending beyond the peak


def test_iterated_ekf_on_a_linear_model_is_the_ekf_and_on_range_is_gauss_newton():
    """On a linear h the iterated update is the plain one (one relinearization changes nothing).
    On a range measurement it is Gauss-Newton on the update's MAP cost
    (x - x^-)^T P^-1 (x - x^-) + (z - h(x))^T R^-1 (z - h(x)): scipy.optimize.least_squares on the
    whitened stack finds the same x (1e-8)."""
    from scipy.optimize import least_squares

    rng = np.random.default_rng(3)
    H = rng.normal(size=(2, 3))
    a = kalman.ExtendedKalmanFilter(np.zeros(3), np.eye(3), R=np.eye(2))
    b = kalman.ExtendedKalmanFilter(np.zeros(3), np.eye(3), R=np.eye(2))
    z = np.array([1.0, -2.0])
    a.update(z, lambda x: H @ x, H=H)
    b.update(z, lambda x: H @ x, H=H, iterations=10)
    assert_close(b.x, a.x, "linear iterated update")
    assert b.iterations == 2                               # the second pass confirms the first
    beacons = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    x_prior, P = np.array([6.0, 6.0]), np.diag([16.0, 9.0])
    R = np.eye(3) * 0.01
    z = np.linalg.norm(beacons - np.array([2.0, 3.0]), axis=1)

    def h(x):
        d = x - beacons
        r = np.linalg.norm(d, axis=1)
        return r, d / r[:, None]

    ekf = kalman.ExtendedKalmanFilter(x_prior, P, R=R)
    ekf.update(z, h, iterations=50, xtol=1e-12)
    Wp, Wr = np.linalg.inv(np.linalg.cholesky(P)), np.linalg.inv(np.linalg.cholesky(R))
    ref = least_squares(lambda x: np.concatenate([Wp @ (x - x_prior), Wr @ (h(x)[0] - z)]), x_prior,
                        xtol=1e-15, ftol=1e-15, gtol=1e-15)
    np.testing.assert_allclose(ekf.x, ref.x, atol=1e-8)
    plain = kalman.ExtendedKalmanFilter(x_prior, P, R=R)
    plain.update(z, h)
    assert np.linalg.norm(plain.x - ref.x) > 100 * np.linalg.norm(ekf.x - ref.x)


def test_gnss_ekf_takes_the_model_the_factor_graph_takes():
    """gnss_ekf(meas, config) with an fgo.GnssFgoConfig reads the same PSDs, sigmas and loss as the
    graph: the same run as the keywords spelled out."""
    from course_lib import fgo

    meas = synthetic_meas(seed=12, n_epochs=30)
    meas.pr_m[meas.epoch == 15] += np.where(meas.sv[meas.epoch == 15] == "G03", 80.0, 0.0)
    cfg = fgo.GnssFgoConfig(loss="huber", loss_k=1.5, accel_psd_h_m2ps3=0.8, clock_drift_psd_m2ps3=0.3)
    a = kalman.gnss_ekf(meas, cfg)
    b = kalman.gnss_ekf(meas, loss="huber", loss_k=1.5, accel_psd_h_m2ps3=0.8, clock_drift_psd_m2ps3=0.3)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.n_pr_rejected[15] >= 1 and a.status == "converged" and a.converged
    plain = kalman.gnss_ekf(meas, fgo.GnssFgoConfig())                  # loss None: no robustness at all
    assert plain.n_pr_rejected.sum() == 0
    it = kalman.gnss_ekf(meas, cfg, iterations=5)
    assert it.converged and it.iterations.max() <= 5 and it.iterations[1:].min() >= 2


# ---- RTS smoother vs batch least squares ---------------------------------------------------------

def batch_map(x0, P0, F, Q, H, R, zs):
    """MAP of all states x_0..x_{N-1} of the linear-Gaussian problem by one weighted least squares.

    Rows: prior x_0 - x0_mean ~ N(0, P0); process x_{k+1} - F x_k ~ N(0, Q); measurements
    z_k - H x_k ~ N(0, R). Whitened with Cholesky factors and solved with numpy.linalg.lstsq;
    the covariance of the estimate is (J^T J)^-1.
    """
    N, m = zs.shape
    n = x0.shape[0]
    W = lambda C: np.linalg.inv(np.linalg.cholesky(C))   # W^T W = C^-1
    blocks, rhs = [], []

    def row(entries, b, C):
        Jr = np.zeros((b.shape[0], N * n))
        for k, M in entries:
            Jr[:, k * n:(k + 1) * n] = M
        Wc = W(C)
        blocks.append(Wc @ Jr)
        rhs.append(Wc @ b)

    row([(0, np.eye(n))], x0, P0)
    for k in range(N):
        if k > 0:
            row([(k, np.eye(n)), (k - 1, -F)], np.zeros(n), Q)
        row([(k, H)], zs[k], R)
    J, b = np.vstack(blocks), np.concatenate(rhs)
    sol = np.linalg.lstsq(J, b, rcond=None)[0]
    cov = np.linalg.inv(J.T @ J)
    return sol.reshape(N, n), np.array([cov[k * n:(k + 1) * n, k * n:(k + 1) * n] for k in range(N)])


@pytest.mark.parametrize("seed", [0, 1])
def test_rts_equals_batch_least_squares(seed):
    rng = np.random.default_rng(seed)
    n, m, N = 4, 2, 25
    F, Q, H, R = random_linear_system(rng, n, m)
    x0, P0 = rng.normal(size=n), random_spd(rng, n)
    x_true = rng.multivariate_normal(x0, P0)
    zs = []
    for k in range(N):
        if k:
            x_true = F @ x_true + rng.multivariate_normal(np.zeros(n), Q)
        zs.append(H @ x_true + rng.multivariate_normal(np.zeros(m), R))
    zs = np.array(zs)
    # the filter's first state is the prior updated with z_0 (no prediction before it)
    kf = kalman.KalmanFilter(x0, P0, F=F, Q=Q, H=H, R=R)
    xs, Ps = [], []
    for k in range(N):
        if k:
            kf.predict()
        kf.update(zs[k])
        xs.append(kf.x.copy())
        Ps.append(kf.P.copy())
    sm = kalman.rts_smoother(np.array(xs), np.array(Ps), F, Q)
    x_batch, P_batch = batch_map(x0, P0, F, Q, H, R, zs)
    np.testing.assert_allclose(sm.x, x_batch, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(sm.P, P_batch, rtol=1e-8, atol=1e-10)
    # the last smoothed state is the last filtered one; earlier ones are more certain
    np.testing.assert_array_equal(sm.x[-1], xs[-1])
    assert np.all(np.trace(sm.P, axis1=1, axis2=2) <= np.trace(np.array(Ps), axis1=1, axis2=2) + 1e-12)
    # and filterpy's smoother gives the same numbers
    fx, fP, fK, _ = fp_rts(np.array(xs), np.array(Ps), np.array([F] * N), np.array([Q] * N))
    assert_close(sm.x, fx, "RTS x vs filterpy")
    assert_close(sm.P, fP, "RTS P vs filterpy")


# ---- process noise from continuous PSDs: Van Loan ------------------------------------------------

def van_loan_q(A, Gq, dt):
    """Q = int_0^dt e^{A t} G S G^T e^{A^T t} dt via expm([[-A, GSG^T], [0, A^T]] dt) (Van Loan 1978)."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, Gq, A.T
    E = expm(M * dt)
    Phi = E[n:, n:].T
    return Phi @ E[:n, n:]


@pytest.mark.parametrize("dt", [0.1, 1.0, 2.5])
def test_white_acceleration_q_is_van_loan(dt):
    S = np.array([[1.0, 0.3, 0.0], [0.3, 0.8, 0.1], [0.0, 0.1, 0.05]])
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    Gq = np.zeros((6, 6))
    Gq[3:, 3:] = S
    np.testing.assert_allclose(kalman.white_acceleration_q(dt, S), van_loan_q(A, Gq, dt), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("dt", [0.5, 1.0, 3.0])
def test_gnss_process_model_is_van_loan(dt):
    ns, Sb, Sd, Sisb = 2, 0.2, 0.05, 0.01
    Sa = np.diag([0.5, 0.7, 0.02])
    F, Q = kalman.gnss_process_model(dt, ns, Sa, Sb, Sd, Sisb)
    # continuous model: p' = v, v' = a, c' = d + w_b (common clock), delta_s' = w_isb, d' = w_d,
    # written on the augmented state [p, v, c, delta_1, delta_2, d]; b_s = c + delta_s
    n_aug = 6 + 1 + ns + 1
    A = np.zeros((n_aug, n_aug))
    A[0:3, 3:6] = np.eye(3)
    A[6, -1] = 1.0
    Gq = np.zeros((n_aug, n_aug))
    Gq[3:6, 3:6] = Sa
    Gq[6, 6] = Sb
    Gq[7:7 + ns, 7:7 + ns] = np.eye(ns) * Sisb
    Gq[-1, -1] = Sd
    Q_aug = van_loan_q(A, Gq, dt)
    T = np.zeros((7 + ns, n_aug))            # [p, v, b_1, b_2, d] = T [p, v, c, delta, d]
    T[0:6, 0:6] = np.eye(6)
    T[6:6 + ns, 6] = 1.0
    T[6:6 + ns, 7:7 + ns] = np.eye(ns)
    T[-1, -1] = 1.0
    np.testing.assert_allclose(Q, T @ Q_aug @ T.T, rtol=1e-10, atol=1e-12)
    F_aug = expm(A * dt)
    np.testing.assert_allclose(F @ T, T @ F_aug, atol=1e-12)


# ---- bad input ----------------------------------------------------------------------------------

def test_bad_input_messages():
    I2 = np.eye(2)
    with pytest.raises(ValueError, match="P0 must be positive definite"):
        kalman.KalmanFilter([0, 0], [[1, 0], [0, -1]])
    with pytest.raises(ValueError, match="P0 must be symmetric"):
        kalman.KalmanFilter([0, 0], [[1, 0.5], [0, 1]])
    with pytest.raises(ValueError, match=r"P0 must be \(2, 2\)"):
        kalman.KalmanFilter([0, 0], np.eye(3))
    with pytest.raises(ValueError, match="x0 contains NaN"):
        kalman.KalmanFilter([0, np.nan], I2)
    with pytest.raises(ValueError, match=r"F must have shape \(2, 2\)"):
        kalman.KalmanFilter([0, 0], I2, F=np.eye(3))
    with pytest.raises(ValueError, match="Q must be positive semi-definite"):
        kalman.KalmanFilter([0, 0], I2, Q=-I2)
    kf = kalman.KalmanFilter([0, 0], I2, H=[[1.0, 0.0]], R=[[1.0]])
    with pytest.raises(ValueError, match="z must have length 1"):
        kf.update([1.0, 2.0])
    with pytest.raises(ValueError, match="z contains NaN"):
        kf.update([np.nan])
    with pytest.raises(ValueError, match=r"H must have shape \(any, 2\)"):
        kf.update([1.0], H=[[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="not positive definite"):
        kf.update([1.0], R=np.zeros((1, 1)), H=[[0.0, 0.0]])
    with pytest.raises(ValueError, match="needs a measurement matrix H"):
        kalman.KalmanFilter([0, 0], I2).update([1.0])
    with pytest.raises(ValueError, match="control input u needs a control matrix B"):
        kf.predict(u=[1.0])
    ekf = kalman.ExtendedKalmanFilter([0, 0], I2, R=[[1.0]])
    with pytest.raises(ValueError, match=r"h\(x\) must return \(z_hat, H\)"):
        ekf.update([1.0], h=lambda x: x[:1])
    with pytest.raises(ValueError, match=r"f\(x\) must have length 2"):
        ekf.predict(f=lambda x: x[:1])
    with pytest.raises(ValueError, match="gate probability"):
        kalman.chi2_gate(1.5)
    with pytest.raises(ValueError, match="gate_mode must be 'reject' or 'inflate'"):
        kf.update([1.0], gate=3.84, gate_mode="soft")
    with pytest.raises(ValueError, match="dt_s must be a positive number"):
        kalman.white_acceleration_q(0.0, 1.0)
    with pytest.raises(ValueError, match="drift_psd_m2ps3 must be a non-negative"):
        kalman.clock_q(1.0, 0.1, -1.0)
    with pytest.raises(ValueError, match=r"P_filt must have shape \(3, 2, 2\)"):
        kalman.rts_smoother(np.zeros((3, 2)), np.zeros((2, 2, 2)), I2, I2)
    with pytest.raises(ValueError, match="F must have shape"):
        kalman.rts_smoother(np.zeros((3, 2)), np.array([I2] * 3), np.eye(3), I2)


# ---- the GNSS EKF ---------------------------------------------------------------------------------

from course_lib import geodesy, gnss  # noqa: E402

ORIGIN_LLA = (22.3, 114.2, 10.0)


def synthetic_meas(seed=0, n_epochs=60, n_sv=8, speed_mps=(5.0, 3.0, 0.0), sigma_pr_m=1.0,
                   sigma_prr_mps=0.05, systems=None, drift_mps=50.0, bias0_m=3.0e4, isb_m=15.0):
    """Hand-built measurements: a receiver moving at constant ENU velocity, satellites fixed in
    ECEF at GNSS-orbit radius spread over the sky, clock bias + drift, white noise, consistent
    with course_lib.gnss's models (so the EKF's only errors are the noise)."""
    rng = np.random.default_rng(seed)
    systems = np.zeros(n_sv, int) if systems is None else np.asarray(systems)
    t = np.arange(n_epochs, dtype=float)
    p0 = geodesy.lla_to_ecef(np.array(ORIGIN_LLA))
    v = geodesy.enu_to_ecef_vector(np.array(speed_mps, float), ORIGIN_LLA)
    pos = p0 + t[:, None] * v
    az = np.linspace(0, 2 * np.pi, n_sv, endpoint=False) + 0.3
    el = np.radians(np.linspace(20, 80, n_sv))
    dirs_enu = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=1)
    sv_pos = p0 + 2.0e7 * geodesy.enu_to_ecef_vector(dirs_enu, ORIGIN_LLA)
    epoch = np.repeat(np.arange(n_epochs), n_sv)
    P_sv = np.tile(sv_pos, (n_epochs, 1))
    V_sv = np.zeros_like(P_sv)
    sys_rows = np.tile(systems, n_epochs)
    bias = bias0_m + drift_mps * t
    bias_rows = bias[epoch] + isb_m * sys_rows
    rho, _ = gnss.pseudorange(pos[epoch], bias_rows, P_sv)
    rate, _, _ = gnss.pseudorange_rate(pos[epoch], np.broadcast_to(v, P_sv.shape), np.full(epoch.size, drift_mps), P_sv, V_sv)
    K = epoch.size
    truth_bias = np.stack([bias + isb_m * s for s in np.unique(systems)], axis=1)
    return gnss.GnssMeasurements(
        t_s=t, epoch=epoch, sv=np.array([f"G{i:02d}" for i in range(n_sv)] * n_epochs), system=sys_rows,
        pos_sv_ecef_m=P_sv, vel_sv_ecef_mps=V_sv, pr_m=rho + sigma_pr_m * rng.standard_normal(K),
        prr_mps=rate + sigma_prr_mps * rng.standard_normal(K), sigma_pr_m=np.full(K, sigma_pr_m),
        sigma_prr_mps=np.full(K, sigma_prr_mps), cn0_dbhz=np.full(K, 45.0), el_deg=np.tile(np.degrees(el), n_epochs),
        az_deg=np.tile(np.degrees(az), n_epochs), truth_pos_ecef_m=pos,
        truth_vel_ecef_mps=np.broadcast_to(v, pos.shape).copy(), truth_clock_bias_m=truth_bias,
        truth_clock_drift_mps=np.full(n_epochs, drift_mps))


def test_gnss_ekf_matches_filterpy_ekf_on_the_same_measurements():
    """The GNSS EKF without gating is an EKF: filterpy's EKF, given the same F, Q (recorded by the
    run), x0, P0 and the gnss models as h(x), must give the same states to rounding."""
    meas = synthetic_meas(seed=1, n_epochs=30, systems=[0, 0, 0, 0, 1, 1, 1, 1])
    res = kalman.gnss_ekf(meas, gating=None)
    assert res.epoch_status[0] == "init" and np.all(res.epoch_status[1:] == "update")
    n, ns = res.x.shape[1], res.n_systems
    fix = gnss.wls_epoch(meas, 0)
    ref = FpEKF(dim_x=n, dim_z=1)
    x0 = np.zeros(n)
    x0[[0, 1, 2, 6, 7]] = fix.x
    P0 = np.diag([0, 0, 0, 30.0**2, 30.0**2, 30.0**2, 0, 0, 100.0**2])
    P0[np.ix_([0, 1, 2, 6, 7], [0, 1, 2, 6, 7])] = fix.Sigma_x
    ref.x, ref.P = x0.reshape(-1, 1), P0

    def hx_and_H(x, k, with_pr=True):
        x = x.ravel()
        sl = meas.rows_of(k)
        sys_i = meas.system[sl]
        rho, J = gnss.pseudorange(x[:3], x[6 + sys_i], meas.pos_sv_ecef_m[sl])
        rate, Jp, Jv = gnss.pseudorange_rate(x[:3], x[3:6], x[6 + ns], meas.pos_sv_ecef_m[sl], meas.vel_sv_ecef_mps[sl])
        Hp = np.zeros((rho.size, n))
        Hp[:, :3], Hp[np.arange(rho.size), 6 + sys_i] = J, 1.0
        Hd = np.zeros((rate.size, n))
        Hd[:, :3], Hd[:, 3:6], Hd[:, 6 + ns] = Jp, Jv, 1.0
        z = np.concatenate([meas.pr_m[sl], meas.prr_mps[sl]]) if with_pr else meas.prr_mps[sl]
        R = np.diag(np.concatenate([meas.sigma_pr_m[sl] ** 2, meas.sigma_prr_mps[sl] ** 2]) if with_pr
                    else meas.sigma_prr_mps[sl] ** 2)
        h = np.concatenate([rho, rate]) if with_pr else rate
        H = np.vstack([Hp, Hd]) if with_pr else Hd
        return z, h, H, R

    z, _, _, R = hx_and_H(ref.x, 0, with_pr=False)       # epoch 0: WLS fix + Doppler update
    ref.update(z.reshape(-1, 1), lambda x: hx_and_H(x, 0, False)[2], lambda x: hx_and_H(x, 0, False)[1].reshape(-1, 1), R=R)
    np.testing.assert_allclose(res.x[0], ref.x.ravel(), rtol=0, atol=1e-6)
    for k in range(1, meas.n_epochs):
        ref.F, ref.Q = res.F[k], res.Q[k]
        ref.predict()
        z, _, _, R = hx_and_H(ref.x, k)
        ref.update(z.reshape(-1, 1), lambda x: hx_and_H(x, k)[2], lambda x: hx_and_H(x, k)[1].reshape(-1, 1), R=R)
        # positions ~6e6 m, clock ~3e4 m: 1e-6 m is 1e-13 relative
        np.testing.assert_allclose(res.x[k], ref.x.ravel(), rtol=0, atol=1e-6, err_msg=f"epoch {k}")
        np.testing.assert_allclose(res.P[k], ref.P, rtol=1e-9, atol=1e-9, err_msg=f"epoch {k}")


def test_gnss_ekf_converges_on_clean_measurements():
    meas = synthetic_meas(seed=2, n_epochs=120, sigma_pr_m=2.0)
    res = kalman.gnss_ekf(meas)
    err = np.linalg.norm(res.pos_ecef_m - meas.truth_pos_ecef_m, axis=1)
    wls = gnss.wls(meas)
    err_wls = np.linalg.norm(wls.pos_ecef_m - meas.truth_pos_ecef_m, axis=1)
    # after a minute of averaging the filter is several times better than single-epoch WLS
    assert err[60:].mean() < 0.5 * err_wls[60:].mean(), (err[60:].mean(), err_wls[60:].mean())
    # Doppler noise 0.05 m/s on 8 satellites: velocity and drift to a few cm/s (DOP ~ 2-3)
    v_err = np.linalg.norm(res.vel_ecef_mps[5:] - meas.truth_vel_ecef_mps[5:], axis=1)
    assert v_err.mean() < 0.15 and v_err.max() < 0.6, (v_err.mean(), v_err.max())
    assert np.abs(res.clock_drift_mps[5:] - 50.0).max() < 0.3


def _nees_last_epoch(r_scale: float, runs: int = 60) -> float:
    """Mean over independent runs of the last epoch's position NEES e^T P^-1 e (chi^2, 3 dof, when
    the filter's model is the truth's: constant velocity and a deterministic clock, so Q ~ 0)."""
    tiny = dict(accel_psd_h_m2ps3=1e-8, accel_psd_v_m2ps3=1e-8, clock_bias_psd_m2ps=1e-8,
                clock_drift_psd_m2ps3=1e-8, isb_psd_m2ps=0.0)
    nees = []
    for seed in range(runs):
        meas = synthetic_meas(seed=100 + seed, n_epochs=30, sigma_pr_m=2.0)
        res = kalman.gnss_ekf(meas, gating=None, r_scale=r_scale, **tiny)
        e = res.pos_ecef_m[-1] - meas.truth_pos_ecef_m[-1]
        nees.append(e @ np.linalg.solve(res.P_pos_ecef_m2[-1], e))
    return float(np.mean(nees))


def test_gnss_ekf_covariance_is_consistent_both_ways():
    """NEES of 60 independent runs: 60 * mean ~ chi^2(180) for a consistent filter, so the mean lies
    in [chi2.ppf(0.005, 180), chi2.ppf(0.995, 180)] / 60 = [2.34, 3.76] with probability 0.99. The
    same bounds reject a filter told that R is 3.3x smaller than it is (NEES ~ 3.3 * 3), and one
    told R is 3.3x larger (NEES ~ 3 / 3.3)."""
    from scipy.stats import chi2

    runs = 60
    lo, hi = chi2.ppf(0.005, 3 * runs) / runs, chi2.ppf(0.995, 3 * runs) / runs
    good = _nees_last_epoch(1.0, runs)
    assert lo <= good <= hi, (lo, good, hi)
    overconfident = _nees_last_epoch(1 / 3.3, runs)
    assert overconfident > hi, (overconfident, hi)
    underconfident = _nees_last_epoch(3.3, runs)
    assert underconfident < lo, (underconfident, lo)


def test_gnss_ekf_absorbs_a_millisecond_clock_jump():
    meas = synthetic_meas(seed=3, n_epochs=60)
    jumped = meas.copy()
    jumped.pr_m[jumped.epoch >= 30] += 1e-3 * gnss.C_MPS          # receiver clock steered by 1 ms
    a, b = kalman.gnss_ekf(meas), kalman.gnss_ekf(jumped)
    assert b.clock_reset.tolist() == [k == 30 for k in range(60)]
    assert not a.clock_reset.any()
    np.testing.assert_array_equal(b.x[:30], a.x[:30])
    # after the jump the bias is back within metres and the position hardly notices
    np.testing.assert_allclose(b.clock_bias_m[31:, 0] - 1e-3 * gnss.C_MPS, a.clock_bias_m[31:, 0], atol=2.0)
    assert np.abs(b.pos_ecef_m[30:] - a.pos_ecef_m[30:]).max() < 1.0
    assert np.all(b.epoch_status[1:] == "update")


def test_gnss_ekf_restarts_from_wls_when_it_has_lost_lock():
    """A 500 m jump of the receiver (a teleport the motion model cannot explain): every pseudorange
    is gated from then on, and after `reinit_after` such epochs the filter restarts from WLS."""
    meas = synthetic_meas(seed=8, n_epochs=60)
    jump_ecef = geodesy.enu_to_ecef_vector(np.array([400.0, 300.0, 0.0]), ORIGIN_LLA)
    after = meas.epoch >= 30
    _, _, u = gnss.geometric_range(meas.truth_pos_ecef_m[meas.epoch], meas.pos_sv_ecef_m)
    meas.pr_m[after] -= u[after] @ jump_ecef            # range change of a 500 m move (mm-exact)
    meas.truth_pos_ecef_m[30:] += jump_ecef
    for gating in ("inflate", "reject"):
        res = kalman.gnss_ekf(meas, gating=gating, reinit_after=3)
        assert res.epoch_status[33] == "reinit", (gating, res.epoch_status[28:36])
        assert np.all(res.n_pr_rejected[30:33] == 8) and np.all(res.epoch_status[34:] == "update")
        err = np.linalg.norm(res.pos_ecef_m - meas.truth_pos_ecef_m, axis=1)
        assert err[36:].max() < 10.0, (gating, err[36:].max())
        sm = res.smooth()                                 # the smoother restarts at the reinit too
        assert np.all(np.isfinite(sm.x))


def test_gnss_ekf_keeps_going_with_too_few_satellites_for_wls():
    meas = synthetic_meas(seed=4, n_epochs=80)
    keep = ~((meas.epoch >= 30) & (meas.epoch < 60) & (np.char.find(meas.sv, "G0") == 0)
             & np.isin(meas.sv, ["G00", "G01", "G02", "G03", "G04", "G05"]))   # 2 satellites left
    few = meas.select_rows(keep)
    wls = gnss.wls(few)
    assert not wls.ok[30:60].any()                                  # WLS cannot solve these epochs
    res = kalman.gnss_ekf(few)
    assert np.all(res.epoch_status[30:60] == "update")
    err = np.linalg.norm(res.pos_ecef_m - meas.truth_pos_ecef_m, axis=1)
    assert err[30:60].max() < 10.0, err[30:60].max()
    # an epoch with no rows at all only predicts
    empty = meas.select_rows(meas.epoch != 40)
    res = kalman.gnss_ekf(empty)
    assert res.epoch_status[40] == "predict" and res.epoch_status[41] == "update"


def test_gnss_ekf_waits_for_a_solvable_epoch_and_skips_nan():
    meas = synthetic_meas(seed=5, n_epochs=40)
    meas.pr_m[meas.epoch < 3] = np.nan                  # no pseudorange at first: no fix yet
    meas.prr_mps[meas.epoch == 10] = np.nan             # a missing Doppler is just not used
    res = kalman.gnss_ekf(meas)
    assert res.epoch_status[:3].tolist() == ["no fix"] * 3 and res.epoch_status[3] == "init"
    assert np.all(np.isnan(res.x[:3]))
    assert res.n_prr_used[10] == 0 and res.n_pr_used[10] == 8
    none = kalman.gnss_ekf(meas.select_epochs(0, 3))
    assert np.all(none.epoch_status == "no fix") and np.all(np.isnan(none.pos_ecef_m))


def test_gnss_ekf_constellation_missing_at_the_first_fix():
    meas = synthetic_meas(seed=6, n_epochs=60, n_sv=10, systems=[0] * 6 + [1] * 4)
    late = meas.select_rows(~((meas.system == 1) & (meas.epoch < 10)))   # BeiDou appears at t = 10 s
    res = kalman.gnss_ekf(late)
    err = np.linalg.norm(res.pos_ecef_m - meas.truth_pos_ecef_m, axis=1)
    assert err.max() < 10.0
    np.testing.assert_allclose(res.clock_bias_m[30:, 1] - res.clock_bias_m[30:, 0], 15.0, atol=3.0)


def test_gnss_ekf_smoother_is_more_certain():
    meas = synthetic_meas(seed=7, n_epochs=50, sigma_pr_m=3.0)
    res = kalman.gnss_ekf(meas)
    sm = res.smooth()
    tr_f = np.trace(res.P_pos_ecef_m2, axis1=1, axis2=2)
    tr_s = np.trace(sm.P_pos_ecef_m2, axis1=1, axis2=2)
    assert np.all(tr_s <= tr_f + 1e-9) and tr_s[0] < 0.5 * tr_f[0]
    np.testing.assert_array_equal(sm.x[-1], res.x[-1])
    e_f = np.linalg.norm(res.pos_ecef_m - meas.truth_pos_ecef_m, axis=1).mean()
    e_s = np.linalg.norm(sm.pos_ecef_m - meas.truth_pos_ecef_m, axis=1).mean()
    assert e_s < e_f


def test_gnss_ekf_bad_input():
    meas = synthetic_meas(n_epochs=5)
    with pytest.raises(TypeError, match="GnssMeasurements"):
        kalman.gnss_ekf({"pr_m": [1.0]})
    with pytest.raises(ValueError, match="gating must be one of"):
        kalman.gnss_ekf(meas, gating="chi2")
    with pytest.raises(ValueError, match="q_scale must be a positive number"):
        kalman.gnss_ekf(meas, q_scale=0.0)
    with pytest.raises(ValueError, match="accel_psd_h_m2ps3 must be a positive number"):
        kalman.gnss_ekf(meas, accel_psd_h_m2ps3=np.nan)
    with pytest.raises(ValueError, match="gate probability must lie in"):
        kalman.gnss_ekf(meas, gate_probability=1.0)
    bad_t = meas.copy()
    bad_t.t_s[3] = bad_t.t_s[2]
    with pytest.raises(ValueError, match="t_s must increase strictly; epoch 3"):
        kalman.gnss_ekf(bad_t)
    with pytest.raises(ValueError, match="no measurement rows"):
        kalman.gnss_ekf(meas.select_rows(np.zeros(meas.n_rows, bool)))


# ---- acceptance: the EKF with Doppler beats per-epoch WLS in the urban canyon ----------------------

def _wls_vs_ekf(seed):
    from course_lib import scenarios

    meas = scenarios.urban_canyon(seed=seed).meas
    e_wls = gnss.horizontal_errors_m(gnss.wls(meas).pos_ecef_m, meas.truth_pos_ecef_m)
    e_ekf = gnss.horizontal_errors_m(kalman.gnss_ekf(meas, use_doppler=True).pos_ecef_m, meas.truth_pos_ecef_m)
    return gnss.error_stats(e_wls), gnss.error_stats(e_ekf)


def _line(label, w, e):
    return (f"{label:10s}  WLS mean {w['mean_m']:6.2f} max {w['max_m']:7.1f} m | "
            f"EKF mean {e['mean_m']:6.2f} max {e['max_m']:7.1f} m")


def test_ekf_beats_wls_on_the_default_urban_canyon():
    w, e = _wls_vs_ekf(2021)
    print("\n" + _line("seed 2021", w, e))
    assert e["availability"] == 1.0
    assert e["mean_m"] < w["mean_m"] and e["max_m"] < w["max_m"]


def test_ekf_beats_wls_on_other_seeds():
    wins, lines = 0, []
    for seed in range(1, 11):
        w, e = _wls_vs_ekf(seed)
        win = e["mean_m"] < w["mean_m"] and e["max_m"] < w["max_m"]
        wins += win
        lines.append(_line(f"seed {seed}", w, e) + ("" if win else "  <- WLS not beaten"))
    print("\n" + "\n".join(lines) + f"\nEKF beats WLS in mean and max on {wins} of 10 seeds")
    assert wins >= 9


# ---- real data: the Hong Kong TST recording (Wen & Hsu, ICRA 2021) --------------------------------

@pytest.mark.data
def test_ekf_on_the_real_urban_canyon_with_raw_clock_jumps(data_dir):
    """On the real drive, with the receiver's millisecond clock jumps left in, the EKF finds each
    jump (at the epochs course_lib.datasets.detect_clock_jumps finds, independently) and beats WLS
    in mean and max horizontal error (and the paper's EKF, Table 1: mean 13.61 m, max 88.97 m)."""
    from course_lib import datasets

    meas = datasets.load_urban_canyon(data_dir, repair_clock_jumps=False)
    jumps = datasets.detect_clock_jumps(meas.epoch, meas.sv, meas.pr_m, meas.prr_mps, meas.t_s)
    res = kalman.gnss_ekf(meas)
    np.testing.assert_array_equal(np.flatnonzero(res.clock_reset), np.flatnonzero(jumps))
    assert np.all(np.isin(res.epoch_status, ("init", "update")))
    w = gnss.error_stats(gnss.horizontal_errors_m(gnss.wls(meas).pos_ecef_m, meas.truth_pos_ecef_m))
    e = gnss.error_stats(gnss.horizontal_errors_m(res.pos_ecef_m, meas.truth_pos_ecef_m))
    print("\n" + _line("TST 2019", w, e) + f", {len(np.flatnonzero(jumps))} clock jumps")
    assert e["mean_m"] < w["mean_m"] and e["max_m"] < w["max_m"]
    paper = datasets.PAPER_TABLE["EKF"]
    assert e["mean_m"] < paper["mean_m"] and e["max_m"] < paper["max_m"]


@pytest.mark.parametrize("loss, gate", [(None, None), ("huber", None), ("cauchy_like", None), (None, 3.84)])
def test_update_with_the_diagonal_of_R_is_the_update_with_R(loss, gate):
    """update_innovation(y, H, r) with r (m,) the variances of a diagonal R (what the GNSS EKF passes)
    gives the update with R = diag(r) (gated, robust or plain) to 1e-12, against filterpy's update
    where no component is gated or down-weighted."""
    rng = np.random.default_rng(7)
    n, m = 5, 6
    A = rng.normal(size=(n, n))
    P0, H = A @ A.T + n * np.eye(n), rng.normal(size=(m, n))
    r, y = rng.uniform(0.5, 2.0, m), rng.normal(size=m) * np.r_[1.0, 1.0, 8.0, 1.0, 1.0, 1.0]
    full, diag = kalman.KalmanFilter(np.zeros(n), P0), kalman.KalmanFilter(np.zeros(n), P0)
    full.update_innovation(y, H, np.diag(r), gate=gate, loss=loss)
    diag.update_innovation(y, H, r, gate=gate, loss=loss)
    np.testing.assert_allclose(diag.x, full.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(diag.P, full.P, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(diag.accepted, full.accepted)
    if loss is None and gate is None:
        fp = FpKF(dim_x=n, dim_z=m)
        fp.x, fp.P, fp.H, fp.R = np.zeros((n, 1)), P0.copy(), H, np.diag(r)
        fp.update((y + 0.0).reshape(-1, 1))
        np.testing.assert_allclose(diag.x, fp.x.ravel(), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(diag.P, fp.P, rtol=1e-10, atol=1e-12)
