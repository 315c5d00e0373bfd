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
  chi2_gate                             innovation gate: a chi-square quantile for y_i^2 / S_ii
  rts_smoother                          Rauch-Tung-Striebel fixed-interval smoother
  white_acceleration_q, clock_q         process-noise matrices derived from continuous PSDs
  gnss_process_model                    F, Q of the GNSS EKF (constant velocity + clock)
  gnss_ekf, GnssEkfResult               the GNSS EKF of the course (pseudorange + Doppler), used
                                        by notebooks 09, 11, 13 and 14 and benchmarks/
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


def _spd_inverse(S: np.ndarray):
    """S^-1 of a symmetric positive-definite S by Cholesky (LAPACK potrf + potri), None if S is not PD."""
    from scipy.linalg import lapack

    c, info = lapack.dpotrf(S, lower=1, clean=0)
    if info != 0:
        return None
    inv, info = lapack.dpotri(c, lower=1)
    if info != 0:
        return None
    low = np.tril(inv)
    return low + np.tril(low, -1).T


def _gate_mode(mode: str) -> str:
    if mode not in ("reject", "inflate"):
        raise ValueError(f"gate_mode must be 'reject' or 'inflate', got {mode!r}")
    return mode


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

    def _update(self, y: np.ndarray, H: np.ndarray, R: np.ndarray, gate: float | None = None,
                gate_mode: str = "reject"):
        """Kalman update with innovation y (m,), Jacobian H (m, n), noise R (m, m).

        With `gate` g, each component's normalized innovation y_i^2 / S_ii (chi-square with one
        degree of freedom, from the prior S) is tested against g. gate_mode "reject": components
        above g are left out. "inflate": their noise is scaled, R_ij <- R_ij sqrt(f_i f_j) with
        f_i = max(1, y_i^2 / (g S_ii)), so they still count, with a weight that falls as the
        innovation grows (a Huber-like robust update; hard rejection can lock a filter whose
        prior is wrong out of the very measurements that would correct it).
        """
        PHT = self.P @ H.T
        S = H @ PHT + R
        if gate is not None and gate_mode == "inflate":
            f = np.maximum(1.0, y * y / (gate * np.diag(S)))
            self.accepted = f == 1.0
            if not self.accepted.all():
                d = np.sqrt(f)
                R_inflated = R * d[:, None] * d[None, :]
                S = S + (R_inflated - R)
                R = R_inflated
        elif gate is not None:
            keep = y * y <= gate * np.diag(S)      # y_i^2 / S_ii <= gate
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
        S_inv = _spd_inverse(S)
        if S_inv is None:
            raise ValueError("innovation covariance S = H P H^T + R is not positive definite "
                             f"(smallest eigenvalue {np.linalg.eigvalsh(0.5 * (S + S.T)).min():.3g}): "
                             "check that R is a covariance and P has not lost definiteness")
        K = PHT @ S_inv
        self.nis = float(y @ S_inv @ y)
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
        m = self.H.shape[0] if self.H is not None else (np.shape(R)[0] if np.ndim(R) else 1)
        self.R = None if R is None else _sym_psd("R", R, m)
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

    def update(self, z, H=None, R=None, gate: float | None = None, gate_mode: str = "reject"):
        """y = z - H x^-, S = H P^- H^T + R, K = P^- H^T S^-1, x^+ = x^- + K y,
        P^+ = (I - K H) P^- (I - K H)^T + K R K^T. Returns (x, P).

        z (m,) measurement; H (m, n) and R (m, m) override the stored ones for this call.
        gate: optional threshold on each component's y_i^2 / S_ii (see chi2_gate); gate_mode
        "reject" leaves the components above it out, "inflate" down-weights them. The components
        kept are in `accepted`.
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
        return self._update(z - H @ self.x, H, R, gate, _gate_mode(gate_mode))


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

    def update(self, z, h, H=None, R=None, gate: float | None = None, gate_mode: str = "reject",
               residual=None):
        """y = z - h(x^-) (or residual(z, h(x^-))), H = dh/dx at x^-, Joseph-form update.

        h: callable x -> z_hat (m,); if H is None, h must return (z_hat, H) (a model that gives its
        Jacobian with its prediction, as course_lib.gnss.pseudorange does). H: (m, n) matrix or
        callable x -> (m, n). R: (m, m) (None: the stored R). gate, gate_mode: as
        KalmanFilter.update. Returns (x, P).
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
        return self._update(y, H, R, gate, _gate_mode(gate_mode))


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


