"""The Kalman filter, the EKF, the RTS smoother and the innovation gates (course_lib.kalman, floor 2b).

The equations are in the package's docstring (course_lib.kalman) and derived in
notebooks/09_kalman_filter.ipynb; the GNSS EKF (course_lib.kalman.gnss_filter) is built on these steps.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from .._validate import as_array, as_spd, as_vector
from ..process import clock_q, gnss_process_model, sym_psd, white_acceleration_q
from .. import robust
from ..robust import CauchyLike

__all__ = [
    "KalmanFilter", "ExtendedKalmanFilter", "rts_smoother", "RtsResult", "white_acceleration_q",
    "clock_q", "gnss_process_model", "chi2_gate", "robust_scales",
]


# ---- input checks --------------------------------------------------------------------------------

def _matrix(name: str, value, shape: tuple) -> np.ndarray:
    return as_array(name, value, shape=shape)


def _cholesky(S: np.ndarray):
    """The lower Cholesky factor of a symmetric positive-definite S (LAPACK potrf), None if S is not PD."""
    c, info = lapack.dpotrf(S, lower=1, clean=0)
    return c if info == 0 else None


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
    if isinstance(dof, bool) or int(dof) != dof or int(dof) < 1:
        raise ValueError(f"dof (degrees of freedom of the chi-square gate) must be a whole number >= 1, "
                         f"got {dof!r}")
    return float(chdtri(int(dof), 1.0 - p))


def robust_scales(y, S_diag, loss) -> np.ndarray:
    """Noise scale factors f_i = 1 / w(u_i) >= 1 of a robust update, u_i = y_i / sqrt(S_ii).

    Huber: max(1, |u|/k); Cauchy: 1 + (u/k)^2; robust.CauchyLike: max(1, u^2/k^2)."""
    u = np.asarray(y, dtype=float) / np.sqrt(np.asarray(S_diag, dtype=float))
    w = np.asarray(loss.weight(u), dtype=float)
    return 1.0 / np.maximum(w, 1e-300)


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
        self.accepted = None         # (m,) bool: components not gated and within the loss's width k
        self.scales = None           # (m,) noise scale factors of the last update (inf: gated out)
        self.iterations = 0          # relinearizations of the last update (iterated EKF)
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()

    @property
    def dim_x(self) -> int:
        return int(self.x.shape[0])

    def predict_to(self, x_pred, F, Q):
        """The predict step with the predicted state given: x^- = x_pred, P^- = F P^+ F^T + Q.
        (For models whose f(x) is computed outside, e.g. the GNSS EKF.) Returns (x, P)."""
        n = self.dim_x
        self.x = as_vector("x_pred", x_pred, n).copy()
        self.P = F @ self.P @ F.T + Q
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        return self.x, self.P

    def _gain(self, y, H, R, PHT, gate, loss):
        """(y, H, R, PHT, S, K, y^T S^-1 y) after the hard gate and the robust noise scaling; sets
        accepted / scales. R (m, m), or (m,) the variances of a diagonal R (then returned as (m,))."""
        S = H @ PHT
        m = y.shape[0]
        diag_R = R.ndim == 1
        if diag_R:
            S.flat[::m + 1] += R
        else:
            S += R
        scales = np.ones(m)
        S_ii = S.diagonal()
        keep = None
        if gate is not None:
            keep = y * y <= gate * S_ii           # y_i^2 / S_ii <= gate
            scales[~keep] = np.inf
        accepted = np.ones(m, bool) if keep is None else keep.copy()
        if loss is not None:
            kk = slice(None) if keep is None else keep
            f = robust_scales(y[kk], S_ii[kk], loss)
            scales[kk] = f
            # within the loss's width (|u| <= k): Huber and CauchyLike leave R as it is there,
            # Cauchy scales it by at most 2 (a weight of 1/2 or more)
            accepted[kk] = (f == 1.0) | (y[kk] ** 2 <= loss.k ** 2 * S_ii[kk])
        self.scales = scales
        self.accepted = accepted
        if keep is not None and not keep.all():
            y, H, PHT = y[keep], H[keep], PHT[:, keep]
            R = R[keep] if diag_R else R[np.ix_(keep, keep)]
            S = S[np.ix_(keep, keep)]
        f = scales if keep is None else scales[keep]
        if loss is not None and np.any(f != 1.0):
            if diag_R:
                S.flat[::y.shape[0] + 1] += R * (f - 1.0)
                R = R * f
            else:
                d = np.sqrt(f)
                R_scaled = R * d[:, None] * d[None, :]
                S = S + (R_scaled - R)
                R = R_scaled
        if y.shape[0] == 0:
            return y, H, R, PHT, S, np.zeros((self.dim_x, 0)), np.nan
        c = _cholesky(S)
        if c is None:
            raise ValueError("innovation covariance S = H P H^T + R is not positive definite "
                             f"(smallest eigenvalue {np.linalg.eigvalsh(0.5 * (S + S.T)).min():.3g}): "
                             "check that R is a covariance and P has not lost definiteness")
        X, _ = lapack.dpotrs(c, np.column_stack([PHT.T, y]), lower=1)   # S^-1 [H P, y]
        return y, H, R, PHT, S, X[:, :-1].T, float(y @ X[:, -1])

    def update_innovation(self, y, H, R, *, gate: float | None = None, loss=None):
        """The update step from an innovation y (m,) with Jacobian H (m, n) and noise R (m, m)
        (or (m,): the variances of a diagonal R).

        gate: hard chi-square gate (components with y_i^2 / S_ii > gate are left out); loss: a
        course_lib.robust.Loss (or its name) scaling each component's noise by 1 / w(u_i),
        u_i = y_i / sqrt(S_ii). After the call: K, y, S (of the components used), nis, accepted
        (components at full weight), scales (1 / w; inf where gated out). Returns (x, P)."""
        loss = robust.kernel(loss)
        H = np.asarray(H, float)
        y, H, R, PHT, S, K, nis = self._gain(np.asarray(y, float), H, np.asarray(R, float), self.P @ H.T, gate, loss)
        if y.shape[0] == 0:
            self.K, self.y, self.S, self.nis = K, y, S, np.nan
            self.x_post, self.P_post = self.x.copy(), self.P.copy()
            return self.x, self.P
        self.nis = nis
        self.x = self.x + K @ y
        I_KH = self._I - K @ H
        KR = K * R if R.ndim == 1 else K @ R
        self.P = I_KH @ self.P @ I_KH.T + KR @ K.T
        self.K, self.y, self.S = K, y, S
        self.iterations = 1
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        return self.x, self.P

    @staticmethod
    def _robustness(gate, gate_mode, loss, loss_k):
        """(hard gate, loss) from the legacy gate / gate_mode and the shared loss / loss_k."""
        loss = robust.kernel(loss, loss_k)
        if gate is not None and _gate_mode(gate_mode) == "inflate":
            if loss is not None:
                raise ValueError("gate_mode='inflate' is the CauchyLike loss: give either it or loss=, not both")
            return None, CauchyLike(k=float(np.sqrt(gate)))
        return gate, loss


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
        self.Q = np.zeros((n, n)) if Q is None else sym_psd("Q", Q, n)
        self.H = None if H is None else _matrix("H", H, (None, n))
        m = self.H.shape[0] if self.H is not None else (np.shape(R)[0] if np.ndim(R) else 1)
        self.R = None if R is None else sym_psd("R", R, m)
        self.B = None if B is None else as_array("B", B, ndim=2)

    def predict(self, u=None, F=None, Q=None, B=None):
        """x^- = F x^+ (+ B u),  P^- = F P^+ F^T + Q. Returns (x, P)."""
        n = self.dim_x
        F = self.F if F is None else _matrix("F", F, (n, n))
        Q = self.Q if Q is None else sym_psd("Q", Q, n)
        x = F @ self.x
        if u is not None:
            B = self.B if B is None else as_array("B", B, ndim=2)
            if B is None:
                raise ValueError("a control input u needs a control matrix B")
            u = as_vector("u", u, B.shape[1])
            if B.shape[0] != n:
                raise ValueError(f"B must have {n} rows, got shape {B.shape}")
            x = x + B @ u
        return self.predict_to(x, F, Q)

    def update(self, z, H=None, R=None, gate: float | None = None, gate_mode: str = "reject", *,
               loss=None, loss_k: float | None = None):
        """y = z - H x^-, S = H P^- H^T + R, K = P^- H^T S^-1, x^+ = x^- + K y,
        P^+ = (I - K H) P^- (I - K H)^T + K R K^T. Returns (x, P).

        z (m,) measurement; H (m, n) and R (m, m) override the stored ones for this call.
        gate: optional threshold on each component's y_i^2 / S_ii (see chi2_gate); gate_mode
        "reject" leaves the components above it out, "inflate" is the CauchyLike loss of width
        sqrt(gate). loss / loss_k: a robust loss (course_lib.robust, or its name) scaling each
        component's noise by 1 / w(u_i). The components kept at full weight are in `accepted`.
        """
        n = self.dim_x
        H = self.H if H is None else _matrix("H", H, (None, n))
        if H is None:
            raise ValueError("update needs a measurement matrix H (none stored, none given)")
        m = H.shape[0]
        z = as_vector("z", z, m)
        R = self.R if R is None else sym_psd("R", R, m)
        if R is None or R.shape != (m, m):
            raise ValueError(f"R must have shape ({m}, {m}) to match H, got {None if R is None else R.shape}")
        g, loss = self._robustness(gate, gate_mode, loss, loss_k)
        return self.update_innovation(z - H @ self.x, H, R, gate=g, loss=loss)


class ExtendedKalmanFilter(_GaussianFilter):
    """Extended Kalman filter: x_k = f(x_{k-1}) + w_k,  z_k = h(x_k) + v_k.

    predict: x^- = f(x^+), P^- = F P^+ F^T + Q with F = df/dx at x^+.
    update:  y = z - h(x^-), H = dh/dx at x^-, then the same K, S and Joseph-form update as the KF;
    with iterations > 1 the iterated EKF (relinearized at each new estimate within the update).
    Attributes as KalmanFilter (x, P, F, Q, H, R, K, y, S, nis). Derived in
    notebooks/09_kalman_filter.ipynb; the GNSS EKF (course_lib.kalman.gnss_filter) is built on it.
    """

    def __init__(self, x0, P0, Q=None, R=None):
        super().__init__(x0, P0)
        n = self.dim_x
        self.Q = np.zeros((n, n)) if Q is None else sym_psd("Q", Q, n)
        self.R = None if R is None else sym_psd("R", R, np.shape(R)[0] if np.ndim(R) else 1)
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
        Q = self.Q if Q is None else sym_psd("Q", Q, n)
        x_new = F @ self.x if f is None else as_vector("f(x)", f(self.x), n)
        self.F = F
        return self.predict_to(x_new, F, Q)

    def _linearize(self, x, z, h, H, residual):
        """(innovation y = z - h(x), or residual(z, h(x)), and H at x) for the model h (optional Jacobian H)."""
        n = self.dim_x
        out = h(x)
        if H is None:
            if not (isinstance(out, tuple) and len(out) == 2):
                raise ValueError("with H=None, h(x) must return (z_hat, H)")
            z_hat, Hx = out
        else:
            z_hat = out
            Hx = H(x) if callable(H) else H
        Hx = _matrix("H", np.atleast_2d(Hx), (None, n))
        m = Hx.shape[0]
        z_hat = as_vector("h(x)", z_hat, m)
        z = as_vector("z", z, m)
        y = z - z_hat if residual is None else as_vector("residual(z, h(x))", residual(z, z_hat), m)
        return y, Hx

    def update(self, z, h, H=None, R=None, gate: float | None = None, gate_mode: str = "reject",
               residual=None, *, loss=None, loss_k: float | None = None, iterations: int = 1,
               xtol: float = 1e-6):
        """y = z - h(x^-) (or residual(z, h(x^-))), H = dh/dx at x^-, Joseph-form update.

        h: callable x -> z_hat (m,); if H is None, h must return (z_hat, H) (a model that gives its
        Jacobian with its prediction, as course_lib.gnss.pseudorange does). H: (m, n) matrix or
        callable x -> (m, n). R: (m, m) (None: the stored R). gate, gate_mode, loss, loss_k: as
        KalmanFilter.update.
        iterations > 1: the iterated EKF. From x_0 = x^-, each pass linearizes at x_i,
            y_i = z - h(x_i) - H_i (x^- - x_i),  x_{i+1} = x^- + K_i y_i   (K_i from H_i, P^-, R),
        which is Gauss-Newton on the update's MAP cost; the robust weights are recomputed from y_i.
        It stops when ||x_{i+1} - x_i|| <= xtol or after `iterations` passes (self.iterations says
        how many); P^+ uses the last K_i, H_i. Returns (x, P).
        """
        n_iter = int(iterations)
        if n_iter < 1:
            raise ValueError(f"iterations must be at least 1, got {iterations!r}")
        R_in = R
        g, loss = self._robustness(gate, gate_mode, loss, loss_k)
        x_prior = self.x.copy()
        x_i = x_prior
        done = 0
        for it in range(n_iter):
            y, Hx = self._linearize(x_i, z, h, H, residual)
            m = Hx.shape[0]
            R = self.R if R_in is None else sym_psd("R", R_in, m)
            if R is None or R.shape != (m, m):
                raise ValueError(f"R must have shape ({m}, {m}) to match H, got {None if R is None else R.shape}")
            if it:
                y = y - Hx @ (x_prior - x_i)
            self.x = x_prior.copy()
            self.H = Hx
            self.update_innovation(y, Hx, R, gate=g, loss=loss)
            done = it + 1
            step = float(np.linalg.norm(self.x - x_i))
            x_i = self.x.copy()
            if n_iter > 1 and step <= xtol:
                break
            if it + 1 < n_iter:
                self.P = self.P_prior.copy()
        self.iterations = done
        return self.x, self.P


# ---- Rauch-Tung-Striebel smoother ---------------------------------------------------------------

@dataclass
class RtsResult:
    """Smoothed states x (N, n) and their covariances cov (N, n, n) (also as P), smoother gains
    G (N, n, n) (G[-1] = 0), and the one-step predictions x_pred[k] = F_k x_k,
    P_pred[k] = F_k P_k F_k^T + Q_k (k < N-1)."""

    x: np.ndarray
    cov: np.ndarray
    G: np.ndarray
    x_pred: np.ndarray
    P_pred: np.ndarray

    @property
    def P(self) -> np.ndarray:
        """The smoothed covariances (the lecture's symbol; the same array as cov)."""
        return self.cov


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
    return RtsResult(x=x, cov=P, G=G, x_pred=x_pred, P_pred=P_pred)
