"""IMU preintegration on the manifold (Forster, Carlone, Dellaert & Scaramuzza, T-RO 2017) (floor 2b).

Follows Forster et al. (2017) and GTSAM's TangentPreintegration; tested against GTSAM in
tests/test_preintegration.py and used by the GNSS/INS factor graph (course_lib.gnss_ins_graph).

Between two states i and j the IMU samples (f_k, w_k, dt_k), k = i..j-1, are summarised once, in
the body frame of state i, independently of the states themselves:

    Delta R_ij = prod_k Exp((w_k - b_g) dt_k)
    Delta v_ij = sum_k Delta R_ik (f_k - b_a) dt_k
    Delta p_ij = sum_k [Delta v_ik dt_k + 1/2 Delta R_ik (f_k - b_a) dt_k^2]

so that re-linearising the graph never re-integrates the 100 Hz samples: a change of the bias
estimate is applied to first order through the bias Jacobians d Delta / d b (Forster's eq. 44),
and the states enter only in the prediction (navigation frame n, gravity g_n, Delta t_ij):

    R_j = R_i Delta R_ij
    v_j = v_i + g_n Delta t_ij + R_i Delta v_ij
    p_j = p_i + v_i Delta t_ij + 1/2 g_n Delta t_ij^2 + R_i Delta p_ij

Two forms of the increment, the same to first order in dt:
  * form="tangent" (GTSAM's default, TangentPreintegration): the rotation is carried as
    theta = Log(Delta R) and integrated exactly in the tangent space, theta+ = theta +
    J_r(theta)^-1 w dt; Delta v and Delta p use Exp(theta) of the start of the sample. The bias
    correction is linear in (theta, Delta p, Delta v).
  * form="manifold" (Forster's paper, GTSAM's ManifoldPreintegration): Delta R+ = Delta R Exp(w dt),
    Forster's eq. 24-26; the bias correction of the rotation is Delta R Exp(dR/db_g delta b_g).

The covariance Sigma of the increment's error [delta theta, delta p, delta v] (9 x 9) is propagated
from the continuous-time noise densities (white accelerometer and gyro noise, optional integration
noise on the position) as a Kalman prediction, Sigma+ = A Sigma A^T + B Q_a/dt B^T + C Q_g/dt C^T
(+ Q_int dt on the position block). With bias random walks (``combined=True``) the state is
15-dimensional [theta, p, v, b_a, b_g] as in GTSAM's PreintegratedCombinedMeasurements.

Rotating-Earth terms: the increments are body-frame quantities and contain none. The prediction
includes, as GTSAM's ``PreintegrationParams`` does, a constant navigation-frame gravity vector
(``gravity_n_mps2``, e.g. normal gravity at the origin's latitude and height, course_lib.imu) and the
rotation of the navigation frame at a constant rate (``omega_coriolis_n_radps``: the Earth rate
Omega [0, cos L, sin L] for an Earth-fixed ENU frame), integrated exactly over Delta t_ij as GTSAM
4.3's NavState::predictPIM does: the velocity is lifted to v + Omega x p, flown, turned by
Exp(-Omega Delta t) with gravity integrated in the turning frame, and projected back; to first order
this is the Coriolis correction -2 Omega x v Delta t (velocity), -Omega x v Delta t^2 (position),
-Omega Delta t (rotation), and it also carries the centrifugal term. Not included:
the transport rate (zero in an Earth-fixed frame) and the turn of gravity across the tangent plane
(about 1.6e-7 g per metre from the origin: 314 ug after 2 km); course_lib.ins has both.

Shapes and units: specific force f [m/s^2] and angular rate w [rad/s] in the body frame (3,),
dt [s]; rotations as 3 x 3 matrices C_b^n (ZYX Euler angles at the kit's interfaces:
course_lib.rotations.R_from_rpy / rpy_from_R).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._validate import as_array, as_vector
from .rotations import skew, skew_stack, so3_exp, so3_log, so3_right_jacobian

FORMS = ("tangent", "manifold")
_I3 = np.eye(3)


def _matrix3(name: str, value, scalar_ok: bool = True) -> np.ndarray:
    """A 3 x 3 covariance from a scalar variance, a (3,) diagonal or a (3, 3) matrix."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0 and scalar_ok:
        a = float(a) * _I3
    elif a.shape == (3,):
        a = np.diag(a)
    a = as_array(name, a, shape=(3, 3))
    if not np.allclose(a, a.T) or np.any(np.linalg.eigvalsh(0.5 * (a + a.T)) < 0):
        raise ValueError(f"{name} must be a symmetric positive semi-definite 3 x 3 covariance")
    return a