# ---- the GNSS EKF of the course ------------------------------------------------------------------

_STATUS = ("no fix", "init", "update", "predict", "reinit")


@dataclass
class GnssEkfResult:
    """Per-epoch output of gnss_ekf (N epochs, state [p (3), v (3), b_1..b_ns, d], n = 7 + ns).

    x (N, n), P (N, n, n): state and covariance after each epoch's update (NaN before the first fix)
    status (N,): "no fix" (not initialised yet), "init" (first fix from WLS), "update" (at least
        one measurement used), "predict" (none usable or all gated out), "reinit" (restarted from
        WLS after the filter lost lock)
    n_pr_used, n_pr_rejected, n_prr_used, n_prr_rejected (N,): pseudoranges and rates that passed
        the gate / failed it (left out with gating "reject", down-weighted with "inflate")
    clock_reset (N,) bool: a receiver clock jump was detected and absorbed at that epoch
    F, Q (N, n, n): transition and process noise that predicted epoch k from epoch k-1 (NaN where
        the state was (re)initialised), what rts_smoother needs
    systems (ns,): constellation codes of the clock biases, in state order; config: the settings.
    """

    t_s: np.ndarray
    x: np.ndarray
    P: np.ndarray
    status: np.ndarray
    n_pr_used: np.ndarray
    n_pr_rejected: np.ndarray
    n_prr_used: np.ndarray
    n_prr_rejected: np.ndarray
    clock_reset: np.ndarray
    F: np.ndarray
    Q: np.ndarray
    systems: np.ndarray
    config: dict = field(default_factory=dict)

    @property
    def n_systems(self) -> int:
        return int(self.systems.shape[0])

    @property
    def pos_ecef_m(self) -> np.ndarray:
        return self.x[:, 0:3]

    @property
    def vel_ecef_mps(self) -> np.ndarray:
        return self.x[:, 3:6]

    @property
    def clock_bias_m(self) -> np.ndarray:
        return self.x[:, 6:6 + self.n_systems]

    @property
    def clock_drift_mps(self) -> np.ndarray:
        return self.x[:, 6 + self.n_systems]

    @property
    def P_pos_ecef_m2(self) -> np.ndarray:
        return self.P[:, 0:3, 0:3]

    def smooth(self) -> "GnssEkfResult":
        """Rauch-Tung-Striebel smoothing of this run (each stretch between (re)initialisations)."""
        x, P = self.x.copy(), self.P.copy()
        starts = np.flatnonzero(np.isin(self.status, ("init", "reinit")))
        ends = np.append(starts[1:], self.x.shape[0])
        for a, b in zip(starts, ends):
            if b - a > 1:
                sm = rts_smoother(self.x[a:b], self.P[a:b], self.F[a + 1:b], self.Q[a + 1:b])
                x[a:b], P[a:b] = sm.x, sm.P
        return GnssEkfResult(self.t_s, x, P, self.status, self.n_pr_used, self.n_pr_rejected,
                             self.n_prr_used, self.n_prr_rejected, self.clock_reset, self.F, self.Q,
                             self.systems, {**self.config, "smoothed": True})


def _accel_psd_ecef(pos_ecef_m, psd_h: float, psd_v: float) -> np.ndarray:
    """White-acceleration PSD given in ENU (horizontal, vertical) rotated to ECEF: R^T S_enu R."""
    from .geodesy import ecef_to_lla, rot_enu_ecef

    lla = ecef_to_lla(pos_ecef_m)
    R = rot_enu_ecef(lla[0], lla[1])
    return R.T @ np.diag([psd_h, psd_h, psd_v]) @ R


GATINGS = (None, "reject", "inflate")


