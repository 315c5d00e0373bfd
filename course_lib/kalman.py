"""Kalman filtering (floor 2, estimators). Derived in notebooks/09_kalman_filter.ipynb.

The Kalman filter is the MAP estimator of the lecture under its two assumptions: the state is a
first-order Markov process, x_k = F x_{k-1} + w_k, and every density is Gaussian, w_k ~ N(0, Q),
z_k = H x_k + v_k, v_k ~ N(0, R). The two steps, in the lecture's notation:

  predict   x^- = F x^+                      P^- = F P^+ F^T + Q
  update    y = z - H x^-  (innovation)      S = H P^- H^T + R
            K = P^- H^T S^{-1}               x^+ = x^- + K y
            P^+ = (I - K H) P^- (I - K H)^T + K R K^T          (Joseph form)

The Joseph form is used because it keeps P symmetric positive semi-definite in floating point and
is exact for any gain K, not only the optimal one. The extended Kalman filter (EKF) replaces F x
by f(x) and H x by h(x), with F and H the Jacobians at the current estimate.

Contents
  KalmanFilter, ExtendedKalmanFilter   the two filters (attributes x, P, F, Q, H, R, K, y, S)
  rts_smoother                          Rauch-Tung-Striebel fixed-interval smoother
  white_acceleration_q, clock_q         process-noise matrices derived from continuous PSDs
  gnss_process_model                    F, Q of the GNSS EKF (constant velocity + clock)
  gnss_ekf                              the GNSS EKF of the course (pseudorange + Doppler)
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._validate import as_array, as_spd, as_vector, positive

__all__ = [
    "KalmanFilter", "ExtendedKalmanFilter", "rts_smoother", "RtsResult", "white_acceleration_q",
    "clock_q", "gnss_process_model", "gnss_ekf", "GnssEkfResult", "chi2_gate",
]


# ---- input checks --------------------------------------------------------------------------------

def _matrix(name: str, value, shape: tuple) -> np.ndarray:
    return as_array(name, value, shape=shape)


def _sym_psd(name: str, value, n: int) -> np.ndarray:
    """A symmetric positive semi-definite (n, n) matrix (a scalar means scalar * I), or ValueError."""
    arr = np.asarray(value, dtype=float) if np.ndim(value) else float(value) * np.eye(n)
    arr = as_array(name, arr, shape=(n, n))
    scale = max(1.0, float(np.abs(arr).max(initial=0.0)))
    if not np.allclose(arr, arr.T, rtol=1e-10, atol=1e-12 * scale):
        raise ValueError(f"{name} must be symmetric")
    low = float(np.linalg.eigvalsh(arr).min()) if n else 0.0
    if low < -1e-10 * scale:
        raise ValueError(f"{name} must be positive semi-definite (a covariance), smallest eigenvalue {low:.3g}")
    return arr


def chi2_gate(probability: float, dof: int = 1) -> float:
    """Threshold g with P(chi^2_dof <= g) = probability: a normalized innovation y^2/S above g is
    rejected. chi2_gate(0.999) = 10.83 (a 3.3-sigma gate on one measurement)."""
    from scipy.special import chdtri

    p = float(probability)
    if not 0.0 < p < 1.0:
        raise ValueError(f"gate probability must lie in (0, 1), got {probability!r}")
    return float(chdtri(int(dof), 1.0 - p))


# ---- the two filters ----------------------------------------------------------------------------

class _GaussianFilter:
    """State x (n,) and covariance P (n, n), the update step shared by the KF and the EKF."""

    def __init__(self, x0, P0):
        self.x = as_vector("x0", x0).copy()
        n = self.x.shape[0]
        self.P = as_spd("P0", P0, n).copy()
        self._I = np.eye(n)
        self.K = self.y = self.S = None
        self.nis = np.nan            # normalized innovation squared y^T S^-1 y of the last update
        self.accepted = None         # (m,) bool: components kept by the gate in the last update
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()

    @property
    def dim_x(self) -> int:
        return int(self.x.shape[0])

    def _predict(self, x_new: np.ndarray, F: np.ndarray, Q: np.ndarray):
        self.x = x_new
        self.P = F @ self.P @ F.T + Q
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        return self.x, self.P

    def _update(self, y: np.ndarray, H: np.ndarray, R: np.ndarray, gate: float | None = None):
        """Kalman update with innovation y (m,), Jacobian H (m, n), noise R (m, m).

        With `gate` g, components whose normalized innovation y_i^2 / S_ii exceeds g are left out
        (chi-square test with one degree of freedom each, computed with the prior S).
        """
        PHT = self.P @ H.T
        S = H @ PHT + R
        if gate is not None:
            nis_i = y * y / np.diag(S)
            keep = nis_i <= gate
            self.accepted = keep
            if not keep.all():
                y, H, R, PHT = y[keep], H[keep], R[np.ix_(keep, keep)], PHT[:, keep]
                S = S[np.ix_(keep, keep)]
            if y.shape[0] == 0:
                self.K = np.zeros((self.dim_x, 0))
                self.y, self.S, self.nis = y, S, np.nan
                self.x_post, self.P_post = self.x.copy(), self.P.copy()
                return self.x, self.P
        else:
            self.accepted = np.ones(y.shape[0], bool)
        try:
            L = np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            raise ValueError("innovation covariance S = H P H^T + R is not positive definite "
                             f"(smallest eigenvalue {np.linalg.eigvalsh(0.5 * (S + S.T)).min():.3g}): "
                             "check that R is a covariance and P has not lost definiteness") from None
        # K = P H^T S^-1, from the Cholesky factor S = L L^T (S is symmetric: K^T = S^-1 H P)
        Linv_HP = np.linalg.solve(L, PHT.T)
        K = np.linalg.solve(L.T, Linv_HP).T
        w = np.linalg.solve(L, y)
        self.nis = float(w @ w)
        self.x = self.x + K @ y
        I_KH = self._I - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T
        self.K, self.y, self.S = K, y, S
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        return self.x, self.P


class KalmanFilter(_GaussianFilter):
    """Linear Kalman filter: x_k = F x_{k-1} (+ B u_k) + w_k,  z_k = H x_k + v_k.

    Attributes (the lecture's symbols): x (n,) state estimate, P (n, n) its covariance, F (n, n)
    state transition, Q (n, n) process-noise covariance, H (m, n) measurement matrix, R (m, m)
    measurement-noise covariance; after an update K (n, m) gain, y (m,) innovation, S (m, m)
    innovation covariance and nis = y^T S^-1 y. x_prior/P_prior and x_post/P_post keep the last
    predicted and updated values. Vectors are 1-D arrays (filterpy uses columns (n, 1)).

    Derived in notebooks/09_kalman_filter.ipynb.
    """

    def __init__(self, x0, P0, F=None, Q=None, H=None, R=None, B=None):
        super().__init__(x0, P0)
        n = self.dim_x
        self.F = np.eye(n) if F is None else _matrix("F", F, (n, n))
        self.Q = np.zeros((n, n)) if Q is None else _sym_psd("Q", Q, n)
        self.H = None if H is None else _matrix("H", H, (None, n))
        self.R = None if R is None else _sym_psd("R", R, self.H.shape[0] if self.H is not None else np.shape(R)[0])
        self.B = None if B is None else as_array("B", B, ndim=2)

    def predict(self, u=None, F=None, Q=None, B=None):
        """x^- = F x^+ (+ B u),  P^- = F P^+ F^T + Q. Returns (x, P)."""
        n = self.dim_x
        F = self.F if F is None else _matrix("F", F, (n, n))
        Q = self.Q if Q is None else _sym_psd("Q", Q, n)
        x = F @ self.x
        if u is not None:
            B = self.B if B is None else as_array("B", B, ndim=2)
            if B is None:
                raise ValueError("a control input u needs a control matrix B")
            u = as_vector("u", u, B.shape[1])
            if B.shape[0] != n:
                raise ValueError(f"B must have {n} rows, got shape {B.shape}")
            x = x + B @ u
        return self._predict(x, F, Q)

    def update(self, z, H=None, R=None, gate: float | None = None):
        """y = z - H x^-, S = H P^- H^T + R, K = P^- H^T S^-1, x^+ = x^- + K y,
        P^+ = (I - K H) P^- (I - K H)^T + K R K^T. Returns (x, P).

        z (m,) measurement; H (m, n) and R (m, m) override the stored ones for this call.
        gate: optional threshold on each component's y_i^2 / S_ii (see chi2_gate).
        """
        n = self.dim_x
        H = self.H if H is None else _matrix("H", H, (None, n))
        if H is None:
            raise ValueError("update needs a measurement matrix H (none stored, none given)")
        m = H.shape[0]
        z = as_vector("z", z, m)
        R = self.R if R is None else _sym_psd("R", R, m)
        if R is None or R.shape != (m, m):
            raise ValueError(f"R must have shape ({m}, {m}) to match H, got {None if R is None else R.shape}")
        return self._update(z - H @ self.x, H, R, gate)


class ExtendedKalmanFilter(_GaussianFilter):
    """Extended Kalman filter: x_k = f(x_{k-1}) + w_k,  z_k = h(x_k) + v_k.

    predict: x^- = f(x^+), P^- = F P^+ F^T + Q with F = df/dx at x^+.
    update:  y = z - h(x^-), H = dh/dx at x^-, then the same K, S and Joseph-form update as the KF.
    Attributes as KalmanFilter (x, P, F, Q, H, R, K, y, S, nis). Derived in
    notebooks/09_kalman_filter.ipynb; the GNSS EKF (gnss_ekf) is built on it.
    """

    def __init__(self, x0, P0, Q=None, R=None):
        super().__init__(x0, P0)
        n = self.dim_x
        self.Q = np.zeros((n, n)) if Q is None else _sym_psd("Q", Q, n)
        self.R = None if R is None else _sym_psd("R", R, np.shape(R)[0] if np.ndim(R) else 1)
        self.F = np.eye(n)
        self.H = None

    def predict(self, f=None, F=None, Q=None):
        """x^- = f(x^+) and P^- = F P^+ F^T + Q.

        f: callable x -> x_next, or None for the linear model x^- = F x^+. F: the Jacobian df/dx,
        an (n, n) matrix or a callable x -> (n, n) evaluated at x^+ (None: the stored F).
        """
        n = self.dim_x
        if F is None:
            F = self.F
        F = _matrix("F", F(self.x) if callable(F) else F, (n, n))
        Q = self.Q if Q is None else _sym_psd("Q", Q, n)
        x_new = F @ self.x if f is None else as_vector("f(x)", f(self.x), n)
        self.F = F
        return self._predict(x_new, F, Q)

    def update(self, z, h, H=None, R=None, gate: float | None = None, residual=None):
        """y = z - h(x^-) (or residual(z, h(x^-))), H = dh/dx at x^-, Joseph-form update.

        h: callable x -> z_hat (m,); if H is None, h must return (z_hat, H) (a model that gives its
        Jacobian with its prediction, as course_lib.gnss.pseudorange does). H: (m, n) matrix or
        callable x -> (m, n). R: (m, m) (None: the stored R). Returns (x, P).
        """
        n = self.dim_x
        out = h(self.x)
        if H is None:
            if not (isinstance(out, tuple) and len(out) == 2):
                raise ValueError("with H=None, h(x) must return (z_hat, H)")
            z_hat, H = out
        else:
            z_hat = out
            H = H(self.x) if callable(H) else H
        H = _matrix("H", np.atleast_2d(H), (None, n))
        m = H.shape[0]
        z = as_vector("z", z, m)
        z_hat = as_vector("h(x)", z_hat, m)
        R = self.R if R is None else _sym_psd("R", R, m)
        if R is None or R.shape != (m, m):
            raise ValueError(f"R must have shape ({m}, {m}) to match H, got {None if R is None else R.shape}")
        self.H = H
        y = z - z_hat if residual is None else as_vector("residual(z, h(x))", residual(z, z_hat), m)
        return self._update(y, H, R, gate)


# ---- Rauch-Tung-Striebel smoother ---------------------------------------------------------------

@dataclass
class RtsResult:
    """Smoothed states x (N, n) and covariances P (N, n, n), smoother gains G (N, n, n) (G[-1] = 0),
    and the one-step predictions x_pred[k] = F_k x_k, P_pred[k] = F_k P_k F_k^T + Q_k (k < N-1)."""

    x: np.ndarray
    P: np.ndarray
    G: np.ndarray
    x_pred: np.ndarray
    P_pred: np.ndarray


def _per_step(name: str, M, N: int, n: int) -> np.ndarray:
    M = as_array(name, M)
    if M.shape == (n, n):
        return np.broadcast_to(M, (max(N - 1, 0), n, n))
    if M.ndim == 3 and M.shape[1:] == (n, n) and M.shape[0] in (N - 1, N):
        return M[: N - 1]
    raise ValueError(f"{name} must have shape ({n}, {n}), ({N - 1}, {n}, {n}) or ({N}, {n}, {n}), got {M.shape}")


def rts_smoother(x_filt, P_filt, F, Q) -> RtsResult:
    """Rauch-Tung-Striebel smoother: the fixed-interval MAP estimate given all N measurements.

    From the filtered (updated) x_{k|k}, P_{k|k}, backwards from k = N-2 to 0:
        x_{k+1|k} = F_k x_{k|k},            P_{k+1|k} = F_k P_{k|k} F_k^T + Q_k
        G_k = P_{k|k} F_k^T P_{k+1|k}^{-1}
        x_{k|N} = x_{k|k} + G_k (x_{k+1|N} - x_{k+1|k})
        P_{k|N} = P_{k|k} + G_k (P_{k+1|N} - P_{k+1|k}) G_k^T

    x_filt (N, n), P_filt (N, n, n); F and Q either one (n, n) matrix for every step or per step
    (N-1 or N, n, n), F[k] mapping epoch k to k+1 (as filterpy.kalman.rts_smoother).
    Derived in notebooks/09_kalman_filter.ipynb.
    """
    x_filt = as_array("x_filt", x_filt, ndim=2)
    N, n = x_filt.shape
    P_filt = as_array("P_filt", P_filt, shape=(N, n, n))
    Fs, Qs = _per_step("F", F, N, n), _per_step("Q", Q, N, n)
    x, P = x_filt.copy(), P_filt.copy()
    G = np.zeros((N, n, n))
    x_pred = np.full((N, n), np.nan)
    P_pred = np.full((N, n, n), np.nan)
    for k in range(N - 2, -1, -1):
        Fk = Fs[k]
        xp = Fk @ x_filt[k]
        Pp = Fk @ P_filt[k] @ Fk.T + Qs[k]
        try:
            Gk = np.linalg.solve(Pp, Fk @ P_filt[k]).T        # P_pred symmetric: G^T = P_pred^-1 F P
        except np.linalg.LinAlgError:
            raise ValueError(f"predicted covariance P_pred at step {k + 1} is singular") from None
        x[k] = x_filt[k] + Gk @ (x[k + 1] - xp)
        P[k] = P_filt[k] + Gk @ (P[k + 1] - Pp) @ Gk.T
        G[k], x_pred[k], P_pred[k] = Gk, xp, Pp
    return RtsResult(x=x, P=P, G=G, x_pred=x_pred, P_pred=P_pred)


# ---- process models -----------------------------------------------------------------------------

def white_acceleration_q(dt_s: float, accel_psd) -> np.ndarray:
    """Process noise of the constant-velocity model driven by white acceleration.

    Continuous model per axis: p' = v, v' = a, a white with power spectral density S_a
    [m^2/s^3] (E[a(t) a(t')] = S_a delta(t - t')). Discretised over dt (integral of
    Phi(tau) G S_a G^T Phi(tau)^T, derived in notebooks/09_kalman_filter.ipynb):

        Q = [[S_a dt^3/3, S_a dt^2/2],
             [S_a dt^2/2, S_a dt    ]]          for the state [p (d,), v (d,)]

    accel_psd: scalar (same PSD on one axis), (d,) per-axis PSDs, or a (d, d) PSD matrix (e.g. a
    horizontal/vertical PSD rotated from ENU to ECEF). dt_s [s] > 0. Returns Q (2d, 2d).
    """
    dt = positive("dt_s", dt_s)
    S = np.asarray(accel_psd, dtype=float)
    if S.ndim == 0:
        S = S.reshape(1, 1)
    elif S.ndim == 1:
        S = np.diag(S)
    S = _sym_psd("accel_psd", S, S.shape[0])
    return np.block([[S * dt**3 / 3.0, S * dt**2 / 2.0], [S * dt**2 / 2.0, S * dt]])


def clock_q(dt_s: float, bias_psd_m2ps: float, drift_psd_m2ps3: float, n_systems: int = 1,
            isb_psd_m2ps: float = 0.0) -> np.ndarray:
    """Process noise of the receiver clock [b_1 .. b_ns (m), d (m/s)].

    Continuous two-state clock model: b' = d + w_b, d' = w_d, with white noises of PSDs S_b
    [m^2/s] (bias, "white frequency" noise) and S_d [m^2/s^3] (drift, "random-walk frequency").
    Each constellation's bias is b_s = b + delta_s, the one oscillator's bias plus an
    inter-system bias delta_s that random-walks with PSD S_isb [m^2/s]. Discretised over dt:

        Q[b_s, b_t] = S_b dt + S_d dt^3/3 + [s = t] S_isb dt
        Q[b_s, d]   = S_d dt^2/2
        Q[d, d]     = S_d dt

    For a TCXO with Allan-variance coefficients h_0, h_-2: S_b = c^2 h_0 / 2,
    S_d = 2 pi^2 c^2 h_-2. Returns Q (ns+1, ns+1).
    """
    dt = positive("dt_s", dt_s)
    for name, v in (("bias_psd_m2ps", bias_psd_m2ps), ("drift_psd_m2ps3", drift_psd_m2ps3),
                    ("isb_psd_m2ps", isb_psd_m2ps)):
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a non-negative number, got {v!r}")
    ns = int(n_systems)
    if ns < 1:
        raise ValueError(f"n_systems must be at least 1, got {n_systems!r}")
    Q = np.empty((ns + 1, ns + 1))
    Q[:ns, :ns] = bias_psd_m2ps * dt + drift_psd_m2ps3 * dt**3 / 3.0
    Q[:ns, :ns] += np.eye(ns) * isb_psd_m2ps * dt
    Q[:ns, ns] = Q[ns, :ns] = drift_psd_m2ps3 * dt**2 / 2.0
    Q[ns, ns] = drift_psd_m2ps3 * dt
    return Q


def gnss_process_model(dt_s: float, n_systems: int, accel_psd_ecef, bias_psd_m2ps: float,
                       drift_psd_m2ps3: float, isb_psd_m2ps: float = 0.0):
    """F and Q of the GNSS EKF over dt for the state [p (3), v (3), b_1..b_ns, d] (contract order).

        p_k = p_{k-1} + v_{k-1} dt,  v_k = v_{k-1},  b_s,k = b_s,k-1 + d_{k-1} dt,  d_k = d_{k-1}

    Q = blockdiag(white_acceleration_q(dt, accel_psd_ecef), clock_q(dt, ...)).
    accel_psd_ecef: (3, 3) PSD matrix [m^2/s^3] in ECEF (or scalar / (3,)).
    """
    ns = int(n_systems)
    n = 7 + ns
    dt = positive("dt_s", dt_s)
    F = np.eye(n)
    F[0:3, 3:6] = np.eye(3) * dt
    F[6:6 + ns, 6 + ns] = dt
    Q = np.zeros((n, n))
    S = np.asarray(accel_psd_ecef, dtype=float)
    Q[0:6, 0:6] = white_acceleration_q(dt, S if S.ndim else np.full(3, float(S)))
    Q[6:, 6:] = clock_q(dt, bias_psd_m2ps, drift_psd_m2ps3, ns, isb_psd_m2ps)
    return F, Q
