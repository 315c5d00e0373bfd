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


def test_chi2_gate_value():
    # chi-square quantiles with 1 and 2 dof (tables): 0.999 -> 10.828, 0.95 (2 dof) -> 5.991
    assert kalman.chi2_gate(0.999) == pytest.approx(10.8276, abs=1e-4)
    assert kalman.chi2_gate(0.95, dof=2) == pytest.approx(5.9915, abs=1e-4)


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
    with pytest.raises(ValueError, match="dt_s must be a positive number"):
        kalman.white_acceleration_q(0.0, 1.0)
    with pytest.raises(ValueError, match="drift_psd_m2ps3 must be a non-negative"):
        kalman.clock_q(1.0, 0.1, -1.0)
    with pytest.raises(ValueError, match=r"P_filt must have shape \(3, 2, 2\)"):
        kalman.rts_smoother(np.zeros((3, 2)), np.zeros((2, 2, 2)), I2, I2)
    with pytest.raises(ValueError, match="F must have shape"):
        kalman.rts_smoother(np.zeros((3, 2)), np.array([I2] * 3), np.eye(3), I2)