def gnss_ekf(meas, *, use_doppler: bool = True, gating: str | None = "inflate",
             gate_probability: float = 0.95,
             accel_psd_h_m2ps3: float = 0.5, accel_psd_v_m2ps3: float = 0.1,
             clock_bias_psd_m2ps: float = 1.0, clock_drift_psd_m2ps3: float = 1.0,
             isb_psd_m2ps: float = 1e-4,
             q_scale: float = 1.0, r_scale: float = 1.0,
             clock_jump_m: float = 1000.0, reinit_after: int = 5,
             init_sigma_vel_mps: float = 30.0, init_sigma_drift_mps: float = 100.0,
             init_sigma_isb_m: float = 1e4, init_sigma_floor_m: float = 0.0) -> GnssEkfResult:
    """The GNSS EKF of the course: pseudorange (and Doppler) updates on a constant-velocity model.

    State (contract order) x = [p (ECEF m, 3), v (ECEF m/s, 3), b_1..b_ns (m), d (m/s)] with one
    clock bias per constellation in `meas.systems` and one common clock drift.

    Process model (gnss_process_model): p += v dt, b_s += d dt; Q from a white acceleration of PSD
    accel_psd_h (East, North) and accel_psd_v (Up) [m^2/s^3] rotated to ECEF at the first fix, and
    the clock model of clock_q (bias PSD S_b [m^2/s], drift PSD S_d [m^2/s^3], inter-system bias
    PSD [m^2/s]); Q is multiplied by q_scale. Defaults: 0.5 m^2/s^3 horizontally (a velocity
    random walk of 0.7 m/s per sqrt(s): a car in town), 0.1 vertically; S_b = S_d = 1, far above a
    TCXO (S_b ~ 0.01, S_d ~ 0.04): a loose clock also suits phones, whose clocks wander.

    Measurement models (course_lib.gnss): pseudorange h = r(p) + b_sys with the Sagnac term,
    H = [J_pos, 0, e_sys, 0]; pseudorange rate h = (v_sat - v).u + Sagnac + d,
    H = [J_pos, J_vel, 0, 1]. R = r_scale * diag(sigma_pr_m^2, sigma_prr_mps^2) from `meas`.
    All pseudoranges and rates of an epoch form one update.

    Robustness:
      gating: each measurement's normalized innovation y_i^2 / S_ii is compared with the
        chi-square quantile chi2_gate(gate_probability). "inflate" (default) scales the noise of
        a measurement above the gate by y_i^2 / (g S_ii), so NLOS-biased pseudoranges count little
        but a filter whose prior is off is still pulled back; "reject" leaves them out (the
        classic chi-square gate); None uses everything as it is.
      clock jumps: if the median pseudorange innovation of a constellation exceeds clock_jump_m,
        that bias is moved by the median and its variance increased by its square before the update
        (receivers steer their clock by whole milliseconds, 300 km).
      if every pseudorange of `reinit_after` consecutive epochs is gated, the filter restarts from
        WLS (status "reinit").
    Initialisation: the first epoch that course_lib.gnss.wls_epoch can solve gives p, b and their
    WLS covariance (position variances raised by init_sigma_floor_m^2); velocity and drift start
    at 0 with init_sigma_vel_mps, init_sigma_drift_mps and the Doppler update of that epoch gives
    them; a constellation absent at that epoch starts at the mean bias of the others with
    init_sigma_isb_m.

    Works on any GnssMeasurements (epochs with few or no satellites only predict). Derived and
    compared with WLS in notebooks/09_kalman_filter.ipynb; the same filter runs in notebooks 13, 14.
    """
    from . import gnss

    if not isinstance(meas, gnss.GnssMeasurements):
        raise TypeError(f"meas must be a course_lib.gnss.GnssMeasurements, got {type(meas).__name__}")
    if gating not in GATINGS:
        raise ValueError(f"gating must be one of {GATINGS}, got {gating!r}")
    q_scale, r_scale = positive("q_scale", q_scale), positive("r_scale", r_scale)
    clock_jump_m = positive("clock_jump_m", clock_jump_m)
    for name, v in (("accel_psd_h_m2ps3", accel_psd_h_m2ps3), ("accel_psd_v_m2ps3", accel_psd_v_m2ps3),
                    ("init_sigma_vel_mps", init_sigma_vel_mps), ("init_sigma_drift_mps", init_sigma_drift_mps),
                    ("init_sigma_isb_m", init_sigma_isb_m)):
        positive(name, v)
    if int(reinit_after) < 1:
        raise ValueError(f"reinit_after must be at least 1 epoch, got {reinit_after!r}")
    gate = chi2_gate(gate_probability) if gating is not None else None
    t = meas.t_s
    N = meas.n_epochs
    if N > 1 and np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0)) + 1
        raise ValueError(f"meas.t_s must increase strictly; epoch {k} is at {t[k]!r} s after {t[k - 1]!r} s")
    systems = meas.systems
    ns = int(systems.shape[0])
    if ns == 0:
        raise ValueError("meas has no measurement rows: nothing to filter")
    n = 7 + ns
    i_b, i_d = 6 + np.arange(ns), 6 + ns
    sys_idx = np.searchsorted(systems, meas.system)
    ok_sv = np.all(np.isfinite(meas.pos_sv_ecef_m), axis=1)
    ok_pr_all = np.isfinite(meas.pr_m) & ok_sv
    ok_prr_all = (np.isfinite(meas.prr_mps) & ok_sv & np.all(np.isfinite(meas.vel_sv_ecef_mps), axis=1)
                  if use_doppler else np.zeros(meas.n_rows, bool))
    var_pr = r_scale * meas.sigma_pr_m ** 2
    var_prr = r_scale * meas.sigma_prr_mps ** 2
    pr, prr, pos_sv, vel_sv = meas.pr_m, meas.prr_mps, meas.pos_sv_ecef_m, meas.vel_sv_ecef_mps
    rows_pr, rows_prr = np.flatnonzero(ok_pr_all), np.flatnonzero(ok_prr_all)
    edges_pr = np.searchsorted(meas.epoch[rows_pr], np.arange(N + 1))     # rows of epoch k:
    edges_prr = np.searchsorted(meas.epoch[rows_prr], np.arange(N + 1))   # edges[k]:edges[k+1]

    X = np.full((N, n), np.nan)
    PP = np.full((N, n, n), np.nan)
    FF = np.full((N, n, n), np.nan)
    QQ = np.full((N, n, n), np.nan)
    status = np.full(N, "no fix", dtype=object)
    counts = np.zeros((4, N), dtype=np.int64)
    clock_reset = np.zeros(N, bool)
    settings = dict(use_doppler=use_doppler, gating=gating, gate_probability=gate_probability,
                    accel_psd_h_m2ps3=accel_psd_h_m2ps3, accel_psd_v_m2ps3=accel_psd_v_m2ps3,
                    clock_bias_psd_m2ps=clock_bias_psd_m2ps, clock_drift_psd_m2ps3=clock_drift_psd_m2ps3,
                    isb_psd_m2ps=isb_psd_m2ps, q_scale=q_scale, r_scale=r_scale,
                    clock_jump_m=clock_jump_m, reinit_after=int(reinit_after),
                    init_sigma_floor_m=init_sigma_floor_m)

    def update(ekf, k, with_pr=True):
        """One EKF update with the pseudoranges (if with_pr) and rates of epoch k; returns
        (pseudoranges available, pseudoranges accepted)."""
        x = ekf.x
        r_pr = rows_pr[edges_pr[k]:edges_pr[k + 1]] if with_pr else rows_pr[:0]
        r_prr = rows_prr[edges_prr[k]:edges_prr[k + 1]]
        m1, m2 = r_pr.shape[0], r_prr.shape[0]
        if m1 + m2 == 0:
            return 0, 0
        H = np.zeros((m1 + m2, n))
        y = np.empty(m1 + m2)
        if m1:
            s_pr = sys_idx[r_pr]
            rho, J = gnss.pseudorange(x[0:3], x[i_b][s_pr], pos_sv[r_pr])
            y[:m1] = pr[r_pr] - rho
            if np.abs(y[:m1]).max() > clock_jump_m:
                for s in range(ns):             # a clock jump moves every pseudorange of the system
                    sel = s_pr == s
                    med = float(np.median(y[:m1][sel])) if sel.any() else 0.0
                    if abs(med) > clock_jump_m:
                        ekf.x[i_b[s]] += med
                        ekf.P[i_b[s], i_b[s]] += med ** 2
                        y[:m1][sel] -= med
                        clock_reset[k] = True
            H[:m1, 0:3] = J
            H[np.arange(m1), i_b[s_pr]] = 1.0
        if m2:
            rate, Jp, Jv = gnss.pseudorange_rate(x[0:3], x[3:6], x[i_d], pos_sv[r_prr], vel_sv[r_prr])
            y[m1:] = prr[r_prr] - rate
            H[m1:, 0:3] = Jp
            H[m1:, 3:6] = Jv
            H[m1:, i_d] = 1.0
        R = np.diag(np.concatenate([var_pr[r_pr], var_prr[r_prr]]))
        ekf._update(y, H, R, gate, gating)
        acc = ekf.accepted
        n_pr_ok, n_prr_ok = int(acc[:m1].sum()), int(acc[m1:].sum())
        counts[:, k] += (n_pr_ok, m1 - n_pr_ok, n_prr_ok, m2 - n_prr_ok)
        return m1, n_pr_ok

    ekf = None
    S_acc = None
    model_cache: dict = {}
    n_lost = 0
    for k in range(N):
        if ekf is None or n_lost >= reinit_after:
            init = _first_fix(meas, k, systems, init_sigma_vel_mps, init_sigma_drift_mps,
                              init_sigma_isb_m, init_sigma_floor_m)
            if init is not None:
                status[k] = "init" if ekf is None else "reinit"
                ekf = ExtendedKalmanFilter(*init)
                S_acc = _accel_psd_ecef(ekf.x[0:3], accel_psd_h_m2ps3, accel_psd_v_m2ps3)
                model_cache.clear()
                n_lost = 0
                update(ekf, k, with_pr=False)    # the pseudoranges are in the WLS fix already
                X[k], PP[k] = ekf.x, ekf.P
                continue
            if ekf is None:
                continue
        _gnss_predict(ekf, t[k] - t[k - 1], model_cache, ns, S_acc, settings, q_scale, FF, QQ, k)
        m_pr, m_pr_ok = update(ekf, k)
        status[k] = "update" if counts[0, k] + counts[2, k] else "predict"
        n_lost = n_lost + 1 if (m_pr and not m_pr_ok) else 0
        X[k], PP[k] = ekf.x, ekf.P

    return GnssEkfResult(t_s=t.copy(), x=X, P=PP, status=status.astype(str), n_pr_used=counts[0],
                         n_pr_rejected=counts[1], n_prr_used=counts[2], n_prr_rejected=counts[3],
                         clock_reset=clock_reset, F=FF, Q=QQ, systems=systems.copy(), config=settings)