@dataclass(frozen=True)
class PreintegrationParams:
    """The IMU model of the preintegration, in GTSAM's units (continuous-time densities squared).

    accel_cov: Q_a, white accelerometer noise density squared [(m/s^2)^2 / Hz] (scalar, (3,) or 3 x 3);
      an accelerometer velocity random walk of sigma [m/s/sqrt(s)] gives sigma^2.
    gyro_cov: Q_g, white gyro noise density squared [(rad/s)^2 / Hz].
    integration_cov: Q_int, a small extra noise on the position increment [m^2 / s] (GTSAM's
      integrationCovariance; 0 by default).
    accel_bias_rw_cov, gyro_bias_rw_cov: bias random-walk densities squared [(m/s^2)^2 / s],
      [(rad/s)^2 / s] for the 15-state (combined) covariance.
    gravity_n_mps2: g in the navigation frame (3,) [m/s^2]; ENU: [0, 0, -g].
    omega_coriolis_n_radps: angular rate of the navigation frame w.r.t. inertial space (3,) [rad/s]
      for the first-order Coriolis correction of the prediction (zero: none).
    """

    accel_cov: object
    gyro_cov: object
    integration_cov: object = 0.0
    accel_bias_rw_cov: object = 0.0
    gyro_bias_rw_cov: object = 0.0
    gravity_n_mps2: object = (0.0, 0.0, -9.80665)
    omega_coriolis_n_radps: object = (0.0, 0.0, 0.0)

    def __post_init__(self):
        for name in ("accel_cov", "gyro_cov", "integration_cov", "accel_bias_rw_cov", "gyro_bias_rw_cov"):
            object.__setattr__(self, name, _matrix3(name, getattr(self, name)))
        object.__setattr__(self, "gravity_n_mps2", as_vector("gravity_n_mps2", self.gravity_n_mps2, 3))
        object.__setattr__(self, "omega_coriolis_n_radps",
                           as_vector("omega_coriolis_n_radps", self.omega_coriolis_n_radps, 3))

    @classmethod
    def from_densities(cls, *, sigma_accel_mps2_rthz: float, sigma_gyro_radps_rthz: float,
                       sigma_accel_bias_rw: float = 0.0, sigma_gyro_bias_rw: float = 0.0,
                       sigma_integration_m: float = 0.0, g_mps2: float = 9.80665,
                       omega_coriolis_n_radps=(0.0, 0.0, 0.0)) -> "PreintegrationParams":
        """From 1-sigma densities: accelerometer [m/s^2/sqrt(Hz)], gyro [rad/s/sqrt(Hz)], bias random
        walks [m/s^2/sqrt(s)], [rad/s/sqrt(s)], integration [m/sqrt(s)]; ENU gravity [0, 0, -g]."""
        return cls(accel_cov=sigma_accel_mps2_rthz ** 2, gyro_cov=sigma_gyro_radps_rthz ** 2,
                   integration_cov=sigma_integration_m ** 2, accel_bias_rw_cov=sigma_accel_bias_rw ** 2,
                   gyro_bias_rw_cov=sigma_gyro_bias_rw ** 2, gravity_n_mps2=(0.0, 0.0, -g_mps2),
                   omega_coriolis_n_radps=omega_coriolis_n_radps)