def _gnss_predict(ekf, dt, cache, ns, S_acc, settings, q_scale, FF, QQ, k):
    """Predict with the constant-velocity + clock model (F, Q cached per dt: 1 Hz data reuse one)."""
    key = round(float(dt), 9)
    if key not in cache:
        F, Q = gnss_process_model(dt, ns, S_acc, settings["clock_bias_psd_m2ps"],
                                  settings["clock_drift_psd_m2ps3"], settings["isb_psd_m2ps"])
        cache[key] = (F, q_scale * Q)
    F, Q = cache[key]
    FF[k], QQ[k] = F, Q
    return ekf._predict(F @ ekf.x, F, Q)


def _first_fix(meas, k, systems, sigma_vel, sigma_drift, sigma_isb, sigma_floor):
    """(x0, P0) at epoch k from course_lib.gnss.wls_epoch, or None when epoch k is not solvable.

    Position and the biases of the constellations seen come with the WLS covariance (position
    variances raised by sigma_floor^2); a constellation not seen starts at the mean of the others
    with sigma_isb; velocity and drift start at 0 with sigma_vel, sigma_drift (the Doppler update
    of the same epoch then gives them).
    """
    from . import gnss

    ns = systems.shape[0]
    n = 7 + ns
    try:
        fix = gnss.wls_epoch(meas, k)
    except gnss.GnssEpochError:
        return None
    x0 = np.zeros(n)
    P0 = np.zeros((n, n))
    seen = 6 + np.searchsorted(systems, fix.systems)
    idx = np.r_[0:3, seen]
    x0[idx] = fix.x
    P0[np.ix_(idx, idx)] = fix.Sigma_x
    missing = np.setdiff1d(6 + np.arange(ns), seen)
    x0[missing] = np.mean(fix.x[3:])
    P0[missing, missing] = sigma_isb ** 2
    P0[0:3, 0:3] += np.eye(3) * sigma_floor ** 2
    P0[3:6, 3:6] = np.eye(3) * sigma_vel ** 2
    P0[6 + ns, 6 + ns] = sigma_drift ** 2
    return x0, P0