def tangent_terms(theta: np.ndarray, w: np.ndarray) -> tuple:
    """Exp(theta), J_r(theta), J_r(theta)^-1, w_t = J_r^-1 w and d(J_r^-1 w)/d theta at once (the
    tangent-form update of one sample: one set of trigonometric coefficients, few small products;
    theta, w (3,) or stacks (F, 3)).

    d(J_r(theta) c)/d theta for fixed c = w_t, with J_r = I - b [theta]_x + c2 [theta]_x^2, is
        -(theta x c) b' theta^T / t + b [c]_x + (theta x (theta x c)) c2' theta^T / t
        + c2 ((theta . c) I + theta c^T - 2 c theta^T),
    and d(J_r^-1 w)/d theta = -J_r^-1 d(J_r c)/d theta (GTSAM's DexpFunctor::applyInvDexp)."""
    if np.ndim(theta) == 2:
        return _tangent_terms_stack(np.asarray(theta, float), np.asarray(w, float))
    t2 = float(theta @ theta)
    K = skew(theta)
    K2 = K @ K
    if t2 < 1e-4:
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        b, c2 = 0.5 - t2 / 24.0 + t2 * t2 / 720.0, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0
        db, dc = -1.0 / 12.0 + t2 / 180.0, -1.0 / 60.0 + t2 / 1260.0  # (db/dt) / t, (dc/dt) / t
        e = 1.0 / 12.0 + t2 / 720.0
    else:
        t = math.sqrt(t2)
        s, co = math.sin(t), math.cos(t)
        a, b, c2 = s / t, (1.0 - co) / t2, (t - s) / (t2 * t)
        db = (t * s - 2.0 * (1.0 - co)) / (t2 * t2)
        dc = (t * (1.0 - co) - 3.0 * (t - s)) / (t2 * t2 * t)
        e = 1.0 / t2 - (1.0 + co) / (2.0 * t * s)
    R = _I3 + a * K + b * K2
    Jr = _I3 - b * K + c2 * K2
    Jr_inv = _I3 + 0.5 * K + e * K2
    c = Jr_inv @ w
    txc = K @ c
    D = ((K @ txc * dc - txc * db)[:, None] * theta[None, :] + b * skew(c)
         + c2 * (float(theta @ c) * _I3 + theta[:, None] * c[None, :] - 2.0 * c[:, None] * theta[None, :]))
    return R, Jr, Jr_inv, c, -Jr_inv @ D


def _tangent_terms_stack(theta: np.ndarray, w: np.ndarray) -> tuple:
    """tangent_terms for stacks theta (F, 3), w (F, 3) (the factor graph's Jacobians)."""
    t2 = np.sum(theta * theta, 1)
    small = t2 < 1e-4
    ts2 = np.where(small, 1.0, t2)
    t = np.sqrt(ts2)
    s, co = np.sin(t), np.cos(t)
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, s / t)
    b = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - co) / ts2)
    c2 = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (t - s) / (ts2 * t))
    db = np.where(small, -1.0 / 12.0 + t2 / 180.0, (t * s - 2.0 * (1.0 - co)) / (ts2 * ts2))
    dc = np.where(small, -1.0 / 60.0 + t2 / 1260.0, (t * (1.0 - co) - 3.0 * (t - s)) / (ts2 * ts2 * t))
    e = np.where(small, 1.0 / 12.0 + t2 / 720.0, 1.0 / ts2 - (1.0 + co) / (2.0 * t * np.where(small, 1.0, s)))
    K = skew_stack(theta)
    K2 = K @ K
    x = lambda v: v[:, None, None]  # noqa: E731
    R = _I3 + x(a) * K + x(b) * K2
    Jr = _I3 - x(b) * K + x(c2) * K2
    Jr_inv = _I3 + 0.5 * K + x(e) * K2
    c = np.einsum("fij,fj->fi", Jr_inv, w)
    txc = np.einsum("fij,fj->fi", K, c)
    u = np.einsum("fij,fj->fi", K, txc) * dc[:, None] - txc * db[:, None]
    D = (u[:, :, None] * theta[:, None, :] + x(b) * skew_stack(c)
         + x(c2) * (np.sum(theta * c, 1)[:, None, None] * _I3 + theta[:, :, None] * c[:, None, :]
                    - 2.0 * c[:, :, None] * theta[:, None, :]))
    return R, Jr, Jr_inv, c, -Jr_inv @ D


class Preintegrated:
    """Preintegrated IMU measurements between two states (one method per step).

    ``integrate(f_body_mps2, omega_body_radps, dt_s)`` adds one sample (corrected by the bias
    estimate ``bias_hat`` = (b_a, b_g) the increments are linearised at); ``bias_corrected(b_a, b_g)``
    gives the first-order corrected increments; ``predict`` the state at j. Attributes: dt_s
    (Delta t_ij), theta, delta_p_m, delta_v_mps (the tangent-form rotation, or Log of the manifold
    form's Delta R), H_bias_accel, H_bias_gyro (9 x 3: d [theta, p, v] / d b), Sigma (9 x 9 or 15 x 15).
    """

    def __init__(self, params: PreintegrationParams, b_accel_mps2=(0.0, 0.0, 0.0), b_gyro_radps=(0.0, 0.0, 0.0), *,
                 form: str = "tangent", combined: bool = False):
        if not isinstance(params, PreintegrationParams):
            raise TypeError(f"params must be a PreintegrationParams, got {type(params).__name__}")
        if form not in FORMS:
            raise ValueError(f"form must be one of {FORMS}, got {form!r}")
        self.params, self.form, self.combined = params, form, bool(combined)
        self.b_accel_hat = as_vector("b_accel_mps2", b_accel_mps2, 3).copy()
        self.b_gyro_hat = as_vector("b_gyro_radps", b_gyro_radps, 3).copy()
        self.reset()

    def reset(self) -> None:
        """Start again at Delta = identity with zero covariance (keeps the bias estimate)."""
        self.dt_s = 0.0
        self.theta = np.zeros(3)
        self.delta_R = np.eye(3)
        self.delta_p_m = np.zeros(3)
        self.delta_v_mps = np.zeros(3)
        self.H_bias_accel = np.zeros((9, 3))
        self.H_bias_gyro = np.zeros((9, 3))
        n = 15 if self.combined else 9
        self.Sigma = np.zeros((n, n))
        self.n_samples = 0

    # ---- one sample --------------------------------------------------------------------------
    def _step_tangent(self, a, w, dt):
        """Mean update and its Jacobians A (9 x 9), B (9 x 3, accel), C (9 x 3, gyro)."""
        th = self.theta
        R, Jr, Jr_inv, w_t, w_t_H_th = tangent_terms(th, w)
        a_n = R @ a
        dt22 = 0.5 * dt * dt
        A = np.eye(9)
        A[0:3, 0:3] += w_t_H_th * dt
        a_H_th = R @ skew(-a) @ Jr
        A[3:6, 0:3] = a_H_th * dt22
        A[3:6, 6:9] = _I3 * dt
        A[6:9, 0:3] = a_H_th * dt
        B = np.zeros((9, 3))
        B[3:6], B[6:9] = R * dt22, R * dt
        C = np.zeros((9, 3))
        C[0:3] = Jr_inv * dt
        self.delta_p_m = self.delta_p_m + self.delta_v_mps * dt + a_n * dt22
        self.delta_v_mps = self.delta_v_mps + a_n * dt
        self.theta = th + w_t * dt
        self.delta_R = so3_exp(self.theta)
        return A, B, C

    def _step_manifold(self, a, w, dt):
        """Forster's eq. 24-26 and the error-state Jacobians of his eq. 59 ([phi, p, v] order)."""
        R = self.delta_R
        dR = so3_exp(w * dt)
        dt22 = 0.5 * dt * dt
        A = np.eye(9)
        A[0:3, 0:3] = dR.T
        Ra = R @ skew(a)
        A[3:6, 0:3] = -Ra * dt22
        A[3:6, 6:9] = _I3 * dt
        A[6:9, 0:3] = -Ra * dt
        B = np.zeros((9, 3))
        B[3:6], B[6:9] = R * dt22, R * dt
        C = np.zeros((9, 3))
        C[0:3] = so3_right_jacobian(w * dt) * dt
        self.delta_p_m = self.delta_p_m + self.delta_v_mps * dt + R @ a * dt22
        self.delta_v_mps = self.delta_v_mps + R @ a * dt
        self.delta_R = R @ dR
        self.theta = so3_log(self.delta_R)
        return A, B, C

    def integrate(self, f_body_mps2, omega_body_radps, dt_s: float) -> None:
        """Add one IMU sample held for dt_s [s]: f [m/s^2], w [rad/s] in the body frame."""
        dt = float(dt_s)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
        a = np.asarray(f_body_mps2, dtype=float).reshape(3) - self.b_accel_hat
        w = np.asarray(omega_body_radps, dtype=float).reshape(3) - self.b_gyro_hat
        A, B, C = (self._step_tangent if self.form == "tangent" else self._step_manifold)(a, w, dt)
        # the chain rule through the sample (the corrected sample is f - b_a, w - b_g): Forster's eq. 69
        self.H_bias_accel = A @ self.H_bias_accel - B
        self.H_bias_gyro = A @ self.H_bias_gyro - C
        p = self.params
        if self.combined:
            F = np.zeros((15, 15))
            F[:9, :9] = A
            F[0:3, 12:15] = C[0:3]
            F[3:9, 9:12] = B[3:9]
            F[9:, 9:] = np.eye(6)
            S = F @ self.Sigma @ F.T
            S[:9, :9] += B @ (p.accel_cov / dt) @ B.T + C @ (p.gyro_cov / dt) @ C.T
            S[9:12, 9:12] += p.accel_bias_rw_cov * dt
            S[12:15, 12:15] += p.gyro_bias_rw_cov * dt
        else:
            S = A @ self.Sigma @ A.T + B @ (p.accel_cov / dt) @ B.T + C @ (p.gyro_cov / dt) @ C.T
        S[3:6, 3:6] += p.integration_cov * dt
        self.Sigma = 0.5 * (S + S.T)
        self.dt_s += dt
        self.n_samples += 1

    def integrate_many(self, f_body_mps2, omega_body_radps, dt_s) -> "Preintegrated":
        """Add K samples: f (K, 3) [m/s^2], w (K, 3) [rad/s], dt (K,) or a scalar [s]. Returns self."""
        f = as_array("f_body_mps2", f_body_mps2, shape=(None, 3))
        w = as_array("omega_body_radps", omega_body_radps, shape=(f.shape[0], 3))
        dt = np.broadcast_to(np.asarray(dt_s, dtype=float), (f.shape[0],))
        for k in range(f.shape[0]):
            self.integrate(f[k], w[k], dt[k])
        return self

    def residual_covariance(self) -> np.ndarray:
        """Sigma in the coordinates of the IMU factor's residual (GTSAM 4.3's residualCovariance):
        D Sigma D^T, D = diag(J_r(theta), Delta R^T, Delta R^T[, -I_6]). The residual's rotation is
        a right perturbation of Delta R = Exp(theta), its position and velocity are expressed in the
        body frame at j (at a zero residual: rotated by Delta R^T), and its bias rows are b_i - b_j,
        the opposite sign of the bias increment the 15-state covariance propagates."""
        n = self.Sigma.shape[0]
        D = np.eye(n)
        D[0:3, 0:3] = so3_right_jacobian(self.theta)
        D[3:6, 3:6] = D[6:9, 6:9] = self.delta_R.T
        if n == 15:
            D[9:, 9:] = -np.eye(6)
        return D @ self.Sigma @ D.T

    # ---- bias correction and prediction ------------------------------------------------------
    def bias_corrected_tangent(self, b_accel_mps2, b_gyro_radps) -> np.ndarray:
        """[theta, Delta p, Delta v] (9,) corrected to first order for the bias (b_a, b_g):
        Delta(b) = Delta(b_hat) + d Delta / d b (b - b_hat); the manifold form corrects its rotation
        as Delta R Exp(d phi / d b_g delta b_g) and returns theta = Log of that."""
        dba = as_vector("b_accel_mps2", b_accel_mps2, 3) - self.b_accel_hat
        dbg = as_vector("b_gyro_radps", b_gyro_radps, 3) - self.b_gyro_hat
        corr = self.H_bias_accel @ dba + self.H_bias_gyro @ dbg
        xi = np.concatenate([self.theta, self.delta_p_m, self.delta_v_mps]) + corr
        if self.form == "manifold":
            xi[0:3] = so3_log(self.delta_R @ so3_exp(corr[0:3]))
        return xi

    def bias_corrected(self, b_accel_mps2, b_gyro_radps) -> tuple:
        """First-order bias-corrected increments (Delta R (3, 3), Delta p [m], Delta v [m/s])."""
        xi = self.bias_corrected_tangent(b_accel_mps2, b_gyro_radps)
        return so3_exp(xi[0:3]), xi[3:6], xi[6:9]

    def predict(self, R_i, pos_i_m, vel_i_mps, b_accel_mps2=None, b_gyro_radps=None) -> tuple:
        """State j (R_j, p_j [m], v_j [m/s]) from state i in the navigation frame, with gravity and the
        first-order Coriolis correction of the module docstring (GTSAM's PreintegrationBase::predict)."""
        R_i = as_array("R_i", R_i, shape=(3, 3))
        p_i = as_vector("pos_i_m", pos_i_m, 3)
        v_i = as_vector("vel_i_mps", vel_i_mps, 3)
        ba = self.b_accel_hat if b_accel_mps2 is None else b_accel_mps2
        bg = self.b_gyro_hat if b_gyro_radps is None else b_gyro_radps
        xi = self.bias_corrected_tangent(ba, bg)
        dR, dp, dv = so3_exp(xi[0:3]), xi[3:6], xi[6:9]
        T, g, om = self.dt_s, self.params.gravity_n_mps2, self.params.omega_coriolis_n_radps
        if not np.any(om):
            return R_i @ dR, p_i + v_i * T + 0.5 * g * T * T + R_i @ dp, v_i + g * T + R_i @ dv
        # rotating frame: lift v to the transported velocity v + Omega x p, fly, rotate back by
        # Exp(-Omega T) with gravity integrated in the turning frame, project (GTSAM's predictPIM)
        A, Gv, Gp = _earth_turn(-om * T)
        v_bar = v_i + np.cross(om, p_i)
        p_z, v_z = p_i + v_bar * T + R_i @ dp, v_bar + R_i @ dv
        p_j = Gp @ g * T * T + A @ p_z
        v_j = Gv @ g * T + A @ v_z
        return A @ R_i @ dR, p_j, v_j - np.cross(om, p_j)


def _earth_turn(phi: np.ndarray) -> tuple:
    """Exp(phi), J_l(phi) = sum [phi]^n / (n + 1)! and J_l(phi) - sum [phi]^n / (n + 2)! for the turn
    phi = -Omega T of the navigation frame: the rotation, and the kernels that integrate a constant
    gravity into velocity and position while the frame turns."""
    t2 = float(phi @ phi)
    K = skew(phi)
    K2 = K @ K
    if t2 < 1e-6:
        b, c = 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
        d = 1.0 / 24.0 - t2 / 720.0
    else:
        t = math.sqrt(t2)
        b, c = (1.0 - math.cos(t)) / t2, (t - math.sin(t)) / (t2 * t)
        d = (math.cos(t) - 1.0 + 0.5 * t2) / (t2 * t2)
    Jl = _I3 + b * K + c * K2
    Gamma2 = 0.5 * _I3 + c * K + d * K2
    return so3_exp(phi), Jl, Jl - Gamma2
